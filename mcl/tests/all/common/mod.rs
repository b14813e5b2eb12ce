//! A tiny synthetic 2D world for the filter tests: line segments, analytic
//! ray casting and point-segment distances, and a driving robot; scans and
//! ENM training scans (also used by the `update` bench).
#![allow(dead_code)]

use std::sync::Arc;

use mcl::{DistanceFn, FnFreeSpace, Pose2, Scan};

/// A line segment (metres, map frame).
#[derive(Clone, Copy, Debug)]
pub struct Seg {
    pub a: (f64, f64),
    pub b: (f64, f64),
}

/// A world made of segments.
#[derive(Clone, Debug)]
pub struct World {
    pub segs: Vec<Seg>,
    pub bounds: [f64; 4],
}

fn rect(segs: &mut Vec<Seg>, x0: f64, y0: f64, x1: f64, y1: f64) {
    let c = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)];
    for i in 0..4 {
        segs.push(Seg {
            a: c[i],
            b: c[(i + 1) % 4],
        });
    }
}

impl World {
    /// An 8 m x 5 m box room with a small box obstacle and a pillar that
    /// break the room's 180-degree symmetry (from most poses one of them is
    /// in view).
    pub fn box_room() -> Self {
        let mut segs = Vec::new();
        rect(&mut segs, 0.0, 0.0, 8.0, 5.0);
        rect(&mut segs, 4.6, 0.3, 5.4, 0.8);
        rect(&mut segs, 0.8, 3.8, 1.2, 4.2);
        World {
            segs,
            bounds: [0.0, 0.0, 8.0, 5.0],
        }
    }

    /// Two identical 4 m x 3 m rooms side by side, separated by a 1 m thick
    /// wall (x in [4, 5]), each with the same small obstacle: every pose in
    /// one room has an exact twin 5 m to the right.
    pub fn twin_rooms() -> Self {
        let mut segs = Vec::new();
        for dx in [0.0, 5.0] {
            rect(&mut segs, dx, 0.0, dx + 4.0, 3.0);
            rect(&mut segs, dx + 2.6, 0.0, dx + 4.0, 0.9);
        }
        World {
            segs,
            bounds: [0.0, 0.0, 9.0, 3.0],
        }
    }

