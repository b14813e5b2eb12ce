//! Interop: an independent ROS 2 MCAP reader (PyPI `mcap` + `mcap-ros2-support`, driven by
//! tools/check_mcap.py) must decode every message of a file holding every message type, and
//! re-encode it to the same bytes. Skipped when the Python packages are missing, except under
//! CI (env var `CI` set), where that is a failure.

use crate::common;

use std::path::PathBuf;
use std::process::Command;

use common::*;

/// True if `python3` can import `mcap` and `mcap_ros2`. Without them a test is skipped with
/// a printed SKIPPED line, except under CI, where their absence is a failure.
fn python_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import mcap, mcap_ros2"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!(
                "CI is set but `python3 -c 'import mcap_ros2'` fails: pip install mcap mcap-ros2-support"
            );
        }
        eprintln!("SKIPPED: python3 with mcap + mcap-ros2-support not available");
    }
    ok
}

#[test]
fn python_mcap_ros2_decodes_every_message() {
    if !python_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    let expected = write_every_type(&path);
    let json_path = dir.path().join("check.json");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tools/check_mcap.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&path)
        .arg("--json")
        .arg(&json_path)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "check_mcap.py failed:\n{stdout}\n{stderr}"
    );

    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    for (topic, type_name, n) in &expected {
        assert_eq!(v["counts"][topic], serde_json::json!(n), "{topic}");
        assert_eq!(v["types"][topic], serde_json::json!(type_name), "{topic}");
    }
    assert_eq!(v["counts"].as_object().unwrap().len(), expected.len());

    // values decoded by the other implementation match ours
    let s = &v["first"]["/scan"];
    let want = scan(0, 1081);
    assert_eq!(s["header"]["frame_id"], "laser");
    assert_eq!(s["ranges"].as_array().unwrap().len(), 1081);
    assert_eq!(s["ranges"][13], "Infinity");
    assert_eq!(s["ranges"][41], "NaN");
    assert_eq!(s["ranges"][5].as_f64().unwrap() as f32, want.ranges[5]);
    assert_eq!(s["angle_min"].as_f64().unwrap() as f32, want.angle_min);
    let o = &v["first"]["/ground_truth"];
    let want = odom(0, "map");
    assert_eq!(o["child_frame_id"], "base_link");
    assert_eq!(
        o["pose"]["pose"]["position"]["x"].as_f64().unwrap(),
        want.pose.pose.position.x
    );
    assert_eq!(
        o["pose"]["covariance"][35].as_f64().unwrap(),
        want.pose.covariance[35]
    );
    assert_eq!(o["twist"]["twist"]["angular"]["z"].as_f64().unwrap(), -0.25);
    let m = &v["first"]["/map"];
    assert_eq!(m["info"]["width"], 37);
    assert_eq!(m["data"][0], -1);
    assert_eq!(m["data"][1], 100);
    let w = &v["first"]["/world"]["markers"];
    assert_eq!(w.as_array().unwrap().len(), 3);
    assert_eq!(w[2]["text"], "wall ü");
    assert_eq!(w[2]["type"], 5);
    assert_eq!(w[2]["mesh_file"]["filename"], "m.stl");
    assert_eq!(w[1]["points"][3]["y"].as_f64().unwrap(), 1.5);
    let t = &v["first"]["/tf_static"]["transforms"][0];
    assert_eq!(t["child_frame_id"], "laser");
    assert_eq!(t["transform"]["translation"]["x"].as_f64().unwrap(), 0.2);
    assert_eq!(v["first"]["/string"]["data"], "{\"event\":\"header\"}");
    assert_eq!(v["first"]["/bool"]["data"], true);
}

#[test]
fn python_check_fails_on_a_damaged_file() {
    if !python_ready() {
        return;
    }
    // shows the script can fail: a file that is not MCAP
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    std::fs::write(&path, b"not an mcap file at all").unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tools/check_mcap.py");
    let out = Command::new("python3")
        .arg(&script)
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
}
