//! Log-weights never become NaN; scans without valid beams change nothing.

use crate::common;

use std::sync::Arc;

use common::{MOUNT, World};
use mcl::{
    ExactObservation, Filter, FilterConfig, ObservationModel, ParticleSet, Pose2, Scan, SkipReason,
};

fn filter_with(obs: Box<dyn ObservationModel>) -> Filter {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig::default().with_particles(3000, 300);
    let mut f = Filter::new(cfg, obs, Box::new(world.free_space(0.3)), 11).unwrap();
    f.init_global().unwrap();
    f
}

fn assert_clean(p: &ParticleSet) {
    assert!(
        p.logw.iter().all(|w| !w.is_nan() && w.is_finite()),
        "NaN or inf log-weight"
    );
    assert!(p.x.iter().chain(&p.y).chain(&p.yaw).all(|v| v.is_finite()));
    let s: f64 = p.weights().iter().sum();
    assert!((s - 1.0).abs() < 1e-9, "weights sum to {s}");
}

#[test]
fn scans_of_all_inf_or_all_nan_leave_weights_untouched() {
    let world = Arc::new(World::box_room());
    let mut f = filter_with(Box::new(
        ExactObservation::new(world.distance_fn()).with_max_beams(64),
    ));
    // One real update so the weights are not uniform.
    let truth = Pose2::new(2.0, 2.0, 0.0);
    let out = f
        .update(Pose2::identity(), &common::scan(&world, &truth, 271), MOUNT)
        .unwrap();
    assert!(out.updated);
    let before = f.particles().clone();
    let angles: Vec<f64> = (0..271).map(|i| -2.0 + i as f64 * 0.015).collect();
    let bad = [
        Scan::new(vec![f64::INFINITY; 271], angles.clone(), 0.05, 30.0).unwrap(),
        Scan::new(vec![f64::NAN; 271], angles.clone(), 0.05, 30.0).unwrap(),
        Scan::new(vec![0.0; 271], angles.clone(), 0.05, 30.0).unwrap(),
    ];
    for (k, s) in bad.iter().enumerate() {
        // The robot moved, so the observation step is attempted: it must
        // find no valid beam and leave the weights exactly as they were.
        let odom = Pose2::new(0.1 * (k + 1) as f64, 0.0, 0.05 * (k + 1) as f64);
        let o = f.update(odom, s, MOUNT).unwrap();
        assert!(!o.updated, "scan {k}");
        assert_eq!(o.skipped, Some(SkipReason::NoValidBeams), "scan {k}");
        assert_eq!(
            f.particles().logw,
            before.logw,
            "scan {k} changed log-weights"
        );
    }
    assert_ne!(f.particles().x, before.x);
}

/// A model that returns NaN, +inf and -inf for some particles.
struct Hostile;
impl ObservationModel for Hostile {
    fn log_likelihoods(&self, p: &ParticleSet, _s: &Scan, _m: &Pose2, out: &mut [f64]) -> usize {
        for (i, o) in out.iter_mut().enumerate() {
            *o = match i % 5 {
                0 => f64::NAN,
                1 => f64::NEG_INFINITY,
                2 => f64::INFINITY,
                3 => -1.0e308,
                _ => -p.x[i].abs() * 1e3,
            };
        }
        1
    }
    fn name(&self) -> &str {
        "hostile"
    }
}

/// All particles impossible.
struct AllImpossible;
impl ObservationModel for AllImpossible {
    fn log_likelihoods(&self, _p: &ParticleSet, _s: &Scan, _m: &Pose2, out: &mut [f64]) -> usize {
        out.iter_mut().for_each(|o| *o = f64::NAN);
        3
    }
    fn name(&self) -> &str {
        "nan"
    }
}

#[test]
fn log_weights_never_become_nan() {
    let world = World::box_room();
    let scan = common::scan(&world, &Pose2::new(2.0, 2.0, 0.0), 91);
    for model in [
        Box::new(Hostile) as Box<dyn ObservationModel>,
        Box::new(AllImpossible),
    ] {
        let mut f = filter_with(model);
        for k in 0..30 {
            let odom = Pose2::new(0.05 * k as f64, 0.0, 0.01 * k as f64);
            let o = f.update(odom, &scan, MOUNT).unwrap();
            assert!(o.updated);
            assert_clean(f.particles());
            let s = &o.stats;
            for v in [
                s.n_eff,
                s.w_avg,
                s.w_slow,
                s.w_fast,
                s.mean_log_likelihood,
                s.position_std,
            ] {
                assert!(!v.is_nan(), "a statistic is NaN: {s:?}");
            }
            let e = f.estimate();
            assert!(e.pose.is_finite() && e.covariance.iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn normalize_handles_degenerate_inputs() {
    let mut p = ParticleSet::default();
    for i in 0..4 {
        p.push(
            Pose2::new(i as f64, 0.0, 0.0),
            [f64::NAN, f64::NEG_INFINITY, -1e300, 5.0][i],
        );
    }
    p.normalize();
    assert_clean(&p);
    assert!(p.logw[3] == 0.0);
    let mut q = ParticleSet::default();
    for i in 0..3 {
        q.push(Pose2::new(i as f64, 0.0, 0.0), f64::NAN);
    }
    q.normalize();
    assert_clean(&q);
    assert!(
        q.logw.iter().all(|&w| (w + 3f64.ln()).abs() < 1e-12),
        "uniform fallback"
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let world = Arc::new(World::box_room());
    let mut f = Filter::new(
        FilterConfig::default(),
        Box::new(ExactObservation::new(world.distance_fn())),
        Box::new(world.free_space(0.3)),
        1,
    )
    .unwrap();
    let s = common::scan(&world, &Pose2::new(2.0, 2.0, 0.0), 11);
    assert!(
        f.update(Pose2::identity(), &s, MOUNT).is_err(),
        "update before init"
    );
    assert!(
        f.init_gaussian(
            Pose2::new(f64::NAN, 0.0, 0.0),
            nalgebra::Matrix3::identity()
        )
        .is_err()
    );
    assert!(
        f.init_gaussian(Pose2::identity(), -nalgebra::Matrix3::identity())
            .is_err()
    );
    f.init_gaussian(Pose2::new(2.0, 2.0, 0.0), nalgebra::Matrix3::zeros())
        .unwrap();
    assert!(
        f.update(Pose2::new(0.0, f64::INFINITY, 0.0), &s, MOUNT)
            .is_err()
    );
    let mut broken = s.clone();
    broken.angles.pop();
    assert!(f.update(Pose2::identity(), &broken, MOUNT).is_err());
    assert!(Scan::new(vec![1.0], vec![], 0.0, 1.0).is_err());
    let bad_cfg = FilterConfig {
        recovery: mcl::Recovery {
            alpha_slow: 0.0,
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(
        Filter::new(
            bad_cfg,
            Box::new(ExactObservation::new(world.distance_fn())),
            Box::new(world.free_space(0.3)),
            1
        )
        .is_err()
    );
    // No free space at all.
    let none = mcl::FnFreeSpace::new([0.0, 0.0, 1.0, 1.0], Arc::new(|_, _| false));
    let mut g = Filter::new(
        FilterConfig::default(),
        Box::new(ExactObservation::new(world.distance_fn())),
        Box::new(none),
        1,
    )
    .unwrap();
    assert!(matches!(
        g.init_global(),
        Err(mcl::MclError::NoFreeSpace { .. })
    ));
}
