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

/// A set of four clusters 8 m apart (one bin each at the default 1 m /
/// 30 deg bins) with the given total weights, `per` particles each, the
/// weights uneven inside each cluster.
fn clustered_set(masses: &[f64], per: usize) -> (mcl::ParticleSet, Vec<f64>) {
    let mut ps = mcl::ParticleSet::default();
    let mut w = Vec::new();
    for (c, &m) in masses.iter().enumerate() {
        let uneven: Vec<f64> = (0..per).map(|k| 1.0 + (k % 5) as f64).collect();
        let total: f64 = uneven.iter().sum();
        for (k, u) in uneven.iter().enumerate() {
            let f = k as f64 / per as f64;
            ps.push(
                mcl::Pose2::new(8.0 * c as f64 + 0.3 + 0.4 * f, 1.2 + 0.5 * f, 0.1 + 0.2 * f),
                0.0,
            );
            w.push(m * u / total);
        }
    }
    (ps, w)
}

/// The floored draw keeps every bin within e^-log_ratio of the heaviest
/// populated, leaves the others to the proportional draw, and carries each
/// bin's weight over unchanged (importance weights).
#[test]
fn mode_floor_keeps_live_bins_populated_with_their_weight() {
    use mcl::{ModeFloor, floored_resample};
    let masses = [0.97, 0.03 - 1e-4 - 1e-9, 1e-4, 1e-9];
    let (ps, w) = clustered_set(&masses, 500);
    let floor = ModeFloor::default();
    let n = 2_000;
    let mut rng = rng_from_seed(3);
    let lw: Vec<f64> = w.iter().map(|v| v.ln()).collect();
    let d = floored_resample(&ps, &lw, None, n, &floor, &SystematicResampler, &mut rng);
    assert_eq!(d.indices.len(), n);
    assert_eq!(d.logw.len(), n);
    // Bins 0..=2 are within e^-10 (4.5e-5) of the heaviest; bin 3 is not.
    assert_eq!(d.live_bins, 3);
    assert!(d.modes_apart, "the live bins are 8 m apart");
    let total: f64 = d.logw.iter().map(|l| l.exp()).sum();
    for (c, &m) in masses.iter().enumerate() {
        let of_c: Vec<usize> = (0..n).filter(|&k| d.indices[k] / 500 == c).collect();
        let mass: f64 = of_c.iter().map(|&k| d.logw[k].exp()).sum::<f64>() / total;
        if c < 3 {
            // Floor: min(400, 2000 / 2 / 3) = 333 extra particles.
            assert!(of_c.len() >= 333, "bin {c}: {} particles", of_c.len());
            assert!(
                (mass - m).abs() < 0.02 * m + 1e-12,
                "bin {c}: weight {mass} after, {m} before"
            );
        } else {
            assert!(
                of_c.is_empty(),
                "bin {c} below the cut got {} particles",
                of_c.len()
            );
        }
    }
    // Plain systematic resampling gives the 1e-4 bin one particle at most.
    let plain = SystematicResampler.resample(&w, n, &mut rng_from_seed(3));
    assert!(plain.iter().filter(|&&i| i / 500 == 2).count() <= 1);
    // One cluster: nothing apart, and the draw is deterministic.
    let (one, w1) = clustered_set(&[1.0], 500);
    let l1: Vec<f64> = w1.iter().map(|v| v.ln()).collect();
    let draw = || {
        floored_resample(
            &one,
            &l1,
            None,
            500,
            &floor,
            &SystematicResampler,
            &mut rng_from_seed(9),
        )
    };
    let (a, b) = (draw(), draw());
    assert_eq!(a, b);
    assert_eq!(a.live_bins, 1);
    assert!(!a.modes_apart);
}

