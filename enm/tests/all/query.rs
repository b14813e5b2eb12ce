//! The batched SIMD/parallel query kernel against the scalar reference, and
//! its independence of thread count and code path.

use crate::common;

use enm::lane::SimdLevel;
use enm::{Enm, ModelConfig, UNKNOWN_DISTANCE};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn model(seed: u64) -> Enm {
    // 30 % of the corners untouched: unknown cells exist inside the grid.
    let net = common::random_network(seed, 40, 30, 0.6);
    Enm::from_network(ModelConfig::default(), net, String::new(), String::new())
}

fn queries(enm: &Enm, n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let b = enm.bounds();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut u = move || (rng.next_u32() >> 8) as f32 / 16_777_216.0;
    let mut xs = Vec::new();
    let mut ys = Vec::new();
    let mut a = Vec::new();
    for _ in 0..n {
        // Extends 0.3 m past the grid on every side.
        xs.push(b[0] - 0.3 + u() * (b[2] - b[0] + 0.6));
        ys.push(b[1] - 0.3 + u() * (b[3] - b[1] + 0.6));
        a.push(-12.0 + u() * 24.0);
    }
    (xs, ys, a)
}

fn run(enm: &Enm, xs: &[f32], ys: &[f32], a: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut s = vec![0.0; xs.len()];
    let mut p = vec![0.0; xs.len()];
    enm.query_batch(xs, ys, a, &mut s, &mut p);
    (s, p)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn batch_matches_scalar_reference() {
    for seed in 0..3 {
        let enm = model(seed);
        let (xs, ys, a) = queries(&enm, 20_000, seed + 10);
        let (known, unknown, max_err) = max_error_vs_reference(&enm, &xs, &ys, &a);
        eprintln!("seed {seed}: {known} known, {unknown} unknown, max error {max_err:e}");
        assert!(known > 5000 && unknown > 1000);
    }
}

#[test]
fn sdf_batch_and_single_queries_agree_with_query_batch() {
    let enm = model(4);
    let (xs, ys, a) = queries(&enm, 5000, 4);
    let (s, p) = run(&enm, &xs, &ys, &a);
    let mut s2 = vec![0.0; xs.len()];
    enm.sdf_batch(&xs, &ys, &mut s2);
    assert_eq!(bits(&s), bits(&s2));
    for i in (0..xs.len()).step_by(97) {
        assert_eq!(enm.sdf(xs[i], ys[i]).to_bits(), s[i].to_bits());
        assert_eq!(enm.psdf(xs[i], ys[i], a[i]).to_bits(), p[i].to_bits());
    }
}

#[test]
fn results_do_not_depend_on_thread_count_or_simd_path() {
    let enm = model(5);
    let (xs, ys, a) = queries(&enm, 50_000, 5);
    let with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run(&enm, &xs, &ys, &a))
    };
    let (s1, p1) = with(1);
    let (s2, p2) = with(2);
    assert_eq!(bits(&s1), bits(&s2));
    assert_eq!(bits(&p1), bits(&p2));
    // The same queries in another order (other SIMD groups) give the same
    // bits, and so does the portable (non-SIMD) build of the kernel.
    let rev = |v: &[f32]| v.iter().rev().copied().collect::<Vec<_>>();
    let (sr, pr) = run(&enm, &rev(&xs), &rev(&ys), &rev(&a));
    assert_eq!(bits(&rev(&sr)), bits(&s1));
    assert_eq!(bits(&rev(&pr)), bits(&p1));
    eprintln!("SIMD level: {:?}", enm::lane::simd_level());
    let lower = common::at_lower_simd_levels(|| with(2));
    assert!(!lower.is_empty() || enm::lane::simd_level() == SimdLevel::Portable);
    for (level, (sp, pp)) in lower {
        assert_eq!(bits(&sp), bits(&s1), "{level:?}");
        assert_eq!(bits(&pp), bits(&p1), "{level:?}");
    }
}

#[test]
fn unknown_space_is_five_metres() {
    let mut net = common::random_network(6, 20, 20, 0.0);
    // Clear a 5 x 5 block of corners: the 4 x 4 cells inside it are unknown,
    // cells touching a non-zero corner stay known.
    for iy in 5..10 {
        for ix in 5..10 {
            let c = iy * 20 + ix;
            net.features[c * 4..c * 4 + 4].fill(0.0);
        }
    }
    let g = net.geom;
    let enm = Enm::from_network(ModelConfig::default(), net, String::new(), String::new());
    let at = |ix: f32, iy: f32| (g.origin[0] + ix * g.res, g.origin[1] + iy * g.res);
    let (x, y) = at(7.5, 7.5);
    assert_eq!(enm.sdf(x, y), UNKNOWN_DISTANCE);
    assert_eq!(enm.psdf(x, y, 0.3), UNKNOWN_DISTANCE);
    let (x, y) = at(4.5, 7.5); // cell (4, 7): corners 4 and 5, corner 4 non-zero
    assert_ne!(enm.sdf(x, y), UNKNOWN_DISTANCE);
    let (x, y) = at(-1.0, 3.0);
    assert_eq!(enm.sdf(x, y), UNKNOWN_DISTANCE);
    assert_eq!(enm.psdf(f32::NAN, 0.0, 0.0), UNKNOWN_DISTANCE);
    // 16 known cells of 19 x 19 are missing.
    let f = enm.known_fraction();
    assert!((f - (361.0 - 16.0) / 361.0).abs() < 1e-9, "{f}");
}

