//! Two symmetric modes: the clustered estimate picks one mode; the paper's
//! "best 80 %" mean lands between them (in the wall).

use crate::common;

use std::sync::Arc;

use common::World;
use mcl::estimate::estimate;
use mcl::rng::{gaussian, rng_from_seed};
use mcl::{
    EstimateConfig, EstimatorKind, ExactObservation, Filter, FilterConfig, ParticleSet, Pose2,
};

fn best80() -> EstimateConfig {
    EstimateConfig {
        kind: EstimatorKind::BestFraction(0.8),
        ..Default::default()
    }
}

#[test]
fn clustered_estimate_is_one_mode_and_best80_is_the_midpoint() {
    // Two blobs 5 m apart with equal weights (as after resampling).
    let mut rng = rng_from_seed(9);
    let mut p = ParticleSet::default();
    let centres = [Pose2::new(2.0, 1.5, 0.3), Pose2::new(7.0, 1.5, 0.3)];
    for k in 0..4000 {
        let c = centres[k % 2];
        let lw = 0.0;
        p.push(
            Pose2::new(
                c.x + 0.05 * gaussian(&mut rng),
                c.y + 0.05 * gaussian(&mut rng),
                c.yaw + 0.02 * gaussian(&mut rng),
            ),
            lw,
        );
    }
    p.normalize();
    let e = estimate(&p, &EstimateConfig::default());
    assert_eq!(e.n_clusters, 2);
    // Brute-force reference: weighted mean of each blob; the estimate is one of them.
    let w = p.weights();
    let blob = |parity: usize| {
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for i in (parity..p.len()).step_by(2) {
            sx += w[i] * p.x[i];
            sy += w[i] * p.y[i];
            sw += w[i];
        }
        (sx / sw, sy / sw, sw)
    };
    let matches = |(x, y, sw): (f64, f64, f64)| {
        (e.pose.x - x).abs() < 1e-9 && (e.pose.y - y).abs() < 1e-9 && (e.weight - sw).abs() < 1e-9
    };
    assert!(
        matches(blob(0)) || matches(blob(1)),
        "estimate {e:?} is not one blob's mean"
    );
    assert!(e.position_std < 0.1);
    assert!(
        e.weight < 0.8 && !e.converged,
        "two modes must not count as converged"
    );
    // The paper's estimator averages the modes: x near 4.5, inside the wall.
    let b = estimate(&p, &best80());
    assert!(
        b.pose.x > 4.0 && b.pose.x < 5.0,
        "best-80% x = {}",
        b.pose.x
    );
}

#[test]
fn circular_mean_and_wrapped_covariance() {
    // Yaws straddling +-pi: the mean is pi (not 0) and the spread small.
    let mut p = ParticleSet::default();
    for k in 0..1000 {
        let d = (k as f64 / 999.0 - 0.5) * 0.2; // uniform in [-0.1, 0.1]
        p.push(Pose2::new(1.0, 1.0, std::f64::consts::PI + d), 0.0);
    }
    p.normalize();
    let e = estimate(&p, &EstimateConfig::default());
    assert!(mcl::wrap_angle(e.pose.yaw - std::f64::consts::PI).abs() < 1e-9);
    // Variance of a uniform on [-0.1, 0.1] is 0.01/3 (sampled on a grid: close).
    let v = e.covariance[(2, 2)];
    assert!(
        (v - 0.01 / 3.0).abs() < 0.01 / 3.0 * 0.01,
        "yaw variance {v}"
    );
    assert_eq!(e.n_clusters, 1);
}

