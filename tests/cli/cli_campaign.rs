//! `enmbench campaign`: a small campaign (two generated worlds, one seed,
//! a quick training recipe, few particles) writes its worlds, scenarios,
//! runs, aggregate and page, resumes without running again, splits by
//! shard and merges again; a kidnap campaign carries the robot to the most
//! similar pose.

use crate::common;

use common::{enmbench, s, text};
use std::process::Command;

/// A quick campaign over the first `worlds` offices worlds.
fn campaign(
    out: &std::path::Path,
    cache: &std::path::Path,
    worlds: &str,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "campaign",
        "--family",
        "offices",
        "--worlds",
        worlds,
        "--seeds",
        "1",
        "--particles",
        "2000",
        "--quick",
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(&args)
        .env("ENMBENCH_CACHE", cache)
        .output()
        .expect("run enmbench")
}

#[test]
fn a_small_campaign_runs_resumes_and_shards() {
    let dir = tempfile::tempdir().unwrap();
    let (out, cache) = (dir.path().join("camp"), dir.path().join("cache"));
    let o = campaign(&out, &cache, "2", &[]);
    assert!(o.status.success(), "{}", text(&o));
    for f in [
        "campaign.csv",
        "campaign.json",
        "campaign.svg",
        "campaign.html",
    ] {
        assert!(out.join(f).is_file(), "{f} missing: {}", text(&o));
    }
    // The page shows the curves and the worst worlds, each with the
    // trajectories over its world and the command that reruns it.
    let html = std::fs::read_to_string(out.join("campaign.html")).unwrap();
    assert!(html.contains("Worst worlds"), "{html}");
    assert_eq!(html.matches("<h3>").count(), 2, "{html}");
    assert!(html.matches("<svg").count() >= 3, "{html}");
    assert!(html.contains("enmbench run "), "{html}");
    assert!(!html.contains("No picture"), "{html}");
    let csv = std::fs::read_to_string(out.join("campaign.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows[0].starts_with("offices_0,enm,") && rows[1].starts_with("offices_1,enm,"));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("campaign.json")).unwrap()).unwrap();
    let worlds = json["worlds"].as_array().unwrap();
    assert_eq!(worlds.len(), 2);
    // Each world's ambiguity is the one its world file's [meta] records.
    for w in worlds {
        let file = std::fs::read_to_string(w["world_file"].as_str().unwrap()).unwrap();
        let meta = &file.parse::<toml::Table>().unwrap()["meta"];
        let places = w["ambiguity"].as_u64().unwrap();
        assert_eq!(
            meta["ambiguity_places"].as_integer(),
            Some(places as i64),
            "{file}"
        );
        assert_eq!(meta["family"].as_str(), Some("offices"));
    }
    assert!(
        std::fs::read_to_string(out.join("campaign.svg"))
            .unwrap()
            .contains("<svg")
    );
    let metrics = out.join("runs/offices_0/enm/seed-0/metrics.json");
    let before = std::fs::metadata(&metrics).unwrap().modified().unwrap();

    // Again: both runs are kept, nothing runs, the aggregate is the same.
    let o = campaign(&out, &cache, "2", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("done before, kept").count(), 2, "{stdout}");
    assert_eq!(
        std::fs::metadata(&metrics).unwrap().modified().unwrap(),
        before
    );
    assert_eq!(
        std::fs::read_to_string(out.join("campaign.csv")).unwrap(),
        csv
    );

    // A damaged record is not kept: that scenario runs again.
    std::fs::write(&metrics, "{\"scenario\": ").unwrap();
    let o = campaign(&out, &cache, "2", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("done before, kept").count(), 1, "{stdout}");
    assert!(common::read_json(&metrics)["seed"].is_u64());

    // Shard 2 of 2 holds the second world only; shard 1 (here copied from
    // the whole campaign, as a finished shard would be) the first. Merged,
    // they give the whole campaign's aggregate.
    let shard = |k: usize| dir.path().join(format!("shard{k}"));
    let o = campaign(&shard(2), &cache, "2", &["--shard", "2/2"]);
    assert!(o.status.success(), "{}", text(&o));
    let part = std::fs::read_to_string(shard(2).join("campaign.csv")).unwrap();
    assert_eq!(part.lines().skip(1).collect::<Vec<_>>().len(), 1, "{part}");
    assert!(part.contains("offices_1,enm,"), "{part}");
    copy_dir(&out, &shard(1));
    std::fs::remove_dir_all(shard(1).join("runs/offices_1")).unwrap();
    std::fs::remove_file(shard(1).join("worlds/offices_1.toml")).unwrap();
    std::fs::remove_file(shard(1).join("scenarios/offices_1.toml")).unwrap();
    let mut json = common::read_json(&shard(1).join("campaign.json"));
    json["worlds"].as_array_mut().unwrap().truncate(1);
    std::fs::write(shard(1).join("campaign.json"), json.to_string()).unwrap();
    let merged = dir.path().join("merged");
    let o = enmbench(&[
        "report",
        "merge",
        s(&shard(1)),
        s(&shard(2)),
        "--out",
        s(&merged),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        std::fs::read_to_string(merged.join("campaign.csv")).unwrap(),
        csv
    );
    assert!(merged.join("campaign.html").is_file());
    // The merged directory stands alone: its scenarios name its own worlds.
    let o = campaign(&merged, &cache, "2", &[]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("done before, kept").count(), 2, "{stdout}");
    // A shard merged twice is refused, and nothing is written.
    let again = dir.path().join("again");
    let o = enmbench(&[
        "report",
        "merge",
        s(&shard(2)),
        s(&shard(2)),
        "--out",
        s(&again),
    ]);
    common::assert_refused(&o, "offices_1");
    assert!(!again.exists());

    // A kidnap campaign: known start, then carried to the most similar pose.
    let kid = dir.path().join("kidnap");
    let o = campaign(&kid, &cache, "1", &["--scenario", "kidnap"]);
    assert!(o.status.success(), "{}", text(&o));
    let scenario = std::fs::read_to_string(kid.join("scenarios/offices_0.toml")).unwrap();
    assert!(scenario.contains("to = \"look-alike\""), "{scenario}");
    let record = common::read_json(&kid.join("runs/offices_0/enm/seed-0/metrics.json"));
    let times = record["kidnap_times"].as_array().unwrap();
    assert_eq!(times.len(), 1, "{record}");
    // The ground truth jumps at the kidnap, further than the look-alike
    // search's own neighbourhood (1.5 m).
    let jump = max_ground_truth_step(&record["timeline"]);
    assert!(jump > 1.5, "largest ground-truth step {jump} m");
    let json = common::read_json(&kid.join("campaign.json"));
    assert_eq!(json["campaign"]["scenario"], "kidnap", "{json}");
}

/// The largest step of the ground truth between two timeline points, metres.
fn max_ground_truth_step(timeline: &serde_json::Value) -> f64 {
    let gt: Vec<(f64, f64)> = timeline
        .as_array()
        .unwrap()
        .iter()
        .map(|p| (p["gt"][0].as_f64().unwrap(), p["gt"][1].as_f64().unwrap()))
        .collect();
    gt.windows(2)
        .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
        .fold(0.0, f64::max)
}

/// Copies the directory tree `from` to `to`.
fn copy_dir(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

#[test]
fn a_bad_campaign_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("camp");
    let o = enmbench(&[
        "campaign",
        "--family",
        "offices",
        "--worlds",
        "0",
        "--out",
        s(&out),
    ]);
    common::assert_refused(&o, "--worlds");
    let o = enmbench(&[
        "campaign",
        "--family",
        "offices",
        "--scenario",
        "wander",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!out.exists());
}
