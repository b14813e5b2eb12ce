//! The particle filter: configuration, the update loop and its statistics.

use std::collections::HashSet;
use std::time::{Duration, Instant};

use nalgebra::{Matrix3, Vector3};

use crate::error::MclError;
use crate::estimate::{Estimate, EstimateConfig, bin_keys, estimate};
use crate::free_space::{FreeSpace, sample_free_space};
use crate::motion::{MotionModel, OdometryMotionModel, PaperMotionModel, apply_motion};
use crate::observation::ObservationModel;
use crate::particles::{MIN_LOG_WEIGHT, ParticleSet, log_sum_exp};
use crate::resample::{
    ModeFloor, Resampler, SystematicResampler, floored_resample_sized, kld_sample_count,
};
use crate::rng::{McRng, gaussian, index_below, rng_from_seed, uniform};
use crate::scan::Scan;
use crate::{Pose2, wrap_angle};

/// Which motion model the filter builds.
#[derive(Clone, Debug, PartialEq)]
pub enum MotionKind {
    /// The paper's `std = sqrt(C |u|)` model (default).
    Paper(PaperMotionModel),
    /// Thrun's odometry model with alpha1..alpha4 (nav2 "DifferentialMotionModel").
    Odometry(OdometryMotionModel),
}

impl Default for MotionKind {
    fn default() -> Self {
        Self::Paper(PaperMotionModel::default())
    }
}

/// KLD-sampling parameters (Fox 2003).
#[derive(Clone, Debug, PartialEq)]
pub struct KldConfig {
    /// Fewest particles after resampling.
    pub min_particles: usize,
    /// Most particles after resampling.
    pub max_particles: usize,
    /// Bin edge in x and y, metres.
    pub bin_xy: f64,
    /// Bin edge in yaw, radians.
    pub bin_yaw: f64,
    /// Bound on the K-L divergence (nav2 `pf_err` 0.05).
    pub epsilon: f64,
    /// Upper standard-normal quantile of the confidence (2.326 for 99 %;
    /// nav2's `pf_z` 0.99 is the confidence, not the quantile).
    pub z: f64,
}

impl Default for KldConfig {
    fn default() -> Self {
        Self {
            min_particles: 500,
            max_particles: 80_000,
            bin_xy: 0.5,
            bin_yaw: 10f64.to_radians(),
            epsilon: 0.05,
            z: 2.326,
        }
    }
}

impl KldConfig {
    /// `1 <= min_particles <= max_particles`, `epsilon > 0`, bins > 0,
    /// finite `z`.
    pub fn is_valid(&self) -> bool {
        self.min_particles >= 1
            && self.max_particles >= self.min_particles
            && self.epsilon > 0.0
            && self.bin_xy > 0.0
            && self.bin_yaw > 0.0
            && self.z.is_finite()
    }
}

/// Particle-count control.
#[derive(Clone, Debug, PartialEq)]
pub enum CountPolicy {
    /// The paper's rule (default): global initialization with `n_global`;
    /// once the unweighted position std of the set (sqrt(var_x + var_y)) is
    /// below `converge_std` metres, keep the `n_tracking` heaviest particles.
    Paper {
        /// Convergence threshold, metres (paper: 0.3).
        converge_std: f64,
    },
    /// KLD-sampling: the count after each resampling adapts to the spread.
    Kld(KldConfig),
    /// The count never changes (`n_global` after `init_global`, `n_tracking`
    /// after `init_gaussian`), except by re-expansion.
    Fixed,
}

impl Default for CountPolicy {
    fn default() -> Self {
        Self::Paper { converge_std: 0.3 }
    }
}