fn max_error_vs_reference(enm: &Enm, xs: &[f32], ys: &[f32], a: &[f32]) -> (usize, usize, f32) {
    let (s, p) = run(enm, xs, ys, a);
    let (mut known, mut unknown, mut max_err) = (0, 0, 0.0f32);
    for i in 0..xs.len() {
        let (rs, rp) = enm.query_reference(xs[i], ys[i], a[i]);
        if rs == UNKNOWN_DISTANCE && rp == UNKNOWN_DISTANCE {
            unknown += 1;
            assert_eq!((s[i], p[i]), (rs, rp), "query {i} should be unknown");
            continue;
        }
        known += 1;
        let tol = 1e-5 * rs.abs().max(rp.abs()).max(1.0);
        let e = (s[i] - rs).abs().max((p[i] - rp).abs());
        max_err = max_err.max(e);
        assert!(
            e <= tol,
            "query {i} ({}, {}, {}): batch ({}, {}) vs reference ({rs}, {rp})",
            xs[i],
            ys[i],
            a[i],
            s[i],
            p[i]
        );
    }
    (known, unknown, max_err)
}

#[test]
fn generic_kernel_for_other_sizes_matches_reference() {
    // Not the paper shape: the generic lane kernel is used.
    use enm::net::{GridGeom, NetShape, Network};
    let shape = NetShape {
        feature_dim: 3,
        sdf_width: 5,
        sdf_layers: 2,
        psdf_width: 16,
        psdf_layers: 2,
        pe_bands: 3,
    };
    let mut net = Network::<f32>::zeros(shape, GridGeom::new([0.0, 0.0], 0.1, 30, 20), 1e-5);
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let mut u = move || (rng.next_u32() >> 8) as f32 / 16_777_216.0;
    for (k, c) in net.features.chunks_mut(3).enumerate() {
        if k % 3 != 0 {
            c.iter_mut().for_each(|v| *v = 2.0 * u() - 1.0);
        }
    }
    for l in net.layers_mut() {
        let b = 1.5 / (l.n_in as f32).sqrt();
        l.w.iter_mut()
            .chain(l.b.iter_mut())
            .for_each(|w| *w = (2.0 * u() - 1.0) * b);
    }
    let cfg = ModelConfig {
        feature_dim: 3,
        sdf_width: 5,
        sdf_layers: 2,
        psdf_width: 16,
        psdf_layers: 2,
        pe_bands: 3,
        ..ModelConfig::default()
    };
    let enm = Enm::from_network(cfg, net, String::new(), String::new());
    assert!(enm.paper_kernel_stats().is_none());
    let (xs, ys, a) = queries(&enm, 10_000, 21);
    let (known, _, err) = max_error_vs_reference(&enm, &xs, &ys, &a);
    eprintln!("generic kernel: {known} known, max error {err:e}");
    assert!(known > 3000);
    // Its portable build gives the same bits.
    let (s1, p1) = run(&enm, &xs, &ys, &a);
    for (level, (sp, pp)) in common::at_lower_simd_levels(|| run(&enm, &xs, &ys, &a)) {
        assert_eq!(bits(&sp), bits(&s1), "{level:?}");
        assert_eq!(bits(&pp), bits(&p1), "{level:?}");
    }
    // The truncated query on this path: same values, skipped ones marked.
    let [c, k, _] = check_truncated(&enm, &xs, &ys, &a, median_abs_sdf(&s1));
    eprintln!("generic truncated: {c} computed, {k} skipped");
    assert!(c > 300 && k > 300);
}

#[test]
fn direction_table_is_accurate_for_large_angles() {
    let enm = model(7);
    let (n, err) = enm
        .paper_kernel_stats()
        .expect("paper shape uses the paper-size kernel");
    eprintln!("direction table: {n} intervals, measured relative error {err:e}");
    assert!(err <= enm::paper_kernel::DIR_TABLE_TOL, "{err:e}");
    // Angles far outside [-pi, pi), and exactly at the interval ends.
    let (xs, ys, mut a) = queries(&enm, 20_000, 8);
    for (i, v) in a.iter_mut().enumerate() {
        *v = match i % 4 {
            0 => *v * 80.0, // up to +-960 rad
            1 => std::f32::consts::PI * (i % 7) as f32 - 10.0 * std::f32::consts::PI,
            2 => -std::f32::consts::PI,
            _ => *v,
        };
    }
    let (known, _, err) = max_error_vs_reference(&enm, &xs, &ys, &a);
    eprintln!("large angles: {known} known, max error {err:e}");
    assert!(known > 5000);
}

