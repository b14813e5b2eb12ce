//! `enmbench score` through the binary: a recorded scenario scored with its
//! own `/mcl/pose` (and its own TUM) gives the run's metrics; an estimate
//! written by the independent Python `rosbags` writer gives the ATE of its
//! known offset; the events topic decodes with the independent `mcap_ros2`
//! reader; bad input gives clear errors and writes nothing.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use crate::common;
use common::{python, python_with, read_json, s, text};

/// A short scenario with everything the events topic records: a kidnap, a
/// blackout, a slip and a person. The exact observation model needs no
/// trained map, so the run takes seconds.
const SCENARIO: &str = r#"
description = "score test: a kidnap in the box room"
world = "box_room"
duration_s = 22.0
seeds = 1

[robot]
start = [4.5, 2.6, 0.6]
waypoints = [[4.5, 2.6], [1.5, 2.6], [1.5, 1.0], [4.5, 1.0]]
looped = true

[localizer]
particles = 3000
tracking_particles = 300
recovery = true

[[kidnap]]
at_s = 8.0
to = [4.2, 2.6, 3.1]

[[blackout]]
from_s = 3.0
to_s = 3.4

[[slip]]
from_s = 1.0
to_s = 2.0
factor = 3.0

[[person]]
path = [[1.0, 1.0], [2.0, 1.0]]
at_s = 1.0

[expect]
converge_within_s = 8.0
recover_within_s = 12.0
"#;

fn enmbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(args)
        .env("ENMBENCH_CACHE", work_dir().join("cache"))
        .output()
        .expect("running enmbench")
}

fn work_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("cli-score")
}

/// The recorded run, made once per test process.
struct Recorded {
    /// `seed-0` of the run: run.mcap, metrics.json, est.tum.
    run: PathBuf,
    /// The run's exit status (it passes or fails its expectations).
    passed: bool,
}

fn recorded() -> &'static Recorded {
    static R: OnceLock<Recorded> = OnceLock::new();
    R.get_or_init(|| {
        let dir = work_dir().join("run");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let sc = dir.join("score_kidnap.toml");
        std::fs::write(&sc, SCENARIO).unwrap();
        let out = dir.join("results");
        let o = enmbench(&[
            "run",
            s(&sc),
            "--observation",
            "exact",
            "--record",
            "--out",
            s(&out),
        ]);
        let run = out.join("score_kidnap/exact/seed-0");
        assert!(run.join("run.mcap").is_file(), "{}", text(&o));
        Recorded {
            run,
            passed: o.status.success(),
        }
    })
}

fn close(a: &Value, b: &Value, what: &str) {
    match (a.as_f64(), b.as_f64()) {
        (Some(x), Some(y)) => assert!(
            (x - y).abs() <= 1e-9 * (1.0 + x.abs()),
            "{what}: {x} vs {y}"
        ),
        _ => assert_eq!(a, b, "{what}"),
    }
}

/// The metrics the score must reproduce exactly (floats within 1e-9).
fn assert_same_metrics(run: &Value, score: &Value, declared_too: bool) {
    let (m, n) = (&run["metrics"], &score["metrics"]);
    for k in [
        "frames",
        "true_convergence_s",
        "paper_success",
        "max_location_error_m",
    ] {
        close(&m[k], &n[k], k);
    }
    if declared_too {
        for k in ["declared_convergence_s", "false_convergence_frames"] {
            close(&m[k], &n[k], k);
        }
    }
    for part in ["ate", "paper"] {
        for k in ["location_cm", "yaw_deg", "frames"] {
            close(&m[part][k], &n[part][k], &format!("{part}.{k}"));
        }
    }
    let (ka, kb) = (
        m["kidnaps"].as_array().unwrap(),
        n["kidnaps"].as_array().unwrap(),
    );
    assert_eq!(ka.len(), kb.len());
    for (a, b) in ka.iter().zip(kb) {
        close(&a["at_s"], &b["at_s"], "kidnap at_s");
        close(&a["recovery_s"], &b["recovery_s"], "kidnap recovery_s");
    }
    assert_eq!(run["kidnap_times"], score["kidnap_times"]);
    let names = |v: &Value| -> Vec<(String, bool)> {
        v["checks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c["name"].as_str().unwrap().to_string(),
                    c["passed"].as_bool().unwrap(),
                )
            })
            .collect()
    };
    assert_eq!(names(run), names(score));
    assert_eq!(run["passed"], score["passed"]);
    assert_eq!(run["seed"], score["seed"]);
    assert_eq!(run["scenario"], score["scenario"]);
}