#[test]
fn bad_mode_floor_is_rejected() {
    let base = mcl::ModeFloor::default();
    let bad = [
        mcl::ModeFloor { cell: 0.0, ..base },
        mcl::ModeFloor {
            yaw_bin: f64::NAN,
            ..base
        },
        mcl::ModeFloor {
            log_ratio: -1.0,
            ..base
        },
        mcl::ModeFloor {
            cell: f64::INFINITY,
            ..base
        },
        mcl::ModeFloor {
            fit_margin: Some(-0.1),
            ..base
        },
        mcl::ModeFloor {
            fit_margin: Some(f64::INFINITY),
            ..base
        },
        mcl::ModeFloor {
            fit_log_ratio: f64::NAN,
            ..base
        },
        mcl::ModeFloor {
            roughen: [0.01, f64::NAN],
            ..base
        },
        mcl::ModeFloor {
            roughen: [-0.01, 0.0],
            ..base
        },
    ];
    for floor in bad {
        let cfg = mcl::FilterConfig {
            global_search: mcl::GlobalSearch {
                mode_floor: Some(floor),
                ..Default::default()
            },
            ..Default::default()
        };
        assert!(cfg.validate().is_err(), "{floor:?} accepted");
    }
    let ok = mcl::FilterConfig {
        global_search: mcl::GlobalSearch {
            mode_floor: Some(mcl::ModeFloor {
                fit_margin: None,
                roughen: [0.0, 0.0],
                ..base
            }),
            ..Default::default()
        },
        ..Default::default()
    };
    assert!(ok.validate().is_ok());
}

/// A bin far behind in weight (25 nats, past the weight test's 10) stays
/// live while its best particle fits the latest scan within `fit_margin`
/// of the best one, and keeps its (tiny) weight; without the fit test, with
/// a fit outside the margin, or past the fit test's weight cap (2,000 nats
/// here, beyond what linear weights can hold), a bin gets nothing.
#[test]
fn mode_floor_keeps_a_bin_that_fits_as_well_while_within_the_cap() {
    use mcl::{ModeFloor, floored_resample};
    let (ps, w) = clustered_set(&[0.5, 0.5, 0.5, 0.5], 200);
    let mut lw: Vec<f64> = w.iter().map(|v| v.ln()).collect();
    for l in &mut lw[200..400] {
        *l -= 25.0;
    }
    for l in &mut lw[400..600] {
        *l -= 3_000.0;
    }
    for l in &mut lw[600..800] {
        *l -= 2_000.0;
    }
    // Bin 0 fits best (-0.5), bin 1 within 0.3 of it, bin 2 1.0 behind,
    // bin 3 as well as bin 0 but 2,000 nats behind.
    let fit: Vec<f64> = (0..800)
        .map(|i| match i / 200 {
            0 => -0.5 - 0.001 * (i % 7) as f64,
            1 => -0.8 - 0.001 * (i % 3) as f64,
            2 => -1.5,
            _ => -0.5,
        })
        .collect();
    let floor = ModeFloor {
        fit_margin: Some(0.4),
        ..ModeFloor::default()
    };
    let n = 1_000;
    let draw = |floor: &ModeFloor, fit: Option<&[f64]>| {
        floored_resample(
            &ps,
            &lw,
            fit,
            n,
            floor,
            &SystematicResampler,
            &mut rng_from_seed(5),
        )
    };
    let d = draw(&floor, Some(&fit));
    assert_eq!(d.indices.len(), n);
    assert_eq!(d.live_bins, 2);
    assert!(d.modes_apart, "bin 1 lies 8 m from the heaviest");
    let of = |c: usize| (0..n).filter(|&k| d.indices[k] / 200 == c).count();
    assert!(of(0) >= 250 && of(1) == 250 && of(2) == 0 && of(3) == 0);
    // The light bin's copies carry its weight: log-sum of its copies'
    // weights minus the heavy bin's is about -25.
    let lse = |c: usize| {
        let v: Vec<f64> = (0..n)
            .filter(|&k| d.indices[k] / 200 == c)
            .map(|k| d.logw[k])
            .collect();
        mcl::log_sum_exp(&v).unwrap()
    };
    let gap = lse(1) - lse(0);
    assert!((gap + 25.0).abs() < 0.01, "gap {gap}");
    // A looser cap takes in bin 3.
    let loose = ModeFloor {
        fit_log_ratio: 2_500.0,
        ..floor
    };
    let d3 = draw(&loose, Some(&fit));
    assert_eq!(d3.live_bins, 3);
    assert_eq!(
        (0..n).filter(|&k| d3.indices[k] / 200 == 3).count(),
        n / 2 / 3
    );
    // Weights only: the light bins are dead.
    let plain = draw(&floor, None);
    assert_eq!(plain.live_bins, 1);
    assert!(!plain.modes_apart);
    let off = ModeFloor {
        fit_margin: None,
        ..floor
    };
    assert_eq!(draw(&off, Some(&fit)).live_bins, 1);
    // A tighter margin drops bin 1 too.
    let tight = ModeFloor {
        fit_margin: Some(0.2),
        ..floor
    };
    assert_eq!(draw(&tight, Some(&fit)).live_bins, 1);
}

