//! The filter's settings and their validation.

use crate::error::MclError;
use crate::estimate::{EstimateConfig, EstimatorKind};
use crate::motion::{OdometryMotionModel, PaperMotionModel};
use crate::resample::ModeFloor;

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
    /// The paper's rule (default): global initialization with `global_search.particles`;
    /// once the unweighted position std of the set (sqrt(var_x + var_y)) is
    /// below `converge_std` metres, keep the `tracking.particles` heaviest particles.
    Paper {
        /// Convergence threshold, metres (paper: 0.3).
        converge_std: f64,
    },
    /// KLD-sampling: the count after each resampling adapts to the spread.
    Kld(KldConfig),
    /// The count never changes (`global_search.particles` after `init_global`, `tracking.particles`
    /// after `init_gaussian`), except by re-expansion.
    Fixed,
}

impl Default for CountPolicy {
    fn default() -> Self {
        Self::Paper { converge_std: 0.3 }
    }
}

/// Filter parameters. [`FilterConfig::default`] is the bench's filter
/// ([`FilterConfig::bench`]): the paper (DESIGN §4) plus augmented MCL,
/// re-expansion and the clustered estimate. The settings of each phase are
/// in [`Tracking`] and [`GlobalSearch`] (the filter picks them by its phase
/// in one place), kidnap recovery in [`Recovery`].
#[derive(Clone, Debug, PartialEq)]
pub struct FilterConfig {
    /// Motion model.
    pub motion: MotionKind,
    /// Particle-count control.
    pub count: CountPolicy,
    /// Resample only when N_eff < N/2 (off by default: the paper resamples at
    /// every update).
    pub selective_resampling: bool,
    /// What holds while the filter tracks ([`Phase::Tracking`](super::Phase::Tracking)).
    pub tracking: Tracking,
    /// What changes while the filter searches globally ([`Phase::Global`](super::Phase::Global)).
    pub global_search: GlobalSearch,
    /// Kidnap recovery: the likelihood averages, random injection,
    /// re-expansion and the lost test.
    pub recovery: Recovery,
    /// Pose estimator.
    pub estimate: EstimateConfig,
}

/// Settings of the tracking phase. Its update gate is also the global
/// search's unless the search has its own ([`GlobalSearch::update_gate`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Tracking {
    /// Particles while tracking (paper: 1,000).
    pub particles: usize,
    /// Observation update only after the robot moved more than this since
    /// the last update (paper: 0.01 m or 1 deg).
    pub update_gate: UpdateGate,
}

impl Default for Tracking {
    /// The paper's: 1,000 particles, 0.01 m or 1 deg.
    fn default() -> Self {
        Self {
            particles: 1_000,
            update_gate: UpdateGate {
                distance: 0.01,
                angle: 1f64.to_radians(),
            },
        }
    }
}

/// Settings that apply only during global search (the filter applies them
/// by its phase in one place). The default is the paper's plain search.
#[derive(Clone, Debug, PartialEq)]
pub struct GlobalSearch {
    /// Particles of a global initialization and of a re-expansion (paper:
    /// 80,000).
    pub particles: usize,
    /// Exponent on the likelihood while the filter is in the global phase
    /// (1 is the paper; 0 < beta <= 1). A sharp likelihood (the ENM's
    /// lambda = 20) gives all the weight of the first update to whichever
    /// particle happened to land closest to a matching pose, which in a row
    /// of identical rooms is as likely a look-alike as the truth; tempering
    /// keeps the look-alikes alive until the scans tell them apart.
    pub tempering: f64,
    /// Keep every plausible mode of a global search populated (see
    /// [`ModeFloor`], which also holds the roughening of its draw); `None`
    /// (the default) is plain resampling.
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
    /// live bins`. `None` (the default, the paper) keeps `global_search.particles` until
    /// the shrink to tracking.
    pub kld: Option<KldConfig>,
    /// The observation-update gate while the search is open, in place of
    /// the tracking gate ([`Tracking::update_gate`], see [`UpdateGate`]);
    /// `None` (the default, the paper) keeps the tracking gate.
    /// The motion is applied at every scan either way.
    pub update_gate: Option<UpdateGate>,
}

/// An observation-update gate: the observation step runs once the robot
/// has moved more than `distance` metres or turned more than `angle`
/// radians since the last one.
///
/// During a global search, scans taken a centimetre apart see the same
/// walls from almost the same place: weighing every one of them costs a
/// full update of the whole set each time, and with a tempered likelihood
/// they add little that the next scan a few centimetres on would not.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateGate {
    /// Metres of travel.
    pub distance: f64,
    /// Radians of turn.
    pub angle: f64,
}

