//! `enmbench soak`: a long tracking run, simulation in the loop, that checks
//! two things a robot needs from a localizer left running for hours:
//!
//! - it never loses track: the location error never stays above
//!   [`LOST_TRACK_M`] for longer than [`LOST_TRACK_S`] (the run stops at the
//!   first such stretch, since a global search from there says nothing more
//!   about tracking);
//! - its memory stays flat: the peak resident set (VmHWM of
//!   `/proc/self/status`) at the end exceeds the peak after the warm-up
//!   (the first 5 simulated minutes) by at most `--rss-tolerance-mib`. The
//!   peak is reset after setup (`/proc/self/clear_refs`), so that loading or
//!   training the model does not hide growth in the loop.
//!
//! The robot drives a route of the world (by default its coverage tour,
//! restarted each time it ends) for the whole duration. The filter starts
//! from the true initial pose (tracking). The ENM comes from the scenario
//! cache with the mapping settings of a shipped scenario on the same world
//! (`inhouse_seq1` for `inhouse`), so the model the scenarios train is
//! reused; that scenario also gives the localizer settings. Its robot route,
//! people, events and sensor overrides are not used.
//!
//! Nothing is kept per frame: the command streams aggregates (RMSE, maxima,
//! counts) and keeps one sample per `--sample-s` simulated seconds, so its own
//! memory does not grow with the run length.
//!
//! # The memory tolerance
//!
//! The default of 4 MiB is measured and sized to the leak it must catch.
//! Measured: on `inhouse` (1,000 tracking particles, 0.05 h, warm-up 60 s)
//! the peak RSS went from 13.4 MiB at the start (after setup) to 16.5 MiB
//! at 30 s and then rose by 0.06 MiB between 60 s and 180 s. The leaks the
//! check exists for grow with the number of scans: keeping one 64-byte
//! record per scan (the size of a scored frame) over the 55 minutes after
//! the warm-up of a one-hour run (132,000 scans at 40 Hz) adds 8 MiB, twice
//! the tolerance. A re-expansion to the global particle count after the
//! warm-up legitimately raises the peak; the failure message says when that
//! happened.

use crate::localizer::{Localizer, LocalizerConfig, MapInputs, ObservationKind, ScanData, Step};
use crate::progress;
use crate::scenario::record::Check;
use crate::scenario::spec::{MappingSource, Scenario};
use crate::scenario::suite;
use crate::session::{Rates, sim_scan_odometry};
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use mcl::Estimate;
use mcl::enm::Enm;
use serde::Serialize;
use sim::{LaserScan, OdomSample, Route, SimConfig, SimEvent, Simulation, World};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Location error above which the filter may be off track, metres.
pub const LOST_TRACK_M: f64 = 1.0;
/// Lost track: the error stays above [`LOST_TRACK_M`] for longer than this,
/// seconds.
pub const LOST_TRACK_S: f64 = 2.0;
/// Longest soak accepted, hours (the simulator's limit is 1e7 s).
const MAX_HOURS: f64 = 2000.0;
const MIB: f64 = 1024.0 * 1024.0;

/// Arguments of `enmbench soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// World: a built-in name (see `enmbench world --list`) or a world file path.
    #[arg(long, default_value = "inhouse")]
    pub world: String,
    /// Simulated duration, hours.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub hours: f64,
    /// Seed of the simulator and the filter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// JSON summary to write.
    #[arg(long, default_value = "soak.json")]
    pub out: PathBuf,
    /// Route: `mapping` (the world's coverage tour), a route of the world, or a route file.
    /// Driven again each time it ends.
    #[arg(long, default_value = "mapping")]
    pub route: String,
    /// Scenario (shipped name or path) whose mapping and localizer settings are used
    /// (default: `<world>_seq1`, else the first shipped scenario on the world).
    #[arg(long)]
    pub scenario: Option<String>,
    /// A trained ENM (safetensors) to use instead of the scenario's cached model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Sample period (memory, error, particles), simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    pub sample_s: f64,
    /// Table row period, simulated seconds.
    #[arg(long, default_value_t = 600.0)]
    pub table_s: f64,
    /// Warm-up: the peak RSS after this many simulated seconds is the reference of the memory check.
    #[arg(long, default_value_t = 300.0)]
    pub warmup_s: f64,
    /// Allowed growth of the peak RSS after the warm-up, MiB.
    #[arg(long, default_value_t = 4.0)]
    pub rss_tolerance_mib: f64,
    /// Start the filter this far from the true initial pose: dx, dy (metres, map frame), dyaw
    /// (radians). For checking that the soak catches a filter that is off track.
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 1,
        default_value = "0,0,0",
        allow_negative_numbers = true
    )]
    pub initial_offset: Vec<f64>,
}

/// Resident memory of this process, from `/proc/self/status` (Linux);
/// `None` where it is unavailable.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Memory {
    /// VmRSS: resident set now, bytes.
    pub rss: Option<u64>,
    /// VmHWM: peak resident set so far, bytes.
    pub peak: Option<u64>,
}

impl Memory {
    /// Reads `/proc/self/status`; both fields are `None` when it cannot be
    /// read (not Linux).
    pub fn now() -> Self {
        std::fs::read_to_string("/proc/self/status")
            .map(|t| Self::parse(&t))
            .unwrap_or_default()
    }

    /// The VmRSS and VmHWM lines of a `/proc/<pid>/status` text (`kB` there
    /// means KiB).
    pub fn parse(status: &str) -> Self {
        let field = |key: &str| {
            status.lines().find_map(|l| {
                let rest = l.strip_prefix(key)?.strip_prefix(':')?;
                let kib: u64 = rest.trim().strip_suffix("kB")?.trim().parse().ok()?;
                Some(kib * 1024)
            })
        };
        Self {
            rss: field("VmRSS"),
            peak: field("VmHWM"),
        }
    }

