//! Wheel odometry drift over ~100 m: inside the documented bounds, never
//! zero, growing with distance; and the error sources each matter.

use sim::{
    DVec2, OdometryConfig, Pose2, Route, Shape, SimConfig, SimEvent, Simulation, StaticGeometry,
    World,
};
use std::collections::BTreeMap;

fn big_room() -> World {
    let (w, h, t) = (14.0, 10.0, 0.2);
    let shapes = vec![
        Shape::rect(DVec2::new(-t, -t), DVec2::new(w + t, 0.0)),
        Shape::rect(DVec2::new(-t, h), DVec2::new(w + t, h + t)),
        Shape::rect(DVec2::new(-t, 0.0), DVec2::new(0.0, h)),
        Shape::rect(DVec2::new(w, 0.0), DVec2::new(w + t, h)),
    ];
    World {
        name: "odometry_room".into(),
        geometry: StaticGeometry::new(shapes),
        people: vec![],
        routes: BTreeMap::new(),
        start: Pose2 {
            x: 2.0,
            y: 2.0,
            yaw: 0.0,
        },
        mapping_route: vec![],
        meta: Default::default(),
    }
}

/// A 100 m tour: a zig-zag of straights and turns in both directions.
fn tour() -> Route {
    let lap = [
        (12.0, 2.0),
        (12.0, 8.0),
        (8.0, 8.0),
        (8.0, 4.0),
        (4.0, 4.0),
        (4.0, 8.0),
        (2.0, 8.0),
        (2.0, 2.0),
    ];
    // One lap is 10 + 6 + 4 + 4 + 4 + 4 + 2 + 6 = 40 m; 2.5 laps = 100 m.
    let mut pts = Vec::new();
    for k in 0..3 {
        for (i, &(x, y)) in lap.iter().enumerate() {
            if k == 2 && i > 3 {
                break;
            }
            pts.push(DVec2::new(x, y));
        }
    }
    Route::new("tour", pts, false).unwrap()
}

/// Pose of `b` relative to `a`: `a^-1 * b`.
fn relative(a: &Pose2, b: &Pose2) -> Pose2 {
    let (s, c) = (a.yaw.sin(), a.yaw.cos());
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    Pose2 {
        x: c * dx + s * dy,
        y: -s * dx + c * dy,
        yaw: b.yaw - a.yaw,
    }
}

/// One odometry sample with the ground truth at its stamp.
#[derive(Clone, Copy)]
struct Sample {
    /// Distance driven so far (metres).
    dist: f64,
    /// Odometry pose (`odom`).
    odom: Pose2,
    /// Ground truth relative to the start pose (the `odom` frame's truth).
    truth: Pose2,
}

impl Sample {
    fn position_error(&self) -> f64 {
        DVec2::new(self.odom.x - self.truth.x, self.odom.y - self.truth.y).length()
    }
    fn yaw_error(&self) -> f64 {
        planar::wrap_angle_shifted(self.odom.yaw - self.truth.yaw).abs()
    }
}

fn drift_curve(odometry: OdometryConfig, seed: u64) -> Vec<Sample> {
    let world = big_room();
    let cfg = SimConfig {
        odometry,
        seed,
        duration_s: 200.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&world, tour(), cfg).unwrap();
    sim.set_lidar_enabled(false);
    let start = world.start;
    let mut gt: Option<Pose2> = None;
    let mut last_gt_xy: Option<DVec2> = None;
    let mut dist = 0.0;
    let mut out = Vec::new();
    sim.run(|e| match e {
        SimEvent::GroundTruth(g) => {
            let p = DVec2::new(g.pose.x, g.pose.y);
            if let Some(q) = last_gt_xy {
                dist += p.distance(q);
            }
            last_gt_xy = Some(p);
            gt = Some(g.pose);
        }
        SimEvent::Odometry(o) => {
            // Ground truth at the same stamp comes first.
            out.push(Sample {
                dist,
                odom: o.pose,
                truth: relative(&start, &gt.unwrap()),
            });
        }
        _ => {}
    });
    assert!(sim.route_finished(), "tour not finished in time");
    out
}

