//! The localizer as the bench runs it: an `mcl::Filter` configured from a
//! small, serializable config, fed one scan (plus the odometry pose at its
//! stamp) at a time. Shared by `enmbench localize` (offline, from a log) and
//! the scenario runner (simulation in the loop).

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use mcl::enm::Enm;
use mcl::{
    DistanceFn, EnmFreeSpace, EnmObservation, Estimate, ExactObservation, Filter, FilterConfig,
    FnFreeSpace, FreeSpace, GridFreeSpace, GridMap, LikelihoodField, LikelihoodFieldConfig,
    ObservationModel, Phase, Pose2, Scan, UpdateStats,
};
use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::time::Instant;

use crate::logs::interpolate;

/// Which observation model the filter uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObservationKind {
    /// The ENM: SDF + PSDF at each beam end point (the paper's likelihood).
    Enm,
    /// AMCL-style likelihood field on an occupancy grid (nav2 defaults).
    LikelihoodField,
    /// Beam end points on the exact signed distance of the world (upper bound).
    Exact,
}

impl ObservationKind {
    /// Name as used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ObservationKind::Enm => "enm",
            ObservationKind::LikelihoodField => "likelihood-field",
            ObservationKind::Exact => "exact",
        }
    }
}

/// Localizer settings (the scenario files' `[localizer]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerConfig {
    /// Observation model.
    pub observation: ObservationKind,
    /// Particles for global localization.
    pub particles: usize,
    /// Particles kept after convergence.
    pub tracking_particles: usize,
    /// Beams per update (default: 128 for enm and exact, 60 for the likelihood field).
    pub beams: Option<usize>,
    /// Kidnap recovery: re-expansion to `particles` when the filter is lost
    /// (and random injection if `injection` is on).
    pub recovery: bool,
    /// Augmented-MCL random injection at every resampling (with `recovery`).
    /// Off by default: in rows of identical rooms, an injected particle that
    /// lands on a look-alike takes over the track before the lost test can
    /// start a global search (measured on `kidnap_similar_offices`).
    pub injection: bool,
    /// Lost when the fast average of the (occlusion-tolerant) likelihood
    /// falls below this share of the slow one for 10 updates.
    pub lost_ratio: f64,
    /// Exponent on the likelihood during global search (1 is the paper; see
    /// `mcl::GlobalSearch::tempering`).
    pub global_tempering: f64,
    /// Mode-preserving resampling during global search (see
    /// `mcl::ModeFloor`): every mode within e^-10 of the heaviest, or whose
    /// best particle fits the latest scan about as well as the best one,
    /// keeps particles (jittered by 3 cm and 0.86 deg), and the search
    /// shrinks to tracking only once one is left.
    pub mode_floor: bool,
    /// Start from this pose (x, y, yaw in the map frame) instead of a global search.
    pub initial_pose: Option<[f64; 3]>,
    /// Standard deviations of the initial Gaussian (metres, metres, radians).
    pub initial_std: [f64; 3],
    /// Undo the robot's motion during each LiDAR sweep (constant velocity from odometry).
    pub deskew: bool,
    /// Likelihood sharpness lambda of the enm and exact models (1/m).
    pub lambda: f64,
    /// Two-stage screening of hopeless particles in the enm model during
    /// global search (see `mcl::Screening`); false evaluates every particle
    /// on every beam.
    pub screening: bool,
    /// ENM, during global search: a beam whose end point lies in open space
    /// (SDF at 0.8 of the model's open-space plateau or more) costs the full
    /// truncation (see
    /// `mcl::EnmObservation::open_space`); false keeps the plain truncated
    /// cost.
    pub open_space: bool,
    /// During global search, bound the particle count of every resampling by
    /// KLD-sampling (between `tracking_particles` and `particles`; see
    /// `mcl::GlobalSearch::kld`): the first update weighs all
    /// `particles`, later ones only as many as the belief's spread needs.
    /// False keeps `particles` until the shrink to tracking (the paper).
    pub kld_search: bool,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        Self {
            observation: ObservationKind::Enm,
            particles: 80_000,
            tracking_particles: 1_000,
            beams: None,
            recovery: true,
            injection: false,
            lost_ratio: 0.3,
            global_tempering: 0.25,
            mode_floor: true,
            initial_pose: None,
            initial_std: [0.1, 0.1, 0.05],
            deskew: true,
            lambda: 20.0,
            screening: true,
            open_space: true,
            kld_search: true,
        }
    }
}

/// The exact geometry of a world, passed in as functions so that the
/// localizer does not depend on the simulator.
#[derive(Clone)]
pub struct ExactMap {
    /// Signed distance to the nearest surface, metres.
    pub distance: DistanceFn,
    /// Map-frame bounds [min_x, min_y, max_x, max_y], metres.
    pub bounds: [f64; 4],
    /// Free-space test for particle sampling.
    pub free: Arc<dyn Fn(f64, f64) -> bool + Send + Sync>,
}

/// The maps a localizer may use; the observation kind picks one.
#[derive(Clone, Default)]
pub struct MapInputs {
    pub enm: Option<Arc<Enm>>,
    pub grid: Option<GridMap>,
    pub exact: Option<ExactMap>,
}

