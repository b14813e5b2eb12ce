//! The filter's health statistic: an occlusion-tolerant fit of the heaviest particle
//! keeps an occluded but correct track (no injection take-over, no
//! re-expansion) and still detects a kidnap.

use crate::common;

use std::sync::Arc;

use common::World;
use mcl::{ExactObservation, Filter, FilterConfig, Health, ObservationModel, Pose2};
use nalgebra::Matrix3;

const TOLERANT: Health = Health::OcclusionTolerant {
    margin: 0.3,
    short_term: -2.0,
};

#[test]
fn beam_terms_average_to_the_log_likelihood() {
    let world = Arc::new(World::box_room());
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
    let truth = Pose2::new(2.0, 2.5, 0.3);
    let scan = common::scan(&world, &truth, 271);
    let mut p = mcl::ParticleSet::with_capacity(2);
    p.push(truth, 0.0);
    p.push(Pose2::new(2.4, 2.2, 0.5), 0.0);
    let mut ll = vec![0.0; 2];
    let nb = obs.log_likelihoods(&p, &scan, &common::MOUNT, &mut ll);
    for (i, l) in ll.iter().enumerate() {
        let mut t = Vec::new();
        assert!(obs.beam_terms(&p.pose(i), &scan, &common::MOUNT, 0.3, &mut t));
        assert_eq!(t.len(), nb);
        let mean = t.iter().map(|b| b.term).sum::<f64>() / nb as f64;
        assert!((mean - l).abs() < 1e-12, "{mean} vs {l}");
        let through = t.iter().filter(|b| b.see_through).count();
        if i == 0 {
            // A beam that grazes a corner may come within 0.02 m of it.
            assert!(
                through <= 1,
                "{through} beams of the true pose pass through walls"
            );
        } else {
            assert!(
                through > 5,
                "{through} beams of a wrong pose pass through walls"
            );
        }
    }
}

/// Brute force: march every beam in 1 mm steps and look for a point within
/// 0.02 m of a wall more than `margin` before the end point.
#[test]
fn sphere_tracing_matches_a_dense_march() {
    let world = Arc::new(World::box_room());
    let dist = world.distance_fn();
    let mount = common::MOUNT;
    let margin = 0.3;
    let (mut agree, mut total, mut through) = (0, 0, 0);
    for (truth, guess) in [
        (Pose2::new(2.0, 2.5, 0.3), Pose2::new(2.0, 2.5, 0.3)),
        (Pose2::new(2.0, 2.5, 0.3), Pose2::new(5.5, 2.4, -0.2)),
        (Pose2::new(6.5, 1.5, 2.0), Pose2::new(1.5, 3.0, 2.5)),
        (Pose2::new(4.0, 4.2, -1.5), Pose2::new(3.0, 1.2, 1.0)),
    ] {
        let scan = common::scan(&world, &truth, 271);
        let ends = mcl::BeamEnds::evenly_decimated(&scan, 128, &mount);
        let fast = mcl::see_through_beams(&guess, &mount, &ends, margin, |xs, ys, d| {
            for ((x, y), o) in xs.iter().zip(ys).zip(d.iter_mut()) {
                *o = dist(*x, *y);
            }
        });
        let laser = guess.compose(&mount);
        for (k, &fast_k) in fast.iter().enumerate() {
            let a = guess.yaw + ends.angle[k];
            let len = ((ends.x[k] - mount.x).powi(2) + (ends.y[k] - mount.y).powi(2)).sqrt();
            let mut slow = false;
            let mut t = 0.0;
            while t < len - margin {
                if dist(laser.x + t * a.cos(), laser.y + t * a.sin()) < 0.02 {
                    slow = true;
                    break;
                }
                t += 0.001;
            }
            total += 1;
            agree += (slow == fast_k) as usize;
            through += slow as usize;
        }
    }
    // Sphere tracing stops up to 0.01 m (its smallest step) past where the
    // dense march does, so a beam may disagree only at that edge.
    assert!(agree + 2 >= total, "{agree} of {total} agree");
    assert!(through > 50, "only {through} beams pass through walls");
}

