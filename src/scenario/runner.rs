//! One run of a scenario: the simulator and the filter in one loop.
//!
//! The simulation advances in slices of one scan period. On every scan the
//! localizer gets what a robot would have: the scan, the odometry pose at
//! the scan stamp (the latest odometry sample at or before it, extrapolated
//! with its twist) and the sweep motion (the odometry twist times the sweep
//! duration, for de-skewing). The ground truth published at every scan stamp
//! is used only for scoring. Scripted events (kidnaps, LiDAR blackouts, slip,
//! random kidnaps per metre) are applied at the physics time they name.

use super::record::{Check, RunRecord, TimelinePoint};
use super::spec::{Expectations, KidnapTarget, Scenario};
use crate::events::{self, Event};
use crate::localizer::{Localizer, LocalizerConfig, MapInputs, Step};
use crate::metrics::{self, FALSE_CONVERGENCE_M, Frame, RunMetrics};
use crate::ros::Recorder;
use crate::session::{Publish, Session, sim_scan_odometry};
use anyhow::{Context, Result};
use indicatif::ProgressBar;
use logio::msg::{BoolMsg, PoseArray, PoseWithCovarianceStamped};
use logio::{BagReader, BagWriter, TumPose};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use sim::{DVec2, OdomSample, PosePosition, Route, SimEvent, Simulation, World};
use std::path::Path;
use std::time::Instant;

/// Particles written per `/mcl/particles` message of a recording.
const MAX_PARTICLES_OUT: usize = 500;
/// `/mcl/particles` at most this often, nanoseconds.
const PARTICLES_PERIOD_NS: u64 = 100_000_000;
/// Clearance of random kidnap targets from the walls, metres.
const RANDOM_TARGET_CLEARANCE: f64 = 0.4;
/// Random kidnap targets are at least this far from the robot, metres.
const RANDOM_TARGET_MIN_JUMP: f64 = 2.0;

/// A finished run: the record and the two trajectories (TUM).
pub struct RunOutput {
    pub record: RunRecord,
    pub est: Vec<TumPose>,
    pub gt: Vec<TumPose>,
}

#[derive(Clone, Copy, Debug)]
enum Action {
    Kidnap(usize),
    Lidar(bool),
    Slip(f64),
}

/// The route after a kidnap to `p`: the robot's route from the nearest
/// waypoint reachable in a straight line (then, for a route that is not a
/// loop, back along it to its start, so the robot keeps moving). None if no
/// waypoint is reachable.
pub fn route_after_kidnap(world: &World, route: &Route, p: DVec2, clearance: f64) -> Option<Route> {
    let w = &route.waypoints;
    let mut order: Vec<usize> = (0..w.len()).collect();
    order.sort_by(|&a, &b| {
        p.distance(w[a])
            .total_cmp(&p.distance(w[b]))
            .then(a.cmp(&b))
    });
    let i = order
        .into_iter()
        .find(|&i| world.segment_clear(p, w[i], clearance))?;
    let pts: Vec<DVec2> = if route.looped {
        w[i..].iter().chain(w[..i].iter()).copied().collect()
    } else {
        let mut v: Vec<DVec2> = w[i..].to_vec();
        v.extend(w[..w.len().saturating_sub(1)].iter().rev());
        v.dedup();
        v
    };
    Route::new(&format!("{} (after kidnap)", route.name), pts, route.looped).ok()
}

