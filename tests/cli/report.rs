//! `enmbench report` and `enmbench report merge` end to end: synthetic run
//! records in the results-directory layout of `src/scenario/record.rs`, then
//! the binary.

use serde_json::{Value, json};
use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_enmbench");
/// Scan rate of the synthetic timelines, Hz.
const SCAN_HZ: f64 = 40.0;
/// Length of the synthetic runs, seconds (1600 scans: more than the report
/// draws per plot).
const DURATION_S: f64 = 40.0;

/// Location error (m) of the synthetic filter at time t: a global search that
/// decays from 2 m to 2 cm, and 3 m for 5 s after a kidnap at `kidnap`.
fn error_profile(t: f64, kidnap: Option<f64>) -> f64 {
    if let Some(k) = kidnap
        && (k..k + 5.0).contains(&t)
    {
        return 3.0;
    }
    0.02 + 2.0 * (-t / 2.0).exp()
}

/// A run record driving a circle of radius 1.2 m around (3, 2) in `box_room`,
/// with the estimate displaced sideways by the error profile. The metrics
/// are computed here by the paper protocol (RMSE after 20 s <= 30 cm).
fn run_record(scenario: &str, seed: u64, kidnap: Option<f64>, passed: bool) -> Value {
    let n = (DURATION_S * SCAN_HZ) as usize;
    let mut timeline = Vec::with_capacity(n);
    let (mut sq, mut cnt) = (0.0, 0usize);
    for i in 0..n {
        let t = i as f64 / SCAN_HZ;
        let a = 0.3 * t + seed as f64 * 0.1;
        let gt = [
            3.0 + 1.2 * a.cos(),
            2.0 + 1.2 * a.sin(),
            a + std::f64::consts::FRAC_PI_2,
        ];
        let e = error_profile(t, kidnap);
        let est = [gt[0] + e, gt[1], gt[2]];
        if t > 20.0 {
            sq += e * e;
            cnt += 1;
        }
        let converged = e < 0.3;
        timeline.push(json!({
            "t": t, "est": est, "gt": gt, "err_m": e, "err_deg": 0.5,
            "particles": if converged { 1000 } else { 80000 },
            "filter_s": if i % 2 == 0 { if converged { 0.004 } else { 0.25 } } else { 0.0 },
            "updated": i % 2 == 0, "declared": converged,
        }));
    }
    let paper_cm = 100.0 * (sq / cnt as f64).sqrt();
    json!({
        "scenario": scenario, "world": "box_room", "observation": "enm", "seed": seed,
        "duration_s": DURATION_S,
        "metrics": {
            "frames": n, "true_convergence_s": 4.0, "declared_convergence_s": 4.0,
            "false_convergence_frames": 0,
            "ate": {"location_cm": 2.5, "yaw_deg": 0.5, "frames": n - 160},
            "paper": {"location_cm": paper_cm, "yaw_deg": 0.5, "frames": cnt},
            "paper_success": paper_cm <= 30.0,
            "kidnaps": kidnap.map_or(vec![], |k| vec![json!({"at_s": k, "recovery_s": 5.0})]),
            "max_location_error_m": 3.0,
        },
        "global_hz": 4.0, "tracking_hz": 250.0, "average_hz": 180.0,
        "kidnap_times": kidnap.map_or(vec![], |k| vec![k]),
        "checks": [{"name": "converge_within_s", "limit": 5.0,
                    "value": if passed { 4.0 } else { 9.0 }, "passed": passed}],
        "passed": passed, "wall_s": 12.5, "timeline": timeline,
    })
}

fn paper_success(r: &Value) -> bool {
    r["metrics"]["paper_success"].as_bool().unwrap()
}

fn write_json(path: &Path, v: &Value) {
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(path, serde_json::to_string(v).unwrap()).unwrap();
}

