//! One call of [`Filter::update`], step by step: predict, weigh, health,
//! count control, resample, statistics.

use std::time::{Duration, Instant};

use super::{CountPolicy, Filter, Phase, SkipReason, Timings, UpdateOutcome, UpdateStats};
use crate::Pose2;
use crate::error::MclError;
use crate::motion::apply_motion;
use crate::particles::log_sum_exp;
use crate::scan::Scan;

/// What weighing one scan gave (the health step corrects `w_avg` and sets
/// `best_fit`).
pub(super) struct Weighing {
    /// Beams the observation model used.
    pub valid_beams: usize,
    /// Particles weighed.
    pub n: usize,
    /// Effective sample size after weighting, before count control.
    pub n_eff: f64,
    /// Average likelihood of the scan on the normalized scale, in [0, 1e300].
    pub w_avg: f64,
    /// Weighted mean of the normalized per-particle log-likelihood.
    pub mean_q: f64,
    /// Occlusion-tolerant fit of the heaviest particle (NaN if none).
    pub best_fit: f64,
    /// The exponent the log-likelihoods were weighed with (tempering).
    pub beta: f64,
}

impl Filter {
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
        self.check_update_inputs(&odom, scan, &mount)?;
        // 1. Predict: the motion always; the rest only past the update gate.
        let mut timings = Timings {
            motion: self.predict(odom),
            ..Timings::default()
        };
        if !(self.moved_enough() || self.force_update) {
            timings.total = t0.elapsed();
            return Ok(self.skipped(SkipReason::NotMoved, timings));
        }
        let mut stats = UpdateStats::default();
        let t = Instant::now();
        stats.reexpanded = self.reexpand_if_lost()?;
        // 2. Weigh: observation, sanitized log-likelihoods, tempering.
        let valid_beams = self.observe(scan, &mount);
        timings.observation = t.elapsed();
        if valid_beams == 0 {
            timings.total = t0.elapsed();
            return Ok(self.skipped(SkipReason::NoValidBeams, timings));
        }
        let t = Instant::now();
        let mut w = self.weigh(valid_beams);
        // 3. Health: w_slow / w_fast with the occlusion tolerance.
        self.update_averages(scan, &mount, &mut w);
        // 4. Count control: shrink to tracking once converged.
        stats.shrunk = self.shrink_if_converged();
        // 5. Resample, with injection and the mode floor.
        stats.resampled = !self.config.selective_resampling || w.n_eff < 0.5 * w.n as f64;
        if stats.resampled {
            let binned = self.refine_failing_modes(scan, &mount, w.beta, w.valid_beams);
            stats.injected = self.resample(binned)?;
        }
        timings.resample = t.elapsed();
        // 3b. Health: the lost test (the averages restart after a shrink).
        if !stats.shrunk {
            self.lost_test();
        }
        self.since_update = Pose2::identity();
        self.force_update = stats.shrunk;
        // 6. Statistics (the estimate is [`Filter::estimate`]).
        let stats = self.finish_stats(stats, &w);
        timings.total = t0.elapsed();
        Ok(UpdateOutcome {
            updated: true,
            skipped: None,
            stats,
            timings,
        })
    }

    /// Errors for an empty filter, non-finite poses or a malformed scan.
    fn check_update_inputs(
        &self,
        odom: &Pose2,
        scan: &Scan,
        mount: &Pose2,
    ) -> Result<(), MclError> {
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
        Ok(())
    }

    /// Moves the particles by the odometry since the previous call (`odom`
    /// in the `odom` frame); returns the time the motion model took.
    fn predict(&mut self, odom: Pose2) -> Duration {
        let u = match self.last_odom {
            Some(prev) => prev.between(&odom),
            None => Pose2::identity(),
        };
        self.last_odom = Some(odom);
        if u == Pose2::identity() {
            return Duration::ZERO;
        }
        let t = Instant::now();
        apply_motion(self.motion.as_ref(), &u, &mut self.particles, &mut self.rng);
        let took = t.elapsed();
        self.since_update = self.since_update.compose(&u);
        took
    }

    /// The update gate of the phase: the robot moved more than its
    /// distance or turned more than its angle since the last observation
    /// step (the tracking gate, or during global search the search's
    /// [`UpdateGate`](super::UpdateGate) when it has one).
    fn moved_enough(&self) -> bool {
        let gate = self
            .search()
            .and_then(|s| s.update_gate)
            .unwrap_or(self.config.tracking.update_gate);
        libm::hypot(self.since_update.x, self.since_update.y) > gate.distance
            || self.since_update.yaw.abs() > gate.angle
    }

    /// The model's log-likelihoods of the scan into `loglik` (the global
    /// search's likelihood during it); returns the beams used. Once a scan
    /// has weighed them, injected particles count in the estimate.
    pub(super) fn observe(&mut self, scan: &Scan, mount: &Pose2) -> usize {
        self.loglik.resize(self.particles.len(), 0.0);
        let nb = if self.search().is_some() {
            self.observation
                .log_likelihoods_global(&self.particles, scan, mount, &mut self.loglik)
        } else {
            self.observation
                .log_likelihoods(&self.particles, scan, mount, &mut self.loglik)
        };
        if nb > 0 {
            self.fresh_tail = 0;
        }
        nb
    }

    /// Weighs the particles by the scan's log-likelihoods: NaN counts as
    /// impossible and +inf as the largest finite value; `logw += beta * l`
    /// (tempering), then normalization.
    pub(super) fn weigh(&mut self, valid_beams: usize) -> Weighing {
        for l in self.loglik.iter_mut() {
            if l.is_nan() {
                *l = f64::NEG_INFINITY;
            } else if *l == f64::INFINITY {
                *l = f64::MAX;
            }
        }
        let n = self.particles.len();
        let (w_avg, mean_q) = self.normalized_average(valid_beams);
        let beta = self.tempering();
        for (w, &l) in self.particles.logw.iter_mut().zip(&self.loglik) {
            *w += beta * l;
        }
        self.particles.normalize();
        Weighing {
            valid_beams,
            n,
            n_eff: self.particles.n_eff(),
            w_avg,
            mean_q,
            best_fit: f64::NAN,
            beta,
        }
    }

    /// `w_avg = sum_i w_i exp(q_i)` over the prior weights, with `q_i` each
    /// particle's normalized log-likelihood (kept in `fit` for the mode
    /// floor), and the weighted mean of `q_i`.
    fn normalized_average(&mut self, valid_beams: usize) -> (f64, f64) {
        let n = self.particles.len();
        let mut terms = Vec::with_capacity(n);
        let mut mean_q = 0.0;
        let weights = self.particles.weights();
        self.fit.clear();
        let prior = self.particles.logw.iter().zip(&weights);
        let fits: Vec<f64> = self.loglik[..n]
            .iter()
            .map(|&l| self.fit_of(l, valid_beams))
            .collect();
        for (q, (&logw, &w)) in fits.into_iter().zip(prior) {
            mean_q += w * q;
            terms.push(logw + q);
            self.fit.push(q);
        }
        let w_avg = log_sum_exp(&terms)
            .map_or(0.0, libm::exp)
            .clamp(0.0, 1.0e300);
        (w_avg, mean_q)
    }

    /// The exponent on the likelihood: 1 while tracking; during global
    /// search [`GlobalSearch::tempering`](super::GlobalSearch::tempering)
    /// per tracking gate of motion since the last update when the search
    /// has its own [`UpdateGate`](super::UpdateGate) (between the tempering
    /// and 1), so that a sparser search weighs as much evidence per metre
    /// travelled.
    fn tempering(&self) -> f64 {
        let Some(s) = self.search() else {
            return 1.0;
        };
        if s.update_gate.is_none() {
            return s.tempering;
        }
        let ratio = |moved: f64, gate: f64| {
            if gate > 0.0 {
                moved / gate
            } else {
                f64::INFINITY
            }
        };
        let gates = ratio(
            libm::hypot(self.since_update.x, self.since_update.y),
            self.config.tracking.update_gate.distance,
        )
        .max(ratio(
            self.since_update.yaw.abs(),
            self.config.tracking.update_gate.angle,
        ));
        (s.tempering * gates).clamp(s.tempering, 1.0)
    }

    /// The paper's count rule: once the global set's unweighted position
    /// std is below `converge_std` (and no mode lies apart), keep the
    /// `tracking.particles` heaviest particles. Returns whether it shrank.
    fn shrink_if_converged(&mut self) -> bool {
        if let CountPolicy::Paper { converge_std } = self.config.count
            && let Some(search) = self.search()
            && (self.particles.len() > self.config.tracking.particles || search.kld.is_some())
            && !self.modes_apart
            && self.particles.position_std() < converge_std
        {
            let mut keep = self.particles.indices_by_weight();
            keep.truncate(self.config.tracking.particles);
            self.particles.select(&keep);
            self.particles.normalize();
            self.phase = Phase::Tracking;
            self.reset_regime();
            return true;
        }
        false
    }

    /// Fills the rest of `stats` from the filter's state and `w`, and keeps
    /// a copy as [`Filter::stats`].
    fn finish_stats(&mut self, mut stats: UpdateStats, w: &Weighing) -> UpdateStats {
        let position_std = self.particles.position_std();
        stats.n_particles = self.particles.len();
        stats.n_eff = w.n_eff;
        stats.w_avg = w.w_avg;
        stats.w_slow = self.w_slow;
        stats.w_fast = self.w_fast;
        stats.mean_log_likelihood = w.mean_q;
        stats.best_fit = w.best_fit;
        stats.valid_beams = w.valid_beams;
        stats.position_std = position_std;
        stats.live_bins = self.live_bins;
        stats.converged = position_std < self.config.converge_std();
        stats.lost = self.lost;
        stats.phase = Some(self.phase);
        self.stats = stats.clone();
        stats
    }

    fn skipped(&self, reason: SkipReason, timings: Timings) -> UpdateOutcome {
        UpdateOutcome {
            updated: false,
            skipped: Some(reason),
            stats: self.stats.clone(),
            timings,
        }
    }
}