/// Filter parameters. Defaults follow the paper (DESIGN §4) plus the
/// test-bench additions (augmented MCL, re-expansion, clustered estimate).
#[derive(Clone, Debug, PartialEq)]
pub struct FilterConfig {
    /// Particles for global localization (paper: 80,000).
    pub n_global: usize,
    /// Particles while tracking (paper: 1,000).
    pub n_tracking: usize,
    /// Motion model.
    pub motion: MotionKind,
    /// Particle-count control.
    pub count: CountPolicy,
    /// Observation update only after the robot moved more than this since
    /// the last update, metres (paper: 0.01).
    pub update_min_distance: f64,
    /// ... or turned more than this, radians (paper: 1 deg).
    pub update_min_angle: f64,
    /// Resample only when N_eff < N/2 (off by default: the paper resamples at
    /// every update).
    pub selective_resampling: bool,
    /// Rate of the slow average of the likelihood (Probabilistic Robotics
    /// 8.3.3, 0 < alpha_slow << alpha_fast).
    pub alpha_slow: f64,
    /// Rate of the fast average.
    pub alpha_fast: f64,
    /// Augmented MCL: at resampling, replace a fraction
    /// max(0, 1 - w_fast / w_slow) of the particles by random free-space ones.
    pub inject_random: bool,
    /// Re-expand to `n_global` particles (uniform over free space) when the
    /// filter is lost.
    pub reexpand: bool,
    /// Lost means `w_fast < lost_ratio * w_slow` ...
    pub lost_ratio: f64,
    /// ... for this many consecutive updates.
    pub lost_updates: u32,
    /// Share of the weight given to the new uniform particles at a
    /// re-expansion (the tracked ones keep the rest); 1 (or 0) gives every
    /// particle the same weight.
    pub reexpand_uniform_mass: f64,
    /// What drives `w_slow`/`w_fast` and the lost test (see [`Health`]).
    pub health: Health,
    /// Exponent on the likelihood while the filter is in the global phase
    /// (1 is the paper; 0 < beta <= 1). A sharp likelihood (the ENM's
    /// lambda = 20) gives all the weight of the first update to whichever
    /// particle happened to land closest to a matching pose, which in a row
    /// of identical rooms is as likely a look-alike as the truth; tempering
    /// keeps the look-alikes alive until the scans tell them apart.
    pub global_tempering: f64,
    /// Keep every plausible mode of a global search populated (see
    /// [`ModeFloor`]); `None` (the default) is plain resampling.
    pub mode_floor: Option<ModeFloor>,
    /// With the paper's count rule: bound the particle count of each
    /// resampling during the global phase by KLD-sampling (Fox 2003,
    /// Probabilistic Robotics table 8.4), between `min_particles` and
    /// `max_particles`. The first update still weighs the whole uniform
    /// set; after it, the set holds as many particles as the spread of the
    /// belief needs (with the nav2 bounds `epsilon = 0.05`, 99 %: about
    /// 1,200 for 90 occupied 0.5 m x 10 deg bins, 11,000 for 1,000 bins),
    /// and grows back when the belief spreads. With a [`ModeFloor`], every
    /// live bin keeps its full floor on top of that: the draw is
    /// `max(kld, floors) + floors` particles, `floors = min_particles *
    /// live bins`. `None` (the default, the paper) keeps `n_global` until
    /// the shrink to tracking.
    pub global_kld: Option<KldConfig>,
    /// Pose estimator.
    pub estimate: EstimateConfig,
}

/// The statistic behind augmented MCL's `w_slow`/`w_fast` averages (random
/// injection and the lost test).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Health {
    /// `w_avg` is the weighted mean likelihood of the whole set
    /// (Probabilistic Robotics 8.3.3), on the model's normalized scale.
    MeanLikelihood,
    /// The weighted mean likelihood with the cost of occluded beams
    /// forgiven, as measured on the heaviest particle. Its per-beam terms
    /// ([`ObservationModel::beam_terms`]) are split into beams that pass
    /// through a mapped surface (by more than `margin` metres) and beams
    /// that end before one. The second kind may end on a person or another
    /// obstacle missing from the map, so its term counts no worse than
    /// `short_term`; the first kind cannot, and keeps its full term. `w_avg`
    /// is multiplied by `exp(tolerant fit - full fit)` of that particle. So
    /// people walking through the scan do not read as a kidnap, while after
    /// a kidnap the beams that pass through walls still do. Models without
    /// beam terms fall back to [`Health::MeanLikelihood`].
    OcclusionTolerant {
        /// Metres before the end point within which a surface along the
        /// beam does not count as passed through (range noise, fit error).
        margin: f64,
        /// Floor of the term of a beam that does not pass through a surface
        /// (normalized log-likelihood, <= 0; for the ENM with lambda = 20,
        /// -1 is 0.05 m of cost).
        short_term: f64,
    },
}

