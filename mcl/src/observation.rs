//! The observation-model interface and the parallel loop the models share.

use rayon::prelude::*;

use crate::particles::ParticleSet;
use crate::pose::Pose2;
use crate::rng::CHUNK;
use crate::scan::Scan;

/// Computes per-particle log-likelihoods of a scan.
pub trait ObservationModel: Send + Sync {
    /// Writes `ln p(scan | particle pose)` for every particle into `out`
    /// (same length as the particle set) and returns the number of beams that
    /// were used. If it returns 0 (no valid beam), `out` is ignored and the
    /// weights stay as they were. `mount` is the `base_link -> laser` pose.
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize;

    /// Maps a log-likelihood onto the normalized scale used for the
    /// w_slow/w_fast averages and the mean log-likelihood statistic:
    /// the log of a per-beam average likelihood in (0, 1], so that `exp` of it
    /// never underflows and models compare. The default is the identity,
    /// right for models whose log-likelihood is already `-lambda * mean cost`.
    fn normalized_log_likelihood(&self, log_lik: f64, valid_beams: usize) -> f64 {
        let _ = valid_beams;
        log_lik
    }

    /// A short name for logs and summaries.
    fn name(&self) -> &str;
}

/// Runs `f(first_index, xs, ys, yaws, out)` over fixed chunks of
/// [`CHUNK`] particles in parallel. Every output depends only on its own
/// particle, so the result is independent of the thread count.
pub fn for_each_chunk<F>(particles: &ParticleSet, out: &mut [f64], f: F)
where
    F: Fn(usize, &[f64], &[f64], &[f64], &mut [f64]) + Sync,
{
    out.par_chunks_mut(CHUNK).enumerate().for_each(|(ci, o)| {
        let s = ci * CHUNK;
        let e = s + o.len();
        f(
            s,
            &particles.x[s..e],
            &particles.y[s..e],
            &particles.yaw[s..e],
            o,
        );
    });
}
