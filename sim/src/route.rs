//! Waypoint routes and the pure-pursuit path follower.
//!
//! A [`Route`] is a polyline of waypoints in the `map` frame (metres), from a
//! world's named routes, its coverage tour (`mapping`), or a route file:
//!
//! ```toml
//! waypoints = [[1.0, 1.0], [4.0, 1.0], [4.0, 3.0]]
//! loop = false   # optional: drive the polyline closed, forever
//! ```

use crate::geometry::{Pose2, StaticGeometry};
use crate::text::compact;
use crate::world::{MAX_COORDINATE, World};
use planar::wrap_angle_shifted;
use rapier2d::glamx::DVec2;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Error building or checking a route.
#[derive(Debug, thiserror::Error)]
pub enum RouteError {
    /// The route file could not be read.
    #[error("cannot read route file {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    /// The route file is not valid TOML for a route.
    #[error(
        "route file {path} is malformed: {message} (expected `waypoints = [[x, y], ...]` and optional `loop = true`)"
    )]
    Parse { path: String, message: String },
    /// The route has no waypoints.
    #[error("route `{name}` has no waypoints; give at least one [x, y] point")]
    Empty { name: String },
    /// A waypoint is NaN or infinite.
    #[error("route `{name}` waypoint {index} is not finite: ({x}, {y})")]
    NonFinite {
        name: String,
        index: usize,
        x: f64,
        y: f64,
    },
    /// A waypoint lies farther than [`MAX_COORDINATE`] metres from the
    /// origin on an axis.
    #[error(
        "route `{name}` waypoint {index} ({}, {}) lies beyond the world limit of {} m from the origin on either axis (sim::world::MAX_COORDINATE); waypoints are metres in the map frame: check the value",
        compact(*x), compact(*y), compact(MAX_COORDINATE)
    )]
    OutOfRange {
        name: String,
        index: usize,
        x: f64,
        y: f64,
    },
    /// A segment of the route passes through a solid (or closer to one than
    /// the required clearance).
    #[error(
        "route `{name}` segment {segment} from ({:.3}, {:.3}) to ({:.3}, {:.3}) goes through a wall near ({:.3}, {:.3}) (clearance {clearance} m); move or add waypoints to go around it",
        from.x, from.y, to.x, to.y, at.x, at.y
    )]
    ThroughWall {
        name: String,
        /// Index of the segment: segment `i` joins waypoint `i` to `i + 1`
        /// (for the start leg of a simulation, segment 0 starts at the robot).
        segment: usize,
        from: DVec2,
        to: DVec2,
        /// First blocked point found along the segment (`map` frame).
        at: DVec2,
        clearance: f64,
    },
    /// The name is neither `mapping`, a route of the world, nor a readable
    /// file.
    #[error(
        "unknown route `{name}`: not `mapping`, not one of the world's routes [{known}], and no such file"
    )]
    Unknown { name: String, known: String },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RouteFile {
    waypoints: Vec<[f64; 2]>,
    #[serde(default, rename = "loop")]
    looped: bool,
}

/// A waypoint route in the `map` frame (metres).
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// Name for messages (route name or file path).
    pub name: String,
    /// Waypoints, `map` frame (metres).
    pub waypoints: Vec<DVec2>,
    /// Drive the closed polyline forever instead of stopping at the end.
    pub looped: bool,
}

impl Route {
    /// A route from points, checked for emptiness, finiteness and range
    /// (each coordinate within [`MAX_COORDINATE`] metres of the origin).
    pub fn new(name: &str, waypoints: Vec<DVec2>, looped: bool) -> Result<Self, RouteError> {
        if waypoints.is_empty() {
            return Err(RouteError::Empty {
                name: name.to_string(),
            });
        }
        for (index, p) in waypoints.iter().enumerate() {
            if !p.is_finite() {
                return Err(RouteError::NonFinite {
                    name: name.to_string(),
                    index,
                    x: p.x,
                    y: p.y,
                });
            }
            if p.x.abs() > MAX_COORDINATE || p.y.abs() > MAX_COORDINATE {
                return Err(RouteError::OutOfRange {
                    name: name.to_string(),
                    index,
                    x: p.x,
                    y: p.y,
                });
            }
        }
        Ok(Self {
            name: name.to_string(),
            waypoints,
            looped,
        })
    }

