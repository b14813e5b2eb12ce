//! UTM-30LX-style 2D LiDAR.
//!
//! Beams are cast in the `laser` frame, mounted at [`LidarConfig::mount`] on
//! `base_link`. The sweep takes time: beam `i` is taken at
//! `stamp + i * time_increment` (ROS convention: the header stamp is the time
//! of the first beam, `time_increment = scan_time / beams_per_revolution`),
//! from the laser pose at that instant, interpolated between physics states.
//! Dynamic obstacles (people) are discs at their position at each beam's time.
//!
//! Ranges follow REP 117: `+Inf` for no return within `range_max`, `-Inf`
//! for a return closer than `range_min`, `NaN` for a dropout.
//!
//! # Ray casting
//! A scan is 1081 rays from nearly the same origin (the laser moves at most
//! a few centimetres during a sweep), so the caster works per scan, not per
//! ray: it visits clusters of wall edges nearest first, maps each edge's
//! angular extent (widened for the origin's motion and the sweep's rotation)
//! to the range of beams that can hit it, and skips clusters that lie behind
//! the returns found so far. Every candidate beam is intersected exactly, from
//! its own origin and direction, so the result equals a per-ray cast.
//!
//! # Glass
//! Surfaces of [`SolidKind::Glass`] solids return a beam only when its angle
//! of incidence is at most
//! [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE)
//! (20 degrees); other beams pass through them. Whether a beam returns depends only on its direction
//! and the surface, never on what it passed before, so a scan is still the
//! nearest returning surface per beam, as in [`StaticGeometry::ray_cast`].

use crate::geometry::{
    GLASS_MIN_COS, Pose2, Shape, SolidKind, StaticGeometry, point_segment_distance,
};
use crate::noise::{NoiseRng, Stream};
use crate::world::Person;
use rapier2d::glamx::DVec2;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::f64::consts::PI;
use std::sync::Arc;

mod edge_beams;

/// LiDAR parameters. Defaults: Hokuyo UTM-30LX.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Angle of the first beam in the `laser` frame (radians).
    pub angle_min: f64,
    /// Angle of the last beam in the `laser` frame (radians).
    pub angle_max: f64,
    /// Angle between beams (radians).
    pub angle_increment: f64,
    /// Scan rate (Hz); one revolution takes `1 / rate_hz` seconds.
    pub rate_hz: f64,
    /// Minimum valid range (metres).
    pub range_min: f64,
    /// Maximum range (metres).
    pub range_max: f64,
    /// Range noise standard deviation below `sigma_switch_range` (metres).
    pub sigma_near: f64,
    /// Range noise standard deviation at and beyond `sigma_switch_range`
    /// (metres).
    pub sigma_far: f64,
    /// True range (metres) at which the noise switches from near to far.
    pub sigma_switch_range: f64,
    /// Probability that a beam returns NaN.
    pub dropout_probability: f64,
    /// Mount position of the `laser` frame on `base_link`, x (metres).
    pub mount_x: f64,
    /// Mount position of the `laser` frame on `base_link`, y (metres).
    pub mount_y: f64,
    /// Mount yaw of the `laser` frame on `base_link` (radians).
    pub mount_yaw: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        Self {
            angle_min: -135.0_f64.to_radians(),
            angle_max: 135.0_f64.to_radians(),
            angle_increment: 0.25_f64.to_radians(),
            rate_hz: 40.0,
            range_min: 0.1,
            range_max: 30.0,
            sigma_near: 0.03,
            sigma_far: 0.05,
            sigma_switch_range: 10.0,
            dropout_probability: 0.001,
            mount_x: 0.2,
            mount_y: 0.0,
            mount_yaw: 0.0,
        }
    }
}

impl LidarConfig {
    /// The same sensor without range noise and dropouts: exact ranges.
    pub fn noiseless(mut self) -> Self {
        self.sigma_near = 0.0;
        self.sigma_far = 0.0;
        self.dropout_probability = 0.0;
        self
    }

    /// Number of beams per scan (1081 for the defaults).
    pub fn num_beams(&self) -> usize {
        (((self.angle_max - self.angle_min) / self.angle_increment) + 1e-6).floor() as usize + 1
    }

    /// Beams in a full revolution (1440 for 0.25 deg).
    pub fn beams_per_revolution(&self) -> f64 {
        2.0 * PI / self.angle_increment
    }

    /// Time between consecutive beams (seconds).
    pub fn time_increment(&self) -> f64 {
        1.0 / (self.rate_hz * self.beams_per_revolution())
    }

    /// Time of one revolution (seconds), ROS `scan_time`.
    pub fn scan_time(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Time from the first to the last beam of a scan (seconds).
    pub fn sweep_duration(&self) -> f64 {
        (self.num_beams() - 1) as f64 * self.time_increment()
    }

    /// Pose of `laser` in `base_link`.
    pub fn mount(&self) -> Pose2 {
        Pose2 {
            x: self.mount_x,
            y: self.mount_y,
            yaw: self.mount_yaw,
        }
    }

    /// Check every value; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let finite = [
            ("lidar.angle_min", self.angle_min),
            ("lidar.angle_max", self.angle_max),
            ("lidar.mount_x", self.mount_x),
            ("lidar.mount_y", self.mount_y),
            ("lidar.mount_yaw", self.mount_yaw),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return Err(format!("{name} must be finite, got {v}"));
            }
        }
        for (name, v) in [
            ("lidar.angle_increment", self.angle_increment),
            ("lidar.rate_hz", self.rate_hz),
            ("lidar.range_max", self.range_max),
            ("lidar.sigma_switch_range", self.sigma_switch_range),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive finite number, got {v}"));
            }
        }
        for (name, v) in [
            ("lidar.range_min", self.range_min),
            ("lidar.sigma_near", self.sigma_near),
            ("lidar.sigma_far", self.sigma_far),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {v}"));
            }
        }
        if self.range_min >= self.range_max {
            return Err(format!(
                "lidar.range_min ({}) must be below lidar.range_max ({})",
                self.range_min, self.range_max
            ));
        }
        if !(0.0..=1.0).contains(&self.dropout_probability) {
            return Err(format!(
                "lidar.dropout_probability must be in [0, 1], got {}",
                self.dropout_probability
            ));
        }
        if self.angle_max < self.angle_min {
            return Err(format!(
                "lidar.angle_max ({}) must be >= lidar.angle_min ({})",
                self.angle_max, self.angle_min
            ));
        }
        if self.angle_max - self.angle_min > 2.0 * PI + 1e-9 {
            return Err("lidar field of view (angle_max - angle_min) must be at most 2 pi".into());
        }
        if self.num_beams() > 100_000 {
            return Err(format!(
                "lidar has {} beams per scan; at most 100000 are supported (increase angle_increment)",
                self.num_beams()
            ));
        }
        if self.sweep_duration() >= self.scan_time() + 1e-12 {
            return Err("lidar sweep must fit in one scan period".into());
        }
        Ok(())
    }
}

