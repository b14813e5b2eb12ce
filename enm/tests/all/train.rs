//! Training on an analytic box room: accuracy against the exact SDF,
//! thread-count independence, dead starts, bad input.

use crate::common;

use enm::{EnmError, PosedScan, TrainConfig, train};

fn short_recipe(iterations: usize, seed: u64) -> TrainConfig {
    TrainConfig {
        iterations,
        batch_rays: 512,
        frame_step: 1,
        seed,
        ..TrainConfig::default()
    }
}

/// SDF mean absolute error (m) over a fine lattice of free-space points
/// within 0.25 m of a surface, and the two-sided variant (|sdf| < 0.25,
/// including up to 0.1 m behind surfaces).
fn near_surface_mae(enm: &enm::Enm) -> (f64, f64, usize) {
    let (mut e1, mut n1, mut e2, mut n2) = (0.0, 0usize, 0.0, 0usize);
    let step = 0.013;
    let mut y = -0.1;
    while y < 6.1 {
        let mut x = -0.1;
        while x < 8.1 {
            let t = common::sdf(x, y);
            if t.abs() < 0.25 {
                let p = enm.sdf(x as f32, y as f32) as f64;
                if t > 0.0 {
                    e1 += (p - t).abs();
                    n1 += 1;
                }
                if t > -0.1 {
                    e2 += (p - t).abs();
                    n2 += 1;
                }
            }
            x += step;
        }
        y += step;
    }
    (e1 / n1 as f64, e2 / n2 as f64, n1)
}

#[test]
fn box_room_reaches_sdf_mae_below_3cm() {
    let scans = common::box_room_scans(40, 7);
    let cfg = short_recipe(800, 1);
    let mut last = None;
    let (enm, report) = train(&scans, &cfg, &mut |p| last = Some(*p)).unwrap();
    let (mae, mae2, n) = near_surface_mae(&enm);
    eprintln!(
        "box room: {:.2} s, loss {:?}, SDF MAE free side {:.2} cm ({n} pts), two-sided {:.2} cm, restarts {}",
        report.seconds,
        report.final_loss,
        mae * 100.0,
        mae2 * 100.0,
        report.restarts
    );
    // The trained model's paper-size query kernel agrees with the scalar reference.
    let (n, err) = enm.paper_kernel_stats().expect("paper shape");
    eprintln!("direction table of the trained model: {n} intervals, error {err:e}");
    let (mut worst, mut known) = (0.0f32, 0);
    let (mut xs, mut ys, mut a) = (vec![], vec![], vec![]);
    for i in 0..4000 {
        let f = i as f32;
        xs.push(0.1 + (f * 0.618_034).fract() * 7.8);
        ys.push(0.1 + (f * 0.414_213).fract() * 5.8);
        a.push((f * 0.732_05).fract() * 12.0 - 6.0);
    }
    let mut s = vec![0.0; xs.len()];
    let mut p = vec![0.0; xs.len()];
    enm.query_batch(&xs, &ys, &a, &mut s, &mut p);
    for i in 0..xs.len() {
        let (rs, rp) = enm.query_reference(xs[i], ys[i], a[i]);
        if rs == enm::UNKNOWN_DISTANCE {
            continue;
        }
        known += 1;
        let e = (s[i] - rs).abs().max((p[i] - rp).abs());
        worst = worst.max(e / rs.abs().max(rp.abs()).max(1.0));
    }
    eprintln!("trained model: {known} known queries, worst error {worst:e} vs reference");
    assert!(
        known > 3000 && worst <= 1e-5,
        "{known} known, error {worst:e}"
    );
    let last = last.unwrap();
    assert_eq!(last.iteration, 800);
    assert_eq!(report.rays_sampled, 800 * 512);
    assert!(mae < 0.03, "SDF MAE {:.2} cm >= 3 cm", mae * 100.0);

    // The open-space plateau: above the training truncation band, and what
    // the SDF reads far from every wall; near a wall the SDF is well below.
    let plateau = enm.sdf_plateau().expect("a trained model has known points");
    let (mut far, mut nfar) = (0.0f64, 0);
    for i in 0..400 {
        let (x, y) = (0.1 + (i % 20) as f64 * 0.4, 0.1 + (i / 20) as f64 * 0.3);
        if common::sdf(x, y) > 1.0 {
            far += enm.sdf(x as f32, y as f32) as f64;
            nfar += 1;
        }
    }
    let far = far / nfar as f64;
    let near = enm.sdf(0.2, 3.0) as f64 - common::sdf(0.2, 3.0);
    eprintln!("SDF plateau {plateau:.3} m; mean SDF > 1 m from walls {far:.3} m ({nfar} pts)");
    assert!(
        plateau > cfg.truncation && plateau < 1.0,
        "plateau {plateau}"
    );
    assert!(
        nfar > 10 && (far - plateau as f64).abs() < 0.05,
        "far {far} plateau {plateau}"
    );
    assert!(near.abs() < 0.05, "SDF error {near} m near the wall");
}

