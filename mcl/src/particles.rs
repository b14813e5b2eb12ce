//! Particles in structure-of-arrays layout with f64 log-weights.

use rayon::prelude::*;

use crate::exp::exp_in_place;
use crate::{Pose2, wrap_angle};

/// Floor for normalized log-weights. A particle that some model rules out
/// (log-likelihood -inf or NaN) ends at this value instead of -inf, so every
/// later arithmetic step stays finite; exp(-1e6) is exactly 0 in f64.
pub const MIN_LOG_WEIGHT: f64 = -1.0e6;

/// The particle set: map-frame poses and normalized log-weights, one entry per
/// particle in each vector. After every filter step `logw` is normalized
/// (log-sum-exp = 0), finite and never NaN.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParticleSet {
    /// Map-frame x, metres.
    pub x: Vec<f64>,
    /// Map-frame y, metres.
    pub y: Vec<f64>,
    /// Map-frame yaw, radians in (-pi, pi].
    pub yaw: Vec<f64>,
    /// Natural-log weights, normalized.
    pub logw: Vec<f64>,
}

impl ParticleSet {
    /// An empty set with room for `n` particles.
    pub fn with_capacity(n: usize) -> Self {
        Self {
            x: Vec::with_capacity(n),
            y: Vec::with_capacity(n),
            yaw: Vec::with_capacity(n),
            logw: Vec::with_capacity(n),
        }
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when there are no particles.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Removes all particles.
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.yaw.clear();
        self.logw.clear();
    }

    /// Appends a particle with the given (unnormalized) log-weight.
    pub fn push(&mut self, pose: Pose2, logw: f64) {
        self.x.push(pose.x);
        self.y.push(pose.y);
        self.yaw.push(wrap_angle(pose.yaw));
        self.logw.push(logw);
    }

    /// Pose of particle `i` (map frame).
    pub fn pose(&self, i: usize) -> Pose2 {
        Pose2::new(self.x[i], self.y[i], self.yaw[i])
    }

    /// Sets every log-weight to -ln(N) (uniform weights).
    pub fn set_uniform(&mut self) {
        let n = self.len();
        if n == 0 {
            return;
        }
        let lw = -libm::log(n as f64);
        self.logw.iter_mut().for_each(|w| *w = lw);
    }

    /// Normalizes the log-weights with log-sum-exp so that the weights sum to
    /// one. NaN log-weights count as impossible; if no particle has a finite
    /// log-weight the weights become uniform. Returns the log of the sum of
    /// the weights before normalization (or `None` if they were reset).
    pub fn normalize(&mut self) -> Option<f64> {
        let lse = log_sum_exp(&self.logw);
        match lse {
            Some(l) => {
                for w in self.logw.iter_mut() {
                    let v = if w.is_nan() {
                        f64::NEG_INFINITY
                    } else {
                        *w - l
                    };
                    *w = if v >= MIN_LOG_WEIGHT {
                        v.min(0.0)
                    } else {
                        MIN_LOG_WEIGHT
                    };
                }
                Some(l)
            }
            None => {
                self.set_uniform();
                None
            }
        }
    }

    /// Normalized linear weights (exp of the log-weights). Assumes the set is
    /// normalized.
    pub fn weights(&self) -> Vec<f64> {
        exp_each(self.len(), |i| self.logw[i])
    }

    /// Effective sample size 1 / sum(w_i^2) of the normalized weights.
    pub fn n_eff(&self) -> f64 {
        let s: f64 = exp_each(self.len(), |i| 2.0 * self.logw[i]).iter().sum();
        if s > 0.0 { 1.0 / s } else { 0.0 }
    }

    /// Unweighted standard deviation of the positions, as the norm
    /// sqrt(var_x + var_y) in metres (the paper's convergence measure).
    pub fn position_std(&self) -> f64 {
        let n = self.len();
        if n == 0 {
            return f64::INFINITY;
        }
        let nf = n as f64;
        let mx = self.x.iter().sum::<f64>() / nf;
        let my = self.y.iter().sum::<f64>() / nf;
        let v: f64 = self
            .x
            .iter()
            .zip(&self.y)
            .map(|(&x, &y)| (x - mx) * (x - mx) + (y - my) * (y - my))
            .sum::<f64>()
            / nf;
        libm::sqrt(v)
    }