pub use planar::LaserScan;

/// One sample of the robot trajectory (`base_link` in `map`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseSample {
    /// Simulated time (seconds).
    pub t: f64,
    /// Position (metres).
    pub x: f64,
    /// Position (metres).
    pub y: f64,
    /// Yaw (radians), unwrapped: continuous between samples of one epoch.
    pub yaw: f64,
    /// Teleports start a new epoch; samples of different epochs are never
    /// interpolated.
    pub epoch: u32,
}

/// Recent trajectory of `base_link`, linearly interpolated between physics
/// states (the physics integrates constant velocities over each step, so
/// this is the body's actual motion).
#[derive(Clone, Debug, Default)]
pub struct PoseHistory {
    samples: VecDeque<PoseSample>,
}

impl PoseHistory {
    /// Empty history.
    pub fn new() -> Self {
        Self::default()
    }

    /// Append a sample; times must not decrease.
    pub fn push(&mut self, s: PoseSample) {
        debug_assert!(self.samples.back().is_none_or(|b| b.t <= s.t));
        self.samples.push_back(s);
    }

    /// Drop samples no longer needed for times at or after `t` (seconds).
    pub fn trim_before(&mut self, t: f64) {
        while self.samples.len() > 2 && self.samples[1].t <= t {
            self.samples.pop_front();
        }
    }

    /// The samples that place every time in `[t0, t1]` (seconds), as a
    /// history of their own, or `None` if this history does not cover that
    /// span (from its first sample to its last, inclusive).
    fn covering(&self, t0: f64, t1: f64) -> Option<PoseHistory> {
        let last = self.samples.back()?;
        if t1 > last.t {
            return None;
        }
        let from = self.locate(t0)?;
        let to = self.locate(t1)?;
        Some(PoseHistory {
            samples: self
                .samples
                .range(from..(to + 2).min(self.samples.len()))
                .copied()
                .collect(),
        })
    }

    /// Samples held.
    pub fn samples(&self) -> &VecDeque<PoseSample> {
        &self.samples
    }

    /// Index `k` of the interval `[k, k+1]` used for time `t`, or the last
    /// sample if `t` is at or past it. Samples of a newer epoch win at equal
    /// times.
    fn locate(&self, t: f64) -> Option<usize> {
        let n = self.samples.len();
        if n == 0 || t < self.samples[0].t {
            return None;
        }
        // Last index with samples[k].t <= t.
        let k = self.samples.partition_point(|s| s.t <= t) - 1;
        Some(k)
    }

    /// Interpolated sample at time `t` (seconds); `None` outside the history
    /// (before the first sample or after the last).
    pub fn sample_at(&self, t: f64) -> Option<PoseSample> {
        let k = self.locate(t)?;
        let a = self.samples[k];
        if k + 1 == self.samples.len() {
            return (t == a.t).then_some(a);
        }
        let b = self.samples[k + 1];
        if b.epoch != a.epoch || b.t <= a.t {
            return Some(a);
        }
        let f = (t - a.t) / (b.t - a.t);
        Some(PoseSample {
            t,
            x: a.x + (b.x - a.x) * f,
            y: a.y + (b.y - a.y) * f,
            yaw: a.yaw + (b.yaw - a.yaw) * f,
            epoch: a.epoch,
        })
    }

    /// Interpolated `base_link` pose in `map` at time `t` (seconds), yaw
    /// wrapped to (-pi, pi].
    pub fn pose_at(&self, t: f64) -> Option<Pose2> {
        self.sample_at(t).map(|s| Pose2 {
            x: s.x,
            y: s.y,
            yaw: planar::wrap_angle_shifted(s.yaw),
        })
    }
}

/// Compose poses: `a * b` (b expressed in a's frame).
pub fn compose(a: &Pose2, b: &Pose2) -> Pose2 {
    let (s, c) = (libm::sin(a.yaw), libm::cos(a.yaw));
    Pose2 {
        x: a.x + c * b.x - s * b.y,
        y: a.y + s * b.x + c * b.y,
        yaw: planar::wrap_angle_shifted(a.yaw + b.yaw),
    }
}

/// (cos x, sin x) for small |x| by Taylor series (exact to double precision
/// for |x| < 0.05: the first omitted terms are below 1e-24), libm otherwise.
#[inline]
fn cos_sin_small(x: f64) -> (f64, f64) {
    if x.abs() < TINY_TURN {
        cos_sin_tiny(x)
    } else if x.abs() < 0.05 {
        let x2 = x * x;
        let c = 1.0
            - x2 * (1.0 / 2.0
                - x2 * (1.0 / 24.0
                    - x2 * (1.0 / 720.0 - x2 * (1.0 / 40_320.0 - x2 * (1.0 / 3_628_800.0)))));
        let s = x
            * (1.0
                - x2 * (1.0 / 6.0
                    - x2 * (1.0 / 120.0
                        - x2 * (1.0 / 5_040.0
                            - x2 * (1.0 / 362_880.0 - x2 * (1.0 / 39_916_800.0))))));
        (c, s)
    } else {
        (libm::cos(x), libm::sin(x))
    }
}

/// Below this |x| (radians), [`cos_sin_small`] takes [`cos_sin_tiny`].
const TINY_TURN: f64 = 0.01;

/// (cos x, sin x) for |x| < [`TINY_TURN`] by Taylor series (omitted terms
/// below 3e-21); branch-free, so loops of it vectorize.
#[inline(always)]
fn cos_sin_tiny(x: f64) -> (f64, f64) {
    let x2 = x * x;
    let c = 1.0 - x2 * (1.0 / 2.0 - x2 * (1.0 / 24.0 - x2 * (1.0 / 720.0)));
    let s = x * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 * (1.0 / 5_040.0))));
    (c, s)
}

