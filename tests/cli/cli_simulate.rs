//! End-to-end tests of `enmbench simulate`, `export` and `world` as a user
//! runs them.

use logio::msg::{LaserScan, MarkerArray, OccupancyGrid, Odometry, TFMessage};
use logio::{BagReader, EnmDataset};
use std::path::Path;
use std::process::{Command, Output};

use crate::common;
use common::{enmbench, stderr};

/// Fails unless the command exited with the error code (1), not a panic (101).
fn assert_clean_error(o: &Output, needle: &str) {
    assert_eq!(o.status.code(), Some(1), "stderr: {}", stderr(o));
    let e = stderr(o);
    assert!(e.contains("error:"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(
        e.to_lowercase().contains(&needle.to_lowercase()),
        "expected '{needle}' in: {e}"
    );
}

/// `simulate` of `world` for `duration` seconds into `out`, with `extra` arguments.
fn simulate_cmd(world: &str, duration: &str, out: &str, extra: &[&str]) -> Output {
    let mut args = vec!["simulate", "--world", world];
    args.extend_from_slice(extra);
    args.extend(["--duration", duration, "--out", out]);
    enmbench(&args)
}

fn simulate(dir: &Path, name: &str, seed: u64, duration: &str) -> std::path::PathBuf {
    let out = dir.join(name);
    let seed = seed.to_string();
    let o = simulate_cmd(
        "box_room",
        duration,
        out.to_str().unwrap(),
        &["--seed", &seed],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

#[test]
fn same_seed_gives_identical_bytes_and_another_seed_differs() {
    let dir = tempfile::tempdir().unwrap();
    let a = simulate(dir.path(), "a.mcap", 7, "5");
    let b = simulate(dir.path(), "b.mcap", 7, "5");
    let c = simulate(dir.path(), "c.mcap", 8, "5");
    let (a, b, c) = (
        std::fs::read(a).unwrap(),
        std::fs::read(b).unwrap(),
        std::fs::read(c).unwrap(),
    );
    assert_eq!(a, b, "same seed must give the same bytes");
    assert_ne!(a, c, "another seed must change the noise");
}

/// box_room is a 6 x 4 m room with 0.1 m walls and a 0.3 m margin around it: the
/// corners of the grid lie outside (unknown), the room's centre is free, and the
/// walls the robot sees stay occupied, as in a map_server map.
fn check_map_marks_unseen_space_unknown(m: &OccupancyGrid) {
    let (w, h) = (m.info.width as usize, m.info.height as usize);
    let res = m.info.resolution as f64;
    let cell = |x: f64, y: f64| {
        let i = ((x - m.info.origin.position.x) / res) as usize;
        let j = ((y - m.info.origin.position.y) / res) as usize;
        m.data[j * w + i]
    };
    assert_eq!(m.data[0], -1, "outside the building is unknown");
    assert_eq!(m.data[w * h - 1], -1);
    assert_eq!(cell(3.0, 2.0), 0, "inside the room is free");
    assert!(m.data.contains(&100));
    let unknown = m.data.iter().filter(|&&v| v == -1).count();
    assert!(
        unknown > w * h / 10,
        "only {unknown} of {} cells unknown",
        w * h
    );
}

#[test]
fn recording_decodes_and_has_every_topic_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let path = simulate(dir.path(), "run.mcap", 1, "4");
    let bag = BagReader::open(&path).unwrap();
    assert!(!bag.is_partial());
    for (topic, ty) in [
        ("/scan", "sensor_msgs/msg/LaserScan"),
        ("/odom", "nav_msgs/msg/Odometry"),
        ("/ground_truth", "nav_msgs/msg/Odometry"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/tf_static", "tf2_msgs/msg/TFMessage"),
        ("/map", "nav_msgs/msg/OccupancyGrid"),
        ("/world", "visualization_msgs/msg/MarkerArray"),
    ] {
        bag.require_topic(topic, Some(ty)).unwrap();
    }
    // Decode every message.
    let mut counts = std::collections::BTreeMap::new();
    for raw in bag.messages().unwrap() {
        let raw = raw.unwrap();
        match raw.topic() {
            "/scan" => {
                let s: LaserScan = raw.decode().unwrap();
                assert_eq!(s.ranges.len(), 1081);
                assert!(s.time_increment > 0.0);
                assert_eq!(s.header.frame_id, "laser");
            }
            "/odom" | "/ground_truth" => {
                let _: Odometry = raw.decode().unwrap();
            }
            "/tf" | "/tf_static" => {
                let m: TFMessage = raw.decode().unwrap();
                // map -> odom belongs to the localizer under test; the truth has its own frame.
                for t in &m.transforms {
                    let edge = (t.header.frame_id.as_str(), t.child_frame_id.as_str());
                    assert_ne!(edge, ("map", "odom"));
                    if edge.0 == "map" {
                        assert_eq!(edge.1, "base_link_ground_truth");
                    }
                }
            }
            "/map" => {
                let m: OccupancyGrid = raw.decode().unwrap();
                check_map_marks_unseen_space_unknown(&m);
            }
            "/world" => {
                let m: MarkerArray = raw.decode().unwrap();
                assert!(!m.markers[0].points.is_empty());
            }
            "/enmbench/events" => {
                // One header event: the simulation's world and seed, no scenario.
                let m: logio::msg::StringMsg = raw.decode().unwrap();
                let v: serde_json::Value = serde_json::from_str(&m.data).unwrap();
                assert_eq!(v["event"], "header", "{v}");
                assert_eq!(
                    (v["world"].as_str(), v["seed"].as_u64()),
                    (Some("box_room"), Some(1))
                );
                assert_eq!(v["scenario"], serde_json::Value::Null);
                assert_eq!(raw.log_time_ns, 0);
            }
            other => panic!("unexpected topic {other}"),
        }
        *counts.entry(raw.topic().to_string()).or_insert(0u32) += 1;
    }
    // 4 s at 40 Hz scans and 50 Hz odometry.
    assert_eq!(counts["/scan"], 160);
    assert_eq!(counts["/odom"], 201);
    assert_eq!(counts["/enmbench/events"], 1);
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run.summary.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(summary["scans"], 160);
    assert!(summary["x_real_time"].as_f64().unwrap() > 0.0);
    assert_eq!(summary["collisions"], 0);
}

#[test]
fn export_writes_tum_and_enm_json() {
    let dir = tempfile::tempdir().unwrap();
    let path = simulate(dir.path(), "run.mcap", 2, "3");
    let tum = dir.path().join("gt.tum");
    let o = enmbench(&[
        "export",
        "--input",
        path.to_str().unwrap(),
        "--format",
        "tum",
        "--topic",
        "/ground_truth",
        "--out",
        tum.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let poses = logio::tum::load_tum(&tum).unwrap();
    assert!(poses.len() > 150, "{}", poses.len());
    let json = dir.path().join("run.json");
    let o = enmbench(&[
        "export",
        "--input",
        path.to_str().unwrap(),
        "--format",
        "enm-json",
        "--out",
        json.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let data = EnmDataset::load(&json).unwrap();
    assert_eq!(data.num_beams, 1081);
    assert_eq!(data.scans.len(), 120);
    // pose_gt is the laser pose: it sits at the mount offset ahead of the base.
    let base = &poses[0];
    let (bx, by, _) = base.to_planar();
    let l = data.scans[0].pose_gt;
    let d = (l[0] - bx).hypot(l[1] - by);
    assert!(d > 0.05 && d < 0.5, "laser offset {d}");
}

#[test]
fn world_renders_and_lists() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("w.png");
    let o = enmbench(&["world", "similar_offices", "--png", png.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let img = image::open(&png).unwrap();
    assert!(img.width() > 100 && img.height() > 50);
    let o = enmbench(&["world", "--list"]);
    let list = String::from_utf8_lossy(&o.stdout).into_owned();
    for w in [
        "box_room",
        "similar_offices",
        "long_corridor",
        "inhouse",
        "ros_map",
    ] {
        assert!(list.contains(w), "{list}");
    }
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    let out = out.to_str().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\n[[walls]\npoints = 3\n").unwrap();
    // A route through a wall: box_room is 6 x 4 m, go far outside it.
    let route = dir.path().join("route.toml");
    std::fs::write(&route, "waypoints = [[1.0, 1.0], [20.0, 1.0]]\n").unwrap();
    let route_args = ["--route", route.to_str().unwrap()];
    // (world, duration, output, extra arguments, what the error names)
    let cases: &[(&str, &str, &str, &[&str], &str)] = &[
        // Unknown world name.
        ("no_such_world", "1", out, &[], "no_such_world"),
        // Malformed TOML.
        (bad.to_str().unwrap(), "1", out, &[], "bad.toml"),
        // Zero and negative durations.
        ("box_room", "0", out, &[], "duration"),
        ("box_room", "-3", out, &[], "duration"),
        ("box_room", "nan", out, &[], "duration"),
        ("box_room", "1", out, &route_args, "wall"),
        // Unwritable output path.
        (
            "box_room",
            "1",
            "/nonexistent-dir/sub/x.mcap",
            &[],
            "nonexistent-dir",
        ),
    ];
    for &(world, duration, to, extra, needle) in cases {
        let o = simulate_cmd(world, duration, to, extra);
        assert_clean_error(&o, needle);
    }
    assert!(!Path::new(out).exists(), "no output after failures");
}

#[test]
fn a_write_error_during_the_run_is_a_clean_error() {
    // The bag is written on a thread of its own: a device that takes no
    // bytes must still stop the run with the writer's error, not a panic
    // or a hang (one simulated hour would take tens of seconds).
    if !Path::new("/dev/full").exists() {
        return;
    }
    let o = simulate_cmd("inhouse", "3600", "/dev/full", &[]);
    assert_clean_error(&o, "no space left on device");
}

#[test]
fn failed_run_keeps_an_existing_output() {
    let dir = tempfile::tempdir().unwrap();
    let good = simulate(dir.path(), "keep.mcap", 3, "2");
    let before = std::fs::read(&good).unwrap();
    let o = simulate_cmd("no_such_world", "1", good.to_str().unwrap(), &[]);
    assert_clean_error(&o, "no_such_world");
    assert_eq!(std::fs::read(&good).unwrap(), before);
}

/// An independent ROS 2 MCAP reader (PyPI `mcap-ros2-support`, installed by
/// `.ci/run`) decodes every message of a simulated run.
#[test]
fn independent_reader_decodes_a_simulated_run() {
    let have = Command::new("python3")
        .args(["-c", "import mcap_ros2"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install mcap-ros2-support (see .ci/run)"
        );
        eprintln!("skipping: python3 -c 'import mcap_ros2' failed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = simulate(dir.path(), "run.mcap", 4, "2");
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tools/check_mcap.py");
    let o = Command::new("python3")
        .arg(script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("/scan") && text.contains("/world"), "{text}");
}
