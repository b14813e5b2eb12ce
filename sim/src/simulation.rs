//! The simulation loop: physics, path following, LiDAR, odometry, ground
//! truth and collisions, producing time-ordered events.
//!
//! Time is integer nanoseconds of simulated time. Physics runs at a fixed
//! rate (`physics_hz`, default 200 Hz, whose 5 ms step divides the 25 ms
//! LiDAR and 20 ms odometry periods). Events come out ordered by stamp; at
//! equal stamps: ground truth, odometry, scan, collision. Because a scan is
//! stamped at its first beam but complete only after its sweep, the physics
//! runs one sweep (18.75 ms for the defaults) ahead of the events handed out.
//!
//! Sensor stamps are `round(k * 1e9 / rate)` ns. The LiDAR interpolates the
//! trajectory, so any rate works; the wheel encoders are read at the first
//! physics tick at or after an odometry stamp (exactly at the stamp when the
//! odometry period is a multiple of the physics step, as for the defaults).
//! A teleport applies at the current physics time ([`Simulation::physics_time_ns`]).
//!
//! ```no_run
//! use sim::{Route, SimConfig, Simulation, World};
//! let world = World::load("box_room").unwrap();
//! let route = Route::resolve(&world, "mapping").unwrap();
//! let mut sim = Simulation::new(&world, route, SimConfig::default()).unwrap();
//! sim.run(|event| println!("{}", event.stamp_ns()));
//! ```

use crate::geometry::{Pose2, StaticGeometry};
use crate::lidar::{LaserScan, Lidar, LidarConfig, PoseHistory, PoseSample, Sweep, compose};
use crate::odometry::{OdomSample, OdometryConfig, WheelOdometry};
use crate::physics::{PhysicsError, RobotPhysics};
use crate::robot::{RobotConfig, VelocityLimiter};
use crate::route::{FollowerConfig, PurePursuit, Route, RouteError, check_segment};
use crate::world::{Person, World};
use planar::wrap_angle_shifted;
use rapier2d::glamx::DVec2;
use serde::{Deserialize, Serialize};
use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, VecDeque};
use std::sync::atomic::{self, AtomicUsize};
use std::sync::{Arc, mpsc};

/// A call of [`Simulation::step_until`] that spans at least this many scan
/// periods casts its sweeps on other threads while it runs the physics; a
/// shorter one (a scan or so: the loop of a localizer) casts them itself,
/// since waking a thread would cost more than it saves.
const PARALLEL_SPAN_SCANS: u64 = 2;

/// Sweeps handed to other threads and not yet cast, at most: a few per
/// thread keeps every thread busy, and holds a few hundred kilobytes.
const MAX_SWEEPS_IN_FLIGHT: usize = 16;

/// Configuration of a simulation run. Every field has a default; unknown
/// fields are rejected when deserialized.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// LiDAR model.
    pub lidar: LidarConfig,
    /// Wheel odometry model.
    pub odometry: OdometryConfig,
    /// Robot body and drive limits.
    pub robot: RobotConfig,
    /// Path follower.
    pub follower: FollowerConfig,
    /// Physics rate (Hz); must divide 1e9 (integer-nanosecond steps) and be
    /// at least 100.
    pub physics_hz: u32,
    /// Seed of every random stream.
    pub seed: u64,
    /// Simulated duration (seconds).
    pub duration_s: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            lidar: LidarConfig::default(),
            odometry: OdometryConfig::default(),
            robot: RobotConfig::default(),
            follower: FollowerConfig::default(),
            physics_hz: 200,
            seed: 0,
            duration_s: 60.0,
        }
    }
}

/// Error setting up or changing a simulation.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Duration zero, negative, or not finite.
    #[error("duration must be a positive number of seconds, got {0}")]
    InvalidDuration(f64),
    /// A configuration value is out of range.
    #[error("invalid configuration: {0}")]
    InvalidConfig(String),
    /// The route is malformed or goes through a wall.
    #[error(transparent)]
    Route(#[from] RouteError),
    /// The robot footprint at the start (or teleport) pose overlaps a solid.
    #[error(
        "robot pose ({x:.3}, {y:.3}, yaw {yaw:.3}) puts the robot inside a wall or obstacle; choose a pose in free space"
    )]
    PoseInWall { x: f64, y: f64, yaw: f64 },
    /// The world geometry cannot be turned into physics colliders.
    #[error(transparent)]
    Physics(#[from] PhysicsError),
}

