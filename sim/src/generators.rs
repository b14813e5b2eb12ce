//! Parametric world generators (office row, corridor) and an automatic
//! coverage tour for worlds that bring none.
//!
//! Generators work in a local frame (x along the corridor, y across it,
//! metres) that is placed in the `map` frame by `origin` and `rotation`
//! (radians). All lengths are measured between wall centre lines unless a
//! doc comment says "clear", which means free space between wall faces.

use crate::geometry::{Shape, StaticGeometry};
use rapier2d::glamx::DVec2;
use std::collections::VecDeque;

/// Most rooms of one `office_row` (per side).
pub const MAX_ROOMS: usize = 1000;
/// Most pillars of one `corridor`.
pub const MAX_PILLARS: usize = 10_000;

/// Solids and a mapping tour produced by a generator (`map` frame).
#[derive(Clone, Debug, Default)]
pub struct Generated {
    /// Wall rectangles.
    pub walls: Vec<Shape>,
    /// Furniture / features.
    pub furniture: Vec<Shape>,
    /// Mapping tour waypoints, metres.
    pub tour: Vec<DVec2>,
}

/// Placement of a generator's local frame in the `map` frame.
#[derive(Clone, Copy, Debug)]
pub struct Placement {
    /// Map position of the local origin, metres.
    pub origin: DVec2,
    /// Rotation of the local x axis, radians counter-clockwise.
    pub rotation: f64,
}

impl Placement {
    fn apply(&self, p: DVec2) -> DVec2 {
        let (s, c) = (libm::sin(self.rotation), libm::cos(self.rotation));
        self.origin + DVec2::new(c * p.x - s * p.y, s * p.x + c * p.y)
    }
}

/// Which sides of the corridor get rooms.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sides {
    /// Rooms on the +y side (local frame) only.
    Left,
    /// Rooms on the -y side only.
    Right,
    /// Rooms on both sides, facing each other.
    Both,
}

/// `office_row`: `count` identical rooms along a straight corridor, each with
/// a centred door onto the corridor.
///
/// Local frame: the corridor runs along +x from x = 0 to
/// x = count * room_width, between wall centre lines y = 0 and
/// y = corridor_width. Left rooms occupy y in [corridor_width,
/// corridor_width + room_depth], right rooms y in [-room_depth, 0].
#[derive(Clone, Copy, Debug)]
pub struct OfficeRow {
    pub placement: Placement,
    pub count: usize,
    /// Room width along the corridor, metres (centre lines).
    pub room_width: f64,
    /// Room depth away from the corridor, metres (centre lines).
    pub room_depth: f64,
    /// Clear door opening, metres.
    pub door_width: f64,
    /// Corridor width, metres (centre lines).
    pub corridor_width: f64,
    /// Wall thickness, metres.
    pub wall_thickness: f64,
    pub sides: Sides,
    /// Close both corridor ends with a wall.
    pub closed_ends: bool,
}