    /// Distance from (x, y) to the nearest segment.
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        self.segs
            .iter()
            .map(|s| {
                let (dx, dy) = (s.b.0 - s.a.0, s.b.1 - s.a.1);
                let l2 = dx * dx + dy * dy;
                let t = (((x - s.a.0) * dx + (y - s.a.1) * dy) / l2).clamp(0.0, 1.0);
                let (px, py) = (s.a.0 + t * dx, s.a.1 + t * dy);
                ((x - px).powi(2) + (y - py).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// First hit distance of a ray from (ox, oy) along angle `a`, or +inf.
    pub fn ray(&self, ox: f64, oy: f64, a: f64) -> f64 {
        let (rx, ry) = (a.cos(), a.sin());
        let mut best = f64::INFINITY;
        for s in &self.segs {
            let (ex, ey) = (s.b.0 - s.a.0, s.b.1 - s.a.1);
            let den = rx * ey - ry * ex;
            if den.abs() < 1e-12 {
                continue;
            }
            let (wx, wy) = (s.a.0 - ox, s.a.1 - oy);
            let t = (wx * ey - wy * ex) / den;
            let u = (wx * ry - wy * rx) / den;
            if t > 1e-9 && (0.0..=1.0).contains(&u) && t < best {
                best = t;
            }
        }
        best
    }

    /// Inside a room of `box_room` / `twin_rooms` and at least `clear` from walls.
    pub fn is_free(&self, x: f64, y: f64, clear: f64) -> bool {
        let inside = match self.bounds[2] as i64 {
            9 => (x > 0.0 && x < 4.0) || (x > 5.0 && x < 9.0),
            _ => x > 0.0 && x < self.bounds[2],
        } && y > 0.0
            && y < self.bounds[3];
        inside && self.distance(x, y) > clear
    }

    pub fn distance_fn(self: &Arc<Self>) -> DistanceFn {
        let w = self.clone();
        Arc::new(move |x, y| w.distance(x, y))
    }

    pub fn free_space(self: &Arc<Self>, clear: f64) -> FnFreeSpace {
        let w = self.clone();
        FnFreeSpace::new(self.bounds, Arc::new(move |x, y| w.is_free(x, y, clear)))
    }
}

/// The laser mount used in the tests (base_link -> laser).
pub const MOUNT: Pose2 = Pose2::new(0.1, 0.0, 0.0);

/// A 270-degree scan with `n` beams from the true robot pose (map frame).
pub fn scan(world: &World, robot: &Pose2, n: usize) -> Scan {
    let laser = robot.compose(&MOUNT);
    scan_270(n, |a| {
        let r = world.ray(laser.x, laser.y, laser.yaw + a);
        if r < 30.0 { r } else { f64::INFINITY }
    })
}

/// A 270-degree scan (range limits 0.05 and 30 m) with `n` beams evenly
/// spaced from -135 deg, the range of the beam at angle `a` (radians, laser
/// frame) `range(a)`.
pub fn scan_270(n: usize, range: impl Fn(f64) -> f64) -> Scan {
    let a0 = -135f64.to_radians();
    let inc = 270f64.to_radians() / (n - 1) as f64;
    let angles: Vec<f64> = (0..n).map(|i| a0 + i as f64 * inc).collect();
    let ranges = angles.iter().map(|&a| range(a)).collect();
    Scan::new(ranges, angles, 0.05, 30.0).unwrap()
}

/// `s` as an ENM training scan taken from `laser` (map frame).
pub fn posed_scan(s: &Scan, laser: &Pose2) -> enm::PosedScan {
    enm::PosedScan {
        laser_pose: [laser.x, laser.y, laser.yaw],
        angle_min: s.angles[0] as f32,
        angle_increment: (s.angles[1] - s.angles[0]) as f32,
        range_min: s.range_min as f32,
        range_max: s.range_max as f32,
        ranges: s.ranges.iter().map(|&r| r as f32).collect(),
        sweep_end_pose: None,
    }
}

/// Robot pose on a circle of radius `r` around (cx, cy) after arc length `s`,
/// heading along the circle (counter-clockwise).
pub fn circle(cx: f64, cy: f64, r: f64, s: f64) -> Pose2 {
    let phi = s / r;
    Pose2::new(
        cx + r * phi.cos(),
        cy + r * phi.sin(),
        mcl::wrap_angle(phi + std::f64::consts::FRAC_PI_2),
    )
}

/// Position error and absolute yaw error.
pub fn error(a: &Pose2, b: &Pose2) -> (f64, f64) {
    (
        ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt(),
        mcl::wrap_angle(a.yaw - b.yaw).abs(),
    )
}

/// Drives a filter along `truth` (map-frame robot poses) with odometry
/// `odom` (odom frame), scanning `world` with `beams` beams; returns the
/// estimate after every step.
pub fn drive(
    f: &mut mcl::Filter,
    world: &World,
    truth: &[Pose2],
    odom: &[Pose2],
    beams: usize,
) -> Vec<mcl::Estimate> {
    truth
        .iter()
        .zip(odom)
        .map(|(t, o)| {
            f.update(*o, &scan(world, t, beams), MOUNT).unwrap();
            f.estimate()
        })
        .collect()
}

/// The first `steps` poses on a circle, `ds` metres apart.
pub fn circle_path(cx: f64, cy: f64, r: f64, ds: f64, steps: usize) -> Vec<Pose2> {
    (0..steps)
        .map(|k| circle(cx, cy, r, k as f64 * ds))
        .collect()
}

/// Total weight of the particles within `radius` metres of `m` (position
/// only).
pub fn weight_near(p: &mcl::ParticleSet, m: &Pose2, radius: f64) -> f64 {
    let w = p.weights();
    (0..p.len())
        .filter(|&i| (p.x[i] - m.x).hypot(p.y[i] - m.y) < radius)
        .map(|i| w[i])
        .sum()
}
