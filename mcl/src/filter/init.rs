//! Starting a particle regime: global and Gaussian initialization, re-expansion
//! when lost, and the Cholesky factor the Gaussian draw uses.

use nalgebra::{Matrix3, Vector3};

use super::{CountPolicy, Filter, Phase};
use crate::error::MclError;
use crate::free_space::sample_free_space;
use crate::particles::ParticleSet;
use crate::rng::gaussian;
use crate::{Pose2, wrap_angle};

impl Filter {
    /// Global initialization: `global_search.particles` particles uniform over free space,
    /// yaw uniform, equal weights. The next update runs the observation step
    /// whether or not the robot moved.
    pub fn init_global(&mut self) -> Result<(), MclError> {
        let n = match &self.config.count {
            CountPolicy::Kld(k) => k.max_particles,
            _ => self.config.global_search.particles,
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

    /// Tracking initialization: `tracking.particles` particles from a Gaussian around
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
                .tracking
                .particles
                .clamp(k.min_particles, k.max_particles),
            _ => self.config.tracking.particles,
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

    /// Starts a new particle-count regime (initialization, shrink): the
    /// regime state restarts and the next update runs whatever the motion.
    pub(super) fn reset_regime(&mut self) {
        self.restart_regime_state();
        self.since_update = Pose2::identity();
        self.force_update = true;
    }

    /// The state that belongs to one regime: fresh-injection tail, mode-floor
    /// findings, the likelihood averages and the lost test.
    fn restart_regime_state(&mut self) {
        self.fresh_tail = 0;
        self.modes_apart = false;
        self.live_bins = 0;
        self.w_slow = 0.0;
        self.w_fast = 0.0;
        self.lost_count = 0;
        self.lost = false;
    }

    /// Re-expands (see [`Filter::reexpand`]) when the filter is lost,
    /// re-expansion is on and the set is below the full global set; returns
    /// whether it did.
    pub(super) fn reexpand_if_lost(&mut self) -> Result<bool, MclError> {
        if self.lost && self.config.recovery.reexpand && self.below_global_set() {
            self.reexpand()?;
            return Ok(true);
        }
        Ok(false)
    }

    /// Adds uniform free-space particles up to `global_search.particles`. The belief becomes
    /// the mixture `(1 - e) * tracked + e * uniform` with
    /// `e = reexpand_uniform_mass`: the tracked particles share `1 - e` of the
    /// weight, the new ones `e`. A false alarm (the tracked cluster still
    /// fits as well as anything else) then converges straight back onto the
    /// tracked pose, while after a real kidnap the tracked particles' poor
    /// likelihood hands the weight to the new ones within a few updates.
    fn reexpand(&mut self) -> Result<(), MclError> {
        let old = self.particles.len();
        let extra = self.config.global_search.particles - old;
        let poses = sample_free_space(self.free.as_ref(), extra, &mut self.rng)?;
        self.particles.set_uniform();
        let e = self.config.recovery.reexpand_uniform_mass.clamp(0.0, 1.0);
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
        // A new regime, but the update gate stays as it is: this update
        // goes on to weigh the new set.
        self.phase = Phase::Global;
        self.restart_regime_state();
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