/// A summary over `runs` (success rate from their paper-protocol success).
fn summary(scenario: &str, runs: &[Value]) -> Value {
    let ok = runs.iter().filter(|r| paper_success(r)).count();
    let passed = runs.iter().all(|r| r["passed"].as_bool().unwrap());
    json!({
        "scenario": scenario, "observation": "enm",
        "seeds": runs.iter().map(|r| r["seed"].clone()).collect::<Vec<_>>(),
        "paper_location_cm": null, "paper_yaw_deg": null,
        "ate_location_cm": {"mean": 2.5, "std": 0.0, "n": runs.len()},
        "ate_yaw_deg": {"mean": 0.5, "std": 0.0, "n": runs.len()},
        "convergence_s": {"mean": 4.0, "std": 0.0, "n": runs.len()},
        "success_rate": ok as f64 / runs.len() as f64,
        "pass_rate": if passed { 1.0 } else { 0.5 },
        "global_hz": null, "tracking_hz": null,
        "checks": [], "passed": passed,
    })
}

/// Writes a scenario's runs (and, if asked, its summary) under `root`.
fn write_scenario(root: &Path, scenario: &str, runs: &[Value], with_summary: bool) {
    let dir = root.join(scenario).join("enm");
    for r in runs {
        write_json(
            &dir.join(format!("seed-{}", r["seed"])).join("metrics.json"),
            r,
        );
    }
    if with_summary {
        write_json(&dir.join("summary.json"), &summary(scenario, runs));
    }
}

fn suite(root: &Path, scenarios: &[(&str, &[Value])], shard: &str, wall_s: f64) {
    let sums: Vec<Value> = scenarios.iter().map(|(s, r)| summary(s, r)).collect();
    let passed = sums.iter().all(|s| s["passed"].as_bool().unwrap());
    write_json(
        &root.join("suite.json"),
        &json!({"shard": shard, "scenarios": sums, "passed": passed, "wall_s": wall_s}),
    );
}

fn enmbench(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The `<svg ...>...</svg>` elements of an HTML text.
fn svgs(html: &str) -> Vec<&str> {
    let mut out = Vec::new();
    let mut rest = html;
    while let Some(i) = rest.find("<svg") {
        let j = rest[i..].find("</svg>").expect("unclosed svg") + i + 6;
        out.push(&rest[i..j]);
        rest = &rest[j..];
    }
    out
}

/// Points drawn in all `<polyline points="...">` of an SVG.
fn polyline_points(svg: &str) -> usize {
    svg.split("<polyline")
        .skip(1)
        .map(|p| {
            let a = p.find("points=\"").unwrap() + 8;
            let b = p[a..].find('"').unwrap() + a;
            p[a..b].split_whitespace().count()
        })
        .sum()
}

/// The table row of the suite table that names `scenario`.
fn suite_row<'a>(html: &'a str, scenario: &str) -> &'a str {
    let table_start = html.find("<table class=\"suite\">").unwrap();
    let table_end = html[table_start..].find("</table>").unwrap() + table_start;
    html[table_start..table_end]
        .split("<tr>")
        .find(|r| r.contains(&format!(">{scenario}</a>")))
        .unwrap_or_else(|| panic!("no suite row for {scenario}"))
}

fn two_seeds() -> Vec<Value> {
    // Seed 1 fine; seed 2 kidnapped at 20 s: 3 m for 5 s after 20 s puts
    // its paper RMSE far above 30 cm.
    vec![
        run_record("circle_kidnap", 1, None, true),
        run_record("circle_kidnap", 2, Some(20.0), false),
    ]
}

fn seven_seeds() -> Vec<Value> {
    (10..17)
        .map(|k| run_record("circle_many", k, None, true))
        .collect()
}