impl Default for Health {
    /// Occlusion tolerant, with a 0.3 m margin and a floor of -1.
    fn default() -> Self {
        Health::OcclusionTolerant {
            margin: 0.3,
            short_term: -1.0,
        }
    }
}

impl Default for FilterConfig {
    fn default() -> Self {
        Self {
            n_global: 80_000,
            n_tracking: 1_000,
            motion: MotionKind::default(),
            count: CountPolicy::default(),
            update_min_distance: 0.01,
            update_min_angle: 1f64.to_radians(),
            selective_resampling: false,
            alpha_slow: 0.001,
            alpha_fast: 0.1,
            inject_random: true,
            reexpand: true,
            lost_ratio: 0.1,
            lost_updates: 10,
            reexpand_uniform_mass: 0.5,
            health: Health::default(),
            global_tempering: 1.0,
            mode_floor: None,
            global_kld: None,
            estimate: EstimateConfig::default(),
        }
    }
}

impl FilterConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), MclError> {
        let bad = |m: String| Err(MclError::InvalidConfig(m));
        if self.n_global == 0 || self.n_tracking == 0 {
            return bad("n_global and n_tracking must be at least 1".into());
        }
        if !(self.update_min_distance >= 0.0 && self.update_min_angle >= 0.0) {
            return bad("update_min_distance / update_min_angle must be >= 0".into());
        }
        let rate = |a: f64| a > 0.0 && a <= 1.0;
        if !(rate(self.alpha_slow) && rate(self.alpha_fast)) {
            return bad(format!(
                "alpha_slow {} and alpha_fast {} must be in (0, 1] (e.g. 0.001 and 0.1)",
                self.alpha_slow, self.alpha_fast
            ));
        }
        if !(self.lost_ratio >= 0.0 && self.lost_ratio <= 1.0) {
            return bad(format!("lost_ratio {} must be in [0, 1]", self.lost_ratio));
        }
        if let Health::OcclusionTolerant { margin, short_term } = self.health
            && !(margin >= 0.0 && margin.is_finite() && short_term <= 0.0)
        {
            return bad(format!(
                "occlusion-tolerant health: margin {margin} must be >= 0 metres and \
                 short_term {short_term} <= 0"
            ));
        }
        if !(self.global_tempering > 0.0 && self.global_tempering <= 1.0) {
            return bad(format!(
                "global_tempering {} must be in (0, 1]",
                self.global_tempering
            ));
        }
        if let Some(m) = &self.mode_floor
            && !(m.cell > 0.0
                && m.cell.is_finite()
                && m.yaw_bin > 0.0
                && m.yaw_bin.is_finite()
                && m.log_ratio >= 0.0
                && m.log_ratio.is_finite()
                && m.fit_margin.is_none_or(|f| f >= 0.0 && f.is_finite())
                && m.fit_log_ratio >= 0.0
                && m.fit_log_ratio.is_finite()
                && m.roughen.iter().all(|r| *r >= 0.0 && r.is_finite()))
        {
            return bad(format!(
                "mode floor: cell {} m and yaw bin {} rad must be > 0, log ratio {}, fit margin \
                 {:?}, fit log ratio {} and roughening {:?} >= 0 (all finite)",
                m.cell, m.yaw_bin, m.log_ratio, m.fit_margin, m.fit_log_ratio, m.roughen
            ));
        }
        if let Some(k) = &self.global_kld
            && !k.is_valid()
        {
            return bad(format!(
                "global KLD bound: need 1 <= min ({}) <= max ({}) particles, epsilon {} > 0, \
                 bins {} m and {} rad > 0, finite z {}",
                k.min_particles, k.max_particles, k.epsilon, k.bin_xy, k.bin_yaw, k.z
            ));
        }
        let e = &self.estimate;
        if !(e.bin_xy > 0.0 && e.bin_yaw > 0.0) {
            return bad("estimate bins must be > 0".into());
        }
        match &self.count {
            CountPolicy::Paper { converge_std }
                if converge_std.is_nan() || *converge_std <= 0.0 =>
            {
                bad("converge_std must be > 0 metres".into())
            }
            CountPolicy::Kld(k) if !k.is_valid() => {
                bad("KLD: need 1 <= min <= max particles, epsilon > 0, bins > 0".into())
            }
            _ => Ok(()),
        }
    }

    fn converge_std(&self) -> f64 {
        match &self.count {
            CountPolicy::Paper { converge_std } => *converge_std,
            _ => 0.3,
        }
    }
}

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
    /// Normalized average likelihood of this scan (see [`Filter`] docs), in (0, 1].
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
    /// tolerant beam terms (see [`Health::OcclusionTolerant`]); NaN under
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
    /// a [`ModeFloor`] and while tracking).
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