/// Evaluates the per-run expectations.
pub fn evaluate(expect: &Expectations, m: &RunMetrics, frames: &[Frame]) -> Vec<Check> {
    let mut checks = Vec::new();
    let le = |name: &str, limit: f64, value: Option<f64>| Check {
        name: name.to_string(),
        limit,
        value,
        passed: value.is_some_and(|v| v <= limit),
    };
    if let Some(l) = expect.converge_within_s {
        checks.push(le("converge_within_s", l, m.true_convergence_s));
    }
    if let Some(l) = expect.ate_cm_max {
        checks.push(le("ate_cm_max", l, m.ate.map(|a| a.location_cm)));
    }
    if let Some(l) = expect.yaw_deg_max {
        checks.push(le("yaw_deg_max", l, m.ate.map(|a| a.yaw_deg)));
    }
    if let Some(l) = expect.recover_within_s {
        for (k, r) in m.kidnaps.iter().enumerate() {
            checks.push(le(&format!("recover_within_s[{k}]"), l, r.recovery_s));
        }
    }
    if expect.no_false_convergence {
        // Frames between a kidnap and its recovery are excused.
        let t0 = frames.first().map_or(0.0, |f| f.t);
        let excused = |t: f64| {
            m.kidnaps.iter().any(|k| {
                let end = k.recovery_s.map_or(f64::INFINITY, |r| k.at_s + r);
                t - t0 >= k.at_s && t - t0 < end
            })
        };
        let n = frames
            .iter()
            .filter(|f| f.declared && f.location_error() > FALSE_CONVERGENCE_M && !excused(f.t))
            .count();
        checks.push(le("no_false_convergence", 0.0, Some(n as f64)));
    }
    checks
}

/// Runs `sc` once with `seed` and localizer configuration `cfg` on `maps`.
/// With `record`, writes a ROS 2 MCAP there (simulation topics, the
/// scripted events on `/enmbench/events`, plus `/mcl/pose`, `/mcl/converged`
/// (the filter's declared-convergence flag, `std_msgs/msg/Bool`) and
/// `/mcl/particles`). `bar` advances by simulated
/// milliseconds.
pub fn run_one(
    sc: &Scenario,
    cfg: &LocalizerConfig,
    maps: &MapInputs,
    seed: u64,
    record: Option<&Path>,
    bar: Option<&ProgressBar>,
) -> Result<RunOutput> {
    let wall = Instant::now();
    let mut run = ScenarioRun::start(sc, cfg, maps, seed, record)?;
    while !run.sim.is_finished() {
        let (prev, now) = run.step_slice()?;
        if let Some(b) = bar {
            b.inc((now - prev) / 1_000_000);
        }
        run.apply_due_actions()?;
        run.maybe_random_kidnap()?;
    }
    if let (Some(rec), Some(path)) = (run.recorder.take(), record) {
        write_recording(rec, &run.published, path)?;
    }
    Ok(run.finish(cfg, seed, wall))
}

/// The `/mcl/*` messages of a recorded run, in publication order per topic.
#[derive(Default)]
struct Published {
    poses: Vec<(u64, PoseWithCovarianceStamped)>,
    converged: Vec<(u64, BoolMsg)>,
    particles: Vec<(u64, PoseArray)>,
}

/// A scenario run in progress: the simulation, the localization session and
/// the scripted actions still to come.
struct ScenarioRun<'a> {
    sc: &'a Scenario,
    sim: Simulation,
    session: Session,
    recorder: Option<Recorder>,
    publish: Publish,
    published: Published,
    /// Scripted actions at physics times (nanoseconds), in order.
    actions: Vec<(u64, Action)>,
    next_action: usize,
    /// Random kidnaps: when and where.
    rng: Pcg64Mcg,
    /// Route clearance of the robot, metres.
    clearance: f64,
    /// One LiDAR sweep and one scan period, nanoseconds.
    sweep_ns: u64,
    slice_ns: u64,
    end_ns: u64,
    /// Simulated time run so far, nanoseconds.
    emitted: u64,
    last_odom: Option<OdomSample>,
    last_gt: Option<OdomSample>,
    timeline: Vec<TimelinePoint>,
    kidnap_times: Vec<f64>,
    /// Distance driven at the last random-kidnap draw, metres.
    last_distance: f64,
}

