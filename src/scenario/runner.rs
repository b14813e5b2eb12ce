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
use crate::cmd::localize::{Rates, particles_msg, pose_msg};
use crate::events::{self, Event};
use crate::localizer::{Localizer, LocalizerConfig, MapInputs, ScanData};
use crate::metrics::{self, FALSE_CONVERGENCE_M, Frame, RunMetrics};
use crate::ros::Recorder;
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

/// Planar motion of a constant twist (v m/s, w rad/s) over `dt` seconds, in
/// the frame at its start (exact arc).
pub fn arc(v: f64, w: f64, dt: f64) -> mcl::Pose2 {
    let th = w * dt;
    let d = v * dt;
    let chord = if th.abs() < 1e-9 {
        d
    } else {
        d * libm::sin(0.5 * th) / (0.5 * th)
    };
    mcl::Pose2::new(chord * libm::cos(0.5 * th), chord * libm::sin(0.5 * th), th)
}

/// The odometry pose at `stamp_ns`: the sample extrapolated with its twist.
pub fn odom_at(o: &OdomSample, stamp_ns: u64) -> mcl::Pose2 {
    let p = o.pose;
    if stamp_ns <= o.stamp_ns {
        return p;
    }
    let dt = (stamp_ns - o.stamp_ns) as f64 * 1e-9;
    p.compose(&arc(o.v, o.w, dt))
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
    let mut sim = Simulation::new(&sc.world, sc.route.clone(), sc.sim_config(seed))
        .with_context(|| format!("setting up scenario {}", sc.name))?;
    let mount = sim.base_to_laser();
    let mut loc = Localizer::new(cfg, maps, mount, seed)?;
    let clearance = sim.config().robot.route_clearance;
    let sweep_ns = libm::ceil(sc.lidar.sweep_duration() * 1e9) as u64;
    let slice_ns = libm::round(1e9 / sc.lidar.rate_hz) as u64;
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x6b69_646e_6170_0001);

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
    let mut mcl_poses: Vec<(u64, PoseWithCovarianceStamped)> = Vec::new();
    let mut mcl_converged: Vec<(u64, BoolMsg)> = Vec::new();
    let mut mcl_particles: Vec<(u64, PoseArray)> = Vec::new();
    let mut last_particles_ns: Option<u64> = None;

    // Scripted actions at physics times.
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
    let mut next_action = 0;

    let mut events: Vec<SimEvent> = Vec::new();
    let mut last_odom: Option<OdomSample> = None;
    let mut last_gt: Option<OdomSample> = None;
    let mut frames: Vec<Frame> = Vec::new();
    let mut timeline: Vec<TimelinePoint> = Vec::new();
    let mut est_traj = Vec::new();
    let mut gt_traj = Vec::new();
    let mut rates = Rates::default();
    let mut acc = [0.0; 2];
    let mut kidnap_times: Vec<f64> = Vec::new();
    let mut last_distance = 0.0;
    let mut reexpansions = 0usize;
    let mut injected = 0usize;
    let mut emitted = 0u64;
    let end = sim.end_ns();

    let kidnap = |sim: &mut Simulation,
                  rng: &mut Pcg64Mcg,
                  target: KidnapTarget,
                  route_after: Option<&Route>|
     -> Result<Event> {
        let here = sim.ground_truth_pose();
        let pose = match target {
            KidnapTarget::Pose(p) => p,
            KidnapTarget::Random => {
                let bounds = sc.static_world.geometry.bounds();
                let mut found = None;
                for _ in 0..200 {
                    let Some(p) = sc.static_world.geometry.sample_free_pose(
                        rng,
                        bounds,
                        RANDOM_TARGET_CLEARANCE,
                        1000,
                    ) else {
                        continue;
                    };
                    if p.position().distance(here.position()) < RANDOM_TARGET_MIN_JUMP {
                        continue;
                    }
                    if route_after_kidnap(&sc.world, &sc.route, p.position(), clearance).is_none() {
                        continue;
                    }
                    found = Some(p);
                    break;
                }
                found.context("found no free, reachable pose for a random kidnap")?
            }
        };
        sim.teleport(pose)
            .with_context(|| format!("kidnapping the robot to {pose:?}"))?;
        let t_ns = sim.physics_time_ns();
        let route = route_after
            .cloned()
            .or_else(|| route_after_kidnap(&sc.world, &sc.route, pose.position(), clearance));
        let ok = route.is_some_and(|r| sim.set_route(r).is_ok());
        if !ok {
            // Nowhere to go: stop where it stands.
            let stay = Route::new("stop", vec![pose.position()], false)?;
            sim.set_route(stay)?;
        }
        Ok(Event::Kidnap {
            t_s: t_ns as f64 * 1e-9,
            t_ns,
            scheduled_s: None,
            random: target == KidnapTarget::Random,
            from: [here.x, here.y, here.yaw],
            to: [pose.x, pose.y, pose.yaw],
        })
    };
    // Records a kidnap event and returns its time, seconds.
    let note_kidnap = |ev: Event, recorder: &mut Option<Recorder>| -> Result<f64> {
        if let Some(r) = recorder.as_mut() {
            r.event(&ev)?;
        }
        Ok(ev.time_s())
    };

    while !sim.is_finished() {
        let mut target = (emitted + slice_ns).min(end);
        if let Some(&(t, _)) = actions.get(next_action) {
            target = target.min(t.saturating_sub(sweep_ns).max(emitted));
        }
        let prev = emitted;
        events.clear();
        sim.step_until(target, |ev| events.push(ev.clone()));
        emitted = target;
        for ev in &events {
            if let Some(r) = recorder.as_mut() {
                r.record(ev)?;
            }
            match ev {
                SimEvent::Odometry(o) => last_odom = Some(*o),
                SimEvent::GroundTruth(g) => last_gt = Some(*g),
                SimEvent::Collision(_) => {}
                SimEvent::Scan(s) => {
                    let Some(o) = last_odom else { continue };
                    let n = s.ranges.len();
                    let sweep_s = n.saturating_sub(1) as f64 * s.time_increment as f64;
                    let odom = odom_at(&o, s.stamp_ns);
                    let sweep = arc(o.v, o.w, sweep_s);
                    let step = loc.step(&ScanData::from(s), odom, Some(sweep))?;
                    if step.updated {
                        rates.add(&mut acc, step.phase, step.seconds);
                        reexpansions += usize::from(step.stats.reexpanded);
                        injected += step.stats.injected;
                    }
                    let e = &step.estimate;
                    let t = s.stamp_ns as f64 * 1e-9;
                    est_traj.push(TumPose::planar(s.stamp_ns, e.pose.x, e.pose.y, e.pose.yaw));
                    if recorder.is_some() {
                        mcl_poses.push((s.stamp_ns, pose_msg(s.stamp_ns, e)));
                        let flag = BoolMsg { data: e.converged };
                        mcl_converged.push((s.stamp_ns, flag));
                        if step.updated
                            && last_particles_ns
                                .is_none_or(|l| s.stamp_ns >= l + PARTICLES_PERIOD_NS)
                        {
                            last_particles_ns = Some(s.stamp_ns);
                            mcl_particles.push((
                                s.stamp_ns,
                                particles_msg(
                                    s.stamp_ns,
                                    loc.filter().particles(),
                                    MAX_PARTICLES_OUT,
                                ),
                            ));
                        }
                    }
                    let Some(g) = last_gt.filter(|g| g.stamp_ns == s.stamp_ns) else {
                        continue;
                    };
                    let gt = g.pose;
                    gt_traj.push(TumPose::planar(s.stamp_ns, gt.x, gt.y, gt.yaw));
                    let f = Frame {
                        t,
                        est: e.pose,
                        gt,
                        declared: e.converged,
                    };
                    timeline.push(TimelinePoint {
                        t,
                        est: [e.pose.x, e.pose.y, e.pose.yaw],
                        gt: [gt.x, gt.y, gt.yaw],
                        err_m: f.location_error(),
                        err_deg: f.yaw_error().to_degrees(),
                        particles: step.particles,
                        filter_s: if step.updated { step.seconds } else { 0.0 },
                        updated: step.updated,
                        declared: e.converged,
                        mean_q: step.stats.mean_log_likelihood,
                        w_ratio: if step.stats.w_slow > 0.0 {
                            step.stats.w_fast / step.stats.w_slow
                        } else {
                            0.0
                        },
                        fit: step.stats.best_fit,
                    });
                    frames.push(f);
                }
            }
        }
        if let Some(b) = bar {
            b.inc((target - prev) / 1_000_000);
        }
        // Scripted actions due now.
        while let Some(&(t, a)) = actions.get(next_action) {
            if t.saturating_sub(sweep_ns) > emitted {
                break;
            }
            next_action += 1;
            match a {
                Action::Lidar(on) => sim.set_lidar_enabled(on),
                Action::Slip(f) => sim.set_odometry_slip_factor(f)?,
                Action::Kidnap(i) => {
                    let k = &sc.kidnaps[i];
                    let mut ev = kidnap(&mut sim, &mut rng, k.to, k.route_after.as_ref())?;
                    if let Event::Kidnap { scheduled_s, .. } = &mut ev {
                        *scheduled_s = Some(k.at_s);
                    }
                    kidnap_times.push(note_kidnap(ev, &mut recorder)?);
                }
            }
        }
        // Random kidnaps: probability rate per metre travelled.
        let d = sim.stats().distance_m;
        if sc.random_kidnap_per_m > 0.0 && d > last_distance {
            let p = 1.0 - libm::exp(-sc.random_kidnap_per_m * (d - last_distance));
            let u: f64 = rand::RngExt::random(&mut rng);
            if u < p && emitted + sweep_ns < end {
                let ev = kidnap(&mut sim, &mut rng, KidnapTarget::Random, None)?;
                kidnap_times.push(note_kidnap(ev, &mut recorder)?);
            }
        }
        last_distance = d;
    }
    if let (Some(rec), Some(path)) = (recorder, record) {
        let tmp = path.with_extension("sim.mcap");
        rec.finish()?;
        let mut w = BagWriter::create(path)?;
        for (t, m) in &mcl_poses {
            w.write("/mcl/pose", *t, m)?;
        }
        for (t, m) in &mcl_converged {
            w.write("/mcl/converged", *t, m)?;
        }
        for (t, m) in &mcl_particles {
            w.write("/mcl/particles", *t, m)?;
        }
        let bag = BagReader::open(&tmp)?;
        for raw in bag.messages()? {
            w.write_raw(&raw?)?;
        }
        w.finish()?;
        drop(bag);
        let _ = std::fs::remove_file(&tmp);
    }

    let m = metrics::compute(&frames, &kidnap_times);
    let checks = evaluate(&sc.expect, &m, &frames);
    let passed = checks.iter().all(|c| c.passed);
    let record = RunRecord {
        scenario: sc.name.clone(),
        world: sc.world.name.clone(),
        observation: cfg.observation.name().to_string(),
        seed,
        duration_s: sc.duration_s,
        metrics: m,
        global_hz: rates.global_hz,
        tracking_hz: rates.tracking_hz,
        average_hz: rates.average_hz,
        kidnap_times,
        checks,
        passed,
        wall_s: wall.elapsed().as_secs_f64(),
        reexpansions,
        injected_particles: injected,
        timeline,
    };
    Ok(RunOutput {
        record,
        est: est_traj,
        gt: gt_traj,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_matches_small_step_integration() {
        let (v, w, dt) = (0.7, 0.9, 0.5);
        let mut p = mcl::Pose2::new(0.0, 0.0, 0.0);
        let n = 100_000;
        let h = dt / n as f64;
        for _ in 0..n {
            p = mcl::Pose2::new(
                p.x + v * h * (p.yaw + 0.5 * w * h).cos(),
                p.y + v * h * (p.yaw + 0.5 * w * h).sin(),
                p.yaw + w * h,
            );
        }
        let a = arc(v, w, dt);
        assert!(
            (a.x - p.x).abs() < 1e-9 && (a.y - p.y).abs() < 1e-9,
            "{a:?} {p:?}"
        );
        assert!((a.yaw - 0.45).abs() < 1e-12);
        let s = arc(1.0, 0.0, 2.0);
        assert!((s.x - 2.0).abs() < 1e-12 && s.y == 0.0);
    }

    #[test]
    fn odometry_is_extrapolated_to_the_scan_stamp() {
        let o = OdomSample {
            stamp_ns: 1_000_000_000,
            pose: sim::Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: std::f64::consts::FRAC_PI_2,
            },
            v: 0.5,
            w: 0.0,
        };
        // At or before the sample: the sample itself.
        assert_eq!(
            odom_at(&o, 1_000_000_000),
            mcl::Pose2::new(1.0, 2.0, o.pose.yaw)
        );
        // 10 ms later, driving north at 0.5 m/s: 5 mm further north.
        let p = odom_at(&o, 1_010_000_000);
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 2.005).abs() < 1e-12,
            "{p:?}"
        );
    }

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
        let m = metrics::compute(&frames, &[20.0]);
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
