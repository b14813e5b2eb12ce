//! LiDAR: analytic ranges in a box room, noise statistics, REP 117 values,
//! and motion during the sweep against per-beam reference casts.

use sim::lidar::{Lidar, LidarConfig, PoseHistory, PoseSample};
use sim::noise::NoiseRng;
use sim::{
    DVec2, Person, Pose2, Route, Shape, SimConfig, SimEvent, Simulation, StaticGeometry, World,
};
use std::collections::BTreeMap;

/// A room with inner faces at x = 0, w and y = 0, h (walls 0.2 m thick,
/// outside), plus extra shapes.
fn room(w: f64, h: f64, extra: Vec<Shape>, start: Pose2, people: Vec<Person>) -> World {
    let t = 0.2;
    let mut shapes = vec![
        Shape::rect(DVec2::new(-t, -t), DVec2::new(w + t, 0.0)),
        Shape::rect(DVec2::new(-t, h), DVec2::new(w + t, h + t)),
        Shape::rect(DVec2::new(-t, 0.0), DVec2::new(0.0, h)),
        Shape::rect(DVec2::new(w, 0.0), DVec2::new(w + t, h)),
    ];
    shapes.extend(extra);
    World {
        name: "test_room".into(),
        geometry: StaticGeometry::new(shapes),
        people,
        routes: BTreeMap::new(),
        start,
        mapping_route: vec![DVec2::new(start.x, start.y)],
        meta: Default::default(),
    }
}