#[test]
fn scoring_a_run_with_its_own_pose_topic_reproduces_its_metrics() {
    let r = recorded();
    let run = read_json(&r.run.join("metrics.json"));
    // The test means something only if the run had a kidnap it recovered from.
    let k = &run["metrics"]["kidnaps"];
    assert_eq!(k.as_array().unwrap().len(), 1, "{run}");
    assert!(k[0]["recovery_s"].is_f64(), "{k}");
    assert!(run["metrics"]["paper"].is_object());

    let out = work_dir().join("own-pose");
    let _ = std::fs::remove_dir_all(&out);
    let o = enmbench(&[
        "score",
        "--recording",
        s(&r.run.join("run.mcap")),
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.success(), r.passed, "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("score_kidnap") && stdout.contains("mcl_pose"),
        "{stdout}"
    );
    assert!(stdout.contains("/mcl/converged"), "{stdout}");
    let dir = out.join("score_kidnap/mcl_pose");
    let score = read_json(&dir.join("seed-0/metrics.json"));
    assert_same_metrics(&run, &score, true);
    assert_eq!(score["observation"], "mcl_pose");
    assert_eq!(
        score["timeline"].as_array().unwrap().len(),
        run["timeline"].as_array().unwrap().len()
    );
    let summary = read_json(&dir.join("summary.json"));
    assert_eq!(summary["observation"], "mcl_pose");
    close(
        &summary["ate_location_cm"]["mean"],
        &run["metrics"]["ate"]["location_cm"],
        "summary ATE",
    );
    for f in ["est.tum", "gt.tum", "score.json"] {
        assert!(dir.join("seed-0").join(f).is_file(), "{f}");
    }
    // `enmbench report` renders it like a run.
    let html = out.join("report.html");
    let o = enmbench(&["report", s(&out), "--out", s(&html)]);
    assert!(o.status.success(), "{}", text(&o));
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("score_kidnap") && page.contains("mcl_pose"));
}

#[test]
fn a_tum_estimate_scores_the_same_without_declared_convergence() {
    let r = recorded();
    let run = read_json(&r.run.join("metrics.json"));
    let out = work_dir().join("tum");
    let _ = std::fs::remove_dir_all(&out);
    let o = enmbench(&[
        "score",
        "--recording",
        s(&r.run.join("run.mcap")),
        "--estimate",
        s(&r.run.join("est.tum")),
        "--label",
        "own-tum",
        "--out",
        s(&out),
    ]);
    assert_eq!(o.status.success(), r.passed, "{}", text(&o));
    let seed = out.join("score_kidnap/own-tum/seed-0");
    let score = read_json(&seed.join("metrics.json"));
    assert_same_metrics(&run, &score, false);
    // A TUM file carries no convergence flag or covariance.
    assert_eq!(score["metrics"]["declared_convergence_s"], Value::Null);
    let details = read_json(&seed.join("score.json"));
    assert_eq!(details["declared_available"], false);
    assert!(String::from_utf8_lossy(&o.stdout).contains("n/a"));
}

