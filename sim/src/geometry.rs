//! Exact 2D geometry of a world: convex polygons and circles in the `map`
//! frame (metres), with ray casting, signed distance, free-space tests and
//! rasterization.
//!
//! Queries are exact in `f64` up to rounding. [`StaticGeometry::new`] builds
//! once:
//! - a uniform grid (0.8 m cells) of primitive lists (polygon edges, split
//!   into pieces of at most 1 m, and circles), walked cell by cell for ray
//!   casts: the fastest path for indoor worlds;
//! - a BVH over the same primitives ([`StaticGeometry::ray_cast_bvh`], used
//!   for ray casts when a world is too large and sparse for the grid);
//! - a BVH over whole solids, for distance and overlap queries.
//!
//! The brute-force methods (`*_brute_force`) use independent, obvious
//! algorithms over every shape; tests compare the fast paths against them.
//!
//! Solids of kind [`SolidKind::Glass`] are walls for every query except ray
//! casts, which see a glass surface only near normal incidence (see
//! [`GLASS_MAX_INCIDENCE`]).

use crate::bvh::{Aabb, Bvh};
use rapier2d::glamx::DVec2;

pub use planar::Pose2;

/// The position of a [`Pose2`] as a vector, for the geometry queries.
pub trait PosePosition {
    /// Position (metres), in the pose's frame.
    fn position(&self) -> DVec2;
}

impl PosePosition for Pose2 {
    fn position(&self) -> DVec2 {
        DVec2::new(self.x, self.y)
    }
}

/// One static solid shape, in the `map` frame (metres).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Convex polygon, vertices counter-clockwise.
    Polygon(Vec<DVec2>),
    /// Disc with centre and radius.
    Circle { center: DVec2, radius: f64 },
}

impl Shape {
    /// Axis-aligned rectangle from its min and max corners (metres).
    pub fn rect(min: DVec2, max: DVec2) -> Shape {
        Shape::Polygon(vec![
            min,
            DVec2::new(max.x, min.y),
            max,
            DVec2::new(min.x, max.y),
        ])
    }

    /// Rectangle with centre, full size (metres) and rotation (radians,
    /// counter-clockwise).
    pub fn oriented_box(center: DVec2, size: DVec2, rotation: f64) -> Shape {
        let (s, c) = (libm::sin(rotation), libm::cos(rotation));
        let ax = DVec2::new(c, s) * (size.x * 0.5);
        let ay = DVec2::new(-s, c) * (size.y * 0.5);
        Shape::Polygon(vec![
            center - ax - ay,
            center + ax - ay,
            center + ax + ay,
            center - ax + ay,
        ])
    }

    /// Thick segment: the rectangle of width `thickness` around `a -> b`,
    /// extended by `thickness / 2` past both ends so that wall corners close.
    /// Returns `None` for a zero-length segment or a non-positive thickness.
    pub fn thick_segment(a: DVec2, b: DVec2, thickness: f64) -> Option<Shape> {
        let d = b - a;
        let len = d.length();
        if !(len > 0.0 && thickness > 0.0 && len.is_finite() && thickness.is_finite()) {
            return None;
        }
        let u = d / len * (thickness * 0.5);
        let n = u.perp();
        Some(Shape::Polygon(vec![
            a - u - n,
            b + u - n,
            b + u + n,
            a - u + n,
        ]))
    }

    /// Axis-aligned bounds (metres).
    pub(crate) fn aabb(&self) -> Aabb {
        match self {
            Shape::Polygon(v) => v.iter().fold(Aabb::EMPTY, |b, &p| b.grow(p)),
            Shape::Circle { center, radius } => Aabb {
                min: *center - DVec2::splat(*radius),
                max: *center + DVec2::splat(*radius),
            },
        }
    }

    /// Signed distance (metres) from `p` to this shape: positive outside,
    /// negative inside. Polygons must be convex and counter-clockwise.
    pub fn signed_distance(&self, p: DVec2) -> f64 {
        match self {
            Shape::Circle { center, radius } => (p - *center).length() - radius,
            Shape::Polygon(v) => convex_signed_distance(v, p),
        }
    }

    /// Check that the shape is usable: finite coordinates, polygons with at
    /// least 3 vertices, strictly convex, counter-clockwise and with positive
    /// area; circles with a positive radius. Returns the reason otherwise.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Shape::Circle { center, radius } => {
                if !center.is_finite() {
                    return Err("circle centre is not finite".into());
                }
                if !(*radius > 0.0 && radius.is_finite()) {
                    return Err(format!("circle radius must be > 0 m, got {radius}"));
                }
                Ok(())
            }
            Shape::Polygon(v) => {
                if v.len() < 3 {
                    return Err(format!(
                        "polygon needs at least 3 vertices, got {}",
                        v.len()
                    ));
                }
                if v.iter().any(|p| !p.is_finite()) {
                    return Err("polygon has a non-finite vertex".into());
                }
                let area = polygon_area(v);
                let scale = v.iter().fold(0.0f64, |m, p| m.max(p.abs().max_element()));
                if area.abs() <= 1e-12 * (1.0 + scale * scale) {
                    return Err("polygon is degenerate (zero area)".into());
                }
                if area < 0.0 {
                    return Err("polygon vertices must be counter-clockwise".into());
                }
                let n = v.len();
                for i in 0..n {
                    let a = v[i];
                    let b = v[(i + 1) % n];
                    let c = v[(i + 2) % n];
                    if (b - a).length() == 0.0 {
                        return Err("polygon has two equal consecutive vertices".into());
                    }
                    if (b - a).perp_dot(c - b) < 0.0 {
                        return Err("polygon is not convex".into());
                    }
                }
                Ok(())
            }
        }
    }
}

/// Signed area (m^2), positive for counter-clockwise vertices.
pub(crate) fn polygon_area(v: &[DVec2]) -> f64 {
    let n = v.len();
    (0..n).map(|i| v[i].perp_dot(v[(i + 1) % n])).sum::<f64>() * 0.5
}

/// Distance from `p` to the segment `a -> b` (metres).
#[inline]
pub fn point_segment_distance(p: DVec2, a: DVec2, b: DVec2) -> f64 {
    let e = b - a;
    let ee = e.length_squared();
    let t = if ee > 0.0 {
        ((p - a).dot(e) / ee).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + e * t)).length()
}

/// Signed distance to a convex counter-clockwise polygon.
#[inline]
fn convex_signed_distance(v: &[DVec2], p: DVec2) -> f64 {
    let n = v.len();
    let mut inside = true;
    let mut max_plane = f64::NEG_INFINITY;
    let mut min_seg = f64::INFINITY;
    for i in 0..n {
        let a = v[i];
        let b = v[(i + 1) % n];
        let e = b - a;
        let len = e.length();
        // Distance of p outside the edge's supporting line (positive outside).
        let plane = e.perp_dot(a - p) / len;
        if plane > 0.0 {
            inside = false;
        }
        max_plane = max_plane.max(plane);
        min_seg = min_seg.min(point_segment_distance(p, a, b));
    }
    if inside { max_plane } else { min_seg }
}

/// True if the angle (from `acos`) between the reversed ray direction
/// `dir` and the surface normal `normal` (any lengths) is at most
/// [`GLASS_MAX_INCIDENCE`], for the brute-force cast.
fn within_glass_incidence(dir: DVec2, normal: DVec2) -> bool {
    let cos = -dir.normalize().dot(normal.normalize());
    libm::acos(cos.clamp(-1.0, 1.0)) <= GLASS_MAX_INCIDENCE
}