    fn rss_mib(&self) -> Option<f64> {
        self.rss.map(|b| b as f64 / MIB)
    }

    fn peak_mib(&self) -> Option<f64> {
        self.peak.map(|b| b as f64 / MIB)
    }
}

/// Resets this process's peak RSS to its current RSS (Linux 4.0+: `5` to
/// `/proc/self/clear_refs`), so that the peak reflects the soak loop and not
/// the model loading (or training) before it. False where not supported.
fn reset_peak() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

/// Streams the location error and finds the longest stretch above a bound.
#[derive(Clone, Debug)]
pub struct Excursions {
    bound_m: f64,
    limit_s: f64,
    since: Option<f64>,
    /// Longest stretch with every frame above the bound, seconds (from its
    /// first frame to its last).
    pub longest_s: f64,
    /// Start of the first stretch longer than the limit, seconds.
    pub lost_at: Option<f64>,
}

impl Excursions {
    /// Lost track when the error stays above `bound_m` metres for longer than
    /// `limit_s` seconds.
    pub fn new(bound_m: f64, limit_s: f64) -> Self {
        Self {
            bound_m,
            limit_s,
            since: None,
            longest_s: 0.0,
            lost_at: None,
        }
    }

    /// One frame at `t` seconds with location error `err_m` metres. Returns
    /// true once track is lost (at this frame or before).
    pub fn add(&mut self, t: f64, err_m: f64) -> bool {
        // NaN counts as off track.
        if err_m > self.bound_m || err_m.is_nan() {
            let s = *self.since.get_or_insert(t);
            self.longest_s = self.longest_s.max(t - s);
            if t - s > self.limit_s && self.lost_at.is_none() {
                self.lost_at = Some(s);
            }
        } else {
            self.since = None;
        }
        self.lost_at.is_some()
    }
}

/// Error statistics over a stretch of frames (streamed).
#[derive(Clone, Copy, Debug, Default)]
struct Window {
    frames: u64,
    sum_sq_m: f64,
    sum_sq_rad: f64,
    max_m: f64,
    max_rad: f64,
    lost_updates: u64,
    reexpansions: u64,
}

impl Window {
    fn add(&mut self, err_m: f64, err_rad: f64) {
        self.frames += 1;
        self.sum_sq_m += err_m * err_m;
        self.sum_sq_rad += err_rad * err_rad;
        self.max_m = self.max_m.max(err_m);
        self.max_rad = self.max_rad.max(err_rad);
    }

    /// Location RMSE, cm.
    fn rmse_cm(&self) -> Option<f64> {
        (self.frames > 0).then(|| 100.0 * (self.sum_sq_m / self.frames as f64).sqrt())
    }

    /// Yaw RMSE, degrees.
    fn rmse_deg(&self) -> Option<f64> {
        (self.frames > 0).then(|| (self.sum_sq_rad / self.frames as f64).sqrt().to_degrees())
    }
}

/// One periodic sample of the run.
#[derive(Clone, Debug, Serialize)]
pub struct Sample {
    /// Simulated time, seconds.
    pub sim_s: f64,
    /// Wall time since the loop started, seconds.
    pub wall_s: f64,
    /// VmRSS, MiB (null: unavailable).
    pub rss_mib: Option<f64>,
    /// VmHWM (peak RSS so far), MiB (null: unavailable).
    pub peak_rss_mib: Option<f64>,
    /// Location error of the latest scored frame, metres.
    pub error_m: Option<f64>,
    /// Yaw error of the latest scored frame, degrees.
    pub yaw_error_deg: Option<f64>,
    /// Location RMSE since the previous sample, cm.
    pub window_rmse_cm: Option<f64>,
    /// Largest location error since the previous sample, metres.
    pub window_max_error_m: f64,
    /// Particles in the filter.
    pub particles: usize,
    /// The filter's own convergence flag.
    pub declared_converged: bool,
    /// The filter counts itself as lost after its latest update.
    pub lost: bool,
    /// Updates since the previous sample after which the filter counted itself lost.
    pub lost_updates: u64,
    /// Re-expansions to the global particle count since the previous sample.
    pub reexpansions: u64,
    /// Distance driven so far, metres.
    pub distance_m: f64,
}

