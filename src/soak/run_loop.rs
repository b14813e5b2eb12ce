//! The soak loop: the simulator and the filter, stepped a scan period at a
//! time, and what it streams.

use super::errors::{Excursions, Window};
use super::memory::{Memory, reset_peak};
use super::setup::restart;
use super::{LOST_TRACK_M, LOST_TRACK_S, Sample, Settings, fmt_mem, fmt_opt};
use crate::localizer::{Localizer, Step};
use crate::session::{Rates, sim_scan_odometry};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use mcl::Estimate;
use sim::{LaserScan, OdomSample, Route, SimEvent, Simulation};
use std::time::Instant;

/// The soak loop: the simulator and the filter, and everything it streams
/// (aggregates, the current sample window, counters). Only `samples` grows,
/// by one per `--sample-s`.
pub(super) struct SoakLoop {
    pub(super) sim: Simulation,
    pub(super) loc: Localizer,
    /// The route driven again each time it ends.
    pub(super) route: Route,
    /// Simulated time advanced per step: one scan period, nanoseconds.
    pub(super) slice_ns: u64,
    /// Sample period, simulated nanoseconds.
    pub(super) sample_ns: u64,
    /// Table row period, simulated nanoseconds.
    pub(super) table_ns: u64,
    /// Warm-up, simulated nanoseconds.
    pub(super) warmup_ns: u64,
    /// End of the run, simulated nanoseconds.
    pub(super) end_ns: u64,
    /// The peak RSS was reset when the loop started.
    pub(super) peak_reset: bool,
    /// Memory when the loop started.
    pub(super) mem_start: Memory,
    /// Memory at the first sample time at or after the warm-up.
    pub(super) peak_after_warmup: Option<Memory>,
    /// Wall clock of the loop.
    pub(super) wall: Instant,
    /// Stretches with the location error above [`LOST_TRACK_M`].
    pub(super) ex: Excursions,
    /// Error statistics of the whole run.
    pub(super) all: Window,
    /// Error statistics since the previous sample.
    pub(super) win: Window,
    pub(super) rates: Rates,
    /// Filter wall seconds (global search, tracking) behind `rates`.
    pub(super) rate_acc: [f64; 2],
    pub(super) last_odom: Option<OdomSample>,
    pub(super) last_gt: Option<OdomSample>,
    /// Location (metres) and yaw (radians) error of the latest scored frame.
    pub(super) last_err: Option<(f64, f64)>,
    /// The filter's convergence flag after its latest call.
    pub(super) last_declared: bool,
    /// The filter counted itself lost after its latest update.
    pub(super) lost: bool,
    pub(super) lost_episodes: u64,
    pub(super) reexp_after_warmup: u64,
    /// Times the route ended and was driven again.
    pub(super) restarts: u64,
    pub(super) samples: Vec<Sample>,
    /// Simulated time of the next sample, nanoseconds.
    pub(super) next_sample: u64,
    /// Simulated time of the next table row, nanoseconds.
    pub(super) next_table: u64,
    /// Simulated time run so far, nanoseconds.
    pub(super) emitted: u64,
    /// Events of the current step (kept to reuse the buffer).
    pub(super) events: Vec<SimEvent>,
}

/// How the loop ended.
pub(super) struct Ended {
    /// Stopped before the end because track was lost.
    pub(super) stopped_early: bool,
    /// The loop, wall seconds.
    pub(super) wall_s: f64,
    /// Memory after the final sample.
    pub(super) mem_end: Memory,
}

impl SoakLoop {
    /// Resets the peak RSS, reads the memory and starts the wall clock.
    pub(super) fn start(
        sim: Simulation,
        loc: Localizer,
        route: Route,
        settings: &Settings,
    ) -> Self {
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
    pub(super) fn drive(
        &mut self,
        bar: &ProgressBar,
        on_row: &mut impl FnMut(&Sample),
    ) -> Result<()> {
        while !self.sim.is_finished() {
            self.sample_if_due(bar, on_row);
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
    fn sample_if_due(&mut self, bar: &ProgressBar, on_row: &mut impl FnMut(&Sample)) {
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
            bar.suspend(|| on_row(&s));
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
            .step(s, odom, Some(sweep))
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
    pub(super) fn finish(&mut self, bar: &ProgressBar, on_row: &mut impl FnMut(&Sample)) -> Ended {
        let stopped_early = !self.sim.is_finished();
        let final_sample = self.sample();
        bar.finish_and_clear();
        let wall_s = self.wall.elapsed().as_secs_f64();
        on_row(&final_sample);
        self.samples.push(final_sample);
        Ended {
            stopped_early,
            wall_s,
            mem_end: Memory::now(),
        }
    }
}
