//! Systematic resampling is unbiased and has the floor/ceil property.

use mcl::rng::rng_from_seed;
use mcl::{Resampler, SystematicResampler, kld_sample_count};

/// Largest per-index |z| of the mean copy count over `trials` resamplings,
/// asserting the floor/ceil property on the way when `low_variance`.
fn max_z(r: &dyn Resampler, w: &[f64], trials: usize, low_variance: bool) -> f64 {
    let n = w.len();
    let mut rng = rng_from_seed(7);
    let mut counts = vec![0u64; n];
    for _ in 0..trials {
        let idx = r.resample(w, n, &mut rng);
        assert_eq!(idx.len(), n);
        let mut copies = vec![0usize; n];
        for &i in &idx {
            copies[i] += 1;
        }
        for i in 0..n {
            let e = n as f64 * w[i];
            if low_variance {
                assert!(
                    copies[i] as f64 >= e.floor() - 1e-9 && copies[i] as f64 <= e.ceil() + 1e-9,
                    "particle {i}: {} copies for N w = {e}",
                    copies[i]
                );
            }
            counts[i] += copies[i] as u64;
        }
    }
    // Var(copies) = f (1 - f) with f = frac(N w) for systematic resampling.
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let e = n as f64 * w[i];
        let f = (e - e.floor()).max(1e-3);
        let mean = counts[i] as f64 / trials as f64;
        let z = (mean - e) / (f * (1.0 - f) / trials as f64).sqrt();
        worst = worst.max(z.abs());
    }
    worst
}

fn uneven_weights(n: usize) -> Vec<f64> {
    let raw: Vec<f64> = (0..n)
        .map(|i| ((i * 37 % 11) as f64).powf(1.5) + if i == 7 { 30.0 } else { 0.0 })
        .collect();
    let total: f64 = raw.iter().sum();
    raw.iter().map(|v| v / total).collect()
}

#[test]
fn systematic_resampling_is_unbiased() {
    let w = uneven_weights(50);
    let z = max_z(&SystematicResampler, &w, 20_000, true);
    assert!(
        z < 4.5,
        "expected copies differ from N w_i: max |z| = {z:.2}"
    );
}

/// Systematic resampling with the offset fixed at zero: biased.
struct FixedOffset;
impl Resampler for FixedOffset {
    fn resample(&self, w: &[f64], n: usize, _rng: &mut mcl::McRng) -> Vec<usize> {
        let mut out = Vec::new();
        let (mut i, mut cum) = (0, w[0]);
        for k in 0..n {
            let p = k as f64 / n as f64;
            while p >= cum && i + 1 < w.len() {
                i += 1;
                cum += w[i];
            }
            out.push(i);
        }
        out
    }
}

#[test]
fn the_unbiasedness_check_catches_a_biased_resampler() {
    let w = uneven_weights(50);
    let z = max_z(&FixedOffset, &w, 20_000, false);
    assert!(
        z > 4.5,
        "the z-test should flag a fixed offset, max |z| = {z:.2}"
    );
}

#[test]
fn kld_bound_matches_wilson_hilferty_chi_square() {
    // n = chi2_{k-1, 1-delta} / (2 epsilon); check against a brute-force
    // chi-square quantile by numerically integrating the density.
    for &k in &[2usize, 5, 20, 100] {
        let dof = (k - 1) as f64;
        let z = 2.326; // 99 %
        let target = 0.99;
        // CDF of chi-square via the regularized incomplete gamma series.
        let cdf = |x: f64| {
            let a = dof / 2.0;
            let xx = x / 2.0;
            let mut sum = 1.0 / a;
            let mut term = 1.0 / a;
            for j in 1..2000 {
                term *= xx / (a + j as f64);
                sum += term;
            }
            let lg = ln_gamma(a);
            (a * xx.ln() - xx - lg).exp() * sum
        };
        let (mut lo, mut hi) = (0.0, 1000.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if cdf(mid) < target {
                lo = mid
            } else {
                hi = mid
            }
        }
        let exact = lo / (2.0 * 0.05);
        let approx = kld_sample_count(k, 0.05, z);
        let rel = (approx - exact).abs() / exact;
        assert!(
            rel < 0.03,
            "k = {k}: KLD bound {approx} vs exact chi-square {exact}"
        );
    }
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos approximation (g = 7, n = 9).
    let c = [
        0.999_999_999_999_809_9,
        676.5203681218851,
        -1259.1392167224028,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507343278686905,
        -0.13857109526572012,
        9.984_369_578_019_572e-6,
        1.5056327351493116e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = c[0];
    let t = x + 7.5;
    for (i, &ci) in c.iter().enumerate().skip(1) {
        a += ci / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}