    /// Keeps the particles with the given indices (in that order; repeats
    /// allowed), dropping the rest.
    pub fn select(&mut self, idx: &[usize]) {
        let pick = |v: &Vec<f64>| idx.iter().map(|&i| v[i]).collect::<Vec<f64>>();
        self.x = pick(&self.x);
        self.y = pick(&self.y);
        self.yaw = pick(&self.yaw);
        self.logw = pick(&self.logw);
    }

    /// Index of the heaviest particle, the first of equal log-weights (the
    /// head of [`Self::indices_by_weight`], without the sort); `None` for an
    /// empty set.
    pub fn heaviest(&self) -> Option<usize> {
        (0..self.len()).reduce(|b, i| {
            if self.logw[i].total_cmp(&self.logw[b]).is_gt() {
                i
            } else {
                b
            }
        })
    }

    /// Indices sorted by log-weight, heaviest first; ties keep index order.
    pub fn indices_by_weight(&self) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..self.len()).collect();
        idx.sort_by(|&a, &b| self.logw[b].total_cmp(&self.logw[a]));
        idx
    }
}

/// log(sum(exp(v))) over the finite entries of `v` (NaN and -inf count as
/// zero weight, +inf is treated as the largest finite value). `None` if no
/// entry is finite.
pub fn log_sum_exp(v: &[f64]) -> Option<f64> {
    let m = v
        .iter()
        .copied()
        .filter(|w| w.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    if !m.is_finite() {
        return None;
    }
    let e = exp_each(v.len(), |i| v[i] - m);
    let s: f64 = v
        .iter()
        .zip(&e)
        .filter(|(w, _)| w.is_finite())
        .map(|(_, e)| e)
        .sum();
    Some(m + libm::log(s))
}

/// Entries from which [`map_index`] runs in parallel.
const PARALLEL_FROM: usize = 8192;

/// `libm::exp(arg(i))` for every index `i < n`, in order, as [`map_index`]
/// (the exponentials four at a time where the CPU allows, with the same
/// bits: [`crate::exp`]).
pub(crate) fn exp_each(n: usize, arg: impl Fn(usize) -> f64 + Sync + Send) -> Vec<f64> {
    let fill = |start: usize, out: &mut [f64]| {
        for (j, o) in out.iter_mut().enumerate() {
            *o = arg(start + j);
        }
        exp_in_place(out);
    };
    let mut v = vec![0.0; n];
    if n < PARALLEL_FROM {
        fill(0, &mut v);
    } else {
        let chunk = PARALLEL_FROM / 2;
        v.par_chunks_mut(chunk)
            .enumerate()
            .for_each(|(c, out)| fill(c * chunk, out));
    }
    v
}

/// `f(i)` for every index `i < n`, in order: in parallel for a large set
/// (from [`PARALLEL_FROM`] entries, an 80,000-particle search), on this
/// thread for a small one. Each entry is computed on its own, so the values
/// are the same bits either way; sums over them stay sequential, in index
/// order.
pub(crate) fn map_index<U: Send>(n: usize, f: impl Fn(usize) -> U + Sync + Send) -> Vec<U> {
    if n < PARALLEL_FROM {
        (0..n).map(f).collect()
    } else {
        (0..n)
            .into_par_iter()
            .with_min_len(PARALLEL_FROM / 2)
            .map(f)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_each_and_the_sums_over_it_are_the_same_bits_at_any_thread_count() {
        // Log-weights of a large set (the parallel path) and of a small one.
        for n in [100, 50_000] {
            let v: Vec<f64> = (0..n)
                .map(|i| -((i * 7919 % 1000) as f64) * 0.013)
                .collect();
            let seq: Vec<u64> = v.iter().map(|&w| libm::exp(w).to_bits()).collect();
            let lse = |v: &[f64]| {
                let m = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                m + libm::log(v.iter().map(|&w| libm::exp(w - m)).sum::<f64>())
            };
            for threads in [1, 2, 3] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap();
                let (got, sum) = pool.install(|| (exp_each(v.len(), |i| v[i]), log_sum_exp(&v)));
                let got: Vec<u64> = got.iter().map(|x| x.to_bits()).collect();
                assert_eq!(got, seq, "n {n}, {threads} threads");
                assert_eq!(sum.unwrap().to_bits(), lse(&v).to_bits());
            }
        }
    }
}
