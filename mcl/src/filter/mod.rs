//! The particle filter: the update loop ([`Filter::update`]) over the
//! parts in the submodules (settings, statistics, initialization, health,
//! resampling with count control).

mod config;
mod count;
mod health;
mod init;
mod refine;
mod stats;
mod update;

pub use config::{
    CountPolicy, FilterConfig, GlobalSearch, Health, KldConfig, MotionKind, Recovery, Tracking,
    UpdateGate,
};
pub use init::cholesky_psd;
pub use stats::{Phase, SkipReason, Timings, UpdateOutcome, UpdateStats};

use crate::Pose2;
use crate::error::MclError;
use crate::estimate::{Estimate, estimate};
use crate::free_space::FreeSpace;
use crate::motion::MotionModel;
use crate::observation::ObservationModel;
use crate::particles::ParticleSet;
use crate::resample::{Resampler, SystematicResampler};
use crate::rng::{McRng, rng_from_seed};

/// Monte Carlo localization filter.
///
/// One [`Filter::update`] per scan: the motion since the previous call is
/// always applied; the observation step runs when the robot moved enough.
/// The observation step is:
///
/// 1. (if lost) re-expand to `global_search.particles` particles;
/// 2. weight: `logw += beta * ln p(scan | pose)`, with `beta = global_search.tempering`
///    in the global phase (with the search's own
///    [`UpdateGate`]: the tempering per tracking gate travelled, at most 1)
///    and 1 while tracking;
/// 3. average likelihood: `w_avg = sum_i w_i exp(q_i)` (see [`Health`] for
///    the occlusion-tolerant correction) where `q_i` is the
///    model's normalized log-likelihood (log of a per-beam average
///    likelihood, <= 0; for the ENM and exact models `-lambda * mean cost`),
///    so `w_avg` is in (0, 1] and never underflows the way the raw
///    product of beam likelihoods would; `w_slow`, `w_fast` follow it;
/// 4. normalize (log-sum-exp), particle-count control (paper rule);
/// 5. resample (systematic; during global search with the mode floor and,
///    with `global_search.kld`, to a KLD-sized set) with augmented-MCL injection;
/// 6. lost detection: `w_fast < lost_ratio * w_slow` for `lost_updates`
///    consecutive updates (only while below `global_search.particles` particles).
///
/// `w_slow` and `w_fast` restart from the next `w_avg` whenever the particle
/// count regime changes (initialization, shrink, re-expansion), because the
/// average likelihood of 80,000 spread particles says nothing about that of
/// 1,000 converged ones.
///
/// Determinism: all random draws come from one `Pcg64Mcg` seeded with
/// `seed`, in a fixed order, or from per-chunk streams derived from it with a
/// fixed chunk size; parallel work writes per-particle outputs only and all
/// sums run sequentially. A seed gives identical results with any rayon
/// thread count.
pub struct Filter {
    config: FilterConfig,
    motion: Box<dyn MotionModel>,
    observation: Box<dyn ObservationModel>,
    free: Box<dyn FreeSpace>,
    resampler: Box<dyn Resampler>,
    particles: ParticleSet,
    rng: McRng,
    phase: Phase,
    last_odom: Option<Pose2>,
    since_update: Pose2,
    force_update: bool,
    w_slow: f64,
    w_fast: f64,
    lost_count: u32,
    lost: bool,
    /// Particles injected at the last resampling (the tail of the set) that
    /// no scan has weighted yet; the estimate leaves them out.
    fresh_tail: usize,
    /// The last mode-floor resampling found live bins apart (see
    /// [`ModeFloor`](crate::ModeFloor)); holds off the shrink to tracking.
    modes_apart: bool,
    /// Live bins at the last mode-floor resampling.
    live_bins: usize,
    stats: UpdateStats,
    loglik: Vec<f64>,
    /// Each particle's normalized log-likelihood of the latest scan (the
    /// mode floor's fit test).
    fit: Vec<f64>,
}

impl std::fmt::Debug for Filter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Filter")
            .field("config", &self.config)
            .field("observation", &self.observation.name())
            .field("n_particles", &self.particles.len())
            .field("phase", &self.phase)
            .finish_non_exhaustive()
    }
}