/// Result of [`Filter::update`].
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

/// Monte Carlo localization filter.
///
/// One [`Filter::update`] per scan: the motion since the previous call is
/// always applied; the observation step runs when the robot moved enough.
/// The observation step is:
///
/// 1. (if lost) re-expand to `n_global` particles;
/// 2. weight: `logw += beta * ln p(scan | pose)`, with `beta = global_tempering`
///    in the global phase and 1 while tracking;
/// 3. average likelihood: `w_avg = sum_i w_i exp(q_i)` (see [`Health`] for
///    the occlusion-tolerant correction) where `q_i` is the
///    model's normalized log-likelihood (log of a per-beam average
///    likelihood, <= 0; for the ENM and exact models `-lambda * mean cost`),
///    so `w_avg` is in (0, 1] and never underflows the way the raw
///    product of beam likelihoods would; `w_slow`, `w_fast` follow it;
/// 4. normalize (log-sum-exp), particle-count control (paper rule);
/// 5. resample (systematic; during global search with the mode floor and,
///    with `global_kld`, to a KLD-sized set) with augmented-MCL injection;
/// 6. lost detection: `w_fast < lost_ratio * w_slow` for `lost_updates`
///    consecutive updates (only while below `n_global` particles).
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
    /// [`ModeFloor`]); holds off the shrink to tracking.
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

    /// Current pose estimate (see [`EstimateConfig`]).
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
        if matches!(self.config.count, CountPolicy::Paper { .. }) && self.phase == Phase::Global {
            e.converged = false;
        }
        e
    }

    /// Treats the filter as lost from now on (as an external kidnap detector
    /// or an operator would): if re-expansion is on, the next observation
    /// update re-expands exactly as after a detected loss.
    pub fn declare_lost(&mut self) {
        self.lost = true;
    }

    /// Global initialization: `n_global` particles uniform over free space,
    /// yaw uniform, equal weights. The next update runs the observation step
    /// whether or not the robot moved.
    pub fn init_global(&mut self) -> Result<(), MclError> {
        let n = match &self.config.count {
            CountPolicy::Kld(k) => k.max_particles,
            _ => self.config.n_global,
        };
        let poses = sample_free_space(self.free.as_ref(), n, &mut self.rng)?;
        self.particles = ParticleSet::with_capacity(n);
        for p in poses {
            self.particles.push(p, 0.0);
        }
        self.particles.set_uniform();
        self.phase = Phase::Global;
        self.reset_regime();
        Ok(())
    }

    /// Tracking initialization: `n_tracking` particles from a Gaussian around
    /// `pose` (map frame) with covariance `cov` of (x m, y m, yaw rad); `cov`
    /// must be symmetric positive semi-definite (zero is allowed).
    pub fn init_gaussian(&mut self, pose: Pose2, cov: Matrix3<f64>) -> Result<(), MclError> {
        if !pose.is_finite() || cov.iter().any(|v| !v.is_finite()) {
            return Err(MclError::InvalidPose(
                "initial pose or covariance contains NaN or infinity".into(),
            ));
        }
        let l = cholesky_psd(&cov).ok_or_else(|| {
            MclError::InvalidPose(
                "initial covariance is not symmetric positive semi-definite".into(),
            )
        })?;
        let n = match &self.config.count {
            CountPolicy::Kld(k) => self
                .config
                .n_tracking
                .clamp(k.min_particles, k.max_particles),
            _ => self.config.n_tracking,
        };
        self.particles = ParticleSet::with_capacity(n);
        for _ in 0..n {
            let z = Vector3::new(
                gaussian(&mut self.rng),
                gaussian(&mut self.rng),
                gaussian(&mut self.rng),
            );
            let d = l * z;
            self.particles.push(
                Pose2::new(pose.x + d[0], pose.y + d[1], wrap_angle(pose.yaw + d[2])),
                0.0,
            );
        }
        self.particles.set_uniform();
        self.phase = Phase::Tracking;
        self.reset_regime();
        Ok(())
    }

    fn reset_regime(&mut self) {
        self.fresh_tail = 0;
        self.modes_apart = false;
        self.live_bins = 0;
        self.w_slow = 0.0;
        self.w_fast = 0.0;
        self.lost_count = 0;
        self.lost = false;
        self.since_update = Pose2::identity();
        self.force_update = true;
    }

    /// Processes one scan.
    ///
    /// `odom` is the robot pose in the `odom` frame at the scan time (only
    /// differences between calls are used); `scan` is in the `laser` frame;
    /// `mount` is the `base_link -> laser` pose. The relative odometry since
    /// the previous call moves the particles; the observation step runs if the
    /// robot moved more than the configured distance or angle since the last
    /// observation step (or right after an initialization). A scan without a
    /// valid beam leaves the weights untouched.
    pub fn update(
        &mut self,
        odom: Pose2,
        scan: &Scan,
        mount: Pose2,
    ) -> Result<UpdateOutcome, MclError> {
        let t0 = Instant::now();
        if self.particles.is_empty() {
            return Err(MclError::InvalidConfig(
                "the filter has no particles: call init_global or init_gaussian first".into(),
            ));
        }
        if !odom.is_finite() || !mount.is_finite() {
            return Err(MclError::InvalidPose(
                "odometry or laser mount pose contains NaN or infinity".into(),
            ));
        }
        if scan.ranges.len() != scan.angles.len() {
            return Err(MclError::InvalidScan(format!(
                "{} ranges but {} angles",
                scan.ranges.len(),
                scan.angles.len()
            )));
        }
        let mut timings = Timings::default();

        // Motion: always applied.
        let u = match self.last_odom {
            Some(prev) => prev.between(&odom),
            None => Pose2::identity(),
        };
        self.last_odom = Some(odom);
        if u != Pose2::identity() {
            let t = Instant::now();
            apply_motion(self.motion.as_ref(), &u, &mut self.particles, &mut self.rng);
            timings.motion = t.elapsed();
            self.since_update = self.since_update.compose(&u);
        }
        let moved = libm::hypot(self.since_update.x, self.since_update.y)
            > self.config.update_min_distance
            || self.since_update.yaw.abs() > self.config.update_min_angle;
        if !(moved || self.force_update) {
            timings.total = t0.elapsed();
            return Ok(self.skipped(SkipReason::NotMoved, timings));
        }

        let mut stats = UpdateStats::default();
        // 1. Re-expansion when lost.
        let t = Instant::now();
        if self.lost && self.config.reexpand && self.below_global_set() {
            self.reexpand()?;
            stats.reexpanded = true;
        }

        // 2. Observation.
        let n = self.particles.len();
        self.loglik.resize(n, 0.0);
        let nb = if self.phase == Phase::Global {
            self.observation
                .log_likelihoods_global(&self.particles, scan, &mount, &mut self.loglik)
        } else {
            self.observation
                .log_likelihoods(&self.particles, scan, &mount, &mut self.loglik)
        };
        timings.observation = t.elapsed();
        if nb > 0 {
            self.fresh_tail = 0;
        }
        if nb == 0 {
            timings.total = t0.elapsed();
            return Ok(self.skipped(SkipReason::NoValidBeams, timings));
        }
        let t = Instant::now();
        for l in self.loglik.iter_mut() {
            if l.is_nan() {
                *l = f64::NEG_INFINITY;
            } else if *l == f64::INFINITY {
                *l = f64::MAX;
            }
        }

        // 3. Average likelihood on the normalized scale.
        let mut terms = Vec::with_capacity(n);
        let mut mean_q = 0.0;
        self.fit.clear();
        for i in 0..n {
            let q = self
                .observation
                .normalized_log_likelihood(self.loglik[i], nb);
            let q = if q.is_nan() {
                MIN_LOG_WEIGHT
            } else {
                q.clamp(MIN_LOG_WEIGHT, 700.0)
            };
            mean_q += libm::exp(self.particles.logw[i]) * q;
            terms.push(self.particles.logw[i] + q);
            self.fit.push(q);
        }
        let mut w_avg = log_sum_exp(&terms)
            .map_or(0.0, libm::exp)
            .clamp(0.0, 1.0e300);

        // 4. Weight, normalize; health; count control.
        let beta = if self.phase == Phase::Global {
            self.config.global_tempering
        } else {
            1.0
        };
        for (w, &l) in self.particles.logw.iter_mut().zip(&self.loglik) {
            *w += beta * l;
        }
        self.particles.normalize();
        let n_eff = self.particles.n_eff();
        let (best_fit, best_full) = match self.config.health {
            Health::OcclusionTolerant { margin, short_term } => {
                self.tolerant_best_fit(scan, &mount, margin, short_term)
            }
            Health::MeanLikelihood => (f64::NAN, f64::NAN),
        };
        let forgiven = best_fit - best_full;
        if forgiven > 0.0 {
            w_avg = (w_avg * libm::exp(forgiven.min(700.0))).clamp(0.0, 1.0e300);
        }
        if self.w_slow <= 0.0 {
            self.w_slow = w_avg;
            self.w_fast = w_avg;
        } else {
            self.w_slow += self.config.alpha_slow * (w_avg - self.w_slow);
            self.w_fast += self.config.alpha_fast * (w_avg - self.w_fast);
        }
        if let CountPolicy::Paper { converge_std } = self.config.count
            && self.phase == Phase::Global
            && (self.particles.len() > self.config.n_tracking || self.config.global_kld.is_some())
            && !self.modes_apart
            && self.particles.position_std() < converge_std
        {
            let mut keep = self.particles.indices_by_weight();
            keep.truncate(self.config.n_tracking);
            self.particles.select(&keep);
            self.particles.normalize();
            self.phase = Phase::Tracking;
            self.reset_regime();
            stats.shrunk = true;
        }

        // 5. Resampling with injection.
        let resample = !self.config.selective_resampling || n_eff < 0.5 * n as f64;
        let mut injected = 0;
        if resample {
            injected = self.resample()?;
        }
        timings.resample = t.elapsed();

        // 6. Lost detection (the averages restart after a shrink).
        if !stats.shrunk && self.below_global_set() && self.w_slow > 0.0 {
            if self.w_fast < self.config.lost_ratio * self.w_slow {
                self.lost_count += 1;
            } else {
                self.lost_count = 0;
            }
            self.lost = self.lost_count >= self.config.lost_updates;
        }
        self.since_update = Pose2::identity();
        self.force_update = stats.shrunk;

        let position_std = self.particles.position_std();
        stats.n_particles = self.particles.len();
        stats.n_eff = n_eff;
        stats.w_avg = w_avg;
        stats.w_slow = self.w_slow;
        stats.w_fast = self.w_fast;
        stats.injected = injected;
        stats.mean_log_likelihood = mean_q;
        stats.best_fit = best_fit;
        stats.valid_beams = nb;
        stats.resampled = resample;
        stats.position_std = position_std;
        stats.live_bins = self.live_bins;
        stats.converged = position_std < self.config.converge_std();
        stats.lost = self.lost;
        stats.phase = Some(self.phase);
        self.stats = stats.clone();
        timings.total = t0.elapsed();
        Ok(UpdateOutcome {
            updated: true,
            skipped: None,
            stats,
            timings,
        })
    }

    /// The occlusion-tolerant and the full fit of the heaviest particle (the
    /// first of equal weights), see [`Health::OcclusionTolerant`]; NaN when
    /// the model has no beam terms or no beam was used.
    fn tolerant_best_fit(
        &self,
        scan: &Scan,
        mount: &Pose2,
        margin: f64,
        short_term: f64,
    ) -> (f64, f64) {
        let Some(best) = self.particles.heaviest() else {
            return (f64::NAN, f64::NAN);
        };
        let mut terms = Vec::new();
        if !self
            .observation
            .beam_terms(&self.particles.pose(best), scan, mount, margin, &mut terms)
            || terms.is_empty()
        {
            return (f64::NAN, f64::NAN);
        }
        let (mut tolerant, mut full) = (0.0, 0.0);
        for b in &terms {
            full += b.term;
            tolerant += if b.see_through {
                b.term
            } else {
                b.term.max(short_term)
            };
        }
        let n = terms.len() as f64;
        (tolerant / n, full / n)
    }

    fn skipped(&self, reason: SkipReason, timings: Timings) -> UpdateOutcome {
        UpdateOutcome {
            updated: false,
            skipped: Some(reason),
            stats: self.stats.clone(),
            timings,
        }
    }

    /// Adds uniform free-space particles up to `n_global`. The belief becomes
    /// the mixture `(1 - e) * tracked + e * uniform` with
    /// `e = reexpand_uniform_mass`: the tracked particles share `1 - e` of the
    /// weight, the new ones `e`. A false alarm (the tracked cluster still
    /// fits as well as anything else) then converges straight back onto the
    /// tracked pose, while after a real kidnap the tracked particles' poor
    /// likelihood hands the weight to the new ones within a few updates.
    fn reexpand(&mut self) -> Result<(), MclError> {
        let old = self.particles.len();
        let extra = self.config.n_global - old;
        let poses = sample_free_space(self.free.as_ref(), extra, &mut self.rng)?;
        self.particles.set_uniform();
        let e = self.config.reexpand_uniform_mass.clamp(0.0, 1.0);
        if old > 0 && extra > 0 && e > 0.0 && e < 1.0 {
            let lw_old = libm::log((1.0 - e) / old as f64);
            let lw_new = libm::log(e / extra as f64);
            for w in self.particles.logw.iter_mut() {
                *w = lw_old;
            }
            for p in poses {
                self.particles.push(p, lw_new);
            }
        } else {
            for p in poses {
                self.particles.push(p, 0.0);
            }
            self.particles.set_uniform();
        }
        self.fresh_tail = 0;
        self.modes_apart = false;
        self.live_bins = 0;
        self.phase = Phase::Global;
        self.w_slow = 0.0;
        self.w_fast = 0.0;
        self.lost_count = 0;
        self.lost = false;
        Ok(())
    }

    /// Resamples the normalized set; returns the number of injected particles.
    fn resample(&mut self) -> Result<usize, MclError> {
        // The KLD bound of a bounded global search (the proportional part of
        // the draw).
        let kld = match (&self.config.count, &self.config.global_kld) {
            (CountPolicy::Kld(k), _) => {
                return self.resample_kld(&self.particles.weights(), &k.clone());
            }
            (CountPolicy::Paper { .. }, Some(k)) if self.phase == Phase::Global => {
                let k = k.clone();
                let n = self.kld_prefix(&self.particles.weights(), &k).len();
                Some((n, k.min_particles, k.max_particles))
            }
            _ => None,
        };
        let n_out = kld.map_or(self.particles.len(), |k| k.0);
        self.modes_apart = false;
        self.live_bins = 0;
        if let (Phase::Global, Some(floor)) = (self.phase, self.config.mode_floor) {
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
            let d = floored_resample_sized(
                &self.particles,
                &self.particles.logw,
                fit,
                size,
                &floor,
                self.resampler.as_ref(),
                &mut self.rng,
            );
            let n_out = d.indices.len() + n_inj;
            self.modes_apart = d.modes_apart;
            self.live_bins = d.live_bins;
            self.particles.select(&d.indices);
            self.particles.logw.copy_from_slice(&d.logw);
            let [sxy, syaw] = floor.roughen;
            if sxy > 0.0 || syaw > 0.0 {
                let p = &mut self.particles;
                for k in 0..p.len() {
                    p.x[k] += sxy * gaussian(&mut self.rng);
                    p.y[k] += sxy * gaussian(&mut self.rng);
                    p.yaw[k] = wrap_angle(p.yaw[k] + syaw * gaussian(&mut self.rng));
                }
            }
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
            return Ok(n_inj);
        }
        // (The floored draw above works from the log-weights.)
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

    /// KLD-sampling: a systematic sample of the maximum size is visited in a
    /// random order, and the prefix stops once it is as large as the KLD bound
    /// for the number of bins it occupies.
    fn resample_kld(&mut self, weights: &[f64], k: &KldConfig) -> Result<usize, MclError> {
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
    fn kld_prefix(&mut self, weights: &[f64], k: &KldConfig) -> Vec<usize> {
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
    fn below_global_set(&self) -> bool {
        let searching = self.phase == Phase::Global && self.config.global_kld.is_some();
        !searching && self.particles.len() < self.config.n_global
    }

    /// Augmented MCL: stochastic rounding of max(0, 1 - w_fast/w_slow) * n.
    fn injection_count(&mut self, n: usize) -> usize {
        if !self.config.inject_random || self.w_slow <= 0.0 {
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

    fn inject(&mut self, n: usize) -> Result<(), MclError> {
        if n == 0 {
            return Ok(());
        }
        for p in sample_free_space(self.free.as_ref(), n, &mut self.rng)? {
            self.particles.push(p, 0.0);
        }
        Ok(())
    }
}

/// Lower-triangular L with L L^T = m for a symmetric positive semi-definite
/// 3x3 matrix (zero pivots give zero columns). `None` if `m` is not
/// symmetric or has a negative direction.
pub fn cholesky_psd(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    let tol = 1e-12 * scale;
    if (m - m.transpose()).iter().any(|v| v.abs() > tol) {
        return None;
    }
    let mut l = Matrix3::zeros();
    for j in 0..3 {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d < -tol {
            return None;
        }
        if d <= tol {
            // Zero pivot: the rest of the column must vanish for PSD input.
            for i in j + 1..3 {
                let mut s = m[(i, j)];
                for k in 0..j {
                    s -= l[(i, k)] * l[(j, k)];
                }
                if s.abs() > 1e-6 * scale.sqrt().max(1.0) {
                    return None;
                }
            }
            continue;
        }
        let dj = libm::sqrt(d);
        l[(j, j)] = dj;
        for i in j + 1..3 {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / dj;
        }
    }
    Some(l)
}
