//! `enmbench soak` from the command line: a short tracking soak in the box
//! room on a tiny model passes and writes its JSON; a filter started off the
//! truth (recovery off) fails it for lost track; bad input gets a clear
//! error. The model is trained here from a short mapping run (a few seconds)
//! so the test does not depend on the scenario cache.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Output;

use crate::common;
use common::{enmbench, read_json, s, simulate_box_room_args, text};

/// A tiny box-room ENM: 30 s of the mapping tour, 100 training iterations.
fn tiny_model(dir: &Path) -> PathBuf {
    let mcap = dir.join("map.mcap");
    let model = dir.join("box.enm.safetensors");
    let o = enmbench(&simulate_box_room_args(&mcap, "30"));
    assert!(o.status.success(), "{}", text(&o));
    let o = enmbench(&[
        "train",
        "--input",
        s(&mcap),
        "--out",
        s(&model),
        "--iterations",
        "100",
        "--frame-step",
        "10",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    model
}

/// A soak of 0.01 h (36 s) in `box_room` with `extra` arguments, its summary into `out`.
fn short_box_room_soak(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["soak", "--world", "box_room", "--hours", "0.01"];
    args.extend_from_slice(extra);
    args.extend(["--out", s(out)]);
    enmbench(&args)
}

#[test]
fn a_short_box_room_soak_tracks_with_flat_memory_and_writes_its_summary() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let out = dir.path().join("soak.json");
    let o = short_box_room_soak(
        &out,
        &["--model", s(&model), "--sample-s", "6", "--warmup-s", "12"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("RSS MiB")
            && stdout.contains("x real time")
            && stdout.contains("PASS soak"),
        "{stdout}"
    );

    let j = read_json(&out);
    assert_eq!(j["world"], "box_room");
    assert_eq!(j["scenario"], "box_room_global");
    assert_eq!(j["passed"], true);
    assert_eq!(j["stopped_early"], false);
    assert!(
        (j["simulated_s"].as_f64().unwrap() - 36.0).abs() < 0.1,
        "{j}"
    );
    // 40 Hz scans, each scored.
    let frames = j["frames"].as_u64().unwrap();
    assert!((1400..=1441).contains(&frames), "{frames}");
    let ate = j["ate_cm"].as_f64().unwrap();
    assert!(ate > 0.0 && ate < 30.0, "ATE {ate} cm");
    assert!(j["max_error_m"].as_f64().unwrap() < 1.0);
    assert_eq!(j["lost_track_at_s"], Value::Null);
    assert!(j["real_time_factor"].as_f64().unwrap() > 0.0);
    assert!(j["wall_s"].as_f64().unwrap() > 0.0);
    // The mapping tour (about 20 s in the box room) ended and was driven again.
    assert!(j["route_restarts"].as_u64().unwrap() >= 1, "{j}");
    // One sample at 0 s and every 6 s to 30 s, and one at the end (36 s).
    let samples = j["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 7, "{samples:?}");
    assert_eq!(samples[0]["sim_s"].as_f64(), Some(0.0));
    for k in [
        "wall_s",
        "error_m",
        "yaw_error_deg",
        "particles",
        "lost",
        "reexpansions",
    ] {
        assert!(!samples[3][k].is_null(), "sample field {k}: {}", samples[3]);
    }
    let names: Vec<&str> = j["checks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    if cfg!(target_os = "linux") {
        assert_eq!(j["memory_source"], "/proc/self/status");
        let start = j["rss_start_mib"].as_f64().unwrap();
        let peak = j["peak_rss_end_mib"].as_f64().unwrap();
        let warm = j["peak_rss_after_warmup_mib"].as_f64().unwrap();
        assert!(start > 1.0 && peak >= warm && warm > 1.0, "{j}");
        assert!(samples[3]["rss_mib"].as_f64().unwrap() > 1.0);
        assert_eq!(names, ["longest_above_1m_s", "peak_rss_growth_mib"]);
    }
}

#[test]
fn a_filter_started_off_the_truth_without_recovery_fails_the_soak_for_lost_track() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    // The box-room scenario's settings, but recovery off and the tiny model
    // (its path relative to the scenario file).
    let name = model.file_name().unwrap().to_str().unwrap();
    let sc = dir.path().join("no_recovery.toml");
    std::fs::write(
        &sc,
        format!(
            "world = \"box_room\"\nduration_s = 10.0\nseeds = 1\n[mapping]\nmodel = \"{name}\"\n\
             [robot]\nroute = \"mapping\"\n\
             [localizer]\nparticles = 300\ntracking_particles = 300\nrecovery = false\n"
        ),
    )
    .unwrap();
    let out = dir.path().join("soak.json");
    let o = short_box_room_soak(&out, &["--scenario", s(&sc), "--initial-offset", "2,0,0"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("lost track") && err.contains("1 m for more than 2 s"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // The summary is written anyway, and says where it stopped.
    let j = read_json(&out);
    assert_eq!(j["passed"], false);
    assert_eq!(j["stopped_early"], true);
    assert_eq!(j["model"], s(&model));
    let lost_at = j["lost_track_at_s"].as_f64().unwrap();
    assert!(lost_at < 1.0, "{lost_at}");
    let ran = j["simulated_s"].as_f64().unwrap();
    assert!(ran > 2.0 && ran < 5.0, "{ran}");
}

#[test]
fn bad_soak_arguments_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("soak.json");
    let cases: [(&[&str], &str); 5] = [
        (&["--hours", "0"], "--hours must be a positive number"),
        (&["--hours", "-1"], "--hours must be a positive number"),
        (&["--initial-offset", "1,2"], "--initial-offset takes three"),
        (&["--world", "no_such_world"], "no_such_world"),
        (
            &["--world", "ros_map"],
            "no shipped scenario runs in world ros_map",
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec!["soak", "--out", s(&out)];
        args.extend_from_slice(extra);
        let o = enmbench(&args);
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{extra:?}: {e}");
        assert!(e.contains(needle), "{extra:?}: expected '{needle}' in {e}");
        assert!(!e.contains("panicked"), "{e}");
        assert!(!out.exists(), "no summary for rejected input");
    }
}
