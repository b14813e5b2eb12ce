//! `enmbench fuzz`: a short smoke run of every reader target (no crash
//! allowed), and checks that the harness does catch each kind of crash, so
//! the smoke runs cannot pass vacuously.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn enmbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("run enmbench")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn corpus(target: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fuzz")
        .join("corpus")
        .join(target)
}

/// Runs `enmbench fuzz` and returns its output and parsed JSON summary.
fn fuzz(target: &str, corpus: &Path, out: &Path, extra: &[&str]) -> (Output, Value) {
    let mut args = vec![
        "fuzz",
        target,
        "--corpus",
        corpus.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
    ];
    args.extend_from_slice(extra);
    let o = enmbench(&args);
    let summary = out.join(format!("{target}-summary.json"));
    let json = std::fs::read_to_string(&summary).unwrap_or_else(|e| {
        panic!(
            "no summary {} ({e}); stdout:\n{}\nstderr:\n{}",
            summary.display(),
            text(&o.stdout),
            text(&o.stderr)
        )
    });
    (o, serde_json::from_str(&json).expect("summary is JSON"))
}

/// A smoke run: every execution ran, none crashed, and the reader accepted at least its
/// seeds (so the run reached past the first error check).
fn smoke(target: &str, runs: u64) {
    let dir = tempfile::tempdir().expect("temp dir");
    let runs_s = runs.to_string();
    let (o, s) = fuzz(
        target,
        &corpus(target),
        dir.path(),
        &["--runs", &runs_s, "--seed", "1"],
    );
    let groups = &s["crash_groups"];
    assert_eq!(
        s["crashes"], 0,
        "crashes in the {target} reader: {groups:#}"
    );
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert_eq!(s["executions"], runs, "{s:#}");
    let seeds = s["corpus_seeds"].as_array().expect("seed list").len() as u64;
    assert!(seeds > 0);
    assert!(
        s["accepted"].as_u64().expect("accepted count") >= seeds,
        "the {target} reader rejected its own seeds: {s:#}"
    );
}

#[test]
fn the_world_reader_survives_a_smoke_run() {
    smoke("world", 1500);
}

#[test]
fn the_map_server_reader_survives_a_smoke_run() {
    smoke("map", 300);
}

#[test]
fn the_scenario_reader_survives_a_smoke_run() {
    smoke("scenario", 1500);
}

#[test]
fn the_mcap_reader_survives_a_smoke_run() {
    smoke("mcap", 1000);
}

#[test]
fn the_sqlite_bag_reader_survives_a_smoke_run() {
    smoke("db3", 300);
}

#[test]
fn the_rosbag2_directory_reader_survives_a_smoke_run() {
    smoke("rosbag2", 500);
}

#[test]
fn the_enm_json_reader_survives_a_smoke_run() {
    smoke("enm-json", 1500);
}

#[test]
fn the_model_reader_survives_a_smoke_run() {
    smoke("model", 1000);
}

#[test]
fn the_tum_reader_survives_a_smoke_run() {
    smoke("tum", 2000);
}

/// Seeds for the self-test target, one per kind of crash (file names sort in this order).
fn selftest_corpus(dir: &Path, seeds: &[&str]) -> PathBuf {
    let c = dir.join("corpus");
    std::fs::create_dir_all(&c).expect("corpus dir");
    for (k, s) in seeds.iter().enumerate() {
        std::fs::write(c.join(format!("{k:02}.bin")), s).expect("seed");
    }
    c
}

fn groups(s: &Value) -> Vec<(String, u64, Vec<String>)> {
    s["crash_groups"]
        .as_array()
        .expect("crash groups")
        .iter()
        .map(|g| {
            (
                g["kind"].as_str().expect("kind").to_string(),
                g["first_index"].as_u64().expect("index"),
                g["files"]
                    .as_array()
                    .expect("files")
                    .iter()
                    .map(|f| f.as_str().expect("file").to_string())
                    .collect(),
            )
        })
        .collect()
}

#[test]
fn the_harness_catches_panics_aborts_memory_exhaustion_and_stack_overflows() {
    let dir = tempfile::tempdir().expect("temp dir");
    let c = selftest_corpus(
        dir.path(),
        &["fine", "PANIC", "ABORT", "OOM", "DEEP", "also fine"],
    );
    let out = dir.path().join("out");
    let (o, s) = fuzz("selftest", &c, &out, &["--runs", "200"]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stderr).contains("crash(es)"), "{}", text(&o.stderr));
    assert_eq!(s["executions"], 200, "{s:#}");
    let g = groups(&s);
    // each seed crashes at its own index: the replay found the exact input even though
    // the abort, the out-of-memory and the stack overflow kill the worker mid-batch
    for (kind, index) in [
        ("panic", 1),
        ("abort", 2),
        ("out-of-memory", 3),
        ("stack-overflow", 4),
    ] {
        let found = g.iter().find(|(k, ..)| k == kind);
        let Some((_, first, files)) = found else {
            panic!("no {kind} crash found: {s:#}");
        };
        assert_eq!(*first, index, "{kind}: {s:#}");
        let saved = std::fs::read(&files[0]).expect("saved crash input");
        let seed = std::fs::read(c.join(format!("{index:02}.bin"))).expect("seed");
        assert_eq!(
            saved, seed,
            "{kind}: the saved input is not the crashing seed"
        );
    }
    assert!(s["crashes"].as_u64().expect("crash count") >= 4);
    // mutated seeds that keep their prefix crash too, all grouped under 4 signatures
    assert_eq!(s["distinct_crashes"], 4, "{s:#}");
}