/// The robot touched a static solid (reported when contact begins).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CollisionEvent {
    /// Simulated time (nanoseconds).
    pub stamp_ns: u64,
    /// Ground-truth pose of `base_link` in `map` at that time.
    pub pose: Pose2,
}

/// One output of the simulation.
#[derive(Clone, Debug, PartialEq)]
pub enum SimEvent {
    /// A LiDAR scan (frame `laser`).
    Scan(LaserScan),
    /// Wheel odometry: `base_link` in `odom`, twist in `base_link`.
    Odometry(OdomSample),
    /// Exact pose of `base_link` in `map`, twist in `base_link`; at the
    /// odometry rate and at every scan stamp.
    GroundTruth(OdomSample),
    /// Contact with a static solid began.
    Collision(CollisionEvent),
}

impl SimEvent {
    /// Stamp (nanoseconds of simulated time).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            SimEvent::Scan(s) => s.stamp_ns,
            SimEvent::Odometry(o) | SimEvent::GroundTruth(o) => o.stamp_ns,
            SimEvent::Collision(c) => c.stamp_ns,
        }
    }

    fn rank(&self) -> u8 {
        match self {
            SimEvent::GroundTruth(_) => 0,
            SimEvent::Odometry(_) => 1,
            SimEvent::Scan(_) => 2,
            SimEvent::Collision(_) => 3,
        }
    }
}

/// Summary figures of a run so far.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SimStats {
    /// Simulated time of the events handed out (seconds).
    pub simulated_s: f64,
    /// Physics steps taken.
    pub physics_steps: u64,
    /// Scans produced.
    pub scans: u64,
    /// Collisions (contact onsets).
    pub collisions: u64,
    /// LiDAR rays cast.
    pub rays_cast: u64,
    /// Distance driven by `base_link` (metres).
    pub distance_m: f64,
}

struct Pending(SimEvent, u64);

impl Pending {
    fn key(&self) -> (u64, u8, u64) {
        (self.0.stamp_ns(), self.0.rank(), self.1)
    }
}
impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.key() == other.key()
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key().cmp(&other.key())
    }
}

/// Periodic stamps `round(k * 1e9 / rate)` nanoseconds.
#[derive(Clone, Copy, Debug)]
struct Clock {
    rate_hz: f64,
    k: u64,
}

impl Clock {
    fn new(rate_hz: f64) -> Self {
        Self { rate_hz, k: 0 }
    }
    fn next_ns(&self) -> u64 {
        libm::round(self.k as f64 * 1e9 / self.rate_hz) as u64
    }
    fn advance(&mut self) {
        self.k += 1;
    }
    /// The nominal period (nanoseconds).
    fn period_ns(&self) -> u64 {
        libm::round(1e9 / self.rate_hz) as u64
    }
}

/// A running simulation.
pub struct Simulation {
    cfg: SimConfig,
    start: Pose2,
    geometry: StaticGeometry,
    people: Arc<[Person]>,
    physics: RobotPhysics,
    limiter: VelocityLimiter,
    follower: PurePursuit,
    lidar: Lidar,
    lidar_enabled: bool,
    odometry: WheelOdometry,
    history: PoseHistory,
    /// Complete sweeps not yet cast (all are cast before events are handed
    /// out).
    due_sweeps: Vec<Sweep>,
    epoch: u32,
    step_ns: u64,
    end_ns: u64,
    sweep_ns: u64,
    now_ns: u64,
    /// Events with stamps up to here have been handed out.
    emitted_ns: Option<u64>,
    odom_clock: Clock,
    scan_clock: Clock,
    scan_gt_clock: Clock,
    /// Recent ground-truth stamps, to publish coinciding ones once.
    recent_gt: VecDeque<u64>,
    /// Body-frame velocity of the last physics step (m/s, rad/s).
    last_twist: (f64, f64),
    in_contact: bool,
    pending: BinaryHeap<Reverse<Pending>>,
    seq: u64,
    stats: SimStats,
}

impl std::fmt::Debug for Simulation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulation")
            .field("now_ns", &self.now_ns)
            .field("end_ns", &self.end_ns)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// True if the robot footprint at `pose` (`map`) is clear of every solid:
