//! Smaller parts: poses, Gaussian initialization, update thresholds,
//! selective resampling, KLD-sampling, grid free space, the paper's shrink.

use crate::common;

use std::sync::Arc;

use common::{MOUNT, World};
use mcl::{
    CountPolicy, ExactObservation, Filter, FilterConfig, FreeSpace, GridFreeSpace, GridMap,
    KldConfig, ObservationModel, ParticleSet, Phase, Pose2, Scan, SkipReason, cholesky_psd,
    wrap_angle,
};
use nalgebra::Matrix3;

#[test]
fn pose_algebra() {
    let a = Pose2::new(1.0, -2.0, 0.7);
    let b = Pose2::new(-0.3, 0.5, -2.9);
    // between is the inverse of compose.
    let c = a.compose(&b);
    let d = a.between(&c);
    assert!(
        (d.x - b.x).abs() < 1e-12
            && (d.y - b.y).abs() < 1e-12
            && wrap_angle(d.yaw - b.yaw).abs() < 1e-12
    );
    let i = a.inverse().compose(&a);
    assert!(i.x.abs() < 1e-12 && i.y.abs() < 1e-12 && i.yaw.abs() < 1e-12);
    for k in -50..50 {
        let v = k as f64 * 0.37;
        let w = wrap_angle(v);
        assert!(w > -std::f64::consts::PI && w <= std::f64::consts::PI);
        assert!((w.sin() - v.sin()).abs() < 1e-9 && (w.cos() - v.cos()).abs() < 1e-9);
    }
    assert_eq!(wrap_angle(-std::f64::consts::PI), std::f64::consts::PI);
}

#[test]
fn cholesky_handles_semi_definite_matrices() {
    let m = Matrix3::new(0.04, 0.01, 0.0, 0.01, 0.09, 0.0, 0.0, 0.0, 0.0);
    let l = cholesky_psd(&m).unwrap();
    assert!((l * l.transpose() - m).abs().max() < 1e-12);
    assert!(cholesky_psd(&Matrix3::zeros()).is_some());
    assert!(cholesky_psd(&Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0)).is_none());
    assert!(cholesky_psd(&Matrix3::new(1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)).is_none());
}

fn exact_filter(cfg: FilterConfig, seed: u64) -> (Filter, Arc<World>) {
    let world = Arc::new(World::box_room());
    let obs = ExactObservation::new(world.distance_fn()).with_max_beams(32);
    (
        Filter::new(cfg, Box::new(obs), Box::new(world.free_space(0.3)), seed).unwrap(),
        world,
    )
}

#[test]
fn gaussian_initialization_has_the_requested_covariance() {
    let cfg = FilterConfig::default().with_particles(80_000, 100_000);
    let (mut f, _) = exact_filter(cfg, 1);
    let cov = Matrix3::new(0.04, 0.012, -0.003, 0.012, 0.09, 0.0, -0.003, 0.0, 0.01);
    let mean = Pose2::new(3.0, 2.0, 3.1);
    f.init_gaussian(mean, cov).unwrap();
    assert_eq!(f.phase(), Phase::Tracking);
    let p = f.particles();
    let n = p.len() as f64;
    let r: Vec<[f64; 3]> = (0..p.len())
        .map(|i| {
            [
                p.x[i] - mean.x,
                p.y[i] - mean.y,
                wrap_angle(p.yaw[i] - mean.yaw),
            ]
        })
        .collect();
    for a in 0..3 {
        for b in 0..3 {
            let c = r.iter().map(|v| v[a] * v[b]).sum::<f64>() / n;
            let tol = 5.0 * ((cov[(a, a)] * cov[(b, b)] + cov[(a, b)].powi(2)) / n).sqrt();
            assert!(
                (c - cov[(a, b)]).abs() < tol,
                "cov[{a},{b}] = {c} vs {}",
                cov[(a, b)]
            );
        }
    }
    // The estimate reports it back.
    let e = f.estimate();
    assert!((e.covariance - cov).abs().max() < 0.005, "{}", e.covariance);
}

/// Counts calls; returns zero log-likelihood.
struct Counting(std::sync::atomic::AtomicUsize);
impl ObservationModel for Counting {
    fn log_likelihoods(&self, _p: &ParticleSet, _s: &Scan, _m: &Pose2, out: &mut [f64]) -> usize {
        self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        out.iter_mut().for_each(|o| *o = 0.0);
        1
    }
    fn name(&self) -> &str {
        "counting"
    }
}