/// A filter tracking from a known pose along a circle of `steps` poses in
/// the box room (exact model, 64 beams, fast-reacting averages), with the
/// world and the path.
fn tracking_filter(health: Health, steps: usize) -> (Arc<World>, Filter, Vec<Pose2>) {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig {
        recovery: mcl::Recovery {
            alpha_slow: 0.01,
            alpha_fast: 0.3,
            lost_updates: 5,
            health,
            ..Default::default()
        },
        ..FilterConfig::default().with_particles(20_000, 500)
    };
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 5).unwrap();
    let path = common::circle_path(2.3, 2.5, 1.0, 0.05, steps);
    f.init_gaussian(
        path[0],
        Matrix3::from_diagonal(&nalgebra::Vector3::new(0.01, 0.01, 0.003)),
    )
    .unwrap();
    (world, f, path)
}

/// Tracks along a circle in the box room; from step 20 to step 80 a person
/// (unmapped) stands 0.4 m in front of the laser and blocks 15% of the
/// beams. Returns the worst position error and the number of re-expansions
/// and injected particles.
fn occluded_run(health: Health) -> (f64, usize, usize) {
    let (world, mut f, path) = tracking_filter(health, 120);
    let (mut worst, mut reexpansions, mut injected) = (0.0f64, 0, 0);
    for (k, p) in path.iter().enumerate() {
        let mut scan = common::scan(&world, p, 271);
        if (20..80).contains(&k) {
            for r in &mut scan.ranges[110..150] {
                *r = 0.4;
            }
        }
        let out = f.update(*p, &scan, common::MOUNT).unwrap();
        reexpansions += out.stats.reexpanded as usize;
        injected += out.stats.injected;
        worst = worst.max(common::error(&f.estimate().pose, p).0);
    }
    (worst, reexpansions, injected)
}

#[test]
fn an_occlusion_tolerant_fit_keeps_an_occluded_track() {
    let (worst, reexpansions, injected) = occluded_run(TOLERANT);
    // The mean likelihood of the whole set reads the occlusion as a kidnap.
    let (worst_mean, reexpansions_mean, injected_mean) = occluded_run(Health::MeanLikelihood);
    eprintln!(
        "tolerant: {worst:.3} m, {reexpansions} re-expansions, {injected} injected; \
         mean: {worst_mean:.3} m, {reexpansions_mean} re-expansions, {injected_mean} injected"
    );
    assert_eq!(reexpansions, 0);
    assert!(worst < 0.15, "estimate left the truth by {worst} m");
    assert!(
        reexpansions_mean > 0,
        "the mean likelihood never re-expanded"
    );
    assert!(
        3 * injected < injected_mean,
        "{injected} injected against {injected_mean}"
    );
}

#[test]
fn an_occlusion_tolerant_fit_still_detects_a_kidnap() {
    let (world, mut f, path) = tracking_filter(TOLERANT, 140);
    let (mut injected, mut worst_fit) = (0, 0.0f64);
    let mut last = f64::INFINITY;
    for (k, o) in path.iter().enumerate() {
        let t = if k < 20 {
            *o
        } else {
            Pose2::new(o.x + 3.4, o.y, o.yaw)
        };
        let out = f
            .update(*o, &common::scan(&world, &t, 271), common::MOUNT)
            .unwrap();
        injected += out.stats.injected;
        assert!(out.stats.best_fit <= 0.0);
        if k < 20 {
            assert!(out.stats.best_fit > -1.0, "poor fit before the kidnap");
        }
        worst_fit = worst_fit.min(out.stats.best_fit);
        last = common::error(&f.estimate().pose, &t).0;
    }
    // Half of the beams now end short of the mapped walls and the other
    // half pass through them: the fit collapses and injection recovers.
    assert!(worst_fit < -5.0, "fit after the kidnap {worst_fit}");
    assert!(injected > 1_000, "only {injected} particles injected");
    assert!(last < 0.15, "did not recover: final error {last:.2} m");
}

#[test]
fn bad_health_settings_are_rejected() {
    for health in [
        Health::OcclusionTolerant {
            margin: -0.1,
            short_term: -2.0,
        },
        Health::OcclusionTolerant {
            margin: f64::NAN,
            short_term: -2.0,
        },
        Health::OcclusionTolerant {
            margin: 0.3,
            short_term: 0.5,
        },
        Health::OcclusionTolerant {
            margin: 0.3,
            short_term: f64::NAN,
        },
    ] {
        let cfg = FilterConfig {
            recovery: mcl::Recovery {
                health,
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(cfg.validate().is_err(), "{health:?} accepted");
    }
}
