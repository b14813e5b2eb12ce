//! Resampling policies and KLD-sampling's sample-size bound.

use crate::particles::ParticleSet;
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

/// Mode-preserving resampling during global search.
///
/// Plain resampling gives a mode particles in proportion to its weight, so
/// a mode that is briefly behind (its particles happened to land worse
/// than a look-alike's) loses all of them within a few updates, and no
/// later scan can bring it back. With a floor, the particles are binned
/// (`cell` x `cell` metres x `yaw_bin` radians); every bin whose weight is
/// at least `exp(-log_ratio)` times the heaviest bin's is *live* and gets
/// `min_particles` extra particles, drawn from its own weights, on top of
/// the proportional draw over all particles. Each copy's weight is divided
/// by the expected number of copies of its source (importance weights), so
/// the weights still represent the same belief: only its particles are
/// spread differently. While a live bin lies apart from the heaviest one
/// (neither the same bin nor a neighbour in x, y or yaw), the search does
/// not shrink to tracking. At most half of the particles
/// go to floors (fewer per bin when many bins are live).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ModeFloor {
    /// Bin size in x and y, metres.
    pub cell: f64,
    /// Bin size in yaw, radians.
    pub yaw_bin: f64,
    /// A bin is live while `ln(heaviest bin's weight / its weight)` is at
    /// most this.
    pub log_ratio: f64,
    /// Extra particles per live bin.
    pub min_particles: usize,
}

impl Default for ModeFloor {
    /// 1 m x 1 m x 30 deg bins, live within e^-10 of the heaviest, 400
    /// particles each.
    fn default() -> Self {
        Self {
            cell: 1.0,
            yaw_bin: 30f64.to_radians(),
            log_ratio: 10.0,
            min_particles: 400,
        }
    }
}

/// The outcome of [`floored_resample`].
#[derive(Clone, Debug, PartialEq)]
pub struct FlooredDraw {
    /// Indices of the drawn particles (the proportional draw first, then
    /// each live bin's floor in bin order).
    pub indices: Vec<usize>,
    /// Log-weight of each copy (unnormalized): minus the log of the
    /// expected number of copies per unit weight of its source particle.
    pub logw: Vec<f64>,
    /// Bins within `exp(-log_ratio)` of the heaviest one.
    pub live_bins: usize,
    /// A live bin is neither the heaviest bin nor one of its neighbours.
    pub modes_apart: bool,
}

/// Draws `n` particles with a [`ModeFloor`]: `n - k * live` from all the
/// `weights` (normalized linear weights of `particles`) and `k` more from
/// each live bin's own weights, `k = min(min_particles, n / 2 / live)`.
/// Source particle i has `(n - k live) w_i + k w_i / W_b` expected copies
/// (W_b the weight of its bin when it is live, else 0), and each copy gets
/// the weight `1 / ((n - k live) + k / W_b)`, so the expected weight
/// carried by each source particle stays proportional to `w_i`.
/// Deterministic: bins are visited in the order of their keys.
pub fn floored_resample(
    particles: &ParticleSet,
    weights: &[f64],
    n: usize,
    floor: &ModeFloor,
    resampler: &dyn Resampler,
    rng: &mut McRng,
) -> FlooredDraw {
    use std::f64::consts::{PI, TAU};
    let m = particles.len().min(weights.len());
    let key = |i: usize| -> (i64, i64, i64) {
        let yaw = crate::pose::wrap_angle(particles.yaw[i]) + PI;
        (
            libm::floor(particles.x[i] / floor.cell) as i64,
            libm::floor(particles.y[i] / floor.cell) as i64,
            libm::floor(yaw / floor.yaw_bin) as i64,
        )
    };
    let keys: Vec<(i64, i64, i64)> = (0..m).map(key).collect();
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by_key(|&i| (keys[i], i));
    // Bins as ranges of `order`, with their weights.
    let mut bins: Vec<(usize, usize, f64)> = Vec::new();
    let mut start = 0;
    for k in 1..=m {
        if k == m || keys[order[k]] != keys[order[start]] {
            let mass: f64 = order[start..k].iter().map(|&i| weights[i]).sum();
            bins.push((start, k, mass));
            start = k;
        }
    }
    let (best, heaviest) = bins
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |acc, (b, bin)| {
            if bin.2 > acc.1 { (b, bin.2) } else { acc }
        });
    let cut = heaviest * libm::exp(-floor.log_ratio);
    let live: Vec<usize> = (0..bins.len())
        .filter(|&b| bins[b].2 > 0.0 && bins[b].2 >= cut)
        .collect();
    let per_bin = if live.is_empty() {
        0
    } else {
        floor.min_particles.min(n / 2 / live.len())
    };
    let modes_apart = per_bin > 0 && {
        let bk = keys[order[bins[best].0]];
        let yaw_bins = libm::ceil(TAU / floor.yaw_bin) as i64;
        live.iter().any(|&b| {
            let k = keys[order[bins[b].0]];
            let dyaw = (k.2 - bk.2).rem_euclid(yaw_bins);
            (k.0 - bk.0).abs() > 1 || (k.1 - bk.1).abs() > 1 || dyaw.min(yaw_bins - dyaw) > 1
        })
    };
    let rest = n - per_bin * live.len();
    // Expected copies per unit weight.
    let mut per_weight = vec![rest as f64; m];
    let mut indices = resampler.resample(&weights[..m], rest, rng);
    if per_bin > 0 {
        for &b in &live {
            let (s0, s1, mass) = bins[b];
            let members = &order[s0..s1];
            let w: Vec<f64> = members.iter().map(|&i| weights[i]).collect();
            for &i in members {
                per_weight[i] += per_bin as f64 / mass;
            }
            let drawn = resampler.resample(&w, per_bin, rng);
            indices.extend(drawn.into_iter().map(|j| members[j]));
        }
    }
    let logw = indices.iter().map(|&i| -libm::log(per_weight[i])).collect();
    FlooredDraw {
        indices,
        logw,
        live_bins: live.len(),
        modes_apart,
    }
}
