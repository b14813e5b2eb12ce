//! A floor plan under construction: its structure (walls or a room-row
//! generator), the solids placed in it, the mapping route and the start,
//! and the placement rules every family shares.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use sim::DVec2;
use sim::generators::OfficeRow;
use sim::geometry::point_segment_distance as segment_distance;

use crate::Rect;
use crate::text::{Solid, WorldText};

/// What a solid keeps from the mapping route beyond the route's own
/// clearance, metres.
const ROUTE_MARGIN: f64 = 0.1;
/// What a solid keeps from the start and probe poses beyond the start
/// clearance, metres.
const START_MARGIN: f64 = 0.2;
/// Gap between two placed solids, metres.
const SOLID_GAP: f64 = 0.05;
/// Wall thickness of every family, metres.
pub const WALL: f64 = 0.1;

/// The seeded stream of every random choice of one world.
pub struct Draws(Pcg64Mcg);

impl Draws {
    pub fn new(seed: u64) -> Self {
        Draws(Pcg64Mcg::seed_from_u64(seed))
    }

    /// Uniform in [0, 1) from 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// Uniform in [lo, hi).
    pub fn between(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// Uniform in [-a, a).
    pub fn symmetric(&mut self, a: f64) -> f64 {
        self.between(-a, a)
    }

    /// Uniform integer in [0, n), n > 0.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.0.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// `k` distinct indices of [0, n), in draw order (a partial shuffle).
    pub fn distinct(&mut self, n: usize, k: usize) -> Vec<usize> {
        let mut all: Vec<usize> = (0..n).collect();
        for i in 0..k.min(n) {
            let j = i + self.below(n - i);
            all.swap(i, j);
        }
        all.truncate(k.min(n));
        all
    }
}

/// How the walls are given.
pub enum Structure {
    /// One `[[office_row]]` generator.
    OfficeRow(OfficeRow),
    /// `[[wall]]` polylines: points and whether each is closed.
    Walls(Vec<(Vec<DVec2>, bool)>),
}

/// A floor plan under construction.
pub struct Plan {
    pub structure: Structure,
    pub solids: Vec<Solid>,
    /// The mapping route (map frame, metres).
    pub route: Vec<DVec2>,
    /// Start of the mapping run: the route's first waypoint, facing the
    /// second (position metres, yaw radians).
    pub start: (DVec2, f64),
    /// The pose whose ambiguity is measured: inside a unit drawn at random.
    pub probe: (DVec2, f64),
    /// Interiors of the identical units.
    pub units: Vec<Rect>,
    /// Where clutter may go: the units and the spaces between them.
    pub floor: Vec<Rect>,
    /// Landmarks placed.
    pub landmarks: usize,
    /// Indices into `solids` of the glass panes.
    pub glass: Vec<usize>,
    /// The glass walls, each as its indices into the [`Structure::Walls`]
    /// polylines (an interior wall with a door is two of them).
    pub glass_walls: Vec<Vec<usize>>,
}

impl Plan {
    /// A plan with its walls, mapping route (at least two waypoints) and
    /// probe pose.
    pub fn new(structure: Structure, route: Vec<DVec2>, probe: (DVec2, f64)) -> Plan {
        let d = route[1] - route[0];
        Plan {
            structure,
            solids: Vec::new(),
            start: (route[0], libm::atan2(d.y, d.x)),
            route,
            probe,
            units: Vec::new(),
            floor: Vec::new(),
            landmarks: 0,
            glass: Vec::new(),
            glass_walls: Vec::new(),
        }
    }

    /// Glass placed: panes plus glass walls.
    pub fn glass_count(&self) -> usize {
        self.glass.len() + self.glass_walls.len()
    }

    /// Places `s` if it lies inside `area`, keeps the route and start
    /// clearances and does not touch a solid placed before; returns whether
    /// it did.
    pub fn place(&mut self, s: Solid, area: &Rect) -> bool {
        let (c, r, e) = (s.center(), s.reach(), s.half_extent());
        let inside = c.x - e.x >= area.min.x
            && c.x + e.x <= area.max.x
            && c.y - e.y >= area.min.y
            && c.y + e.y <= area.max.y;
        let off_route = self
            .route
            .windows(2)
            .all(|w| segment_distance(c, w[0], w[1]) >= r + crate::ROUTE_CLEARANCE + ROUTE_MARGIN);
        let keep = r + sim::world::START_CLEARANCE + START_MARGIN;
        let off_start = c.distance(self.start.0) >= keep && c.distance(self.probe.0) >= keep;
        // Apart by their bounding boxes (a long shelf's disc would cover
        // its whole aisle).
        let apart = self.solids.iter().all(|o| {
            let (oc, oe) = (o.center(), o.half_extent());
            (c.x - oc.x).abs() >= e.x + oe.x + SOLID_GAP
                || (c.y - oc.y).abs() >= e.y + oe.y + SOLID_GAP
        });
        let ok = inside && off_route && off_start && apart;
        if ok {
            self.solids.push(s);
        }
        ok
    }

