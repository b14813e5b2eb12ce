//! Global localization with the exact model in a box room with one unique feature.

use crate::common;

use std::sync::Arc;

use common::World;
use mcl::{ExactObservation, Filter, FilterConfig, Phase};

#[test]
fn global_localization_converges_to_the_truth() {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig::default().with_particles(20_000, 500);
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 42).unwrap();
    f.init_global().unwrap();
    assert_eq!(f.len(), 20_000);
    let truth = common::circle_path(2.5, 2.5, 1.2, 0.05, 80);
    let est = common::drive(&mut f, &world, &truth, &truth, 271);
    let first_ok = est
        .iter()
        .zip(&truth)
        .position(|(e, t)| {
            let (d, a) = common::error(&e.pose, t);
            d < 0.1 && a < 3f64.to_radians()
        })
        .expect("never got within 10 cm / 3 deg");
    // 80 steps of 5 cm at 0.5 m/s = 8 s: converged well within it.
    assert!(first_ok < 60, "took {first_ok} steps");
    for (k, (e, t)) in est.iter().zip(&truth).enumerate().skip(first_ok + 5) {
        let (d, a) = common::error(&e.pose, t);
        assert!(
            d < 0.1 && a < 3f64.to_radians(),
            "step {k}: error {d:.3} m {:.2} deg",
            a.to_degrees()
        );
        assert!(
            e.converged,
            "step {k}: estimate not flagged converged: {e:?}"
        );
    }
    assert_eq!(f.phase(), Phase::Tracking);
    assert_eq!(f.len(), 500);
    // Before convergence the estimate did not claim convergence falsely.
    assert!(!est[0].converged);
}

#[test]
fn a_kld_bounded_search_weighs_every_particle_once_then_fewer_and_converges() {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig {
        global_search: mcl::GlobalSearch {
            particles: 20_000,
            kld: Some(mcl::KldConfig {
                min_particles: 500,
                max_particles: 20_000,
                ..Default::default()
            }),
            ..Default::default()
        },
        ..FilterConfig::default().with_particles(20_000, 500)
    };
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(64);
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 42).unwrap();
    f.init_global().unwrap();
    let truth = common::circle_path(2.5, 2.5, 1.2, 0.05, 80);
    let mut counts = Vec::new();
    for t in &truth {
        counts.push(f.len());
        f.update(*t, &common::scan(&world, t, 271), common::MOUNT)
            .unwrap();
    }
    // The first update weighs the whole uniform set; the next global-phase
    // updates hold fewer particles than that (the belief is no longer
    // uniform), never fewer than the minimum.
    assert_eq!(counts[0], 20_000);
    assert!(
        counts[1] < 20_000,
        "second update with {} particles",
        counts[1]
    );
    assert!(counts.iter().all(|&n| n >= 500), "{counts:?}");
    assert_eq!(f.phase(), Phase::Tracking);
    assert_eq!(f.len(), 500);
    let (d, a) = common::error(&f.estimate().pose, truth.last().unwrap());
    assert!(
        d < 0.1 && a < 3f64.to_radians(),
        "error {d:.3} m, {a:.3} rad"
    );
}

#[test]
fn a_bad_kld_bound_for_the_global_search_is_rejected() {
    for k in [
        mcl::KldConfig {
            min_particles: 0,
            ..Default::default()
        },
        mcl::KldConfig {
            min_particles: 10,
            max_particles: 5,
            ..Default::default()
        },
        mcl::KldConfig {
            epsilon: 0.0,
            ..Default::default()
        },
    ] {
        let cfg = FilterConfig {
            global_search: mcl::GlobalSearch {
                kld: Some(k.clone()),
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(cfg.validate().is_err(), "{k:?} accepted");
    }
}