fn few_scans() -> Vec<PosedScan> {
    common::box_room_scans(4, 3)
}

fn weights_bits(enm: &enm::Enm) -> Vec<u32> {
    let net = enm.network();
    let mut v: Vec<u32> = net.features.iter().map(|x| x.to_bits()).collect();
    for l in net.layers() {
        v.extend(l.w.iter().chain(l.b.iter()).map(|x| x.to_bits()));
    }
    v
}

#[test]
fn one_and_two_threads_train_identical_weights() {
    let scans = few_scans();
    let cfg = TrainConfig {
        iterations: 20,
        batch_rays: 300, // not a multiple of the chunk size: exercises padding
        frame_step: 1,
        seed: 5,
        ..TrainConfig::default()
    };
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| train(&scans, &cfg, &mut |_| {}).unwrap())
    };
    let (a, ra) = run(1);
    let (b, rb) = run(2);
    assert_eq!(weights_bits(&a), weights_bits(&b));
    assert_eq!(ra.final_loss, rb.final_loss);
    // And training changed something (the comparison is not vacuous).
    assert!(a.network().features.iter().any(|v| *v != 0.0));
    // A different seed gives different weights.
    let (c, _) = train(
        &scans,
        &TrainConfig {
            seed: 6,
            ..cfg.clone()
        },
        &mut |_| {},
    )
    .unwrap();
    assert_ne!(weights_bits(&a), weights_bits(&c));
}

fn dead_count(detect: bool) -> (usize, usize) {
    let scans = few_scans();
    let (mut dead, mut restarts) = (0, 0);
    for seed in 0..100 {
        let cfg = TrainConfig {
            iterations: 3,
            batch_rays: 64,
            frame_step: 1,
            seed,
            dead_start_iterations: if detect { 3 } else { 0 },
            ..TrainConfig::default()
        };
        let (enm, rep) = train(&scans, &cfg, &mut |_| {}).unwrap();
        restarts += rep.restarts;
        if enm.known_fraction() == 0.0 {
            dead += 1;
        }
    }
    (dead, restarts)
}

#[test]
fn no_seed_stays_dead() {
    let (dead, restarts) = dead_count(true);
    assert_eq!(dead, 0, "{dead} of 100 seeds stayed dead");
    // Without the check the flaw shows up (so the test above can fail).
    let (dead_plain, none) = dead_count(false);
    eprintln!("dead starts: {dead_plain}/100 without detection, {restarts} restarts with it");
    assert_eq!(none, 0);
    assert!(
        dead_plain > 0,
        "expected some dead starts without detection"
    );
    assert!(restarts >= dead_plain);
}