impl Default for GlobalSearch {
    /// The paper's: 80,000 particles, no tempering, plain resampling, no
    /// count bound, the tracking gate.
    fn default() -> Self {
        Self {
            particles: 80_000,
            tempering: 1.0,
            mode_floor: None,
            kld: None,
            update_gate: None,
        }
    }
}

/// Kidnap recovery (augmented MCL, Probabilistic Robotics 8.3.3, plus
/// re-expansion). The default is the bench's: both on.
#[derive(Clone, Debug, PartialEq)]
pub struct Recovery {
    /// Rate of the slow average of the likelihood (Probabilistic Robotics
    /// 8.3.3, 0 < alpha_slow << alpha_fast).
    pub alpha_slow: f64,
    /// Rate of the fast average.
    pub alpha_fast: f64,
    /// What drives `w_slow`/`w_fast` and the lost test (see [`Health`]).
    pub health: Health,
    /// Augmented MCL: at resampling, replace a fraction
    /// max(0, 1 - w_fast / w_slow) of the particles by random free-space ones.
    pub inject_random: bool,
    /// Re-expand to `global_search.particles` particles (uniform over free space) when the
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
}

impl Default for Recovery {
    /// Injection and re-expansion on; alphas 0.001 / 0.1; lost below 0.1 of
    /// `w_slow` for 10 updates; half the weight to the new particles of a
    /// re-expansion; occlusion-tolerant health.
    fn default() -> Self {
        Self {
            alpha_slow: 0.001,
            alpha_fast: 0.1,
            health: Health::default(),
            inject_random: true,
            reexpand: true,
            lost_ratio: 0.1,
            lost_updates: 10,
            reexpand_uniform_mass: 0.5,
        }
    }
}

impl Recovery {
    /// No injection and no re-expansion (the paper; nav2's
    /// `recovery_alpha_slow = recovery_alpha_fast = 0`); the rest as the
    /// default, so the averages and the lost flag are still reported.
    pub fn off() -> Self {
        Self {
            inject_random: false,
            reexpand: false,
            ..Self::default()
        }
    }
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
    /// [`FilterConfig::bench`].
    fn default() -> Self {
        Self::bench()
    }
}

impl FilterConfig {
    /// The bench's filter (the default): the paper's counts, motion model,
    /// update gate and plain global search, plus kidnap recovery
    /// ([`Recovery::default`]) and the clustered estimate.
    pub fn bench() -> Self {
        Self {
            motion: MotionKind::default(),
            count: CountPolicy::default(),
            selective_resampling: false,
            tracking: Tracking::default(),
            global_search: GlobalSearch::default(),
            recovery: Recovery::default(),
            estimate: EstimateConfig::default(),
        }
    }

    /// The publication's filter (DESIGN §4): 80,000 particles, the best
    /// 1,000 kept once the position std is below 0.3 m, the `sqrt(C |u|)`
    /// motion model, updates past 0.01 m or 1 deg, systematic resampling at
    /// every update, no tempering, no mode floor, no KLD bound, no recovery
    /// (the textbook's mean likelihood still feeds the reported averages),
    /// and the mean of the best 80 % of the particles as the estimate.
    pub fn paper() -> Self {
        Self {
            recovery: Recovery {
                health: Health::MeanLikelihood,
                ..Recovery::off()
            },
            estimate: EstimateConfig {
                kind: EstimatorKind::BestFraction(0.8),
                ..EstimateConfig::default()
            },
            ..Self::bench()
        }
    }

    /// The likelihood-field baseline as the bench runs it (nav2 AMCL's
    /// behaviour where it differs from the bench's filter): recovery off
    /// (nav2's alphas are 0), the untempered likelihood and plain resampling
    /// during global search, whose count KLD-sampling bounds between the
    /// tracking and the global count (as nav2's `pf_err` 0.05, `pf_z`
    /// 0.99). The lost test reports at 0.3 of `w_slow`. Motion model, update
    /// gate and estimate stay the bench's.
    pub fn nav2_amcl() -> Self {
        let bench = Self::bench();
        Self {
            global_search: GlobalSearch {
                kld: Some(KldConfig {
                    min_particles: bench.tracking.particles,
                    max_particles: bench.global_search.particles,
                    ..KldConfig::default()
                }),
                ..bench.global_search.clone()
            },
            recovery: Recovery {
                lost_ratio: 0.3,
                ..Recovery::off()
            },
            ..bench
        }
    }