impl<'a> ScenarioRun<'a> {
    /// Sets up the simulation, the localizer and (with `record`) the
    /// recorder with the run header and the scripted events.
    fn start(
        sc: &'a Scenario,
        cfg: &LocalizerConfig,
        maps: &MapInputs,
        seed: u64,
        record: Option<&Path>,
    ) -> Result<Self> {
        let sim = Simulation::new(&sc.world, sc.route.clone(), sc.sim_config(seed))
            .with_context(|| format!("setting up scenario {}", sc.name))?;
        let mount = sim.base_to_laser();
        let loc = Localizer::new(cfg, maps, mount, seed)?;
        let mut recorder = match record {
            Some(p) => Some(Recorder::create(
                &p.with_extension("sim.mcap"),
                &sc.world,
                sim.base_to_laser(),
            )?),
            None => None,
        };
        if let Some(r) = recorder.as_mut() {
            r.event(&events::run_header(sc, seed, cfg.observation.name()))?;
            for ev in events::scripted(sc) {
                r.event(&ev)?;
            }
        }
        Ok(Self {
            sc,
            clearance: sim.config().robot.route_clearance,
            sweep_ns: libm::ceil(sc.lidar.sweep_duration() * 1e9) as u64,
            slice_ns: libm::round(1e9 / sc.lidar.rate_hz) as u64,
            end_ns: sim.end_ns(),
            sim,
            session: Session::new(loc, 0),
            recorder,
            publish: Publish {
                tf_odom_frame: None,
                converged: true,
                max_particles: MAX_PARTICLES_OUT,
                particles_period_ns: PARTICLES_PERIOD_NS,
            },
            published: Published::default(),
            actions: scripted_actions(sc),
            next_action: 0,
            rng: Pcg64Mcg::seed_from_u64(seed ^ 0x6b69_646e_6170_0001),
            emitted: 0,
            last_odom: None,
            last_gt: None,
            timeline: Vec::new(),
            kidnap_times: Vec::new(),
            last_distance: 0.0,
        })
    }

    /// Simulates up to one scan period, stopping a sweep before the next
    /// scripted action, and handles its events; returns the simulated time
    /// before and after, nanoseconds.
    fn step_slice(&mut self) -> Result<(u64, u64)> {
        let mut target = (self.emitted + self.slice_ns).min(self.end_ns);
        if let Some(&(t, _)) = self.actions.get(self.next_action) {
            target = target.min(t.saturating_sub(self.sweep_ns).max(self.emitted));
        }
        let prev = self.emitted;
        let mut events: Vec<SimEvent> = Vec::new();
        self.sim.step_until(target, |ev| events.push(ev.clone()));
        self.emitted = target;
        for ev in &events {
            if let Some(r) = self.recorder.as_mut() {
                r.record(ev)?;
            }
            match ev {
                SimEvent::Odometry(o) => self.last_odom = Some(*o),
                SimEvent::GroundTruth(g) => self.last_gt = Some(*g),
                SimEvent::Collision(_) => {}
                SimEvent::Scan(s) => self.on_scan(s)?,
            }
        }
        Ok((prev, target))
    }

    /// Runs the filter on a scan (once odometry has arrived), keeps its
    /// messages for a recording and scores it where the scan has ground
    /// truth.
    fn on_scan(&mut self, s: &sim::LaserScan) -> Result<()> {
        let Some(o) = self.last_odom else {
            return Ok(());
        };
        let (odom, sweep) = sim_scan_odometry(&o, s);
        let step = self.session.step(s, s.stamp_ns, odom, Some(sweep))?;
        if self.recorder.is_some() {
            let m = self
                .session
                .messages(&self.publish, s.stamp_ns, &step, &odom);
            let p = &mut self.published;
            p.poses.push((s.stamp_ns, m.pose));
            p.converged.extend(m.converged.map(|c| (s.stamp_ns, c)));
            p.particles.extend(m.particles.map(|a| (s.stamp_ns, a)));
        }
        let Some(g) = self.last_gt.filter(|g| g.stamp_ns == s.stamp_ns) else {
            return Ok(());
        };
        let frame = self.session.score(s.stamp_ns, &step.estimate, g.pose);
        self.timeline.push(timeline_point(frame, &step));
        Ok(())
    }

