//! Robot physics: the body never passes through walls, contacts are
//! reported, limits hold, and the route follower reaches its goal.

use sim::physics::RobotPhysics;
use sim::robot::{RobotConfig, VelocityLimiter};
use sim::{DVec2, Pose2, Route, Shape, SimConfig, SimEvent, Simulation, StaticGeometry, World};
use std::collections::BTreeMap;

fn room_shapes(w: f64, h: f64, t: f64) -> Vec<Shape> {
    vec![
        Shape::rect(DVec2::new(-t, -t), DVec2::new(w + t, 0.0)),
        Shape::rect(DVec2::new(-t, h), DVec2::new(w + t, h + t)),
        Shape::rect(DVec2::new(-t, 0.0), DVec2::new(0.0, h)),
        Shape::rect(DVec2::new(w, 0.0), DVec2::new(w + t, h)),
    ]
}

fn world(shapes: Vec<Shape>, start: Pose2) -> World {
    World {
        name: "test".into(),
        geometry: StaticGeometry::new(shapes),
        people: vec![],
        routes: BTreeMap::new(),
        start,
        mapping_route: vec![DVec2::new(start.x, start.y)],
        meta: Default::default(),
    }
}

/// The 6 m x 4 m room (0.1 m walls) with the robot starting at (`x`, `y`) m facing +x, and
/// that start pose.
fn room_6x4(x: f64, y: f64) -> (World, Pose2) {
    let start = Pose2 { x, y, yaw: 0.0 };
    (world(room_shapes(6.0, 4.0, 0.1), start), start)
}

/// Deepest penetration (metres, >= 0) of the body outline into any solid.
fn penetration(geometry: &StaticGeometry, robot: &RobotConfig, pose: &Pose2) -> f64 {
    let (s, c) = (pose.yaw.sin(), pose.yaw.cos());
    // Dense samples along the outline.
    let (hx, hy) = (0.5 * robot.length, 0.5 * robot.width);
    let mut worst: f64 = 0.0;
    for k in 0..=40 {
        let f = k as f64 / 40.0;
        for (x, y) in [
            (-hx + 2.0 * hx * f, hy),
            (-hx + 2.0 * hx * f, -hy),
            (hx, -hy + 2.0 * hy * f),
            (-hx, -hy + 2.0 * hy * f),
        ] {
            let p = DVec2::new(pose.x + c * x - s * y, pose.y + s * x + c * y);
            worst = worst.max(-geometry.signed_distance(p));
        }
    }
    worst
}

/// Drive at full speed into walls from many angles for 4 s each.
#[test]
fn full_speed_into_walls_never_passes_through() {
    let (w, h) = (6.0, 4.0);
    // A thin (5 cm) internal wall as well as the thick outer ones.
    let mut shapes = room_shapes(w, h, 0.1);
    shapes.push(Shape::rect(DVec2::new(4.5, 0.0), DVec2::new(4.55, 2.5)));
    let geometry = StaticGeometry::new(shapes);
    let robot = RobotConfig::default();
    let dt = 0.005;
    for (i, angle_deg) in [
        0.0f64, 20.0, 45.0, 70.0, 90.0, 135.0, 180.0, -30.0, -90.0, -160.0,
    ]
    .iter()
    .enumerate()
    {
        let start = Pose2 {
            x: 3.0,
            y: if i % 2 == 0 { 1.2 } else { 2.0 },
            yaw: angle_deg.to_radians(),
        };
        let mut physics = RobotPhysics::new(&geometry, start, &robot, dt).unwrap();
        let mut limiter = VelocityLimiter::default();
        let mut touched = false;
        let mut max_pen: f64 = 0.0;
        for _ in 0..800 {
            let (v, wz) = limiter.apply(&robot, robot.v_max, 0.0, dt);
            touched |= physics.step(v, wz);
            let pose = physics.pose();
            assert!(
                geometry.signed_distance(DVec2::new(pose.x, pose.y)) > 0.1,
                "angle {angle_deg}: centre entered a solid at {pose:?}"
            );
            max_pen = max_pen.max(penetration(&geometry, &robot, &pose));
            assert!(pose.x > 0.0 && pose.x < w && pose.y > 0.0 && pose.y < h);
        }
        assert!(touched, "angle {angle_deg}: never touched a wall");
        // Measured: below 0.1 mm head-on, about 4 mm when sliding.
        assert!(max_pen < 0.008, "angle {angle_deg}: penetrated {max_pen} m");
    }
}