#[inline]
fn cross(a: DVec2, b: DVec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Wrap to [0, 2 pi).
#[inline]
fn wrap_2pi(a: f64) -> f64 {
    let r = a - 2.0 * PI * libm::floor(a / (2.0 * PI));
    if r >= 2.0 * PI { 0.0 } else { r }
}

/// A polygon edge (`map` frame, metres).
#[derive(Clone, Copy, Debug)]
struct Edge {
    a: DVec2,
    b: DVec2,
    /// Outward unit normal (polygons are counter-clockwise).
    n: DVec2,
    /// Edge of a glass solid: returns only beams at an angle of incidence
    /// of at most
    /// [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE).
    glass: bool,
}

impl Edge {
    /// True if the beam along the unit vector `d`, having hit this edge,
    /// returns: always for opaque edges; for glass, when the angle of
    /// incidence is at most
    /// [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE).
    #[inline]
    fn returns(&self, d: DVec2) -> bool {
        !self.glass || -d.dot(self.n) >= GLASS_MIN_COS
    }
}

/// A disc (centre and radius, `map` frame, metres).
#[derive(Clone, Copy, Debug)]
struct Disc {
    c: DVec2,
    r: f64,
    /// Glass disc: returns only beams at an angle of incidence (to the
    /// normal at the hit point) of at most
    /// [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE).
    glass: bool,
}

impl Disc {
    /// True if the beam from `o` along the unit vector `d`, having hit this
    /// disc at distance `t` (metres), returns: always for opaque discs; for
    /// glass, when the angle of incidence is at most
    /// [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE).
    #[inline]
    fn returns(&self, o: DVec2, d: DVec2, t: f64) -> bool {
        !self.glass || -d.dot(o + d * t - self.c) >= GLASS_MIN_COS * self.r
    }
}

/// An edge or disc tagged with the grid cell it is bucketed in.
type CellItem = ((i64, i64), Option<Edge>, Option<Disc>);

/// A disc whose centre moves during the sweep.
struct MovingDisc<'a> {
    /// Beam times (seconds).
    times: &'a [f64],
    /// Disc radius (metres).
    radius: f64,
    /// Centre at a time, or `None` when absent.
    position: &'a mut dyn FnMut(f64) -> Option<DVec2>,
}

#[derive(Clone, Debug)]
struct Cluster {
    center: DVec2,
    radius: f64,
    edges: std::ops::Range<usize>,
    discs: std::ops::Range<usize>,
}

/// Exact ray casting of whole scans against static geometry.
#[derive(Clone, Debug)]
pub struct ScanCaster {
    edges: Vec<Edge>,
    discs: Vec<Disc>,
    clusters: Vec<Cluster>,
}

/// Per-scan inputs and scratch buffers.
#[derive(Clone, Debug, Default)]
struct ScanScratch {
    origins: Vec<DVec2>,
    dirs: Vec<DVec2>,
    times: Vec<f64>,
    best: Vec<f64>,
    order: Vec<(f64, usize)>,
}

/// Geometry of a sweep: where the beam origins are and how far the beam
/// directions can deviate from the nominal fan.
#[derive(Clone, Copy, Debug)]
struct SweepBounds {
    /// Centre of the disc containing every beam origin.
    c: DVec2,
    /// Radius of that disc (metres).
    r: f64,
    /// World angle of beam 0 (radians).
    base: f64,
    /// Minimum and maximum of (world angle of beam i) - (base + i * inc).
    dmin: f64,
    dmax: f64,
    inc: f64,
    n: usize,
}

impl SweepBounds {
    /// Beam index ranges that can point into the world-angle interval
    /// `[m - h, m + h]`; calls `f(lo, hi)` for each (inclusive).
    #[inline]
    fn for_beam_ranges(&self, m: f64, h: f64, mut f: impl FnMut(usize, usize)) {
        let last = self.n - 1;
        if h >= 1.5 {
            f(0, last);
            return;
        }
        let rel = wrap_2pi(m - self.base);
        let eps = 1e-9;
        for k in [-1.0, 0.0, 1.0] {
            let centre = rel + k * 2.0 * PI;
            let lo = (centre - h - self.dmax) / self.inc - eps;
            let hi = (centre + h - self.dmin) / self.inc + eps;
            if hi < 0.0 || lo > last as f64 {
                continue;
            }
            let lo = if lo <= 0.0 {
                0
            } else {
                libm::ceil(lo) as usize
            };
            let hi = if hi >= last as f64 {
                last
            } else {
                libm::floor(hi) as usize
            };
            if lo <= hi {
                f(lo, hi);
            }
        }
    }
}

impl ScanCaster {
    /// Build from static geometry (convex counter-clockwise polygons and
    /// circles, `map` frame); solids of kind [`SolidKind::Glass`] become
    /// glass edges and discs.
    pub fn new(geometry: &StaticGeometry) -> Self {
        const CELL: f64 = 2.0;
        // Bucket edges and discs by the grid cell of their midpoint.
        let mut items: Vec<CellItem> = Vec::new();
        let cell_of = |p: DVec2| {
            (
                libm::floor(p.x / CELL) as i64,
                libm::floor(p.y / CELL) as i64,
            )
        };
        for (shape, kind) in geometry.shapes().iter().zip(geometry.kinds()) {
            let glass = *kind == SolidKind::Glass;
            match shape {
                Shape::Polygon(pts) => {
                    let n = pts.len();
                    if n < 2 {
                        continue;
                    }
                    // Orientation from the signed area, so clockwise input
                    // still gets outward normals.
                    let area: f64 = (0..n).map(|i| cross(pts[i], pts[(i + 1) % n])).sum();
                    let sign = if area >= 0.0 { 1.0 } else { -1.0 };
                    for i in 0..n {
                        let (a, b) = (pts[i], pts[(i + 1) % n]);
                        let e = b - a;
                        let len = e.length();
                        if len <= 0.0 || !len.is_finite() {
                            continue;
                        }
                        let n = DVec2::new(e.y, -e.x) * (sign / len);
                        let edge = Edge { a, b, n, glass };
                        items.push((cell_of((a + b) * 0.5), Some(edge), None));
                    }
                }
                Shape::Circle { center, radius } => {
                    if radius.is_finite() && *radius > 0.0 && center.is_finite() {
                        items.push((
                            cell_of(*center),
                            None,
                            Some(Disc {
                                c: *center,
                                r: *radius,
                                glass,
                            }),
                        ));
                    }
                }
            }
        }
        items.sort_by_key(|it| it.0);
        let mut edges = Vec::new();
        let mut discs = Vec::new();
        let mut clusters = Vec::new();
        let mut i = 0;
        while i < items.len() {
            let key = items[i].0;
            let (e0, d0) = (edges.len(), discs.len());
            let mut lo = DVec2::splat(f64::INFINITY);
            let mut hi = DVec2::splat(f64::NEG_INFINITY);
            while i < items.len() && items[i].0 == key {
                if let Some(e) = items[i].1 {
                    lo = lo.min(e.a).min(e.b);
                    hi = hi.max(e.a).max(e.b);
                    edges.push(e);
                }
                if let Some(d) = items[i].2 {
                    lo = lo.min(d.c - DVec2::splat(d.r));
                    hi = hi.max(d.c + DVec2::splat(d.r));
                    discs.push(d);
                }
                i += 1;
            }
            let center = (lo + hi) * 0.5;
            clusters.push(Cluster {
                center,
                radius: (hi - lo).length() * 0.5 + 1e-9,
                edges: e0..edges.len(),
                discs: d0..discs.len(),
            });
        }
        Self {
            edges,
            discs,
            clusters,
        }
    }