    /// Applies the scripted actions that are due (a sweep ahead of their
    /// time, so that no scan straddles a kidnap).
    fn apply_due_actions(&mut self) -> Result<()> {
        while let Some(&(t, a)) = self.actions.get(self.next_action) {
            if t.saturating_sub(self.sweep_ns) > self.emitted {
                break;
            }
            self.next_action += 1;
            match a {
                Action::Lidar(on) => self.sim.set_lidar_enabled(on),
                Action::Slip(f) => self.sim.set_odometry_slip_factor(f)?,
                Action::Kidnap(i) => {
                    let k = &self.sc.kidnaps[i];
                    let mut ev = self.kidnap(k.to, k.route_after.as_ref())?;
                    if let Event::Kidnap { scheduled_s, .. } = &mut ev {
                        *scheduled_s = Some(k.at_s);
                    }
                    self.note_kidnap(ev)?;
                }
            }
        }
        Ok(())
    }

    /// Random kidnaps: a probability rate per metre travelled.
    fn maybe_random_kidnap(&mut self) -> Result<()> {
        let d = self.sim.stats().distance_m;
        if self.sc.random_kidnap_per_m > 0.0 && d > self.last_distance {
            let p = 1.0 - libm::exp(-self.sc.random_kidnap_per_m * (d - self.last_distance));
            let u: f64 = rand::RngExt::random(&mut self.rng);
            if u < p && self.emitted + self.sweep_ns < self.end_ns {
                let ev = self.kidnap(KidnapTarget::Random, None)?;
                self.note_kidnap(ev)?;
            }
        }
        self.last_distance = d;
        Ok(())
    }

    /// Records a kidnap event and keeps its time.
    fn note_kidnap(&mut self, ev: Event) -> Result<()> {
        if let Some(r) = self.recorder.as_mut() {
            r.event(&ev)?;
        }
        self.kidnap_times.push(ev.time_s());
        Ok(())
    }

    /// Teleports the robot to `target` and sets its route after the kidnap
    /// (`route_after`, else the scenario's route from the nearest reachable
    /// waypoint, else standing still).
    fn kidnap(&mut self, target: KidnapTarget, route_after: Option<&Route>) -> Result<Event> {
        let sc = self.sc;
        let here = self.sim.ground_truth_pose();
        let pose = match target {
            KidnapTarget::Pose(p) => p,
            KidnapTarget::Random => random_kidnap_target(sc, here, self.clearance, &mut self.rng)?,
            KidnapTarget::LookAlike => look_alike_target(sc, here, self.clearance)?,
        };
        self.sim
            .teleport(pose)
            .with_context(|| format!("kidnapping the robot to {pose:?}"))?;
        let t_ns = self.sim.physics_time_ns();
        let route = route_after
            .cloned()
            .or_else(|| route_after_kidnap(&sc.world, &sc.route, pose.position(), self.clearance));
        let ok = route.is_some_and(|r| self.sim.set_route(r).is_ok());
        if !ok {
            // Nowhere to go: stop where it stands.
            let stay = Route::new("stop", vec![pose.position()], false)?;
            self.sim.set_route(stay)?;
        }
        Ok(Event::Kidnap {
            t_s: t_ns as f64 * 1e-9,
            t_ns,
            scheduled_s: None,
            random: target == KidnapTarget::Random,
            from: [here.x, here.y, here.yaw],
            to: [pose.x, pose.y, pose.yaw],
        })
    }