impl OfficeRow {
    /// Check the parameters; the error names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        let t = self.wall_thickness;
        positive("wall_thickness", t)?;
        positive("room_size[0] (width)", self.room_width)?;
        positive("room_size[1] (depth)", self.room_depth)?;
        positive("door_width", self.door_width)?;
        positive("corridor_width", self.corridor_width)?;
        if self.count == 0 {
            return Err("count must be at least 1".into());
        }
        if self.count > MAX_ROOMS {
            return Err(format!(
                "count must be at most {MAX_ROOMS} rooms (sim::generators::MAX_ROOMS), got {}; \
                 use several [[office_row]] entries for more",
                self.count
            ));
        }
        if self.door_width + 2.0 * t >= self.room_width {
            return Err(format!(
                "door_width ({} m) plus two wall thicknesses must be smaller than the room width ({} m)",
                self.door_width, self.room_width
            ));
        }
        if self.corridor_width <= t || self.room_depth <= t {
            return Err("corridor_width and room depth must exceed wall_thickness".into());
        }
        Ok(())
    }

    /// Build walls and the mapping tour (corridor -> each door -> room
    /// centre -> back to the corridor).
    pub fn generate(&self) -> Generated {
        let t = self.wall_thickness;
        let n = self.count;
        let r = self.room_width;
        let w = self.corridor_width;
        let d = self.room_depth;
        let len = n as f64 * r;
        let left = matches!(self.sides, Sides::Left | Sides::Both);
        let right = matches!(self.sides, Sides::Right | Sides::Both);
        let mut segs: Vec<(DVec2, DVec2)> = Vec::new();
        let gap = self.door_width * 0.5 + t * 0.5;
        let door_x = |i: usize| (i as f64 + 0.5) * r;
        let wall_with_doors = |y: f64, doors: bool, segs: &mut Vec<(DVec2, DVec2)>| {
            if !doors {
                segs.push((DVec2::new(0.0, y), DVec2::new(len, y)));
                return;
            }
            let mut x0 = 0.0;
            for i in 0..n {
                segs.push((DVec2::new(x0, y), DVec2::new(door_x(i) - gap, y)));
                x0 = door_x(i) + gap;
            }
            segs.push((DVec2::new(x0, y), DVec2::new(len, y)));
        };
        wall_with_doors(w, left, &mut segs);
        wall_with_doors(0.0, right, &mut segs);
        if left {
            segs.push((DVec2::new(0.0, w + d), DVec2::new(len, w + d)));
            for i in 0..=n {
                let x = i as f64 * r;
                segs.push((DVec2::new(x, w), DVec2::new(x, w + d)));
            }
        }
        if right {
            segs.push((DVec2::new(0.0, -d), DVec2::new(len, -d)));
            for i in 0..=n {
                let x = i as f64 * r;
                segs.push((DVec2::new(x, -d), DVec2::new(x, 0.0)));
            }
        }
        if self.closed_ends {
            segs.push((DVec2::new(0.0, 0.0), DVec2::new(0.0, w)));
            segs.push((DVec2::new(len, 0.0), DVec2::new(len, w)));
        }
        let pl = self.placement;
        let walls = segs
            .iter()
            .filter_map(|&(a, b)| Shape::thick_segment(pl.apply(a), pl.apply(b), t))
            .collect();

        let yc = w * 0.5;
        let margin = (r * 0.5).min(0.8);
        let mut tour = vec![DVec2::new(margin, yc)];
        for i in 0..n {
            let x = door_x(i);
            tour.push(DVec2::new(x, yc));
            if left {
                tour.push(DVec2::new(x, w + d * 0.5));
                tour.push(DVec2::new(x, yc));
            }
            if right {
                tour.push(DVec2::new(x, -d * 0.5));
                tour.push(DVec2::new(x, yc));
            }
        }
        tour.push(DVec2::new(len - margin, yc));
        Generated {
            walls,
            furniture: Vec::new(),
            tour: tour.into_iter().map(|p| pl.apply(p)).collect(),
        }
    }
}

/// `corridor`: a straight corridor with optional sparse pillars along its
/// walls.
///
/// Local frame: the corridor runs along +x from x = 0 to `length`, between
/// wall centre lines y = 0 and y = `width`.
#[derive(Clone, Copy, Debug)]
pub struct Corridor {
    pub placement: Placement,
    /// Length, metres (centre lines).
    pub length: f64,
    /// Width, metres (centre lines).
    pub width: f64,
    /// Wall thickness, metres.
    pub wall_thickness: f64,
    /// Distance between pillars along the corridor, metres; 0 = no pillars.
    /// Pillars alternate between the two walls.
    pub pillar_spacing: f64,
    /// Pillar size [along, across] the corridor, metres.
    pub pillar_size: DVec2,
    /// Close both ends with a wall.
    pub closed_ends: bool,
}

