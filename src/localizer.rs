//! The localizer as the bench runs it: an `mcl::Filter` configured from a
//! small, serializable config, fed one scan (plus the odometry pose at its
//! stamp) at a time. Shared by `enmbench localize` (offline, from a log) and
//! the scenario runner (simulation in the loop).

use anyhow::{Context, Result, bail};
use clap::ValueEnum;
use mcl::enm::{BakeConfig, BakedEnm, Enm};
use mcl::{
    DistanceFn, EnmFreeSpace, EnmObservation, Estimate, ExactObservation, Filter, FilterConfig,
    FnFreeSpace, FreeSpace, GridFreeSpace, GridMap, LikelihoodField, LikelihoodFieldConfig,
    ObservationModel, Phase, Pose2, Scan, UpdateStats,
};
use nalgebra::Matrix3;
use planar::LaserScan;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};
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

/// A named set of localizer settings: the filter it builds on
/// (`mcl::FilterConfig::bench`, `paper` or `nav2_amcl`) and the defaults of
/// the other keys ([`LocalizerConfig::preset`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// The bench's localizer (the default): ENM, recovery, tempered global
    /// search with the mode floor and a KLD bound.
    #[default]
    Bench,
    /// The publication's localizer (DESIGN §4).
    Paper,
    /// The likelihood-field baseline: nav2 AMCL's behaviour.
    Nav2Amcl,
}

impl Preset {
    /// Whether this is the default preset (left out when serialized, so
    /// configs without one write as before).
    pub fn is_bench(&self) -> bool {
        *self == Preset::Bench
    }

    /// The filter configuration that the localizer's keys are applied to.
    pub fn filter(self) -> FilterConfig {
        match self {
            Preset::Bench => FilterConfig::bench(),
            Preset::Paper => FilterConfig::paper(),
            Preset::Nav2Amcl => FilterConfig::nav2_amcl(),
        }
    }
}

/// Localizer settings (the scenario files' `[localizer]` table).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerConfig {
    /// The named settings this configuration starts from (see [`Preset`]);
    /// in a scenario file, the keys it sets override the preset's.
    #[serde(skip_serializing_if = "Preset::is_bench")]
    pub preset: Preset,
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
    /// During global search, spread the tempering over travel: the whole
    /// set is weighed once per `1 / global_tempering` update gates (at 0.25:
    /// after 4 cm or 4 deg instead of 1 cm or 1 deg), each time with the
    /// likelihood untempered; the first update keeps the tempering (see
    /// `mcl::UpdateGate`). The evidence weighed per metre travelled stays
    /// that of a tempered update at every gate, for a quarter of the
    /// updates. False weighs every gate, tempered (as before).
    pub sparse_search: bool,
    /// ENM: query the network tabulated once as a cache (`enm::BakedEnm`
    /// with its default lattice: 5 cm nodes at the paper's 0.1 m grid, 32
    /// directions in half precision) instead of the network itself. False queries the network
    /// (the paper).
    pub baked_map: bool,
}

impl Default for LocalizerConfig {
    /// [`LocalizerConfig::bench`].
    fn default() -> Self {
        Self::bench()
    }
}

