//! End-to-end: map the `inhouse` world, train an ENM, then track a second
//! simulated run with `enmbench localize` (ENM, exact and likelihood field).

use crate::common;
use common::{enmbench, read_json, rosbags_ready};

use logio::msg::{
    Header, LaserScan, Odometry, PoseArray, PoseWithCovarianceStamped, TFMessage, Transform,
    TransformStamped,
};
use logio::{BagReader, BagWriter};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

struct Fixture {
    _dir: tempfile::TempDir,
    model: PathBuf,
    log: PathBuf,
}

/// Mapping run + short training + a 15 s test run with another seed, shared by the tests.
fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let p = |n: &str| dir.path().join(n);
        let s = |p: &Path| p.to_str().unwrap().to_string();
        ok(&enmbench(&[
            "simulate",
            "--world",
            "inhouse",
            "--duration",
            "120",
            "--seed",
            "11",
            "--out",
            &s(&p("map.mcap")),
        ]));
        ok(&enmbench(&[
            "train",
            "--input",
            &s(&p("map.mcap")),
            "--out",
            &s(&p("m.enm.safetensors")),
            "--iterations",
            "800",
            "--frame-step",
            "10",
        ]));
        ok(&enmbench(&[
            "simulate",
            "--world",
            "inhouse",
            "--duration",
            "15",
            "--seed",
            "12",
            "--out",
            &s(&p("test.mcap")),
        ]));
        Fixture {
            model: p("m.enm.safetensors"),
            log: p("test.mcap"),
            _dir: dir,
        }
    })
}

/// `localize` over the fixture's log, with `extra` arguments.
fn localize_log(extra: &[&str]) -> Output {
    let mut args = vec!["localize", "--input", fixture().log.to_str().unwrap()];
    args.extend_from_slice(extra);
    enmbench(&args)
}

fn summary(path: &Path) -> serde_json::Value {
    read_json(path)
}

fn ate_cm(s: &serde_json::Value) -> f64 {
    s["metrics"]["ate"]["location_cm"].as_f64().unwrap()
}

#[test]
fn enm_tracking_is_under_5_cm_and_writes_mcl_topics() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("result.mcap");
    let tum = dir.path().join("est.tum");
    let text = ok(&localize_log(&[
        "--model",
        f.model.to_str().unwrap(),
        "--initial-pose",
        "1,8.5,0",
        "--out",
        out.to_str().unwrap(),
        "--trajectory",
        tum.to_str().unwrap(),
    ]));
    assert!(text.contains("ATE"), "{text}");
    let s = summary(&dir.path().join("result.summary.json"));
    let ate = ate_cm(&s);
    assert!(ate < 5.0, "ENM tracking ATE {ate} cm");
    assert!(s["rates"]["tracking_hz"].as_f64().unwrap() > 0.0);
    // The output holds the input topics plus the estimate and particles.
    let bag = BagReader::open(&out).unwrap();
    let poses = bag
        .read_topic::<PoseWithCovarianceStamped>("/mcl/pose")
        .unwrap();
    assert_eq!(poses.len(), 600);
    assert!(poses[10].1.pose.covariance[0] > 0.0);
    let parts = bag.read_topic::<PoseArray>("/mcl/particles").unwrap();
    assert!(!parts.is_empty() && parts[0].1.poses.len() <= 500);
    bag.require_topic("/scan", None).unwrap();
    bag.require_topic("/ground_truth", None).unwrap();
    assert_eq!(logio::tum::load_tum(&tum).unwrap().len(), 600);
    check_published_map_to_odom(&bag, &poses);
}

/// The output's `/tf` holds `map -> odom` from the estimate (map -> odom -> base_link
/// gives /mcl/pose at every scan), no other `map -> odom`, and the true pose as
/// `map -> base_link_ground_truth` beside it.
fn check_published_map_to_odom(bag: &BagReader, poses: &[(u64, PoseWithCovarianceStamped)]) {
    let planar = |t: &Transform| (t.translation.x, t.translation.y, t.rotation.yaw());
    let mut map_odom = std::collections::BTreeMap::new();
    let mut odom_base = std::collections::BTreeMap::new();
    let mut truth = 0;
    for (_, m) in bag.read_topic::<TFMessage>("/tf").unwrap() {
        for t in &m.transforms {
            let key = t.header.stamp.to_nanos();
            match (t.header.frame_id.as_str(), t.child_frame_id.as_str()) {
                ("map", "odom") => assert!(map_odom.insert(key, planar(&t.transform)).is_none()),
                ("odom", "base_link") => drop(odom_base.insert(key, planar(&t.transform))),
                ("map", "base_link_ground_truth") => truth += 1,
                _ => {}
            }
        }
    }
    assert_eq!(map_odom.len(), poses.len());
    assert!(truth > 0, "no ground-truth frame in /tf");
    let mut checked = 0;
    for (t, p) in poses {
        let (Some(mo), Some(ob)) = (map_odom.get(t), odom_base.get(t)) else {
            continue;
        };
        let (c, s) = (mo.2.cos(), mo.2.sin());
        let (x, y) = (mo.0 + c * ob.0 - s * ob.1, mo.1 + s * ob.0 + c * ob.1);
        let est = &p.pose.pose;
        assert!((x - est.position.x).abs() < 1e-6 && (y - est.position.y).abs() < 1e-6);
        checked += 1;
    }
    assert!(checked > 100, "only {checked} stamps with both transforms");
}