    /// The record and trajectories of the finished run.
    fn finish(self, cfg: &LocalizerConfig, seed: u64, wall: Instant) -> RunOutput {
        let sc = self.sc;
        let s = self.session;
        let m = metrics::compute(
            &s.frames,
            &self.kidnap_times,
            metrics::success_after_s(sc.expect.converge_within_s),
        );
        let checks = evaluate(&sc.expect, &m, &s.frames);
        let passed = checks.iter().all(|c| c.passed);
        let record = RunRecord {
            scenario: sc.name.clone(),
            world: sc.world.name.clone(),
            observation: cfg.observation.name().to_string(),
            seed,
            duration_s: sc.duration_s,
            metrics: m,
            global_hz: s.rates.global_hz,
            tracking_hz: s.rates.tracking_hz,
            average_hz: s.rates.average_hz,
            kidnap_times: self.kidnap_times,
            checks,
            passed,
            wall_s: wall.elapsed().as_secs_f64(),
            reexpansions: s.reexpansions,
            injected_particles: s.injected,
            timeline: self.timeline,
        };
        RunOutput {
            record,
            est: s.traj,
            gt: s.gt_traj,
        }
    }
}

/// The scripted actions of `sc` at physics times (nanoseconds): kidnaps,
/// LiDAR blackouts and wheel slips, in time order (a kidnap after the other
/// actions of its instant).
fn scripted_actions(sc: &Scenario) -> Vec<(u64, Action)> {
    let ns = |s: f64| libm::round(s * 1e9) as u64;
    let mut actions: Vec<(u64, Action)> = Vec::new();
    for (i, k) in sc.kidnaps.iter().enumerate() {
        actions.push((ns(k.at_s), Action::Kidnap(i)));
    }
    for &(a, b) in &sc.blackouts {
        actions.push((ns(a), Action::Lidar(false)));
        actions.push((ns(b), Action::Lidar(true)));
    }
    for s in &sc.slips {
        actions.push((ns(s.from_s), Action::Slip(s.factor)));
        actions.push((ns(s.to_s), Action::Slip(1.0)));
    }
    actions.sort_by_key(|(t, a)| (*t, matches!(a, Action::Kidnap(_))));
    actions
}

/// A free pose (map frame) for a random kidnap: clear of the walls, at least
/// [`RANDOM_TARGET_MIN_JUMP`] from `here`, and with a route onward.
fn random_kidnap_target(
    sc: &Scenario,
    here: sim::Pose2,
    clearance: f64,
    rng: &mut Pcg64Mcg,
) -> Result<sim::Pose2> {
    let geometry = &sc.static_world.geometry;
    let bounds = geometry.bounds();
    for _ in 0..200 {
        let Some(p) = geometry.sample_free_pose(rng, bounds, RANDOM_TARGET_CLEARANCE, 1000) else {
            continue;
        };
        if p.position().distance(here.position()) < RANDOM_TARGET_MIN_JUMP {
            continue;
        }
        if route_after_kidnap(&sc.world, &sc.route, p.position(), clearance).is_none() {
            continue;
        }
        return Ok(p);
    }
    anyhow::bail!("found no free, reachable pose for a random kidnap")
}

/// The most similar pose to `here` elsewhere in the static world (the best
/// of `worldgen::ambiguity`'s candidates that keeps
/// [`RANDOM_TARGET_CLEARANCE`] and has a route onward).
fn look_alike_target(sc: &Scenario, here: sim::Pose2, clearance: f64) -> Result<sim::Pose2> {
    let a = worldgen::ambiguity(&sc.static_world, (here.position(), here.yaw));
    a.most_similar
        .iter()
        .filter(|c| {
            sc.static_world
                .geometry
                .is_free(c.position, RANDOM_TARGET_CLEARANCE)
        })
        .find(|c| route_after_kidnap(&sc.world, &sc.route, c.position, clearance).is_some())
        .map(|c| sim::Pose2 {
            x: c.position.x,
            y: c.position.y,
            yaw: planar::wrap_angle(c.yaw),
        })
        .ok_or_else(|| anyhow::anyhow!("found no free, reachable look-alike pose for a kidnap"))
}