/// The ray `origin + t dir` clipped by a shape, for the brute-force cast:
/// `(t_in, t_out, normal)` with the parameters where the ray's line enters
/// and leaves the shape and the outward normal (any length) where it
/// enters, or `None` if the line misses the shape.
fn clip_ray(s: &Shape, origin: DVec2, dir: DVec2) -> Option<(f64, f64, DVec2)> {
    match s {
        Shape::Circle { center, radius } => {
            let a = dir.length_squared();
            let oc = origin - *center;
            let b = 2.0 * oc.dot(dir);
            let c = oc.length_squared() - radius * radius;
            let disc = b * b - 4.0 * a * c;
            if disc < 0.0 {
                return None;
            }
            let sq = disc.sqrt();
            let t_in = (-b - sq) / (2.0 * a);
            Some((t_in, (-b + sq) / (2.0 * a), origin + dir * t_in - *center))
        }
        Shape::Polygon(v) => {
            let mut t_in = f64::NEG_INFINITY;
            let mut t_out = f64::INFINITY;
            let mut entry = DVec2::ZERO;
            let n = v.len();
            for i in 0..n {
                let a = v[i];
                let b = v[(i + 1) % n];
                // Outward normal of a counter-clockwise edge.
                let normal = DVec2::new((b - a).y, -(b - a).x);
                let num = normal.dot(a - origin);
                let den = normal.dot(dir);
                if den == 0.0 {
                    if num < 0.0 {
                        return None;
                    }
                } else if den < 0.0 {
                    if num / den > t_in {
                        t_in = num / den;
                        entry = normal;
                    }
                } else {
                    t_out = t_out.min(num / den);
                }
            }
            (t_in <= t_out).then_some((t_in, t_out, entry))
        }
    }
}

/// Distance between segments `a0 -> a1` and `b0 -> b1` (0 if they cross).
fn segment_segment_distance(a0: DVec2, a1: DVec2, b0: DVec2, b1: DVec2) -> f64 {
    let da = a1 - a0;
    let db = b1 - b0;
    let denom = da.perp_dot(db);
    if denom != 0.0 {
        let s = (b0 - a0).perp_dot(db) / denom;
        let t = (b0 - a0).perp_dot(da) / denom;
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            return 0.0;
        }
    }
    point_segment_distance(a0, b0, b1)
        .min(point_segment_distance(a1, b0, b1))
        .min(point_segment_distance(b0, a0, a1))
        .min(point_segment_distance(b1, a0, a1))
}

/// Largest angle of incidence (radians) at which a glass surface returns a
/// LiDAR beam: 20 degrees. The angle of incidence is the angle between the
/// reversed beam direction and the surface's outward normal at the hit
/// point (0 for a beam hitting the surface head-on). A beam at a larger
/// angle passes through the glass as if it were not there and goes on to
/// whatever lies behind: real glass sends a laser back to the sensor only
/// near normal incidence. The same rule holds for glass discs, with the
/// disc's normal at the hit point.
///
/// Only ray casts see glass this way ([`StaticGeometry::ray_cast`] and its
/// variants, [`crate::lidar::ScanCaster`]); physics, distances, free-space
/// tests and rasterization treat glass exactly as a wall.
pub const GLASS_MAX_INCIDENCE: f64 = 20.0 * std::f64::consts::PI / 180.0;

/// `cos(GLASS_MAX_INCIDENCE)`: a glass surface returns a beam when the
/// cosine of the angle of incidence is at least this (a unit test checks it
/// against `libm::cos`).
pub(crate) const GLASS_MIN_COS: f64 = 0.939_692_620_785_908_4;

/// `GLASS_MIN_COS` squared, for tests without square roots.
const GLASS_MIN_COS2: f64 = GLASS_MIN_COS * GLASS_MIN_COS;

/// True if a beam along `d` returns from a glass surface with outward
/// normal `n` (neither needs unit length; `d_dot_n` is `d . n`,
/// `d_len2` and `n_len2` their squared lengths): the surface faces the beam
/// and the angle of incidence is at most [`GLASS_MAX_INCIDENCE`]. Squares
/// are compared, so no square root is taken.
#[inline]
fn glass_returns(d_dot_n: f64, d_len2: f64, n_len2: f64) -> bool {
    d_dot_n < 0.0 && d_dot_n * d_dot_n >= GLASS_MIN_COS2 * d_len2 * n_len2
}

/// Ray primitive: a polygon edge or a circle, stored in BVH leaf order.
/// Glass is marked in fields that the other kind of primitive does not
/// use, so that the primitive stays 40 bytes.
#[derive(Clone, Copy, Debug)]
struct Prim {
    /// Edge start, or circle centre.
    p: DVec2,
    /// Edge vector (end - start); for circles [`GLASS_DISC`] marks glass,
    /// zero otherwise.
    e: DVec2,
    /// Circle radius (> 0); for edges [`EDGE`] or [`GLASS_EDGE`] (< 0).
    r: f64,
}

/// [`Prim::r`] of an edge of an opaque solid.
const EDGE: f64 = -1.0;
/// [`Prim::r`] of an edge of a glass solid.
const GLASS_EDGE: f64 = -2.0;
/// [`Prim::e`] of a glass circle (opaque circles have `e = 0`).
const GLASS_DISC: DVec2 = DVec2::X;

/// What a solid represents, for rendering and export, and whether ray casts
/// see through it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SolidKind {
    /// Walls from polylines and generators.
    Wall,
    /// Boxes, circles and polygons placed as furniture.
    Furniture,
    /// Occupied cells imported from a `map_server` map.
    MapCell,
    /// Glass (any shape marked `glass = true` in a world file): a wall for
    /// physics, distances, rendering and maps, but ray casts see its
    /// surfaces only near normal incidence ([`GLASS_MAX_INCIDENCE`]).
    Glass,
}

/// All static geometry of a world with acceleration structures for exact
/// queries. `Send + Sync`: share it between threads by reference.
#[derive(Clone, Debug)]
pub struct StaticGeometry {
    shapes: Vec<Shape>,
    kinds: Vec<SolidKind>,
    /// Ray primitives in primitive-BVH leaf order.
    prims: Vec<Prim>,
    /// Two-wide flattened nodes of the primitive BVH (empty if the whole
    /// tree is one leaf, see `ray_root_leaf`).
    ray_nodes: Vec<RayNode>,
    /// (first, count) when the primitive BVH is a single leaf.
    ray_root_leaf: Option<(u32, u32)>,
    /// Uniform grid for ray casts (absent for empty or huge sparse worlds).
    ray_grid: Option<RayGrid>,
    /// Shape indices in shape-BVH leaf order.
    shape_order: Vec<u32>,
    shape_bvh: Bvh,
    bounds: Aabb,
}

/// Leaf size of the primitive BVH (ray casts).
const PRIM_LEAF: usize = 4;
/// Leaf size of the shape BVH (distance queries).
const SHAPE_LEAF: usize = 2;
/// Polygon edges longer than this (metres) enter the ray BVH as pieces.
const PRIM_SPLIT_LENGTH: f64 = 1.0;
/// Most polygon-edge pieces the ray structures are built from. Edges are
/// normally split into pieces of at most [`PRIM_SPLIT_LENGTH`] (1 m); when
/// the world's edges add up to more than this many pieces, every piece is
/// made proportionally longer so that the count stays within the limit
/// plus one piece per edge (ray casts stay exact, only less local). A
/// million pieces are 1,000 km of walls; a 500 m x 500 m office floor has
/// a few tens of km.
pub const MAX_EDGE_PIECES: usize = 1_000_000;
/// Most cells any rasterization allocates (one byte each): 250 million,
/// e.g. a 790 m x 790 m floor at 0.05 m per cell (a 500 m x 500 m floor is
/// 100 million).
pub const MAX_RASTER_CELLS: usize = 250_000_000;
/// Tolerance on the edge parameter of a ray hit, so that rounding can never
/// open a gap between two pieces of an edge or at a polygon vertex (the
/// resulting overshoot is below 1e-12 of an edge piece, i.e. < 1e-12 m).
const EDGE_PARAM_EPS: f64 = 1e-12;