/// Stand still at the start for `duration` seconds and collect the scans.
fn standing_scans(
    world: &World,
    lidar: LidarConfig,
    duration: f64,
    seed: u64,
) -> Vec<sim::LaserScan> {
    let route = Route::new(
        "stay",
        vec![DVec2::new(world.start.x, world.start.y)],
        false,
    )
    .unwrap();
    let cfg = SimConfig {
        lidar,
        duration_s: duration,
        seed,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(world, route, cfg).unwrap();
    let mut scans = Vec::new();
    sim.run(|e| {
        if let SimEvent::Scan(s) = e {
            scans.push(s.clone());
        }
    });
    scans
}

/// Distance from `o` along the direction `a` to the inside of the box
/// [0, w] x [0, h].
fn box_distance(o: DVec2, a: f64, w: f64, h: f64) -> f64 {
    let d = DVec2::new(a.cos(), a.sin());
    let mut t = f64::INFINITY;
    if d.x > 1e-12 {
        t = t.min((w - o.x) / d.x);
    }
    if d.x < -1e-12 {
        t = t.min(-o.x / d.x);
    }
    if d.y > 1e-12 {
        t = t.min((h - o.y) / d.y);
    }
    if d.y < -1e-12 {
        t = t.min(-o.y / d.y);
    }
    t
}

fn laser_origin(start: &Pose2, cfg: &LidarConfig) -> DVec2 {
    DVec2::new(
        start.x + start.yaw.cos() * cfg.mount_x - start.yaw.sin() * cfg.mount_y,
        start.y + start.yaw.sin() * cfg.mount_x + start.yaw.cos() * cfg.mount_y,
    )
}

#[test]
fn box_room_ranges_match_analytic_without_noise() {
    let (w, h) = (6.0, 4.0);
    let start = Pose2 {
        x: 2.1,
        y: 1.7,
        yaw: 0.4,
    };
    let world = room(w, h, vec![], start, vec![]);
    let mut cfg = LidarConfig::default().noiseless();
    cfg.mount_y = 0.03;
    cfg.mount_yaw = 0.1;
    let scans = standing_scans(&world, cfg.clone(), 0.5, 1);
    assert_eq!(scans.len(), 20);
    let o = laser_origin(&start, &cfg);
    let mut max_err: f64 = 0.0;
    for scan in &scans {
        assert_eq!(scan.ranges.len(), 1081);
        for (i, &r) in scan.ranges.iter().enumerate() {
            let a = start.yaw + cfg.mount_yaw + cfg.angle_min + i as f64 * cfg.angle_increment;
            let truth = box_distance(o, a, w, h);
            assert!(r.is_finite(), "beam {i}: {r}");
            max_err = max_err.max((r as f64 - truth).abs());
        }
    }
    assert!(max_err < 1e-3, "max error {max_err} m");
    // The beam angles are those of the message.
    let s = &scans[0];
    assert!((s.angle_min as f64 - cfg.angle_min).abs() < 1e-6);
    assert!((s.angle_max as f64 - 135f64.to_radians()).abs() < 1e-6);
    assert!((s.time_increment as f64 - 0.025 / 1440.0).abs() < 1e-10);
    assert!((s.scan_time - 0.025).abs() < 1e-9);
}

#[test]
fn noise_std_matches_sigma_near_and_far_and_dropouts() {
    let (w, h) = (24.0, 4.0);
    let start = Pose2 {
        x: 1.5,
        y: 2.0,
        yaw: 0.0,
    };
    let world = room(w, h, vec![], start, vec![]);
    let cfg = LidarConfig {
        dropout_probability: 0.002,
        ..LidarConfig::default()
    };
    let scans = standing_scans(&world, cfg.clone(), 2.0, 7);
    assert_eq!(scans.len(), 80);
    let o = laser_origin(&start, &cfg);
    let (mut near, mut far) = (Vec::new(), Vec::new());
    let (mut nans, mut total) = (0usize, 0usize);
    for scan in &scans {
        for (i, &r) in scan.ranges.iter().enumerate() {
            total += 1;
            if r.is_nan() {
                nans += 1;
                continue;
            }
            let a = start.yaw + cfg.angle_min + i as f64 * cfg.angle_increment;
            let truth = box_distance(o, a, w, h);
            let res = r as f64 - truth;
            // Stay away from the switch range so the sigma is unambiguous.
            if truth < 9.5 {
                near.push(res);
            } else if truth > 10.5 {
                far.push(res);
            }
        }
    }
    let stats = |v: &[f64]| {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
        (m, var.sqrt())
    };
    let (m_near, s_near) = stats(&near);
    let (m_far, s_far) = stats(&far);
    assert!(
        near.len() > 10_000 && far.len() > 2_000,
        "{} {}",
        near.len(),
        far.len()
    );
    assert!((s_near / 0.03 - 1.0).abs() < 0.1, "near std {s_near}");
    assert!((s_far / 0.05 - 1.0).abs() < 0.1, "far std {s_far}");
    assert!(
        m_near.abs() < 0.002 && m_far.abs() < 0.005,
        "means {m_near} {m_far}"
    );
    // Dropouts: expected total * p = 173; allow a wide binomial band.
    let expected = total as f64 * 0.002;
    assert!(
        (nans as f64) > 0.6 * expected && (nans as f64) < 1.4 * expected,
        "{nans} NaNs of {total}"
    );
}

#[test]
fn rep117_special_values() {
    // A long room (no return beyond 30 m along +x) and a small post right in
    // front of the laser (closer than range_min).
    let start = Pose2 {
        x: 1.0,
        y: 2.0,
        yaw: 0.0,
    };
    let post = Shape::Circle {
        center: DVec2::new(1.0 + 0.2 + 0.08, 5.0),
        radius: 0.01,
    };
    let start = Pose2 { y: 5.0, ..start };
    let world = room(60.0, 10.0, vec![post], start, vec![]);
    let scans = standing_scans(&world, LidarConfig::default().noiseless(), 0.1, 1);
    let s = &scans[0];
    let mid = 540;
    assert_eq!(
        s.ranges[mid],
        f32::NEG_INFINITY,
        "post closer than range_min"
    );
    // Beams 8.5 deg off-axis pass the post; the far wall is 58 m away and
    // the side walls are hit beyond 30 m.
    let off = 540 + 34;
    assert_eq!(
        s.ranges[off],
        f32::INFINITY,
        "beyond range_max: {}",
        s.ranges[off]
    );
}

/// Reference laser pose at time `t`: interpolate the samples by hand.
fn reference_pose(samples: &[PoseSample], t: f64, mount: &Pose2) -> (DVec2, f64) {
    let k = samples.iter().rposition(|s| s.t <= t).unwrap();
    let a = samples[k];
    let (x, y, yaw) = if k + 1 < samples.len() && samples[k + 1].epoch == a.epoch {
        let b = samples[k + 1];
        let f = (t - a.t) / (b.t - a.t);
        (
            a.x + f * (b.x - a.x),
            a.y + f * (b.y - a.y),
            a.yaw + f * (b.yaw - a.yaw),
        )
    } else {
        (a.x, a.y, a.yaw)
    };
    let o = DVec2::new(
        x + yaw.cos() * mount.x - yaw.sin() * mount.y,
        y + yaw.sin() * mount.x + yaw.cos() * mount.y,
    );
    (o, yaw + mount.yaw)
}

fn ray_circle(o: DVec2, d: DVec2, c: DVec2, r: f64) -> Option<f64> {
    // Solve |o + t d - c| = r for the smallest t >= 0, from outside.
    let oc = o - c;
    let b = oc.dot(d);
    let cc = oc.dot(oc) - r * r;
    let disc = b * b - cc;
    if cc <= 0.0 || disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t >= 0.0).then_some(t)
}