/// The JSON summary of a soak (`--out`).
#[derive(Clone, Debug, Serialize)]
pub struct SoakReport {
    pub world: String,
    pub route: String,
    /// Where the ENM came from: `scenario cache (NAME mapping)` or a model path.
    pub model: String,
    /// Scenario whose localizer settings were used (None: the defaults).
    pub scenario: Option<String>,
    pub localizer: LocalizerConfig,
    pub seed: u64,
    /// Offset of the filter's initial pose from the truth (metres, metres, radians).
    pub initial_offset: [f64; 3],
    /// Requested simulated duration, seconds.
    pub requested_s: f64,
    /// Simulated seconds actually run (less when track was lost).
    pub simulated_s: f64,
    /// Stopped before the end because track was lost.
    pub stopped_early: bool,
    /// `/proc/self/status`, or `unavailable`.
    pub memory_source: String,
    /// The peak was reset after setup (so it covers the loop only).
    pub peak_reset_after_setup: bool,
    /// VmRSS when the loop started, MiB.
    pub rss_start_mib: Option<f64>,
    /// VmRSS at the end, MiB.
    pub rss_end_mib: Option<f64>,
    /// VmHWM after the warm-up, MiB (the reference of the memory check).
    pub peak_rss_after_warmup_mib: Option<f64>,
    /// VmHWM at the end, MiB.
    pub peak_rss_end_mib: Option<f64>,
    /// Peak at the end minus peak after the warm-up, MiB.
    pub peak_rss_growth_mib: Option<f64>,
    /// Simulated seconds of the warm-up.
    pub warmup_s: f64,
    /// Allowed growth of the peak after the warm-up, MiB.
    pub rss_tolerance_mib: f64,
    /// Scored frames (scans with ground truth).
    pub frames: u64,
    /// ATE: location RMSE over every frame, cm (the filter starts on the truth).
    pub ate_cm: Option<f64>,
    /// ATE: yaw RMSE over every frame, degrees.
    pub ate_deg: Option<f64>,
    /// Largest location error, metres.
    pub max_error_m: f64,
    /// Largest yaw error, degrees.
    pub max_yaw_error_deg: f64,
    /// Longest stretch with the error above 1 m, seconds.
    pub longest_above_1m_s: f64,
    /// Start of the stretch that lost track, seconds.
    pub lost_track_at_s: Option<f64>,
    /// Filter updates that ran.
    pub updates: u64,
    /// Mean filter rate while tracking, updates per second of filter time.
    pub tracking_hz: Option<f64>,
    /// Mean filter rate during global search (after a re-expansion).
    pub global_hz: Option<f64>,
    /// Updates after which the filter counted itself lost.
    pub lost_updates: u64,
    /// Times the filter went from not lost to lost.
    pub lost_episodes: u64,
    /// Re-expansions to the global particle count.
    pub reexpansions: u64,
    /// Re-expansions after the warm-up.
    pub reexpansions_after_warmup: u64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Times the route ended and was driven again.
    pub route_restarts: u64,
    /// Contacts with walls or furniture.
    pub collisions: u64,
    /// Setup (model, simulator, filter), wall seconds.
    pub setup_s: f64,
    /// The loop, wall seconds.
    pub wall_s: f64,
    /// Simulated seconds per wall second of the loop.
    pub real_time_factor: f64,
    /// One sample per `--sample-s` simulated seconds (and one at the end).
    pub samples: Vec<Sample>,
    pub checks: Vec<Check>,
    pub passed: bool,
}

/// The shipped scenario whose mapping settings (and localizer settings) a
/// soak of `world` uses: `inhouse_seq1` for inhouse, else the first shipped
/// scenario on that world.
fn scenario_for(world: &World) -> Result<Option<Scenario>> {
    let preferred = format!("{}_seq1", world.name);
    let mut names = suite::builtin_names();
    names.sort_by_key(|n| *n != preferred);
    for name in names {
        let sc = suite::load(name)?;
        if sc.static_world.name == world.name {
            return Ok(Some(sc));
        }
    }
    Ok(None)
}

/// Starts `route` again from where the robot stands; if the leg back to its
/// first waypoint is blocked, drives it backwards instead.
fn restart(sim: &mut Simulation, route: &Route) -> Result<()> {
    let forward = match sim.set_route(route.clone()) {
        Ok(()) => return Ok(()),
        Err(e) => e,
    };
    let mut back = route.waypoints.clone();
    back.reverse();
    let reversed = Route::new(&format!("{} (backwards)", route.name), back, false)?;
    sim.set_route(reversed).map_err(|e| {
        anyhow::anyhow!(
            "cannot drive route `{}` again from where it ends: {forward}; backwards: {e}. \
             Pass a route that ends where it starts, or one with `loop = true`",
            route.name
        )
    })
}

/// The memory check: the peak at the end may exceed the peak after the
/// warm-up by `tolerance_mib`. None when it cannot be made.
pub fn memory_check(
    after_warmup_mib: Option<f64>,
    end_mib: Option<f64>,
    tolerance_mib: f64,
) -> Option<Check> {
    let growth = end_mib? - after_warmup_mib?;
    Some(Check {
        name: "peak_rss_growth_mib".into(),
        limit: tolerance_mib,
        value: Some(growth),
        passed: growth <= tolerance_mib,
    })
}

/// The tracking check: no stretch above [`LOST_TRACK_M`] longer than [`LOST_TRACK_S`].
pub fn tracking_check(ex: &Excursions) -> Check {
    Check {
        name: "longest_above_1m_s".into(),
        limit: LOST_TRACK_S,
        value: Some(ex.longest_s),
        passed: ex.lost_at.is_none(),
    }
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.digits$}"))
}

fn fmt_mem(v: Option<f64>) -> String {
    v.map_or_else(|| "unavailable".to_string(), |v| format!("{v:.1}"))
}

const TABLE_HEADER: &str = "  sim min    wall s  x real   RSS MiB  peak MiB   err cm  yaw deg  RMSE cm   max cm  particles  lost  reexp";

fn table_row(s: &Sample) -> String {
    let x_real = if s.wall_s > 0.0 {
        s.sim_s / s.wall_s
    } else {
        0.0
    };
    format!(
        "{:>9.1} {:>9.1} {:>7.2} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8.1} {:>10} {:>5} {:>6}",
        s.sim_s / 60.0,
        s.wall_s,
        x_real,
        s.rss_mib.map_or("n/a".into(), |v| format!("{v:.1}")),
        s.peak_rss_mib.map_or("n/a".into(), |v| format!("{v:.1}")),
        fmt_opt(s.error_m.map(|e| e * 100.0), 1),
        fmt_opt(s.yaw_error_deg, 2),
        fmt_opt(s.window_rmse_cm, 1),
        s.window_max_error_m * 100.0,
        s.particles,
        s.lost_updates,
        s.reexpansions,
    )
}

/// The checked numeric arguments of a soak, in the units the loop uses.
struct Settings {
    /// Requested simulated duration, seconds.
    duration_s: f64,
    /// Offset of the filter's initial pose from the truth (metres, metres, radians).
    offset: [f64; 3],
    /// Sample period, simulated nanoseconds.
    sample_ns: u64,
    /// Table row period, simulated nanoseconds.
    table_ns: u64,
    /// Warm-up, simulated nanoseconds.
    warmup_ns: u64,
}

