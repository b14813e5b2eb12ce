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

mod errors;
mod memory;
mod run_loop;
mod setup;

pub use errors::Excursions;
pub use memory::{Memory, memory_check};

use crate::localizer::LocalizerConfig;
use crate::progress;
use crate::scenario::record::Check;
use anyhow::{Context, Result};
use serde::Serialize;
use sim::{Route, World};
use std::path::PathBuf;
use std::time::Instant;

/// Location error above which the filter may be off track, metres.
pub const LOST_TRACK_M: f64 = 1.0;

/// Lost track: the error stays above [`LOST_TRACK_M`] for longer than this,
/// seconds.
pub const LOST_TRACK_S: f64 = 2.0;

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

/// The tracking check: no stretch above [`LOST_TRACK_M`] longer than [`LOST_TRACK_S`].
pub fn tracking_check(ex: &Excursions) -> Check {
    Check {
        name: "longest_above_1m_s".into(),
        limit: LOST_TRACK_S,
        value: Some(ex.longest_s),
        passed: ex.lost_at.is_none(),
    }
}

/// What to soak. The caller checks the numbers (the CLI names its flags in
/// the errors); the durations are simulated seconds.
#[derive(Clone, Debug)]
pub struct SoakPlan {
    /// World: a built-in name or a world file path.
    pub world: String,
    /// Route: `mapping`, a route of the world, or a route file; driven again
    /// each time it ends.
    pub route: String,
    /// Scenario (shipped name or path) whose mapping and localizer settings
    /// are used (`None`: `<world>_seq1`, else the first shipped scenario on
    /// the world).
    pub scenario: Option<String>,
    /// A trained ENM to use instead of the scenario's cached model.
    pub model: Option<PathBuf>,
    /// Seed of the simulator and the filter.
    pub seed: u64,
    /// Simulated duration, seconds.
    pub duration_s: f64,
    /// Offset of the filter's initial pose from the truth (metres, metres,
    /// radians; map frame).
    pub initial_offset: [f64; 3],
    /// Sample period, seconds.
    pub sample_s: f64,
    /// Table row period, seconds.
    pub table_s: f64,
    /// Warm-up, seconds: the peak RSS after it is the memory check's
    /// reference.
    pub warmup_s: f64,
    /// Allowed growth of the peak RSS after the warm-up, MiB.
    pub rss_tolerance_mib: f64,
}

/// The periods of a plan in the units the loop uses.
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
    fn of(plan: &SoakPlan) -> Self {
        Self {
            duration_s: plan.duration_s,
            offset: plan.initial_offset,
            sample_ns: nanos(plan.sample_s),
            table_ns: nanos(plan.table_s),
            warmup_ns: nanos(plan.warmup_s),
        }
    }
}

/// Seconds to nanoseconds, rounded to the nearest.
fn nanos(s: f64) -> u64 {
    libm::round(s * 1e9) as u64
}

/// What the report says about the setup, fixed before the loop.
pub struct Setup {
    /// World name.
    pub world: String,
    /// Where the ENM came from (the report's `model`).
    pub model_source: String,
    /// Scenario whose settings were used.
    pub scenario: Option<String>,
    /// The localizer's settings.
    pub localizer: LocalizerConfig,
    /// Setup (model, simulator, filter), wall seconds.
    pub setup_s: f64,
}

/// A soak set up and ready to run: the model loaded, the simulator and the
/// filter started.
pub struct Soak {
    plan: SoakPlan,
    settings: Settings,
    setup: Setup,
    sim: sim::Simulation,
    loc: crate::localizer::Localizer,
    route: Route,
}

impl Soak {
    /// Loads the world, the route, the scenario and the model, and starts the
    /// simulator and the filter.
    pub fn prepare(plan: SoakPlan) -> Result<Self> {
        let clock = Instant::now();
        let settings = Settings::of(&plan);
        let world = World::load(&plan.world)?;
        let route = Route::resolve(&world, &plan.route)
            .with_context(|| format!("choosing the route of the soak in world {}", world.name))?;
        let sc = setup::choose_scenario(plan.scenario.as_deref(), &world)?;
        let (maps, model_source) = setup::load_maps(plan.model.as_deref(), sc.as_ref(), &world)?;
        let (sim, localizer, loc) =
            setup::start_simulation(&settings, plan.seed, &world, &route, sc.as_ref(), &maps)?;
        let setup = Setup {
            world: world.name.clone(),
            model_source,
            scenario: sc.as_ref().map(|s| s.name.clone()),
            localizer,
            setup_s: clock.elapsed().as_secs_f64(),
        };
        Ok(Self {
            plan,
            settings,
            setup,
            sim,
            loc,
            route,
        })
    }

