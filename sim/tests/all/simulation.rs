//! Simulation loop: determinism, event order and rates, stepping, bad inputs.

use sim::{
    DVec2, LidarConfig, Pose2, Route, RouteError, Shape, SimConfig, SimError, SimEvent, Simulation,
    StaticGeometry, World,
};
use std::collections::BTreeMap;

fn run_events(world: &World, route: &str, cfg: SimConfig) -> (Vec<SimEvent>, sim::SimStats) {
    let route = Route::resolve(world, route).unwrap();
    let mut sim = Simulation::new(world, route, cfg).unwrap();
    let mut events = Vec::new();
    let stats = sim.run(|e| events.push(e.clone()));
    (events, stats)
}

/// Serialize the events into bytes (every float bit-exact).
fn serialize(events: &[SimEvent]) -> Vec<u8> {
    let mut out = Vec::new();
    let pose = |out: &mut Vec<u8>, p: &Pose2| {
        for v in [p.x, p.y, p.yaw] {
            out.extend(v.to_bits().to_le_bytes());
        }
    };
    for e in events {
        out.extend(e.stamp_ns().to_le_bytes());
        match e {
            SimEvent::Scan(s) => {
                out.push(0);
                for r in &s.ranges {
                    out.extend(r.to_bits().to_le_bytes());
                }
            }
            SimEvent::Odometry(o) | SimEvent::GroundTruth(o) => {
                out.push(if matches!(e, SimEvent::Odometry(_)) {
                    1
                } else {
                    2
                });
                pose(&mut out, &o.pose);
                out.extend(o.v.to_bits().to_le_bytes());
                out.extend(o.w.to_bits().to_le_bytes());
            }
            SimEvent::Collision(c) => {
                out.push(3);
                pose(&mut out, &c.pose);
            }
        }
    }
    out
}

fn box_room() -> World {
    World::load("box_room").unwrap()
}