impl StaticGeometry {
    /// Build the geometry (and its BVH) from solid shapes. All shapes are
    /// tagged [`SolidKind::Wall`] (opaque). Polygons must be convex and
    /// counter-clockwise (see [`Shape::validate`]); the world loader checks
    /// this and reports errors.
    pub fn new(shapes: Vec<Shape>) -> Self {
        let kinds = vec![SolidKind::Wall; shapes.len()];
        Self::with_kinds(shapes, kinds)
    }

    /// Build from shapes with one [`SolidKind`] tag each (missing tags
    /// default to `Wall`, extra tags are ignored).
    pub fn with_kinds(shapes: Vec<Shape>, mut kinds: Vec<SolidKind>) -> Self {
        kinds.resize(shapes.len(), SolidKind::Wall);
        let bounds = shapes.iter().fold(Aabb::EMPTY, |b, s| b.union(s.aabb()));
        let scale = if shapes.is_empty() {
            1.0
        } else {
            1.0 + bounds.min.abs().max(bounds.max.abs()).max_element()
        };
        let pad = 1e-9 * scale;

        let raw = ray_prims(&shapes, &kinds);
        let prim_boxes: Vec<Aabb> = raw.iter().map(Prim::aabb).collect();
        let prim_bvh = Bvh::build(&prim_boxes, PRIM_LEAF, pad);
        let prims: Vec<Prim> = prim_bvh.order.iter().map(|&i| raw[i as usize]).collect();
        let (ray_nodes, ray_root_leaf) = widen(&prim_bvh);
        let ray_grid = RayGrid::build(&prims, &prim_boxes_sorted(&prims), pad);

        let shape_boxes: Vec<Aabb> = shapes.iter().map(Shape::aabb).collect();
        let shape_bvh = Bvh::build(&shape_boxes, SHAPE_LEAF, pad);
        let shape_order = shape_bvh.order.clone();
        Self {
            shapes,
            kinds,
            prims,
            ray_nodes,
            ray_root_leaf,
            ray_grid,
            shape_order,
            shape_bvh,
            bounds,
        }
    }

    /// The solid shapes this geometry was built from.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// One [`SolidKind`] per shape, same order as [`Self::shapes`].
    pub fn kinds(&self) -> &[SolidKind] {
        &self.kinds
    }

    /// Distance (metres) from `origin` along the unit vector `dir` to the
    /// first surface, or `None` if nothing is hit within `max_range`.
    ///
    /// The result is the smallest `t >= 0` at which the ray enters a solid
    /// (only surfaces facing the ray count). From free space that is the
    /// first surface along the ray; a ray starting inside a solid does not
    /// see that solid's exit and reports the next solid it enters. Rays
    /// parallel to an edge do not hit that edge (they hit the adjacent edges
    /// at its ends instead). A glass surface ([`SolidKind::Glass`]) counts
    /// only when the angle of incidence is at most [`GLASS_MAX_INCIDENCE`];
    /// otherwise the ray passes through it, as a LiDAR beam does.
    ///
    /// Runs through a uniform grid of primitive lists (2D DDA, exact hit
    /// tests) when one was built, otherwise through the BVH
    /// ([`Self::ray_cast_bvh`]); both give the same result up to rounding.
    #[inline]
    pub fn ray_cast(&self, origin: DVec2, dir: DVec2, max_range: f64) -> Option<f64> {
        match &self.ray_grid {
            Some(grid) => grid.ray_cast(origin, dir, max_range),
            None => self.ray_cast_bvh(origin, dir, max_range),
        }
    }

    /// [`Self::ray_cast`] through the primitive BVH: stack-based, near child
    /// first, slab tests on two-wide flattened nodes.
    #[inline]
    pub fn ray_cast_bvh(&self, origin: DVec2, dir: DVec2, max_range: f64) -> Option<f64> {
        if max_range.is_nan() || max_range < 0.0 {
            return None;
        }
        let mut best = max_range;
        let mut hit = false;
        let test_leaf = |start: u32, count: u32, best: &mut f64| -> bool {
            let start = start as usize;
            let mut found = false;
            for q in &self.prims[start..start + count as usize] {
                if let Some(t) = prim_hit(q, origin, dir, *best) {
                    *best = t;
                    found = true;
                }
            }
            found
        };
        let nodes = &self.ray_nodes;
        if nodes.is_empty() {
            if let Some((start, count)) = self.ray_root_leaf {
                hit = test_leaf(start, count, &mut best);
            }
            return hit.then_some(best);
        }
        let inv = DVec2::new(safe_inv(dir.x), safe_inv(dir.y));
        // Stack of (node, entry distance); a full stack falls back to
        // re-walking from the root (never happens for sane trees).
        let mut stack = [(0u32, 0.0f64); 32];
        let mut sp = 0usize;
        let mut ni = 0usize;
        loop {
            let n = &nodes[ni];
            let (t0, h0) = slab(n.min[0], n.max[0], origin, inv, best);
            let (t1, h1) = slab(n.min[1], n.max[1], origin, inv, best);
            let mut next: Option<usize> = None;
            // Near child first.
            let order = if t1 < t0 { [1usize, 0] } else { [0usize, 1] };
            for c in order {
                let (tc, hc) = if c == 0 { (t0, h0) } else { (t1, h1) };
                if !hc || tc > best {
                    continue;
                }
                if n.count[c] > 0 {
                    hit |= test_leaf(n.child[c], n.count[c], &mut best);
                } else if next.is_none() {
                    next = Some(n.child[c] as usize);
                } else if sp < stack.len() {
                    stack[sp] = (n.child[c], tc);
                    sp += 1;
                } else {
                    // Stack overflow: finish this subtree recursively.
                    if let Some(t) =
                        self.ray_cast_subtree(n.child[c] as usize, origin, dir, inv, best)
                    {
                        best = t;
                        hit = true;
                    }
                }
            }
            if let Some(nx) = next {
                ni = nx;
                continue;
            }
            // Pop the next subtree that can still hold a closer hit.
            loop {
                if sp == 0 {
                    return hit.then_some(best);
                }
                sp -= 1;
                let (nx, tn) = stack[sp];
                if tn <= best {
                    ni = nx as usize;
                    break;
                }
            }
        }
    }

    /// Recursive traversal of one subtree (only used on stack overflow).
    fn ray_cast_subtree(
        &self,
        ni: usize,
        origin: DVec2,
        dir: DVec2,
        inv: DVec2,
        mut best: f64,
    ) -> Option<f64> {
        let n = &self.ray_nodes[ni];
        let mut hit = false;
        for c in 0..2 {
            let (tc, hc) = slab(n.min[c], n.max[c], origin, inv, best);
            if !hc || tc > best {
                continue;
            }
            if n.count[c] > 0 {
                let start = n.child[c] as usize;
                for q in &self.prims[start..start + n.count[c] as usize] {
                    if let Some(t) = prim_hit(q, origin, dir, best) {
                        best = t;
                        hit = true;
                    }
                }
            } else if let Some(t) =
                self.ray_cast_subtree(n.child[c] as usize, origin, dir, inv, best)
            {
                best = t;
                hit = true;
            }
        }
        hit.then_some(best)
    }

    /// Reference ray cast: every shape is clipped against the ray
    /// independently (Cyrus-Beck for polygons, the quadratic for circles); a
    /// glass shape counts when the angle (from `acos`) between the reversed
    /// ray and the outward normal where the ray enters it is at most
    /// [`GLASS_MAX_INCIDENCE`]. Same contract as [`Self::ray_cast`]; slow,
    /// for tests.
    pub fn ray_cast_brute_force(&self, origin: DVec2, dir: DVec2, max_range: f64) -> Option<f64> {
        let mut best: Option<f64> = None;
        for (s, kind) in self.shapes.iter().zip(&self.kinds) {
            let Some((t_in, t_out, normal)) = clip_ray(s, origin, dir) else {
                continue;
            };
            // Entering the shape ahead of the origin (a shape that contains
            // the origin is not entered).
            let t = t_in;
            let entered = t_in <= t_out && t >= 0.0 && t <= max_range && best.is_none_or(|b| t < b);
            let returns = *kind != SolidKind::Glass || within_glass_incidence(dir, normal);
            if entered && returns {
                best = Some(t);
            }
        }
        best
    }