impl Corridor {
    /// Check the parameters; the error names the offending one.
    pub fn validate(&self) -> Result<(), String> {
        positive("length", self.length)?;
        positive("width", self.width)?;
        positive("wall_thickness", self.wall_thickness)?;
        if !(self.pillar_spacing >= 0.0 && self.pillar_spacing.is_finite()) {
            return Err(format!(
                "pillar_spacing must be >= 0 m, got {}",
                self.pillar_spacing
            ));
        }
        if self.pillar_spacing > 0.0 {
            positive("pillar_size[0]", self.pillar_size.x)?;
            positive("pillar_size[1]", self.pillar_size.y)?;
            if self.pillar_size.y + self.wall_thickness >= self.width * 0.5 {
                return Err("pillars must fill less than half the corridor width".into());
            }
        }
        if self.width <= self.wall_thickness {
            return Err("width must exceed wall_thickness".into());
        }
        if self.pillar_spacing > 0.0 {
            let pillars = self.length / self.pillar_spacing;
            if pillars > MAX_PILLARS as f64 {
                return Err(format!(
                    "pillar_spacing {} m along a length of {} m gives {} pillars, more than the \
                     limit of {MAX_PILLARS} (sim::generators::MAX_PILLARS); increase pillar_spacing",
                    crate::text::compact(self.pillar_spacing),
                    crate::text::compact(self.length),
                    crate::text::compact(pillars.floor())
                ));
            }
        }
        Ok(())
    }

    /// Build walls, pillars and the tour (one end to the other and back).
    pub fn generate(&self) -> Generated {
        let t = self.wall_thickness;
        let (l, w) = (self.length, self.width);
        let pl = self.placement;
        let mut segs = vec![
            (DVec2::new(0.0, 0.0), DVec2::new(l, 0.0)),
            (DVec2::new(0.0, w), DVec2::new(l, w)),
        ];
        if self.closed_ends {
            segs.push((DVec2::new(0.0, 0.0), DVec2::new(0.0, w)));
            segs.push((DVec2::new(l, 0.0), DVec2::new(l, w)));
        }
        let walls = segs
            .iter()
            .filter_map(|&(a, b)| Shape::thick_segment(pl.apply(a), pl.apply(b), t))
            .collect();
        let mut furniture = Vec::new();
        if self.pillar_spacing > 0.0 {
            let s = self.pillar_size;
            let mut k = 1usize;
            loop {
                let x = k as f64 * self.pillar_spacing;
                if x + s.x * 0.5 >= l - t * 0.5 {
                    break;
                }
                let y = if k % 2 == 1 {
                    t * 0.5 + s.y * 0.5
                } else {
                    w - t * 0.5 - s.y * 0.5
                };
                furniture.push(Shape::oriented_box(
                    pl.apply(DVec2::new(x, y)),
                    s,
                    pl.rotation,
                ));
                k += 1;
            }
        }
        let margin = (l * 0.5).min(0.8);
        let tour = [
            DVec2::new(margin, w * 0.5),
            DVec2::new(l - margin, w * 0.5),
            DVec2::new(margin, w * 0.5),
        ]
        .iter()
        .map(|&p| pl.apply(p))
        .collect();
        Generated {
            walls,
            furniture,
            tour,
        }
    }
}

fn positive(name: &str, v: f64) -> Result<(), String> {
    if v > 0.0 && v.is_finite() {
        Ok(())
    } else {
        Err(format!(
            "{name} must be > 0 m, got {}",
            crate::text::compact(v)
        ))
    }
}

/// Automatic coverage tour for worlds without an authored or generated one.
///
/// Free points on a grid with `spacing` metres between them (each keeping
/// more than `clearance` from solids, neighbours joined when the straight
/// segment between them keeps `clearance` too) form a graph. Starting at the
/// grid point nearest to `start`, the tour repeatedly walks the shortest
/// graph path to the nearest point not yet covered, where a point counts as
/// covered once the walk passed within `radius` metres of it (measured along
/// the graph, so walls are respected). The walk is then shortened: runs of
/// points are replaced by a straight segment when it keeps `clearance` and
/// passes within `radius / 2` of every point it skips. Returns an empty tour
/// if no free point is reachable or the grid would exceed a million points.
pub fn auto_tour(
    geometry: &StaticGeometry,
    start: DVec2,
    spacing: f64,
    clearance: f64,
    radius: f64,
) -> Vec<DVec2> {
    let Some(graph) = TourGraph::new(geometry, spacing, clearance, radius) else {
        return Vec::new();
    };
    let Some(first) = graph.nearest_start(geometry, start, clearance) else {
        return Vec::new();
    };
    let reach = (radius / spacing).floor() as u32;
    let n = graph.nx * graph.ny;
    let mut covered = vec![false; n];
    let mut dist = vec![u32::MAX; n];
    let mut walk = vec![first];
    graph.cover_from(first, reach, radius, &mut covered, &mut dist);
    let mut parent = vec![usize::MAX; n];
    let mut current = first;
    while let Some(path) = graph.path_to_uncovered(current, &covered, &mut parent) {
        for &k in path.iter().rev().skip(1) {
            walk.push(k);
            graph.cover_from(k, reach, radius, &mut covered, &mut dist);
        }
        current = path[0];
    }
    let pts: Vec<DVec2> = walk.iter().map(|&k| graph.pos(k)).collect();
    shortcut(geometry, &pts, clearance, radius * 0.5)
}

