//! TUM trajectories and the ENM-MCL JSON layout.

use logio::tum::{format_stamp, load_tum, parse_stamp, read_tum, save_tum, write_tum};
use logio::*;

#[test]
fn tum_line_by_hand() {
    // yaw = pi/2 -> q = (0, 0, sin(pi/4), cos(pi/4))
    let p = TumPose::planar(12_000_000_345, 1.5, -2.25, std::f64::consts::FRAC_PI_2);
    let mut out = Vec::new();
    write_tum(&mut out, &[p]).unwrap();
    let line = String::from_utf8(out).unwrap();
    let s = libm::sin(std::f64::consts::FRAC_PI_4);
    let c = libm::cos(std::f64::consts::FRAC_PI_4);
    assert_eq!(line, format!("12.000000345 1.5 -2.25 0 0 0 {s} {c}\n"));
    assert!(line.starts_with("12.000000345 1.5 -2.25 0 0 0 0.7071067811865"));
}

#[test]
fn tum_round_trip_is_exact() {
    let poses: Vec<TumPose> = (0..500u64)
        .map(|i| {
            let t = i as f64 * 0.37;
            TumPose::planar(
                i * 25_000_001 + 7,
                t.cos() * 10.0,
                t.sin() * 3.0,
                t * 2.1 - 9.0,
            )
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("est.tum");
    save_tum(&path, &poses).unwrap();
    let back = load_tum(&path).unwrap();
    assert_eq!(back, poses);
    for (a, b) in back.iter().zip(&poses) {
        let (x, y, yaw) = a.to_planar();
        let (bx, by, byaw) = b.to_planar();
        assert_eq!((x, y), (bx, by));
        assert_eq!(yaw, byaw);
    }
    // planar yaw survives (within wrap)
    let (_, _, yaw) = poses[10].to_planar();
    let want = wrap_angle(10.0 * 0.37 * 2.1 - 9.0);
    assert!((yaw - want).abs() < 1e-12, "{yaw} vs {want}");
}

#[test]
fn tum_reader_accepts_comments_and_evo_style_stamps() {
    let text = "# t x y z qx qy qz qw\n\n1.403636580013555e+09 1 2 3 0 0 0 1\n  5 0 0 0 0 0 0 1\n0.5000000009999 0 0 0 0 0 0 1\n";
    let p = read_tum(text.as_bytes()).unwrap();
    assert_eq!(p.len(), 3);
    assert_eq!(p[0].stamp_ns, 1_403_636_580_013_555_000);
    assert_eq!(p[1].stamp_ns, 5_000_000_000);
    assert_eq!(p[2].stamp_ns, 500_000_000); // truncated past ns
    assert_eq!(p[0].position, [1.0, 2.0, 3.0]);
}

#[test]
fn tum_errors_name_the_line() {
    let e = read_tum("1 2 3\n".as_bytes()).unwrap_err();
    assert!(e.to_string().contains(":1:"), "{e}");
    let e = read_tum("# c\n1 0 0 0 0 0 0 x\n".as_bytes()).unwrap_err();
    assert!(
        e.to_string().contains(":2:") && e.to_string().contains("`x`"),
        "{e}"
    );
    let e = read_tum("-1 0 0 0 0 0 0 1\n".as_bytes()).unwrap_err();
    assert!(e.to_string().contains("time stamp"), "{e}");
    let mut sink = Vec::new();
    let bad = TumPose::planar(0, f64::NAN, 0.0, 0.0);
    assert!(write_tum(&mut sink, &[bad]).is_err());
}

#[test]
fn stamps_format_and_parse() {
    assert_eq!(format_stamp(0), "0.000000000");
    assert_eq!(format_stamp(1_000_000_001), "1.000000001");
    for ns in [
        0u64,
        1,
        999_999_999,
        1_000_000_000,
        1_712_345_678_123_456_789,
    ] {
        assert_eq!(parse_stamp(&format_stamp(ns)), Some(ns));
    }
    assert_eq!(parse_stamp("3"), Some(3_000_000_000));
    assert_eq!(parse_stamp(".5"), Some(500_000_000));
    assert_eq!(parse_stamp("1.5e-3"), Some(1_500_000));
    assert_eq!(parse_stamp("25E-1"), Some(2_500_000_000));
    assert_eq!(parse_stamp("1e99"), None);
    assert_eq!(parse_stamp("0e2000000000"), Some(0));
    assert_eq!(parse_stamp("7e-2000000000"), Some(0));
    assert_eq!(parse_stamp("abc"), None);
    assert_eq!(parse_stamp("."), None);
    assert_eq!(parse_stamp(""), None);
}

fn dataset() -> EnmDataset {
    let beams = 1081;
    EnmDataset {
        num_beams: beams,
        angle_min: -2.356_194_490_192_345,
        angle_max: 2.356_194_490_192_345,
        angle_res: 0.004_363_323_129_985_824,
        max_range: 30.0,
        scans: (0..30)
            .map(|i| {
                let ranges: Vec<f32> = (0..beams)
                    .map(|k| match (k + i) % 50 {
                        0 => f32::INFINITY,
                        1 => f32::NAN,
                        2 => -1.0,
                        _ => 0.3 + (k % 300) as f32 * 0.1,
                    })
                    .collect();
                EnmScan::new(
                    i as f64 * 0.025,
                    [i as f64 * 0.1, 1.0, 0.2],
                    [i as f64 * 0.1 + 0.01, 0.99, 0.21],
                    &ranges,
                )
            })
            .collect(),
    }
}

#[test]
fn enm_json_round_trip_with_documented_invalid_ranges() {
    let ds = dataset();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seq.json");
    ds.save(&path).unwrap();
    let back = EnmDataset::load(&path).unwrap();
    assert_eq!(back.num_beams, ds.num_beams);
    assert_eq!(back.angle_res, ds.angle_res);
    assert_eq!(back.scans.len(), ds.scans.len());
    for (a, b) in back.scans.iter().zip(&ds.scans) {
        assert_eq!(a.timestamp, b.timestamp);
        assert_eq!(a.pose_gt, b.pose_gt);
        assert_eq!(a.odom_reading, b.odom_reading);
        for (ra, rb) in a.range_reading.iter().zip(&b.range_reading) {
            if rb.is_finite() && *rb >= 0.0 {
                assert_eq!(ra, rb);
            } else {
                assert_eq!(*ra, 0.0, "invalid range {rb} must be written as 0.0");
            }
        }
    }
    // the keys are exactly the original layout
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let mut keys: Vec<_> = v.as_object().unwrap().keys().cloned().collect();
    keys.sort();
    assert_eq!(
        keys,
        [
            "angle_max",
            "angle_min",
            "angle_res",
            "max_range",
            "num_beams",
            "scans"
        ]
    );
    let mut skeys: Vec<_> = v["scans"][0].as_object().unwrap().keys().cloned().collect();
    skeys.sort();
    assert_eq!(
        skeys,
        ["odom_reading", "pose_gt", "range_reading", "timestamp"]
    );
    assert_eq!(v["scans"][0]["range_reading"][0], serde_json::json!(0.0));
}

#[test]
fn enm_json_reads_null_ranges_and_rejects_bad_shapes() {
    let text = r#"{"num_beams":3,"angle_min":-1,"angle_max":1,"angle_res":1,"max_range":30,
        "scans":[{"timestamp":0.5,"pose_gt":[1,2,3],"odom_reading":[0,0,0],"range_reading":[1.5,null,2]}]}"#;
    let ds = EnmDataset::from_json_str(text).unwrap();
    assert_eq!(ds.scans[0].range_reading, vec![1.5, 0.0, 2.0]);
    assert_eq!(ds.beam_angle(2), 1.0);
    let wrong = text.replace("\"num_beams\":3", "\"num_beams\":4");
    let e = EnmDataset::from_json_str(&wrong).unwrap_err();
    assert!(e.to_string().contains("num_beams"), "{e}");
    assert!(EnmDataset::from_json_str("{").is_err());
    let e = EnmDataset::load("/definitely/not/here.json").unwrap_err();
    assert!(matches!(e, LogError::Open { .. }));
}