impl Settings {
    /// Checks the numeric arguments; an error names the flag, what it takes
    /// and the value given.
    fn from_args(args: &SoakArgs) -> Result<Self> {
        if !(args.hours.is_finite() && args.hours > 0.0 && args.hours <= MAX_HOURS) {
            bail!(
                "--hours must be a positive number of simulated hours (at most {MAX_HOURS}), got {}",
                args.hours
            );
        }
        for (flag, v) in [("--sample-s", args.sample_s), ("--table-s", args.table_s)] {
            if !(v.is_finite() && v > 0.0) {
                bail!("{flag} must be a positive number of simulated seconds, got {v}");
            }
        }
        if !(args.warmup_s.is_finite() && args.warmup_s >= 0.0) {
            bail!(
                "--warmup-s must be a number of simulated seconds >= 0, got {}",
                args.warmup_s
            );
        }
        if !(args.rss_tolerance_mib.is_finite() && args.rss_tolerance_mib >= 0.0) {
            bail!(
                "--rss-tolerance-mib must be a number of MiB >= 0, got {}",
                args.rss_tolerance_mib
            );
        }
        let offset: [f64; 3] = match args.initial_offset[..] {
            [x, y, yaw] if [x, y, yaw].iter().all(|v| v.is_finite()) => [x, y, yaw],
            _ => bail!(
                "--initial-offset takes three finite numbers dx,dy,dyaw (metres, metres, radians), got {:?}",
                args.initial_offset
            ),
        };
        Ok(Self {
            duration_s: args.hours * 3600.0,
            offset,
            sample_ns: nanos(args.sample_s),
            table_ns: nanos(args.table_s),
            warmup_ns: nanos(args.warmup_s),
        })
    }
}

/// Seconds to nanoseconds, rounded to the nearest.
fn nanos(s: f64) -> u64 {
    libm::round(s * 1e9) as u64
}

/// The scenario that gives the mapping and localizer settings: `--scenario`
/// (`name`), which must run in `world`, else the one [`scenario_for`] picks.
fn choose_scenario(name: Option<&str>, world: &World) -> Result<Option<Scenario>> {
    let Some(name) = name else {
        return scenario_for(world);
    };
    let sc = suite::load(name)?;
    if sc.static_world.name != world.name {
        bail!(
            "scenario {} runs in world {}, not {}; pass --world {} or another --scenario",
            sc.name,
            sc.static_world.name,
            world.name,
            sc.world_spec
        );
    }
    Ok(Some(sc))
}

/// The ENM of the soak and where it came from (the report's `model`): the
/// `--model` file if given, else the scenario's model file or its cached
/// mapping run.
fn load_maps(
    model: Option<&Path>,
    sc: Option<&Scenario>,
    world: &World,
) -> Result<(MapInputs, String)> {
    match (model, sc) {
        (Some(p), _) => {
            let enm = Enm::load(p).with_context(|| {
                format!(
                    "loading the model {} (train one with `enmbench train`)",
                    p.display()
                )
            })?;
            let maps = MapInputs {
                enm: Some(Arc::new(enm)),
                ..MapInputs::default()
            };
            Ok((maps, p.display().to_string()))
        }
        (None, Some(sc)) => {
            let source = match &sc.mapping {
                MappingSource::Model(p) => p.display().to_string(),
                MappingSource::Run { .. } => format!("scenario cache ({} mapping)", sc.name),
            };
            Ok((suite::maps_for(sc, ObservationKind::Enm)?, source))
        }
        (None, None) => bail!(
            "no shipped scenario runs in world {}, so there is no cached model for it; \
             pass --model with a trained ENM (`enmbench simulate` a mapping run, then `enmbench train`) \
             or --scenario with a scenario file for this world",
            world.name
        ),
    }
}

/// The simulator driving `route` in `world` for the soak's duration, and the
/// filter with the scenario's localizer settings (ENM observation), started
/// at the true initial pose plus the offset. Also returns those settings.
fn start_simulation(
    settings: &Settings,
    seed: u64,
    world: &World,
    route: &Route,
    sc: Option<&Scenario>,
    maps: &MapInputs,
) -> Result<(Simulation, LocalizerConfig, Localizer)> {
    let sim_cfg = SimConfig {
        seed,
        duration_s: settings.duration_s,
        ..SimConfig::default()
    };
    let sim = Simulation::new(world, route.clone(), sim_cfg)
        .with_context(|| format!("setting up the soak in world {}", world.name))?;
    let start = sim.start_pose();
    let offset = settings.offset;
    let mut cfg = sc.map(|s| s.localizer.clone()).unwrap_or_default();
    cfg.observation = ObservationKind::Enm;
    cfg.initial_pose = Some([
        start.x + offset[0],
        start.y + offset[1],
        start.yaw + offset[2],
    ]);
    let mount = sim.base_to_laser();
    let loc = Localizer::new(&cfg, maps, mount, seed)?;
    Ok((sim, cfg, loc))
}

