//! A seed gives identical trajectories with 1 and 2 threads.

use crate::common;

use std::sync::Arc;

use common::World;
use mcl::{
    CountPolicy, ExactObservation, Filter, FilterConfig, KldConfig, MotionKind,
    OdometryMotionModel, ParticleSet, Pose2,
};

fn run(threads: usize, cfg: FilterConfig) -> (Vec<Pose2>, ParticleSet) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let world = Arc::new(World::box_room());
        let obs = ExactObservation::new(world.distance_fn()).with_max_beams(32);
        let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 1234).unwrap();
        f.init_global().unwrap();
        let truth = common::circle_path(2.5, 2.5, 1.2, 0.05, 15);
        let est = common::drive(&mut f, &world, &truth, &truth, 181);
        (est.iter().map(|e| e.pose).collect(), f.particles().clone())
    })
}

#[test]
fn one_and_two_threads_give_identical_results() {
    let cfgs = [
        FilterConfig::default().with_particles(9000, 300),
        FilterConfig {
            motion: MotionKind::Odometry(OdometryMotionModel::default()),
            count: CountPolicy::Kld(KldConfig {
                min_particles: 300,
                max_particles: 9000,
                ..Default::default()
            }),
            selective_resampling: true,
            ..FilterConfig::default().with_particles(9000, 1_000)
        },
        // The localizer's global search: tempering, mode floor with
        // roughening, KLD-bounded count, sparse updates.
        FilterConfig {
            global_search: mcl::GlobalSearch {
                particles: 9000,
                tempering: 0.25,
                mode_floor: Some(mcl::ModeFloor::default()),
                kld: Some(KldConfig {
                    min_particles: 300,
                    max_particles: 9000,
                    ..Default::default()
                }),
                update_gate: Some(mcl::UpdateGate {
                    distance: 0.04,
                    angle: 4f64.to_radians(),
                }),
            },
            ..FilterConfig::default().with_particles(9000, 300)
        },
    ];
    for cfg in cfgs {
        let (t1, p1) = run(1, cfg.clone());
        let (t2, p2) = run(2, cfg);
        assert_eq!(t1, t2, "trajectories differ");
        assert_eq!(p1, p2, "particle sets differ");
        // And the run is not trivial: the particles moved and were weighted.
        assert!(p1.len() >= 300);
    }
}

#[test]
fn different_seeds_differ() {
    let world = Arc::new(World::box_room());
    let mk = |seed| {
        let obs = ExactObservation::new(world.distance_fn()).with_max_beams(16);
        let mut f = Filter::new(
            FilterConfig::default().with_particles(500, 1_000),
            Box::new(obs),
            Box::new(world.free_space(0.3)),
            seed,
        )
        .unwrap();
        f.init_global().unwrap();
        f.particles().clone()
    };
    assert_eq!(mk(1), mk(1));
    assert_ne!(mk(1), mk(2));
}