    /// Exact signed distance (metres) to the nearest surface: positive in
    /// free space, negative inside solids.
    ///
    /// Outside all solids this is the exact Euclidean distance to the union
    /// of solids. Inside, it is `min` over shapes of each shape's signed
    /// distance, i.e. minus the largest penetration depth into a single
    /// shape; where solids overlap this can underestimate the depth into the
    /// union.
    pub fn signed_distance(&self, p: DVec2) -> f64 {
        self.nearest(p, f64::INFINITY).0
    }

    /// Signed distance and index (into [`Self::shapes`]) of the nearest
    /// solid, or `(INFINITY, None)` for empty geometry.
    pub fn nearest_shape(&self, p: DVec2) -> (f64, Option<usize>) {
        self.nearest(p, f64::INFINITY)
    }

    /// Best signed distance below `cutoff` (returns `cutoff` if none).
    fn nearest(&self, p: DVec2, cutoff: f64) -> (f64, Option<usize>) {
        let nodes = &self.shape_bvh.nodes;
        let mut best = cutoff;
        let mut best_i = None;
        if nodes.is_empty() {
            return (best, None);
        }
        // Fixed stack; deeper trees spill into a vector (never for sane
        // trees), so the common query does not allocate.
        let mut stack = [(0u32, 0.0f64); 48];
        let mut sp = 0usize;
        let mut spill: Vec<(u32, f64)> = Vec::new();
        fn push(
            e: (u32, f64),
            stack: &mut [(u32, f64); 48],
            sp: &mut usize,
            spill: &mut Vec<(u32, f64)>,
        ) {
            if *sp < stack.len() {
                stack[*sp] = e;
                *sp += 1;
            } else {
                spill.push(e);
            }
        }
        push(
            (0, aabb_of(&nodes[0]).distance(p)),
            &mut stack,
            &mut sp,
            &mut spill,
        );
        loop {
            let (ni, d) = if let Some(e) = spill.pop() {
                e
            } else if sp > 0 {
                sp -= 1;
                stack[sp]
            } else {
                break;
            };
            let ni = ni as usize;
            // Shapes in a box at distance d > 0 have signed distance >= d.
            if d > 0.0 && d >= best {
                continue;
            }
            let node = nodes[ni];
            if node.count == 0 {
                let l = ni + 1;
                let r = node.index as usize;
                let dl = aabb_of(&nodes[l]).distance(p);
                let dr = aabb_of(&nodes[r]).distance(p);
                // Visit the nearer child first (pushed last).
                if dl <= dr {
                    push((r as u32, dr), &mut stack, &mut sp, &mut spill);
                    push((l as u32, dl), &mut stack, &mut sp, &mut spill);
                } else {
                    push((l as u32, dl), &mut stack, &mut sp, &mut spill);
                    push((r as u32, dr), &mut stack, &mut sp, &mut spill);
                }
            } else {
                let start = node.index as usize;
                for &si in &self.shape_order[start..start + node.count as usize] {
                    let sd = self.shapes[si as usize].signed_distance(p);
                    if sd < best {
                        best = sd;
                        best_i = Some(si as usize);
                    }
                }
            }
        }
        (best, best_i)
    }

    /// Reference signed distance: distance to every edge of every shape,
    /// sign from a crossing-number inside test, `min` over shapes. Slow, for
    /// tests.
    pub fn signed_distance_brute_force(&self, p: DVec2) -> f64 {
        let mut best = f64::INFINITY;
        for s in &self.shapes {
            let sd = match s {
                Shape::Circle { center, radius } => {
                    let d = ((p.x - center.x).powi(2) + (p.y - center.y).powi(2)).sqrt();
                    d - radius
                }
                Shape::Polygon(v) => {
                    let n = v.len();
                    let mut dist = f64::INFINITY;
                    let mut inside = false;
                    for i in 0..n {
                        let a = v[i];
                        let b = v[(i + 1) % n];
                        dist = dist.min(point_segment_distance(p, a, b));
                        if (a.y > p.y) != (b.y > p.y) {
                            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                            if p.x < x {
                                inside = !inside;
                            }
                        }
                    }
                    if inside { -dist } else { dist }
                }
            };
            best = best.min(sd);
        }
        best
    }