/// Cast every beam on its own (geometry BVH + people at the beam time) and
/// compare with the scan.
fn check_scan_against_reference(
    lidar: &mut Lidar,
    geometry: &StaticGeometry,
    people: &[Person],
    history: &PoseHistory,
    stamp_ns: u64,
) -> usize {
    let cfg = lidar.config().clone();
    let samples: Vec<PoseSample> = history.samples().iter().copied().collect();
    let scan = lidar
        .scan(stamp_ns, history, people)
        .expect("history covers the sweep");
    let mut checked = 0;
    for (i, &r) in scan.ranges.iter().enumerate() {
        let t = stamp_ns as f64 * 1e-9 + i as f64 * cfg.time_increment();
        let (o, laser_yaw) = reference_pose(&samples, t, &cfg.mount());
        if geometry.signed_distance(o) < 0.01 {
            continue; // origin inside a solid: contracts differ there
        }
        let a = laser_yaw + cfg.angle_min + i as f64 * cfg.angle_increment;
        let d = DVec2::new(a.cos(), a.sin());
        // The geometry's brute-force reference cast (every shape clipped
        // independently).
        let mut best = geometry.ray_cast_brute_force(o, d, cfg.range_max);
        for p in people {
            if let Some(c) = p.position_at(t)
                && let Some(tc) = ray_circle(o, d, c, p.radius)
                && tc < cfg.range_max
            {
                best = Some(best.map_or(tc, |b: f64| b.min(tc)));
            }
        }
        match best {
            Some(b) if b >= cfg.range_min => {
                assert!(
                    (r as f64 - b).abs() < 1e-4 * (1.0 + b),
                    "beam {i} at t {t}: scan {r} vs reference {b}"
                );
            }
            Some(_) => assert_eq!(r, f32::NEG_INFINITY, "beam {i}"),
            None => assert_eq!(r, f32::INFINITY, "beam {i}: reference no hit, scan {r}"),
        }
        checked += 1;
    }
    checked
}

/// Unicycle trajectory sampled at `dt`, starting at `p0` with constant
/// (v, w).
fn unicycle_history(p0: Pose2, v: f64, w: f64, t_start: f64, dt: f64, steps: usize) -> PoseHistory {
    let mut h = PoseHistory::new();
    let (mut x, mut y, mut yaw) = (p0.x, p0.y, p0.yaw);
    for k in 0..=steps {
        h.push(PoseSample {
            t: t_start + k as f64 * dt,
            x,
            y,
            yaw,
            epoch: 0,
        });
        let mid = yaw + 0.5 * w * dt;
        x += v * dt * mid.cos();
        y += v * dt * mid.sin();
        yaw += w * dt;
    }
    h
}

#[test]
fn motion_during_sweep_matches_per_beam_casts() {
    let start = Pose2 {
        x: 3.0,
        y: 2.0,
        yaw: 3.0, // crosses +-pi while turning
    };
    let extra = vec![
        Shape::oriented_box(DVec2::new(6.0, 3.2), DVec2::new(0.8, 0.5), 0.3),
        Shape::Circle {
            center: DVec2::new(1.2, 3.1),
            radius: 0.3,
        },
        Shape::rect(DVec2::new(4.0, 0.0), DVec2::new(4.2, 1.0)),
    ];
    let walker = Person {
        radius: 0.25,
        path: vec![DVec2::new(0.5, 0.6), DVec2::new(7.5, 0.6)],
        speed: 1.4,
        start_time: 0.0,
        looped: false,
    };
    let world = room(8.0, 4.0, extra, start, vec![walker]);
    let cfg = LidarConfig::default().noiseless();
    let mut lidar = Lidar::new(cfg.clone(), &world.geometry, 3);
    // Fast turn and drive: 0.8 m/s, 1.5 rad/s, physics samples every 5 ms.
    let history = unicycle_history(start, 0.8, 1.5, 0.0, 0.005, 40);
    let mut checked = 0;
    for stamp_ns in [
        0u64,
        25_000_000,
        50_000_000,
        75_000_000,
        100_000_000,
        175_000_000,
    ] {
        checked += check_scan_against_reference(
            &mut lidar,
            &world.geometry,
            &world.people,
            &history,
            stamp_ns,
        );
    }
    assert!(checked > 5000);
    // The motion matters: a scan from the frozen pose at the stamp differs.
    let moving = lidar.scan(0, &history, &world.people).unwrap();
    let frozen = lidar
        .scan(
            0,
            &unicycle_history(start, 0.0, 0.0, 0.0, 0.005, 40),
            &world.people,
        )
        .unwrap();
    let max_diff = moving
        .ranges
        .iter()
        .zip(&frozen.ranges)
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        max_diff > 0.05,
        "sweep motion changed ranges by only {max_diff} m"
    );
}

