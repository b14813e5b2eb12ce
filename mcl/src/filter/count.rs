//! Resampling with particle-count control: the mode floor, KLD-sampling
//! and augmented-MCL injection.

use std::collections::HashSet;

use super::{CountPolicy, Filter, KldConfig};
use crate::error::MclError;
use crate::estimate::bin_keys;
use crate::free_space::sample_free_space;
use crate::resample::{
    BinnedSet, ModeFloor, floored_resample_binned, floored_resample_sized, kld_sample_count,
};
use crate::rng::{index_below, uniform};

impl Filter {
    /// Resamples the normalized set; returns the number of injected
    /// particles. `binned`: the set binned by the mode floor as it is now
    /// (from the refinement), if it is.
    pub(super) fn resample(&mut self, binned: Option<BinnedSet>) -> Result<usize, MclError> {
        if let CountPolicy::Kld(k) = &self.config.count {
            let k = k.clone();
            return self.resample_kld(&self.particles.weights(), &k);
        }
        // The KLD bound of a bounded global search (the proportional part of
        // the draw): its size and the bounds.
        let search_kld = match self.config.count {
            CountPolicy::Paper { .. } => self.search().and_then(|s| s.kld.clone()),
            _ => None,
        };
        let kld = search_kld.map(|k| {
            let n = self.kld_prefix(&self.particles.weights(), &k).len();
            (n, k.min_particles, k.max_particles)
        });
        self.modes_apart = false;
        self.live_bins = 0;
        if let Some(floor) = self.search().and_then(|s| s.mode_floor) {
            return self.resample_floored(&floor, kld, binned);
        }
        let n_out = kld.map_or(self.particles.len(), |k| k.0);
        let n_inj = self.injection_count(n_out);
        let weights = self.particles.weights();
        let idx = self
            .resampler
            .resample(&weights, n_out - n_inj, &mut self.rng);
        self.particles.select(&idx);
        self.inject(n_inj)?;
        self.particles.set_uniform();
        self.fresh_tail = n_inj;
        Ok(n_inj)
    }

    /// The global search's resampling with a [`ModeFloor`] (from the
    /// log-weights, or from `binned` when given), sized by `kld` =
    /// (proportional draw, min, max) when the
    /// count is KLD-bounded; the copies are roughened, and injected
    /// particles get the mean weight. Returns the number injected.
    fn resample_floored(
        &mut self,
        floor: &ModeFloor,
        kld: Option<(usize, usize, usize)>,
        binned: Option<BinnedSet>,
    ) -> Result<usize, MclError> {
        // Random injection is sized on the set before the draw.
        let fixed = self.particles.len();
        let n_inj = self.injection_count(fixed);
        let fit = (self.fit.len() == self.particles.len()).then_some(self.fit.as_slice());
        // With a KLD bound, every live bin keeps its full floor on top of
        // a proportional draw at least as large as all floors together.
        let size = |live: usize| {
            let total = match kld {
                Some((n, lo, hi)) => {
                    let floors = floor.min_particles.saturating_mul(live);
                    n.max(floors).saturating_add(floors).clamp(lo, hi)
                }
                None => fixed,
            };
            total.saturating_sub(n_inj)
        };
        let resampler = self.resampler.as_ref();
        let d = match &binned {
            Some(b) => floored_resample_binned(b, fit, size, floor, resampler, &mut self.rng),
            None => floored_resample_sized(
                &self.particles,
                &self.particles.logw,
                fit,
                size,
                floor,
                resampler,
                &mut self.rng,
            ),
        };
        let n_out = d.indices.len() + n_inj;
        self.modes_apart = d.modes_apart;
        self.live_bins = d.live_bins;
        self.particles.select(&d.indices);
        self.particles.logw.copy_from_slice(&d.logw);
        floor.roughen_particles(&mut self.particles, &mut self.rng);
        self.particles.normalize();
        // Injected particles get the mean weight 1 / n_out.
        let keep = libm::log((n_out - n_inj) as f64 / n_out as f64);
        for w in self.particles.logw.iter_mut() {
            *w += keep;
        }
        let before = self.particles.len();
        self.inject(n_inj)?;
        let lw = -libm::log(n_out as f64);
        for w in &mut self.particles.logw[before..] {
            *w = lw;
        }
        self.fresh_tail = n_inj;
        Ok(n_inj)
    }

    /// KLD-sampling: a systematic sample of the maximum size is visited in a
    /// random order, and the prefix stops once it is as large as the KLD bound
    /// for the number of bins it occupies.
    pub(super) fn resample_kld(
        &mut self,
        weights: &[f64],
        k: &KldConfig,
    ) -> Result<usize, MclError> {
        self.modes_apart = false;
        self.live_bins = 0;
        let mut idx = self.kld_prefix(weights, k);
        let n_inj = self.injection_count(idx.len());
        idx.truncate(idx.len() - n_inj);
        idx.sort_unstable();
        self.particles.select(&idx);
        self.inject(n_inj)?;
        self.particles.set_uniform();
        self.fresh_tail = n_inj;
        Ok(n_inj)
    }

    /// The KLD-sampling draw: a systematic sample of `max_particles` from
    /// `weights`, visited in a random order; the prefix that is as large as
    /// the KLD bound for the number of bins it occupies (at least
    /// `min_particles`).
    pub(super) fn kld_prefix(&mut self, weights: &[f64], k: &KldConfig) -> Vec<usize> {
        let mut idx = self
            .resampler
            .resample(weights, k.max_particles, &mut self.rng);
        for i in (1..idx.len()).rev() {
            let j = index_below(&mut self.rng, i + 1);
            idx.swap(i, j);
        }
        let (keys, _) = bin_keys(&self.particles, k.bin_xy, k.bin_yaw);
        let mut bins = HashSet::new();
        let mut take = 0;
        for (m, &i) in idx.iter().enumerate() {
            bins.insert(keys[i]);
            take = m + 1;
            let need = kld_sample_count(bins.len(), k.epsilon, k.z);
            if take >= k.min_particles && take as f64 >= need {
                break;
            }
        }
        idx.truncate(take.clamp(k.min_particles.min(idx.len()), k.max_particles));
        idx
    }

    /// Whether the set is below the full global set (tracking, or a
    /// KLD-bounded global search that has not shrunk yet counts as the
    /// search): lost detection and re-expansion apply only then.
    pub(super) fn below_global_set(&self) -> bool {
        let searching = self.search().is_some_and(|s| s.kld.is_some());
        !searching && self.particles.len() < self.config.global_search.particles
    }

    /// Augmented MCL: stochastic rounding of max(0, 1 - w_fast/w_slow) * n.
    pub(super) fn injection_count(&mut self, n: usize) -> usize {
        if !self.config.recovery.inject_random || self.w_slow <= 0.0 {
            return 0;
        }
        let p = (1.0 - self.w_fast / self.w_slow).clamp(0.0, 1.0);
        let expected = p * n as f64;
        let base = libm::floor(expected);
        let extra = if uniform(&mut self.rng) < expected - base {
            1
        } else {
            0
        };
        ((base as usize) + extra).min(n)
    }

    pub(super) fn inject(&mut self, n: usize) -> Result<(), MclError> {
        if n == 0 {
            return Ok(());
        }
        for p in sample_free_space(self.free.as_ref(), n, &mut self.rng)? {
            self.particles.push(p, 0.0);
        }
        Ok(())
    }
}