    /// Parse a route file's text; `source` names it in errors.
    pub fn from_toml_str(text: &str, source: &str) -> Result<Self, RouteError> {
        let file: RouteFile = toml::from_str(text).map_err(|e| RouteError::Parse {
            path: source.to_string(),
            message: e.message().to_string(),
        })?;
        let pts = file
            .waypoints
            .iter()
            .map(|p| DVec2::new(p[0], p[1]))
            .collect();
        Self::new(source, pts, file.looped)
    }

    /// Read a route file.
    pub fn load(path: &Path) -> Result<Self, RouteError> {
        let text = std::fs::read_to_string(path).map_err(|source| RouteError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// Resolve `spec` against a world: `mapping` is the world's coverage
    /// tour, a name of one of its routes gives that route, anything else is
    /// read as a route file path.
    pub fn resolve(world: &World, spec: &str) -> Result<Self, RouteError> {
        if spec == "mapping" {
            return Self::new("mapping", world.mapping_route.clone(), false);
        }
        if let Some(points) = world.routes.get(spec) {
            return Self::new(spec, points.clone(), false);
        }
        let path = Path::new(spec);
        if path.is_file() {
            return Self::load(path);
        }
        let mut known: Vec<&str> = vec!["mapping"];
        known.extend(world.routes.keys().map(String::as_str));
        Err(RouteError::Unknown {
            name: spec.to_string(),
            known: known.join(", "),
        })
    }

    /// The segments the robot drives, as (from, to) pairs, including the
    /// closing segment of a looped route.
    pub fn segments(&self) -> Vec<(DVec2, DVec2)> {
        let w = &self.waypoints;
        let mut segs: Vec<(DVec2, DVec2)> = w.windows(2).map(|p| (p[0], p[1])).collect();
        if self.looped && w.len() > 2 {
            segs.push((w[w.len() - 1], w[0]));
        }
        segs
    }

    /// Total polyline length (metres), closing segment included if looped.
    pub fn length(&self) -> f64 {
        self.segments().iter().map(|(a, b)| a.distance(*b)).sum()
    }

    /// Check that no segment passes through a solid, keeping `clearance`
    /// metres from every surface.
    pub fn validate(&self, world: &World, clearance: f64) -> Result<(), RouteError> {
        self.validate_geometry(&world.geometry, clearance)
    }

    /// [`Route::validate`] against bare geometry.
    pub fn validate_geometry(
        &self,
        geometry: &StaticGeometry,
        clearance: f64,
    ) -> Result<(), RouteError> {
        for (i, (a, b)) in self.segments().into_iter().enumerate() {
            check_segment(geometry, &self.name, i, a, b, clearance)?;
        }
        Ok(())
    }
}

/// Check one segment; on failure locate the first blocked point.
pub(crate) fn check_segment(
    geometry: &StaticGeometry,
    name: &str,
    segment: usize,
    a: DVec2,
    b: DVec2,
    clearance: f64,
) -> Result<(), RouteError> {
    // `World::segment_clear` is this test on the world's geometry.
    if geometry.segment_clear(a, b, clearance) {
        return Ok(());
    }
    Err(RouteError::ThroughWall {
        name: name.to_string(),
        segment,
        from: a,
        to: b,
        at: first_blocked(geometry, a, b, clearance),
        clearance,
    })
}

/// Most halvings [`first_blocked`] makes: 64 reach below the spacing of
/// `f64` fractions of the segment, so the work per segment is bounded
/// whatever its length.
const MAX_BISECTIONS: usize = 64;

/// First point of the blocked segment `a -> b` closer than `clearance`
/// metres to a solid, to within 0.1 mm (or the 64th halving of the
/// segment). A prefix of a clear segment is clear, so the clear fraction is
/// bisected: at most [`MAX_BISECTIONS`] segment queries, never a walk at a
/// fixed step (which a segment of 10^30 m would make endless).
fn first_blocked(geometry: &StaticGeometry, a: DVec2, b: DVec2, clearance: f64) -> DVec2 {
    if !geometry.is_free(a, clearance) {
        return a;
    }
    let len = a.distance(b);
    // Fractions of the segment: [a, lerp(lo)] is clear, [a, lerp(hi)] is not.
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    for _ in 0..MAX_BISECTIONS {
        if (hi - lo) * len <= 1e-4 {
            break;
        }
        let mid = 0.5 * (lo + hi);
        if geometry.segment_clear(a, a.lerp(b, mid), clearance) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    a.lerp(b, hi)
}

/// Parameters of the pure-pursuit follower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FollowerConfig {
    /// Lookahead distance along the path (metres).
    pub lookahead: f64,
    /// Cruise speed (m/s), further limited by the robot's `v_max`.
    pub cruise_speed: f64,
    /// Heading error (radians) above which the robot stops and turns in
    /// place.
    pub turn_in_place_angle: f64,
    /// Proportional gain of the turn in place (1/s).
    pub turn_gain: f64,
    /// Distance (metres) to the last waypoint at which the route is done.
    pub goal_tolerance: f64,
    /// Deceleration used to plan the stop at the end (m/s^2).
    pub stop_decel: f64,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        Self {
            lookahead: 0.6,
            cruise_speed: 0.7,
            turn_in_place_angle: 0.9,
            turn_gain: 2.5,
            goal_tolerance: 0.1,
            stop_decel: 0.5,
        }
    }
}

impl FollowerConfig {
    /// Check every value; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, value) in [
            ("follower.lookahead", self.lookahead),
            ("follower.cruise_speed", self.cruise_speed),
            ("follower.turn_in_place_angle", self.turn_in_place_angle),
            ("follower.turn_gain", self.turn_gain),
            ("follower.goal_tolerance", self.goal_tolerance),
            ("follower.stop_decel", self.stop_decel),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "{name} must be a positive finite number, got {value}"
                ));
            }
        }
        Ok(())
    }
}

