//! The likelihood-field model on an occupancy grid, computed as nav2 AMCL's
//! `LikelihoodFieldModel` does (the AMCL baseline).
//!
//! For each used beam with end point e (map frame):
//! `pz = z_hit * exp(-d(e)^2 / (2 sigma_hit^2)) + z_rand / max_range`, where
//! `d(e)` is the distance to the nearest occupied cell, capped at
//! `max_dist` (also used off the map). AMCL does not multiply the `pz`: it
//! combines the beams ad hoc as `p = 1 + sum_beams pz^3` and multiplies the
//! particle weight by `p`. This model returns `ln p`.
//!
//! Beams: AMCL takes every `step`-th beam from the first, with
//! `step = max(1, (n - 1) / (max_beams - 1))` (integer division), and skips
//! readings that are NaN, below the scan's `range_min`, or at/above the max
//! range (the scan's `range_max`, and `max_range` if that is smaller).

use crate::Pose2;
use crate::error::MclError;
use crate::grid::{DistanceField, GridMap};
use crate::observation::{ObservationModel, per_pose_log_likelihoods};
use crate::particles::ParticleSet;
use crate::scan::{BeamEnds, Scan};

/// Parameters (nav2 AMCL defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct LikelihoodFieldConfig {
    /// Weight of the Gaussian hit part (nav2 `z_hit`).
    pub z_hit: f64,
    /// Weight of the uniform random part (nav2 `z_rand`).
    pub z_rand: f64,
    /// Standard deviation of the hit part, metres (nav2 `sigma_hit`).
    pub sigma_hit: f64,
    /// Maximum range, metres (nav2 `laser_max_range`, default 100).
    pub max_range: f64,
    /// Number of beams used (nav2 `max_beams`).
    pub max_beams: usize,
    /// Cap of the distance transform, metres (nav2 `laser_likelihood_max_dist`).
    pub max_dist: f64,
}

impl Default for LikelihoodFieldConfig {
    fn default() -> Self {
        Self {
            z_hit: 0.5,
            z_rand: 0.5,
            sigma_hit: 0.2,
            max_range: 100.0,
            max_beams: 60,
            max_dist: 2.0,
        }
    }
}

/// Likelihood-field observation model.
#[derive(Clone, Debug)]
pub struct LikelihoodField {
    config: LikelihoodFieldConfig,
    field: DistanceField,
    /// `pz^3` of every cell (f32), precomputed from the distance field.
    pz3: Vec<f32>,
    /// `pz^3` off the map (distance = max_dist).
    pz3_off: f64,
}

impl LikelihoodField {
    /// Precomputes the distance transform of `grid`.
    pub fn new(grid: &GridMap, config: LikelihoodFieldConfig) -> Result<Self, MclError> {
        if config.max_beams < 2 {
            return Err(MclError::InvalidConfig(format!(
                "likelihood field max_beams = {}; use at least 2 (AMCL default 60)",
                config.max_beams
            )));
        }
        let ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(ok(config.z_hit) && ok(config.z_rand) && config.z_hit + config.z_rand > 0.0) {
            return Err(MclError::InvalidConfig(
                "z_hit and z_rand must be >= 0 and not both 0".into(),
            ));
        }
        if !(config.sigma_hit.is_finite() && config.sigma_hit > 0.0) {
            return Err(MclError::InvalidConfig(
                "sigma_hit must be > 0 metres".into(),
            ));
        }
        if !(config.max_range.is_finite() && config.max_range > 0.0) {
            return Err(MclError::InvalidConfig(
                "max_range must be > 0 metres".into(),
            ));
        }
        let field = DistanceField::new(grid, config.max_dist)?;
        let pz3_of = |z: f64| {
            let pz = config.z_hit
                * libm::exp(-(z * z) / (2.0 * config.sigma_hit * config.sigma_hit))
                + config.z_rand / config.max_range;
            pz * pz * pz
        };
        let pz3 = field
            .dist
            .iter()
            .map(|&d| pz3_of(d as f64) as f32)
            .collect();
        let pz3_off = pz3_of(field.max_dist);
        Ok(Self {
            config,
            field,
            pz3,
            pz3_off,
        })
    }

    /// The precomputed distance field.
    pub fn field(&self) -> &DistanceField {
        &self.field
    }

    /// The parameters.
    pub fn config(&self) -> &LikelihoodFieldConfig {
        &self.config
    }

    /// Indices of the beams AMCL would use for a scan of `n` beams.
    pub fn beam_indices(&self, n: usize) -> Vec<usize> {
        if n == 0 {
            return Vec::new();
        }
        let step = ((n - 1) / (self.config.max_beams - 1)).max(1);
        (0..n).step_by(step).collect()
    }

    fn pz_max(&self) -> f64 {
        self.config.z_hit + self.config.z_rand / self.config.max_range
    }

    /// `ln p` for one map-frame pose given the beam end points (base_link).
    /// Per-cell `pz^3` comes from a table built at construction (stored as
    /// f32, relative rounding below 1e-7).
    fn log_lik_one(&self, pose: &Pose2, beams: &BeamEnds) -> f64 {
        let f = &self.field;
        let inv_res = 1.0 / f.resolution;
        let (width, height) = (f.width as f64, f.height as f64);
        let mut p = 1.0;
        for (ex, ey) in beams.in_map(pose) {
            // For non-negative values truncation is the floor.
            let fx = (ex - f.origin_x) * inv_res;
            let fy = (ey - f.origin_y) * inv_res;
            p += if fx >= 0.0 && fy >= 0.0 && fx < width && fy < height {
                self.pz3[fy as usize * f.width + fx as usize] as f64
            } else {
                self.pz3_off
            };
        }
        libm::log(p)
    }
}

impl ObservationModel for LikelihoodField {
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        let max_r = scan.range_max.min(self.config.max_range);
        let idx: Vec<usize> = self
            .beam_indices(scan.len())
            .into_iter()
            .filter(|&i| scan.ranges[i] < max_r)
            .collect();
        let beams = BeamEnds::from_scan(scan, &idx, mount);
        per_pose_log_likelihoods(particles, &beams, out, |pose| {
            self.log_lik_one(pose, &beams)
        })
    }

    /// `ln(mean_beams(pz^3) / pz_max^3)`: AMCL's `p - 1` is the sum of
    /// `pz^3`; dividing by the beam count and by the best possible value
    /// `pz_max^3` (`d = 0`) puts it in (0, 1].
    fn normalized_log_likelihood(&self, log_lik: f64, valid_beams: usize) -> f64 {
        if valid_beams == 0 {
            return 0.0;
        }
        let sum = libm::expm1(log_lik).max(f64::MIN_POSITIVE);
        let m = self.pz_max();
        libm::log(sum / valid_beams as f64) - 3.0 * libm::log(m)
    }

    fn name(&self) -> &str {
        "likelihood-field"
    }
}
