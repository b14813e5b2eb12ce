//! The rooms family: a rectangular floor split recursively (a binary space
//! partition) into rooms of random sizes, each split an interior wall with
//! a door.
//!
//! Map frame, metres. The outer walls' centre lines run around
//! [0, w] x [0, h], about [`ROOM_AREA`] square metres per room asked with
//! w / h = [`ASPECT`]. The leaf whose area is largest and that can still
//! be split is split next, across its longer side where it can be, at a
//! random position that keeps both halves at least [`MIN_ROOM`] wide and
//! the new wall's ends at least [`DOOR_KEEP`] from the doors of the walls
//! it meets. Each new wall gets a door of [`DOOR`] clear width centred at
//! a random position at least [`DOOR_KEEP`] from its ends; later walls
//! keep that distance from it too, so no T-junction comes near a door. A
//! floor that runs out of splittable leaves is split again from the start
//! (up to [`ATTEMPTS`] times), and the one with most rooms is kept.
//!
//! Mapping route: a depth-first walk of the rooms linked by their doors
//! (they form a tree, one door per split), from the first room's centre.
//! Into a neighbour it runs along the room's centre line to the door's
//! lane, along the lane (perpendicular to the wall) through the door's
//! centre to the neighbour's centre line, then to the neighbour's centre;
//! and back the same way once the neighbour's own subtree is done. Room
//! centres keep half a room (at least 1.25 m) from its walls, and lanes
//! [`DOOR_KEEP`] from the walls meeting the door's wall and half the door
//! from its jambs, so the route keeps [`crate::ROUTE_CLEARANCE`] by
//! construction, and the room corners stay free for furniture.

use std::f64::consts::PI;

use sim::DVec2;

use crate::families::Template;
use crate::layout::{Draws, Plan, Structure, WALL, rect};
use crate::{Params, Rect, Solid};

/// Floor area per room asked, square metres (between wall centre lines).
pub const ROOM_AREA: f64 = 16.0;
/// Width over height of the floor.
pub const ASPECT: f64 = 1.5;
/// Least side of a room between wall centre lines, metres.
pub const MIN_ROOM: f64 = 2.5;
/// Clear width of a door, metres.
pub const DOOR: f64 = 1.0;
/// Least distance from a door's centre to the centre line of a wall that
/// meets the door's wall (at its ends or at a T-junction), metres: the
/// door's edges keep 0.7 m from every room corner.
pub const DOOR_KEEP: f64 = 1.2;
/// Most floors split for one world.
pub const ATTEMPTS: usize = 16;
/// Gap between a corner piece of furniture and the walls, metres.
const FURNITURE_GAP: f64 = 0.05;

/// One split: an interior wall and its door.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Split {
    /// Whether the wall runs along y (at x = `at`), else along x (at
    /// y = `at`).
    pub vertical: bool,
    /// The wall's centre line coordinate across it, metres.
    pub at: f64,
    /// Its ends along it, metres (`from` < `to`).
    pub from: f64,
    pub to: f64,
    /// The door's centre along it, metres.
    pub door: f64,
}

impl Split {
    /// The point `t` metres along the wall's line.
    fn point(&self, t: f64) -> DVec2 {
        if self.vertical {
            DVec2::new(self.at, t)
        } else {
            DVec2::new(t, self.at)
        }
    }

    /// The door's centre (map frame, metres).
    pub fn door_centre(&self) -> DVec2 {
        self.point(self.door)
    }

    /// The wall's two pieces either side of the door (open polylines of
    /// centre lines; a thick segment reaches half the wall thickness past
    /// its ends, so the clear opening is [`DOOR`]).
    fn pieces(&self) -> [(Vec<DVec2>, bool); 2] {
        let gap = (DOOR + WALL) / 2.0;
        [
            (
                vec![self.point(self.from), self.point(self.door - gap)],
                false,
            ),
            (
                vec![self.point(self.door + gap), self.point(self.to)],
                false,
            ),
        ]
    }
}

/// A floor split into rooms.
#[derive(Clone, Debug)]
pub struct Floor {
    /// Width and height between the outer walls' centre lines, metres.
    pub size: DVec2,
    /// The rooms between wall centre lines, ordered by their lower left
    /// corner (y, then x).
    pub rooms: Vec<Rect>,
    /// The splits, in the order they were made.
    pub splits: Vec<Split>,
}

/// The coordinate of `p` across a wall (`vertical`: x), and along it.
fn across(p: DVec2, vertical: bool) -> f64 {
    if vertical { p.x } else { p.y }
}

fn along(p: DVec2, vertical: bool) -> f64 {
    across(p, !vertical)
}