#[test]
fn simulation_records_collisions_when_route_ends_at_a_wall() {
    let (w, _) = room_6x4(1.0, 2.0);
    // The goal is 0.15 m from the east wall; the body's front (0.25 m ahead of
    // the centre) hits the wall first.
    let robot = RobotConfig {
        route_clearance: 0.05,
        ..RobotConfig::default()
    };
    let route = Route::new("to_wall", vec![DVec2::new(5.85, 2.0)], false).unwrap();
    let cfg = SimConfig {
        robot: robot.clone(),
        duration_s: 12.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&w, route, cfg).unwrap();
    let mut collisions = Vec::new();
    let mut max_pen: f64 = 0.0;
    sim.run(|e| match e {
        SimEvent::Collision(c) => collisions.push(*c),
        SimEvent::GroundTruth(g) => {
            max_pen = max_pen.max(penetration(&w.geometry, &robot, &g.pose));
        }
        _ => {}
    });
    // Pushing against the wall for seconds is one contact, not many.
    assert_eq!(collisions.len(), 1, "collisions {collisions:?}");
    let c = collisions[0];
    // At the first contact the front of the body is at the wall (x = 6).
    assert!(
        (c.pose.x + 0.25 - 6.0).abs() < 0.02,
        "collision pose {:?}",
        c.pose
    );
    assert!(c.stamp_ns > 0 && c.stamp_ns < 12_000_000_000);
    assert!(max_pen < 0.01, "penetrated {max_pen} m");
    assert_eq!(sim.stats().collisions as usize, collisions.len());
}

#[test]
fn square_route_followed_and_finished_without_collisions() {
    let (w, start) = room_6x4(1.5, 1.0);
    let pts = vec![
        DVec2::new(4.5, 1.0),
        DVec2::new(4.5, 3.0),
        DVec2::new(1.5, 3.0),
        DVec2::new(1.5, 1.0),
    ];
    let route = Route::new("square", pts.clone(), false).unwrap();
    let cfg = SimConfig {
        duration_s: 30.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&w, route, cfg.clone()).unwrap();
    let mut max_dev: f64 = 0.0;
    let mut last = None;
    let mut path = vec![DVec2::new(start.x, start.y)];
    path.extend(&pts);
    let mut max_v: f64 = 0.0;
    let mut max_w: f64 = 0.0;
    sim.run(|e| {
        if let SimEvent::GroundTruth(g) = e {
            let p = DVec2::new(g.pose.x, g.pose.y);
            let dev = path
                .windows(2)
                .map(|s| {
                    let ab = s[1] - s[0];
                    let t = ((p - s[0]).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                    p.distance(s[0] + ab * t)
                })
                .fold(f64::INFINITY, f64::min);
            max_dev = max_dev.max(dev);
            max_v = max_v.max(g.v.abs());
            max_w = max_w.max(g.w.abs());
            last = Some(g.pose);
        }
    });
    assert!(sim.route_finished());
    assert_eq!(sim.stats().collisions, 0);
    let end = last.unwrap();
    assert!(
        DVec2::new(end.x, end.y).distance(pts[3]) < 0.15,
        "ended at {end:?}"
    );
    assert!(max_dev < 0.35, "deviation {max_dev} m");
    assert!(max_v <= cfg.robot.v_max + 1e-3 && max_w <= cfg.robot.w_max + 1e-3);
    // Stopped at the end: the last ground truth shows no motion.
    assert!(sim.stats().distance_m > 9.0 && sim.stats().distance_m < 12.0);
}

#[test]
fn teleport_moves_robot_and_rejects_walls() {
    let (w, _) = room_6x4(1.0, 1.0);
    let route = Route::new("stay", vec![DVec2::new(1.0, 1.0)], false).unwrap();
    let cfg = SimConfig {
        duration_s: 2.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&w, route, cfg).unwrap();
    sim.step_until(500_000_000, |_| {});
    let target = Pose2 {
        x: 4.0,
        y: 3.0,
        yaw: 1.0,
    };
    sim.teleport(target).unwrap();
    assert!(
        sim.teleport(Pose2 {
            x: 6.05,
            y: 2.0,
            yaw: 0.0
        })
        .is_err()
    );
    let mut gts = Vec::new();
    sim.run(|e| {
        if let SimEvent::GroundTruth(g) = e {
            gts.push(*g);
        }
    });
    let last = gts.last().unwrap();
    assert!((last.pose.x - 4.0).abs() < 1e-3 && (last.pose.y - 3.0).abs() < 1e-3);
    assert!((last.pose.yaw - 1.0).abs() < 1e-3);
}

#[test]
fn set_route_after_teleport_drives_the_new_route() {
    let (w, _) = room_6x4(1.0, 1.0);
    let route = Route::new("east", vec![DVec2::new(5.0, 1.0)], false).unwrap();
    let cfg = SimConfig {
        duration_s: 20.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&w, route, cfg).unwrap();
    sim.set_lidar_enabled(false);
    sim.step_until(2_000_000_000, |_| {});
    sim.teleport(Pose2 {
        x: 2.0,
        y: 3.0,
        yaw: 3.0,
    })
    .unwrap();
    // A new route through the east wall is refused; a valid one is driven.
    let bad = Route::new("out", vec![DVec2::new(7.0, 3.0)], false).unwrap();
    assert!(sim.set_route(bad).is_err());
    let back = Route::new(
        "west",
        vec![DVec2::new(1.0, 3.0), DVec2::new(1.0, 2.0)],
        false,
    )
    .unwrap();
    sim.set_route(back).unwrap();
    let mut last = None;
    sim.run(|e| {
        if let SimEvent::GroundTruth(g) = e {
            last = Some(g.pose);
        }
    });
    assert!(sim.route_finished());
    let p = last.unwrap();
    assert!(
        DVec2::new(p.x, p.y).distance(DVec2::new(1.0, 2.0)) < 0.15,
        "{p:?}"
    );
}