/// A filter with `cfg` and the [`Counting`] model in the box room, its
/// particles around (2 m, 2 m, 0 rad) (0.1 m, 0.1 rad), and a 31-beam scan
/// from there.
fn counting_filter(cfg: FilterConfig) -> (Filter, Scan) {
    let world = Arc::new(World::box_room());
    let mut f = Filter::new(
        cfg,
        Box::new(Counting(0.into())),
        Box::new(world.free_space(0.3)),
        2,
    )
    .unwrap();
    f.init_gaussian(Pose2::new(2.0, 2.0, 0.0), Matrix3::identity() * 0.01)
        .unwrap();
    (f, common::scan(&world, &Pose2::new(2.0, 2.0, 0.0), 31))
}

#[test]
fn observation_only_after_enough_motion_but_motion_always_applied() {
    let cfg = FilterConfig::default().with_particles(80_000, 200);
    let (mut f, s) = counting_filter(cfg);
    assert!(
        f.update(Pose2::identity(), &s, MOUNT).unwrap().updated,
        "first update after init"
    );
    let before = f.particles().x.clone();
    // 4 steps of 3 mm: below 1 cm until the 4th (12 mm).
    let mut flags = Vec::new();
    for k in 1..=4 {
        let o = f
            .update(Pose2::new(0.003 * k as f64, 0.0, 0.0), &s, MOUNT)
            .unwrap();
        flags.push(o.updated);
        if !o.updated {
            assert_eq!(o.skipped, Some(SkipReason::NotMoved));
        }
    }
    assert_eq!(flags, vec![false, false, false, true]);
    assert_ne!(f.particles().x, before, "motion must move the particles");
    // Rotation threshold: 0.5 deg no, then 1.2 deg total yes.
    let o = f
        .update(Pose2::new(0.012, 0.0, 0.5f64.to_radians()), &s, MOUNT)
        .unwrap();
    assert!(!o.updated);
    let o = f
        .update(Pose2::new(0.012, 0.0, 1.2f64.to_radians()), &s, MOUNT)
        .unwrap();
    assert!(o.updated);
}

#[test]
fn selective_resampling_skips_when_weights_are_even() {
    let cfg = FilterConfig {
        selective_resampling: true,
        ..FilterConfig::default().with_particles(80_000, 300)
    };
    let (mut f, s) = counting_filter(cfg);
    let o = f.update(Pose2::identity(), &s, MOUNT).unwrap();
    assert!(
        o.updated && !o.stats.resampled,
        "equal weights: N_eff = N, no resampling"
    );
    // With a sharp model, N_eff collapses and resampling happens.
    let cfg = FilterConfig {
        selective_resampling: true,
        ..FilterConfig::default().with_particles(80_000, 300)
    };
    let (mut g, world) = exact_filter(cfg, 3);
    g.init_gaussian(Pose2::new(2.0, 2.0, 0.0), Matrix3::identity() * 0.05)
        .unwrap();
    let o = g
        .update(
            Pose2::identity(),
            &common::scan(&world, &Pose2::new(2.0, 2.0, 0.0), 91),
            MOUNT,
        )
        .unwrap();
    assert!(o.stats.n_eff < 150.0 && o.stats.resampled, "{:?}", o.stats);
}

#[test]
fn kld_sampling_shrinks_the_set_as_it_converges() {
    let kld = KldConfig {
        min_particles: 200,
        max_particles: 20_000,
        ..Default::default()
    };
    let cfg = FilterConfig {
        count: CountPolicy::Kld(kld.clone()),
        ..Default::default()
    };
    let (mut f, world) = exact_filter(cfg, 4);
    f.init_global().unwrap();
    assert_eq!(f.len(), 20_000);
    let truth = common::circle_path(2.5, 2.5, 1.2, 0.05, 15);
    let mut counts = Vec::new();
    for t in &truth {
        counts.push(
            f.update(*t, &common::scan(&world, t, 181), MOUNT)
                .unwrap()
                .stats
                .n_particles,
        );
    }
    let last = *counts.last().unwrap();
    assert!((200..2_000).contains(&last), "counts {counts:?}");
    // The count equals the KLD bound for the bins the particles occupy (within
    // the random-order prefix rule): compare with a direct computation.
    let (keys, _) = mcl::estimate::bin_keys(f.particles(), kld.bin_xy, kld.bin_yaw);
    let mut k = keys.clone();
    k.sort_unstable();
    k.dedup();
    let bound = mcl::kld_sample_count(k.len(), kld.epsilon, kld.z).max(200.0);
    assert!(
        (last as f64) <= bound.ceil() + 1.0,
        "{last} particles for a bound of {bound}"
    );
    let e = f.estimate();
    assert!(common::error(&e.pose, truth.last().unwrap()).0 < 0.1);
}