#[test]
fn report_is_one_self_contained_file_with_the_expected_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    let a = two_seeds();
    let b = seven_seeds();
    assert!(paper_success(&a[0]) && !paper_success(&a[1]));
    write_scenario(&res, "circle_kidnap", &a, true);
    write_scenario(&res, "circle_many", &b, false); // summary derived from runs
    let out = tmp.path().join("out").join("report.html");
    let o = enmbench(&["report", s(&res), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "stderr: {stderr}");
    assert!(stderr.contains("no summary.json"), "stderr: {stderr}");
    // One file, nothing else written next to it.
    let entries: Vec<_> = std::fs::read_dir(out.parent().unwrap()).unwrap().collect();
    assert_eq!(entries.len(), 1);
    let html = std::fs::read_to_string(&out).unwrap();
    for bad in [
        "src=\"http",
        "<link",
        "<script",
        "href=\"http",
        "url(",
        "@import",
    ] {
        assert!(!html.contains(bad), "external reference `{bad}`");
    }
    // circle_kidnap (2 runs): 2 trajectories + error + particles/Hz;
    // circle_many (7 runs, above the per-run limit): 1 + 1 + 1.
    let plots = svgs(&html);
    assert_eq!(plots.len(), 4 + 3);
    assert_eq!(html.matches("<svg").count(), 7);
    // Success rates: 1 of 2, and 7 of 7 (computed from the runs).
    let ra = suite_row(&html, "circle_kidnap");
    assert!(ra.contains("50% (1/2)"), "{ra}");
    assert!(
        ra.contains("FAIL") && ra.contains("seed 2: converge_within_s"),
        "{ra}"
    );
    let rb = suite_row(&html, "circle_many");
    assert!(rb.contains("100% (7/7)") && rb.contains("PASS"), "{rb}");
    // Trajectory plots draw the world (box_room: walls and one box) and the
    // kidnap landing; the error plot marks the kidnap and the 0.3 m bound.
    assert!(plots[0].contains("<polygon"), "world outline missing");
    assert!(plots[1].contains("kidnap landing"));
    assert!(plots[2].contains("kidnap") && plots[2].contains("convergence bound 0.3 m"));
    // Decimation: the 7 x 1600 scans of circle_many are cut to about 1500
    // points per plot (plus axes, legend and the dashed bound).
    let raw = 7 * (DURATION_S * SCAN_HZ) as usize;
    for p in &plots[4..] {
        let n = polyline_points(p);
        assert!(n > 700 && n < 1900, "{n} points of {raw}");
    }
    assert!(html.contains("What the metrics mean"));
    assert!(html.len() < 3_000_000, "report is {} bytes", html.len());
}

#[test]
fn bad_files_are_skipped_with_a_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    write_scenario(&res, "circle_kidnap", &two_seeds(), true);
    write_json(
        &res.join("circle_kidnap/enm/seed-9/metrics.json"),
        &json!({"not": "a record"}),
    );
    let out = tmp.path().join("r.html");
    let o = enmbench(&["report", s(&res), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("skipped") && stderr.contains("seed-9"),
        "{stderr}"
    );
    let html = std::fs::read_to_string(&out).unwrap();
    assert_eq!(svgs(&html).len(), 4);
    assert!(html.contains("Warnings"));
}

