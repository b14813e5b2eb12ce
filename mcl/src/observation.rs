//! The observation-model interface and the parallel loop the models share.

use rayon::prelude::*;

use crate::Pose2;
use crate::particles::ParticleSet;
use crate::rng::CHUNK;
use crate::scan::{BeamEnds, Scan};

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

    /// [`Self::log_likelihoods`] during global search (the filter's
    /// [`crate::Phase::Global`]). A model may use a likelihood there that
    /// tells look-alike poses apart better but would bias tracking; the
    /// default is the same likelihood.
    fn log_likelihoods_global(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        self.log_likelihoods(particles, scan, mount, out)
    }

    /// Maps a log-likelihood onto the normalized scale used for the
    /// w_slow/w_fast averages and the mean log-likelihood statistic:
    /// the log of a per-beam average likelihood in (0, 1], so that `exp` of it
    /// never underflows and models compare. The default is the identity,
    /// right for models whose log-likelihood is already `-lambda * mean cost`.
    fn normalized_log_likelihood(&self, log_lik: f64, valid_beams: usize) -> f64 {
        let _ = valid_beams;
        log_lik
    }

    /// Per-beam terms of one pose on the normalized scale: writes one value
    /// per used beam into `out` (cleared first) such that their mean is
    /// [`Self::normalized_log_likelihood`] of the pose (for the ENM and exact
    /// models `-lambda * cost_i`, cost in metres), and whether each beam
    /// passes through a surface of the map: a surface lies along it more
    /// than `margin` metres before its end point (found by sphere tracing
    /// the model's distance field from the laser). Such a beam cannot be
    /// explained by an obstacle missing from the map, while one that ends
    /// short of the mapped surface can. Returns `false` (the default) when
    /// the model has no per-beam decomposition.
    fn beam_terms(
        &self,
        pose: &Pose2,
        scan: &Scan,
        mount: &Pose2,
        margin: f64,
        out: &mut Vec<BeamTerm>,
    ) -> bool {
        let _ = (pose, scan, mount, margin);
        out.clear();
        false
    }

    /// A short name for logs and summaries.
    fn name(&self) -> &str;
}

/// One beam's term of [`ObservationModel::beam_terms`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeamTerm {
    /// Normalized log-likelihood contribution (for the ENM: `-lambda * cost`,
    /// cost in metres).
    pub term: f64,
    /// The beam passes through a mapped surface before its end point.
    pub see_through: bool,
}

/// Which beams of `ends` (base_link end points of a scan, see
/// [`BeamEnds`]) pass through a surface of a distance field when the robot
/// is at `pose` (map frame): sphere tracing from the laser origin (`pose`
/// composed with `mount`) along each beam finds the field within
/// `HIT_DISTANCE` (0.02 m) of zero more than `margin` metres before the end
/// point. `field(xs, ys, out)` evaluates the field (metres) at a batch of
/// map-frame points. Steps are 0.9 of the field value, clamped to
/// [0.01, 0.5] m, because learned fields can overestimate and report a large
/// constant in unknown cells; 0.5 m steps cannot cross a 0.1 m wall unseen
/// when the field is right near it.
pub fn see_through_beams(
    pose: &Pose2,
    mount: &Pose2,
    ends: &BeamEnds,
    margin: f64,
    mut field: impl FnMut(&[f64], &[f64], &mut [f64]),
) -> Vec<bool> {
    const HIT_DISTANCE: f64 = 0.02;
    const MAX_ITERATIONS: usize = 2000;
    let laser = pose.compose(mount);
    let n = ends.len();
    let mut hit = vec![false; n];
    let mut t = vec![0.0f64; n];
    let mut dirs = Vec::with_capacity(n);
    let mut lengths = Vec::with_capacity(n);
    for k in 0..n {
        let a = pose.yaw + ends.angle[k];
        dirs.push((libm::cos(a), libm::sin(a)));
        lengths.push(libm::hypot(ends.x[k] - mount.x, ends.y[k] - mount.y) - margin);
    }
    let mut active: Vec<usize> = (0..n).filter(|&k| lengths[k] > 0.0).collect();
    let (mut xs, mut ys, mut d) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..MAX_ITERATIONS {
        if active.is_empty() {
            break;
        }
        xs.clear();
        ys.clear();
        for &k in &active {
            xs.push(laser.x + t[k] * dirs[k].0);
            ys.push(laser.y + t[k] * dirs[k].1);
        }
        d.clear();
        d.resize(active.len(), 0.0);
        field(&xs, &ys, &mut d);
        let mut j = 0;
        active.retain(|&k| {
            let s = d[j];
            j += 1;
            if s.is_nan() || s < HIT_DISTANCE {
                // Near a surface, inside one, or NaN.
                hit[k] = true;
                return false;
            }
            t[k] += (0.9 * s).clamp(0.01, 0.5);
            t[k] < lengths[k]
        });
    }
    hit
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

/// Writes `log_lik(pose)` of every particle's pose (map frame) into `out`,
/// in parallel chunks ([`for_each_chunk`]), and returns the number of beams
/// `beams` (0, with `out` untouched, when it is empty): the
/// [`ObservationModel::log_likelihoods`] of a model that evaluates one pose
/// at a time.
pub(crate) fn per_pose_log_likelihoods(
    particles: &ParticleSet,
    beams: &BeamEnds,
    out: &mut [f64],
    log_lik: impl Fn(&Pose2) -> f64 + Sync,
) -> usize {
    if beams.is_empty() {
        return 0;
    }
    for_each_chunk(particles, out, |_, xs, ys, yaws, o| {
        for i in 0..o.len() {
            o[i] = log_lik(&Pose2::new(xs[i], ys[i], yaws[i]));
        }
    });
    beams.len()
}