/// The timeline point of a scored frame and its filter step.
fn timeline_point(f: &Frame, step: &Step) -> TimelinePoint {
    TimelinePoint {
        particles: step.particles,
        filter_s: if step.updated { step.seconds } else { 0.0 },
        updated: step.updated,
        mean_q: step.stats.mean_log_likelihood,
        w_ratio: if step.stats.w_slow > 0.0 {
            step.stats.w_fast / step.stats.w_slow
        } else {
            0.0
        },
        fit: step.stats.best_fit,
        ..TimelinePoint::of_frame(f)
    }
}

/// Writes the recording of a run to `path`: the `/mcl/*` messages, then every
/// message the recorder wrote to its temporary bag (removed afterwards).
fn write_recording(rec: Recorder, published: &Published, path: &Path) -> Result<()> {
    let tmp = path.with_extension("sim.mcap");
    rec.finish()?;
    let mut w = BagWriter::create(path)?;
    for (t, m) in &published.poses {
        w.write("/mcl/pose", *t, m)?;
    }
    for (t, m) in &published.converged {
        w.write("/mcl/converged", *t, m)?;
    }
    for (t, m) in &published.particles {
        w.write("/mcl/particles", *t, m)?;
    }
    let bag = BagReader::open(&tmp)?;
    for raw in bag.messages()? {
        w.write_raw(&raw?)?;
    }
    w.finish()?;
    drop(bag);
    let _ = std::fs::remove_file(&tmp);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn route_after_kidnap_continues_from_the_nearest_reachable_waypoint() {
        let world = World::load("box_room").unwrap();
        let route = Route::resolve(&world, "square").unwrap();
        // square: (1.5,1) (4.5,1) (4.5,2.5) (1.5,2.5) (1.5,1); nearest to (4.4, 2.4) is index 2.
        let r = route_after_kidnap(&world, &route, DVec2::new(4.4, 2.4), 0.2).unwrap();
        assert_eq!(r.waypoints[0], DVec2::new(4.5, 2.5));
        assert_eq!(r.waypoints[1], DVec2::new(1.5, 2.5));
        // Then back along the route to its start.
        assert_eq!(*r.waypoints.last().unwrap(), DVec2::new(1.5, 1.0));
        assert!(r.validate(&world, 0.2).is_ok());
    }

    #[test]
    fn expectations_are_checked_against_the_metrics() {
        let frames: Vec<Frame> = (0..40)
            .map(|k| {
                let t = k as f64;
                let off = if t < 5.0 || (20.0..23.0).contains(&t) {
                    2.0
                } else {
                    0.02
                };
                Frame {
                    t,
                    est: mcl::Pose2 {
                        x: off,
                        y: 0.0,
                        yaw: 0.0,
                    },
                    gt: mcl::Pose2::default(),
                    declared: t >= 3.0,
                }
            })
            .collect();
        let m = metrics::compute(&frames, &[20.0], metrics::PAPER_SKIP_S);
        let e = Expectations {
            converge_within_s: Some(4.0),
            ate_cm_max: Some(3.0),
            recover_within_s: Some(5.0),
            no_false_convergence: true,
            ..Default::default()
        };
        let c = evaluate(&e, &m, &frames);
        let get = |n: &str| c.iter().find(|c| c.name == n).unwrap().clone();
        // Converged at 5 s > 4 s.
        assert!(!get("converge_within_s").passed);
        assert_eq!(get("converge_within_s").value, Some(5.0));
        assert!(get("ate_cm_max").passed);
        assert_eq!(get("recover_within_s[0]").value, Some(3.0));
        assert!(get("recover_within_s[0]").passed);
        // Declared at 3 and 4 with 2 m error (the kidnap frames are excused).
        assert_eq!(get("no_false_convergence").value, Some(2.0));
        assert!(!get("no_false_convergence").passed);
    }
}
