//! The ENM observation model and ENM free space on an ENM trained (by the
//! `enm` crate) from synthetic scans of the box room.

use crate::common;

use std::sync::{Arc, OnceLock};

use common::{MOUNT, World};
use enm::{Enm, TrainConfig};
use mcl::{
    EnmFreeSpace, EnmObservation, Filter, FilterConfig, FreeSpace, ObservationModel, ParticleSet,
    Pose2, Scan, sample_free_space,
};
use nalgebra::{Matrix3, Vector3};

/// One ENM for all tests of this file (training takes a few seconds).
fn model() -> Arc<Enm> {
    static M: OnceLock<Arc<Enm>> = OnceLock::new();
    M.get_or_init(|| {
        let world = World::box_room();
        let mut scans = Vec::new();
        // Scans from a grid of poses that covers the room.
        for i in 0..12 {
            for j in 0..7 {
                let robot = Pose2::new(
                    0.6 + i as f64 * 0.6,
                    0.6 + j as f64 * 0.6,
                    (i * 7 + j) as f64 * 0.9,
                );
                if !world.is_free(robot.x, robot.y, 0.35) {
                    continue;
                }
                let s = common::scan(&world, &robot, 1081);
                scans.push(common::posed_scan(&s, &robot.compose(&MOUNT)));
            }
        }
        let cfg = TrainConfig {
            iterations: 400,
            batch_rays: 1024,
            frame_step: 1,
            seed: 1,
            ..Default::default()
        };
        let (enm, _report) = enm::train(&scans, &cfg, &mut |_| {}).expect("ENM training failed");
        Arc::new(enm)
    })
    .clone()
}

/// The model's log-likelihood of one pose from scalar reference queries:
/// the paper's formula (`tau = None`) or the truncated one, where a beam
/// costs `tau` from `|sdf| >= open` (the open-space level, when it is below
/// `tau`). Returns (log-likelihood, beams, beams whose |sdf| is within
/// 1e-4 m of that threshold, where the kernel's and the reference's
/// rounding may pick different branches).
fn reference_log_likelihood(
    scan: &Scan,
    pose: &Pose2,
    tau: Option<f64>,
    open: Option<f64>,
    lambda: f64,
) -> (f64, usize, usize) {
    let laser = pose.compose(&MOUNT);
    let enm = model();
    let (mut cost, mut n, mut ambiguous) = (0.0f64, 0, 0);
    for i in scan.evenly_decimated(128) {
        let r = scan.ranges[i];
        if !scan.is_valid_range(r) {
            continue;
        }
        let a = laser.yaw + scan.angles[i];
        let (ex, ey) = laser.transform_point(r * scan.angles[i].cos(), r * scan.angles[i].sin());
        let (s, ps) = enm.query_reference(ex as f32, ey as f32, mcl::wrap_angle(a) as f32);
        let (s, ps) = (s.abs() as f64, ps.abs() as f64);
        cost += match tau {
            None => (s + ps) / 2.0,
            Some(t) => {
                let cut = open.filter(|l| *l < t).unwrap_or(t);
                if (s - cut).abs() < 1e-4 {
                    ambiguous += 1;
                }
                if s >= cut { t } else { ((s + ps) / 2.0).min(t) }
            }
        };
        n += 1;
    }
    (-lambda * cost / n as f64, n, ambiguous)
}

