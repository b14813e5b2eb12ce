//! Kidnapping: augmented MCL (with re-expansion) recovers; without it the
//! filter stays lost.

use crate::common;

use std::sync::Arc;

use common::World;
use mcl::{ExactObservation, Filter, FilterConfig, Pose2};
use nalgebra::Matrix3;

/// Tracks, gets kidnapped after 20 steps, returns the final position error
/// and the statistics log.
fn kidnap_run(recovery: bool) -> (f64, Vec<mcl::UpdateStats>) {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig {
        recovery: mcl::Recovery {
            inject_random: recovery,
            reexpand: recovery,
            alpha_slow: 0.01,
            alpha_fast: 0.3,
            lost_updates: 5,
            ..Default::default()
        },
        ..FilterConfig::default().with_particles(20_000, 500)
    };
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 5).unwrap();
    let path = common::circle_path(2.3, 2.5, 1.0, 0.05, 140);
    f.init_gaussian(
        path[0],
        Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.01, 0.003)),
    )
    .unwrap();
    // Teleport by 3.4 m in x after step 20 (odometry does not see it).
    let truth: Vec<Pose2> = path
        .iter()
        .enumerate()
        .map(|(k, p)| {
            if k < 20 {
                *p
            } else {
                Pose2::new(p.x + 3.4, p.y, p.yaw)
            }
        })
        .collect();
    let mut stats = Vec::new();
    let mut last = 0.0;
    for (k, (t, o)) in truth.iter().zip(&path).enumerate() {
        let out = f
            .update(*o, &common::scan(&world, t, 271), common::MOUNT)
            .unwrap();
        stats.push(out.stats);
        let (d, _) = common::error(&f.estimate().pose, t);
        if k == 19 {
            assert!(d < 0.1, "not tracking before the kidnap: {d}");
        }
        last = d;
    }
    (last, stats)
}

#[test]
fn augmented_mcl_recovers_from_kidnapping() {
    let (err, stats) = kidnap_run(true);
    assert!(stats.iter().any(|s| s.reexpanded || s.injected > 0));
    assert!(err < 0.15, "did not recover: final error {err:.2} m");
}

#[test]
fn without_recovery_the_filter_stays_lost() {
    let (err, stats) = kidnap_run(false);
    assert!(stats.iter().all(|s| !s.reexpanded && s.injected == 0));
    assert!(
        err > 1.0,
        "recovered without recovery? final error {err:.2} m"
    );
}

/// False alarms: the filter is declared lost every 10th update while it
/// tracks correctly. Each re-expansion keeps half of the weight on the
/// tracked particles, so the estimate never leaves the truth.
#[test]
fn false_lost_alarms_do_not_move_the_estimate() {
    let run = || {
        let world = Arc::new(World::box_room());
        let cfg = FilterConfig {
            recovery: mcl::Recovery {
                reexpand_uniform_mass: 0.5,
                ..Default::default()
            },
            ..FilterConfig::default().with_particles(20_000, 300)
        };
        let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
        let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 9).unwrap();
        let path = common::circle_path(2.3, 2.5, 1.0, 0.05, 80);
        f.init_gaussian(
            path[0],
            Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.01, 0.003)),
        )
        .unwrap();
        let (mut worst, mut reexpansions) = (0.0f64, 0);
        for (k, p) in path.iter().enumerate() {
            if k % 10 == 5 {
                f.declare_lost();
            }
            let out = f
                .update(*p, &common::scan(&world, p, 271), common::MOUNT)
                .unwrap();
            reexpansions += out.stats.reexpanded as usize;
            worst = worst.max(common::error(&f.estimate().pose, p).0);
        }
        (worst, reexpansions)
    };
    let (worst, reexpansions) = run();
    assert!(reexpansions >= 3, "only {reexpansions} re-expansions");
    assert!(worst < 0.15, "estimate left the truth by {worst} m");
}