/// The soak loop: the simulator and the filter, and everything it streams
/// (aggregates, the current sample window, counters). Only `samples` grows,
/// by one per `--sample-s`.
struct SoakLoop {
    sim: Simulation,
    loc: Localizer,
    /// The route driven again each time it ends.
    route: Route,
    /// Simulated time advanced per step: one scan period, nanoseconds.
    slice_ns: u64,
    /// Sample period, simulated nanoseconds.
    sample_ns: u64,
    /// Table row period, simulated nanoseconds.
    table_ns: u64,
    /// Warm-up, simulated nanoseconds.
    warmup_ns: u64,
    /// End of the run, simulated nanoseconds.
    end_ns: u64,
    /// The peak RSS was reset when the loop started.
    peak_reset: bool,
    /// Memory when the loop started.
    mem_start: Memory,
    /// Memory at the first sample time at or after the warm-up.
    peak_after_warmup: Option<Memory>,
    /// Wall clock of the loop.
    wall: Instant,
    /// Stretches with the location error above [`LOST_TRACK_M`].
    ex: Excursions,
    /// Error statistics of the whole run.
    all: Window,
    /// Error statistics since the previous sample.
    win: Window,
    rates: Rates,
    /// Filter wall seconds (global search, tracking) behind `rates`.
    rate_acc: [f64; 2],
    last_odom: Option<OdomSample>,
    last_gt: Option<OdomSample>,
    /// Location (metres) and yaw (radians) error of the latest scored frame.
    last_err: Option<(f64, f64)>,
    /// The filter's convergence flag after its latest call.
    last_declared: bool,
    /// The filter counted itself lost after its latest update.
    lost: bool,
    lost_episodes: u64,
    reexp_after_warmup: u64,
    /// Times the route ended and was driven again.
    restarts: u64,
    samples: Vec<Sample>,
    /// Simulated time of the next sample, nanoseconds.
    next_sample: u64,
    /// Simulated time of the next table row, nanoseconds.
    next_table: u64,
    /// Simulated time run so far, nanoseconds.
    emitted: u64,
    /// Events of the current step (kept to reuse the buffer).
    events: Vec<SimEvent>,
}

/// How the loop ended.
struct Ended {
    /// Stopped before the end because track was lost.
    stopped_early: bool,
    /// The loop, wall seconds.
    wall_s: f64,
    /// Memory after the final sample.
    mem_end: Memory,
}

impl SoakLoop {
    /// Resets the peak RSS, reads the memory and starts the wall clock.
    fn start(sim: Simulation, loc: Localizer, route: Route, settings: &Settings) -> Self {
        let slice_ns = libm::round(1e9 / sim.config().lidar.rate_hz) as u64;
        let end_ns = sim.end_ns();
        let peak_reset = reset_peak();
        let mem_start = Memory::now();
        Self {
            sim,
            loc,
            route,
            slice_ns,
            sample_ns: settings.sample_ns,
            table_ns: settings.table_ns,
            warmup_ns: settings.warmup_ns,
            end_ns,
            peak_reset,
            mem_start,
            peak_after_warmup: None,
            wall: Instant::now(),
            ex: Excursions::new(LOST_TRACK_M, LOST_TRACK_S),
            all: Window::default(),
            win: Window::default(),
            rates: Rates::default(),
            rate_acc: [0.0; 2],
            last_odom: None,
            last_gt: None,
            last_err: None,
            last_declared: false,
            lost: false,
            lost_episodes: 0,
            reexp_after_warmup: 0,
            restarts: 0,
            samples: Vec::new(),
            next_sample: 0,
            next_table: 0,
            emitted: 0,
            events: Vec::new(),
        }
    }

    /// Runs to the end of the simulation, or until track is lost.
    fn drive(&mut self, bar: &ProgressBar) -> Result<()> {
        while !self.sim.is_finished() {
            self.sample_if_due(bar);
            if self.peak_after_warmup.is_none()
                && self.emitted >= self.warmup_ns
                && self.emitted > 0
            {
                self.peak_after_warmup = Some(Memory::now());
            }
            let prev = self.emitted;
            self.step_slice()?;
            bar.inc((self.emitted - prev) / 1_000_000);
            if self.ex.lost_at.is_some() {
                break;
            }
            if self.sim.route_finished() {
                restart(&mut self.sim, &self.route)?;
                self.restarts += 1;
            }
        }
        Ok(())
    }

    /// At a sample time: takes a sample, shows it on the bar and, at a table
    /// time, as a table row.
    fn sample_if_due(&mut self, bar: &ProgressBar) {
        if self.emitted < self.next_sample {
            return;
        }
        let s = self.sample();
        bar.set_message(format!(
            "err {} cm, RSS {} MiB",
            fmt_opt(s.error_m.map(|e| e * 100.0), 1),
            fmt_mem(s.rss_mib)
        ));
        if self.emitted >= self.next_table {
            bar.suspend(|| println!("{}", table_row(&s)));
            self.next_table += self.table_ns;
        }
        self.samples.push(s);
        self.next_sample += self.sample_ns;
    }

    /// The sample now; starts a new window.
    fn sample(&mut self) -> Sample {
        let m = Memory::now();
        let s = Sample {
            sim_s: self.emitted as f64 / 1e9,
            wall_s: self.wall.elapsed().as_secs_f64(),
            rss_mib: m.rss_mib(),
            peak_rss_mib: m.peak_mib(),
            error_m: self.last_err.map(|e| e.0),
            yaw_error_deg: self.last_err.map(|e| e.1.to_degrees()),
            window_rmse_cm: self.win.rmse_cm(),
            window_max_error_m: self.win.max_m,
            particles: self.loc.filter().len(),
            declared_converged: self.last_declared,
            lost: self.lost,
            lost_updates: self.win.lost_updates,
            reexpansions: self.win.reexpansions,
            distance_m: self.sim.stats().distance_m,
        };
        self.win = Window::default();
        s
    }