#[test]
fn random_worlds_and_motions_match_per_beam_casts() {
    let mut rng = NoiseRng::from_parts(99, 1);
    let mut checked = 0;
    for _world in 0..12 {
        let (w, h) = (4.0 + 16.0 * rng.uniform(), 4.0 + 10.0 * rng.uniform());
        let mut extra = Vec::new();
        for _ in 0..(5 + (rng.uniform() * 40.0) as usize) {
            let c = DVec2::new(rng.uniform() * w, rng.uniform() * h);
            if rng.uniform() < 0.3 {
                extra.push(Shape::Circle {
                    center: c,
                    radius: 0.05 + 0.5 * rng.uniform(),
                });
            } else {
                let size = DVec2::new(0.05 + 2.0 * rng.uniform(), 0.05 + 1.0 * rng.uniform());
                extra.push(Shape::oriented_box(c, size, 6.3 * rng.uniform()));
            }
        }
        let people: Vec<Person> = (0..3)
            .map(|_| Person {
                radius: 0.2 + 0.1 * rng.uniform(),
                path: vec![
                    DVec2::new(rng.uniform() * w, rng.uniform() * h),
                    DVec2::new(rng.uniform() * w, rng.uniform() * h),
                    DVec2::new(rng.uniform() * w, rng.uniform() * h),
                ],
                speed: 2.0 * rng.uniform(),
                start_time: 0.05 * rng.uniform(),
                looped: true,
            })
            .collect();
        let start = Pose2 {
            x: 0.5 + (w - 1.0) * rng.uniform(),
            y: 0.5 + (h - 1.0) * rng.uniform(),
            yaw: 6.3 * rng.uniform() - 3.15,
        };
        let world = room(w, h, extra, start, people);
        let mut cfg = LidarConfig::default().noiseless();
        cfg.mount_x = 0.3 * rng.uniform();
        cfg.mount_y = 0.1 * (rng.uniform() - 0.5);
        cfg.mount_yaw = rng.uniform() - 0.5;
        cfg.range_max = 3.0 + 27.0 * rng.uniform();
        let mut lidar = Lidar::new(cfg, &world.geometry, 1);
        let v = 2.0 * (rng.uniform() - 0.5);
        let wz = 6.0 * (rng.uniform() - 0.5);
        let dt = [0.001, 0.005, 0.01][(rng.uniform() * 3.0) as usize];
        let history = unicycle_history(start, v, wz, 0.0, dt, (0.06 / dt) as usize + 2);
        checked += check_scan_against_reference(
            &mut lidar,
            &world.geometry,
            &world.people,
            &history,
            10_000_000,
        );
    }
    assert!(checked > 8000, "{checked}");
}

#[test]
fn history_interpolation_and_teleport_epochs() {
    let mut h = PoseHistory::new();
    let s = |t: f64, x: f64, yaw: f64, epoch: u32| PoseSample {
        t,
        x,
        y: 0.0,
        yaw,
        epoch,
    };
    h.push(s(0.0, 0.0, 3.0, 0));
    h.push(s(0.01, 1.0, 3.4, 0));
    // Teleport at t = 0.01: new epoch at the same time.
    h.push(s(0.01, 5.0, 0.0, 1));
    h.push(s(0.02, 6.0, 0.0, 1));
    let p = h.pose_at(0.005).unwrap();
    assert!((p.x - 0.5).abs() < 1e-12);
    // 3.2 rad wraps to 3.2 - 2 pi.
    assert!((p.yaw - (3.2 - 2.0 * std::f64::consts::PI)).abs() < 1e-12);
    assert!((h.pose_at(0.01).unwrap().x - 5.0).abs() < 1e-12);
    assert!((h.pose_at(0.015).unwrap().x - 5.5).abs() < 1e-12);
    assert!(h.pose_at(-0.001).is_none());
    assert!(h.pose_at(0.03).is_none());
}

#[test]
fn lidar_scan_is_none_without_history() {
    let world = room(4.0, 4.0, vec![], Pose2::default(), vec![]);
    let mut lidar = Lidar::new(LidarConfig::default(), &world.geometry, 1);
    let h = unicycle_history(
        Pose2 {
            x: 2.0,
            y: 2.0,
            yaw: 0.0,
        },
        0.0,
        0.0,
        0.0,
        0.005,
        2,
    );
    // The sweep (18.75 ms) runs past the 10 ms of history.
    assert!(lidar.scan(0, &h, &[]).is_none());
    assert!(lidar.scan(5_000_000, &PoseHistory::new(), &[]).is_none());
}