    /// Cast one ray exactly: distance (metres) from `origin` along the unit
    /// vector `dir` to the first surface, if any within `max_range`. Surfaces
    /// are hit from outside only; glass only near normal incidence (see
    /// [`GLASS_MAX_INCIDENCE`](crate::geometry::GLASS_MAX_INCIDENCE)).
    pub fn cast_ray(&self, origin: DVec2, dir: DVec2, max_range: f64) -> Option<f64> {
        let mut best = max_range;
        for e in &self.edges {
            if let Some(t) = ray_edge(origin, dir, e)
                && e.returns(dir)
            {
                best = best.min(t);
            }
        }
        for d in &self.discs {
            if let Some(t) = ray_disc(origin, dir, d.c, d.r)
                && d.returns(origin, dir, t)
            {
                best = best.min(t);
            }
        }
        (best < max_range).then_some(best)
    }

    /// Cast all beams of a sweep; `best` holds `range_max` on entry and the
    /// hit distances (or `range_max` for no hit) on exit.
    fn cast_sweep(&self, sb: &SweepBounds, s: &mut ScanScratch, range_max: f64) {
        let ScanScratch {
            origins,
            dirs,
            best,
            order,
            ..
        } = s;
        order.clear();
        for (ci, cl) in self.clusters.iter().enumerate() {
            let near = cl.center.distance(sb.c) - cl.radius - sb.r;
            if near < range_max {
                order.push((near, ci));
            }
        }
        order.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(near, ci) in order.iter() {
            let cl = &self.clusters[ci];
            // Angular extent of the cluster's bounding disc.
            let d = cl.center.distance(sb.c);
            let (m, h) = if d <= cl.radius + sb.r + 1e-9 {
                (0.0, 10.0)
            } else {
                let dv = cl.center - sb.c;
                let m = libm::atan2(dv.y, dv.x);
                let h = libm::asin((cl.radius / (d - sb.r)).min(1.0))
                    + libm::asin((sb.r / d).min(1.0))
                    + 1e-9;
                (m, h)
            };
            // Skip the cluster if every candidate beam already has a closer
            // return.
            let mut visible = false;
            sb.for_beam_ranges(m, h, |lo, hi| {
                if !visible && best[lo..=hi].iter().any(|&b| b > near) {
                    visible = true;
                }
            });
            if !visible {
                continue;
            }
            for e in &self.edges[cl.edges.clone()] {
                // Back faces: every origin is behind the edge's line.
                if (sb.c - e.a).dot(e.n) < -sb.r {
                    continue;
                }
                let dist = point_segment_distance(sb.c, e.a, e.b);
                let lower = dist - sb.r;
                if lower >= range_max {
                    continue;
                }
                let (m, h) = if dist <= sb.r + 1e-9 {
                    (0.0, 10.0)
                } else {
                    let (va, vb) = (e.a - sb.c, e.b - sb.c);
                    let aa = libm::atan2(va.y, va.x);
                    let ab = libm::atan2(vb.y, vb.x);
                    let diff = planar::wrap_angle_shifted(ab - aa);
                    let widen = libm::asin((sb.r / dist).min(1.0));
                    (aa + 0.5 * diff, 0.5 * diff.abs() + widen + 1e-9)
                };
                sb.for_beam_ranges(m, h, |lo, hi| {
                    let beams = lo..hi + 1;
                    edge_beams::lower_to_edge(
                        e,
                        lower,
                        &origins[beams.clone()],
                        &dirs[beams.clone()],
                        &mut best[beams],
                    );
                });
            }
            for dc in &self.discs[cl.discs.clone()] {
                cast_disc_into(sb, origins, dirs, best, dc, None);
            }
        }
    }
}

/// Ray (origin `o`, unit direction `d`) against an edge, hit from the front
/// (outside) only.
#[inline]
fn ray_edge(o: DVec2, d: DVec2, e: &Edge) -> Option<f64> {
    if d.dot(e.n) >= 0.0 || (o - e.a).dot(e.n) < 0.0 {
        return None;
    }
    let ab = e.b - e.a;
    let denom = cross(d, ab);
    if denom == 0.0 {
        return None;
    }
    let ao = e.a - o;
    let t = cross(ao, ab) / denom;
    let s = cross(ao, d) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&s)).then_some(t)
}

