//! Bad input through the `enmbench` binary: absurd sizes are refused with a
//! clear message (exit 1, or 2 for command-line values) instead of an
//! abort, nonsense values are named with their file and line, and every
//! message says its reason once.

use std::process::Output;

use crate::common;
use common::{enmbench, s, stderr};

/// No part of a `a: b: c` message repeats the part before it ("X: X").
fn assert_said_once(e: &str) {
    for line in e.lines() {
        let parts: Vec<&str> = line.split(": ").collect();
        for w in parts.windows(2) {
            assert_ne!(w[0].trim(), w[1].trim(), "repeated text in: {line}");
        }
    }
}

/// Exit code 1 (an error, not an abort or a panic), stderr with `needles`.
fn assert_error(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {e}");
    assert!(e.starts_with("error: "), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "expected `{n}` in: {e}");
    }
    assert_said_once(&e);
    assert!(e.len() < 1000, "{e}");
}

const ROOM: &str = "start = [1.0, 1.0, 0.0]\n\n[[wall]]\npoints = [[0, 0], [6, 0], [6, 4], [0, 4]]\nclosed = true\n";

#[test]
fn world_sizes_from_the_file_are_bounded_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let thick = dir.path().join("thick.toml");
    std::fs::write(&thick, format!("{ROOM}thickness = 1e9\n")).unwrap();
    let o = enmbench(&["world", s(&thick)]);
    assert_error(&o, &["thick.toml:6:", "wall #1", "check its thickness"]);

    let far = dir.path().join("far.toml");
    std::fs::write(&far, ROOM.replace("[6, 4], [0, 4]", "[6, 4], [1e308, 4]")).unwrap();
    let o = enmbench(&["world", s(&far)]);
    assert_error(
        &o,
        &[
            "far.toml:4:",
            "point 4 [1e308, 4]",
            "beyond the world limit",
        ],
    );
    assert!(!stderr(&o).contains("zero length"), "{}", stderr(&o));

    std::fs::write(
        dir.path().join("m.pgm"),
        [b"P5\n40 40\n255\n".as_slice(), &[0u8; 1600]].concat(),
    )
    .unwrap();
    let yaml = dir.path().join("m.yaml");
    std::fs::write(&yaml, "image: m.pgm\nresolution: 1e6\norigin: [0, 0, 0]\n").unwrap();
    let o = enmbench(&["world", s(&yaml)]);
    assert_error(&o, &["m.yaml:2:", "resolution", "4e7 x 4e7 m"]);
}

#[test]
fn simulating_a_world_with_1e6_m_walls_names_the_map_limit() {
    let dir = tempfile::tempdir().unwrap();
    let long = dir.path().join("long.toml");
    std::fs::write(
        &long,
        ROOM.replace("[6, 0], [6, 4]", "[999000, 0], [999000, 4]"),
    )
    .unwrap();
    let out = dir.path().join("x.mcap");
    let o = enmbench(&[
        "simulate",
        "--world",
        s(&long),
        "--duration",
        "1",
        "--out",
        s(&out),
    ]);
    assert_error(
        &o,
        &[
            "long.toml",
            "/map",
            "cells, more than the limit of 2.5e8",
            "make the world smaller",
        ],
    );
    assert!(!out.exists());
}

#[test]
fn a_huge_duration_on_the_command_line_is_refused_compactly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.mcap");
    let o = enmbench(&[
        "simulate",
        "--world",
        "box_room",
        "--duration",
        "1e308",
        "--out",
        s(&out),
    ]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("--duration") && e.contains("longer than the maximum of 1000000 s"),
        "{e}"
    );
    assert!(!e.contains("0000000000"), "{e}");
    assert!(!out.exists());
}