/// The grid graph of an automatic tour (see [`auto_tour`]): `nx` x `ny`
/// points `spacing` metres apart, centred on the geometry's bounds; a point
/// is free when it keeps the clearance, and neighbours along x or y are
/// linked when the segment between them keeps it too.
struct TourGraph {
    nx: usize,
    ny: usize,
    /// Map-frame position of point 0, metres.
    corner: DVec2,
    spacing: f64,
    free: Vec<bool>,
    /// Edge to the +x neighbour (the graph is undirected).
    right: Vec<bool>,
    /// Edge to the +y neighbour.
    up: Vec<bool>,
}

impl TourGraph {
    /// The graph, or `None` for a degenerate spacing, radius or geometry, or
    /// a grid of more than a million points.
    fn new(geometry: &StaticGeometry, spacing: f64, clearance: f64, radius: f64) -> Option<Self> {
        let (min, max) = geometry.bounds();
        if spacing.is_nan()
            || spacing <= 0.0
            || radius.is_nan()
            || radius < 0.0
            || (max - min).min_element() <= 0.0
        {
            return None;
        }
        let nx = ((max.x - min.x) / spacing).floor() as usize + 1;
        let ny = ((max.y - min.y) / spacing).floor() as usize + 1;
        if nx.saturating_mul(ny) > 1_000_000 {
            return None;
        }
        let offset = ((max - min) - DVec2::new((nx - 1) as f64, (ny - 1) as f64) * spacing) * 0.5;
        let mut g = TourGraph {
            nx,
            ny,
            corner: min + offset,
            spacing,
            free: Vec::new(),
            right: vec![false; nx * ny],
            up: vec![false; nx * ny],
        };
        g.free = (0..nx * ny)
            .map(|k| geometry.is_free(g.pos(k), clearance))
            .collect();
        for k in 0..nx * ny {
            if !g.free[k] {
                continue;
            }
            if k % nx + 1 < nx && g.free[k + 1] {
                g.right[k] = geometry.segment_clear(g.pos(k), g.pos(k + 1), clearance);
            }
            if k / nx + 1 < ny && g.free[k + nx] {
                g.up[k] = geometry.segment_clear(g.pos(k), g.pos(k + nx), clearance);
            }
        }
        Some(g)
    }

    /// Map-frame position of point `k`, metres.
    fn pos(&self, k: usize) -> DVec2 {
        self.corner + DVec2::new((k % self.nx) as f64, (k / self.nx) as f64) * self.spacing
    }

    /// The linked neighbours of `k` (+x, +y, -x, -y; `usize::MAX` where
    /// there is no edge).
    fn neighbours(&self, k: usize) -> [usize; 4] {
        let nx = self.nx;
        let mut out = [usize::MAX; 4];
        if self.right[k] {
            out[0] = k + 1;
        }
        if self.up[k] {
            out[1] = k + nx;
        }
        if !k.is_multiple_of(nx) && self.right[k - 1] {
            out[2] = k - 1;
        }
        if k >= nx && self.up[k - nx] {
            out[3] = k - nx;
        }
        out
    }