#[test]
fn same_seed_identical_other_seed_different() {
    let world = box_room();
    let cfg = |seed| SimConfig {
        duration_s: 3.0,
        seed,
        ..SimConfig::default()
    };
    let (a, _) = run_events(&world, "mapping", cfg(11));
    let (b, _) = run_events(&world, "mapping", cfg(11));
    let (c, _) = run_events(&world, "mapping", cfg(12));
    let (sa, sb, sc) = (serialize(&a), serialize(&b), serialize(&c));
    assert!(sa.len() > 100_000);
    assert_eq!(sa, sb, "same seed gave different events");
    assert_ne!(sa, sc, "another seed gave identical events");
    // Ground truth does not depend on the seed (the noise is in the
    // sensors only); the scans and odometry do.
    let gt = |ev: &[SimEvent]| {
        ev.iter()
            .filter_map(|e| match e {
                SimEvent::GroundTruth(g) => Some(g.pose),
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(gt(&a), gt(&c));
}

#[test]
fn sensor_streams_are_independent() {
    // Changing the LiDAR dropout rate must not change the odometry noise.
    let world = box_room();
    let odom = |lidar: LidarConfig| {
        let cfg = SimConfig {
            lidar,
            duration_s: 2.0,
            seed: 5,
            ..SimConfig::default()
        };
        let (ev, _) = run_events(&world, "mapping", cfg);
        ev.into_iter()
            .filter(|e| matches!(e, SimEvent::Odometry(_)))
            .collect::<Vec<_>>()
    };
    let base = odom(LidarConfig::default());
    let changed = odom(LidarConfig {
        dropout_probability: 0.2,
        sigma_near: 0.1,
        ..LidarConfig::default()
    });
    assert_eq!(serialize(&base), serialize(&changed));
}

#[test]
fn events_ordered_with_expected_rates() {
    let world = box_room();
    let cfg = SimConfig {
        duration_s: 2.0,
        ..SimConfig::default()
    };
    let (events, stats) = run_events(&world, "mapping", cfg);
    let mut last = (0u64, 0u8);
    let (mut scans, mut odom, mut gt) = (Vec::new(), Vec::new(), Vec::new());
    for e in &events {
        let rank = match e {
            SimEvent::GroundTruth(g) => {
                gt.push(g.stamp_ns);
                0
            }
            SimEvent::Odometry(o) => {
                odom.push(o.stamp_ns);
                1
            }
            SimEvent::Scan(s) => {
                scans.push(s.stamp_ns);
                2
            }
            SimEvent::Collision(_) => 3,
        };
        let key = (e.stamp_ns(), rank);
        assert!(key >= last, "events out of order: {key:?} after {last:?}");
        last = key;
    }
    // Scans every 25 ms whose sweep ends by 2 s: stamps 0 ..= 1.975 s.
    assert_eq!(scans.len(), 80);
    assert_eq!(stats.scans, 80);
    assert!(
        scans
            .iter()
            .enumerate()
            .all(|(k, &s)| s == k as u64 * 25_000_000)
    );
    // Odometry every 20 ms, 0 ..= 2 s.
    assert_eq!(odom.len(), 101);
    // Ground truth at every odometry and scan stamp, each stamp once.
    let mut want: Vec<u64> = odom.iter().chain(&scans).copied().collect();
    want.sort();
    want.dedup();
    assert_eq!(gt, want);
    assert_eq!(stats.rays_cast, 80 * 1081);
    assert!((stats.simulated_s - 2.0).abs() < 1e-9);
}

#[test]
fn stepping_gives_the_same_events_as_run() {
    let world = box_room();
    let cfg = SimConfig {
        duration_s: 2.0,
        seed: 3,
        ..SimConfig::default()
    };
    let (all, _) = run_events(&world, "mapping", cfg.clone());
    let route = Route::resolve(&world, "mapping").unwrap();
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    let mut stepped = Vec::new();
    let mut t = 0;
    while !sim.is_finished() {
        t += 7_000_000; // 7 ms: not a multiple of any period
        let mut batch = Vec::new();
        sim.step_until(t, |e| batch.push(e.clone()));
        // Everything handed out is at or before the requested time.
        assert!(batch.iter().all(|e| e.stamp_ns() <= t));
        stepped.extend(batch);
        assert!(t < 3_000_000_000, "never finished");
    }
    assert_eq!(serialize(&all), serialize(&stepped));
}

/// Events of `world`'s mapping route, stepped in slices of `slice_ns`, on
/// a pool of `threads` threads.
fn sliced_events(world: &World, cfg: &SimConfig, slice_ns: u64, threads: usize) -> Vec<SimEvent> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let route = Route::resolve(world, "mapping").unwrap();
    let mut sim = Simulation::new(world, route, cfg.clone()).unwrap();
    let mut events = Vec::new();
    let mut t = 0;
    while !sim.is_finished() {
        t += slice_ns;
        pool.install(|| sim.step_until(t, |e| events.push(e.clone())));
    }
    events
}

#[test]
fn sweeps_cast_beside_the_physics_give_the_same_events_at_any_thread_count() {
    // People walk through the scans, and the dropouts and noise draw from
    // both streams: the casts on other threads must leave every stream in
    // stamp order.
    let mut world = World::load("inhouse").unwrap();
    // Two people walking across the view from the start pose from t = 0.
    let walker = |path: [(f64, f64); 2]| sim::Person {
        radius: 0.25,
        path: path.iter().map(|&(x, y)| DVec2::new(x, y)).collect(),
        speed: 1.0,
        start_time: 0.0,
        looped: true,
    };
    world.people = vec![
        walker([(3.0, 7.0), (3.0, 10.0)]),
        walker([(2.5, 9.5), (5.0, 9.5)]),
    ];
    let mut cfg = SimConfig {
        duration_s: 6.0,
        seed: 11,
        ..SimConfig::default()
    };
    cfg.lidar.dropout_probability = 0.05;
    // Slices of one scan or less cast on the calling thread; longer ones
    // beside the physics (the whole run in one call holds 240 sweeps, more
    // than are ever in flight at once).
    let inline = serialize(&sliced_events(&world, &cfg, 7_000_000, 2));
    let scans = sliced_events(&world, &cfg, 7_000_000, 1)
        .iter()
        .filter(|e| matches!(e, SimEvent::Scan(_)))
        .count();
    assert_eq!(scans, 240);
    for (slice_ns, threads) in [(1_000_000_000, 1), (1_000_000_000, 3), (10_000_000_000, 2)] {
        let beside = serialize(&sliced_events(&world, &cfg, slice_ns, threads));
        assert!(
            beside == inline,
            "slices of {slice_ns} ns on {threads} threads"
        );
    }
}

#[test]
fn lidar_can_be_disabled() {
    let world = box_room();
    let route = Route::resolve(&world, "mapping").unwrap();
    let cfg = SimConfig {
        duration_s: 1.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    let mut scans = 0;
    sim.step_until(500_000_000, |e| {
        scans += matches!(e, SimEvent::Scan(_)) as usize
    });
    sim.set_lidar_enabled(false);
    sim.run(|e| scans += matches!(e, SimEvent::Scan(_)) as usize);
    // Scans stamped up to 0.5 s (21), plus those already complete when the
    // LiDAR was switched off.
    assert!((21..=22).contains(&scans), "{scans}");
    let tf = sim.base_to_laser();
    assert_eq!((tf.x, tf.y, tf.yaw), (0.2, 0.0, 0.0));
}

#[test]
fn simulation_is_send() {
    fn assert_send<T: Send>() {}
    assert_send::<Simulation>();
    let world = box_room();
    let sim = Simulation::new(
        &world,
        Route::resolve(&world, "mapping").unwrap(),
        SimConfig::default(),
    )
    .unwrap();
    assert_eq!(sim.start_pose(), world.start);
}

#[test]
fn bad_durations_are_errors() {
    let world = box_room();
    for d in [0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let route = Route::resolve(&world, "mapping").unwrap();
        let cfg = SimConfig {
            duration_s: d,
            ..SimConfig::default()
        };
        match Simulation::new(&world, route, cfg) {
            Err(SimError::InvalidDuration(_)) => {}
            other => panic!("duration {d}: {other:?}"),
        }
    }
}

#[test]
fn route_through_wall_is_reported() {
    let world = box_room();
    // From inside the room to outside across the east wall (x = 6).
    let route = Route::new(
        "escape",
        vec![DVec2::new(3.0, 2.0), DVec2::new(8.0, 2.0)],
        false,
    )
    .unwrap();
    let err = Simulation::new(&world, route.clone(), SimConfig::default()).unwrap_err();
    match &err {
        SimError::Route(RouteError::ThroughWall { segment, at, .. }) => {
            assert_eq!(*segment, 0);
            // The blocked point is at the wall, within the clearance.
            assert!(
                (at.x - 5.95).abs() < 0.15 && (at.y - 2.0).abs() < 1e-9,
                "{at:?}"
            );
        }
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("goes through a wall") && msg.contains("segment 0"),
        "{msg}"
    );
    // Route::validate reports the same, and a later segment by index.
    let r2 = Route::new(
        "later",
        vec![
            DVec2::new(1.5, 2.0),
            DVec2::new(3.0, 2.0),
            DVec2::new(3.0, 9.0),
        ],
        false,
    )
    .unwrap();
    match r2.validate(&world, 0.1) {
        Err(RouteError::ThroughWall { segment: 1, .. }) => {}
        other => panic!("{other:?}"),
    }
    assert!(
        Route::resolve(&world, "square")
            .unwrap()
            .validate(&world, 0.1)
            .is_ok()
    );
}

#[test]
fn start_in_wall_and_bad_config_are_errors() {
    let mut world = box_room();
    world.start = Pose2 {
        x: 0.1,
        y: 2.0,
        yaw: 0.0,
    };
    let route = Route::new("r", vec![DVec2::new(1.0, 2.0)], false).unwrap();
    assert!(matches!(
        Simulation::new(&world, route.clone(), SimConfig::default()),
        Err(SimError::PoseInWall { .. })
    ));
    world.start.x = f64::NAN;
    assert!(matches!(
        Simulation::new(&world, route.clone(), SimConfig::default()),
        Err(SimError::PoseInWall { .. })
    ));
    let world = box_room();
    let empty = Route {
        name: "empty".into(),
        waypoints: vec![],
        looped: false,
    };
    assert!(matches!(
        Simulation::new(&world, empty, SimConfig::default()),
        Err(SimError::Route(RouteError::Empty { .. }))
    ));
    let route = Route::resolve(&world, "mapping").unwrap();
    let bad: Vec<SimConfig> = vec![
        SimConfig {
            physics_hz: 0,
            ..SimConfig::default()
        },
        SimConfig {
            physics_hz: 333,
            ..SimConfig::default()
        },
        SimConfig {
            lidar: LidarConfig {
                range_min: 40.0,
                ..LidarConfig::default()
            },
            ..SimConfig::default()
        },
        SimConfig {
            lidar: LidarConfig {
                angle_increment: 0.0,
                ..LidarConfig::default()
            },
            ..SimConfig::default()
        },
        SimConfig {
            lidar: LidarConfig {
                dropout_probability: f64::NAN,
                ..LidarConfig::default()
            },
            ..SimConfig::default()
        },
        {
            let mut c = SimConfig::default();
            c.robot.v_max = -1.0;
            c
        },
        {
            let mut c = SimConfig::default();
            c.odometry.ticks_per_revolution = 0;
            c
        },
        {
            let mut c = SimConfig::default();
            c.follower.lookahead = f64::NAN;
            c
        },
    ];
    for cfg in bad {
        match Simulation::new(&world, route.clone(), cfg) {
            Err(SimError::InvalidConfig(msg)) => assert!(!msg.is_empty()),
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn unknown_route_and_bad_route_files_are_errors() {
    let world = box_room();
    match Route::resolve(&world, "no_such_route") {
        Err(RouteError::Unknown { known, .. }) => assert!(known.contains("square")),
        other => panic!("{other:?}"),
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.toml");
    std::fs::write(&path, "waypoints = [[1.0, 1.0], [2.0").unwrap();
    assert!(matches!(
        Route::resolve(&world, path.to_str().unwrap()),
        Err(RouteError::Parse { .. })
    ));
    std::fs::write(&path, "waypoints = [[1.0, 1.0], [2.0, 1.5]]\nloop = true\n").unwrap();
    let r = Route::resolve(&world, path.to_str().unwrap()).unwrap();
    assert!(r.looped && r.waypoints.len() == 2);
}

#[test]
fn looped_route_keeps_driving_until_the_end() {
    let world = box_room();
    let route = Route::new(
        "loop",
        vec![
            DVec2::new(1.5, 1.0),
            DVec2::new(4.5, 1.0),
            DVec2::new(4.5, 2.5),
            DVec2::new(1.5, 2.5),
        ],
        true,
    )
    .unwrap();
    let cfg = SimConfig {
        duration_s: 40.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    sim.set_lidar_enabled(false);
    let stats = sim.run(|_| {});
    assert!(!sim.route_finished());
    // One lap is 9 m; 40 s of driving covers several laps.
    assert!(stats.distance_m > 18.0, "{}", stats.distance_m);
    assert_eq!(stats.collisions, 0);
}

#[test]
fn people_are_seen_by_the_lidar_but_not_by_the_physics() {
    let t = 0.2;
    let (w, h) = (8.0, 4.0);
    let shapes = vec![
        Shape::rect(DVec2::new(-t, -t), DVec2::new(w + t, 0.0)),
        Shape::rect(DVec2::new(-t, h), DVec2::new(w + t, h + t)),
        Shape::rect(DVec2::new(-t, 0.0), DVec2::new(0.0, h)),
        Shape::rect(DVec2::new(w, 0.0), DVec2::new(w + t, h)),
    ];
    let person = sim::Person {
        radius: 0.25,
        path: vec![DVec2::new(4.0, 2.0)],
        speed: 0.0,
        start_time: 0.5,
        looped: false,
    };
    let world = World {
        name: "people".into(),
        geometry: StaticGeometry::new(shapes),
        people: vec![person],
        routes: BTreeMap::new(),
        start: Pose2 {
            x: 1.0,
            y: 2.0,
            yaw: 0.0,
        },
        mapping_route: vec![],
        meta: Default::default(),
    };
    let route = Route::new("stay", vec![DVec2::new(1.0, 2.0)], false).unwrap();
    let cfg = SimConfig {
        lidar: LidarConfig::default().noiseless(),
        duration_s: 1.0,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    let mut front = Vec::new();
    sim.run(|e| {
        if let SimEvent::Scan(s) = e {
            front.push((s.stamp_ns, s.ranges[540]));
        }
    });
    // Laser at x = 1.2: the east wall is 6.8 m ahead; the person (from
    // t = 0.5 s) 2.55 m ahead.
    for (stamp, r) in front {
        let want = if stamp >= 500_000_000 { 2.55 } else { 6.8 };
        assert!((r as f64 - want).abs() < 1e-4, "t {stamp}: {r}");
    }
}

/// Timing probe (not a test of correctness): `cargo test --release -p sim
/// --test simulation -- --ignored --nocapture inhouse_speed`.
#[test]
#[ignore]
fn inhouse_speed() {
    let world = World::load("inhouse").unwrap();
    let route = Route::resolve(&world, "mapping").unwrap();
    let secs: f64 = std::env::var("SIM_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(600.0);
    let cfg = SimConfig {
        duration_s: secs,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(&world, route, cfg).unwrap();
    let t = std::time::Instant::now();
    let stats = sim.run(|_| {});
    let wall = t.elapsed().as_secs_f64();
    println!(
        "simulated {:.1} s in {:.3} s = {:.1}x real time; {} scans, {} rays ({:.2} M rays/s), {} collisions, {:.1} m, route finished: {}",
        stats.simulated_s,
        wall,
        stats.simulated_s / wall,
        stats.scans,
        stats.rays_cast,
        stats.rays_cast as f64 / wall * 1e-6,
        stats.collisions,
        stats.distance_m,
        sim.route_finished()
    );
    let expected_scans = ((secs - 0.01875) / 0.025).floor() as u64 + 1;
    assert_eq!(stats.scans, expected_scans);
    assert_eq!(stats.collisions, 0);
}

/// Every shipped world's mapping route is driven to the end without a
/// collision (slow: `-- --ignored`).
#[test]
#[ignore]
fn all_worlds_mapping_probe() {
    for name in World::builtin_names() {
        let world = World::load(name).unwrap();
        let route = match Route::resolve(&world, "mapping") {
            Ok(r) => r,
            Err(e) => panic!("{name}: {e}"),
        };
        let len = route.length();
        let cfg = SimConfig {
            duration_s: 1500.0,
            ..SimConfig::default()
        };
        let mut sim = match Simulation::new(&world, route, cfg) {
            Ok(s) => s,
            Err(e) => panic!("{name}: {e}"),
        };
        sim.set_lidar_enabled(false);
        let mut finish_t = None;
        let mut t = 0;
        while !sim.is_finished() {
            t += 1_000_000_000;
            sim.step_until(t, |_| {});
            if finish_t.is_none() && sim.route_finished() {
                finish_t = Some(t / 1_000_000_000);
            }
        }
        let s = sim.stats();
        println!(
            "{name}: route {len:.1} m, driven {:.1} m, finished at {finish_t:?} s, collisions {}",
            s.distance_m, s.collisions
        );
        assert!(finish_t.is_some(), "{name}: mapping route not finished");
        assert_eq!(s.collisions, 0, "{name}: collisions");
        assert!(
            s.distance_m > 0.8 * len,
            "{name}: drove {} of {len} m",
            s.distance_m
        );
    }
}
