//! Scenario runner regressions through the `enmbench` binary: global
//! localization, kidnap recovery (and its failure without recovery), a
//! scenario that must fail, sharding, JUnit XML, malformed files and
//! determinism. The small box-room scenarios share one ENM cache, trained
//! once per test process.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

use crate::common;
use common::{read_json, text};

fn cache_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("scenario-tests-cache")
}

fn enmbench(args: &[&str], extra_env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_enmbench"));
    c.args(args).env("ENMBENCH_CACHE", cache_dir());
    for (k, v) in extra_env {
        c.env(k, v);
    }
    c.output().expect("running enmbench")
}

/// The arguments of `run` of `scenario` (a name or a file) with `extra`, into `out`.
fn run_args<'a>(scenario: &'a str, out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec!["run", scenario];
    v.extend_from_slice(extra);
    v.extend(["--out", out.to_str().unwrap()]);
    v
}

/// `run` of `scenario` with `extra` into `out`, with the shared cache.
fn run(scenario: &str, out: &Path, extra: &[&str]) -> Output {
    enmbench(&run_args(scenario, out, extra), &[])
}

static WARM: Mutex<bool> = Mutex::new(false);

/// Trains the box-room model once (the other tests then load it from the
/// cache instead of training it concurrently).
fn warm_cache() {
    let mut done = WARM.lock().unwrap_or_else(|e| e.into_inner());
    if *done {
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let o = run("box_room_must_fail", out.path(), &[]);
    // It must fail (its expectation is impossible), but after training.
    assert!(!o.status.success(), "{}", text(&o));
    *done = true;
}

#[test]
fn global_localization_passes() {
    warm_cache();
    let out = tempfile::tempdir().unwrap();
    let o = run("box_room_global", out.path(), &["--seeds", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let dir = out.path().join("box_room_global/enm");
    let summary = read_json(&dir.join("summary.json"));
    assert_eq!(summary["passed"], Value::Bool(true));
    assert_eq!(summary["success_rate"].as_f64(), Some(1.0));
    for seed in 0..2 {
        let d = dir.join(format!("seed-{seed}"));
        let m = read_json(&d.join("metrics.json"));
        assert_eq!(m["seed"].as_u64(), Some(seed));
        let conv = m["metrics"]["true_convergence_s"].as_f64().unwrap();
        assert!(conv <= 15.0, "{conv}");
        // The trajectories have one pose per scored scan (40 Hz for 25 s).
        let est = std::fs::read_to_string(d.join("est.tum")).unwrap();
        let gt = std::fs::read_to_string(d.join("gt.tum")).unwrap();
        let n_frames = m["metrics"]["frames"].as_u64().unwrap() as usize;
        assert_eq!(gt.lines().filter(|l| !l.starts_with('#')).count(), n_frames);
        assert!(est.lines().filter(|l| !l.starts_with('#')).count() >= n_frames);
        assert!(n_frames > 900, "{n_frames}");
        // converge_within_s = 15: the success window is the paper's.
        assert_eq!(m["metrics"]["success_after_s"].as_f64(), Some(20.0));
    }

    // Allowing 22 s for convergence moves the success window to 22 s: the
    // paper-protocol RMSE then covers the last 3 s (40 Hz scans).
    let text_in = include_str!("../../scenarios/box_room_global.toml");
    assert!(text_in.contains("converge_within_s = 15.0"));
    let path = out.path().join("allow_22.toml");
    std::fs::write(
        &path,
        text_in.replace("converge_within_s = 15.0", "converge_within_s = 22.0"),
    )
    .unwrap();
    let o = run(path.to_str().unwrap(), out.path(), &["--seeds", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let m = read_json(&out.path().join("allow_22/enm/seed-0/metrics.json"));
    assert_eq!(m["metrics"]["success_after_s"].as_f64(), Some(22.0));
    let scored = m["metrics"]["paper"]["frames"].as_u64().unwrap();
    assert!((115..=121).contains(&scored), "{scored}");
}

#[test]
fn kidnap_recovery_passes_and_fails_without_recovery() {
    warm_cache();
    let out = tempfile::tempdir().unwrap();
    let o = run("box_room_kidnap", out.path(), &["--seeds", "1"]);
    assert!(o.status.success(), "{}", text(&o));
    let m = read_json(&out.path().join("box_room_kidnap/enm/seed-0/metrics.json"));
    let kidnaps = m["metrics"]["kidnaps"].as_array().unwrap();
    assert_eq!(kidnaps.len(), 1);
    let at = kidnaps[0]["at_s"].as_f64().unwrap();
    assert!((at - 10.0).abs() < 0.05, "{at}");
    assert!(kidnaps[0]["recovery_s"].as_f64().unwrap() <= 12.0);

    // The same scenario with recovery off must fail the recovery check.
    let text_in = include_str!("../../scenarios/box_room_kidnap.toml");
    assert!(text_in.contains("recovery = true"));
    let path = out.path().join("no_recovery.toml");
    std::fs::write(
        &path,
        text_in.replace("recovery = true", "recovery = false"),
    )
    .unwrap();
    let o = run(path.to_str().unwrap(), out.path(), &["--seeds", "1"]);
    assert!(!o.status.success(), "{}", text(&o));
    let m = read_json(&out.path().join("no_recovery/enm/seed-0/metrics.json"));
    let checks = m["checks"].as_array().unwrap();
    let rec = checks
        .iter()
        .find(|c| c["name"] == "recover_within_s[0]")
        .unwrap();
    assert_eq!(rec["passed"], Value::Bool(false), "{rec}");
}

#[test]
fn an_impossible_expectation_fails_the_run() {
    warm_cache();
    let out = tempfile::tempdir().unwrap();
    let o = run("box_room_must_fail", out.path(), &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("failed its expectations"));
    let m = read_json(
        &out.path()
            .join("box_room_must_fail/enm/seed-0/metrics.json"),
    );
    assert_eq!(m["passed"], Value::Bool(false));
    let c = &m["checks"][0];
    assert_eq!(c["name"], "ate_cm_max");
    assert_eq!(c["passed"], Value::Bool(false));
    // The figure is there (the filter did converge); only the bound is impossible.
    assert!(c["value"].as_f64().unwrap() > 0.001, "{c}");
}

fn listed(args: &[&str]) -> Vec<String> {
    let o = enmbench(args, &[]);
    assert!(o.status.success(), "{}", text(&o));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn shards_cover_the_suite_once() {
    let all = listed(&["test", "--list"]);
    assert!(all.len() >= 13, "{all:?}");
    assert!(all.contains(&"inhouse_seq3".to_string()));
    let mut union = Vec::new();
    for k in 1..=3 {
        let s = listed(&["test", "--list", "--shard", &format!("{k}/3")]);
        assert!(!s.is_empty());
        union.extend(s);
    }
    let n = union.len();
    union.sort();
    union.dedup();
    assert_eq!(union.len(), n, "a scenario ran in two shards");
    let mut sorted_all = all.clone();
    sorted_all.sort();
    assert_eq!(union, sorted_all);
    let bad = enmbench(&["test", "--list", "--shard", "4/3"], &[]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("1 <= K <= N"));
}

/// A minimal XML well-formedness check: balanced, properly nested tags,
/// quoted attributes, known entities only. Returns the elements as
/// (name, attributes).
/// An element: its name and its attributes.
type Element = (String, Vec<(String, String)>);

fn parse_xml(s: &str) -> Result<Vec<Element>, String> {
    let mut stack: Vec<String> = Vec::new();
    let mut elems = Vec::new();
    let b = s.as_bytes();
    let mut i = 0;
    let check_text = |t: &str| -> Result<(), String> {
        let mut rest = t;
        while let Some(p) = rest.find('&') {
            let end = rest[p..].find(';').ok_or("unterminated entity")?;
            let ent = &rest[p + 1..p + end];
            if !["amp", "lt", "gt", "quot", "apos"].contains(&ent) {
                return Err(format!("unknown entity &{ent};"));
            }
            rest = &rest[p + end + 1..];
        }
        if t.contains('<') || t.contains('>') {
            return Err("raw < or > in text".into());
        }
        Ok(())
    };
    while i < b.len() {
        if b[i] == b'<' {
            let end = s[i..].find('>').ok_or("unterminated tag")? + i;
            let tag = &s[i + 1..end];
            if tag.starts_with('?') {
                // declaration
            } else if let Some(name) = tag.strip_prefix('/') {
                let open = stack.pop().ok_or("close without open")?;
                if open != name.trim() {
                    return Err(format!("</{name}> closes <{open}>"));
                }
            } else {
                let self_closing = tag.ends_with('/');
                let body = tag.trim_end_matches('/');
                let name_end = body.find(char::is_whitespace).unwrap_or(body.len());
                let name = body[..name_end].to_string();
                let mut attrs = Vec::new();
                let mut rest = body[name_end..].trim();
                while !rest.is_empty() {
                    let eq = rest.find('=').ok_or("attribute without =")?;
                    let key = rest[..eq].trim().to_string();
                    let after = rest[eq + 1..].trim_start();
                    if !after.starts_with('"') {
                        return Err(format!("unquoted attribute {key}"));
                    }
                    let close = after[1..].find('"').ok_or("unterminated attribute")? + 1;
                    let val = &after[1..close];
                    check_text(val)?;
                    attrs.push((key, val.to_string()));
                    rest = after[close + 1..].trim_start();
                }
                elems.push((name.clone(), attrs));
                if !self_closing {
                    stack.push(name);
                }
            }
            i = end + 1;
        } else {
            let end = s[i..].find('<').map_or(b.len(), |p| p + i);
            check_text(&s[i..end])?;
            i = end;
        }
    }
    if !stack.is_empty() {
        return Err(format!("unclosed {stack:?}"));
    }
    Ok(elems)
}

#[test]
fn xml_checker_rejects_broken_documents() {
    assert!(parse_xml("<a><b></a></b>").is_err());
    assert!(parse_xml("<a x=1></a>").is_err());
    assert!(parse_xml("<a>&nbsp;</a>").is_err());
    assert!(parse_xml("<a>").is_err());
    assert_eq!(parse_xml("<a x=\"&lt;\"><b/></a>").unwrap().len(), 2);
}

#[test]
fn junit_report_is_well_formed_and_counts_failures() {
    warm_cache();
    let out = tempfile::tempdir().unwrap();
    let junit = out.path().join("report.xml");
    let o = enmbench(
        &[
            "test",
            "box_room_global",
            "box_room_must_fail",
            "--seeds",
            "1",
            "--junit",
            junit.to_str().unwrap(),
            "--out",
            out.path().to_str().unwrap(),
        ],
        &[],
    );
    assert!(!o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("PASS box_room_global")),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("FAIL box_room_must_fail")),
        "{stdout}"
    );
    let xml = std::fs::read_to_string(&junit).unwrap();
    let elems = parse_xml(&xml).unwrap_or_else(|e| panic!("{e}\n{xml}"));
    let attr = |e: &Element, k: &str| e.1.iter().find(|(a, _)| a == k).map(|(_, v)| v.clone());
    let suite = elems.iter().find(|e| e.0 == "testsuite").unwrap();
    let cases: Vec<_> = elems.iter().filter(|e| e.0 == "testcase").collect();
    let failures = elems.iter().filter(|e| e.0 == "failure").count();
    assert_eq!(attr(suite, "tests").unwrap(), cases.len().to_string());
    assert_eq!(attr(suite, "failures").unwrap(), failures.to_string());
    assert_eq!(cases.len(), 2);
    assert_eq!(failures, 1);
    let suite_json = read_json(&out.path().join("suite.json"));
    assert_eq!(suite_json["passed"], Value::Bool(false));
    assert_eq!(suite_json["scenarios"].as_array().unwrap().len(), 2);
}

const GOOD: &str = r#"world = "box_room"
duration_s = 20.0
seeds = 1

[mapping]
duration_s = 60.0
[mapping.train]
iterations = 10

[robot]
route = "square"

[[kidnap]]
at_s = 10.0
to = [4.0, 2.0, 1.0]
"#;

/// Writes GOOD with `from` replaced, runs it, returns stderr.
fn rejected(name: &str, from: &str, to: &str) -> (String, PathBuf, tempfile::TempDir) {
    assert!(GOOD.contains(from), "{from}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, GOOD.replace(from, to)).unwrap();
    let o = run(path.to_str().unwrap(), &dir.path().join("res"), &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    (String::from_utf8_lossy(&o.stderr).to_string(), path, dir)
}

#[test]
fn malformed_scenarios_name_file_line_and_reason() {
    let cases = [
        (
            "unknown_key",
            "seeds = 1",
            "seeds = 1\nspeed = 2.0",
            4,
            "unknown field `speed`",
        ),
        (
            "unknown_world",
            "world = \"box_room\"",
            "world = \"atlantis\"",
            1,
            "unknown world `atlantis`",
        ),
        (
            "kidnap_in_wall",
            "to = [4.0, 2.0, 1.0]",
            "to = [5.4, 3.4, 0.0]",
            15,
            "inside a wall",
        ),
        (
            "event_after_end",
            "at_s = 10.0",
            "at_s = 20.5",
            14,
            "after the end",
        ),
        (
            "bad_lost_ratio",
            "[[kidnap]]",
            "[localizer]\nlost_ratio = 1.5\n\n[[kidnap]]",
            13,
            "lost_ratio must be in [0, 1]",
        ),
        (
            "bad_tempering",
            "[[kidnap]]",
            "[localizer]\nglobal_tempering = 0.0\n\n[[kidnap]]",
            13,
            "global_tempering must be in (0, 1]",
        ),
        (
            "bad_mode_floor",
            "[[kidnap]]",
            "[localizer]\nmode_floor = \"yes\"\n\n[[kidnap]]",
            14,
            "expected a boolean",
        ),
        (
            "bad_open_space",
            "[[kidnap]]",
            "[localizer]\nopen_space = 1\n\n[[kidnap]]",
            14,
            "expected a boolean",
        ),
        (
            "kidnap_outside_the_world",
            "to = [4.0, 2.0, 1.0]",
            "to = [40.0, 2.0, 1.0]",
            15,
            "kidnap target (40, 2, 1) is outside world `box_room`",
        ),
        (
            "start_outside_the_world",
            "route = \"square\"",
            "route = \"square\"\nstart = [-30.0, 2.0, 0.0]",
            12,
            "robot start (-30, 2, 0) is outside world `box_room`",
        ),
        (
            "tracking_above_particles",
            "[[kidnap]]",
            "[localizer]\nparticles = 500\ntracking_particles = 1000\n\n[[kidnap]]",
            15,
            "tracking_particles = 1000 is more than particles = 500",
        ),
        (
            "too_many_particles",
            "[[kidnap]]",
            "[localizer]\nparticles = 20000000\n\n[[kidnap]]",
            14,
            "more than the limit of 10000000",
        ),
        (
            "more_beams_than_a_scan",
            "[[kidnap]]",
            "[localizer]\nbeams = 100000\n\n[[kidnap]]",
            14,
            "beams = 100000 is more than the",
        ),
        (
            "initial_pose_in_a_wall",
            "[[kidnap]]",
            "[localizer]\ninitial_pose = [0.0, 2.0, 0.0]\n\n[[kidnap]]",
            14,
            "initial_pose (0, 2, 0) is inside a wall",
        ),
        (
            "initial_pose_outside",
            "[[kidnap]]",
            "[localizer]\ninitial_pose = [9.0, 2.0, 0.0]\n\n[[kidnap]]",
            14,
            "initial_pose (9, 2, 0) is outside world",
        ),
        (
            "absurd_duration",
            "duration_s = 20.0",
            "duration_s = 1e308",
            2,
            "duration_s = 1e308 s is longer than the maximum of 1000000 s",
        ),
        (
            "absurd_mapping_duration",
            "duration_s = 60.0",
            "duration_s = 2e6",
            6,
            "mapping duration_s = 2000000 s is longer than the maximum",
        ),
    ];
    for (name, from, to, line, reason) in cases {
        let (err, path, _dir) = rejected(name, from, to);
        let expect = format!("{}:{line}:", path.display());
        assert!(
            err.contains(&expect),
            "{name}: expected `{expect}` in:\n{err}"
        );
        assert!(
            err.contains(reason),
            "{name}: expected `{reason}` in:\n{err}"
        );
        // Numbers are printed compactly (never 1e308 as 309 digits).
        assert!(!err.contains("0000000000"), "{name}: {err}");
    }
}

#[test]
fn cli_seed_counts_are_capped_like_scenario_files() {
    let out = tempfile::tempdir().unwrap();
    let out = out.path().to_str().unwrap();
    for args in [
        vec!["run", "box_room_global", "--seeds", "100000", "--out", out],
        vec!["run", "box_room_global", "--seeds", "0", "--out", out],
        vec!["test", "box_room_global", "--seeds", "10001", "--out", out],
        vec![
            "compare",
            "box_room_global",
            "--seeds",
            "100000",
            "--out",
            out,
        ],
        vec![
            "stress",
            "box_room_global",
            "--seeds",
            "100000",
            "--out",
            out,
        ],
    ] {
        let o = enmbench(&args, &[]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o));
        assert!(err.contains("from 1 to 10000"), "{args:?}: {err}");
    }
    let o = enmbench(
        &[
            "stress",
            "box_room_global",
            "--particles",
            "5000,100000000",
            "--out",
            out,
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("from 1 to 10000000"),
        "{}",
        text(&o)
    );
}

/// metrics.json without the wall-clock fields.
fn deterministic_part(mut v: Value) -> Value {
    let o = v.as_object_mut().unwrap();
    for k in ["wall_s", "global_hz", "tracking_hz", "average_hz"] {
        o.remove(k);
    }
    for p in o["timeline"].as_array_mut().unwrap() {
        p.as_object_mut().unwrap().remove("filter_s");
    }
    v
}

#[test]
fn the_same_seed_gives_the_same_record_whatever_the_thread_count() {
    warm_cache();
    let runs: Vec<Value> = [("1", "a"), ("2", "b")]
        .iter()
        .map(|(threads, tag)| {
            let out = tempfile::tempdir().unwrap();
            let o = enmbench(
                &run_args("box_room_must_fail", out.path(), &[]),
                &[("RAYON_NUM_THREADS", threads)],
            );
            assert_eq!(o.status.code(), Some(1), "{tag}: {}", text(&o));
            read_json(
                &out.path()
                    .join("box_room_must_fail/enm/seed-0/metrics.json"),
            )
        })
        .collect();
    assert!(runs[0]["timeline"].as_array().unwrap().len() > 400);
    assert_eq!(
        deterministic_part(runs[0].clone()),
        deterministic_part(runs[1].clone())
    );
}

#[test]
fn a_recording_holds_the_simulation_and_the_estimates() {
    warm_cache();
    let out = tempfile::tempdir().unwrap();
    let o = run("box_room_must_fail", out.path(), &["--record"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let dir = out.path().join("box_room_must_fail/enm/seed-0");
    let bag = logio::BagReader::open(dir.join("run.mcap")).unwrap();
    for t in [
        "/scan",
        "/odom",
        "/ground_truth",
        "/tf",
        "/tf_static",
        "/map",
        "/world",
        "/mcl/pose",
        "/mcl/converged",
        "/mcl/particles",
        "/enmbench/events",
    ] {
        assert!(
            bag.topic(t).is_some(),
            "{t} missing:\n{}",
            bag.describe_topics()
        );
    }
    let scans = bag.read_topic::<logio::msg::LaserScan>("/scan").unwrap();
    let poses = bag
        .read_topic::<logio::msg::PoseWithCovarianceStamped>("/mcl/pose")
        .unwrap();
    // One estimate per scan, at the scan's stamp.
    assert_eq!(scans.len(), poses.len());
    assert!(scans.iter().zip(&poses).all(|(s, p)| s.0 == p.0));
    // No temporary file is left behind.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(!names.iter().any(|n| n.contains("sim.mcap")), "{names:?}");
}

/// `stress` over a short box-room scenario with the exact observation model
/// (no map to train): one point per particle budget, in the JSON, the CSV
/// and the table, with the plot and each setting's runs.
#[test]
fn a_stress_sweep_writes_a_point_per_setting_with_its_csv_plot_and_runs() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("short_box.toml");
    std::fs::write(
        &scenario,
        r#"
description = "stress test: a short global search in the box room"
world = "box_room"
duration_s = 6.0
seeds = 1

[robot]
start = [4.5, 2.6, 0.6]
waypoints = [[4.5, 2.6], [1.5, 2.6], [1.5, 1.0], [4.5, 1.0]]
looped = true

[localizer]
tracking_particles = 200
"#,
    )
    .unwrap();
    let out = dir.path().join("sweep");
    let o = enmbench(
        &[
            "stress",
            scenario.to_str().unwrap(),
            "--particles",
            "400,800",
            "--seeds",
            "1",
            "--observation",
            "exact",
            "--out",
            out.to_str().unwrap(),
        ],
        &[],
    );
    assert!(o.status.success(), "{}", text(&o));
    let r = read_json(&out.join("stress.json"));
    let points = r["points"].as_array().unwrap();
    let budgets: Vec<u64> = points
        .iter()
        .map(|p| p["particles"].as_u64().unwrap())
        .collect();
    assert_eq!(budgets, [400, 800]);
    assert_eq!(r["observation"], "exact");
    for p in points {
        assert_eq!(p["seeds"].as_array().unwrap().len(), 1);
        let rate = p["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&rate), "{p}");
    }
    let csv = std::fs::read_to_string(out.join("stress.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 3, "{csv}");
    assert!(rows[0].starts_with("particles,kidnap_rate_per_m,success_rate"));
    assert!(
        rows[1].starts_with("400,0,") && rows[2].starts_with("800,0,"),
        "{csv}"
    );
    let svg = std::fs::read_to_string(out.join("stress.svg")).unwrap();
    assert!(svg.contains("<svg"), "not an SVG");
    for setting in ["p400-k0", "p800-k0"] {
        assert!(out.join(setting).is_dir(), "no runs of {setting}");
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    let table_rows = stdout
        .lines()
        .filter(|l| l.trim_start().starts_with("400 ") || l.trim_start().starts_with("800 "))
        .count();
    assert_eq!(table_rows, 2, "{stdout}");
}