/// Offset of `base_link` in `base_footprint` in the foreign copy (metres).
const FOOTPRINT_TO_LINK_X: f64 = -0.15;

/// The planar pose (x, y, yaw) composed with (dx, 0, 0) on the right.
fn shift(x: f64, y: f64, yaw: f64, dx: f64) -> (f64, f64) {
    (x + yaw.cos() * dx, y + yaw.sin() * dx)
}

/// Rewrites one of our recordings with another robot's conventions: `/base_scan` in
/// `base_laser_link`, `/odometry/filtered` and the ground truth of `base_footprint`
/// (0.15 m behind base_link), the tree `odom -> base_footprint -> base_link ->
/// base_laser_link`, and Unix-epoch stamps.
fn foreign_copy(input: &Path, out: &Path) {
    const EPOCH_NS: u64 = 1_700_000_000_000_000_000;
    let bag = BagReader::open(input).unwrap();
    let mut w = BagWriter::create(out).unwrap();
    let footprint = |m: &mut Odometry| {
        let p = &mut m.pose.pose;
        let yaw = p.orientation.yaw();
        (p.position.x, p.position.y) = shift(p.position.x, p.position.y, yaw, -FOOTPRINT_TO_LINK_X);
        m.child_frame_id = "base_footprint".into();
        m.header.stamp = logio::msg::Time::from_nanos(m.header.stamp.to_nanos() + EPOCH_NS);
    };
    for raw in bag.messages().unwrap() {
        let raw = raw.unwrap();
        let t = raw.log_time_ns + EPOCH_NS;
        match raw.topic() {
            "/scan" => {
                let mut m: LaserScan = raw.decode().unwrap();
                m.header = Header::new(m.header.stamp.to_nanos() + EPOCH_NS, "base_laser_link");
                w.write("/base_scan", t, &m).unwrap();
            }
            "/odom" | "/ground_truth" => {
                let mut m: Odometry = raw.decode().unwrap();
                footprint(&mut m);
                let topic = if raw.topic() == "/odom" {
                    "/odometry/filtered"
                } else {
                    "/ground_truth"
                };
                w.write(topic, t, &m).unwrap();
            }
            "/tf_static" => {
                let m: TFMessage = raw.decode().unwrap();
                let mount = m.transforms[0].transform;
                let edge = |parent: &str, child: &str, transform: Transform| TransformStamped {
                    header: Header::new(t, parent),
                    child_frame_id: child.into(),
                    transform,
                };
                let transforms = vec![
                    edge(
                        "base_footprint",
                        "base_link",
                        Transform::planar(FOOTPRINT_TO_LINK_X, 0.0, 0.0),
                    ),
                    edge("base_link", "base_laser_link", mount),
                ];
                w.write("/tf_static", t, &TFMessage { transforms }).unwrap();
            }
            "/tf" => {} // rebuilt from the odometry below
            _ => {}
        }
    }
    for (_, mut m) in bag.read_topic::<Odometry>("/odom").unwrap() {
        footprint(&mut m);
        let p = &m.pose.pose;
        let tf = TransformStamped {
            header: Header::new(m.header.stamp.to_nanos(), "odom"),
            child_frame_id: "base_footprint".into(),
            transform: Transform::planar(p.position.x, p.position.y, p.orientation.yaw()),
        };
        w.write(
            "/tf",
            m.header.stamp.to_nanos(),
            &TFMessage {
                transforms: vec![tf],
            },
        )
        .unwrap();
    }
    w.finish().unwrap();
}

/// ENM tracking on a foreign copy of the fixture's log, from the true base_footprint start.
fn localize_foreign(input: &Path, extra: &[&str]) -> Output {
    let f = fixture();
    let (x0, y0) = shift(1.0, 8.5, 0.0, -FOOTPRINT_TO_LINK_X);
    let start = format!("{x0},{y0},0");
    let mut args = vec![
        "localize",
        "--input",
        input.to_str().unwrap(),
        "--model",
        f.model.to_str().unwrap(),
        "--scan-topic",
        "/base_scan",
        "--odom-topic",
        "/odometry/filtered",
        "--initial-pose",
        &start,
    ];
    args.extend_from_slice(extra);
    enmbench(&args)
}

