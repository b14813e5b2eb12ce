//! One filter update (motion + observation + resampling) with the
//! likelihood-field model and the ENM model: global search with 80,000
//! particles spread over free space (the first update, and the second one,
//! after resampling), and tracking with 1,000 particles near
//! the truth. The ENM is trained at start-up on synthetic scans of the same
//! grid world (a short recipe: the map quality barely changes the query cost).
//!
//! `cargo bench -p mcl --bench update -- --sample-size 10 --measurement-time 5`

#[path = "../tests/all/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use std::sync::Arc;

use mcl::{
    CountPolicy, EnmFreeSpace, EnmObservation, Filter, FilterConfig, GridFreeSpace, GridMap,
    LikelihoodField, LikelihoodFieldConfig, ObservationModel, Pose2, Resampler, Scan,
};

/// A 20 m x 12 m office-like grid: outer walls and a few inner walls.
fn grid() -> GridMap {
    let res = 0.05;
    let (w, h) = (400usize, 240usize);
    let mut cells = vec![0i8; w * h];
    let mut wall = |x0: usize, y0: usize, x1: usize, y1: usize| {
        for j in y0..y1 {
            for i in x0..x1 {
                cells[j * w + i] = 100;
            }
        }
    };
    wall(0, 0, w, 2);
    wall(0, h - 2, w, h);
    wall(0, 0, 2, h);
    wall(w - 2, 0, w, h);
    wall(130, 0, 132, 150);
    wall(260, 90, 262, h);
    wall(0, 120, 90, 122);
    wall(300, 60, w, 62);
    GridMap::new(res, 0.0, 0.0, w, h, cells).unwrap()
}

/// Ray cast on the grid (step 1 cm) for a synthetic 1081-beam scan.
fn scan_from(g: &GridMap, pose: Pose2) -> Scan {
    common::scan_270(1081, |a| {
        let (c, s) = ((pose.yaw + a).cos(), (pose.yaw + a).sin());
        let mut r = 0.0;
        while r < 30.0 {
            r += 0.01;
            match g.cell_of(pose.x + r * c, pose.y + r * s) {
                Some((i, j)) if GridMap::is_occupied_value(g.value(i, j)) => return r,
                None => return f64::INFINITY,
                _ => {}
            }
        }
        f64::INFINITY
    })
}

fn train_enm(g: &GridMap) -> Arc<enm::Enm> {
    let free = GridFreeSpace::new(g.clone(), 0.4).unwrap();
    let poses = mcl::sample_free_space(&free, 200, &mut mcl::rng::rng_from_seed(2)).unwrap();
    let scans: Vec<enm::PosedScan> = poses
        .iter()
        .map(|p| common::posed_scan(&scan_from(g, *p), p))
        .collect();
    let cfg = enm::TrainConfig {
        iterations: 1000,
        frame_step: 1,
        seed: 1,
        ..Default::default()
    };
    Arc::new(enm::train(&scans, &cfg, &mut |_| {}).unwrap().0)
}

/// A filter of `n` particles (global search and tracking) with the
/// particle-count policy `count`, seed 1.
fn filter(
    n: usize,
    count: CountPolicy,
    obs: Box<dyn ObservationModel>,
    free: Box<dyn mcl::FreeSpace>,
) -> Filter {
    let cfg = FilterConfig {
        count,
        ..FilterConfig::default().with_particles(n, n)
    };
    Filter::new(cfg, obs, free, 1).unwrap()
}

/// Global search with the filter `f`. Every timed update starts from a fresh `init_global`
/// (setup not timed), so the particles are spread uniformly over free space
/// as they are during a real global search (after a few updates on one
/// fixed scan they would collapse onto the truth). With `second`, one more
/// untimed update comes first and the timed one is the second of the
/// search: the particles are then resampled onto the hypotheses that
/// fit the scan, the step that a real global search repeats until it
/// converges. Screening removes few of those particles, so it measures
/// nearly the full observation.
fn run_global(c: &mut Criterion, name: &str, mut f: Filter, scan: &Scan, second: bool) {
    c.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                f.init_global().unwrap();
                let mut odom = Pose2::identity();
                if second {
                    f.update(odom, scan, Pose2::identity()).unwrap();
                    odom = Pose2::new(0.02, 0.0, 0.0);
                }
                let t = Instant::now();
                let out = f.update(odom, scan, Pose2::identity()).unwrap();
                total += t.elapsed();
                black_box(out.updated);
            }
            total
        })
    });
}

/// Tracking: the particles of `f` from a Gaussian around the truth (10 cm,
/// 3 deg); the odometry alternates forward/back so every call moves > 1 cm
/// and runs the observation step.
fn run_tracking(c: &mut Criterion, name: &str, mut f: Filter, scan: &Scan, truth: Pose2) {
    let cov = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(
        0.01,
        0.01,
        3f64.to_radians().powi(2),
    ));
    f.init_gaussian(truth, cov).unwrap();
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            let x = if k.is_multiple_of(2) { 0.0 } else { 0.02 };
            let out = f
                .update(Pose2::new(x, 0.0, 0.0), scan, Pose2::identity())
                .unwrap();
            black_box(out.updated)
        })
    });
}