/// The floor asked for `units` rooms: [`ROOM_AREA`] each, w / h =
/// [`ASPECT`] (metres).
pub fn floor_size(units: usize) -> DVec2 {
    let area = ROOM_AREA * units as f64;
    let w = libm::sqrt(area * ASPECT);
    DVec2::new(w, area / w)
}

/// `[lo, hi]` without the `blocked` intervals: the parts of positive
/// length, in order.
fn free_intervals(lo: f64, hi: f64, mut blocked: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    blocked.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    let mut start = lo;
    for (a, b) in blocked {
        if a > start {
            out.push((start, a.min(hi)));
        }
        start = start.max(b);
        if start >= hi {
            break;
        }
    }
    if start < hi {
        out.push((start, hi));
    }
    out.retain(|(a, b)| b > a);
    out
}

/// Where a wall across `r` (`vertical`: at some x) may go: both halves at
/// least [`MIN_ROOM`] wide, its ends at least [`DOOR_KEEP`] from the doors
/// of the two walls it meets (metres, map frame).
fn cut_positions(r: &Rect, vertical: bool, splits: &[Split]) -> Vec<(f64, f64)> {
    let (lo, hi) = (across(r.min, vertical), across(r.max, vertical));
    let sides = [along(r.min, vertical), along(r.max, vertical)];
    let blocked = splits
        .iter()
        .filter(|s| s.vertical != vertical && sides.contains(&s.at))
        .filter(|s| s.door > lo && s.door < hi)
        .map(|s| (s.door - DOOR_KEEP, s.door + DOOR_KEEP))
        .collect();
    free_intervals(lo + MIN_ROOM, hi - MIN_ROOM, blocked)
}

/// How a region can be split.
struct Cut {
    /// Whether the new wall runs along y.
    vertical: bool,
    /// Where it may go across the region (metres, map frame).
    free: Vec<(f64, f64)>,
}

/// How `r` can be split: across its longer side if it can, else across
/// the shorter.
fn cut_choice(r: &Rect, splits: &[Split]) -> Option<Cut> {
    let d = r.max - r.min;
    let longer_first = [d.x >= d.y, d.x < d.y];
    longer_first.into_iter().find_map(|vertical| {
        let free = cut_positions(r, vertical, splits);
        (!free.is_empty()).then_some(Cut { vertical, free })
    })
}

/// A uniform draw over the union of `intervals` (not empty).
fn pick(draws: &mut Draws, intervals: &[(f64, f64)]) -> f64 {
    let total: f64 = intervals.iter().map(|(a, b)| b - a).sum();
    let mut u = draws.uniform() * total;
    for &(a, b) in intervals {
        if u < b - a {
            return a + u;
        }
        u -= b - a;
    }
    intervals[intervals.len() - 1].1
}

/// One recursive split of the floor of `size` into up to `units` rooms.
fn split_floor(size: DVec2, units: usize, draws: &mut Draws) -> Floor {
    let mut rooms = vec![rect(0.0, 0.0, size.x, size.y)];
    let mut splits: Vec<Split> = Vec::new();
    while rooms.len() < units {
        // The largest leaf that can be split (the first of equals).
        let mut best: Option<(usize, Cut)> = None;
        for (i, r) in rooms.iter().enumerate() {
            let larger = best.as_ref().is_none_or(|b| r.area() > rooms[b.0].area());
            if larger && let Some(cut) = cut_choice(r, &splits) {
                best = Some((i, cut));
            }
        }
        let Some((i, Cut { vertical, free })) = best else {
            break;
        };
        let r = rooms[i];
        let at = pick(draws, &free);
        let (from, to) = (along(r.min, vertical), along(r.max, vertical));
        let door = draws.between(from + DOOR_KEEP, to - DOOR_KEEP);
        splits.push(Split {
            vertical,
            at,
            from,
            to,
            door,
        });
        let (low, high) = if vertical {
            (
                rect(r.min.x, r.min.y, at, r.max.y),
                rect(at, r.min.y, r.max.x, r.max.y),
            )
        } else {
            (
                rect(r.min.x, r.min.y, r.max.x, at),
                rect(r.min.x, at, r.max.x, r.max.y),
            )
        };
        rooms[i] = low;
        rooms.push(high);
    }
    rooms.sort_by(|a, b| (a.min.y, a.min.x).partial_cmp(&(b.min.y, b.min.x)).unwrap());
    Floor {
        size,
        rooms,
        splits,
    }
}