impl LocalizerConfig {
    /// The settings of `preset`.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Bench => Self::bench(),
            Preset::Paper => Self::paper(),
            Preset::Nav2Amcl => Self::nav2_amcl(),
        }
    }

    /// The publication's localizer (DESIGN §4) on `mcl::FilterConfig::paper`:
    /// the ENM with lambda 20 and 128 beams, 80,000 particles then 1,000, no
    /// recovery, no tempering, no mode floor, no KLD bound, every particle
    /// on every beam, the plain truncated cost (no open-space level) and the
    /// network itself (no baked map).
    /// The ENM's 1 m cost truncation and the de-skew have no paper setting
    /// here and stay the bench's.
    pub fn paper() -> Self {
        Self {
            preset: Preset::Paper,
            recovery: false,
            global_tempering: 1.0,
            mode_floor: false,
            screening: false,
            open_space: false,
            kld_search: false,
            sparse_search: false,
            baked_map: false,
            ..Self::bench()
        }
    }

    /// The likelihood-field baseline on `mcl::FilterConfig::nav2_amcl`:
    /// nav2 AMCL's recovery off, untempered likelihood and plain resampling
    /// during global search (the KLD bound of the search stays).
    pub fn nav2_amcl() -> Self {
        Self {
            preset: Preset::Nav2Amcl,
            observation: ObservationKind::LikelihoodField,
            ..Self::bench()
        }
        .with_nav2_amcl_filter()
    }

    /// This configuration with the filter of [`LocalizerConfig::nav2_amcl`]:
    /// its preset (the filter it builds on), recovery (off), tempering (none),
    /// mode floor (none) and a global update at every gate (no sparse
    /// search); the observation model, particle counts, beams,
    /// start, KLD bound and lost ratio stay. The scenario runner gives it to
    /// the likelihood-field baseline.
    pub fn with_nav2_amcl_filter(mut self) -> Self {
        self.preset = Preset::Nav2Amcl;
        self.recovery = false;
        self.global_tempering = 1.0;
        self.mode_floor = false;
        self.sparse_search = false;
        self
    }

    /// The bench's localizer (the default) on `mcl::FilterConfig::bench`.
    pub fn bench() -> Self {
        Self {
            preset: Preset::Bench,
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
            sparse_search: true,
            baked_map: true,
        }
    }
}