#[test]
fn enm_likelihood_prefers_the_true_pose() {
    let world = World::box_room();
    let plateau = model().sdf_plateau().expect("known points") as f64;
    let level = mcl::OPEN_SPACE_FRACTION * plateau;
    let mut open_space_beams = 0;
    for (tau, open) in [
        (None, Some(level)),
        (Some(1.0), None),
        (Some(1.0), Some(level)),
        (Some(0.3), Some(level)),
    ] {
        let obs = EnmObservation::new(model()).with_max_cost(tau);
        // The default level is the documented share of the plateau.
        assert_eq!(obs.open_space, Some(level));
        let obs = obs.with_open_space(open);
        for truth in [Pose2::new(2.5, 2.0, 0.3), Pose2::new(6.0, 3.5, -2.0)] {
            let scan = common::scan(&world, &truth, 1081);
            let mut p = ParticleSet::default();
            let shifts = [
                (0.0, 0.0, 0.0),
                (0.15, 0.0, 0.0),
                (0.0, -0.15, 0.0),
                (0.0, 0.0, 0.08),
                (1.0, 0.5, 1.0),
                (-1.5, 0.7, 2.5),
            ];
            for s in shifts {
                p.push(
                    Pose2::new(truth.x + s.0, truth.y + s.1, truth.yaw + s.2),
                    0.0,
                );
            }
            // Global search uses the open-space level, tracking does not.
            let mut out = vec![0.0; p.len()];
            let nb = obs.log_likelihoods_global(&p, &scan, &MOUNT, &mut out);
            assert!(nb > 100 && nb <= 128, "{nb} beams");
            let mut track = vec![0.0; p.len()];
            assert_eq!(obs.log_likelihoods(&p, &scan, &MOUNT, &mut track), nb);
            for k in 1..out.len() {
                assert!(
                    out[0] > out[k],
                    "tau {tau:?}: truth {} not above shift {k} {} ({out:?})",
                    out[0],
                    out[k]
                );
            }
            // Reference: the formula evaluated with scalar ENM queries, at
            // every pose (the far shifts have many truncated beams).
            let mut saturated = 0;
            for (k, l) in out.iter().enumerate() {
                let (expected, n, ambiguous) =
                    reference_log_likelihood(&scan, &p.pose(k), tau, open, 20.0);
                assert_eq!(n, nb);
                let (tracked, _, amb) =
                    reference_log_likelihood(&scan, &p.pose(k), tau, None, 20.0);
                let slack_t = amb as f64 * 20.0 * tau.unwrap_or(0.0) / n as f64;
                assert!(
                    (track[k] - tracked).abs() < 1e-3 * tracked.abs().max(1.0) + slack_t,
                    "tau {tau:?}, pose {k}, tracking: {} vs {tracked}",
                    track[k]
                );
                if tau == Some(1.0) && open.is_some() {
                    // Beams that the open-space level alone prices at tau.
                    let (plain, _, _) =
                        reference_log_likelihood(&scan, &p.pose(k), tau, None, 20.0);
                    assert!(expected <= plain + 1e-12, "{expected} > {plain}");
                    open_space_beams += (expected < plain - 1e-9) as usize;
                }
                // A beam at the threshold may take the other branch.
                let slack = ambiguous as f64 * 20.0 * tau.unwrap_or(0.0) / n as f64;
                assert!(
                    (l - expected).abs() < 1e-3 * expected.abs().max(1.0) + slack,
                    "tau {tau:?}, pose {k}: {l} vs {expected}"
                );
                if let Some(t) = tau {
                    saturated += (expected < -20.0 * t * 0.5) as usize;
                }
            }
            if tau == Some(0.3) {
                assert!(saturated >= 1, "no pose with mostly truncated beams");
            }
            // Every beam costs at most tau: ln p >= -lambda * tau.
            if let Some(t) = tau {
                for l in &out {
                    assert!(*l >= -20.0 * t - 1e-9, "tau {t}: {l}");
                }
            }
        }
    }
    // The far shifts put end points in open space, where the level matters.
    assert!(
        open_space_beams >= 2,
        "{open_space_beams} poses priced by the level"
    );
}

#[test]
fn enm_scan_without_valid_beams_is_skipped() {
    let obs = EnmObservation::new(model());
    let mut p = ParticleSet::default();
    p.push(Pose2::new(2.0, 2.0, 0.0), 0.0);
    let mut out = vec![123.0];
    let angles: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
    for r in [f64::INFINITY, f64::NAN] {
        let s = Scan::new(vec![r; 100], angles.clone(), 0.05, 30.0).unwrap();
        assert_eq!(obs.log_likelihoods(&p, &s, &MOUNT, &mut out), 0);
    }
}