/// The bins the fit test would drop are those within its weight cap that
/// fit worse than the margin and are not live by weight: one entry each,
/// its best-fitting particle (the first of equal ones). The floored draw
/// gives them nothing, and each bin it keeps live is absent.
#[test]
fn the_fit_test_failures_are_the_capped_bins_it_drops() {
    use mcl::{ModeFloor, fit_test_failures, floored_resample};
    let (ps, w) = clustered_set(&[0.5, 0.5, 0.5, 0.5], 200);
    let mut lw: Vec<f64> = w.iter().map(|v| v.ln()).collect();
    // Bin 0 heaviest; bin 1 25 nats behind, bin 2 5 behind (live by
    // weight), bin 3 40 behind (past the cap of 30).
    for (c, behind) in [(1, 25.0), (2, 5.0), (3, 40.0)] {
        for l in &mut lw[200 * c..200 * (c + 1)] {
            *l -= behind;
        }
    }
    // Bin 1's best fit is its particle 237 (and 251, equal: the first
    // counts); bins 1 to 3 fit 1 nat per beam worse than bin 0.
    let mut fit: Vec<f64> = (0..800)
        .map(|i| {
            if i < 200 {
                -0.5
            } else {
                -1.6 - 0.001 * (i % 9) as f64
            }
        })
        .collect();
    fit[237] = -1.5;
    fit[251] = -1.5;
    let floor = ModeFloor::default();
    let (failing, cut) = fit_test_failures(&ps, &lw, &fit, &floor);
    assert_eq!(failing, vec![237]);
    assert!((cut - (-0.5 - floor.fit_margin.unwrap())).abs() < 1e-12);
    let d = floored_resample(
        &ps,
        &lw,
        Some(&fit),
        1_000,
        &floor,
        &SystematicResampler,
        &mut rng_from_seed(2),
    );
    assert_eq!(d.live_bins, 2, "bins 0 and 2");
    assert!(d.indices.iter().all(|&i| !(200..400).contains(&i)));
    // Within the margin, bin 1 is live by fit and no longer failing.
    fit[237] = -0.8;
    assert!(fit_test_failures(&ps, &lw, &fit, &floor).0.is_empty());
    // Without a fit margin there is no fit test to fail.
    fit[237] = -1.5;
    let off = ModeFloor {
        fit_margin: None,
        ..floor
    };
    let (none, cut) = fit_test_failures(&ps, &lw, &fit, &off);
    assert!(none.is_empty() && cut == f64::NEG_INFINITY);
}

/// The sized draw lets its size follow the number of live bins: with room
/// for full floors, each live bin gets all `min_particles` of its floor.
#[test]
fn a_sized_floored_draw_gives_every_live_bin_its_full_floor() {
    use mcl::{ModeFloor, floored_resample_sized};
    let masses = [0.97, 0.03 - 1e-4 - 1e-9, 1e-4, 1e-9];
    let (ps, w) = clustered_set(&masses, 500);
    let floor = ModeFloor::default();
    let lw: Vec<f64> = w.iter().map(|v| v.ln()).collect();
    let seen = std::cell::Cell::new(usize::MAX);
    let size = |live: usize| {
        seen.set(live);
        300 + 2 * floor.min_particles * live
    };
    let mut rng = rng_from_seed(3);
    let d = floored_resample_sized(&ps, &lw, None, size, &floor, &SystematicResampler, &mut rng);
    assert_eq!(seen.get(), 3, "the size is asked for the live-bin count");
    assert_eq!(d.indices.len(), 300 + 2 * 400 * 3);
    for c in 0..3 {
        let n = d.indices.iter().filter(|&&i| i / 500 == c).count();
        assert!(n >= 400, "live bin {c}: {n} particles");
    }
}