/// the centre is in free space and no outline edge touches a solid (exact
/// segment distances, so thin walls across the body are caught too).
fn footprint_free(geometry: &StaticGeometry, robot: &RobotConfig, pose: &Pose2) -> bool {
    let (s, c) = (libm::sin(pose.yaw), libm::cos(pose.yaw));
    let to_map = |(x, y): (f64, f64)| DVec2::new(pose.x + c * x - s * y, pose.y + s * x + c * y);
    if geometry.signed_distance(to_map((0.0, 0.0))) <= 0.0 {
        return false;
    }
    let (hx, hy) = (0.5 * robot.length, 0.5 * robot.width);
    let corners = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)].map(to_map);
    (0..4).all(|i| geometry.segment_distance(corners[i], corners[(i + 1) % 4]) > 0.0)
}

impl Simulation {
    /// Set up a run of `route` in `world`, with the robot at `world.start`.
    ///
    /// Errors: bad duration or configuration values, a route segment (or the
    /// leg from the start pose to the first waypoint) through a wall, a start
    /// pose inside a solid.
    pub fn new(world: &World, route: Route, cfg: SimConfig) -> Result<Self, SimError> {
        if !(cfg.duration_s.is_finite() && cfg.duration_s > 0.0) {
            return Err(SimError::InvalidDuration(cfg.duration_s));
        }
        if cfg.duration_s > 1e7 {
            return Err(SimError::InvalidConfig(format!(
                "duration_s {} is too long (at most 1e7 s)",
                cfg.duration_s
            )));
        }
        cfg.lidar.validate().map_err(SimError::InvalidConfig)?;
        cfg.odometry.validate().map_err(SimError::InvalidConfig)?;
        cfg.robot.validate().map_err(SimError::InvalidConfig)?;
        cfg.follower.validate().map_err(SimError::InvalidConfig)?;
        if cfg.physics_hz < 100 || cfg.physics_hz > 10_000 || 1_000_000_000 % cfg.physics_hz != 0 {
            return Err(SimError::InvalidConfig(format!(
                "physics_hz must be between 100 and 10000 and divide 1e9 (e.g. 200, 250, 500, 1000), got {}",
                cfg.physics_hz
            )));
        }
        let start = world.start;
        if ![start.x, start.y, start.yaw].iter().all(|v| v.is_finite())
            || !footprint_free(&world.geometry, &cfg.robot, &start)
        {
            return Err(SimError::PoseInWall {
                x: start.x,
                y: start.y,
                yaw: start.yaw,
            });
        }
        // The fields are public: re-check emptiness and finiteness.
        let route = Route::new(&route.name, route.waypoints, route.looped)?;
        let clearance = cfg.robot.route_clearance;
        let start_p = DVec2::new(start.x, start.y);
        check_first_leg(
            &world.geometry,
            &route,
            start_p,
            "the start pose",
            clearance,
        )?;
        route.validate(world, clearance)?;

        let step_ns = 1_000_000_000 / cfg.physics_hz as u64;
        let physics = RobotPhysics::new(&world.geometry, start, &cfg.robot, step_ns as f64 * 1e-9)?;
        // The leg from the start pose, then the route (a loop repeats
        // without the leg).
        let follower = PurePursuit::from_start(start_p, &route.waypoints, route.looped);
        let lidar = Lidar::new(cfg.lidar.clone(), &world.geometry, cfg.seed);
        let odometry = WheelOdometry::new(cfg.odometry.clone(), cfg.seed);
        let sweep_ns = libm::ceil(cfg.lidar.sweep_duration() * 1e9) as u64;
        let end_ns = libm::round(cfg.duration_s * 1e9) as u64;
        let mut history = PoseHistory::new();
        // The physics pose (f32-rounded start) is the ground truth from t = 0.
        let p0 = physics.pose();
        history.push(PoseSample {
            t: 0.0,
            x: p0.x,
            y: p0.y,
            yaw: physics.yaw_unwrapped(),
            epoch: 0,
        });
        Ok(Self {
            odom_clock: Clock::new(cfg.odometry.rate_hz),
            scan_clock: Clock::new(cfg.lidar.rate_hz),
            scan_gt_clock: Clock::new(cfg.lidar.rate_hz),
            start,
            geometry: world.geometry.clone(),
            people: world.people.clone().into(),
            physics,
            limiter: VelocityLimiter::default(),
            follower,
            lidar,
            lidar_enabled: true,
            odometry,
            history,
            due_sweeps: Vec::new(),
            epoch: 0,
            step_ns,
            end_ns,
            sweep_ns,
            now_ns: 0,
            emitted_ns: None,
            recent_gt: VecDeque::new(),
            last_twist: (0.0, 0.0),
            in_contact: false,
            pending: BinaryHeap::new(),
            seq: 0,
            stats: SimStats::default(),
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// Static transform `base_link -> laser` (pose of the laser in
    /// `base_link`).
    pub fn base_to_laser(&self) -> Pose2 {
        self.cfg.lidar.mount()
    }

    /// Start pose of `base_link` in `map`: the origin of the `odom` frame
    /// (the static part of `map -> odom` before any drift or teleport).
    pub fn start_pose(&self) -> Pose2 {
        self.start
    }

    /// Physics time (nanoseconds); runs up to one sweep ahead of the events.
    pub fn physics_time_ns(&self) -> u64 {
        self.now_ns
    }

    /// End of the run (nanoseconds).
    pub fn end_ns(&self) -> u64 {
        self.end_ns
    }

    /// True once every event up to the end has been handed out.
    pub fn is_finished(&self) -> bool {
        self.emitted_ns.is_some_and(|t| t >= self.end_ns) && self.pending.is_empty()
    }

    /// True once the robot reached the end of a non-looped route.
    pub fn route_finished(&self) -> bool {
        self.follower.finished()
    }

    /// Exact pose of `base_link` in `map` at the current physics time.
    pub fn ground_truth_pose(&self) -> Pose2 {
        self.physics.pose()
    }

    /// Summary figures so far.
    pub fn stats(&self) -> SimStats {
        let mut s = self.stats;
        s.simulated_s = self.emitted_ns.unwrap_or(0) as f64 * 1e-9;
        s.rays_cast = self.lidar.rays_cast();
        s.distance_m = self.odometry.distance();
        s
    }

    /// Enable or disable the LiDAR (no scans while disabled; the other
    /// sensors keep running).
    pub fn set_lidar_enabled(&mut self, enabled: bool) {
        self.lidar_enabled = enabled;
    }

    /// Scale the odometry's random wheel slip by `factor` from the current
    /// physics time on (1 restores the configured slip). Errors if `factor`
    /// is negative or not finite.
    pub fn set_odometry_slip_factor(&mut self, factor: f64) -> Result<(), SimError> {
        self.odometry
            .set_slip_factor(factor)
            .map_err(SimError::InvalidConfig)
    }

    /// Replace the route: the robot drives from where it is (at the current
    /// physics time) to the first waypoint, then along the route. The leg and
    /// the route are checked against the walls like in [`Simulation::new`].
    pub fn set_route(&mut self, route: Route) -> Result<(), SimError> {
        let route = Route::new(&route.name, route.waypoints, route.looped)?;
        let p = self.physics.pose();
        let here = DVec2::new(p.x, p.y);
        let clearance = self.cfg.robot.route_clearance;
        check_first_leg(&self.geometry, &route, here, "the robot", clearance)?;
        route.validate_geometry(&self.geometry, clearance)?;
        self.follower = PurePursuit::from_start(here, &route.waypoints, route.looped);
        Ok(())
    }

    /// Move the robot instantly to `pose` (`map` frame) at the current
    /// physics time and stop it. The wheels do not turn, so odometry does not
    /// see the jump (a kidnapping). The route follower keeps its progress and
    /// steers back toward its path; use [`Simulation::set_route`] to give a
    /// new one.
    pub fn teleport(&mut self, pose: Pose2) -> Result<(), SimError> {
        if ![pose.x, pose.y, pose.yaw].iter().all(|v| v.is_finite())
            || !footprint_free(&self.geometry, &self.cfg.robot, &pose)
        {
            return Err(SimError::PoseInWall {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
            });
        }
        self.physics.teleport(pose);
        self.limiter.reset();
        self.last_twist = (0.0, 0.0);
        self.epoch += 1;
        let p = self.physics.pose();
        self.history.push(PoseSample {
            t: self.now_ns as f64 * 1e-9,
            x: p.x,
            y: p.y,
            yaw: self.physics.yaw_unwrapped(),
            epoch: self.epoch,
        });
        Ok(())
    }

    fn push(&mut self, e: SimEvent) {
        self.seq += 1;
        self.pending.push(Reverse(Pending(e, self.seq)));
    }

    fn push_ground_truth(&mut self, stamp_ns: u64) {
        if self.recent_gt.contains(&stamp_ns) {
            return;
        }
        self.recent_gt.push_back(stamp_ns);
        if self.recent_gt.len() > 8 {
            self.recent_gt.pop_front();
        }
        let Some(pose) = self.history.pose_at(stamp_ns as f64 * 1e-9) else {
            return;
        };
        self.push(SimEvent::GroundTruth(OdomSample {
            stamp_ns,
            pose,
            v: self.last_twist.0,
            w: self.last_twist.1,
        }));
    }

    /// Publish everything due at the current physics time.
    fn publish_due(&mut self) {
        let now = self.now_ns;
        while self.odom_clock.next_ns() <= now && self.odom_clock.next_ns() <= self.end_ns {
            let stamp = self.odom_clock.next_ns();
            self.odom_clock.advance();
            self.push_ground_truth(stamp);
            let sample = self.odometry.publish(stamp);
            self.push(SimEvent::Odometry(sample));
        }
        while self.scan_gt_clock.next_ns() <= now
            && self.scan_gt_clock.next_ns() + self.sweep_ns <= self.end_ns
        {
            let stamp = self.scan_gt_clock.next_ns();
            self.scan_gt_clock.advance();
            if self.lidar_enabled {
                self.push_ground_truth(stamp);
            }
        }
        while self.scan_clock.next_ns() + self.sweep_ns <= now {
            let stamp = self.scan_clock.next_ns();
            self.scan_clock.advance();
            if self.lidar_enabled
                && let Some(sweep) = self.lidar.sweep(stamp, &self.history)
            {
                self.due_sweeps.push(sweep);
            }
        }
        let keep_from = self.scan_clock.next_ns().min(now) as f64 * 1e-9;
        self.history.trim_before(keep_from);
    }

    /// Queue a cast scan.
    fn push_scan(&mut self, scan: Option<LaserScan>) {
        if let Some(scan) = scan {
            self.stats.scans += 1;
            self.push(SimEvent::Scan(scan));
        }
    }

    /// Physics steps up to `target_ns`, casting each due sweep at once.
    fn advance_casting_inline(&mut self, target_ns: u64) {
        loop {
            for sweep in std::mem::take(&mut self.due_sweeps) {
                let scan = sweep.cast(&self.people);
                self.push_scan(scan);
            }
            if self.now_ns >= target_ns {
                break;
            }
            self.physics_step();
            self.publish_due();
        }
    }

    /// Physics steps up to `target_ns` on this thread while the due sweeps
    /// are cast on the others; the scans are queued once all are cast. When
    /// the casting falls [`MAX_SWEEPS_IN_FLIGHT`] behind, this thread casts
    /// too, which bounds the sweeps held.
    fn advance_casting_beside(&mut self, target_ns: u64) {
        let (done, cast) = mpsc::channel();
        let in_flight = AtomicUsize::new(0);
        rayon::in_place_scope(|scope| {
            loop {
                for sweep in self.due_sweeps.drain(..) {
                    let cast_one = {
                        let (people, done) = (Arc::clone(&self.people), done.clone());
                        move || {
                            let scan = sweep.cast(&people);
                            // The receiver outlives the scope.
                            let _ = done.send(scan);
                        }
                    };
                    if in_flight.load(atomic::Ordering::Acquire) >= MAX_SWEEPS_IN_FLIGHT {
                        cast_one();
                        continue;
                    }
                    in_flight.fetch_add(1, atomic::Ordering::AcqRel);
                    let in_flight = &in_flight;
                    scope.spawn(move |_| {
                        cast_one();
                        in_flight.fetch_sub(1, atomic::Ordering::AcqRel);
                    });
                }
                if self.now_ns >= target_ns {
                    break;
                }
                self.physics_step();
                self.publish_due();
            }
        });
        drop(done);
        // The event queue puts them in stamp order.
        for scan in cast {
            self.push_scan(scan);
        }
    }

    /// One physics step: follow the route, move, sense.
    fn physics_step(&mut self) {
        let before = self.physics.pose();
        let yaw_before = self.physics.yaw_unwrapped();
        let (v_cmd, w_cmd) = self.follower.command(
            &before,
            &self.cfg.follower,
            self.cfg.robot.v_max,
            self.cfg.robot.w_max,
        );
        let dt = self.step_ns as f64 * 1e-9;
        let (v, w) = self.limiter.apply(&self.cfg.robot, v_cmd, w_cmd, dt);
        let contact = self.physics.step(v, w);
        self.now_ns += self.step_ns;
        self.stats.physics_steps += 1;
        let after = self.physics.pose();
        let yaw_after = self.physics.yaw_unwrapped();
        self.history.push(PoseSample {
            t: self.now_ns as f64 * 1e-9,
            x: after.x,
            y: after.y,
            yaw: yaw_after,
            epoch: self.epoch,
        });
        // True motion over the step, for the wheels and the twist.
        let dyaw = yaw_after - yaw_before;
        let mid = wrap_angle_shifted(yaw_before + 0.5 * dyaw);
        let ds = (after.x - before.x) * libm::cos(mid) + (after.y - before.y) * libm::sin(mid);
        self.odometry.integrate_true_motion(ds, dyaw);
        self.last_twist = (ds / dt, dyaw / dt);
        if contact && !self.in_contact {
            self.stats.collisions += 1;
            self.push(SimEvent::Collision(CollisionEvent {
                stamp_ns: self.now_ns,
                pose: after,
            }));
        }
        self.in_contact = contact;
    }

    fn emit_until(&mut self, t_ns: u64, on_event: &mut impl FnMut(&SimEvent)) {
        while let Some(Reverse(top)) = self.pending.peek() {
            if top.0.stamp_ns() > t_ns {
                break;
            }
            let Some(Reverse(Pending(e, _))) = self.pending.pop() else {
                break;
            };
            on_event(&e);
        }
        self.emitted_ns = Some(self.emitted_ns.map_or(t_ns, |e| e.max(t_ns)));
    }

    /// Advance until every event stamped at or before `t_ns` (clamped to the
    /// end of the run) has been handed to `on_event`, in stamp order.
    pub fn step_until(&mut self, t_ns: u64, mut on_event: impl FnMut(&SimEvent)) {
        let t_ns = t_ns.min(self.end_ns);
        if self.emitted_ns.is_none() {
            // Events at t = 0 (before any motion).
            self.publish_due();
        }
        // Physics must run one sweep ahead so scans stamped <= t are complete.
        let target = (t_ns + self.sweep_ns).min(self.end_ns);
        // Sweeps are cast beside the physics when the call spans several;
        // the scans are the same either way.
        if target.saturating_sub(self.now_ns) >= PARALLEL_SPAN_SCANS * self.scan_clock.period_ns() {
            self.advance_casting_beside(target);
        } else {
            self.advance_casting_inline(target);
        }
        self.emit_until(t_ns, &mut on_event);
    }

    /// Run to the end, handing every event to `on_event` in stamp order.
    pub fn run(&mut self, mut on_event: impl FnMut(&SimEvent)) -> SimStats {
        let end = self.end_ns;
        self.step_until(end, &mut on_event);
        self.stats()
    }

    /// Laser pose (`map`) at time `t` seconds, if still in the recent
    /// trajectory history (for checks against the LiDAR).
    pub fn laser_pose_at(&self, t: f64) -> Option<Pose2> {
        self.history
            .pose_at(t)
            .map(|b| compose(&b, &self.cfg.lidar.mount()))
    }
}

/// Checks the leg from `from` (map frame, metres; named `what` in the error)
/// to the route's first waypoint against the walls with `clearance` metres,
/// when the two are apart.
fn check_first_leg(
    geometry: &StaticGeometry,
    route: &Route,
    from: DVec2,
    what: &str,
    clearance: f64,
) -> Result<(), SimError> {
    if from.distance(route.waypoints[0]) <= 1e-6 {
        return Ok(());
    }
    check_segment(
        geometry,
        &format!("{} (leg from {what})", route.name),
        0,
        from,
        route.waypoints[0],
        clearance,
    )?;
    Ok(())
}