#[test]
fn enm_json_with_a_bad_angle_res_is_refused_and_odometry_is_optional() {
    let dir = tempfile::tempdir().unwrap();
    // Five scans of 181 beams in a 4 m x 4 m square room, without odometry.
    let n = 181usize;
    let res = std::f64::consts::PI / 180.0;
    let amin = -std::f64::consts::FRAC_PI_2;
    let scans: Vec<serde_json::Value> = (0..5)
        .map(|k| {
            let x = 0.1 * k as f64;
            let ranges: Vec<f64> = (0..n)
                .map(|i| {
                    let (dy, dx) = (amin + i as f64 * res).sin_cos();
                    let tx = if dx > 1e-9 {
                        (2.0 - x) / dx
                    } else if dx < -1e-9 {
                        (-2.0 - x) / dx
                    } else {
                        f64::INFINITY
                    };
                    let ty = if dy.abs() > 1e-9 {
                        2.0 / dy.abs()
                    } else {
                        f64::INFINITY
                    };
                    tx.min(ty)
                })
                .collect();
            serde_json::json!({"timestamp": 0.1 * k as f64, "pose_gt": [x, 0.0, 0.0],
                               "range_reading": ranges})
        })
        .collect();
    let mut data = serde_json::json!({
        "num_beams": n, "angle_min": amin, "angle_max": amin + (n - 1) as f64 * res,
        "angle_res": res, "max_range": 30.0, "scans": scans,
    });
    let good = dir.path().join("no_odom.json");
    std::fs::write(&good, data.to_string()).unwrap();
    let model = dir.path().join("m.safetensors");
    let o = enmbench(&[
        "train",
        "--input",
        s(&good),
        "--out",
        s(&model),
        "--iterations",
        "3",
        "--frame-step",
        "1",
        "--batch-rays",
        "64",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(model.is_file());
    let zero_stride = dir.path().join("zero_stride.safetensors");
    let o = enmbench(&[
        "train",
        "--input",
        s(&good),
        "--out",
        s(&zero_stride),
        "--eikonal-stride",
        "0",
    ]);
    assert_error(&o, &["eikonal_stride must be >= 1"]);
    assert!(!zero_stride.exists());

    for (value, needle) in [
        (serde_json::json!(0.0), "angle_res must be > 0"),
        (serde_json::json!(-0.01), "angle_res must be > 0"),
        (serde_json::json!(res * 2.0), "inconsistent"),
    ] {
        data["angle_res"] = value;
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, data.to_string()).unwrap();
        let o = enmbench(&[
            "train",
            "--input",
            s(&bad),
            "--out",
            s(&dir.path().join("bad.safetensors")),
        ]);
        assert_error(&o, &["bad.json", needle]);
    }
}

#[test]
fn messages_say_their_reason_once() {
    let dir = tempfile::tempdir().unwrap();
    let unknown = dir.path().join("unknown_key.toml");
    std::fs::write(&unknown, format!("colour = 3\n{ROOM}")).unwrap();
    let em = dir.path().join("em");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["world", s(&unknown)], "unknown field `colour`"),
        (vec!["world", "/nonexistent/w.toml"], "/nonexistent/w.toml"),
        (
            vec![
                "train",
                "--input",
                "/nonexistent/d.json",
                "--out",
                "/tmp/never-written.safetensors",
            ],
            "/nonexistent/d.json",
        ),
        (
            vec![
                "train",
                "--input",
                "/nonexistent/d.mcap",
                "--out",
                "/tmp/never-written.safetensors",
            ],
            "/nonexistent/d.mcap",
        ),
        (
            vec![
                "eval-map",
                "--model",
                s(&unknown),
                "--world",
                "box_room",
                "--out",
                s(&em),
            ],
            "not a safetensors",
        ),
        (vec!["report", "/nonexistent/results"], "does not exist"),
    ];
    for (args, needle) in cases {
        let o = enmbench(&args);
        assert_error(&o, &[needle]);
    }
}

#[test]
fn eval_map_sample_counts_are_bounded() {
    for (flag, value, needle) in [
        ("--band-points", "1000000000000", "--band-points"),
        ("--rays-per-pose", "100000000", "rays, more than the limit"),
    ] {
        let o = enmbench(&[
            "eval-map",
            "--model",
            "/nonexistent/m.safetensors",
            "--world",
            "box_room",
            flag,
            value,
        ]);
        assert_error(&o, &[needle]);
    }
}