#[test]
fn nan_and_invalid_ranges_are_skipped() {
    let mut scans = few_scans();
    let clean = scans.clone();
    let mut expected_drops = 0u64;
    for s in &clean {
        expected_drops += s
            .ranges
            .iter()
            .filter(|r| !(r.is_finite() && **r > s.range_min && **r < s.range_max))
            .count() as u64;
    }
    let mut injected = 0u64;
    for s in scans.iter_mut() {
        for (i, r) in s.ranges.iter_mut().enumerate() {
            let bad = match i % 7 {
                0 => f32::NAN,
                1 => 0.0,
                2 => f32::NEG_INFINITY,
                3 => 0.01, // below range_min
                4 => 31.0, // above range_max
                _ => continue,
            };
            if r.is_finite() {
                injected += 1;
            }
            *r = bad;
        }
    }
    let cfg = TrainConfig {
        iterations: 5,
        batch_rays: 128,
        frame_step: 1,
        ..TrainConfig::default()
    };
    let (enm, rep) = train(&scans, &cfg, &mut |_| {}).unwrap();
    assert_eq!(rep.returns_dropped, expected_drops + injected);
    let total: usize = scans.iter().map(|s| s.ranges.len()).sum();
    assert_eq!(rep.rays_in_pool as u64, total as u64 - rep.returns_dropped);
    assert!(enm.network().features.iter().all(|v| v.is_finite()));
    assert!(rep.final_loss.total.is_finite());
}

#[test]
fn no_valid_scans_is_an_error() {
    let mut scans = few_scans();
    for s in scans.iter_mut() {
        s.ranges.iter_mut().for_each(|r| *r = f32::NAN);
    }
    let err = train(&scans, &TrainConfig::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, EnmError::NoValidScans { .. }), "{err}");
    assert!(err.to_string().contains("no valid scan returns"));
    let err = train(&[], &TrainConfig::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, EnmError::NoValidScans { scans: 0, .. }));
    let mut bad = few_scans();
    bad[1].laser_pose[0] = f64::NAN;
    let err = train(&bad, &TrainConfig::default(), &mut |_| {}).unwrap_err();
    assert!(matches!(err, EnmError::BadScan { index: 1, .. }), "{err}");
    for cfg in [
        TrainConfig {
            batch_rays: 0,
            ..TrainConfig::default()
        },
        TrainConfig {
            eikonal_stride: 0,
            ..TrainConfig::default()
        },
    ] {
        assert!(matches!(
            train(&few_scans(), &cfg, &mut |_| {}).unwrap_err(),
            EnmError::InvalidConfig(_)
        ));
    }
}

/// Mean of `| |grad s| - 1 |` (central differences, 1 cm) over quasi-random
/// points 0.02 to 0.25 m in front of a box-room wall.
fn eikonal_residual(enm: &enm::Enm) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    let h = 0.01f32;
    for i in 0..20_000 {
        let f = i as f64;
        let (x, y) = (
            0.05 + (f * 0.618_034).fract() * 7.9,
            0.05 + (f * 0.414_213).fract() * 5.9,
        );
        let t = common::sdf(x, y);
        if !(t > 0.02 && t < 0.25) {
            continue;
        }
        let (x, y) = (x as f32, y as f32);
        let gx = (enm.sdf(x + h, y) - enm.sdf(x - h, y)) / (2.0 * h);
        let gy = (enm.sdf(x, y + h) - enm.sdf(x, y - h)) / (2.0 * h);
        sum += ((gx * gx + gy * gy).sqrt() as f64 - 1.0).abs();
        n += 1;
    }
    assert!(n > 1000, "{n} points");
    sum / n as f64
}