/// Ray against a disc, from outside only.
#[inline]
fn ray_disc(o: DVec2, d: DVec2, c: DVec2, r: f64) -> Option<f64> {
    let oc = o - c;
    let cc = oc.length_squared() - r * r;
    if cc <= 0.0 {
        return None;
    }
    let b = oc.dot(d);
    if b >= 0.0 {
        return None;
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    Some(-b - libm::sqrt(disc))
}

/// Cast the candidate beams of a sweep against a disc. With `moving`, the
/// disc centre depends on the beam time (`moving(t)`), and `disc` must
/// contain the moving disc for the whole sweep (moving discs are opaque).
fn cast_disc_into(
    sb: &SweepBounds,
    origins: &[DVec2],
    dirs: &[DVec2],
    best: &mut [f64],
    disc: &Disc,
    mut moving: Option<MovingDisc<'_>>,
) {
    let (c, r) = (disc.c, disc.r);
    let d = c.distance(sb.c);
    let lower = d - r - sb.r;
    let (m, h) = if d <= r + sb.r + 1e-9 {
        (0.0, 10.0)
    } else {
        let dv = c - sb.c;
        (
            libm::atan2(dv.y, dv.x),
            libm::asin((r / (d - sb.r)).min(1.0)) + libm::asin((sb.r / d).min(1.0)) + 1e-9,
        )
    };
    sb.for_beam_ranges(m, h, |lo, hi| {
        for i in lo..=hi {
            if best[i] <= lower {
                continue;
            }
            let hit = match moving.as_mut() {
                None => ray_disc(origins[i], dirs[i], c, r),
                Some(m) => (m.position)(m.times[i])
                    .and_then(|p| ray_disc(origins[i], dirs[i], p, m.radius)),
            };
            if let Some(t) = hit
                && t < best[i]
                && disc.returns(origins[i], dirs[i], t)
            {
                best[i] = t;
            }
        }
    });
}

/// What every sweep of a LiDAR shares: the configuration, the caster and
/// the beam directions. Immutable, so sweeps can be cast on any thread.
#[derive(Debug)]
struct SweepCaster {
    cfg: LidarConfig,
    caster: ScanCaster,
    fan: BeamFan,
}

/// The beams of a scan in the order they are taken.
#[derive(Debug)]
struct BeamFan {
    /// (cos, sin) of each beam's angle in `base_link` (mount yaw included).
    dirs: Vec<(f64, f64)>,
    /// Each beam's time after the first (seconds): `i * time_increment`.
    offsets: Vec<f64>,
}

impl BeamFan {
    fn new(cfg: &LidarConfig) -> Self {
        let n = cfg.num_beams();
        let dirs = (0..n)
            .map(|i| {
                let a = cfg.mount_yaw + cfg.angle_min + i as f64 * cfg.angle_increment;
                (libm::cos(a), libm::sin(a))
            })
            .collect();
        let offsets = (0..n).map(|i| i as f64 * cfg.time_increment()).collect();
        Self { dirs, offsets }
    }
}

/// The simulated LiDAR: configuration, caster, noise streams and buffers.
#[derive(Clone, Debug)]
pub struct Lidar {
    sweeps: Arc<SweepCaster>,
    range_rng: NoiseRng,
    dropout_rng: NoiseRng,
    rays_cast: u64,
}

impl Lidar {
    /// A LiDAR over `geometry` with noise streams from `seed`. The config
    /// must be valid ([`LidarConfig::validate`]).
    pub fn new(cfg: LidarConfig, geometry: &StaticGeometry, seed: u64) -> Self {
        Self {
            sweeps: Arc::new(SweepCaster {
                caster: ScanCaster::new(geometry),
                fan: BeamFan::new(&cfg),
                cfg,
            }),
            range_rng: NoiseRng::new(seed, Stream::LidarRange),
            dropout_rng: NoiseRng::new(seed, Stream::LidarDropout),
            rays_cast: 0,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &LidarConfig {
        &self.sweeps.cfg
    }

    /// The static-geometry caster.
    pub fn caster(&self) -> &ScanCaster {
        &self.sweeps.caster
    }

    /// Rays cast so far.
    pub fn rays_cast(&self) -> u64 {
        self.rays_cast
    }

    /// Time (seconds) of beam `i` of a scan stamped `stamp_ns`.
    pub fn beam_time(&self, stamp_ns: u64, i: usize) -> f64 {
        stamp_ns as f64 * 1e-9 + i as f64 * self.config().time_increment()
    }

    /// Exact laser pose (`map` frame) of beam `i` for a trajectory: the
    /// reference the scan must match.
    pub fn beam_laser_pose(&self, history: &PoseHistory, stamp_ns: u64, i: usize) -> Option<Pose2> {
        let body = history.pose_at(self.beam_time(stamp_ns, i))?;
        Some(compose(&body, &self.config().mount()))
    }

    /// Produce the scan stamped `stamp_ns`: every beam from the laser pose at
    /// its own time (from `history`, which must cover the whole sweep), with
    /// `people` at their positions at the beam times.
    ///
    /// Returns `None` if the history does not cover the sweep.
    pub fn scan(
        &mut self,
        stamp_ns: u64,
        history: &PoseHistory,
        people: &[Person],
    ) -> Option<LaserScan> {
        self.sweep(stamp_ns, history)?.cast(people)
    }

    /// The sweep stamped `stamp_ns`, ready to cast on any thread: the part
    /// of `history` it covers and its noise, drawn now, so that the noise
    /// streams run in stamp order whatever the order of casting. `None` if
    /// the history does not cover the sweep (no noise is drawn then).
    pub(crate) fn sweep(&mut self, stamp_ns: u64, history: &PoseHistory) -> Option<Sweep> {
        let cfg = &self.sweeps.cfg;
        let n = cfg.num_beams();
        let t0 = stamp_ns as f64 * 1e-9;
        let t_last = t0 + (n - 1) as f64 * cfg.time_increment();
        let history = history.covering(t0, t_last)?;
        self.rays_cast += n as u64;
        Some(Sweep {
            sweeps: Arc::clone(&self.sweeps),
            stamp_ns,
            history,
            noise: BeamNoise::draw(n, &mut self.range_rng, &mut self.dropout_rng),
        })
    }
}

/// One sweep of the LiDAR, with everything it needs but the people: cast it
/// with [`Sweep::cast`].
pub(crate) struct Sweep {
    sweeps: Arc<SweepCaster>,
    stamp_ns: u64,
    /// The body trajectory over the sweep.
    history: PoseHistory,
    noise: BeamNoise,
}

impl Sweep {
    /// The scan: every beam cast from the laser pose at its own time, with
    /// `people` at their positions at the beam times, then its noise.
    /// (Always `Some`: the sweep's history covers its beams.) Each thread
    /// keeps its casting buffers between sweeps.
    pub(crate) fn cast(&self, people: &[Person]) -> Option<LaserScan> {
        thread_local! {
            static SCRATCH: std::cell::RefCell<ScanScratch> = Default::default();
        }
        SCRATCH.with_borrow_mut(|s| self.cast_with(people, s))
    }

    /// [`Sweep::cast`] with the buffers `s`.
    fn cast_with(&self, people: &[Person], s: &mut ScanScratch) -> Option<LaserScan> {
        let SweepCaster { cfg, caster, fan } = &*self.sweeps;
        let n = cfg.num_beams();
        let t0 = self.stamp_ns as f64 * 1e-9;
        s.origins.clear();
        s.dirs.clear();
        s.times.clear();
        s.best.clear();
        s.best.resize(n, cfg.range_max);
        let (yaw0, dmin, dmax) = beam_poses(cfg, fan, &self.history, t0, s)?;
        let sb = sweep_bounds(cfg, &s.origins, yaw0, dmin, dmax);
        caster.cast_sweep(&sb, s, cfg.range_max);
        cast_people(
            &sb,
            s,
            people,
            t0,
            t0 + (n - 1) as f64 * cfg.time_increment(),
        );
        let ranges = self.noise.ranges(cfg, &s.best);
        Some(laser_scan(cfg, self.stamp_ns, ranges))
    }
}

/// A scan message stamped `stamp_ns` with `ranges` (metres).
fn laser_scan(cfg: &LidarConfig, stamp_ns: u64, ranges: Vec<f32>) -> LaserScan {
    let n = ranges.len();
    LaserScan {
        stamp_ns,
        angle_min: cfg.angle_min as f32,
        angle_max: (cfg.angle_min + (n - 1) as f64 * cfg.angle_increment) as f32,
        angle_increment: cfg.angle_increment as f32,
        time_increment: cfg.time_increment() as f32,
        scan_time: cfg.scan_time() as f32,
        range_min: cfg.range_min as f32,
        range_max: cfg.range_max as f32,
        ranges,
    }
}

/// The noise draws of a scan, in beam order: one standard normal (range
/// noise) and one uniform (dropout) per beam, whatever the beam's outcome,
/// so the streams depend only on the seed and the beam count.
struct BeamNoise {
    normal: Vec<f64>,
    uniform: Vec<f64>,
}

impl BeamNoise {
    /// `beams` draws from each stream.
    fn draw(beams: usize, range_rng: &mut NoiseRng, dropout_rng: &mut NoiseRng) -> Self {
        Self {
            normal: range_rng.standard_normals(beams),
            uniform: (0..beams).map(|_| dropout_rng.uniform()).collect(),
        }
    }

    /// The ranges of a scan (metres, ROS conventions) from the true
    /// distances `truth`: noise, dropouts (NaN), `+inf` for no return and
    /// `-inf` below the minimum range.
    fn ranges(&self, cfg: &LidarConfig, truth: &[f64]) -> Vec<f32> {
        truth
            .iter()
            .zip(self.normal.iter().zip(&self.uniform))
            .map(|(&truth, (&z, &u))| noisy_range(cfg, truth, z, u))
            .collect()
    }
}

/// Fills `s.origins`, `s.dirs` and `s.times` with every beam's map-frame
/// origin (metres), unit direction and time (seconds) for a sweep starting
/// at `t0` (seconds), from the laser poses of `history`. Returns the body yaw
/// at `t0` (radians) and the least and greatest yaw change over the sweep
/// (radians), or `None` if the history does not cover the sweep.
fn beam_poses(
    cfg: &LidarConfig,
    fan: &BeamFan,
    history: &PoseHistory,
    t0: f64,
    s: &mut ScanScratch,
) -> Option<(f64, f64, f64)> {
    let n = cfg.num_beams();
    let dt_beam = cfg.time_increment();
    // Beam poses: walk the history intervals; within an interval the
    // motion is linear in time, so each beam's heading comes from the
    // interval start by a small exact rotation.
    let samples = history.samples();
    let mut k = history.locate(t0)?;
    let yaw0 = history.sample_at(t0)?.yaw;
    let (mut dmin, mut dmax) = (0.0f64, 0.0f64);
    let (mx, my) = (cfg.mount_x, cfg.mount_y);
    s.origins.resize(n, DVec2::ZERO);
    s.dirs.resize(n, DVec2::ZERO);
    s.times.resize(n, 0.0);
    let mut i = 0;
    while i < n {
        while k + 1 < samples.len() && samples[k + 1].t <= t0 + i as f64 * dt_beam {
            k += 1;
        }
        let a = samples[k];
        let (t_next, b) = if k + 1 < samples.len() {
            (samples[k + 1].t, samples[k + 1])
        } else {
            // Past the last sample: only a beam exactly at it is valid.
            if t0 + i as f64 * dt_beam != a.t {
                return None;
            }
            (f64::INFINITY, a)
        };
        let moving = b.epoch == a.epoch && b.t > a.t;
        let inv = if moving { 1.0 / (b.t - a.t) } else { 0.0 };
        let (dx, dy, dyaw) = if moving {
            (b.x - a.x, b.y - a.y, b.yaw - a.yaw)
        } else {
            (0.0, 0.0, 0.0)
        };
        let (ca, sa) = (libm::cos(a.yaw), libm::sin(a.yaw));
        // First beam at or after t_next (same comparison as the loop
        // above, so the split is exact).
        let beam_t = |j: usize| t0 + j as f64 * dt_beam;
        let end = if t_next.is_finite() {
            let guess = libm::ceil((t_next - t0) / dt_beam).max(i as f64);
            let mut end = (guess as usize).min(n);
            while end > i && beam_t(end - 1) >= t_next {
                end -= 1;
            }
            while end < n && beam_t(end) < t_next {
                end += 1;
            }
            end
        } else {
            i + 1
        };
        let motion = LinearMotion {
            t0,
            start: a,
            inv,
            dx,
            dy,
            dyaw,
            cos_sin: (ca, sa),
            mount: (mx, my),
        };
        let span = i..end;
        let rots = motion.fill(BeamSpan {
            offsets: &fan.offsets[span.clone()],
            fan: &fan.dirs[span.clone()],
            origins: &mut s.origins[span.clone()],
            dirs: &mut s.dirs[span.clone()],
            times: &mut s.times[span],
        });
        // The yaw change grows monotonically over the interval, so its
        // extremes are at the ends.
        for rot in rots.into_iter().flatten() {
            let dev = a.yaw + rot - yaw0;
            dmin = dmin.min(dev);
            dmax = dmax.max(dev);
        }
        i = end;
        if t_next.is_infinite() && i < n {
            return None;
        }
    }
    Some((yaw0, dmin, dmax))
}

/// Beams of a sweep to fill: their times after the first beam (seconds)
/// and `base_link` directions (cos, sin), and the slots for their
/// `map`-frame origins (metres), unit directions and times (seconds). The
/// slices have the same length.
struct BeamSpan<'a> {
    offsets: &'a [f64],
    fan: &'a [(f64, f64)],
    origins: &'a mut [DVec2],
    dirs: &'a mut [DVec2],
    times: &'a mut [f64],
}

/// The body's motion between two physics samples, linear in time, as the
/// beams of that interval see it.
struct LinearMotion {
    /// Time of the sweep's first beam (seconds).
    t0: f64,
    /// The body pose (`map` frame) at the interval's start.
    start: PoseSample,
    /// 1 / the interval's length (1/seconds); 0 when the body stands.
    inv: f64,
    /// Change of x, y (metres) and yaw (radians) over the interval.
    dx: f64,
    dy: f64,
    dyaw: f64,
    /// (cos, sin) of the start yaw.
    cos_sin: (f64, f64),
    /// The laser's mount position on `base_link` (metres).
    mount: (f64, f64),
}

impl LinearMotion {
    /// Fills the beams of `span` (offsets counted from `t0`). Returns the
    /// yaw changes (radians) since the interval's start at the first and
    /// the last beam, between which all the others lie (`None` for no
    /// beams).
    fn fill(&self, span: BeamSpan) -> Option<[f64; 2]> {
        let (&first, &last) = (span.offsets.first()?, span.offsets.last()?);
        let rots = [self.rotation(first), self.rotation(last)];
        // Time moves forward in the interval, so |rotation| is largest at
        // the last beam: below TINY_TURN there, every beam takes the
        // polynomial that `cos_sin_small` would pick.
        if rots[1].abs() < TINY_TURN {
            fill_tiny_turns(self, span);
        } else {
            fill_beams(self, span, cos_sin_small);
        }
        Some(rots)
    }

    /// The yaw change (radians) since the interval's start at `offset`
    /// seconds after `t0`.
    #[inline(always)]
    fn rotation(&self, offset: f64) -> f64 {
        self.dyaw * self.fraction(self.t0 + offset)
    }

    /// The fraction of the interval elapsed at time `t` (seconds).
    #[inline(always)]
    fn fraction(&self, t: f64) -> f64 {
        (t - self.start.t) * self.inv
    }

    /// One beam at `offset` seconds after `t0`, direction `(bc, bs)` in
    /// `base_link`: its origin, unit direction (`map` frame) and time.
    #[inline(always)]
    fn beam(
        &self,
        offset: f64,
        (bc, bs): (f64, f64),
        cos_sin: impl Fn(f64) -> (f64, f64),
    ) -> (DVec2, DVec2, f64) {
        let t = self.t0 + offset;
        let f = self.fraction(t);
        let rot = self.dyaw * f;
        let a = &self.start;
        let (x, y) = (a.x + self.dx * f, a.y + self.dy * f);
        let (dc, ds) = cos_sin(rot);
        let (ca, sa) = self.cos_sin;
        let (c, sn) = (ca * dc - sa * ds, sa * dc + ca * ds);
        let (mx, my) = self.mount;
        (
            DVec2::new(x + c * mx - sn * my, y + sn * mx + c * my),
            DVec2::new(c * bc - sn * bs, sn * bc + c * bs),
            t,
        )
    }
}

/// [`LinearMotion::beam`] for every beam of an interval.
#[inline(always)]
fn fill_beams(motion: &LinearMotion, span: BeamSpan, cos_sin: impl Fn(f64) -> (f64, f64) + Copy) {
    let BeamSpan {
        offsets,
        fan,
        origins,
        dirs,
        times,
    } = span;
    for ((o, d), (tm, (&off, &dir))) in origins
        .iter_mut()
        .zip(dirs.iter_mut())
        .zip(times.iter_mut().zip(offsets.iter().zip(fan)))
    {
        (*o, *d, *tm) = motion.beam(off, dir, cos_sin);
    }
}

/// [`fill_beams`] with [`cos_sin_tiny`]: a branch-free loop, compiled for
/// AVX2 where the CPU has it (four beams at a time; the same operations,
/// unfused, so the same bits).
fn fill_tiny_turns(motion: &LinearMotion, span: BeamSpan) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        fn avx2(motion: &LinearMotion, span: BeamSpan) {
            fill_beams(motion, span, cos_sin_tiny);
        }
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2(motion, span) };
    }
    fill_beams(motion, span, cos_sin_tiny);
}