fn bench(c: &mut Criterion) {
    let g = grid();
    let truth = Pose2::new(4.0, 3.0, 0.4);
    let scan = scan_from(&g, truth);
    let lf = || Box::new(LikelihoodField::new(&g, LikelihoodFieldConfig::default()).unwrap());
    let gfree = || Box::new(GridFreeSpace::new(g.clone(), 0.2).unwrap());
    for (name, second) in [
        ("lf_update_80000_global", false),
        ("lf_update_80000_global_second", true),
    ] {
        let f = filter(80_000, CountPolicy::default(), lf(), gfree());
        run_global(c, name, f, &scan, second);
    }
    let f = filter(1_000, CountPolicy::Fixed, lf(), gfree());
    run_tracking(c, "lf_update_1000_tracking", f, &scan, truth);
    let enm = train_enm(&g);
    let efree = || Box::new(EnmFreeSpace::new(enm.clone()));
    // Default model (per-beam cost truncated at 1 m, two-stage screening),
    // the same without screening, the paper's untruncated likelihood
    // without screening, and a 0.3 m truncation.
    // and the default without the open-space rule (`_no_open_space`).
    let screen = Some(mcl::Screening::default());
    let open = EnmObservation::new(enm.clone()).open_space;
    for (tag, tau, scr, open) in [
        ("", Some(1.0), screen, open),
        ("_no_open_space", Some(1.0), screen, None),
        ("_unscreened", Some(1.0), None, open),
        ("_paper", None, None, None),
        ("_tau0.3", Some(0.3), screen, open),
    ] {
        let obs = || {
            Box::new(
                EnmObservation::new(enm.clone())
                    .with_max_cost(tau)
                    .with_screening(scr)
                    .with_open_space(open),
            )
        };
        for (suffix, second) in [("", false), ("_second", true)] {
            let name = format!("enm{tag}_update_80000_global{suffix}");
            let f = filter(80_000, CountPolicy::default(), obs(), efree());
            run_global(c, &name, f, &scan, second);
        }
        let name = format!("enm{tag}_update_1000_tracking");
        let f = filter(1_000, CountPolicy::Fixed, obs(), efree());
        run_tracking(c, &name, f, &scan, truth);
        // The observation model alone on a fixed set of 1,000 particles near
        // the truth (no filter dynamics).
        let mut p = mcl::ParticleSet::default();
        let mut rng = mcl::rng::rng_from_seed(5);
        for _ in 0..1000 {
            let g = |r: &mut mcl::McRng, s: f64| s * mcl::rng::gaussian(r);
            let d = (g(&mut rng, 0.1), g(&mut rng, 0.1), g(&mut rng, 0.05));
            p.push(
                Pose2::new(truth.x + d.0, truth.y + d.1, truth.yaw + d.2),
                0.0,
            );
        }
        let o = obs();
        let mut out = vec![0.0; p.len()];
        c.bench_function(&format!("enm{tag}_observation_1000"), |b| {
            b.iter(|| black_box(o.log_likelihoods(&p, &scan, &Pose2::identity(), &mut out)))
        });
    }
    // Resampling 80,000 particles of a global search weighted by one scan
    // (tempered by 0.25, as the localizer does): plain systematic, and with
    // the mode floor (binning, sorting, one draw per live bin).
    let mut set = mcl::ParticleSet::default();
    for p in mcl::sample_free_space(&*efree(), 80_000, &mut mcl::rng::rng_from_seed(8)).unwrap() {
        set.push(p, 0.0);
    }
    let mut ll = vec![0.0; set.len()];
    EnmObservation::new(enm.clone()).log_likelihoods(&set, &scan, &Pose2::identity(), &mut ll);
    for (w, l) in set.logw.iter_mut().zip(&ll) {
        *w = 0.25 * l;
    }
    set.normalize();
    let weights = set.weights();
    let mut rng = mcl::rng::rng_from_seed(4);
    c.bench_function("systematic_resample_80000", |b| {
        b.iter(|| black_box(mcl::SystematicResampler.resample(&weights, 80_000, &mut rng)))
    });
    let floor = mcl::ModeFloor::default();
    c.bench_function("floored_resample_80000", |b| {
        b.iter(|| {
            black_box(mcl::floored_resample(
                &set,
                &set.logw,
                Some(&ll),
                80_000,
                &floor,
                &mcl::SystematicResampler,
                &mut rng,
            ))
        })
    });
    // The occlusion-tolerant health fit, once per update: the beam costs of
    // one pose and a sphere trace of every beam through the ENM's SDF.
    let o = EnmObservation::new(enm.clone());
    let mut terms = Vec::new();
    c.bench_function("enm_beam_terms_one_pose", |b| {
        b.iter(|| black_box(o.beam_terms(&truth, &scan, &Pose2::identity(), 0.3, &mut terms)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