    /// These settings with `global` particles for a global search and
    /// `tracking` while tracking.
    pub fn with_particles(mut self, global: usize, tracking: usize) -> Self {
        self.global_search.particles = global;
        self.tracking.particles = tracking;
        self
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), MclError> {
        let bad = |m: String| Err(MclError::InvalidConfig(m));
        if self.global_search.particles == 0 || self.tracking.particles == 0 {
            return bad("the global and the tracking particle counts must be at least 1".into());
        }
        let g = &self.tracking.update_gate;
        if !(g.distance >= 0.0 && g.angle >= 0.0) {
            return bad(format!(
                "tracking update gate: {} m and {} rad must be >= 0",
                g.distance, g.angle
            ));
        }
        let rate = |a: f64| a > 0.0 && a <= 1.0;
        if !(rate(self.recovery.alpha_slow) && rate(self.recovery.alpha_fast)) {
            return bad(format!(
                "alpha_slow {} and alpha_fast {} must be in (0, 1] (e.g. 0.001 and 0.1)",
                self.recovery.alpha_slow, self.recovery.alpha_fast
            ));
        }
        if !(self.recovery.lost_ratio >= 0.0 && self.recovery.lost_ratio <= 1.0) {
            return bad(format!(
                "lost_ratio {} must be in [0, 1]",
                self.recovery.lost_ratio
            ));
        }
        if let Health::OcclusionTolerant { margin, short_term } = self.recovery.health
            && !(margin >= 0.0 && margin.is_finite() && short_term <= 0.0)
        {
            return bad(format!(
                "occlusion-tolerant health: margin {margin} must be >= 0 metres and \
                 short_term {short_term} <= 0"
            ));
        }
        if let Some(g) = &self.global_search.update_gate
            && !(g.distance >= 0.0
                && g.distance.is_finite()
                && g.angle >= 0.0
                && g.angle.is_finite())
        {
            return bad(format!(
                "global update gate: {} m and {} rad must be finite and >= 0",
                g.distance, g.angle
            ));
        }
        if !(self.global_search.tempering > 0.0 && self.global_search.tempering <= 1.0) {
            return bad(format!(
                "global_tempering {} must be in (0, 1]",
                self.global_search.tempering
            ));
        }
        if let Some(m) = &self.global_search.mode_floor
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
        if let Some(k) = &self.global_search.kld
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

    pub(super) fn converge_std(&self) -> f64 {
        match &self.count {
            CountPolicy::Paper { converge_std } => *converge_std,
            _ => 0.3,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_filter_is_the_default() {
        assert_eq!(FilterConfig::default(), FilterConfig::bench());
        let b = FilterConfig::bench();
        assert!(b.recovery.inject_random && b.recovery.reexpand);
        assert_eq!(b.global_search, GlobalSearch::default());
        assert_eq!(b.estimate.kind, EstimatorKind::Clustered);
    }

    #[test]
    fn the_paper_filter_is_what_design_section_4_says() {
        let p = FilterConfig::paper();
        assert!(p.validate().is_ok());
        assert_eq!(
            (p.global_search.particles, p.tracking.particles),
            (80_000, 1_000)
        );
        assert_eq!(p.count, CountPolicy::Paper { converge_std: 0.3 });
        assert_eq!(p.motion, MotionKind::Paper(PaperMotionModel::default()));
        assert_eq!(p.tracking.update_gate.distance, 0.01);
        assert_eq!(p.tracking.update_gate.angle, 1f64.to_radians());
        assert!(!p.selective_resampling);
        // No tempering, mode floor or KLD bound; no recovery.
        assert_eq!(p.global_search.tempering, 1.0);
        assert_eq!(p.global_search.mode_floor, None);
        assert_eq!(p.global_search.kld, None);
        assert!(!p.recovery.inject_random && !p.recovery.reexpand);
        assert_eq!(p.recovery.health, Health::MeanLikelihood);
        // The mean of the best 80 % of the particles.
        assert_eq!(p.estimate.kind, EstimatorKind::BestFraction(0.8));
    }

    #[test]
    fn the_nav2_amcl_filter_has_recovery_off_and_a_plain_kld_bounded_search() {
        let n = FilterConfig::nav2_amcl();
        assert!(n.validate().is_ok());
        assert!(!n.recovery.inject_random && !n.recovery.reexpand);
        assert_eq!(n.recovery.lost_ratio, 0.3);
        assert_eq!(n.global_search.tempering, 1.0);
        assert_eq!(n.global_search.mode_floor, None);
        let k = n.global_search.kld.clone().unwrap();
        assert_eq!((k.min_particles, k.max_particles), (1_000, 80_000));
        assert_eq!((k.epsilon, k.z), (0.05, 2.326));
        // Everything else is the bench's filter.
        assert_eq!(
            FilterConfig {
                global_search: GlobalSearch::default(),
                recovery: Recovery {
                    lost_ratio: 0.1,
                    inject_random: true,
                    reexpand: true,
                    ..n.recovery.clone()
                },
                ..n
            },
            FilterConfig::bench()
        );
    }
}