#[test]
fn a_bag_with_another_robots_frames_and_topics_is_localized_as_well() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("foreign.mcap");
    foreign_copy(&f.log, &foreign);
    let tum = dir.path().join("est.tum");
    let o = localize_foreign(&foreign, &["--trajectory", tum.to_str().unwrap()]);
    ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!stderr.contains("assuming the laser"), "{stderr}");
    let ate = ate_cm(&summary(&dir.path().join("est.summary.json")));
    assert!(ate < 5.0, "ENM tracking ATE on the foreign copy {ate} cm");
    // The estimate is the base_footprint pose, in Unix-epoch stamps.
    let traj = logio::tum::load_tum(&tum).unwrap();
    assert!(traj[0].stamp_ns >= 1_700_000_000_000_000_000);
}

/// Tracks the fixture's log from its true start with `extra` arguments and returns the ATE
/// of the trajectory's summary (cm).
fn tracking_ate_cm(extra: &[&str]) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("est.tum");
    let mut args = extra.to_vec();
    args.extend([
        "--initial-pose",
        "1,8.5,0",
        "--trajectory",
        tum.to_str().unwrap(),
    ]);
    ok(&localize_log(&args));
    ate_cm(&summary(&dir.path().join("est.summary.json")))
}

#[test]
fn enm_tracking_on_the_network_itself_is_under_5_cm_as_on_the_baked_map() {
    // The default queries the baked map; `--no-baked-map` the network. Both
    // track within 5 cm, and they are two computations (the ATE differs).
    let model = fixture().model.to_str().unwrap();
    let baked = tracking_ate_cm(&["--model", model]);
    let network = tracking_ate_cm(&["--model", model, "--no-baked-map"]);
    assert!(
        baked < 5.0 && network < 5.0,
        "baked {baked} cm, network {network} cm"
    );
    assert_ne!(baked.to_bits(), network.to_bits(), "{baked} cm both");
}

#[test]
fn exact_tracking_is_under_5_cm() {
    let ate = tracking_ate_cm(&[
        "--observation",
        "exact",
        "--world",
        "inhouse",
        "--particles",
        "300",
        "--tracking-particles",
        "300",
    ]);
    assert!(ate < 5.0, "exact tracking ATE {ate} cm");
}

#[test]
fn likelihood_field_tracks_on_the_recorded_map() {
    let ate = tracking_ate_cm(&["--observation", "likelihood-field", "--no-recovery"]);
    assert!(ate < 10.0, "likelihood-field tracking ATE {ate} cm");
}

#[test]
fn wrong_topics_are_explained() {
    let f = fixture();
    let o = localize_log(&[
        "--model",
        f.model.to_str().unwrap(),
        "--scan-topic",
        "/laser",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("/laser") && e.contains("/scan") && e.contains("/odom"),
        "{e}"
    );
    let o = localize_log(&[
        "--model",
        f.model.to_str().unwrap(),
        "--odom-topic",
        "/wheel_odom",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("odometry") && e.contains("/ground_truth"), "{e}");
    // A file that is not a model.
    let o = localize_log(&["--model", f.log.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}

/// The same foreign conventions, written by the independent `rosbags` library as a
/// sqlite3 rosbag2 directory (tests/foreign_bag.py): read, localized and written back
/// as a rosbag2 directory whose /tf carries map -> odom.
#[test]
fn a_foreign_sqlite_bag_written_by_rosbags_is_localized() {
    if !rosbags_ready() {
        return;
    }
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let foreign = dir.path().join("foreign");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/foreign_bag.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(&f.log)
        .arg(&foreign)
        .args(["--storage", "sqlite3", "--foreign"])
        .args(["--footprint-offset", &FOOTPRINT_TO_LINK_X.to_string()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.path().join("result");
    let tum = dir.path().join("est.tum");
    let o = localize_foreign(
        &foreign,
        &[
            "--out",
            out.to_str().unwrap(),
            "--trajectory",
            tum.to_str().unwrap(),
        ],
    );
    ok(&o);
    let ate = ate_cm(&summary(&dir.path().join("result.summary.json")));
    assert!(
        ate < 5.0,
        "ENM tracking ATE on the rosbags-written bag {ate} cm"
    );
    let bag = BagReader::open(&out).unwrap();
    let map_odom = bag
        .read_topic::<TFMessage>("/tf")
        .unwrap()
        .iter()
        .flat_map(|(_, m)| m.transforms.iter())
        .filter(|t| t.header.frame_id == "map" && t.child_frame_id == "odom")
        .count();
    assert_eq!(map_odom, logio::tum::load_tum(&tum).unwrap().len());
}