#[test]
fn the_memory_cap_is_what_turns_a_huge_allocation_into_a_crash() {
    // the self-test reserves 3 GiB: under the default 2048 MiB cap that fails, without a
    // cap the machine grants it and nothing crashes
    let dir = tempfile::tempdir().expect("temp dir");
    let c = selftest_corpus(dir.path(), &["OOM"]);
    let (_, capped) = fuzz("selftest", &c, &dir.path().join("a"), &["--runs", "1"]);
    assert_eq!(capped["crashes"], 1, "{capped:#}");
    let (o, free) = fuzz(
        "selftest",
        &c,
        &dir.path().join("b"),
        &["--runs", "1", "--mem-mib", "0"],
    );
    assert_eq!(free["crashes"], 0, "{free:#}");
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
}

#[test]
fn a_hanging_execution_is_reported_as_a_timeout() {
    let dir = tempfile::tempdir().expect("temp dir");
    let c = selftest_corpus(dir.path(), &["HANG", "fine"]);
    let (o, s) = fuzz(
        "selftest",
        &c,
        &dir.path().join("out"),
        &["--runs", "2", "--timeout-ms", "300"],
    );
    assert_eq!(o.status.code(), Some(1), "stderr: {}", text(&o.stderr));
    let g = groups(&s);
    assert_eq!(g.len(), 1, "{s:#}");
    assert_eq!((g[0].0.as_str(), g[0].1), ("timeout", 0), "{s:#}");
    // the run went on after the hang
    assert_eq!(s["executions"], 2, "{s:#}");
    assert_eq!(s["accepted"], 1, "{s:#}");
}

#[test]
fn a_saved_crash_input_reproduces_with_the_input_flag() {
    let dir = tempfile::tempdir().expect("temp dir");
    let c = selftest_corpus(dir.path(), &["PANIC"]);
    let (_, s) = fuzz("selftest", &c, &dir.path().join("out"), &["--runs", "1"]);
    let g = groups(&s);
    let file = &g[0].2[0];
    let o = enmbench(&["fuzz", "selftest", "--input", file]);
    assert_eq!(o.status.code(), Some(101), "a panic exits with 101");
    assert!(
        text(&o.stderr).contains("self-test panic"),
        "{}",
        text(&o.stderr)
    );
    // and a harmless input runs through
    let fine = dir.path().join("fine.bin");
    std::fs::write(&fine, "fine").expect("write");
    let o = enmbench(&["fuzz", "selftest", "--input", fine.to_str().expect("utf-8")]);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stdout).contains("accepted"), "{}", text(&o.stdout));
}

#[test]
fn the_same_seed_gives_the_same_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = |name: &str| {
        let (_, s) = fuzz(
            "tum",
            &corpus("tum"),
            &dir.path().join(name),
            &["--runs", "400", "--seed", "7"],
        );
        s["accepted"].as_u64().expect("accepted")
    };
    assert_eq!(run("a"), run("b"));
}

#[test]
fn a_multi_part_map_input_round_trips_through_the_input_flag() {
    // the map target saves YAML + PGM in one container file; --input reads it back
    let dir = tempfile::tempdir().expect("temp dir");
    let yaml = std::fs::read(corpus("map").join("small.yaml")).expect("seed yaml");
    let pgm = std::fs::read(corpus("map").join("small.pgm")).expect("seed pgm");
    let mut f = b"ENMBENCH-FUZZ-PARTS 1\n".to_vec();
    f.extend_from_slice(format!("map.yaml {}\n", yaml.len()).as_bytes());
    f.extend_from_slice(&yaml);
    f.extend_from_slice(format!("\nmap.pgm {}\n", pgm.len()).as_bytes());
    f.extend_from_slice(&pgm);
    f.push(b'\n');
    let p = dir.path().join("map.bin");
    std::fs::write(&p, &f).expect("write");
    let o = enmbench(&["fuzz", "map", "--input", p.to_str().expect("utf-8")]);
    assert!(o.status.success(), "stderr: {}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("accepted by the map reader"),
        "{}",
        text(&o.stdout)
    );
    // a damaged container is a clear error, not a crash
    std::fs::write(&p, &f[..40]).expect("write");
    let o = enmbench(&["fuzz", "map", "--input", p.to_str().expect("utf-8")]);
    assert_eq!(o.status.code(), Some(1), "stderr: {}", text(&o.stderr));
    assert!(text(&o.stderr).contains("cut short"), "{}", text(&o.stderr));
}