    /// Tries up to `tries` random positions of `make(position)` in `area`;
    /// returns whether one was placed.
    pub fn place_random(
        &mut self,
        draws: &mut Draws,
        area: &Rect,
        tries: usize,
        mut make: impl FnMut(DVec2, &mut Draws) -> Solid,
    ) -> bool {
        for _ in 0..tries {
            let p = DVec2::new(
                draws.between(area.min.x, area.max.x),
                draws.between(area.min.y, area.max.y),
            );
            let s = make(p, draws);
            if self.place(s, area) {
                return true;
            }
        }
        false
    }

    /// Clutter: `per_100m2` small boxes per 100 square metres of the floor
    /// areas, each at a random free position of a random area (areas drawn
    /// in proportion to their size).
    pub fn clutter(&mut self, draws: &mut Draws, per_100m2: f64) {
        let total: f64 = self.floor.iter().map(Rect::area).sum();
        if total <= 0.0 {
            return;
        }
        let n = libm::round(per_100m2 * total / 100.0) as usize;
        for _ in 0..n {
            let mut pick = draws.uniform() * total;
            let mut area = self.floor[0];
            for a in &self.floor {
                area = *a;
                if pick < a.area() {
                    break;
                }
                pick -= a.area();
            }
            self.place_random(draws, &area, 20, |p, d| Solid::Box {
                center: p,
                size: DVec2::new(d.between(0.25, 0.5), d.between(0.25, 0.5)),
                rotation: d.symmetric(std::f64::consts::PI),
            });
        }
    }

    /// The world file.
    pub fn text(&self, name: &str, comment: &[String]) -> String {
        let mut w = WorldText::new(name, comment);
        w.start(self.start.0, self.start.1);
        w.mapping_route(&self.route);
        match &self.structure {
            Structure::OfficeRow(row) => w.office_row(row),
            Structure::Walls(walls) => {
                for (i, (pts, closed)) in walls.iter().enumerate() {
                    let glass = self.glass_walls.iter().flatten().any(|&j| j == i);
                    w.wall(pts, *closed, WALL, glass);
                }
            }
        }
        for (i, s) in self.solids.iter().enumerate() {
            w.solid_box(s, self.glass.contains(&i));
        }
        w.finish()
    }
}

/// Walls around the rectangle [0, length] x [0, width] (centre lines, metres).
pub fn closed_box_walls(length: f64, width: f64) -> Structure {
    let corners = vec![
        DVec2::new(0.0, 0.0),
        DVec2::new(length, 0.0),
        DVec2::new(length, width),
        DVec2::new(0.0, width),
    ];
    Structure::Walls(vec![(corners, true)])
}

/// A rectangle from its corners.
pub fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
    Rect {
        min: DVec2::new(x0.min(x1), y0.min(y1)),
        max: DVec2::new(x0.max(x1), y0.max(y1)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_distance_matches_the_geometry() {
        let (a, b) = (DVec2::new(0.0, 0.0), DVec2::new(2.0, 0.0));
        assert_eq!(segment_distance(DVec2::new(1.0, 1.5), a, b), 1.5);
        assert_eq!(segment_distance(DVec2::new(3.0, 0.0), a, b), 1.0);
        assert_eq!(segment_distance(DVec2::new(-3.0, 4.0), a, b), 5.0);
        assert_eq!(segment_distance(DVec2::new(1.0, 1.0), a, a), 2f64.sqrt());
    }

    #[test]
    fn distinct_draws_are_distinct_and_in_range() {
        let mut d = Draws::new(3);
        for n in [1, 5, 40] {
            for k in 0..=n {
                let mut v = d.distinct(n, k);
                assert_eq!(v.len(), k);
                assert!(v.iter().all(|&i| i < n));
                v.sort_unstable();
                v.dedup();
                assert_eq!(v.len(), k);
            }
        }
    }

    #[test]
    fn a_solid_on_the_route_or_the_probe_is_refused() {
        let route = vec![DVec2::new(0.0, 1.0), DVec2::new(10.0, 1.0)];
        let mut plan = Plan::new(
            Structure::Walls(Vec::new()),
            route,
            (DVec2::new(5.0, 3.0), 0.0),
        );
        let area = rect(0.0, 0.0, 10.0, 4.0);
        let small = |x: f64, y: f64| Solid::aligned(DVec2::new(x, y), DVec2::new(0.3, 0.3));
        assert_eq!(plan.start, (DVec2::new(0.0, 1.0), 0.0));
        assert!(!plan.place(small(2.0, 1.2), &area), "on the route");
        assert!(!plan.place(small(5.4, 3.0), &area), "on the probe");
        assert!(plan.place(small(2.0, 3.0), &area), "off the route");
        assert!(!plan.place(small(2.1, 3.0), &area), "on another solid");
        assert!(!plan.place(small(9.95, 3.0), &area), "outside the area");
        assert_eq!(plan.solids.len(), 1);
    }
}
