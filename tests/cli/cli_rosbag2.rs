//! rosbag2 bags on the command line: `simulate` and `localize` write a rosbag2 directory for an
//! `--out` not ending in `.mcap`; `localize --input` reads `.db3` files and rosbag2 directories
//! written by the independent Python `rosbags` library (tests/foreign_bag.py) exactly like the
//! MCAP they came from; an output that is (or is inside) an input bag directory is refused.

use crate::common;
use common::{
    assert_refused, enmbench, exact_localize_args, rosbags_ready, s, simulate_box_room,
    simulate_box_room_args, stderr,
};

use logio::BagReader;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn assert_ok(o: &Output) {
    assert!(o.status.success(), "stderr: {}", stderr(o));
}

fn simulate(out: &Path, duration: &str) {
    simulate_box_room(out, duration, &[]);
}

/// `localize` with the exact observation model (no training needed).
fn localize(input: &Path, extra: &[&str]) -> Output {
    enmbench(&exact_localize_args(input, extra))
}

fn names(dir: &Path) -> Vec<String> {
    logio::fsutil::entry_names(dir).unwrap()
}

fn foreign_bag(input: &Path, out: &Path, extra: &[&str]) {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/foreign_bag.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(input)
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(o.status.success(), "foreign_bag.py: {}", stderr(&o));
}

#[test]
fn simulate_and_localize_write_rosbag2_directories() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    simulate(&run, "3");
    assert_eq!(names(&run), ["metadata.yaml", "run_0.mcap"]);
    assert!(dir.path().join("run.summary.json").is_file());
    let yaml = std::fs::read_to_string(run.join("metadata.yaml")).unwrap();
    assert!(yaml.contains("storage_identifier: mcap"), "{yaml}");
    assert!(yaml.contains("name: /scan"), "{yaml}");
    let sim = BagReader::open(&run).unwrap();
    assert_eq!(sim.topic("/scan").unwrap().message_count, 120);

    // the directory is an input like a file; the output directory holds input and estimates
    let loc = dir.path().join("loc");
    assert_ok(&localize(&run, &["--out", s(&loc)]));
    assert_eq!(names(&loc), ["loc_0.mcap", "metadata.yaml"]);
    let out = BagReader::open(&loc).unwrap();
    assert!(out.topic("/mcl/pose").unwrap().message_count > 0);
    assert_eq!(out.topic("/scan").unwrap().message_count, 120);

    // run again: the rosbag2 directory is replaced; `.mcap` stays one file
    simulate(&run, "2");
    assert_eq!(
        BagReader::open(&run)
            .unwrap()
            .topic("/scan")
            .unwrap()
            .message_count,
        80
    );
    let one = dir.path().join("one.mcap");
    simulate(&one, "1");
    assert!(one.is_file());
    let stray: Vec<String> = names(dir.path())
        .into_iter()
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
}

#[test]
fn bag_directory_outputs_never_destroy_an_input_or_another_directory() {
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("in");
    simulate(&input, "2");
    let before = std::fs::read(input.join("in_0.mcap")).unwrap();
    let inside = input.join("x.mcap");
    assert_refused(
        &localize(&input, &["--out", s(&inside)]),
        "inside the input",
    );
    assert_refused(
        &localize(&input, &["--out", s(&input)]),
        "same file as the input",
    );
    let file = input.join("in_0.mcap");
    assert_refused(&localize(&file, &["--out", s(&input)]), "holds the input");
    let traj = input.join("est.tum");
    assert_refused(
        &localize(&input, &["--trajectory", s(&traj)]),
        "inside the input",
    );
    assert_eq!(std::fs::read(input.join("in_0.mcap")).unwrap(), before);
    assert_eq!(names(&input), ["in_0.mcap", "metadata.yaml"]);

    let photos = dir.path().join("photos");
    std::fs::create_dir(&photos).unwrap();
    std::fs::write(photos.join("a.jpg"), "x").unwrap();
    let o = enmbench(&simulate_box_room_args(&photos, "1"));
    assert_refused(&o, "not a rosbag2 bag");
    assert_eq!(names(&photos), ["a.jpg"]);
}