/// Pure-pursuit follower over a polyline (`map` frame).
#[derive(Clone, Debug)]
pub struct PurePursuit {
    path: Vec<DVec2>,
    looped: bool,
    /// Segment a loop continues with after its last segment.
    loop_start: usize,
    /// Current segment index (segment i joins path[i] and path[i+1]).
    seg: usize,
    /// Parameter along the current segment in [0, 1].
    t: f64,
    finished: bool,
}

impl PurePursuit {
    /// Follow `path` (at least one point). For a looped path the closing
    /// segment is added.
    pub fn new(mut path: Vec<DVec2>, looped: bool) -> Self {
        let looped = looped && path.len() > 2;
        if looped {
            path.push(path[0]);
        }
        let finished = path.len() < 2;
        Self {
            path,
            looped,
            loop_start: 0,
            seg: 0,
            t: 0.0,
            finished,
        }
    }

    /// Follow a route from the robot's position `start`: first the leg to
    /// the first waypoint (skipped if already there), then the waypoints; a
    /// looped route then repeats without the leg.
    pub fn from_start(start: DVec2, waypoints: &[DVec2], looped: bool) -> Self {
        let lead_in = waypoints.first().is_some_and(|w| w.distance(start) > 1e-6);
        let mut path = Vec::with_capacity(waypoints.len() + 2);
        if lead_in || waypoints.is_empty() {
            path.push(start);
        }
        path.extend_from_slice(waypoints);
        let loop_len = waypoints.len();
        let looped = looped && loop_len > 2;
        if looped {
            path.push(waypoints[0]);
        } else if path.len() == 1 {
            // Already at the only waypoint: a zero-length path.
            path.push(path[0]);
        }
        let finished = path.len() < 2;
        Self {
            path,
            looped,
            loop_start: usize::from(lead_in),
            seg: 0,
            t: 0.0,
            finished,
        }
    }

    /// True once the robot reached the end of a non-looped path.
    pub fn finished(&self) -> bool {
        self.finished
    }

    fn nseg(&self) -> usize {
        self.path.len().saturating_sub(1)
    }

    fn next_seg(&self, s: usize) -> Option<usize> {
        if s + 1 < self.nseg() {
            Some(s + 1)
        } else if self.looped {
            Some(self.loop_start)
        } else {
            None
        }
    }

