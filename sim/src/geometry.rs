//! Exact 2D geometry of a world: convex polygons and circles in the `map`
//! frame (metres), with ray casting, signed distance, free-space tests and
//! rasterization.
//!
//! API STUB: signatures agreed between crates; bodies are filled in by the
//! geometry work.

use rapier2d::glamx::DVec2;

/// A planar pose in some frame: position in metres, heading in radians
/// (counter-clockwise from +x).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

/// One static solid shape, in the `map` frame (metres).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Convex polygon, vertices counter-clockwise.
    Polygon(Vec<DVec2>),
    /// Disc with centre and radius.
    Circle { center: DVec2, radius: f64 },
}

/// All static geometry of a world with acceleration structures for exact
/// queries.
#[derive(Clone, Debug)]
pub struct StaticGeometry {
    shapes: Vec<Shape>,
}

impl StaticGeometry {
    /// Build the geometry (and its BVH) from solid shapes.
    pub fn new(shapes: Vec<Shape>) -> Self {
        Self { shapes }
    }

    /// The solid shapes this geometry was built from.
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// Distance (metres) from `origin` along the unit vector `dir` to the
    /// first surface, or `None` if nothing is hit within `max_range`.
    pub fn ray_cast(&self, _origin: DVec2, _dir: DVec2, _max_range: f64) -> Option<f64> {
        unimplemented!("geometry stub")
    }

    /// Exact signed distance (metres) to the nearest surface: positive in
    /// free space, negative inside solids.
    pub fn signed_distance(&self, _p: DVec2) -> f64 {
        unimplemented!("geometry stub")
    }

    /// True if the disc of radius `clearance` around `p` touches no solid.
    pub fn is_free(&self, _p: DVec2, _clearance: f64) -> bool {
        unimplemented!("geometry stub")
    }

    /// Axis-aligned bounds (min, max) of all shapes, metres.
    pub fn bounds(&self) -> (DVec2, DVec2) {
        unimplemented!("geometry stub")
    }

    /// Rasterize into an occupancy grid with cell size `resolution` (metres)
    /// covering `bounds` (min, max).
    pub fn rasterize(&self, _resolution: f64, _bounds: (DVec2, DVec2)) -> OccupancyGrid {
        unimplemented!("geometry stub")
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