/// With the Eikonal term on every second surface sample (`eikonal_stride =
/// 2`) training gives maps as accurate, and as close to a unit gradient, as
/// the paper's recipe (every sample), while the term still acts: without it
/// the gradient strays further from unit length.
#[test]
fn every_second_surface_sample_trains_maps_like_every_sample() {
    let scans = common::box_room_scans(40, 7);
    let fit = |eikonal_stride: usize, eikonal_weight: f32| {
        let cfg = TrainConfig {
            eikonal_stride,
            eikonal_weight,
            ..short_recipe(800, 1)
        };
        let (enm, _) = train(&scans, &cfg, &mut |_| {}).unwrap();
        (near_surface_mae(&enm).0, eikonal_residual(&enm))
    };
    let (mae1, res1) = fit(1, 0.1);
    let (mae2, res2) = fit(2, 0.1);
    let (_, res_off) = fit(1, 0.0);
    eprintln!(
        "SDF MAE {:.2} / {:.2} cm, | |grad| - 1 | {res1:.3} / {res2:.3} (every / every 2nd sample), {res_off:.3} without the term",
        mae1 * 100.0,
        mae2 * 100.0
    );
    assert!(mae1 < 0.03 && mae2 < 0.03, "{mae1} {mae2}");
    assert!((mae2 - mae1).abs() < 0.004, "{mae1} {mae2}");
    assert!(
        res2 < 1.25 * res1 && res2 < res_off,
        "{res1} {res2} {res_off}"
    );
}

#[test]
fn grid_bounds_come_from_the_data_or_the_config() {
    let scans = few_scans();
    let cfg = TrainConfig {
        iterations: 1,
        batch_rays: 16,
        frame_step: 1,
        ..TrainConfig::default()
    };
    let (enm, _) = train(&scans, &cfg, &mut |_| {}).unwrap();
    let b = enm.bounds();
    // The room spans [0, 8] x [0, 6]; 1 m margin, snapped to 0.1 m.
    for (got, want) in b.iter().zip([-1.0, -1.0, 9.0, 7.0]) {
        assert!((got - want).abs() < 0.11, "bounds {b:?}");
    }
    let mut cfg2 = cfg.clone();
    cfg2.model.bounds = Some([-2.0, -3.0, 10.0, 4.0]);
    let (enm2, _) = train(&scans, &cfg2, &mut |_| {}).unwrap();
    let b2 = enm2.bounds();
    for (got, want) in b2.iter().zip([-2.0, -3.0, 10.0, 4.0]) {
        assert!((got - want).abs() < 1e-4, "bounds {b2:?}");
    }
    // Outside the grid is unknown.
    assert_eq!(enm2.sdf(20.0, 20.0), enm::UNKNOWN_DISTANCE);
}

#[test]
fn other_network_sizes_train_on_the_generic_path() {
    // Not the paper shape: the generic lane kernel computes the gradient.
    let scans = few_scans();
    let mut cfg = TrainConfig {
        iterations: 15,
        batch_rays: 100,
        frame_step: 1,
        seed: 2,
        ..TrainConfig::default()
    };
    cfg.model.psdf_width = 12;
    cfg.model.pe_bands = 2;
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| train(&scans, &cfg, &mut |_| {}).unwrap())
    };
    let (a, ra) = run(1);
    let (b, _) = run(2);
    assert!(a.paper_kernel_stats().is_none());
    assert_eq!(weights_bits(&a), weights_bits(&b));
    assert!(ra.final_loss.total.is_finite());
    assert!(a.network().features.iter().any(|v| *v != 0.0));
}

/// The stride is written with the recipe (so the paper's recipe and the
/// default have different scenario cache keys) and read back; a recipe
/// without it reads as the default, 2, and the paper's preset is the
/// default with stride 1.
#[test]
fn the_eikonal_stride_is_serialized_and_defaults_to_two() {
    assert_eq!(TrainConfig::default().eikonal_stride, 2);
    let paper = TrainConfig::paper();
    assert_eq!(
        paper,
        TrainConfig {
            eikonal_stride: 1,
            ..TrainConfig::default()
        }
    );
    for cfg in [paper, TrainConfig::default()] {
        let text = serde_json::to_string(&cfg).unwrap();
        let field = format!("\"eikonal_stride\":{}", cfg.eikonal_stride);
        assert!(text.contains(&field), "{text}");
        let back: TrainConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, cfg);
    }
    let without: TrainConfig = serde_json::from_str("{\"iterations\":10}").unwrap();
    assert_eq!(without.eikonal_stride, 2);
}
