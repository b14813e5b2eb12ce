//! Sweep de-skew: beam poses interpolated between the first-beam and the
//! last-beam laser pose, checked against hand-computed end points in the
//! analytic box room and against the exact SDF for a fast-turning scan.

use crate::common;

use enm::PosedScan;
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

fn scan(first: [f64; 3], last: Option<[f64; 3]>, angle_min: f32, inc: f32, n: usize) -> PosedScan {
    let mut s = PosedScan {
        laser_pose: first,
        sweep_end_pose: last,
        angle_min,
        angle_increment: inc,
        range_min: 0.02,
        range_max: 30.0,
        ranges: vec![0.0; n],
    };
    // Ranges from the exact ray caster at each beam's true pose.
    for i in 0..n {
        let ([x, y], a) = s.beam(i);
        s.ranges[i] = common::cast(x, y, a) as f32;
    }
    s
}

fn close(p: [f64; 2], want: [f64; 2], tol: f64, what: &str) {
    let e = (p[0] - want[0]).hypot(p[1] - want[1]);
    assert!(
        e < tol,
        "{what}: end point {p:?}, expected {want:?} (error {e:e} m)"
    );
}

#[test]
fn rotating_scan_end_points_match_hand_computed_points() {
    // The laser turns a quarter turn during the sweep, all beams at laser
    // angle 0: beam 0 looks along +x, beam 1 along 45 deg, beam 2 along +y.
    let s = scan([1.0, 1.0, 0.0], Some([1.0, 1.0, FRAC_PI_2]), 0.0, 0.0, 3);
    assert!((s.beam(1).1 - FRAC_PI_4).abs() < 1e-15);
    close(
        s.end_point(0).unwrap(),
        [8.0, 1.0],
        1e-5,
        "beam 0 (east wall)",
    );
    close(
        s.end_point(1).unwrap(),
        [3.0, 3.0],
        1e-5,
        "beam 1 (box face)",
    );
    close(
        s.end_point(2).unwrap(),
        [1.0, 6.0],
        1e-5,
        "beam 2 (north wall)",
    );
    // Without the de-skew the same ranges land elsewhere (all along +x).
    let mut skewed = s.clone();
    skewed.sweep_end_pose = None;
    let p = skewed.end_point(2).unwrap();
    assert!((p[0] - 1.0).abs() > 1.0, "{p:?}");
}

#[test]
fn translating_scan_end_points_match_hand_computed_points() {
    // Moving 1 m along +x during the sweep, beams looking along +y.
    let n = 5;
    let s = scan(
        [1.0, 1.0, 0.0],
        Some([2.0, 1.0, 0.0]),
        FRAC_PI_2 as f32,
        0.0,
        n,
    );
    for i in 0..n {
        let want = [1.0 + i as f64 / (n - 1) as f64, 6.0];
        close(s.end_point(i).unwrap(), want, 1e-5, &format!("beam {i}"));
    }
    assert_eq!(s.beam_pose(n - 1), [2.0, 1.0, 0.0]);
    assert_eq!(s.beam_pose(0), [1.0, 1.0, 0.0]);
}

#[test]
fn yaw_is_interpolated_along_the_shortest_arc() {
    // From +3.0 rad to -3.0 rad the short way is +0.283 rad through pi.
    let s = scan([6.0, 4.5, 3.0], Some([6.0, 4.5, -3.0]), 0.0, 0.0, 3);
    let yaw_mid = s.beam_pose(1)[2];
    assert!((yaw_mid - PI).abs() < 1e-12, "mid-sweep yaw {yaw_mid}");
    // Looking along -x from (6, 4.5): the west wall at x = 0.
    close(s.end_point(1).unwrap(), [0.0, 4.5], 1e-5, "mid beam");
}

#[test]
fn fast_turning_full_scan_end_points_lie_on_surfaces() {
    // 1081 beams over 270 deg while turning 0.5 rad and moving 0.3 m.
    let inc = 0.25f32.to_radians();
    let s = scan(
        [2.0, 1.2, 0.4],
        Some([2.3, 1.1, 0.9]),
        -135f32.to_radians(),
        inc,
        1081,
    );
    let mut skewed = s.clone();
    skewed.sweep_end_pose = None;
    let (mut valid, mut off) = (0, 0);
    for i in 0..s.ranges.len() {
        let Some([x, y]) = s.end_point(i) else {
            continue;
        };
        valid += 1;
        // Exact surfaces: |SDF| is zero up to the f32 range rounding.
        let d = common::sdf(x, y).abs();
        assert!(
            d < 1e-5,
            "beam {i}: de-skewed end point ({x}, {y}) is {d} m off"
        );
        let [xs, ys] = skewed.end_point(i).unwrap();
        if common::sdf(xs, ys).abs() > 0.01 {
            off += 1;
        }
    }
    assert_eq!(valid, 1081);
    assert!(off > 500, "only {off} skewed end points are > 1 cm off");
}

#[test]
fn non_finite_sweep_end_pose_is_an_error() {
    let mut scans = common::box_room_scans(2, 1);
    scans[1].sweep_end_pose = Some([f64::NAN, 0.0, 0.0]);
    let cfg = enm::TrainConfig {
        iterations: 1,
        batch_rays: 8,
        frame_step: 1,
        ..Default::default()
    };
    let err = enm::train(&scans, &cfg, &mut |_| {}).unwrap_err();
    assert!(
        matches!(err, enm::EnmError::BadScan { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("sweep end pose"), "{err}");
}

#[test]
fn data_hash_depends_on_the_sweep_end_pose() {
    let a = common::box_room_scans(2, 1);
    let mut b = a.clone();
    b[0].sweep_end_pose = Some(b[0].laser_pose);
    assert_ne!(enm::train::data_hash(&a), enm::train::data_hash(&b));
}