    /// The setup, as the report will give it.
    pub fn setup(&self) -> &Setup {
        &self.setup
    }

    /// The name of the route driven.
    pub fn route_name(&self) -> &str {
        &self.route.name
    }

    /// Runs the loop to the end, or until track is lost, with a progress
    /// bar; `on_row` gets every table row's sample (one per table period,
    /// and the last). Returns the report and, when the memory check could
    /// not be made, why.
    pub fn run(self, mut on_row: impl FnMut(&Sample)) -> Result<(SoakReport, Option<String>)> {
        let Self {
            plan,
            settings,
            setup,
            sim,
            loc,
            route,
        } = self;
        let mut soak = run_loop::SoakLoop::start(sim, loc, route, &settings);
        let bar = progress::bar(soak.end_ns / 1_000_000, "soak");
        soak.drive(&bar, &mut on_row)?;
        let ended = soak.finish(&bar, &mut on_row);
        Ok(build_report(&plan, &settings, setup, soak, ended))
    }
}

/// `v` with `digits` decimals, or `n/a`.
pub fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "n/a".to_string(), |v| format!("{v:.digits$}"))
}

/// A memory figure in MiB with one decimal, or `unavailable`.
pub fn fmt_mem(v: Option<f64>) -> String {
    v.map_or_else(|| "unavailable".to_string(), |v| format!("{v:.1}"))
}

/// The tracking check and the memory check when it can be made (the peak
/// after the warm-up is `warm_peak_mib`, MiB); the note says why it was not.
fn soak_checks(
    ex: &Excursions,
    warm_peak_mib: Option<f64>,
    mem_end: &Memory,
    simulated_s: f64,
    plan: &SoakPlan,
) -> (Vec<Check>, Option<String>) {
    let mut checks = vec![tracking_check(ex)];
    let mem_check = memory_check(warm_peak_mib, mem_end.peak_mib(), plan.rss_tolerance_mib);
    let mem_note = match (&mem_check, mem_end.peak) {
        (Some(_), _) => None,
        (None, None) => {
            Some("memory check not made: /proc/self/status is unavailable here".to_string())
        }
        (None, Some(_)) => Some(format!(
            "memory check not made: the run ({simulated_s:.0} s) is not longer than the warm-up ({:.0} s)",
            plan.warmup_s
        )),
    };
    checks.extend(mem_check);
    (checks, mem_note)
}

/// The summary of a finished loop, and the note of [`soak_checks`].
fn build_report(
    plan: &SoakPlan,
    settings: &Settings,
    setup: Setup,
    soak: run_loop::SoakLoop,
    ended: run_loop::Ended,
) -> (SoakReport, Option<String>) {
    let simulated_s = soak.emitted as f64 / 1e9;
    // A run shorter than the warm-up has no reference after it.
    let warm_peak_mib = soak
        .peak_after_warmup
        .filter(|_| soak.emitted > settings.warmup_ns)
        .and_then(|m| m.peak_mib());
    let mem_end = ended.mem_end;
    let (checks, mem_note) = soak_checks(&soak.ex, warm_peak_mib, &mem_end, simulated_s, plan);
    let passed = checks.iter().all(|c| c.passed);
    let stats = soak.sim.stats();
    let (all, rates) = (&soak.all, &soak.rates);
    let report = SoakReport {
        world: setup.world,
        route: soak.route.name.clone(),
        model: setup.model_source,
        scenario: setup.scenario,
        localizer: setup.localizer,
        seed: plan.seed,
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
        warmup_s: plan.warmup_s,
        rss_tolerance_mib: plan.rss_tolerance_mib,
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

#[cfg(test)]
mod tests {
    use super::setup::restart;
    use super::*;
    use sim::{SimConfig, Simulation};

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