    /// True if the disc of radius `clearance` (metres) around `p` touches no
    /// solid, i.e. `signed_distance(p) > clearance`.
    pub fn is_free(&self, p: DVec2, clearance: f64) -> bool {
        let nodes = &self.shape_bvh.nodes;
        if nodes.is_empty() {
            return true;
        }
        let mut stack = [0u32; 64];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let ni = stack[sp] as usize;
            let node = nodes[ni];
            if aabb_of(&node).distance(p) > clearance {
                continue;
            }
            if node.count == 0 {
                if sp + 2 > stack.len() {
                    // Degenerate deep tree: fall back to the full query.
                    return self.signed_distance(p) > clearance;
                }
                stack[sp] = node.index;
                stack[sp + 1] = (ni + 1) as u32;
                sp += 2;
                continue;
            }
            let start = node.index as usize;
            for &si in &self.shape_order[start..start + node.count as usize] {
                if self.shapes[si as usize].signed_distance(p) <= clearance {
                    return false;
                }
            }
        }
        true
    }

    /// Distance (metres) from the segment `a -> b` to the nearest solid:
    /// 0 if the segment touches or enters a solid. `INFINITY` when there is
    /// no geometry.
    pub fn segment_distance(&self, a: DVec2, b: DVec2) -> f64 {
        self.segment_distance_below(a, b, f64::INFINITY)
    }

    /// True if every point of the straight segment `a -> b` keeps more than
    /// `clearance` metres from every solid.
    pub fn segment_clear(&self, a: DVec2, b: DVec2, clearance: f64) -> bool {
        // Search with a cutoff just above the clearance; anything found at
        // or below the clearance blocks.
        let cutoff = clearance + clearance.abs() * 1e-12 + f64::MIN_POSITIVE;
        self.segment_distance_below(a, b, cutoff) > clearance
    }

    /// Segment distance if below `cutoff`, else `cutoff`.
    fn segment_distance_below(&self, a: DVec2, b: DVec2, cutoff: f64) -> f64 {
        let nodes = &self.shape_bvh.nodes;
        let mut best = cutoff;
        if nodes.is_empty() {
            return best;
        }
        let seg_box = Aabb::EMPTY.grow(a).grow(b);
        let mut stack = vec![0usize];
        while let Some(ni) = stack.pop() {
            let node = nodes[ni];
            if box_box_distance(seg_box, aabb_of(&node)) >= best {
                continue;
            }
            if node.count == 0 {
                stack.push(node.index as usize);
                stack.push(ni + 1);
                continue;
            }
            let start = node.index as usize;
            for &si in &self.shape_order[start..start + node.count as usize] {
                let d = shape_segment_distance(&self.shapes[si as usize], a, b);
                if d < best {
                    best = d;
                    if best <= 0.0 {
                        return 0.0;
                    }
                }
            }
        }
        best
    }

    /// Axis-aligned bounds (min, max) of all shapes, metres. Both corners
    /// are zero for empty geometry.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        if self.shapes.is_empty() {
            (DVec2::ZERO, DVec2::ZERO)
        } else {
            (self.bounds.min, self.bounds.max)
        }
    }

    /// Rasterize into an occupancy grid with cell size `resolution` (metres)
    /// covering `bounds` (min, max).
    ///
    /// Rule: a cell is occupied (100) when its open square overlaps a solid
    /// by more than 1e-9 m in every direction, which covers both "the cell
    /// centre is inside a solid" and "a solid edge passes through the cell";
    /// cells that only touch a solid along their border stay free (0).
    /// The grid has `ceil((max - min) / resolution)` cells per axis, with its
    /// origin at `bounds.0`. A non-positive or non-finite resolution, or
    /// empty bounds, give a 0 x 0 grid. A grid of more than
    /// [`MAX_RASTER_CELLS`] cells is never allocated: it is an error
    /// (worlds are checked at load for their `/map` at
    /// [`crate::world::MAP_RESOLUTION`]; see [`raster_size`]).
    pub fn try_rasterize(
        &self,
        resolution: f64,
        bounds: (DVec2, DVec2),
    ) -> Result<OccupancyGrid, RasterTooLarge> {
        let (min, _) = bounds;
        let (width, height) = raster_size(resolution, bounds)?;
        if width == 0 {
            return Ok(OccupancyGrid {
                resolution,
                origin: min,
                width: 0,
                height: 0,
                data: Vec::new(),
            });
        }
        let mut data = vec![0i8; width * height];
        const EPS: f64 = 1e-9;
        for s in &self.shapes {
            let b = s.aabb();
            let i0 = (((b.min.x - min.x) / resolution).floor().max(0.0)) as usize;
            let j0 = (((b.min.y - min.y) / resolution).floor().max(0.0)) as usize;
            let i1 =
                (((b.max.x - min.x) / resolution).floor() + 1.0).clamp(0.0, width as f64) as usize;
            let j1 =
                (((b.max.y - min.y) / resolution).floor() + 1.0).clamp(0.0, height as f64) as usize;
            for j in j0..j1 {
                for i in i0..i1 {
                    let cell = &mut data[j * width + i];
                    if *cell == 100 {
                        continue;
                    }
                    let lo = min + DVec2::new(i as f64, j as f64) * resolution;
                    let cb = Aabb {
                        min: lo,
                        max: lo + DVec2::splat(resolution),
                    };
                    if shape_overlaps_box(s, cb, EPS) {
                        *cell = 100;
                    }
                }
            }
        }
        Ok(OccupancyGrid {
            resolution,
            origin: min,
            width,
            height,
            data,
        })
    }

    /// [`StaticGeometry::try_rasterize`] for grids known to fit (such as the
    /// `/map` of a loaded world at [`crate::world::MAP_RESOLUTION`]): a grid
    /// over the [`MAX_RASTER_CELLS`] limit comes back empty (0 x 0) instead
    /// of being allocated; use `try_rasterize` to learn why.
    pub fn rasterize(&self, resolution: f64, bounds: (DVec2, DVec2)) -> OccupancyGrid {
        self.try_rasterize(resolution, bounds)
            .unwrap_or_else(|_| OccupancyGrid {
                resolution,
                origin: bounds.0,
                width: 0,
                height: 0,
                data: Vec::new(),
            })
    }

    /// Sample a pose uniformly in `bounds` (min, max; metres) whose position
    /// keeps more than `clearance` metres from every solid, with a uniform
    /// yaw in [-pi, pi). Tries at most `max_tries` positions; `None` if all
    /// failed. Deterministic for a given RNG state.
    pub fn sample_free_pose<R: rand::Rng + ?Sized>(
        &self,
        rng: &mut R,
        bounds: (DVec2, DVec2),
        clearance: f64,
        max_tries: usize,
    ) -> Option<Pose2> {
        let (min, max) = bounds;
        for _ in 0..max_tries {
            let x = min.x + unit_f64(rng) * (max.x - min.x);
            let y = min.y + unit_f64(rng) * (max.y - min.y);
            let yaw = (unit_f64(rng) * 2.0 - 1.0) * std::f64::consts::PI;
            if self.is_free(DVec2::new(x, y), clearance) {
                return Some(Pose2 { x, y, yaw });
            }
        }
        None
    }
}

/// The ray primitives of `shapes` (one [`SolidKind`] each, same order), in
/// shape order: polygon edges split into pieces of at most
/// [`edge_split_length`], and circles.
fn ray_prims(shapes: &[Shape], kinds: &[SolidKind]) -> Vec<Prim> {
    let split = edge_split_length(shapes);
    let mut raw = Vec::new();
    for (s, kind) in shapes.iter().zip(kinds) {
        let glass = *kind == SolidKind::Glass;
        match s {
            Shape::Polygon(v) => {
                let r = if glass { GLASS_EDGE } else { EDGE };
                for i in 0..v.len() {
                    let a = v[i];
                    let b = v[(i + 1) % v.len()];
                    // Long edges are split into pieces that share exact
                    // end points, so that BVH boxes stay local.
                    let pieces = edge_pieces((b - a).length(), split);
                    let at = |k: usize| {
                        if k == pieces {
                            b
                        } else {
                            a + (b - a) * (k as f64 / pieces as f64)
                        }
                    };
                    for k in 0..pieces {
                        let (p, q) = (at(k), at(k + 1));
                        raw.push(Prim { p, e: q - p, r });
                    }
                }
            }
            Shape::Circle { center, radius } => raw.push(Prim {
                p: *center,
                e: if glass { GLASS_DISC } else { DVec2::ZERO },
                r: *radius,
            }),
        }
    }
    raw
}

/// Pieces an edge of `len` metres is split into at `split` metres per
/// piece: at least one; a non-finite length (never produced by validated
/// shapes) is one piece.
fn edge_pieces(len: f64, split: f64) -> usize {
    if len.is_finite() {
        (len / split).ceil().max(1.0) as usize
    } else {
        1
    }
}

/// Piece length (metres) for the edges of `shapes`: [`PRIM_SPLIT_LENGTH`],
/// or longer when that would give more than [`MAX_EDGE_PIECES`] pieces.
fn edge_split_length(shapes: &[Shape]) -> f64 {
    let mut total = 0.0f64;
    for s in shapes {
        if let Shape::Polygon(v) = s {
            for i in 0..v.len() {
                let len = (v[(i + 1) % v.len()] - v[i]).length();
                if len.is_finite() {
                    total += len;
                }
            }
        }
    }
    let pieces = total / PRIM_SPLIT_LENGTH;
    if pieces > MAX_EDGE_PIECES as f64 {
        PRIM_SPLIT_LENGTH * pieces / MAX_EDGE_PIECES as f64
    } else {
        PRIM_SPLIT_LENGTH
    }
}

/// A raster that would exceed [`MAX_RASTER_CELLS`].
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
#[error(
    "the area spans {} x {} m; at {} m per cell the grid would have {} cells, more than the \
     limit of {} (sim::geometry::MAX_RASTER_CELLS)",
    crate::text::compact(size.x),
    crate::text::compact(size.y),
    crate::text::compact(*resolution),
    crate::text::compact(*cells),
    crate::text::compact(MAX_RASTER_CELLS as f64)
)]
pub struct RasterTooLarge {
    /// Width and height of the area, metres.
    pub size: DVec2,
    /// Cell size, metres.
    pub resolution: f64,
    /// Cells the grid would have.
    pub cells: f64,
}

/// Grid size (columns, rows) of a rasterization with cell size `resolution`
/// (metres) over `bounds` (min, max), as [`StaticGeometry::rasterize`]
/// builds it: `ceil((max - min) / resolution)` cells per axis, at least one.
/// `Ok((0, 0))` for a non-positive or non-finite resolution or empty or
/// non-finite bounds; an error when the grid would have more than
/// [`MAX_RASTER_CELLS`] cells.
pub fn raster_size(
    resolution: f64,
    bounds: (DVec2, DVec2),
) -> Result<(usize, usize), RasterTooLarge> {
    let (min, max) = bounds;
    let size = max - min;
    let ok = resolution > 0.0
        && resolution.is_finite()
        && min.is_finite()
        && max.is_finite()
        && size.x > 0.0
        && size.y > 0.0;
    if !ok {
        return Ok((0, 0));
    }
    let w = (size.x / resolution - 1e-9).ceil().max(1.0);
    let h = (size.y / resolution - 1e-9).ceil().max(1.0);
    let cells = w * h;
    if cells.is_nan() || cells > MAX_RASTER_CELLS as f64 {
        return Err(RasterTooLarge {
            size,
            resolution,
            cells,
        });
    }
    Ok((w as usize, h as usize))
}