/// Bounds of a sweep whose beams start at `origins` (map frame, metres):
/// a disc around every origin, and the range of the beam angles relative to
/// the nominal `base + i * inc` (from the body yaw `yaw0` at the first beam
/// and the least and greatest yaw change `dmin`, `dmax`, radians).
fn sweep_bounds(
    cfg: &LidarConfig,
    origins: &[DVec2],
    yaw0: f64,
    dmin: f64,
    dmax: f64,
) -> SweepBounds {
    // Beam origins lie in a disc around the middle of their bounding box.
    let mut lo = DVec2::splat(f64::INFINITY);
    let mut hi = DVec2::splat(f64::NEG_INFINITY);
    for o in origins {
        lo = lo.min(*o);
        hi = hi.max(*o);
    }
    let c = (lo + hi) * 0.5;
    let r2 = origins
        .iter()
        .map(|o| o.distance_squared(c))
        .fold(0.0, f64::max);
    let r = libm::sqrt(r2) * (1.0 + 1e-12) + 1e-9;
    SweepBounds {
        c,
        r,
        base: yaw0 + cfg.mount_yaw + cfg.angle_min,
        dmin: dmin - 1e-12,
        dmax: dmax + 1e-12,
        inc: cfg.angle_increment,
        n: origins.len(),
    }
}