    /// Simulates one scan period (less at the end) and handles its events.
    fn step_slice(&mut self) -> Result<()> {
        let target = (self.emitted + self.slice_ns).min(self.end_ns);
        let mut events = std::mem::take(&mut self.events);
        events.clear();
        self.sim.step_until(target, |ev| events.push(ev.clone()));
        self.emitted = target;
        for ev in &events {
            match ev {
                SimEvent::Odometry(o) => self.last_odom = Some(*o),
                SimEvent::GroundTruth(g) => self.last_gt = Some(*g),
                SimEvent::Collision(_) => {}
                SimEvent::Scan(s) => self.on_scan(s)?,
            }
        }
        self.events = events;
        Ok(())
    }

    /// Runs the filter on a scan (once odometry has arrived) and scores the
    /// estimate when the scan has ground truth.
    fn on_scan(&mut self, s: &LaserScan) -> Result<()> {
        let Some(o) = self.last_odom else {
            return Ok(());
        };
        let (odom, sweep) = sim_scan_odometry(&o, s);
        let step = self
            .loc
            .step(&ScanData::from(s), odom, Some(sweep))
            .with_context(|| format!("filter update at t = {:.3} s", s.stamp_ns as f64 * 1e-9))?;
        if step.updated {
            self.on_update(&step, s.stamp_ns);
        }
        self.last_declared = step.estimate.converged;
        if let Some(g) = self.last_gt.filter(|g| g.stamp_ns == s.stamp_ns) {
            self.score(&step.estimate, &g);
        }
        Ok(())
    }

    /// Counts a filter update of the scan at `stamp_ns` (simulated
    /// nanoseconds): its rate, lost state and re-expansion.
    fn on_update(&mut self, step: &Step, stamp_ns: u64) {
        self.rates.add(&mut self.rate_acc, step.phase, step.seconds);
        let st = &step.stats;
        if st.lost {
            self.win.lost_updates += 1;
            self.all.lost_updates += 1;
        }
        if st.lost && !self.lost {
            self.lost_episodes += 1;
        }
        self.lost = st.lost;
        if st.reexpanded {
            self.win.reexpansions += 1;
            self.all.reexpansions += 1;
            if stamp_ns >= self.warmup_ns {
                self.reexp_after_warmup += 1;
            }
        }
    }

    /// Scores estimate `e` against the ground truth `truth` of its scan.
    fn score(&mut self, e: &Estimate, truth: &OdomSample) {
        let gt = truth.pose;
        let err_m = (e.pose.x - gt.x).hypot(e.pose.y - gt.y);
        let err_rad = mcl::wrap_angle(e.pose.yaw - gt.yaw).abs();
        self.last_err = Some((err_m, err_rad));
        self.win.add(err_m, err_rad);
        self.all.add(err_m, err_rad);
        self.ex.add(truth.stamp_ns as f64 / 1e9, err_m);
    }

    /// Takes the final sample, prints it and clears the bar.
    fn finish(&mut self, bar: &ProgressBar) -> Ended {
        let stopped_early = !self.sim.is_finished();
        let final_sample = self.sample();
        bar.finish_and_clear();
        let wall_s = self.wall.elapsed().as_secs_f64();
        println!("{}", table_row(&final_sample));
        self.samples.push(final_sample);
        Ended {
            stopped_early,
            wall_s,
            mem_end: Memory::now(),
        }
    }
}

/// What the report says about the setup, fixed before the loop.
struct Setup {
    world: String,
    /// Where the ENM came from (the report's `model`).
    model_source: String,
    /// Scenario whose settings were used.
    scenario: Option<String>,
    localizer: LocalizerConfig,
    /// Setup (model, simulator, filter), wall seconds.
    setup_s: f64,
}

/// The tracking check and the memory check when it can be made (the peak
/// after the warm-up is `warm_peak_mib`, MiB); the note says why it was not.
fn soak_checks(
    ex: &Excursions,
    warm_peak_mib: Option<f64>,
    mem_end: &Memory,
    simulated_s: f64,
    args: &SoakArgs,
) -> (Vec<Check>, Option<String>) {
    let mut checks = vec![tracking_check(ex)];
    let mem_check = memory_check(warm_peak_mib, mem_end.peak_mib(), args.rss_tolerance_mib);
    let mem_note = match (&mem_check, mem_end.peak) {
        (Some(_), _) => None,
        (None, None) => {
            Some("memory check not made: /proc/self/status is unavailable here".to_string())
        }
        (None, Some(_)) => Some(format!(
            "memory check not made: the run ({simulated_s:.0} s) is not longer than the warm-up ({:.0} s)",
            args.warmup_s
        )),
    };
    checks.extend(mem_check);
    (checks, mem_note)
}