/// The floor for `units` rooms: the first of up to [`ATTEMPTS`] splits
/// that makes them all, else the one with most rooms (the first of
/// equals).
pub fn floor(units: usize, draws: &mut Draws) -> Floor {
    let size = floor_size(units);
    let mut best: Option<Floor> = None;
    for _ in 0..ATTEMPTS {
        let f = split_floor(size, units, draws);
        if f.rooms.len() == units {
            return f;
        }
        if best.as_ref().is_none_or(|b| f.rooms.len() > b.rooms.len()) {
            best = Some(f);
        }
    }
    best.expect("at least one attempt")
}

impl Floor {
    /// The rooms either side of split `s` that share its door: (low side,
    /// high side), indices into [`Floor::rooms`].
    pub fn door_rooms(&self, s: &Split) -> (usize, usize) {
        let find = |low: bool| {
            self.rooms
                .iter()
                .position(|r| {
                    let side = if low { r.max } else { r.min };
                    across(side, s.vertical) == s.at
                        && along(r.min, s.vertical) < s.door
                        && s.door < along(r.max, s.vertical)
                })
                .expect("a room on each side of every door")
        };
        (find(true), find(false))
    }

    /// The walls: the outer walls (closed) first, then each split's two
    /// pieces in split order (open polylines of centre lines, metres).
    pub fn walls(&self) -> Structure {
        let (w, h) = (self.size.x, self.size.y);
        let outer = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(w, 0.0),
            DVec2::new(w, h),
            DVec2::new(0.0, h),
        ];
        let mut walls = vec![(outer, true)];
        for s in &self.splits {
            walls.extend(s.pieces());
        }
        Structure::Walls(walls)
    }
}

/// Glass in a floor of rooms: `params.glass` interior walls drawn at random
/// (at most one per interior wall) become glass partitions, both pieces
/// either side of their door ([`Floor::walls`] gives split `s` the
/// polylines `1 + 2 s` and `2 + 2 s`).
pub fn glass_partitions(plan: &mut Plan, params: &Params, draws: &mut Draws) {
    let Structure::Walls(walls) = &plan.structure else {
        return;
    };
    let splits = walls.len().saturating_sub(1) / 2;
    for s in draws.distinct(splits, params.glass) {
        plan.glass_walls.push(vec![1 + 2 * s, 2 + 2 * s]);
    }
}

fn centre(r: &Rect) -> DVec2 {
    (r.min + r.max) * 0.5
}

/// Where the lane of split `s`'s door meets the centre line of `room`
/// parallel to the wall (metres, map frame).
fn foot(room: &Rect, s: &Split) -> DVec2 {
    let c = centre(room);
    if s.vertical {
        DVec2::new(c.x, s.door)
    } else {
        DVec2::new(s.door, c.y)
    }
}

/// Appends the walk from the centre of `from` through the door of `s` to
/// the centre of `to` (no point twice in a row).
fn walk(route: &mut Vec<DVec2>, from: &Rect, to: &Rect, s: &Split) {
    for p in [foot(from, s), s.door_centre(), foot(to, s), centre(to)] {
        if route.last() != Some(&p) {
            route.push(p);
        }
    }
}

/// A room on the depth-first walk's stack.
struct Visit {
    room: usize,
    /// The room and the split it was entered from (none: the first room).
    entered: Option<(usize, usize)>,
    /// Its next link to try.
    next: usize,
}

/// The mapping route: a depth-first walk of the rooms through their doors
/// from the first room's centre, back to it at the end (metres, map
/// frame). A single room gets a metre out from its centre and back.
pub fn tour(floor: &Floor) -> Vec<DVec2> {
    let rooms = &floor.rooms;
    let mut links = vec![Vec::new(); rooms.len()];
    for (k, s) in floor.splits.iter().enumerate() {
        let (a, b) = floor.door_rooms(s);
        links[a].push((b, k));
        links[b].push((a, k));
    }
    let mut route = vec![centre(&rooms[0])];
    let mut seen = vec![false; rooms.len()];
    seen[0] = true;
    let mut stack = vec![Visit {
        room: 0,
        entered: None,
        next: 0,
    }];
    while let Some(top) = stack.last_mut() {
        let (k, entered) = (top.room, top.entered);
        if let Some(&(j, s)) = links[k].get(top.next) {
            top.next += 1;
            if !seen[j] {
                seen[j] = true;
                walk(&mut route, &rooms[k], &rooms[j], &floor.splits[s]);
                stack.push(Visit {
                    room: j,
                    entered: Some((k, s)),
                    next: 0,
                });
            }
            continue;
        }
        stack.pop();
        if let Some((p, s)) = entered {
            walk(&mut route, &rooms[k], &rooms[p], &floor.splits[s]);
        }
    }
    if route.len() == 1 {
        let c = route[0];
        route.extend([c + DVec2::X, c]);
    }
    route
}