fn run_truncated(enm: &Enm, xs: &[f32], ys: &[f32], a: &[f32], tau: f32) -> (Vec<f32>, Vec<f32>) {
    let mut s = vec![0.0; xs.len()];
    let mut p = vec![0.0; xs.len()];
    enm.query_batch_truncated(xs, ys, a, tau, &mut s, &mut p);
    (s, p)
}

/// Checks a truncated result against the full batch and the scalar
/// reference; returns (computed, skipped, unknown) counts.
fn check_truncated(enm: &Enm, xs: &[f32], ys: &[f32], a: &[f32], tau: f32) -> [usize; 3] {
    let (s, p) = run(enm, xs, ys, a);
    let (ts, tp) = run_truncated(enm, xs, ys, a, tau);
    let mut counts = [0usize; 3];
    for i in 0..xs.len() {
        let (rs, rp) = enm.query_reference(xs[i], ys[i], a[i]);
        assert_eq!(ts[i].to_bits(), s[i].to_bits(), "sdf of query {i}");
        if rs == UNKNOWN_DISTANCE && rp == UNKNOWN_DISTANCE {
            assert_eq!((ts[i], tp[i]), (rs, rp), "query {i} should be unknown");
            counts[2] += 1;
        } else if ts[i].abs() < tau {
            assert_eq!(tp[i].to_bits(), p[i].to_bits(), "psdf of query {i}");
            let tol = 1e-5 * rs.abs().max(rp.abs()).max(1.0);
            assert!((tp[i] - rp).abs() <= tol, "query {i}: {} vs {rp}", tp[i]);
            counts[0] += 1;
        } else {
            assert!(
                tp[i].is_nan(),
                "query {i} with |sdf| {} >= tau has psdf {}",
                ts[i],
                tp[i]
            );
            counts[1] += 1;
        }
    }
    counts
}

/// Median |sdf| over the known points (a tau that splits them).
fn median_abs_sdf(s: &[f32]) -> f32 {
    let mut mags: Vec<f32> = s
        .iter()
        .map(|v| v.abs())
        .filter(|v| *v != UNKNOWN_DISTANCE)
        .collect();
    mags.sort_by(f32::total_cmp);
    mags[mags.len() / 2]
}

#[test]
fn truncated_query_matches_full_query_where_computed() {
    for seed in 0..2 {
        let enm = model(seed);
        let (xs, ys, a) = queries(&enm, 20_000, seed + 30);
        // A tau near the median |sdf| of the known points splits them.
        let tau = median_abs_sdf(&run(&enm, &xs, &ys, &a).0);
        let [computed, skipped, unknown] = check_truncated(&enm, &xs, &ys, &a, tau);
        eprintln!("tau {tau}: {computed} computed, {skipped} skipped, {unknown} unknown");
        assert!(computed > 3000 && skipped > 3000 && unknown > 1000);
        // tau = inf computes every PSDF; tau = 0 none.
        let [c, k, _] = check_truncated(&enm, &xs, &ys, &a, f32::INFINITY);
        assert!(c > 6000 && k == 0);
        let [c, k, _] = check_truncated(&enm, &xs, &ys, &a, 0.0);
        assert!(c == 0 && k > 6000);
    }
}

#[test]
fn truncated_query_does_not_depend_on_thread_count_or_simd_path() {
    let enm = model(11);
    let (xs, ys, a) = queries(&enm, 50_000, 12);
    let tau = 0.1;
    let with = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| run_truncated(&enm, &xs, &ys, &a, tau))
    };
    let (s1, p1) = with(1);
    let (s2, p2) = with(2);
    assert_eq!(bits(&s1), bits(&s2));
    assert_eq!(bits(&p1), bits(&p2));
    let rev = |v: &[f32]| v.iter().rev().copied().collect::<Vec<_>>();
    let (sr, pr) = run_truncated(&enm, &rev(&xs), &rev(&ys), &rev(&a), tau);
    assert_eq!(bits(&rev(&sr)), bits(&s1));
    assert_eq!(bits(&rev(&pr)), bits(&p1));
    for (level, (sp, pp)) in common::at_lower_simd_levels(|| with(2)) {
        assert_eq!(bits(&sp), bits(&s1), "{level:?}");
        assert_eq!(bits(&pp), bits(&p1), "{level:?}");
    }
    // Non-trivial split.
    let nan = p1.iter().filter(|v| v.is_nan()).count();
    let computed = p1
        .iter()
        .filter(|v| !v.is_nan() && **v != UNKNOWN_DISTANCE)
        .count();
    assert!(
        nan > 5000 && computed > 5000,
        "{nan} skipped, {computed} computed"
    );
}