/// Clearance of grid free-space samples from occupied cells, metres.
const GRID_FREE_CLEARANCE: f64 = 0.2;

/// One processed scan.
#[derive(Clone, Debug)]
pub struct Step {
    /// Whether the observation update ran (the robot moved enough).
    pub updated: bool,
    /// Wall time of the filter call, seconds.
    pub seconds: f64,
    /// Particles during the call.
    pub particles: usize,
    /// Phase before the call (global search or tracking).
    pub phase: Phase,
    /// Estimate after the call.
    pub estimate: Estimate,
    /// Filter statistics of the last update.
    pub stats: UpdateStats,
}

/// A configured filter plus the laser mount and sweep handling.
pub struct Localizer {
    filter: Filter,
    mount: Pose2,
    deskew: bool,
}

impl Localizer {
    /// Builds and initializes the filter. `mount` is base_link -> laser.
    pub fn new(cfg: &LocalizerConfig, maps: &MapInputs, mount: Pose2, seed: u64) -> Result<Self> {
        Self::new_with(cfg, maps, mount, seed, |_| {})
    }

    /// [`Localizer::new`] with the filter configuration that `cfg` gives
    /// changed by `edit` (for benchmarks, e.g. a fixed particle count).
    pub fn new_with(
        cfg: &LocalizerConfig,
        maps: &MapInputs,
        mount: Pose2,
        seed: u64,
        edit: impl FnOnce(&mut FilterConfig),
    ) -> Result<Self> {
        if cfg.particles == 0 || cfg.tracking_particles == 0 {
            bail!("particle counts must be at least 1");
        }
        let (obs, free): (Box<dyn ObservationModel>, Box<dyn FreeSpace>) = match cfg.observation {
            ObservationKind::Enm => {
                let enm = maps
                    .enm
                    .clone()
                    .context("the enm observation model needs a model (--model)")?;
                let mut o = EnmObservation::new(enm.clone())
                    .with_lambda(cfg.lambda)
                    .with_screening(cfg.screening.then(mcl::Screening::default));
                if !cfg.open_space {
                    o = o.with_open_space(None);
                }
                if let Some(b) = cfg.beams {
                    o = o.with_max_beams(b);
                }
                (Box::new(o), Box::new(EnmFreeSpace::new(enm)))
            }
            ObservationKind::LikelihoodField => {
                let grid = maps.grid.clone().context(
                    "the likelihood-field model needs an occupancy grid (--map, or /map in the bag)",
                )?;
                let mut lf = LikelihoodFieldConfig::default();
                if let Some(b) = cfg.beams {
                    lf.max_beams = b;
                }
                let obs = LikelihoodField::new(&grid, lf)?;
                (
                    Box::new(obs),
                    Box::new(GridFreeSpace::new(grid, GRID_FREE_CLEARANCE)?),
                )
            }
            ObservationKind::Exact => {
                let ex = maps
                    .exact
                    .clone()
                    .context("the exact observation model needs the world (--world)")?;
                let mut o = ExactObservation::new(ex.distance.clone()).with_lambda(cfg.lambda);
                if let Some(b) = cfg.beams {
                    o = o.with_max_beams(b);
                }
                (Box::new(o), Box::new(FnFreeSpace::new(ex.bounds, ex.free)))
            }
        };
        let mut fcfg = FilterConfig {
            n_global: cfg.particles,
            n_tracking: cfg.tracking_particles.min(cfg.particles),
            recovery: mcl::Recovery {
                inject_random: cfg.recovery && cfg.injection,
                reexpand: cfg.recovery,
                lost_ratio: cfg.lost_ratio,
                ..mcl::Recovery::default()
            },
            global_search: mcl::GlobalSearch {
                tempering: cfg.global_tempering,
                mode_floor: cfg.mode_floor.then(mcl::ModeFloor::default),
                kld: cfg.kld_search.then(|| mcl::KldConfig {
                    min_particles: cfg.tracking_particles.min(cfg.particles),
                    max_particles: cfg.particles,
                    ..mcl::KldConfig::default()
                }),
            },
            ..FilterConfig::default()
        };
        edit(&mut fcfg);
        let mut filter = Filter::new(fcfg, obs, free, seed)?;
        match cfg.initial_pose {
            Some([x, y, yaw]) => {
                let s = cfg.initial_std;
                let cov = Matrix3::from_diagonal(&nalgebra::Vector3::new(
                    s[0] * s[0],
                    s[1] * s[1],
                    s[2] * s[2],
                ));
                filter.init_gaussian(Pose2::new(x, y, yaw), cov)?;
            }
            None => filter.init_global()?,
        }
        Ok(Self {
            filter,
            mount,
            deskew: cfg.deskew,
        })
    }

    /// The filter (particles, statistics).
    pub fn filter(&self) -> &Filter {
        &self.filter
    }