/// The furniture template: pieces in the room's corners (the interior's,
/// `units`), so that rooms of equal size are furnished alike. The first
/// two fit in every room whatever its doors (see the module docs): a
/// cabinet (0.5 m x 0.4 m) in the back left corner, a box (0.4 m) in the
/// front right; then a desk (1.0 m x 0.5 m) in the back right corner and a
/// shelf (0.3 m x 0.9 m) along the left wall at the front, where the doors
/// and the room's size leave them room.
fn template(units: &[Rect]) -> Template {
    let piece = |right: bool, back: bool, size: DVec2| -> Box<dyn Fn(usize) -> Solid> {
        let units = units.to_vec();
        Box::new(move |k| {
            let (u, e) = (units[k], size * 0.5 + DVec2::splat(FURNITURE_GAP));
            let x = if right { u.max.x - e.x } else { u.min.x + e.x };
            let y = if back { u.max.y - e.y } else { u.min.y + e.y };
            Solid::aligned(DVec2::new(x, y), size)
        })
    };
    vec![
        piece(false, true, DVec2::new(0.5, 0.4)),
        piece(true, false, DVec2::new(0.4, 0.4)),
        piece(true, true, DVec2::new(1.0, 0.5)),
        piece(false, false, DVec2::new(0.3, 0.9)),
    ]
}

/// Rooms: a floor of `params.units` random rooms (fewer when the floor
/// cannot be split that far); the units are the rooms' interiors and the
/// probe is a random room's centre, facing a random way (radians).
pub fn plan(params: &Params, draws: &mut Draws) -> (Plan, Template) {
    let floor = floor(params.units, draws);
    let h = WALL / 2.0;
    let units: Vec<Rect> = floor
        .rooms
        .iter()
        .map(|r| rect(r.min.x + h, r.min.y + h, r.max.x - h, r.max.y - h))
        .collect();
    let k = draws.below(units.len());
    let probe = (centre(&units[k]), draws.symmetric(PI));
    let mut plan = Plan::new(floor.walls(), tour(&floor), probe);
    plan.floor = units.clone();
    let template = template(&units);
    plan.units = units;
    (plan, template)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_intervals_remove_the_blocked_parts() {
        let f = free_intervals(0.0, 10.0, vec![(8.0, 12.0), (2.0, 3.0), (2.5, 4.0)]);
        assert_eq!(f, vec![(0.0, 2.0), (4.0, 8.0)]);
        assert!(free_intervals(1.0, 2.0, vec![(0.0, 3.0)]).is_empty());
        assert!(free_intervals(2.0, 1.0, Vec::new()).is_empty());
    }

    /// Every room keeps its least size, every door its distance from the
    /// ends of its wall and from every wall that ends on it.
    fn check(f: &Floor) {
        for r in &f.rooms {
            let d = r.max - r.min;
            assert!(d.x >= MIN_ROOM && d.y >= MIN_ROOM, "{r:?}");
        }
        for s in &f.splits {
            assert!(s.door - s.from >= DOOR_KEEP && s.to - s.door >= DOOR_KEEP);
            for o in &f.splits {
                let meets = o.vertical != s.vertical
                    && (o.from == s.at || o.to == s.at)
                    && o.at > s.from
                    && o.at < s.to;
                assert!(!meets || (o.at - s.door).abs() >= DOOR_KEEP, "{o:?} {s:?}");
            }
            let (a, b) = f.door_rooms(s);
            assert_ne!(a, b);
        }
    }

    #[test]
    fn floors_keep_the_room_and_door_rules_and_make_the_rooms_asked() {
        let mut short = 0;
        for units in 1..=40 {
            for seed in 0..25 {
                let f = floor(units, &mut Draws::new(seed));
                check(&f);
                assert_eq!(f.splits.len() + 1, f.rooms.len());
                short += (f.rooms.len() < units) as usize;
            }
        }
        assert_eq!(short, 0, "floors with fewer rooms than asked");
    }

    #[test]
    fn the_tour_visits_every_room_and_ends_where_it_started() {
        for units in [1, 2, 5, 13, 30] {
            let f = floor(units, &mut Draws::new(units as u64));
            let route = tour(&f);
            assert!(f.rooms.iter().all(|r| route.contains(&centre(r))));
            assert_eq!(route.first(), route.last());
            assert!(route.windows(2).all(|w| w[0] != w[1]));
            // Every segment is axis-aligned (lanes and centre lines).
            assert!(
                route
                    .windows(2)
                    .all(|w| w[0].x == w[1].x || w[0].y == w[1].y)
            );
        }
    }
}