#[test]
fn filter_in_twin_rooms_does_not_estimate_a_pose_in_the_wall() {
    let world = Arc::new(World::twin_rooms());
    let cfg = FilterConfig::default().with_particles(20_000, 500);
    // A soft likelihood (lambda 6 instead of 20) so that sampling luck does not
    // let one of the two exactly equivalent modes win within a few updates.
    let obs = ExactObservation::new(world.distance_fn())
        .with_max_beams(64)
        .with_lambda(6.0);
    let mut f = Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), 3).unwrap();
    f.init_global().unwrap();
    let truth = common::circle_path(1.5, 1.7, 0.5, 0.05, 40);
    let mut both_modes_seen = 0;
    for (k, t) in truth.iter().enumerate() {
        f.update(*t, &common::scan(&world, t, 271), common::MOUNT)
            .unwrap();
        let twin = Pose2::new(t.x + 5.0, t.y, t.yaw);
        let near_mode = |p: &Pose2| common::error(p, t).0.min(common::error(p, &twin).0);
        // Weight near each mode, from the particles.
        let mass = |m: &Pose2| common::weight_near(f.particles(), m, 0.5);
        let (ma, mb) = (mass(t), mass(&twin));
        let e = f.estimate();
        if k < 5 || ma + mb < 0.7 {
            continue; // still searching globally
        }
        assert!(
            near_mode(&e.pose) < 0.2,
            "step {k}: clustered estimate {:?} near neither mode",
            e.pose
        );
        assert!(
            world.is_free(e.pose.x, e.pose.y, 0.1),
            "step {k}: estimate in a wall"
        );
        if ma.min(mb) > 0.2 {
            assert!(
                !e.converged,
                "step {k}: two modes ({ma:.2}/{mb:.2}) flagged converged"
            );
        }
        if ma.min(mb) > 0.1 {
            both_modes_seen += 1;
        }
    }
    assert!(
        both_modes_seen >= 10,
        "the two modes should coexist for a while ({both_modes_seen} steps)"
    );
    // Balance the two modes exactly, as an ideal filter would hold them: every
    // particle gets its twin in the other room, interleaved, equal weights.
    let p = f.particles();
    let mut sym = ParticleSet::default();
    for i in 0..p.len() {
        let q = p.pose(i);
        let dx = if q.x < 4.5 { 5.0 } else { -5.0 };
        sym.push(q, 0.0);
        sym.push(Pose2::new(q.x + dx, q.y, q.yaw), 0.0);
    }
    sym.normalize();
    let t = truth.last().unwrap();
    let twin = Pose2::new(t.x + 5.0, t.y, t.yaw);
    let near_mode = |p: &Pose2| common::error(p, t).0.min(common::error(p, &twin).0);
    let e = estimate(&sym, &EstimateConfig::default());
    assert!(
        near_mode(&e.pose) < 0.2 && world.is_free(e.pose.x, e.pose.y, 0.1),
        "clustered {:?}",
        e.pose
    );
    assert!(!e.converged);
    let b = estimate(&sym, &best80());
    assert!(
        near_mode(&b.pose) > 2.0,
        "best-80% {:?} should sit between the modes",
        b.pose
    );
    // ... at the midpoint of the two modes (x + 2.5 m), not at either.
    let mid_x = (e
        .pose
        .x
        .min(e.pose.x + if e.pose.x < 4.5 { 5.0 } else { -5.0 }))
        + 2.5;
    assert!(
        (b.pose.x - mid_x).abs() < 0.3,
        "best-80% x {} vs midpoint {mid_x}",
        b.pose.x
    );
}

/// A wide cluster (a band of look-alike poses along a corridor, all bins
/// connected) reports the pose of its mode, not the band's mean, which lies
/// far from the heaviest part; it is not declared converged.
#[test]
fn wide_cluster_reports_its_mode() {
    let mut p = ParticleSet::default();
    // A 10 m band along x at y = 1, yaw 0 ...
    for k in 0..400 {
        p.push(Pose2::new(k as f64 * 0.025, 1.0, 0.0), 0.0);
    }
    // ... and a dense peak near its end.
    for k in 0..300 {
        p.push(Pose2::new(8.5 + 0.001 * k as f64, 1.02, 0.01), 0.0);
    }
    p.set_uniform();
    let e = estimate(&p, &EstimateConfig::default());
    assert_eq!(e.n_clusters, 1);
    assert!(!e.converged);
    assert!(
        (e.pose.x - 8.6).abs() < 0.4 && (e.pose.y - 1.01).abs() < 0.05,
        "{:?}",
        e.pose
    );
    // The band's mean is about 3 m away: the test would catch a mean.
    let mean_x = (0..p.len()).map(|i| p.x[i]).sum::<f64>() / p.len() as f64;
    assert!((mean_x - 8.6).abs() > 2.0, "{mean_x}");
}
