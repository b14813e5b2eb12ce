//! What an update reports: phase, statistics, timings.

use std::time::Duration;

/// Phase of the paper's particle-count rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// No particles yet.
    Uninitialized,
    /// Global search with many particles.
    Global,
    /// Tracking with few particles.
    Tracking,
}

/// Why an update call did not run the observation step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SkipReason {
    /// The robot moved less than the update thresholds.
    NotMoved,
    /// No beam of the scan was valid: weights untouched.
    NoValidBeams,
}

/// Statistics of the last observation update.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Particles after the update.
    pub n_particles: usize,
    /// Effective sample size 1 / sum(w^2) after weighting, before count
    /// control and resampling.
    pub n_eff: f64,
    /// Normalized average likelihood of this scan (see [`Filter`](super::Filter) docs), in (0, 1].
    pub w_avg: f64,
    /// Slow average of `w_avg`.
    pub w_slow: f64,
    /// Fast average of `w_avg`.
    pub w_fast: f64,
    /// Random particles injected at this resampling.
    pub injected: usize,
    /// Weighted mean of the normalized per-particle log-likelihood.
    pub mean_log_likelihood: f64,
    /// Occlusion-tolerant fit of the heaviest particle, the mean of its
    /// tolerant beam terms (see [`Health::OcclusionTolerant`](super::Health::OcclusionTolerant)); NaN under
    /// the other health rules and when the model has no per-beam terms.
    pub best_fit: f64,
    /// Beams the observation model used.
    pub valid_beams: usize,
    /// Whether resampling ran.
    pub resampled: bool,
    /// Unweighted position std of the set after the update (sqrt(var_x +
    /// var_y)), metres.
    pub position_std: f64,
    /// `position_std` below the convergence threshold (the paper's rule).
    pub converged: bool,
    /// Live bins of the mode floor at this update's resampling (0 without
    /// a [`ModeFloor`](crate::ModeFloor) and while tracking).
    pub live_bins: usize,
    /// The set was shrunk to the tracking count at this update.
    pub shrunk: bool,
    /// The set was re-expanded to the global count at this update.
    pub reexpanded: bool,
    /// The filter counts as lost after this update.
    pub lost: bool,
    /// Count-control phase after the update.
    pub phase: Option<Phase>,
}

/// Wall-clock time spent in the parts of an update call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// Motion model.
    pub motion: Duration,
    /// Observation model.
    pub observation: Duration,
    /// Normalization, count control and resampling.
    pub resample: Duration,
    /// Whole call.
    pub total: Duration,
}

/// Result of [`Filter::update`](super::Filter::update).
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateOutcome {
    /// The observation step ran (weights changed).
    pub updated: bool,
    /// Why it did not, if so.
    pub skipped: Option<SkipReason>,
    /// Statistics of this update (the previous ones if it was skipped).
    pub stats: UpdateStats,
    /// Timings of this call.
    pub timings: Timings,
}