#[test]
fn grid_free_space_respects_clearance() {
    let (w, h) = (60, 40);
    let mut cells = vec![0i8; w * h];
    for j in 0..h {
        for i in 0..w {
            if i == 0 || j == 0 || i == w - 1 || j == h - 1 || (i == 30 && j < 25) {
                cells[j * w + i] = 100;
            }
            if i > 45 && j > 30 && cells[j * w + i] == 0 {
                cells[j * w + i] = -1;
            }
        }
    }
    let g = GridMap::new(0.1, 1.0, -1.0, w, h, cells).unwrap();
    let free = GridFreeSpace::new(g.clone(), 0.35).unwrap();
    let poses = mcl::sample_free_space(&free, 3000, &mut mcl::rng::rng_from_seed(5)).unwrap();
    let occ: Vec<(f64, f64)> = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .filter(|&(i, j)| g.value(i, j) == 100)
        .map(|(i, j)| g.cell_center(i, j))
        .collect();
    for q in &poses {
        let (i, j) = g.cell_of(q.x, q.y).unwrap();
        assert_eq!(g.value(i, j), 0, "sample in a non-free cell");
        let (cx, cy) = g.cell_center(i, j);
        let d = occ
            .iter()
            .map(|o| (o.0 - cx).hypot(o.1 - cy))
            .fold(f64::INFINITY, f64::min);
        assert!(d >= 0.35 - 1e-9, "sample {q:?} only {d} from a wall");
    }
    let mut out = [true];
    free.free_batch(&[-5.0], &[0.0], &mut out);
    assert!(!out[0], "off the map is not free");
}

#[test]
fn paper_rule_keeps_the_heaviest_particles() {
    // A model that favours particles near (2, 2): after global init the set
    // is spread (no shrink); once resampling concentrates it, the next update
    // keeps exactly the tracking count of particles.
    struct Near;
    impl ObservationModel for Near {
        fn log_likelihoods(
            &self,
            p: &ParticleSet,
            _s: &Scan,
            _m: &Pose2,
            out: &mut [f64],
        ) -> usize {
            for (i, o) in out.iter_mut().enumerate() {
                *o = -50.0 * ((p.x[i] - 2.0).powi(2) + (p.y[i] - 2.0).powi(2));
            }
            1
        }
        fn name(&self) -> &str {
            "near"
        }
    }
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig::default().with_particles(5000, 100);
    let mut f = Filter::new(cfg, Box::new(Near), Box::new(world.free_space(0.3)), 6).unwrap();
    f.init_global().unwrap();
    let s = common::scan(&world, &Pose2::new(2.0, 2.0, 0.0), 31);
    let o = f.update(Pose2::identity(), &s, MOUNT).unwrap();
    assert!(!o.stats.shrunk && f.len() == 5000);
    let o = f.update(Pose2::new(0.02, 0.0, 0.0), &s, MOUNT).unwrap();
    assert!(o.stats.shrunk, "{:?}", o.stats);
    assert_eq!(f.len(), 100);
    assert_eq!(f.phase(), Phase::Tracking);
    let p = f.particles();
    for i in 0..p.len() {
        assert!((p.x[i] - 2.0).hypot(p.y[i] - 2.0) < 0.3);
    }
}

#[test]
fn heaviest_is_the_head_of_the_weight_order() {
    let mut p = ParticleSet::default();
    assert_eq!(p.heaviest(), None);
    for (i, lw) in [-3.0, -1.0, -2.0, -1.0, f64::NEG_INFINITY]
        .iter()
        .enumerate()
    {
        p.push(Pose2::new(i as f64, 0.0, 0.0), *lw);
    }
    // Two particles share the largest weight: the first one wins.
    assert_eq!(p.heaviest(), Some(1));
    assert_eq!(p.heaviest(), p.indices_by_weight().first().copied());
}