/// Casts the beams of a sweep (`s.origins`, `s.dirs`, `s.times`) against
/// the moving `people` (a bounding disc over the sweep from `t0` to `t_end`,
/// seconds, then the exact position per beam), lowering `s.best`.
fn cast_people(sb: &SweepBounds, s: &mut ScanScratch, people: &[Person], t0: f64, t_end: f64) {
    // People: bounding disc over the sweep, exact position per beam.
    for person in people {
        let p0 = person.position_at(t0);
        let p1 = person.position_at(t_end);
        let Some(centre) = p0.or(p1) else { continue };
        let reach = if person.speed.is_finite() {
            person.speed.abs() * (t_end - t0)
        } else {
            f64::INFINITY
        };
        if !(person.radius.is_finite() && person.radius > 0.0) {
            continue;
        }
        let bound = person.radius + reach + 1e-6;
        let mut pos = |t: f64| person.position_at(t);
        let bounding = Disc {
            c: centre,
            r: bound.min(1e6),
            glass: false,
        };
        cast_disc_into(
            sb,
            &s.origins,
            &s.dirs,
            &mut s.best,
            &bounding,
            Some(MovingDisc {
                times: &s.times,
                radius: person.radius,
                position: &mut pos,
            }),
        );
    }
}

/// One beam's range (metres, ROS conventions) from its true distance
/// `truth`, a standard normal draw `z` and a uniform draw `u` in [0, 1).
#[inline]
fn noisy_range(cfg: &LidarConfig, truth: f64, z: f64, u: f64) -> f32 {
    if u < cfg.dropout_probability {
        return f32::NAN;
    }
    if truth >= cfg.range_max {
        return f32::INFINITY;
    }
    let sigma = if truth < cfg.sigma_switch_range {
        cfg.sigma_near
    } else {
        cfg.sigma_far
    };
    let r = truth + sigma * z;
    if r < cfg.range_min {
        f32::NEG_INFINITY
    } else if r >= cfg.range_max {
        f32::INFINITY
    } else {
        r as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_utm30lx() {
        let c = LidarConfig::default();
        assert_eq!(c.num_beams(), 1081);
        assert!((c.beams_per_revolution() - 1440.0).abs() < 1e-9);
        assert!((c.time_increment() - 0.025 / 1440.0).abs() < 1e-15);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn small_angle_cos_sin_match_libm() {
        for k in -600..=600 {
            let x = k as f64 * 0.0001;
            let (c, s) = cos_sin_small(x);
            assert!((c - libm::cos(x)).abs() < 2e-16, "{x}");
            assert!((s - libm::sin(x)).abs() < 2e-16, "{x}");
        }
    }

    /// A physics interval of 5 ms turning by `dyaw` radians, and a fan of
    /// 1081 beams over it.
    fn motion_and_fan(dyaw: f64) -> (LinearMotion, BeamFan) {
        let cfg = LidarConfig::default();
        let motion = LinearMotion {
            t0: 12.0,
            start: PoseSample {
                t: 12.0 - 1e-4,
                x: 3.25,
                y: -1.5,
                yaw: 2.0,
                epoch: 0,
            },
            inv: 1.0 / 0.005,
            dx: 0.004,
            dy: -0.002,
            dyaw,
            cos_sin: (libm::cos(2.0), libm::sin(2.0)),
            mount: (0.2, 0.01),
        };
        (motion, BeamFan::new(&cfg))
    }

    /// The interval fill (the vectorized loop for small turns) gives the bits
    /// of the plain per-beam loop with `cos_sin_small`, and its yaw changes
    /// at the ends bound every beam's.
    #[test]
    fn interval_fill_matches_the_per_beam_loop() {
        // Small turns, one at the polynomial's limit, and a large turn.
        for dyaw in [0.0, 1e-3, -4e-3, 0.0099, 0.5, -2.0] {
            let (motion, fan) = motion_and_fan(dyaw);
            // The beams within 5 ms of the interval's start.
            let n = 280;
            let mut got = (vec![DVec2::ZERO; n], vec![DVec2::ZERO; n], vec![0.0; n]);
            let [lo, hi] = motion
                .fill(BeamSpan {
                    offsets: &fan.offsets[..n],
                    fan: &fan.dirs[..n],
                    origins: &mut got.0,
                    dirs: &mut got.1,
                    times: &mut got.2,
                })
                .expect("beams");
            for i in 0..n {
                let (o, d, t) = motion.beam(fan.offsets[i], fan.dirs[i], cos_sin_small);
                let same = |a: DVec2, b: DVec2| {
                    a.x.to_bits() == b.x.to_bits() && a.y.to_bits() == b.y.to_bits()
                };
                assert!(
                    same(got.0[i], o) && same(got.1[i], d),
                    "beam {i}, turn {dyaw}"
                );
                assert_eq!(got.2[i].to_bits(), t.to_bits());
                let rot = motion.rotation(fan.offsets[i]);
                assert!(
                    lo.min(hi) <= rot && rot <= lo.max(hi),
                    "beam {i}, turn {dyaw}"
                );
            }
        }
        let empty = BeamSpan {
            offsets: &[],
            fan: &[],
            origins: &mut [],
            dirs: &mut [],
            times: &mut [],
        };
        assert_eq!(motion_and_fan(0.0).0.fill(empty), None);
    }

    #[test]
    fn beam_ranges_cover_wrapped_intervals() {
        let sb = SweepBounds {
            c: DVec2::ZERO,
            r: 0.0,
            base: -3.0,
            dmin: 0.0,
            dmax: 0.0,
            inc: 0.01,
            n: 500,
        };
        // Brute force: every beam whose angle is inside the interval must be
        // inside a reported range.
        for (m, h) in [
            (-3.0, 0.05),
            (3.2, 0.1),
            (1.0, 0.3),
            (-2.99, 0.001),
            (0.0, 2.0),
        ] {
            let mut covered = vec![false; sb.n];
            sb.for_beam_ranges(m, h, |lo, hi| {
                for c in &mut covered[lo..=hi] {
                    *c = true;
                }
            });
            for (i, c) in covered.iter().enumerate() {
                let a = sb.base + i as f64 * sb.inc;
                let diff = planar::wrap_angle_shifted(a - m).abs();
                if diff <= h {
                    assert!(*c, "beam {i} (angle {a}) missed for interval {m} +- {h}");
                }
            }
        }
    }
}