impl LocalizerConfig {
    /// The filter configuration these settings give: the preset's filter
    /// with the particle counts, recovery, lost ratio and global search
    /// set from the keys.
    pub fn filter_config(&self) -> FilterConfig {
        let base = self.preset.filter();
        let tracking = self.tracking_particles.min(self.particles);
        FilterConfig {
            tracking: mcl::Tracking {
                particles: tracking,
                ..base.tracking.clone()
            },
            recovery: mcl::Recovery {
                inject_random: self.recovery && self.injection,
                reexpand: self.recovery,
                lost_ratio: self.lost_ratio,
                ..base.recovery.clone()
            },
            global_search: mcl::GlobalSearch {
                particles: self.particles,
                tempering: self.global_tempering,
                mode_floor: self.mode_floor.then(mcl::ModeFloor::default),
                kld: self.kld_search.then(|| mcl::KldConfig {
                    min_particles: tracking,
                    max_particles: self.particles,
                    ..mcl::KldConfig::default()
                }),
                update_gate: self.sparse_search.then(|| mcl::UpdateGate {
                    distance: base.tracking.update_gate.distance / self.global_tempering,
                    angle: base.tracking.update_gate.angle / self.global_tempering,
                }),
            },
            ..base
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
    /// `enm` baked ([`BakedEnm`], [`BakeConfig::default`]) by the first
    /// localizer that queries a baked map, and shared by every clone of
    /// these inputs (`None` inside when the map was too large to bake).
    pub(crate) baked_enm: Arc<OnceLock<Option<Arc<BakedEnm>>>>,
}

impl MapInputs {
    /// The baked form of `enm` (the first call bakes it; see
    /// [`MapInputs::baked_enm`]). A map too large for the table's limit
    /// gives `None` with a note, and the localizer queries the network.
    fn baked(&self, enm: &Enm) -> Option<Arc<BakedEnm>> {
        self.baked_enm
            .get_or_init(|| match BakedEnm::bake(enm, BakeConfig::default()) {
                Ok(b) => Some(Arc::new(b)),
                Err(e) => {
                    eprintln!("note: {e}; the localizer queries the network instead");
                    None
                }
            })
            .clone()
    }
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
                let baked = if cfg.baked_map {
                    maps.baked(&enm)
                } else {
                    None
                };
                let mut o = EnmObservation::new(enm.clone())
                    .with_lambda(cfg.lambda)
                    .with_screening(cfg.screening.then(mcl::Screening::default))
                    .with_baked(baked);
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
        let mut fcfg = cfg.filter_config();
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
        scan: &LaserScan,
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

/// Builds the filter's scan. With `sweep_motion`, each beam end point is
/// moved into the laser frame at the first beam: beam i was taken after the
/// base moved by the fraction i / (n - 1) of `sweep_motion` (constant
/// velocity during the sweep).
pub fn deskewed_scan(s: &LaserScan, mount: &Pose2, sweep_motion: Option<Pose2>) -> Result<Scan> {
    let n = s.ranges.len();
    let Some(motion) = sweep_motion.filter(|_| n > 1) else {
        return Ok(Scan::from_laser_scan(
            &s.ranges,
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
        let s = LaserScan {
            angle_min: -0.5,
            angle_increment: 0.5,
            range_min: 0.1,
            range_max: 30.0,
            ranges: vec![2.0; 3],
            ..LaserScan::default()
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

    /// The filter that the localizer built for the likelihood-field
    /// baseline before presets: the suite's override (recovery, tempering
    /// and mode floor reset) of the default settings, on the default filter.
    fn former_likelihood_field_filter() -> FilterConfig {
        FilterConfig {
            recovery: mcl::Recovery {
                inject_random: false,
                reexpand: false,
                lost_ratio: 0.3,
                ..mcl::Recovery::default()
            },
            global_search: mcl::GlobalSearch {
                particles: 80_000,
                tempering: 1.0,
                mode_floor: None,
                kld: Some(mcl::KldConfig {
                    min_particles: 1_000,
                    max_particles: 80_000,
                    ..mcl::KldConfig::default()
                }),
                update_gate: None,
            },
            ..FilterConfig::default()
        }
    }

    #[test]
    fn the_nav2_amcl_preset_is_the_former_likelihood_field_override() {
        let former = LocalizerConfig {
            observation: ObservationKind::LikelihoodField,
            recovery: false,
            global_tempering: 1.0,
            mode_floor: false,
            sparse_search: false,
            ..LocalizerConfig::default()
        };
        let nav2 = LocalizerConfig::nav2_amcl();
        assert_eq!(
            nav2,
            LocalizerConfig {
                preset: Preset::Nav2Amcl,
                ..former.clone()
            }
        );
        assert_eq!(former.filter_config(), former_likelihood_field_filter());
        assert_eq!(nav2.filter_config(), former_likelihood_field_filter());
        assert_eq!(FilterConfig::nav2_amcl(), former_likelihood_field_filter());
        assert_eq!(
            LocalizerConfig::default()
                .with_nav2_amcl_filter()
                .filter_config(),
            former_likelihood_field_filter()
        );
    }

    #[test]
    fn the_bench_preset_is_the_default_and_builds_the_filter_as_before() {
        let c = LocalizerConfig::default();
        assert_eq!(c, LocalizerConfig::bench());
        assert_eq!(c, LocalizerConfig::preset(Preset::Bench));
        assert_eq!(
            c.filter_config(),
            FilterConfig {
                recovery: mcl::Recovery {
                    inject_random: false,
                    reexpand: true,
                    lost_ratio: 0.3,
                    ..mcl::Recovery::default()
                },
                global_search: mcl::GlobalSearch {
                    particles: 80_000,
                    tempering: 0.25,
                    mode_floor: Some(mcl::ModeFloor::default()),
                    kld: Some(mcl::KldConfig {
                        min_particles: 1_000,
                        max_particles: 80_000,
                        ..mcl::KldConfig::default()
                    }),
                    update_gate: Some(mcl::UpdateGate {
                        distance: 0.04,
                        angle: 4f64.to_radians(),
                    }),
                },
                ..FilterConfig::default()
            }
        );
        // Configs without a preset serialize as before (no `preset` key).
        assert!(!toml::to_string(&c).unwrap().contains("preset"));
        assert!(
            toml::to_string(&LocalizerConfig::paper())
                .unwrap()
                .contains("preset = \"paper\"")
        );
    }

    #[test]
    fn the_sparse_search_gate_is_the_tracking_gate_over_the_tempering() {
        let gate = |c: &LocalizerConfig| c.filter_config().global_search.update_gate;
        let half = LocalizerConfig {
            global_tempering: 0.5,
            ..LocalizerConfig::bench()
        };
        let g = gate(&half).unwrap();
        assert!((g.distance - 0.02).abs() < 1e-12);
        assert!((g.angle - 2f64.to_radians()).abs() < 1e-12);
        let dense = LocalizerConfig {
            sparse_search: false,
            ..LocalizerConfig::bench()
        };
        assert_eq!(gate(&dense), None);
        assert_eq!(gate(&LocalizerConfig::paper()), None);
        assert_eq!(gate(&LocalizerConfig::nav2_amcl()), None);
    }

    #[test]
    fn the_baked_map_is_baked_once_and_shared_by_every_localizer() {
        let enm = Arc::new(small_enm());
        let maps = MapInputs {
            enm: Some(enm.clone()),
            ..MapInputs::default()
        };
        let copy = maps.clone();
        let first = maps.baked(&enm).expect("a small map bakes");
        let again = copy.baked(&enm).expect("the same map");
        assert!(Arc::ptr_eq(&first, &again));
        assert_eq!(first.config(), BakeConfig::default());
        // The bench's localizer queries it, the paper's the network.
        assert!(LocalizerConfig::bench().baked_map);
        assert!(!LocalizerConfig::paper().baked_map);
    }

    /// A trained-looking ENM is not needed here: a grid of non-zero
    /// features (every cell known) with the paper's sizes.
    fn small_enm() -> Enm {
        let cfg = mcl::enm::ModelConfig::default();
        let shape = cfg.shape();
        let geom = mcl::enm::net::GridGeom::new([0.0, 0.0], cfg.grid_res, 21, 11);
        let mut net = mcl::enm::net::Network::<f32>::zeros(shape, geom, 1e-5);
        for (i, f) in net.features.iter_mut().enumerate() {
            *f = ((i % 7) as f32 - 3.0) * 0.1;
        }
        Enm::from_network(cfg, net, String::new(), String::new())
    }

    #[test]
    fn the_paper_preset_is_the_publication() {
        let p = LocalizerConfig::paper();
        assert_eq!(p, LocalizerConfig::preset(Preset::Paper));
        assert_eq!(p.observation, ObservationKind::Enm);
        assert_eq!((p.particles, p.tracking_particles), (80_000, 1_000));
        assert_eq!((p.beams, p.lambda), (None, 20.0));
        assert!(!p.recovery && !p.mode_floor && !p.kld_search && !p.sparse_search);
        assert!(!p.screening && !p.open_space && !p.baked_map);
        assert_eq!(p.global_tempering, 1.0);
        let f = p.filter_config();
        assert!(!f.recovery.inject_random && !f.recovery.reexpand);
        assert_eq!(f.global_search, mcl::GlobalSearch::default());
        assert_eq!(f.recovery.health, mcl::Health::MeanLikelihood);
        assert_eq!(f.estimate, FilterConfig::paper().estimate);
        assert_eq!(f.estimate.kind, mcl::EstimatorKind::BestFraction(0.8));
        // Every preset's settings survive the round trip through TOML that
        // a scenario file's preset takes.
        for preset in [Preset::Bench, Preset::Paper, Preset::Nav2Amcl] {
            let c = LocalizerConfig::preset(preset);
            let back: LocalizerConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
            assert_eq!(back, c, "{preset:?}");
        }
    }
}