/// Reads /ground_truth with mcap_ros2 and writes every third pose, moved by
/// (+6 cm, +8 cm) and turned by +2 deg, as PoseWithCovarianceStamped on
/// /amcl_pose of a rosbag2 MCAP directory (rosbags). The covariance is wide
/// (1 m^2) before 2 s and tight (0.01 m^2) from then on. Log times are
/// wall-clock-like, to show the header stamps are what count.
const WRITE_OFFSET_BAG: &str = r#"
import math, sys
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Writer, StoragePlugin
from rosbags.typesys import Stores, get_typestore
rec, out, storage = sys.argv[1], sys.argv[2], sys.argv[3]
ts = get_typestore(Stores.ROS2_HUMBLE)
T = ts.types
gt = [m.ros_msg for m in read_ros2_messages(rec, topics=['/ground_truth'])]
plugin = StoragePlugin.SQLITE3 if storage == 'sqlite3' else StoragePlugin.MCAP
with Writer(out, version=9, storage_plugin=plugin) as w:
    typ = 'geometry_msgs/msg/PoseWithCovarianceStamped'
    conn = w.add_connection('/amcl_pose', typ, typestore=ts)
    for k, g in enumerate(gt):
        if k % 3:
            continue
        p, q = g.pose.pose.position, g.pose.pose.orientation
        yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
        yaw += math.radians(2.0)
        st = g.header.stamp
        var = 1.0 if st.sec < 2 else 0.01
        cov = [0.0] * 36
        cov[0] = cov[7] = var
        cov[35] = 0.01
        msg = T[typ](
            header=T['std_msgs/msg/Header'](
                stamp=T['builtin_interfaces/msg/Time'](sec=st.sec, nanosec=st.nanosec),
                frame_id='map'),
            pose=T['geometry_msgs/msg/PoseWithCovariance'](
                pose=T['geometry_msgs/msg/Pose'](
                    position=T['geometry_msgs/msg/Point'](x=p.x + 0.06, y=p.y + 0.08, z=0.0),
                    orientation=T['geometry_msgs/msg/Quaternion'](
                        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
                covariance=__import__('numpy').array(cov)))
        log = 1_700_000_000_000_000_000 + st.sec * 1_000_000_000 + st.nanosec
        w.write(conn, log, ts.serialize_cdr(msg, typ))
print(len(gt))
"#;

#[test]
fn a_rosbags_estimate_with_a_known_offset_gives_that_ate() {
    if !python_with("rosbags, mcap_ros2, numpy") {
        return;
    }
    // rosbag2 in mcap storage, and in the default sqlite3 storage of `ros2 bag record`
    for storage in ["mcap", "sqlite3"] {
        score_an_offset_estimate(storage);
    }
}

fn score_an_offset_estimate(storage: &str) {
    let r = recorded();
    let dir = work_dir().join(format!("rosbags-{storage}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("amcl_bag");
    python(
        WRITE_OFFSET_BAG,
        &[s(&r.run.join("run.mcap")), s(&bag), storage],
    );
    let out = dir.join("results");
    // The rosbag2 directory is given as is; /amcl_pose is the default topic.
    let o = enmbench(&[
        "score",
        "--recording",
        s(&r.run.join("run.mcap")),
        "--estimate-bag",
        s(&bag),
        "--out",
        s(&out),
    ]);
    let seed = out.join("score_kidnap/amcl_pose/seed-0");
    assert!(seed.join("metrics.json").is_file(), "{}", text(&o));
    let m = read_json(&seed.join("metrics.json"))["metrics"].clone();
    // A constant 10 cm / 2 deg error: converged from the first frame, ATE 10 cm, 2 deg.
    assert_eq!(m["true_convergence_s"], 0.0, "{m}");
    let ate = &m["ate"];
    assert!(
        (ate["location_cm"].as_f64().unwrap() - 10.0).abs() < 1e-6,
        "{ate}"
    );
    assert!(
        (ate["yaw_deg"].as_f64().unwrap() - 2.0).abs() < 1e-6,
        "{ate}"
    );
    assert!((m["paper"]["location_cm"].as_f64().unwrap() - 10.0).abs() < 1e-6);
    // The estimate follows the teleport at once: recovered at its first pose
    // after it (every third truth sample: within 0.1 s).
    let rec_s = m["kidnaps"][0]["recovery_s"].as_f64().unwrap();
    assert!((0.0..0.1).contains(&rec_s), "{m}");
    // Declared from the covariance: first tight one at 2 s (frames start at 0 s).
    let d = m["declared_convergence_s"].as_f64().unwrap();
    assert!((2.0..2.1).contains(&d), "{d}");
    assert_eq!(m["false_convergence_frames"], 0);
    let details = read_json(&seed.join("score.json"));
    assert!(
        details["declared_convergence"]
            .as_str()
            .unwrap()
            .contains("covariance")
    );
    assert_eq!(details["outside_truth_span"], 0);
    assert!(o.status.success(), "{}", text(&o));
    // That bag has no truth: as a recording it is refused, its topics listed.
    let o = enmbench(&["score", "--recording", s(&bag), "--out", s(&out)]);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    assert!(
        t.contains("/ground_truth") && t.contains("/amcl_pose"),
        "{t}"
    );
}

/// Prints each /enmbench/events message of a recording as one JSON line.
const READ_EVENTS: &str = r#"
import sys
from mcap_ros2.reader import read_ros2_messages
for m in read_ros2_messages(sys.argv[1], topics=['/enmbench/events']):
    assert m.schema.name == 'std_msgs/msg/String', m.schema.name
    print(m.log_time_ns, m.ros_msg.data)
"#;

fn python_events(bag: &Path) -> Vec<(u64, Value)> {
    python(READ_EVENTS, &[s(bag)])
        .lines()
        .map(|l| {
            let (t, j) = l.split_once(' ').unwrap();
            (t.parse().unwrap(), serde_json::from_str(j).unwrap())
        })
        .collect()
}

#[test]
fn the_events_topic_decodes_with_mcap_ros2_and_names_the_kidnap() {
    if !python_with("mcap_ros2") {
        return;
    }
    let r = recorded();
    let ev = python_events(&r.run.join("run.mcap"));
    let kind = |k: &str| ev.iter().filter(|e| e.1["event"] == k).collect::<Vec<_>>();
    let (t, h) = &ev[0];
    assert_eq!((*t, h["event"].as_str()), (0, Some("header")), "{ev:?}");
    assert_eq!(h["scenario"], "score_kidnap");
    assert_eq!(h["world"], "box_room");
    assert_eq!(h["seed"], 0);
    assert_eq!(h["command"], "run");
    assert_eq!(h["expect"]["recover_within_s"], 12.0);
    let kidnaps = kind("kidnap");
    assert_eq!(kidnaps.len(), 1, "{ev:?}");
    let (t, k) = kidnaps[0];
    assert_eq!(k["to"], serde_json::json!([4.2, 2.6, 3.1]));
    assert_eq!(k["scheduled_s"], 8.0);
    assert_eq!(k["t_ns"].as_u64(), Some(*t));
    let run = read_json(&r.run.join("metrics.json"));
    assert_eq!(k["t_s"], run["kidnap_times"][0]);
    assert_eq!(kind("lidar_blackout")[0].1["end_s"], 3.4);
    assert_eq!(kind("wheel_slip")[0].1["factor"], 3.0);
    assert_eq!(
        kind("person")[0].1["path"],
        serde_json::json!([[1.0, 1.0], [2.0, 1.0]])
    );
    // Log times never go back.
    assert!(ev.windows(2).all(|w| w[0].0 <= w[1].0));
}

#[test]
fn a_simulation_carries_its_header_and_scores_against_its_own_truth() {
    let dir = work_dir().join("simulate");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bag = dir.join("sim.mcap");
    let o = enmbench(&[
        "simulate",
        "--world",
        "box_room",
        "--duration",
        "4",
        "--seed",
        "7",
        "--out",
        s(&bag),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let tum = dir.join("gt.tum");
    let o = enmbench(&[
        "export",
        "--input",
        s(&bag),
        "--format",
        "tum",
        "--out",
        s(&tum),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let out = dir.join("results");
    let o = enmbench(&[
        "score",
        "--recording",
        s(&bag),
        "--estimate",
        s(&tum),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    // No scenario: named after the file; the seed from the header.
    let m = read_json(&out.join("sim/gt/seed-7/metrics.json"));
    assert_eq!(m["world"], "box_room");
    assert!(
        m["metrics"]["max_location_error_m"].as_f64().unwrap() < 1e-9,
        "{m}"
    );
    if python_with("mcap_ros2") {
        let ev = python_events(&bag);
        assert_eq!(ev[0].1["command"], "simulate");
        assert_eq!(ev[0].1["scenario"], Value::Null);
        assert_eq!(ev[0].1["seed"], 7);
    }
}

fn assert_fails(args: &[&str], needles: &[&str]) -> String {
    let o = enmbench(args);
    let t = text(&o);
    assert!(!o.status.success(), "{t}");
    for n in needles {
        assert!(t.contains(n), "missing `{n}` in:\n{t}");
    }
    assert!(!t.contains("panicked"), "{t}");
    t
}

#[test]
fn bad_input_is_refused_with_a_clear_error_and_nothing_written() {
    let r = recorded();
    let rec = r.run.join("run.mcap");
    let dir = work_dir().join("bad");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("results");
    let o = s(&out);
    // The estimate topic is missing: the topics are listed.
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--topic",
            "/amcl_pose",
            "--out",
            o,
        ],
        &["/amcl_pose", "/mcl/pose", "/ground_truth", "--topic"],
    );
    // A topic of the wrong type.
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--topic",
            "/scan",
            "--out",
            o,
        ],
        &["/scan", "sensor_msgs/msg/LaserScan", "PoseStamped"],
    );
    // A recording that is not MCAP at all (an empty file).
    let empty = dir.join("empty.mcap");
    let est = r.run.join("est.tum");
    std::fs::write(&empty, b"").unwrap();
    assert_fails(
        &[
            "score",
            "--recording",
            s(&empty),
            "--estimate",
            s(&est),
            "--out",
            o,
        ],
        &["empty.mcap"],
    );
    // No overlap in time: the estimate 1000 s late.
    let late = dir.join("late.tum");
    let shifted: String = std::fs::read_to_string(&est)
        .unwrap()
        .lines()
        .map(|l| {
            let (t, rest) = l.split_once(' ').unwrap();
            format!("{} {rest}\n", t.parse::<f64>().unwrap() + 1000.0)
        })
        .collect();
    std::fs::write(&late, shifted).unwrap();
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--estimate",
            s(&late),
            "--out",
            o,
        ],
        &["no overlap in time", "use_sim_time"],
    );
    // Both estimate kinds, and a label that is not a directory name.
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--estimate",
            s(&est),
            "--estimate-bag",
            s(&rec),
        ],
        &["--estimate-bag"],
    );
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--label",
            "../up",
            "--out",
            o,
        ],
        &["--label"],
    );
    assert!(!out.join("score_kidnap").exists());
    // An output that is the estimate itself: refused, the input kept.
    let own = dir.join("own");
    let seed_dir = own.join("score_kidnap/mine/seed-0");
    std::fs::create_dir_all(&seed_dir).unwrap();
    let input = seed_dir.join("est.tum");
    std::fs::copy(&est, &input).unwrap();
    let before = std::fs::read(&input).unwrap();
    assert_fails(
        &[
            "score",
            "--recording",
            s(&rec),
            "--estimate",
            s(&input),
            "--label",
            "mine",
            "--out",
            s(&own),
        ],
        &["same file as the input"],
    );
    assert_eq!(std::fs::read(&input).unwrap(), before);
    assert!(!seed_dir.join("metrics.json").exists());
    // --out is a file: refused before any work.
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    assert_fails(
        &["score", "--recording", s(&rec), "--out", s(&file)],
        &["not a directory"],
    );
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}