    /// Advance the projection of `p` onto the path, searching forward up to
    /// `window` metres of path.
    fn advance_projection(&mut self, p: DVec2, window: f64) {
        let mut best = (f64::INFINITY, self.seg, self.t);
        let mut s = self.seg;
        let mut t0 = self.t;
        let mut travelled = 0.0;
        for _ in 0..=self.nseg() {
            let (a, b) = (self.path[s], self.path[s + 1]);
            let ab = b - a;
            let l2 = ab.length_squared();
            let t = if l2 > 0.0 {
                ((p - a).dot(ab) / l2).clamp(t0, 1.0)
            } else {
                1.0
            };
            let d = p.distance(a + ab * t);
            if d < best.0 - 1e-9 {
                best = (d, s, t);
            }
            travelled += libm::sqrt(l2) * (1.0 - t0);
            if travelled > window {
                break;
            }
            match self.next_seg(s) {
                Some(n) => {
                    s = n;
                    t0 = 0.0;
                }
                None => break,
            }
        }
        self.seg = best.1;
        self.t = best.2;
    }

    /// The point `dist` metres ahead of the current projection, and the
    /// remaining path length from the projection to the end (infinite for a
    /// loop).
    fn lookahead_point(&self, dist: f64) -> (DVec2, f64) {
        let mut s = self.seg;
        let mut t = self.t;
        let mut left = dist;
        let mut found: Option<DVec2> = None;
        let mut remaining = 0.0;
        for _ in 0..=2 * self.nseg() + 2 {
            let (a, b) = (self.path[s], self.path[s + 1]);
            let seg_len = a.distance(b);
            let rest = seg_len * (1.0 - t);
            if found.is_none() {
                if rest >= left && seg_len > 0.0 {
                    found = Some(a.lerp(b, t + left / seg_len));
                } else {
                    left -= rest;
                }
            }
            remaining += rest;
            if found.is_some() && self.looped {
                return (found.unwrap_or(b), f64::INFINITY);
            }
            match self.next_seg(s) {
                Some(n) => {
                    s = n;
                    t = 0.0;
                }
                None => break,
            }
        }
        let end = self.path[self.path.len() - 1];
        (found.unwrap_or(end), remaining)
    }

