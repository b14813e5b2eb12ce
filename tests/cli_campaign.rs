//! `enmbench campaign`: a small campaign (two generated worlds, one seed,
//! a quick training recipe, few particles) writes its worlds, scenarios,
//! runs and aggregate, resumes without running again, and splits by shard.

mod common;

use common::{enmbench, s, text};
use std::process::Command;

fn campaign(
    out: &std::path::Path,
    cache: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    let mut args = vec![
        "campaign",
        "--family",
        "offices",
        "--worlds",
        "2",
        "--seeds",
        "1",
        "--particles",
        "4000",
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
    let o = campaign(&out, &cache, &[]);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["campaign.csv", "campaign.json", "campaign.svg"] {
        assert!(out.join(f).is_file(), "{f} missing: {}", text(&o));
    }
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
    let o = campaign(&out, &cache, &[]);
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
    let o = campaign(&out, &cache, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(stdout.matches("done before, kept").count(), 1, "{stdout}");
    assert!(common::read_json(&metrics)["seed"].is_u64());

    // Shard 2 of 2 holds the second world only.
    let shard = dir.path().join("shard");
    let o = campaign(&shard, &cache, &["--shard", "2/2"]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = std::fs::read_to_string(shard.join("campaign.csv")).unwrap();
    assert_eq!(csv.lines().skip(1).collect::<Vec<_>>().len(), 1, "{csv}");
    assert!(csv.contains("offices_1,enm,"), "{csv}");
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
        "kidnap",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!out.exists());
}