/// A node of the ray BVH with both children's boxes inline. `count[c] > 0`
/// marks child `c` as a leaf of primitives `child[c] .. child[c] + count[c]`;
/// otherwise `child[c]` is the index of another `RayNode`.
#[derive(Clone, Copy, Debug)]
struct RayNode {
    min: [DVec2; 2],
    max: [DVec2; 2],
    child: [u32; 2],
    count: [u32; 2],
}

/// Convert a binary BVH into two-wide nodes.
fn widen(bvh: &Bvh) -> (Vec<RayNode>, Option<(u32, u32)>) {
    let nodes = &bvh.nodes;
    if nodes.is_empty() {
        return (Vec::new(), None);
    }
    if nodes[0].count > 0 {
        return (Vec::new(), Some((nodes[0].index, nodes[0].count as u32)));
    }
    let mut out: Vec<RayNode> = Vec::new();
    // (binary node, slot in `out` to fill)
    let mut work = vec![0usize];
    let mut map = vec![u32::MAX; nodes.len()];
    map[0] = 0;
    let blank = RayNode {
        min: [DVec2::ZERO; 2],
        max: [DVec2::ZERO; 2],
        child: [0; 2],
        count: [0; 2],
    };
    out.push(blank);
    while let Some(bi) = work.pop() {
        let wi = map[bi] as usize;
        let kids = [bi + 1, nodes[bi].index as usize];
        for (c, &k) in kids.iter().enumerate() {
            let kn = nodes[k];
            out[wi].min[c] = kn.min;
            out[wi].max[c] = kn.max;
            if kn.count > 0 {
                out[wi].child[c] = kn.index;
                out[wi].count[c] = kn.count as u32;
            } else {
                map[k] = out.len() as u32;
                out[wi].child[c] = out.len() as u32;
                out[wi].count[c] = 0;
                out.push(blank);
                work.push(k);
            }
        }
    }
    (out, None)
}

/// Slab test of a box: (entry distance, hit) with the ray clipped to
/// [0, best].
#[inline(always)]
fn slab(min: DVec2, max: DVec2, o: DVec2, inv: DVec2, best: f64) -> (f64, bool) {
    let t1 = (min - o) * inv;
    let t2 = (max - o) * inv;
    let tmin = fmax(fmax(fmin(t1.x, t2.x), fmin(t1.y, t2.y)), 0.0);
    let tmax = fmin(fmin(fmax(t1.x, t2.x), fmax(t1.y, t2.y)), best);
    (tmin, tmin <= tmax)
}

fn prim_boxes_sorted(prims: &[Prim]) -> Vec<Aabb> {
    prims.iter().map(Prim::aabb).collect()
}

impl Prim {
    fn aabb(&self) -> Aabb {
        if self.r < 0.0 {
            Aabb::EMPTY.grow(self.p).grow(self.p + self.e)
        } else {
            Aabb {
                min: self.p - DVec2::splat(self.r),
                max: self.p + DVec2::splat(self.r),
            }
        }
    }

    /// Conservative overlap test with a box (true may be a near miss).
    fn overlaps(&self, b: Aabb) -> bool {
        if self.r >= 0.0 {
            let c = self.p.clamp(b.min, b.max);
            return (c - self.p).length_squared() <= self.r * self.r;
        }
        let pb = self.aabb();
        if pb.max.x < b.min.x || pb.min.x > b.max.x || pb.max.y < b.min.y || pb.min.y > b.max.y {
            return false;
        }
        // Separating axis: the segment's normal.
        let corners = b.corners();
        let side = |c: DVec2| self.e.perp_dot(c - self.p);
        let all_left = corners.iter().all(|&c| side(c) > 0.0);
        let all_right = corners.iter().all(|&c| side(c) < 0.0);
        !(all_left || all_right)
    }
}

/// Uniform grid over the primitives' bounds: each cell lists (copies of)
/// the primitives that may touch it, so that a ray only tests what lies
/// along its path, cell by cell (Amanatides-Woo traversal).
#[derive(Clone, Debug)]
struct RayGrid {
    min: DVec2,
    max: DVec2,
    cell: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// Cell k holds `items[offsets[k] .. offsets[k + 1]]`; k = iy * nx + ix.
    offsets: Vec<u32>,
    items: Vec<Prim>,
}

/// Default grid cell size, metres.
const GRID_CELL: f64 = 0.8;
/// Largest grid we build; sparser worlds use the BVH.
const GRID_MAX_CELLS: usize = 1 << 20;

impl RayGrid {
    fn build(prims: &[Prim], boxes: &[Aabb], pad: f64) -> Option<RayGrid> {
        if prims.is_empty() {
            return None;
        }
        let b = boxes
            .iter()
            .fold(Aabb::EMPTY, |a, &x| a.union(x))
            .inflate(2.0 * pad);
        let size = b.max - b.min;
        let mut cell = GRID_CELL;
        while ((size.x / cell).ceil().max(1.0) * (size.y / cell).ceil().max(1.0))
            > GRID_MAX_CELLS as f64
        {
            cell *= 2.0;
            if cell > 64.0 {
                return None;
            }
        }
        let nx = (size.x / cell).ceil().max(1.0) as usize;
        let ny = (size.y / cell).ceil().max(1.0) as usize;
        let inv_cell = 1.0 / cell;
        let cell_box = |ix: usize, iy: usize| {
            let lo = b.min + DVec2::new(ix as f64, iy as f64) * cell;
            Aabb {
                min: lo,
                max: lo + DVec2::splat(cell),
            }
            .inflate(pad)
        };
        let range = |lo: f64, hi: f64, o: f64, n: usize| {
            let a = (((lo - o) * inv_cell).floor() - 1.0).max(0.0) as usize;
            let z = ((((hi - o) * inv_cell).floor() + 1.0).max(0.0) as usize).min(n - 1);
            (a.min(n - 1), z)
        };
        // Two passes (count, then fill) so that memory stays at one offset
        // per cell plus the primitive copies.
        let visit = |f: &mut dyn FnMut(usize, usize)| {
            for (i, (q, qb)) in prims.iter().zip(boxes).enumerate() {
                let (x0, x1) = range(qb.min.x, qb.max.x, b.min.x, nx);
                let (y0, y1) = range(qb.min.y, qb.max.y, b.min.y, ny);
                for iy in y0..=y1 {
                    for ix in x0..=x1 {
                        if q.overlaps(cell_box(ix, iy)) {
                            f(iy * nx + ix, i);
                        }
                    }
                }
            }
        };
        let mut counts = vec![0u32; nx * ny + 1];
        visit(&mut |cell, _| counts[cell + 1] += 1);
        for k in 1..counts.len() {
            counts[k] += counts[k - 1];
        }
        let offsets = counts;
        let mut fill = offsets.clone();
        let mut items = vec![prims[0]; offsets[nx * ny] as usize];
        visit(&mut |cell, i| {
            items[fill[cell] as usize] = prims[i];
            fill[cell] += 1;
        });
        Some(RayGrid {
            min: b.min,
            max: b.min + DVec2::new(nx as f64, ny as f64) * cell,
            cell,
            inv_cell,
            nx,
            ny,
            offsets,
            items,
        })
    }