    /// Command `(v, w)` (m/s, rad/s) for the robot at `pose` (`map` frame).
    /// After the end of a non-looped path it returns (0, 0).
    pub fn command(
        &mut self,
        pose: &Pose2,
        cfg: &FollowerConfig,
        v_max: f64,
        w_max: f64,
    ) -> (f64, f64) {
        if self.finished {
            return (0.0, 0.0);
        }
        let p = DVec2::new(pose.x, pose.y);
        self.advance_projection(p, 2.0 * cfg.lookahead + 1.0);
        let (target, remaining) = self.lookahead_point(cfg.lookahead);
        let end = self.path[self.path.len() - 1];
        if !self.looped && self.seg + 1 == self.nseg() && p.distance(end) < cfg.goal_tolerance {
            self.finished = true;
            return (0.0, 0.0);
        }
        let d = target - p;
        let (s, c) = (libm::sin(pose.yaw), libm::cos(pose.yaw));
        let local = DVec2::new(c * d.x + s * d.y, -s * d.x + c * d.y);
        let dist = local.length().max(1e-6);
        let alpha = libm::atan2(local.y, local.x);
        let v_cap = cfg.cruise_speed.min(v_max);
        if alpha.abs() > cfg.turn_in_place_angle {
            let w = (cfg.turn_gain * wrap_angle_shifted(alpha)).clamp(-w_max, w_max);
            return (0.0, w);
        }
        let kappa = 2.0 * libm::sin(alpha) / dist;
        let mut v = v_cap * (1.0 - 0.7 * alpha.abs() / cfg.turn_in_place_angle);
        if kappa.abs() > 1e-9 {
            v = v.min(w_max / kappa.abs());
        }
        if remaining.is_finite() {
            // Plan the stop at the end of the path; keep a crawl speed so the
            // goal is reached.
            v = v.min(libm::sqrt(2.0 * cfg.stop_decel * remaining.max(0.0)).max(0.05));
        }
        (v, v * kappa)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_route_file() {
        let r = Route::from_toml_str("waypoints = [[0, 0], [1.5, 2]]\nloop = true\n", "r.toml")
            .unwrap();
        assert_eq!(
            r.waypoints,
            vec![DVec2::new(0.0, 0.0), DVec2::new(1.5, 2.0)]
        );
        assert!(r.looped);
        assert!((r.length() - 2.5).abs() < 1e-12);
        assert!(matches!(
            Route::from_toml_str("waypoints = [[0, 0], [1]]", "bad"),
            Err(RouteError::Parse { .. })
        ));
        assert!(matches!(
            Route::from_toml_str("waypoints = []", "empty"),
            Err(RouteError::Empty { .. })
        ));
        assert!(matches!(
            Route::from_toml_str("waypoints = [[0, 0]]\nspeed = 3", "unknown"),
            Err(RouteError::Parse { .. })
        ));
        assert!(matches!(
            Route::from_toml_str("waypoints = [[0, nan]]", "nan"),
            Err(RouteError::NonFinite { .. })
        ));
    }

    /// Kinematic unicycle driven by the follower stays near the path and
    /// reaches the end.
    #[test]
    fn follower_tracks_square_and_stops() {
        let path = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 3.0),
            DVec2::new(0.0, 3.0),
        ];
        let segs: Vec<(DVec2, DVec2)> = path.windows(2).map(|w| (w[0], w[1])).collect();
        let mut pp = PurePursuit::new(path.clone(), false);
        let cfg = FollowerConfig::default();
        let mut pose = Pose2::default();
        let dt = 0.005;
        let mut max_dev: f64 = 0.0;
        for _ in 0..20_000 {
            let (v, w) = pp.command(&pose, &cfg, 0.8, 1.5);
            pose.x += v * dt * pose.yaw.cos();
            pose.y += v * dt * pose.yaw.sin();
            pose.yaw = wrap_angle_shifted(pose.yaw + w * dt);
            let p = DVec2::new(pose.x, pose.y);
            let dev = segs
                .iter()
                .map(|(a, b)| {
                    let ab = *b - *a;
                    let t = ((p - *a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                    p.distance(*a + ab * t)
                })
                .fold(f64::INFINITY, f64::min);
            max_dev = max_dev.max(dev);
            if pp.finished() {
                break;
            }
        }
        assert!(pp.finished(), "did not finish, pose {pose:?}");
        assert!(DVec2::new(pose.x, pose.y).distance(path[3]) < cfg.goal_tolerance + 1e-9);
        assert!(max_dev < 0.3, "max deviation {max_dev}");
    }

    #[test]
    fn looped_route_with_lead_in_stays_on_the_loop() {
        let square = [
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 3.0),
            DVec2::new(0.0, 3.0),
        ];
        let dist_to_loop = |p: DVec2| {
            (0..4)
                .map(|i| {
                    let (a, b) = (square[i], square[(i + 1) % 4]);
                    let ab = b - a;
                    let t = ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0);
                    p.distance(a + ab * t)
                })
                .fold(f64::INFINITY, f64::min)
        };
        let mut pose = Pose2 {
            x: 0.0,
            y: -2.0,
            yaw: 0.0,
        };
        let mut pp = PurePursuit::from_start(DVec2::new(pose.x, pose.y), &square, true);
        let cfg = FollowerConfig::default();
        let dt = 0.005;
        let mut travelled = 0.0;
        for k in 0..12_000 {
            let (v, w) = pp.command(&pose, &cfg, 0.8, 1.5);
            pose.x += v * dt * pose.yaw.cos();
            pose.y += v * dt * pose.yaw.sin();
            pose.yaw = wrap_angle_shifted(pose.yaw + w * dt);
            travelled += v * dt;
            if k > 2_000 {
                let d = dist_to_loop(DVec2::new(pose.x, pose.y));
                assert!(d < 0.3, "left the loop by {d} m at step {k}");
            }
        }
        assert!(!pp.finished());
        // 60 s at up to 0.7 m/s: several laps of 14 m.
        assert!(travelled > 28.0, "{travelled}");
    }
}