    /// Processes one scan. `odom` is base_link in the odom frame at the scan
    /// stamp (the first beam); `sweep_motion` is the base motion from the
    /// first to the last beam, in the base frame at the first beam (None: no
    /// de-skew).
    pub fn step(
        &mut self,
        scan: &ScanData<'_>,
        odom: Pose2,
        sweep_motion: Option<Pose2>,
    ) -> Result<Step> {
        let motion = if self.deskew { sweep_motion } else { None };
        let scan = deskewed_scan(scan, &self.mount, motion)?;
        let phase = self.filter.phase();
        let particles = self.filter.len();
        let t = Instant::now();
        let out = self.filter.update(odom, &scan, self.mount)?;
        let estimate = self.filter.estimate();
        Ok(Step {
            updated: out.updated,
            seconds: t.elapsed().as_secs_f64(),
            particles,
            phase,
            estimate,
            stats: out.stats,
        })
    }
}

/// The fields of a LaserScan the localizer needs (ROS conventions).
#[derive(Clone, Copy, Debug)]
pub struct ScanData<'a> {
    pub angle_min: f32,
    pub angle_increment: f32,
    pub range_min: f32,
    pub range_max: f32,
    pub ranges: &'a [f32],
}

impl<'a> From<&'a logio::LaserScan> for ScanData<'a> {
    fn from(s: &'a logio::LaserScan) -> Self {
        Self {
            angle_min: s.angle_min,
            angle_increment: s.angle_increment,
            range_min: s.range_min,
            range_max: s.range_max,
            ranges: &s.ranges,
        }
    }
}

impl<'a> From<&'a sim::LaserScan> for ScanData<'a> {
    fn from(s: &'a sim::LaserScan) -> Self {
        Self {
            angle_min: s.angle_min,
            angle_increment: s.angle_increment,
            range_min: s.range_min,
            range_max: s.range_max,
            ranges: &s.ranges,
        }
    }
}

/// Builds the filter's scan. With `sweep_motion`, each beam end point is
/// moved into the laser frame at the first beam: beam i was taken after the
/// base moved by the fraction i / (n - 1) of `sweep_motion` (constant
/// velocity during the sweep).
pub fn deskewed_scan(s: &ScanData<'_>, mount: &Pose2, sweep_motion: Option<Pose2>) -> Result<Scan> {
    let n = s.ranges.len();
    let Some(motion) = sweep_motion.filter(|_| n > 1) else {
        return Ok(Scan::from_laser_scan(
            s.ranges,
            s.angle_min as f64,
            s.angle_increment as f64,
            s.range_min as f64,
            s.range_max as f64,
        )?);
    };
    let inv_mount = mount.inverse();
    let mut ranges = Vec::with_capacity(n);
    let mut angles = Vec::with_capacity(n);
    for (i, &r) in s.ranges.iter().enumerate() {
        let a = s.angle_min as f64 + i as f64 * s.angle_increment as f64;
        let r = r as f64;
        if !(r.is_finite() && r > 0.0) {
            ranges.push(r);
            angles.push(a);
            continue;
        }
        let f = i as f64 / (n - 1) as f64;
        let base_i = interpolate(&Pose2::identity(), &motion, f);
        // laser_0 <- base_0 <- base_i <- laser_i
        let to_first = inv_mount.compose(&base_i).compose(mount);
        let (px, py) = to_first.transform_point(r * libm::cos(a), r * libm::sin(a));
        ranges.push(px.hypot(py));
        angles.push(libm::atan2(py, px));
    }
    Ok(Scan::new(
        ranges,
        angles,
        s.range_min as f64,
        s.range_max as f64,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deskew_moves_end_points_into_the_first_beam_frame() {
        // Base turns by 0.2 rad during the sweep; the laser sits 0.3 m ahead.
        let mount = Pose2::new(0.3, 0.0, 0.0);
        let motion = Pose2::new(0.0, 0.0, 0.2);
        let ranges = [2.0f32, 2.0, 2.0];
        let s = ScanData {
            angle_min: -0.5,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 30.0,
            ranges: &ranges,
        };
        let scan = deskewed_scan(&s, &mount, Some(motion)).unwrap();
        // By hand for the last beam: base rotated 0.2; laser at (0.3cos0.2, 0.3sin0.2),
        // beam direction 0.5 + 0.2 in base_0, end point in base_0 coordinates:
        let (c, sn) = (0.2f64.cos(), 0.2f64.sin());
        let ex = 0.3 * c + 2.0 * (0.7f64).cos();
        let ey = 0.3 * sn + 2.0 * (0.7f64).sin();
        // In laser_0: subtract the mount.
        let (lx, ly) = (ex - 0.3, ey);
        assert!((scan.ranges[2] - lx.hypot(ly)).abs() < 1e-12);
        assert!((scan.angles[2] - ly.atan2(lx)).abs() < 1e-12);
        // The first beam is unchanged.
        assert!((scan.ranges[0] - 2.0).abs() < 1e-12 && (scan.angles[0] + 0.5).abs() < 1e-12);
        // Without motion nothing changes.
        let plain = deskewed_scan(&s, &mount, None).unwrap();
        assert_eq!(plain.angles[2], 0.5);
    }
}