    #[inline]
    fn ray_cast(&self, o: DVec2, d: DVec2, max_range: f64) -> Option<f64> {
        if max_range.is_nan() || max_range < 0.0 {
            return None;
        }
        let inv = DVec2::new(safe_inv(d.x), safe_inv(d.y));
        // Clip the ray to the grid.
        let t1 = (self.min - o) * inv;
        let t2 = (self.max - o) * inv;
        let t_in = fmax(fmax(fmin(t1.x, t2.x), fmin(t1.y, t2.y)), 0.0);
        let t_out = fmin(fmin(fmax(t1.x, t2.x), fmax(t1.y, t2.y)), max_range);
        if t_in > t_out {
            return None;
        }
        let p = o + d * t_in;
        let cx = (((p.x - self.min.x) * self.inv_cell).floor().max(0.0) as usize).min(self.nx - 1);
        let cy = (((p.y - self.min.y) * self.inv_cell).floor().max(0.0) as usize).min(self.ny - 1);
        let mut ix = cx as isize;
        let mut iy = cy as isize;
        let sx: isize = if d.x > 0.0 { 1 } else { -1 };
        let sy: isize = if d.y > 0.0 { 1 } else { -1 };
        // Distance to the next vertical / horizontal cell border.
        let border_t = |i: isize, s: isize, min: f64, oc: f64, invc: f64, dc: f64| -> f64 {
            if dc == 0.0 {
                f64::INFINITY
            } else {
                let k = if s > 0 { i + 1 } else { i };
                (min + k as f64 * self.cell - oc) * invc
            }
        };
        let mut tx = border_t(ix, sx, self.min.x, o.x, inv.x, d.x);
        let mut ty = border_t(iy, sy, self.min.y, o.y, inv.y, d.y);
        let dtx = if d.x == 0.0 {
            f64::INFINITY
        } else {
            self.cell * inv.x.abs()
        };
        let dty = if d.y == 0.0 {
            f64::INFINITY
        } else {
            self.cell * inv.y.abs()
        };
        let mut best = max_range;
        // Stop once the next cell starts beyond the best hit or the grid.
        let mut limit = t_out;
        let mut hit = false;
        let nx = self.nx as isize;
        let ny = self.ny as isize;
        loop {
            let k = (iy * nx + ix) as usize;
            let (a, b) = (self.offsets[k] as usize, self.offsets[k + 1] as usize);
            if a != b {
                for q in &self.items[a..b] {
                    if let Some(t) = prim_hit(q, o, d, best) {
                        best = t;
                        limit = fmin(limit, t);
                        hit = true;
                    }
                }
            }
            // Next cell: along x or y, whichever border comes first.
            if fmin(tx, ty) > limit {
                break;
            }
            if tx < ty {
                ix += sx;
                if ix < 0 || ix >= nx {
                    break;
                }
                tx += dtx;
            } else {
                iy += sy;
                if iy < 0 || iy >= ny {
                    break;
                }
                ty += dty;
            }
        }
        hit.then_some(best)
    }
}

/// Uniform `f64` in [0, 1) from 53 random bits.
fn unit_f64<R: rand::Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

#[inline(always)]
fn aabb_of(n: &crate::bvh::Node) -> Aabb {
    Aabb {
        min: n.min,
        max: n.max,
    }
}

#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b { a } else { b }
}

#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// 1 / x, with a huge finite value for x == 0 so that slab tests never see
/// `0 * inf`.
#[inline(always)]
fn safe_inv(x: f64) -> f64 {
    if x == 0.0 { 1e300 } else { 1.0 / x }
}

/// Hit distance of the ray against one primitive, if it is in [0, best)
/// (a glass primitive only at an angle of incidence of at most
/// [`GLASS_MAX_INCIDENCE`]).
#[inline(always)]
fn prim_hit(q: &Prim, o: DVec2, d: DVec2, best: f64) -> Option<f64> {
    if q.r < 0.0 {
        // o + t d = p + s e; with denom = d x e: t = (ao x e) / denom and
        // s = (ao x d) / denom. Compare numerators against scaled bounds so
        // that only accepted hits pay for a division.
        // Only edges facing the ray count: with counter-clockwise polygons
        // the outward normal is (e.y, -e.x), so the edge faces the ray when
        // d . n = d x e < 0. Then, with den = -(d x e) > 0:
        // t = -(ao x e) / den and s = -(ao x d) / den.
        let denom = d.perp_dot(q.e);
        if denom >= 0.0 {
            return None;
        }
        let ao = q.p - o;
        let den = -denom;
        let tn = -ao.perp_dot(q.e);
        let sn = -ao.perp_dot(d);
        let ok = (tn >= 0.0)
            & (tn < best * den)
            & (sn >= -EDGE_PARAM_EPS * den)
            & (sn <= (1.0 + EDGE_PARAM_EPS) * den);
        if ok {
            let t = tn / den;
            if q.r == GLASS_EDGE && !glass_returns(denom, d.length_squared(), q.e.length_squared())
            {
                return None;
            }
            (t < best).then_some(t)
        } else {
            None
        }
    } else {
        let oc = o - q.p;
        let b = oc.dot(d);
        let c = oc.length_squared() - q.r * q.r;
        let a = d.length_squared();
        let disc = b * b - a * c;
        if disc < 0.0 {
            return None;
        }
        // The entering intersection only.
        let t = (-b - disc.sqrt()) / a;
        if !(t >= 0.0 && t < best) {
            return None;
        }
        // At the hit, the outward normal n = oc + t d has length r and
        // d . n = -sqrt(disc): a glass disc returns the ray when
        // disc >= cos^2 |d|^2 r^2.
        if q.e == GLASS_DISC && disc < GLASS_MIN_COS2 * a * (q.r * q.r) {
            return None;
        }
        Some(t)
    }
}

fn box_box_distance(a: Aabb, b: Aabb) -> f64 {
    let d = (a.min - b.max).max(b.min - a.max).max(DVec2::ZERO);
    d.length()
}

/// Distance from a segment to a shape (0 if they touch or overlap).
fn shape_segment_distance(s: &Shape, a: DVec2, b: DVec2) -> f64 {
    match s {
        Shape::Circle { center, radius } => {
            (point_segment_distance(*center, a, b) - radius).max(0.0)
        }
        Shape::Polygon(v) => {
            if convex_signed_distance(v, a) <= 0.0 || convex_signed_distance(v, b) <= 0.0 {
                return 0.0;
            }
            let n = v.len();
            let mut best = f64::INFINITY;
            for i in 0..n {
                best = best.min(segment_segment_distance(a, b, v[i], v[(i + 1) % n]));
                if best == 0.0 {
                    break;
                }
            }
            best
        }
    }
}

/// True if `s` overlaps the open box `b` shrunk by `eps`.
fn shape_overlaps_box(s: &Shape, b: Aabb, eps: f64) -> bool {
    let b = b.inflate(-eps);
    match s {
        Shape::Circle { center, radius } => {
            let closest = center.clamp(b.min, b.max);
            (closest - *center).length_squared() < radius * radius
        }
        Shape::Polygon(v) => {
            // Separating-axis test: the box axes, then the polygon normals.
            let pb = v.iter().fold(Aabb::EMPTY, |acc, &p| acc.grow(p));
            if pb.max.x <= b.min.x
                || pb.min.x >= b.max.x
                || pb.max.y <= b.min.y
                || pb.min.y >= b.max.y
            {
                return false;
            }
            let corners = b.corners();
            let n = v.len();
            for i in 0..n {
                let a = v[i];
                let e = v[(i + 1) % n] - a;
                // All box corners outside (or on) this edge's line: separated.
                if corners.iter().all(|&c| e.perp_dot(c - a) <= 0.0) {
                    return false;
                }
            }
            true
        }
    }
}

/// Occupancy grid in ROS `nav_msgs/OccupancyGrid` convention: row-major,
/// row 0 at `origin.y`, cell (i, j) covers
/// `[origin.x + i*res, origin.x + (i+1)*res) x [origin.y + j*res, ...)`.
/// Values: 0 free, 100 occupied, -1 unknown.
#[derive(Clone, Debug, PartialEq)]
pub struct OccupancyGrid {
    /// Cell size, metres.
    pub resolution: f64,
    /// World position of the corner of cell (0, 0), metres (`map` frame).
    pub origin: DVec2,
    pub width: usize,
    pub height: usize,
    pub data: Vec<i8>,
}