    /// The free point nearest to `start` with a clear line to it.
    fn nearest_start(
        &self,
        geometry: &StaticGeometry,
        start: DVec2,
        clearance: f64,
    ) -> Option<usize> {
        let mut first = None;
        let mut best = f64::INFINITY;
        for k in (0..self.nx * self.ny).filter(|&k| self.free[k]) {
            let d = (self.pos(k) - start).length();
            if d < best && geometry.segment_clear(start, self.pos(k), clearance) {
                best = d;
                first = Some(k);
            }
        }
        first
    }

    /// Marks as covered the points of the graph ball of `reach` steps around
    /// `k` that lie within `radius` metres of it. `dist` is all `u32::MAX`
    /// before and after.
    fn cover_from(
        &self,
        k: usize,
        reach: u32,
        radius: f64,
        covered: &mut [bool],
        dist: &mut [u32],
    ) {
        let mut queue = VecDeque::from([k]);
        let mut touched = vec![k];
        dist[k] = 0;
        while let Some(c) = queue.pop_front() {
            if (self.pos(c) - self.pos(k)).length() <= radius {
                covered[c] = true;
            }
            if dist[c] >= reach {
                continue;
            }
            for n in self.neighbours(c) {
                if n != usize::MAX && dist[n] == u32::MAX {
                    dist[n] = dist[c] + 1;
                    touched.push(n);
                    queue.push_back(n);
                }
            }
        }
        for t in touched {
            dist[t] = u32::MAX;
        }
    }

    /// Breadth-first search from `current` for the nearest uncovered point:
    /// the graph path from it back to `current` (goal first), or `None`
    /// when every reachable point is covered. `parent` is all `usize::MAX`
    /// before and after.
    fn path_to_uncovered(
        &self,
        current: usize,
        covered: &[bool],
        parent: &mut [usize],
    ) -> Option<Vec<usize>> {
        let mut queue = VecDeque::from([current]);
        let mut seen = vec![current];
        parent[current] = current;
        let mut goal = None;
        while let Some(c) = queue.pop_front() {
            if !covered[c] {
                goal = Some(c);
                break;
            }
            for n in self.neighbours(c) {
                if n != usize::MAX && parent[n] == usize::MAX {
                    parent[n] = c;
                    seen.push(n);
                    queue.push_back(n);
                }
            }
        }
        let path = goal.map(|goal| {
            let mut path = vec![goal];
            while *path.last().expect("non-empty") != current {
                let c = *path.last().expect("non-empty");
                path.push(parent[c]);
            }
            path
        });
        for s in seen {
            parent[s] = usize::MAX;
        }
        path
    }
}

/// Greedy simplification of a walk (see [`auto_tour`]).
fn shortcut(
    geometry: &StaticGeometry,
    pts: &[DVec2],
    clearance: f64,
    tolerance: f64,
) -> Vec<DVec2> {
    use crate::geometry::point_segment_distance;
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let mut out = vec![pts[0]];
    let mut i = 0;
    while i + 1 < pts.len() {
        // Extend j while pts[i] -> pts[j] is clear and covers pts[i+1..j].
        let mut j = i + 1;
        while j + 1 < pts.len() {
            let c = j + 1;
            let (a, b) = (pts[i], pts[c]);
            let covers = pts[i + 1..c]
                .iter()
                .all(|&p| point_segment_distance(p, a, b) <= tolerance);
            if !covers || !geometry.segment_clear(a, b, clearance) {
                break;
            }
            j = c;
        }
        out.push(pts[j]);
        i = j;
    }
    simplify_collinear(&out)
}

/// Drop interior points of straight runs (same direction on both sides).
pub fn simplify_collinear(pts: &[DVec2]) -> Vec<DVec2> {
    let mut out: Vec<DVec2> = Vec::with_capacity(pts.len());
    for &p in pts {
        if out.last() == Some(&p) {
            continue;
        }
        if out.len() >= 2 {
            let a = out[out.len() - 2];
            let b = out[out.len() - 1];
            let (u, v) = (b - a, p - b);
            if u.perp_dot(v).abs() <= 1e-12 * (u.length() * v.length()).max(1e-300)
                && u.dot(v) > 0.0
            {
                out.pop();
            }
        }
        out.push(p);
    }
    out
}