#[test]
fn enm_free_space_samples_lie_in_the_sdf_band() {
    let enm = model();
    let free = EnmFreeSpace::new(enm.clone());
    let b = free.bounds();
    assert!(
        b[0] < 0.0 && b[2] > 8.0,
        "bounds {b:?} should cover the room"
    );
    let poses = sample_free_space(&free, 2000, &mut mcl::rng::rng_from_seed(3)).unwrap();
    for q in &poses {
        let s = enm.sdf(q.x as f32, q.y as f32);
        assert!(s > 0.35 && s < 1.0, "sample {q:?} has sdf {s}");
    }
    // Most samples are really inside the room (the band excludes unknown space).
    let world = World::box_room();
    let inside = poses
        .iter()
        .filter(|q| world.is_free(q.x, q.y, 0.0))
        .count();
    assert!(
        inside as f64 > 0.9 * poses.len() as f64,
        "{inside} of {} inside",
        poses.len()
    );
}

#[test]
fn enm_tracking_follows_the_robot() {
    let world = Arc::new(World::box_room());
    let cfg = FilterConfig::default();
    let enm = model();
    let mut f = Filter::new(
        cfg,
        Box::new(EnmObservation::new(enm.clone())),
        Box::new(EnmFreeSpace::new(enm)),
        8,
    )
    .unwrap();
    let path = common::circle_path(2.5, 2.5, 1.2, 0.05, 60);
    f.init_gaussian(
        path[0],
        Matrix3::from_diagonal(&Vector3::new(0.01, 0.01, 0.003)),
    )
    .unwrap();
    let est = common::drive(&mut f, &world, &path, &path, 1081);
    let sq: f64 = est
        .iter()
        .zip(&path)
        .skip(10)
        .map(|(e, t)| common::error(&e.pose, t).0.powi(2))
        .sum();
    let rmse = (sq / (est.len() - 10) as f64).sqrt();
    assert!(rmse < 0.05, "ENM tracking RMSE {rmse:.3} m");
}

/// A box-room scan from a fixed true pose, and `n` poses drawn (with `seed`)
/// uniformly over the ENM's free space: a global-search particle set.
fn scan_and_free_poses(n: usize, seed: u64) -> (Pose2, Scan, Vec<Pose2>) {
    let truth = Pose2::new(2.5, 2.0, 0.3);
    let scan = common::scan(&World::box_room(), &truth, 1081);
    let free = EnmFreeSpace::new(model());
    let mut rng = mcl::rng::rng_from_seed(seed);
    (truth, scan, sample_free_space(&free, n, &mut rng).unwrap())
}