impl OccupancyGrid {
    /// Value of cell (column `i`, row `j`), or `None` outside the grid.
    pub fn get(&self, i: usize, j: usize) -> Option<i8> {
        (i < self.width && j < self.height).then(|| self.data[j * self.width + i])
    }

    /// Centre of cell (i, j) in the `map` frame (metres).
    pub fn cell_center(&self, i: usize, j: usize) -> DVec2 {
        self.origin + (DVec2::new(i as f64, j as f64) + 0.5) * self.resolution
    }

    /// Cell containing the `map`-frame point `p`, or `None` outside.
    pub fn cell_of(&self, p: DVec2) -> Option<(usize, usize)> {
        let q = (p - self.origin) / self.resolution;
        if !(q.x >= 0.0 && q.y >= 0.0) {
            return None;
        }
        let (i, j) = (q.x.floor() as usize, q.y.floor() as usize);
        (i < self.width && j < self.height).then_some((i, j))
    }

    /// Marks as unknown (-1) what no sensor in the free space around `seeds`
    /// could see, as in a map_server map: free cells that no path of free
    /// cells (8-connected) joins to a seed, and occupied cells with no such
    /// reachable free neighbour (the inside of thick walls and of furniture,
    /// and everything outside the building). Seeds (`map` frame, metres) in
    /// occupied cells or outside the grid are ignored; with no usable seed
    /// the grid is left as it is. Returns the number of cells marked.
    pub fn mark_unseen_unknown(&mut self, seeds: &[DVec2]) -> usize {
        let reached = self.free_reachable_from(seeds);
        if !reached.iter().any(|&r| r) {
            return 0;
        }
        let mut marked = 0;
        for j in 0..self.height {
            for i in 0..self.width {
                let k = j * self.width + i;
                let seen = reached[k] || (self.data[k] > 0 && self.touches(&reached, i, j));
                if !seen && self.data[k] != -1 {
                    self.data[k] = -1;
                    marked += 1;
                }
            }
        }
        marked
    }

    /// Free cells (value 0) joined to a seed through free cells, 8-connected.
    fn free_reachable_from(&self, seeds: &[DVec2]) -> Vec<bool> {
        let mut reached = vec![false; self.data.len()];
        let mut stack: Vec<(usize, usize)> = Vec::new();
        for &p in seeds {
            if let Some((i, j)) = self.cell_of(p)
                && self.data[j * self.width + i] == 0
                && !reached[j * self.width + i]
            {
                reached[j * self.width + i] = true;
                stack.push((i, j));
            }
        }
        while let Some((i, j)) = stack.pop() {
            for (ni, nj) in self.neighbours(i, j) {
                let k = nj * self.width + ni;
                if self.data[k] == 0 && !reached[k] {
                    reached[k] = true;
                    stack.push((ni, nj));
                }
            }
        }
        reached
    }

    /// True if one of the 8 neighbours of (i, j) is marked in `reached`.
    fn touches(&self, reached: &[bool], i: usize, j: usize) -> bool {
        self.neighbours(i, j)
            .any(|(ni, nj)| reached[nj * self.width + ni])
    }

    /// The up to 8 neighbours of cell (i, j) inside the grid.
    fn neighbours(&self, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> + use<> {
        let (w, h) = (self.width as i64, self.height as i64);
        let (i, j) = (i as i64, j as i64);
        (-1i64..=1)
            .flat_map(move |dj| (-1i64..=1).map(move |di| (i + di, j + dj)))
            .filter(move |&(ni, nj)| (ni, nj) != (i, j) && ni >= 0 && nj >= 0 && ni < w && nj < h)
            .map(|(ni, nj)| (ni as usize, nj as usize))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 10 x 8 grid: a room whose walls are 2 cells thick, with one free
    /// cell shut inside the wall and free space all around outside.
    fn walled_room() -> OccupancyGrid {
        let (w, h) = (10, 8);
        let mut data = vec![0i8; w * h];
        for j in 1..7 {
            for i in 1..9 {
                let wall = !(3..=6).contains(&i) || !(3..=4).contains(&j);
                if wall {
                    data[j * w + i] = 100;
                }
            }
        }
        data[w + 1] = 0; // a pocket inside the wall, unreachable
        OccupancyGrid {
            resolution: 1.0,
            origin: DVec2::ZERO,
            width: w,
            height: h,
            data,
        }
    }

    #[test]
    fn unseen_space_is_marked_unknown_and_seen_walls_stay() {
        let mut g = walled_room();
        let before = g.data.clone();
        let marked = g.mark_unseen_unknown(&[DVec2::new(4.5, 3.5), DVec2::new(-5.0, 0.0)]);
        // Brute force: a cell is seen if it is free and joined to the room by free
        // cells, or occupied and next to such a cell.
        let room = |i: usize, j: usize| (3..=6).contains(&i) && (3..=4).contains(&j);
        for j in 0..8 {
            for i in 0..10 {
                let v = g.data[j * 10 + i];
                let near_room = (i.saturating_sub(1)..=i + 1)
                    .any(|a| (j.saturating_sub(1)..=j + 1).any(|b| room(a, b)));
                let want = if room(i, j) {
                    0
                } else if before[j * 10 + i] == 100 && near_room {
                    100
                } else {
                    -1
                };
                assert_eq!(v, want, "cell ({i}, {j})");
            }
        }
        assert_eq!(marked, g.data.iter().filter(|&&v| v == -1).count());
    }

    #[test]
    fn glass_cosine_is_the_cosine_of_the_largest_incidence() {
        assert_eq!(GLASS_MIN_COS, libm::cos(GLASS_MAX_INCIDENCE));
        assert_eq!(GLASS_MAX_INCIDENCE, 20f64.to_radians());
    }

    #[test]
    fn without_a_free_seed_the_grid_is_kept() {
        let mut g = walled_room();
        let before = g.data.clone();
        assert_eq!(g.mark_unseen_unknown(&[DVec2::new(1.5, 2.5)]), 0);
        assert_eq!(g.mark_unseen_unknown(&[]), 0);
        assert_eq!(g.data, before);
    }

    #[test]
    fn wide_ray_tree_covers_every_primitive_once_inside_its_box() {
        let shapes: Vec<Shape> = (0..60)
            .map(|i| {
                let c = DVec2::new((i * 7 % 13) as f64, (i * 5 % 11) as f64);
                if i % 3 == 0 {
                    Shape::Circle {
                        center: c,
                        radius: 0.3,
                    }
                } else {
                    Shape::oriented_box(c, DVec2::new(1.0 + (i % 4) as f64, 0.2), i as f64 * 0.3)
                }
            })
            .collect();
        let g = StaticGeometry::new(shapes);
        let mut seen = vec![0; g.prims.len()];
        let mut stack = vec![0usize];
        while let Some(ni) = stack.pop() {
            let n = g.ray_nodes[ni];
            for c in 0..2 {
                if n.count[c] > 0 {
                    for k in n.child[c]..n.child[c] + n.count[c] {
                        let q = g.prims[k as usize];
                        seen[k as usize] += 1;
                        let (lo, hi) = if q.r < 0.0 {
                            (q.p.min(q.p + q.e), q.p.max(q.p + q.e))
                        } else {
                            (q.p - DVec2::splat(q.r), q.p + DVec2::splat(q.r))
                        };
                        assert!(
                            lo.cmpge(n.min[c]).all() && hi.cmple(n.max[c]).all(),
                            "node {ni} child {c}"
                        );
                    }
                } else {
                    let ch = g.ray_nodes[n.child[c] as usize];
                    for cc in 0..2 {
                        assert!(
                            ch.min[cc].cmpge(n.min[c]).all() && ch.max[cc].cmple(n.max[c]).all()
                        );
                    }
                    stack.push(n.child[c] as usize);
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1), "{seen:?}");
    }
}
