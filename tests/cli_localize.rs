//! End-to-end: map the `inhouse` world, train an ENM, then track a second
//! simulated run with `enmbench localize` (ENM, exact and likelihood field).

use logio::BagReader;
use logio::msg::{PoseArray, PoseWithCovarianceStamped};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn enmbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(args)
        .output()
        .expect("run enmbench")
}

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

fn summary(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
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
    let text = ok(&enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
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
}

#[test]
fn exact_tracking_is_under_5_cm() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("est.tum");
    ok(&enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
        "--observation",
        "exact",
        "--world",
        "inhouse",
        "--initial-pose",
        "1,8.5,0",
        "--particles",
        "300",
        "--tracking-particles",
        "300",
        "--trajectory",
        tum.to_str().unwrap(),
    ]));
    let ate = ate_cm(&summary(&dir.path().join("est.summary.json")));
    assert!(ate < 5.0, "exact tracking ATE {ate} cm");
}

#[test]
fn likelihood_field_tracks_on_the_recorded_map() {
    let f = fixture();
    let dir = tempfile::tempdir().unwrap();
    let tum = dir.path().join("est.tum");
    ok(&enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
        "--observation",
        "likelihood-field",
        "--initial-pose",
        "1,8.5,0",
        "--no-recovery",
        "--trajectory",
        tum.to_str().unwrap(),
    ]));
    let ate = ate_cm(&summary(&dir.path().join("est.summary.json")));
    assert!(ate < 10.0, "likelihood-field tracking ATE {ate} cm");
}

#[test]
fn wrong_topics_are_explained() {
    let f = fixture();
    let o = enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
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
    let o = enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
        "--model",
        f.model.to_str().unwrap(),
        "--odom-topic",
        "/wheel_odom",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("odometry") && e.contains("/ground_truth"), "{e}");
    // A file that is not a model.
    let o = enmbench(&[
        "localize",
        "--input",
        f.log.to_str().unwrap(),
        "--model",
        f.log.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("panicked"));
}