/// The summary of a finished loop, and the note of [`soak_checks`].
fn build_report(
    args: &SoakArgs,
    settings: &Settings,
    setup: Setup,
    soak: SoakLoop,
    ended: Ended,
) -> (SoakReport, Option<String>) {
    let simulated_s = soak.emitted as f64 / 1e9;
    // A run shorter than the warm-up has no reference after it.
    let warm_peak_mib = soak
        .peak_after_warmup
        .filter(|_| soak.emitted > settings.warmup_ns)
        .and_then(|m| m.peak_mib());
    let mem_end = ended.mem_end;
    let (checks, mem_note) = soak_checks(&soak.ex, warm_peak_mib, &mem_end, simulated_s, args);
    let passed = checks.iter().all(|c| c.passed);
    let stats = soak.sim.stats();
    let (all, rates) = (&soak.all, &soak.rates);
    let report = SoakReport {
        world: setup.world,
        route: soak.route.name.clone(),
        model: setup.model_source,
        scenario: setup.scenario,
        localizer: setup.localizer,
        seed: args.seed,
        initial_offset: settings.offset,
        requested_s: settings.duration_s,
        simulated_s,
        stopped_early: ended.stopped_early,
        memory_source: if soak.mem_start.rss.is_some() {
            "/proc/self/status".into()
        } else {
            "unavailable".into()
        },
        peak_reset_after_setup: soak.peak_reset,
        rss_start_mib: soak.mem_start.rss_mib(),
        rss_end_mib: mem_end.rss_mib(),
        peak_rss_after_warmup_mib: warm_peak_mib,
        peak_rss_end_mib: mem_end.peak_mib(),
        peak_rss_growth_mib: match (warm_peak_mib, mem_end.peak_mib()) {
            (Some(a), Some(b)) => Some(b - a),
            _ => None,
        },
        warmup_s: args.warmup_s,
        rss_tolerance_mib: args.rss_tolerance_mib,
        frames: all.frames,
        ate_cm: all.rmse_cm(),
        ate_deg: all.rmse_deg(),
        max_error_m: all.max_m,
        max_yaw_error_deg: all.max_rad.to_degrees(),
        longest_above_1m_s: soak.ex.longest_s,
        lost_track_at_s: soak.ex.lost_at,
        updates: (rates.global_updates + rates.tracking_updates) as u64,
        tracking_hz: rates.tracking_hz,
        global_hz: rates.global_hz,
        lost_updates: all.lost_updates,
        lost_episodes: soak.lost_episodes,
        reexpansions: all.reexpansions,
        reexpansions_after_warmup: soak.reexp_after_warmup,
        distance_m: stats.distance_m,
        route_restarts: soak.restarts,
        collisions: stats.collisions,
        setup_s: setup.setup_s,
        wall_s: ended.wall_s,
        real_time_factor: if ended.wall_s > 0.0 {
            simulated_s / ended.wall_s
        } else {
            0.0
        },
        samples: soak.samples,
        checks,
        passed,
    };
    (report, mem_note)
}

/// `enmbench soak`: sets up, runs the loop, writes the summary (`--out`) and
/// fails when track was lost or the memory grew.
pub fn run(args: SoakArgs) -> Result<()> {
    let setup_clock = Instant::now();
    let settings = Settings::from_args(&args)?;
    let world = World::load(&args.world)?;
    let route = Route::resolve(&world, &args.route)
        .with_context(|| format!("choosing the route of the soak in world {}", world.name))?;
    let sc = choose_scenario(args.scenario.as_deref(), &world)?;
    let (maps, model_source) = load_maps(args.model.as_deref(), sc.as_ref(), &world)?;
    let (sim, cfg, loc) =
        start_simulation(&settings, args.seed, &world, &route, sc.as_ref(), &maps)?;
    let setup = Setup {
        world: world.name.clone(),
        model_source,
        scenario: sc.as_ref().map(|s| s.name.clone()),
        localizer: cfg,
        setup_s: setup_clock.elapsed().as_secs_f64(),
    };

    let mut soak = SoakLoop::start(sim, loc, route, &settings);
    let bar = progress::bar(soak.end_ns / 1_000_000, "soak");
    println!(
        "soak: world {}, route {}, {:.2} h simulated, seed {}, model: {}",
        setup.world, soak.route.name, args.hours, args.seed, setup.model_source
    );
    println!("{TABLE_HEADER}");
    soak.drive(&bar)?;
    let ended = soak.finish(&bar);

    let (report, mem_note) = build_report(&args, &settings, setup, soak, ended);
    suite::write_json(&args.out, &report)?;
    print_summary(&report, mem_note.as_deref());
    println!("summary in {}", args.out.display());
    verdict(&report, &args.out)
}

fn print_summary(r: &SoakReport, mem_note: Option<&str>) {
    println!(
        "simulated {:.1} min in {:.1} s wall ({:.2}x real time; setup {:.1} s), {:.0} m driven, {} route restarts, {} collisions",
        r.simulated_s / 60.0,
        r.wall_s,
        r.real_time_factor,
        r.setup_s,
        r.distance_m,
        r.route_restarts,
        r.collisions
    );
    println!(
        "memory ({}{}): RSS start {} MiB, end {} MiB; peak after warm-up ({:.0} s) {} MiB, at the end {} MiB (tolerance +{:.1} MiB)",
        r.memory_source,
        if r.peak_reset_after_setup {
            ", peak reset after setup"
        } else {
            ""
        },
        fmt_mem(r.rss_start_mib),
        fmt_mem(r.rss_end_mib),
        r.warmup_s,
        fmt_mem(r.peak_rss_after_warmup_mib),
        fmt_mem(r.peak_rss_end_mib),
        r.rss_tolerance_mib
    );
    if let Some(n) = mem_note {
        println!("{n}");
    }
    println!(
        "tracking: ATE {} cm / {} deg over {} frames, max error {:.1} cm / {:.2} deg, longest above 1 m {:.2} s; {} updates at {} Hz; lost {} updates ({} episodes), {} re-expansions",
        fmt_opt(r.ate_cm, 2),
        fmt_opt(r.ate_deg, 3),
        r.frames,
        r.max_error_m * 100.0,
        r.max_yaw_error_deg,
        r.longest_above_1m_s,
        r.updates,
        fmt_opt(r.tracking_hz, 0),
        r.lost_updates,
        r.lost_episodes,
        r.reexpansions
    );
    for c in &r.checks {
        println!(
            "  {} {} = {} (limit {})",
            if c.passed { "PASS" } else { "FAIL" },
            c.name,
            fmt_opt(c.value, 3),
            c.limit
        );
    }
}