#[test]
fn corrupt_metrics_files_are_each_named_with_the_reason_and_the_rest_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    write_scenario(&res, "circle_kidnap", &two_seeds(), true);
    let seed_dir = |k: u64| res.join(format!("circle_kidnap/enm/seed-{k}"));
    let full = serde_json::to_string(&run_record("circle_kidnap", 20, None, true)).unwrap();
    let write = |k: u64, bytes: &[u8]| {
        std::fs::create_dir_all(seed_dir(k)).unwrap();
        std::fs::write(seed_dir(k).join("metrics.json"), bytes).unwrap();
    };
    // Cut in the middle, not UTF-8, and a directory in place of the file.
    write(20, &full.as_bytes()[..full.len() / 2]);
    write(21, &[0xff, 0xfe, 0x00]);
    std::fs::create_dir_all(seed_dir(22).join("metrics.json")).unwrap();
    // Parses, but its values are nonsense.
    let edited = |k: u64, edit: &dyn Fn(&mut Value)| {
        let mut r = run_record("circle_kidnap", k, None, true);
        edit(&mut r);
        write(k, serde_json::to_string(&r).unwrap().as_bytes());
    };
    edited(23, &|r| r["timeline"] = json!([]));
    edited(24, &|r| r["timeline"][7]["est"] = json!([1e300, 2.0, 0.0]));
    edited(25, &|r| r["duration_s"] = json!(-3.0));
    edited(26, &|r| r["timeline"][9]["t"] = json!(-1.0));
    let out = tmp.path().join("r.html");
    let o = enmbench(&["report", s(&res), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    for (k, reason) in [
        (20, "EOF"),
        (21, "UTF-8"),
        (22, "directory"),
        (23, "timeline is empty"),
        (24, "estimate"),
        (25, "duration_s"),
        (26, "timeline point 10"),
    ] {
        let name = format!("seed-{k}/metrics.json");
        let line = stderr
            .lines()
            .find(|l| l.contains(&name))
            .unwrap_or_else(|| panic!("no warning names {name}:\n{stderr}"));
        assert!(
            line.starts_with("warning: skipped") && line.contains(reason),
            "expected `{reason}` in: {line}"
        );
    }
    // The two good runs are still reported.
    let html = std::fs::read_to_string(&out).unwrap();
    assert_eq!(svgs(&html).len(), 4);
    assert!(stdout_of(&o).contains("2 run(s)"), "{}", stdout_of(&o));
}

fn stdout_of(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn empty_or_missing_directories_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(empty.join("some/dir")).unwrap();
    let out = tmp.path().join("r.html");
    let o = enmbench(&["report", s(&empty), "--out", s(&out)]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("no results in") && e.contains("metrics.json"),
        "{e}"
    );
    assert!(!out.exists());

    let o = enmbench(&["report", s(&tmp.path().join("nope")), "--out", s(&out)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("does not exist"));

    let o = enmbench(&["report", "--out", s(&out)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("give a results directory"));
}

#[test]
fn merge_joins_shards_and_refuses_duplicates() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (two_seeds(), seven_seeds());
    let shard1 = tmp.path().join("shard1");
    let shard2 = tmp.path().join("shard2");
    write_scenario(&shard1, "circle_kidnap", &a, true);
    suite(&shard1, &[("circle_kidnap", &a)], "1/2", 10.5);
    write_scenario(&shard2, "circle_many", &b, true);
    suite(&shard2, &[("circle_many", &b)], "2/2", 20.25);
    std::fs::write(shard2.join("junit.xml"), "<testsuites/>").unwrap();

    let merged = tmp.path().join("merged");
    let o = enmbench(&[
        "report",
        "merge",
        s(&shard1),
        s(&shard2),
        "--out",
        s(&merged),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Union of the trees: every file of every shard is in the output.
    for (shard, scen, seeds) in [
        (&shard1, "circle_kidnap", vec![1u64, 2]),
        (&shard2, "circle_many", (10..17).collect()),
    ] {
        for k in seeds {
            let rel = format!("{scen}/enm/seed-{k}/metrics.json");
            assert_eq!(
                std::fs::read(merged.join(&rel)).unwrap(),
                std::fs::read(shard.join(&rel)).unwrap()
            );
        }
        assert!(merged.join(scen).join("enm/summary.json").is_file());
    }
    assert!(merged.join("junit.xml").is_file());
    let suite: Value =
        serde_json::from_str(&std::fs::read_to_string(merged.join("suite.json")).unwrap()).unwrap();
    let names: Vec<&str> = suite["scenarios"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["scenario"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["circle_kidnap", "circle_many"]);
    assert!(suite["shard"].is_null());
    // circle_kidnap failed, so the merged suite fails.
    assert_eq!(suite["passed"], json!(false));
    assert!((suite["wall_s"].as_f64().unwrap() - 30.75).abs() < 1e-12);
    // The merged directory reports like any other.
    let html = tmp.path().join("m.html");
    let o = enmbench(&["report", s(&merged), "--out", s(&html)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(svgs(&std::fs::read_to_string(&html).unwrap()).len(), 7);

    // A scenario in two shards ran twice: refused, nothing written.
    let shard3 = tmp.path().join("shard3");
    write_scenario(&shard3, "circle_kidnap", &a[..1], true);
    let out2 = tmp.path().join("merged2");
    let o = enmbench(&["report", "merge", s(&shard1), s(&shard3), "--out", s(&out2)]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("ran twice") && e.contains("circle_kidnap"),
        "{e}"
    );
    assert!(!out2.exists());

    // Missing input, and an output that already holds results.
    let o = enmbench(&[
        "report",
        "merge",
        s(&shard1),
        s(&tmp.path().join("missing")),
        "--out",
        s(&out2),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("does not exist"));
    let o = enmbench(&["report", "merge", s(&shard1), "--out", s(&merged)]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an empty directory"));
}

/// A `StressResult` point (the layout of `src/scenario/record.rs`).
fn stress_point(particles: usize, rate: f64, success: f64, conv: Option<f64>) -> Value {
    let ms = |m: f64| json!({"mean": m, "std": 0.3, "n": 2});
    json!({
        "particles": particles, "kidnap_rate_per_m": rate, "success_rate": success,
        "convergence_s": conv.map(ms), "converged_rate": 1.0, "kidnaps": 0,
        "recovered_rate": null, "recovery_s": null,
        "global_hz": ms(400_000.0 / particles as f64), "tracking_hz": ms(250.0),
        "average_hz": ms(180.0), "seeds": [1, 2],
    })
}

#[test]
fn stress_sweep_gets_its_plot_and_one_section_per_setting() {
    // `enmbench stress` writes stress.json and one results tree per setting,
    // all with the same scenario name.
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("stress");
    let mut points = Vec::new();
    for (rate, dir) in [(0.0, "k0"), (0.05, "k0.05")] {
        for (j, n) in [5000usize, 80000].into_iter().enumerate() {
            let success = if j == 1 { 1.0 } else { 0.5 };
            points.push(stress_point(n, rate, success, Some(6.0 - 2.0 * j as f64)));
            let runs = vec![run_record("circle_kidnap", 1, None, true)];
            write_scenario(
                &res.join(format!("p{n}-{dir}")),
                "circle_kidnap",
                &runs,
                true,
            );
        }
    }
    write_json(
        &res.join("stress.json"),
        &json!({"scenario": "circle_kidnap", "observation": "enm", "points": points, "wall_s": 3.0}),
    );
    let out = tmp.path().join("r.html");
    let o = enmbench(&["report", s(&res), "--out", s(&out)]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        !stderr.contains("twice"),
        "settings must not be mixed: {stderr}"
    );
    let html = std::fs::read_to_string(&out).unwrap();
    let plots = svgs(&html);
    // 1 stress plot + 4 settings x (trajectory + error + particles/Hz).
    assert_eq!(plots.len(), 1 + 4 * 3);
    let stress = plots[0];
    assert!(stress.contains("no kidnaps") && stress.contains("kidnap rate 0.05 /m"));
    assert!(html.contains("Stress sweep"));
    for setting in ["p5000-k0", "p80000-k0.05"] {
        assert!(html.contains(&format!("[{setting}]")), "{setting}");
    }
    // The stress table gives each setting's success rate.
    assert_eq!(html.matches("50% (1/2)").count(), 2);
    assert_eq!(html.matches("100% (2/2)").count(), 2);
}

#[test]
fn report_replaces_its_output_in_one_piece_through_a_symlink() {
    use std::io::Read;
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    write_scenario(&res, "circle_kidnap", &two_seeds(), true);
    let target = tmp.path().join("target.html");
    std::fs::write(&target, "old report").unwrap();
    let link = tmp.path().join("link.html");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    // A reader that opened the old report keeps reading it whole: the new one is written
    // beside it and renamed into place, never truncated and rewritten in place.
    let mut reader = std::fs::File::open(&target).unwrap();
    let o = enmbench(&["report", s(&res), "--out", s(&link)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut old = String::new();
    reader.read_to_string(&mut old).unwrap();
    assert!(old == "old report", "the old report was rewritten in place");
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    assert!(std::fs::read_to_string(&target).unwrap().contains("<svg"));
    let temps: Vec<_> = std::fs::read_dir(tmp.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .collect();
    assert!(temps.is_empty(), "{temps:?}");
}

#[test]
fn report_may_go_inside_the_results_but_never_over_a_results_file() {
    let tmp = tempfile::tempdir().unwrap();
    let res = tmp.path().join("results");
    write_scenario(&res, "circle_kidnap", &two_seeds(), true);
    let inside = res.join("report.html");
    let o = enmbench(&["report", s(&res), "--out", s(&inside)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(std::fs::read_to_string(&inside).unwrap().contains("<svg"));
    let summary = walk_json(&res).expect("a results file");
    let before = std::fs::read(&summary).unwrap();
    let o = enmbench(&["report", s(&res), "--out", s(&summary)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("a results file"));
    assert_eq!(std::fs::read(&summary).unwrap(), before);
}

/// The first `.json` file found under `dir`.
fn walk_json(dir: &Path) -> Option<std::path::PathBuf> {
    for e in std::fs::read_dir(dir).ok()?.flatten() {
        let p = e.path();
        if p.is_dir() {
            if let Some(f) = walk_json(&p) {
                return Some(f);
            }
        } else if p.extension().is_some_and(|x| x == "json") {
            return Some(p);
        }
    }
    None
}