/// The same run, read as MCAP, as a rosbags-written .db3, a sqlite3 directory and a split
/// mcap directory, gives bit-identical trajectories.
#[test]
fn localize_reads_db3_and_split_bags_written_by_rosbags_like_the_mcap() {
    if !rosbags_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.mcap");
    simulate(&src, "4");
    let sq = dir.path().join("sq");
    foreign_bag(&src, &sq, &["--storage", "sqlite3"]);
    let split = dir.path().join("split");
    foreign_bag(&src, &split, &["--storage", "mcap", "--split", "3"]);
    let trajectory = |input: &Path, name: &str| {
        let tum = dir.path().join(name);
        assert_ok(&localize(input, &["--trajectory", s(&tum), "--seed", "3"]));
        std::fs::read_to_string(tum).unwrap()
    };
    let want = trajectory(&src, "a.tum");
    assert!(want.lines().count() > 100, "{want}");
    assert_eq!(trajectory(&sq.join("sq.db3"), "b.tum"), want);
    assert_eq!(trajectory(&sq, "c.tum"), want);
    assert_eq!(trajectory(&split, "d.tum"), want);
    let o = enmbench(&[
        "export",
        "--input",
        s(&split),
        "--format",
        "tum",
        "--topic",
        "/ground_truth",
        "--out",
        s(&dir.path().join("gt.tum")),
    ]);
    assert_ok(&o);
}

/// A box-room drive seen by a 720-beam, 240 deg LiDAR (another robot's scanner), for the
/// foreign-convention bags below. The exact observation model needs no trained map.
const FOREIGN_LIDAR_SCENARIO: &str = r#"
description = "a 720-beam, 240 deg LiDAR in the box room"
world = "box_room"
duration_s = 8.0
seeds = 1

[lidar]
angle_min = -2.0943951023931953
angle_max = 2.0943951023931953
angle_increment = 0.005825855639480376

[robot]
start = [4.5, 2.6, 0.6]
waypoints = [[4.5, 2.6], [1.5, 2.6], [1.5, 1.0], [4.5, 1.0]]
looped = true

[localizer]
particles = 500
tracking_particles = 300
initial_pose = [4.5, 2.6, 0.6]
"#;

/// The conventions of issue-style real robots, written by the independent `rosbags`
/// library: `/base_scan` of 720 beams over 240 deg in `base_laser_link`,
/// `/odometry/filtered` of `base_footprint` (0.1 m behind `base_link`), Unix-epoch
/// stamps, in sqlite3 storage and in split mcap storage. Both are localized to the
/// same trajectory, bit for bit, and the ATE stays that of our own bag.
#[test]
fn foreign_robot_bags_from_rosbags_in_sqlite_and_split_mcap_are_localized_alike() {
    if !rosbags_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let sc = dir.path().join("foreign_lidar.toml");
    std::fs::write(&sc, FOREIGN_LIDAR_SCENARIO).unwrap();
    let results = dir.path().join("results");
    let o = enmbench(&[
        "run",
        s(&sc),
        "--observation",
        "exact",
        "--record",
        "--out",
        s(&results),
    ]);
    let rec = results.join("foreign_lidar/exact/seed-0/run.mcap");
    assert!(rec.is_file(), "{}", stderr(&o));
    let offset = ["--footprint-offset", "-0.1"];
    let db3 = dir.path().join("sqlite");
    foreign_bag(
        &rec,
        &db3,
        &[&["--storage", "sqlite3", "--foreign"][..], &offset].concat(),
    );
    let split = dir.path().join("split");
    let split_args = ["--storage", "mcap", "--split", "3", "--foreign"];
    foreign_bag(&rec, &split, &[&split_args[..], &offset].concat());
    let bag = BagReader::open(&db3).unwrap();
    let scans = bag.read_topic::<logio::LaserScan>("/base_scan").unwrap();
    assert_eq!(scans[0].1.ranges.len(), 720);
    assert!(scans[0].1.header.stamp.to_nanos() >= 1_700_000_000_000_000_000);
    let mut trajectories = Vec::new();
    for input in [&db3, &split] {
        let tum = dir.path().join(format!(
            "{}.tum",
            input.file_name().unwrap().to_string_lossy()
        ));
        // the base_footprint start: 0.1 m behind base_link along the heading 0.6 rad
        let start = format!(
            "{},{},0.6",
            4.5 + 0.1 * 0.6f64.cos(),
            2.6 + 0.1 * 0.6f64.sin()
        );
        let o = localize(
            input,
            &[
                "--scan-topic",
                "/base_scan",
                "--odom-topic",
                "/odometry/filtered",
                "--initial-pose",
                &start,
                "--trajectory",
                s(&tum),
            ],
        );
        assert_ok(&o);
        assert!(!stderr(&o).contains("assuming the laser"), "{}", stderr(&o));
        let summary: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(tum.with_extension("summary.json")).unwrap(),
        )
        .unwrap();
        let ate = summary["metrics"]["ate"]["location_cm"].as_f64().unwrap();
        assert!(ate < 5.0, "{}: ATE {ate} cm", input.display());
        trajectories.push(std::fs::read(&tum).unwrap());
    }
    assert_eq!(trajectories[0], trajectories[1]);
}
