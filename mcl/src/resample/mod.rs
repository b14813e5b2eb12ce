//! Resampling policies and KLD-sampling's sample-size bound; the
//! mode-preserving floored resampling of global search is in [`ModeFloor`]
//! (module `mode_floor`).

use crate::rng::{McRng, uniform};

/// Draws `n_out` particle indices with probability proportional to the
/// weights.
pub trait Resampler: Send + Sync {
    /// `weights` are normalized linear weights (sum 1); returns `n_out`
    /// indices into them, in increasing order of the cumulative weight.
    fn resample(&self, weights: &[f64], n_out: usize, rng: &mut McRng) -> Vec<usize>;
}

/// Systematic (low-variance) resampling, Probabilistic Robotics table 4.4:
/// one uniform offset `r` in [0, 1/n), pointers `r + k/n`. Particle i gets
/// `floor(n w_i)` or `ceil(n w_i)` copies, `n w_i` on average.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SystematicResampler;

impl Resampler for SystematicResampler {
    fn resample(&self, weights: &[f64], n_out: usize, rng: &mut McRng) -> Vec<usize> {
        let mut idx = Vec::with_capacity(n_out);
        if weights.is_empty() || n_out == 0 {
            return idx;
        }
        let total: f64 = weights.iter().sum();
        if !(total.is_finite() && total > 0.0) {
            // Degenerate weights: fall back to an even spread.
            let m = weights.len();
            return (0..n_out).map(|k| k * m / n_out).collect();
        }
        let step = total / n_out as f64;
        let mut pointer = uniform(rng) * step;
        let mut i = 0usize;
        let mut cum = weights[0];
        let last = weights.len() - 1;
        for _ in 0..n_out {
            while pointer >= cum && i < last {
                i += 1;
                cum += weights[i];
            }
            idx.push(i);
            pointer += step;
        }
        idx
    }
}

/// KLD-sampling bound (Fox 2003): the number of samples needed so that, with
/// probability 1 - delta, the K-L divergence between the sample-based and the
/// true posterior is below `epsilon`, when the samples fall in `k` bins.
/// `z` is the upper 1 - delta quantile of the standard normal (2.326 for
/// delta = 0.01).
pub fn kld_sample_count(k: usize, epsilon: f64, z: f64) -> f64 {
    if k <= 1 {
        return 1.0;
    }
    let km1 = (k - 1) as f64;
    let a = 2.0 / (9.0 * km1);
    let b = 1.0 - a + libm::sqrt(a) * z;
    km1 / (2.0 * epsilon) * b * b * b
}

mod mode_floor;

pub(crate) use mode_floor::{BinnedSet, fit_test_failures_binned, floored_resample_binned};
pub use mode_floor::{
    DEFAULT_FIT_MARGIN, FlooredDraw, ModeFloor, fit_test_failures, floored_resample,
    floored_resample_sized,
};