fn verdict(r: &SoakReport, out: &Path) -> Result<()> {
    let mut why = Vec::new();
    if let Some(t) = r.lost_track_at_s {
        why.push(format!(
            "lost track: the location error stayed above {LOST_TRACK_M} m for more than {LOST_TRACK_S} s from t = {t:.1} s (run stopped there)"
        ));
    }
    if let Some(c) = r
        .checks
        .iter()
        .find(|c| c.name == "peak_rss_growth_mib" && !c.passed)
    {
        let mut s = format!(
            "memory grew: the peak RSS rose by {} MiB after the warm-up (tolerance {} MiB)",
            fmt_opt(c.value, 1),
            c.limit
        );
        if r.reexpansions_after_warmup > 0 {
            s.push_str(&format!(
                "; the filter re-expanded to {} particles {} time(s) after the warm-up, which needs more memory than tracking",
                r.localizer.particles, r.reexpansions_after_warmup
            ));
        }
        why.push(s);
    }
    if why.is_empty() {
        println!("PASS soak");
        Ok(())
    } else {
        bail!("soak failed ({}): {}", out.display(), why.join("; "))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_is_read_from_the_vmrss_and_vmhwm_lines_in_kib() {
        let text = "Name:\tenmbench\nVmPeak:\t  900000 kB\nVmHWM:\t    2048 kB\nVmRSS:\t    1024 kB\nThreads:\t3\n";
        let m = Memory::parse(text);
        assert_eq!(m.rss, Some(1024 * 1024));
        assert_eq!(m.peak, Some(2048 * 1024));
        assert_eq!(Memory::parse("Name:\tx\n"), Memory::default());
        // This process on Linux has both.
        if cfg!(target_os = "linux") {
            let now = Memory::now();
            assert!(
                now.rss.is_some_and(|r| r > 0) && now.peak >= now.rss,
                "{now:?}"
            );
        }
    }

    #[test]
    fn an_error_above_one_metre_for_more_than_two_seconds_is_lost_track() {
        let mut ex = Excursions::new(LOST_TRACK_M, LOST_TRACK_S);
        // 40 Hz frames: 1.5 s above, back on track, then 2.5 s above.
        let mut lost_seen_at = None;
        for k in 0..400 {
            let t = k as f64 / 40.0;
            let err = if (1.0..2.5).contains(&t) || (4.0..6.5).contains(&t) {
                1.5
            } else {
                0.05
            };
            if ex.add(t, err) && lost_seen_at.is_none() {
                lost_seen_at = Some(t);
            }
        }
        assert_eq!(ex.lost_at, Some(4.0));
        // Reported at the first frame more than 2 s after the stretch began.
        assert!(
            (lost_seen_at.unwrap() - 6.025).abs() < 1e-9,
            "{lost_seen_at:?}"
        );
        assert!((ex.longest_s - 2.475).abs() < 1e-9, "{}", ex.longest_s);
        assert!(!tracking_check(&ex).passed);
    }

    #[test]
    fn short_excursions_above_one_metre_keep_track() {
        let mut ex = Excursions::new(LOST_TRACK_M, LOST_TRACK_S);
        for k in 0..1000 {
            let t = k as f64 / 40.0;
            // 1.975 s above every 5 s.
            let err = if t % 5.0 < 1.99 { 3.0 } else { 0.1 };
            assert!(!ex.add(t, err), "lost at {t}");
        }
        assert!(
            ex.longest_s > 1.9 && ex.longest_s <= 2.0,
            "{}",
            ex.longest_s
        );
        assert!(tracking_check(&ex).passed);
        // A NaN error counts as off track.
        let mut nan = Excursions::new(1.0, 0.5);
        nan.add(0.0, f64::NAN);
        assert!(nan.add(0.6, f64::NAN));
    }

    #[test]
    fn the_memory_check_fails_only_when_the_peak_grows_past_the_tolerance() {
        let ok = memory_check(Some(100.0), Some(103.5), 4.0).unwrap();
        assert!(ok.passed && ok.value == Some(3.5));
        let grown = memory_check(Some(100.0), Some(104.5), 4.0).unwrap();
        assert!(!grown.passed);
        assert!(memory_check(None, Some(104.5), 4.0).is_none());
        assert!(memory_check(Some(100.0), None, 4.0).is_none());
    }

    #[test]
    fn a_finished_route_is_driven_again_backwards_when_its_start_is_not_in_sight() {
        let world = World::load("inhouse").unwrap();
        // From the corridor into south office 1: its start is not visible from its end.
        let route = Route::new(
            "office",
            vec![
                sim::DVec2::new(3.5, 8.5),
                sim::DVec2::new(3.5, 6.6),
                sim::DVec2::new(2.7, 1.5),
                sim::DVec2::new(0.5, 1.4),
            ],
            false,
        )
        .unwrap();
        let clearance = sim::RobotConfig::default().route_clearance;
        assert!(
            !world.segment_clear(route.waypoints[3], route.waypoints[0], clearance),
            "the test needs a route whose start is out of sight from its end"
        );
        let cfg = SimConfig {
            duration_s: 200.0,
            ..SimConfig::default()
        };
        let mut w = world.clone();
        w.start = sim::Pose2 {
            x: 3.5,
            y: 8.5,
            yaw: -std::f64::consts::FRAC_PI_2,
        };
        let mut sim = Simulation::new(&w, route.clone(), cfg).unwrap();
        let mut t = 0;
        while !sim.route_finished() {
            t += 500_000_000;
            sim.step_until(t, |_| {});
            assert!(t < 100_000_000_000, "the route never ended");
        }
        restart(&mut sim, &route).unwrap();
        assert!(!sim.route_finished());
        // (The default soak route, the inhouse tour, starts again forwards.)
        let tour = &world.mapping_route;
        assert!(world.segment_clear(tour[tour.len() - 1], tour[0], clearance));
        // It drives back out to the corridor.
        for _ in 0..120 {
            t += 500_000_000;
            sim.step_until(t, |_| {});
        }
        let p = sim.ground_truth_pose();
        assert!(p.y > 8.0 && (p.x - 3.5).abs() < 0.3, "{p:?}");
    }
}