/// Two-stage screening: every particle that survives stage 1 gets exactly
/// the unscreened log-likelihood; the others keep their stage-1 estimate,
/// which lies more than `lambda * margin` below the best one. Most of a
/// global particle set stops after stage 1, and the result does not depend
/// on the thread count.
#[test]
fn enm_screening_is_exact_for_survivors() {
    let (truth, scan, poses) = scan_and_free_poses(6000, 11);
    let enm = model();
    let mut p = ParticleSet::default();
    for q in &poses {
        p.push(*q, 0.0);
    }
    for k in 0..50 {
        let d = 0.002 * k as f64;
        p.push(Pose2::new(truth.x + d, truth.y - d, truth.yaw + d), 0.0);
    }
    let screening = mcl::Screening::default();
    assert!(p.len() >= screening.min_particles);
    let screened = EnmObservation::new(enm.clone());
    let full = EnmObservation::new(enm.clone()).with_screening(None);
    let mut a = vec![0.0; p.len()];
    let mut b = vec![0.0; p.len()];
    let nb = screened.log_likelihoods_global(&p, &scan, &MOUNT, &mut a);
    assert_eq!(full.log_likelihoods_global(&p, &scan, &MOUNT, &mut b), nb);
    let best = a.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert_eq!(
        best.to_bits(),
        b.iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
            .to_bits()
    );
    let cut = best - 20.0 * screening.margin;
    let (mut same, mut stopped) = (0, 0);
    for k in 0..p.len() {
        if a[k].to_bits() == b[k].to_bits() {
            same += 1;
        } else {
            stopped += 1;
            assert!(
                a[k] < cut + 1e-9,
                "particle {k}: {} differs but above the cut",
                a[k]
            );
            // The stage-1 estimate is a mean over a quarter of the beams:
            // close to the full one, and also far below the best.
            assert!((a[k] - b[k]).abs() < 20.0 * 0.6, "{} vs {}", a[k], b[k]);
        }
    }
    // The poses near the truth all survive.
    for k in poses.len()..p.len() {
        assert_eq!(a[k].to_bits(), b[k].to_bits(), "near-truth particle {k}");
    }
    assert!(
        stopped * 2 > p.len(),
        "only {stopped} of {} stopped after stage 1",
        p.len()
    );
    assert!(same >= 50);
    // One thread gives the same bits.
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let mut c = vec![0.0; p.len()];
    pool.install(|| screened.log_likelihoods_global(&p, &scan, &MOUNT, &mut c));
    assert!(a.iter().zip(&c).all(|(x, y)| x.to_bits() == y.to_bits()));
    // While tracking, nothing is screened: every particle gets the full
    // likelihood, even in a set this large.
    let (mut ta, mut tb) = (vec![0.0; p.len()], vec![0.0; p.len()]);
    screened.log_likelihoods(&p, &scan, &MOUNT, &mut ta);
    full.log_likelihoods(&p, &scan, &MOUNT, &mut tb);
    assert!(ta.iter().zip(&tb).all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// A screened set in which every particle survives stage 1 (a search whose
/// modes have formed) gets exactly the unscreened log-likelihoods.
#[test]
fn enm_screening_of_a_set_that_all_survives_is_exact() {
    let (truth, scan, _) = scan_and_free_poses(1, 12);
    let enm = model();
    let mut p = ParticleSet::default();
    for k in 0..6000 {
        let d = 0.01 * ((k % 37) as f64 / 37.0 - 0.5);
        let e = 0.01 * ((k % 11) as f64 / 11.0 - 0.5);
        p.push(Pose2::new(truth.x + d, truth.y + e, truth.yaw + d - e), 0.0);
    }
    assert!(p.len() >= mcl::Screening::default().min_particles);
    let screened = EnmObservation::new(enm.clone());
    let full = EnmObservation::new(enm).with_screening(None);
    let (mut a, mut b) = (vec![0.0; p.len()], vec![0.0; p.len()]);
    screened.log_likelihoods_global(&p, &scan, &MOUNT, &mut a);
    full.log_likelihoods_global(&p, &scan, &MOUNT, &mut b);
    let best = b.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(
        b.iter().all(|&v| v > best - 20.0 * 0.1),
        "a particle far from the best"
    );
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// A particle's log-likelihood does not depend on the other particles of the
/// set or on their order (the model evaluates them in its own order and
/// writes each result back to its particle): the same bits alone, in the
/// set, and in the reversed set, with and without screening.
#[test]
fn enm_likelihood_of_a_particle_does_not_depend_on_the_set() {
    let (truth, scan, mut poses) = scan_and_free_poses(5000, 12);
    let enm = model();
    for k in 0..40 {
        let d = 0.003 * k as f64;
        poses.push(Pose2::new(truth.x - d, truth.y + d, truth.yaw - d));
    }
    let set = |ps: &[Pose2]| {
        let mut p = ParticleSet::default();
        for q in ps {
            p.push(*q, 0.0);
        }
        p
    };
    let forward = set(&poses);
    let reversed: Vec<Pose2> = poses.iter().rev().copied().collect();
    let backward = set(&reversed);
    for obs in [
        EnmObservation::new(enm.clone()),
        EnmObservation::new(enm.clone()).with_screening(None),
    ] {
        let mut a = vec![0.0; poses.len()];
        let mut b = vec![0.0; poses.len()];
        obs.log_likelihoods_global(&forward, &scan, &MOUNT, &mut a);
        obs.log_likelihoods_global(&backward, &scan, &MOUNT, &mut b);
        let n = poses.len();
        for k in 0..n {
            assert_eq!(a[k].to_bits(), b[n - 1 - k].to_bits(), "particle {k}");
        }
        // Alone (a set too small to screen), for the particles that get the
        // exact likelihood in the set: all of them without screening, the
        // near-truth ones with it.
        let unscreened = obs.screening.is_none();
        for k in (0..n).filter(|&k| unscreened && k % 97 == 0 || k >= n - 40) {
            let mut one = [0.0];
            obs.log_likelihoods_global(&set(&poses[k..k + 1]), &scan, &MOUNT, &mut one);
            assert_eq!(one[0].to_bits(), a[k].to_bits(), "particle {k} alone");
        }
    }
}

#[test]
fn enm_baked_likelihood_follows_the_network() {
    // The same observation model on the network tabulated once: its
    // log-likelihoods differ from the network's only by the table's error
    // (mean beam costs within a few millimetres), and it ranks the poses
    // alike. It does query the table (the bits differ).
    let world = World::box_room();
    let enm = model();
    let baked = Arc::new(enm::BakedEnm::bake(&enm, enm::BakeConfig::default()).unwrap());
    let net = EnmObservation::new(enm.clone());
    let tab = EnmObservation::new(enm.clone()).with_baked(Some(baked));
    assert!(tab.is_baked() && !net.is_baked());
    let (mut differ, mut worst) = (0, 0.0f64);
    for truth in [Pose2::new(2.5, 2.0, 0.3), Pose2::new(6.0, 3.5, -2.0)] {
        let scan = common::scan(&world, &truth, 1081);
        let mut p = ParticleSet::default();
        for s in [
            (0.0, 0.0, 0.0),
            (0.15, 0.0, 0.0),
            (0.0, -0.15, 0.0),
            (0.0, 0.0, 0.08),
        ] {
            p.push(
                Pose2::new(truth.x + s.0, truth.y + s.1, truth.yaw + s.2),
                0.0,
            );
        }
        for global in [false, true] {
            let (mut a, mut b) = (vec![0.0; p.len()], vec![0.0; p.len()]);
            if global {
                net.log_likelihoods_global(&p, &scan, &MOUNT, &mut a);
                tab.log_likelihoods_global(&p, &scan, &MOUNT, &mut b);
            } else {
                net.log_likelihoods(&p, &scan, &MOUNT, &mut a);
                tab.log_likelihoods(&p, &scan, &MOUNT, &mut b);
            }
            for k in 0..a.len() {
                // lambda 20 / m: 0.2 nats is 1 cm of mean beam cost.
                worst = worst.max((a[k] - b[k]).abs());
                differ += (a[k].to_bits() != b[k].to_bits()) as usize;
            }
            for k in 1..a.len() {
                assert!(
                    b[0] > b[k],
                    "baked: the truth {} against shift {k}: {}",
                    b[0],
                    b[k]
                );
            }
        }
    }
    assert!(worst < 0.2, "largest difference {worst} nats");
    assert!(differ > 0, "the baked model gave the network's bits");
}

/// The per-beam loops of the observation model (end points, costs, sums)
/// run eight lanes wide where the CPU has AVX2 and one at a time where it
/// has not: the log-likelihoods are the same bits either way, on the
/// network and on the baked map, while tracking and in a global search.
#[test]
fn enm_likelihoods_are_the_same_bits_with_and_without_avx2() {
    use enm::lane::{SimdLevel, cap_simd_level};
    let (_, scan, poses) = scan_and_free_poses(3_000, 11);
    let mut p = ParticleSet::default();
    for q in &poses {
        p.push(*q, 0.0);
    }
    let enm = model();
    let baked = Arc::new(enm::BakedEnm::bake(&enm, enm::BakeConfig::default()).unwrap());
    for obs in [
        EnmObservation::new(enm.clone()),
        EnmObservation::new(enm.clone()).with_baked(Some(baked)),
    ] {
        let run = |global: bool| {
            let mut out = vec![0.0; p.len()];
            if global {
                obs.log_likelihoods_global(&p, &scan, &MOUNT, &mut out);
            } else {
                obs.log_likelihoods(&p, &scan, &MOUNT, &mut out);
            }
            out.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        };
        for global in [false, true] {
            let wide = run(global);
            cap_simd_level(Some(SimdLevel::Portable));
            let narrow = run(global);
            cap_simd_level(None);
            assert_eq!(wide, narrow, "baked {}, global {global}", obs.is_baked());
            // Not vacuous: the particles have different likelihoods.
            assert!(wide.iter().any(|b| *b != wide[0]));
        }
    }
}
