//! `enmbench train` from the command line: MCAP and ENM-JSON inputs, the
//! summary, and clear errors for logs it cannot train on.

use logio::msg::{Header, Odometry};
use logio::{BagWriter, LaserScan};

use std::process::Output;

use crate::common;
use common::{enmbench, s};

fn assert_error(o: &Output, needles: &[&str]) {
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "expected '{n}' in: {e}");
    }
}

#[test]
fn trains_from_mcap_and_from_enm_json_and_writes_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let o = enmbench(&[
        "simulate",
        "--world",
        "box_room",
        "--duration",
        "20",
        "--seed",
        "5",
        "--out",
        s(&p("run.mcap")),
    ]);
    assert!(o.status.success());
    let o = enmbench(&[
        "train",
        "--input",
        s(&p("run.mcap")),
        "--out",
        s(&p("a.enm.safetensors")),
        "--iterations",
        "60",
        "--frame-step",
        "10",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("loss") && text.contains(" s:"), "{text}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("a.enm.summary.json")).unwrap()).unwrap();
    assert_eq!(summary["report"]["iterations"], 60);
    assert!(summary["report"]["seconds"].as_f64().unwrap() > 0.0);
    assert!(
        summary["report"]["final_loss"]["total"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    let model = mcl::enm::Enm::load(p("a.enm.safetensors")).unwrap();
    assert!(model.known_fraction() > 0.1);

    // The same data through the ENM-MCL JSON layout also trains.
    let o = enmbench(&[
        "export",
        "--input",
        s(&p("run.mcap")),
        "--format",
        "enm-json",
        "--out",
        s(&p("run.json")),
    ]);
    assert!(o.status.success());
    let o = enmbench(&[
        "train",
        "--input",
        s(&p("run.json")),
        "--out",
        s(&p("b.enm.safetensors")),
        "--iterations",
        "30",
        "--frame-step",
        "10",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn logs_without_scans_or_poses_are_explained() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    // A bag with odometry only.
    let mut w = BagWriter::create(p("odom_only.mcap")).unwrap();
    for k in 0..10u64 {
        let mut m = Odometry {
            header: Header::new(k * 20_000_000, "odom"),
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        m.pose.pose.orientation.w = 1.0;
        w.write("/odom", k * 20_000_000, &m).unwrap();
    }
    w.finish().unwrap();
    let o = enmbench(&[
        "train",
        "--input",
        s(&p("odom_only.mcap")),
        "--out",
        s(&p("x.safetensors")),
    ]);
    assert_error(&o, &["/scan", "/odom"]);

    // Scans but no pose topic.
    let mut w = BagWriter::create(p("scans_only.mcap")).unwrap();
    let scan = LaserScan {
        header: Header::new(0, "laser"),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 1.0,
        range_min: 0.1,
        range_max: 30.0,
        ranges: vec![1.0, f32::NAN, f32::INFINITY],
        ..Default::default()
    };
    w.write("/scan", 0, &scan).unwrap();
    w.finish().unwrap();
    let o = enmbench(&[
        "train",
        "--input",
        s(&p("scans_only.mcap")),
        "--out",
        s(&p("x.safetensors")),
    ]);
    assert_error(&o, &["/ground_truth", "/scan"]);

    // Not an MCAP at all; a truncated one.
    std::fs::write(p("junk.mcap"), b"not a bag").unwrap();
    let o = enmbench(&[
        "train",
        "--input",
        s(&p("junk.mcap")),
        "--out",
        s(&p("x.safetensors")),
    ]);
    assert_error(&o, &["junk.mcap"]);
    assert!(!p("x.safetensors").exists());
}