impl Filter {
    /// Builds a filter. No particles exist until [`Filter::init_global`] or
    /// [`Filter::init_gaussian`].
    pub fn new(
        config: FilterConfig,
        observation: Box<dyn ObservationModel>,
        free: Box<dyn FreeSpace>,
        seed: u64,
    ) -> Result<Self, MclError> {
        config.validate()?;
        let motion: Box<dyn MotionModel> = match &config.motion {
            MotionKind::Paper(m) => Box::new(m.clone()),
            MotionKind::Odometry(m) => Box::new(m.clone()),
        };
        Ok(Self {
            config,
            motion,
            observation,
            free,
            resampler: Box::new(SystematicResampler),
            particles: ParticleSet::default(),
            rng: rng_from_seed(seed),
            phase: Phase::Uninitialized,
            last_odom: None,
            since_update: Pose2::identity(),
            force_update: true,
            w_slow: 0.0,
            w_fast: 0.0,
            lost_count: 0,
            lost: false,
            fresh_tail: 0,
            modes_apart: false,
            live_bins: 0,
            stats: UpdateStats::default(),
            loglik: Vec::new(),
            fit: Vec::new(),
        })
    }

    /// Replaces the motion model (the one from the config is the default).
    pub fn with_motion_model(mut self, m: Box<dyn MotionModel>) -> Self {
        self.motion = m;
        self
    }

    /// Replaces the resampler (systematic by default).
    pub fn with_resampler(mut self, r: Box<dyn Resampler>) -> Self {
        self.resampler = r;
        self
    }

    /// The configuration.
    pub fn config(&self) -> &FilterConfig {
        &self.config
    }

    /// The particles (map frame, normalized log-weights).
    pub fn particles(&self) -> &ParticleSet {
        &self.particles
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.particles.len()
    }

    /// True before initialization.
    pub fn is_empty(&self) -> bool {
        self.particles.is_empty()
    }

    /// Count-control phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Statistics of the last observation update.
    pub fn stats(&self) -> &UpdateStats {
        &self.stats
    }

    /// The observation model's name.
    pub fn observation_name(&self) -> &str {
        self.observation.name()
    }

    /// Current pose estimate (see [`EstimateConfig`](crate::EstimateConfig)).
    ///
    /// Random particles injected at the last resampling (augmented MCL) are
    /// left out until a scan has weighted them: with equal weights they
    /// would otherwise count as much as the tracked cluster, and a large
    /// injection could move the estimate for one frame.
    ///
    /// With the paper's particle-count rule, `converged` also needs the
    /// filter to have left the global search (the whole set within 0.3 m):
    /// while 80,000 particles still search, a cluster holding 80% of the
    /// weight may be a look-alike room that the next scans rule out.
    pub fn estimate(&self) -> Estimate {
        let keep = self.particles.len() - self.fresh_tail.min(self.particles.len());
        let mut e = if self.fresh_tail == 0 || keep == 0 {
            estimate(&self.particles, &self.config.estimate)
        } else {
            let mut p = ParticleSet::with_capacity(keep);
            for i in 0..keep {
                p.push(self.particles.pose(i), self.particles.logw[i]);
            }
            estimate(&p, &self.config.estimate)
        };
        if matches!(self.config.count, CountPolicy::Paper { .. }) && self.search().is_some() {
            e.converged = false;
        }
        e
    }

    /// The global-search settings while the filter searches globally
    /// ([`Phase::Global`]), `None` while tracking: the one place where the
    /// phase switches on the tempering, the mode floor, the KLD bound of the
    /// search, its update gate and the observation model's global-search likelihood
    /// ([`ObservationModel::log_likelihoods_global`]).
    fn search(&self) -> Option<&GlobalSearch> {
        (self.phase == Phase::Global).then_some(&self.config.global_search)
    }

    /// Treats the filter as lost from now on (as an external kidnap detector
    /// or an operator would): if re-expansion is on, the next observation
    /// update re-expands exactly as after a detected loss.
    pub fn declare_lost(&mut self) {
        self.lost = true;
    }
}