/// Mean translational relative pose error over all stretches of `len`
/// metres (KITTI-style).
fn relative_error(curve: &[Sample], len: f64) -> f64 {
    let (mut sum, mut n) = (0.0, 0);
    for i in (0..curve.len()).step_by(10) {
        let Some(j) = (i..curve.len()).find(|&j| curve[j].dist - curve[i].dist >= len) else {
            break;
        };
        let o = relative(&curve[i].odom, &curve[j].odom);
        let t = relative(&curve[i].truth, &curve[j].truth);
        sum += DVec2::new(o.x - t.x, o.y - t.y).length();
        n += 1;
    }
    assert!(n > 10, "too few stretches of {len} m");
    sum / n as f64
}

#[test]
fn drift_over_100_m_is_realistic_and_grows() {
    for seed in 0..4 {
        let curve = drift_curve(OdometryConfig::default(), seed);
        let total = curve.last().unwrap().dist;
        assert!((95.0..110.0).contains(&total), "drove {total} m");
        // Documented bounds (odometry module docs): over a 100 m run the
        // position error peaks between 0.1 and 3 m; the final yaw error is
        // below 0.2 rad.
        let peak = curve.iter().map(Sample::position_error).fold(0.0, f64::max);
        let yaw = curve.last().unwrap().yaw_error();
        assert!(peak > 0.1 && peak < 3.0, "seed {seed}: peak error {peak} m");
        assert!(yaw > 1e-4 && yaw < 0.2, "seed {seed}: yaw error {yaw} rad");
        // Never exactly zero once moving.
        assert!(
            curve
                .iter()
                .filter(|c| c.dist > 1.0)
                .all(|c| c.position_error() > 0.0)
        );
        // The error over a stretch grows with its length.
        let (r5, r20, r60) = (
            relative_error(&curve, 5.0),
            relative_error(&curve, 20.0),
            relative_error(&curve, 60.0),
        );
        eprintln!(
            "seed {seed}: peak {peak:.3} m, final yaw {yaw:.4} rad, RPE 5/20/60 m: {r5:.4} {r20:.4} {r60:.4} m"
        );
        assert!(
            r5 > 0.0 && r20 > 1.5 * r5 && r60 > 1.5 * r20,
            "seed {seed}: {r5} {r20} {r60}"
        );
    }
}

#[test]
fn ideal_odometry_only_quantizes_and_each_error_source_matters() {
    let final_err = |cfg: OdometryConfig| {
        drift_curve(cfg, 5)
            .iter()
            .map(Sample::position_error)
            .fold(0.0, f64::max)
    };
    let ideal = final_err(OdometryConfig::default().ideal());
    // Quantization (0.12 mm per tick) alone leaves centimetres at most.
    assert!(ideal < 0.05, "ideal odometry drifted {ideal} m");
    let mut radius = OdometryConfig::default().ideal();
    radius.radius_scale_left = 1.002;
    let mut base = OdometryConfig::default().ideal();
    base.wheel_base_scale = 1.01;
    let mut slip = OdometryConfig::default().ideal();
    slip.slip_variance_per_m = 1e-6;
    for (name, cfg) in [("radius", radius), ("wheel base", base), ("slip", slip)] {
        let e = final_err(cfg);
        assert!(
            e > 3.0 * ideal && e > 0.05,
            "{name} error {e} vs ideal {ideal}"
        );
    }
}

#[test]
fn odometry_rate_and_twist() {
    let world = big_room();
    let cfg = SimConfig {
        duration_s: 4.0,
        ..SimConfig::default()
    };
    let route = Route::new("line", vec![DVec2::new(12.0, 2.0)], false).unwrap();
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    let mut odo = Vec::new();
    sim.run(|e| {
        if let SimEvent::Odometry(o) = e {
            odo.push(*o);
        }
    });
    // 50 Hz over [0, 4] s inclusive.
    assert_eq!(odo.len(), 201);
    for w in odo.windows(2) {
        assert_eq!(w[1].stamp_ns - w[0].stamp_ns, 20_000_000);
    }
    assert_eq!(odo[0].pose, Pose2::default());
    // Twist integrates to the pose change (straight line).
    let integrated: f64 = odo.iter().skip(1).map(|o| o.v * 0.02).sum();
    let last = odo.last().unwrap();
    let travelled = last.pose.x.hypot(last.pose.y);
    assert!(
        (integrated - travelled).abs() < 1e-3 * travelled,
        "{integrated} vs {travelled}"
    );
    assert!(last.v > 0.5 && last.v < 0.81);
}
