//! The floor plan of each family: structure, mapping route, probe, units,
//! then furniture, landmarks, glass (panes, or in the rooms family glass
//! walls) and clutter (in that order, from one seeded stream).

use std::f64::consts::PI;

use sim::DVec2;
use sim::generators::{OfficeRow, Placement, Sides};

use crate::layout::{Draws, Plan, Structure, WALL, closed_box_walls, rect};
use crate::{Family, Params, Solid};

/// The plan of `family` with `params` (already validated).
pub fn plan(family: Family, params: &Params) -> Plan {
    let mut draws = Draws::new(params.seed);
    let (mut plan, template) = match family {
        Family::Offices => rooms(params, &mut draws, Sides::Left, [4.0, 4.5], 2.2),
        Family::Hotel => rooms(params, &mut draws, Sides::Both, [3.5, 4.0], 2.0),
        Family::Warehouse => warehouse(params, &mut draws),
        Family::Hall => hall(params, &mut draws),
        Family::Corridor => corridor(params, &mut draws),
        Family::Rooms => crate::rooms::plan(params, &mut draws),
    };
    furnish(&mut plan, &template, params, &mut draws);
    landmarks(&mut plan, family, params, &mut draws);
    if family == Family::Rooms {
        crate::rooms::glass_partitions(&mut plan, params, &mut draws);
    } else {
        glass_panes(&mut plan, family, params, &mut draws);
    }
    plan.clutter(&mut draws, params.clutter);
    plan
}

/// One piece of the furniture every unit gets: its solid in unit `k`
/// before any variation.
pub type Template = Vec<Box<dyn Fn(usize) -> Solid>>;

/// Furniture: the template's first `params.furniture` pieces in every unit,
/// each moved and turned by the variation (a piece that no longer fits is
/// drawn again, up to 8 times, then left out of that unit).
fn furnish(plan: &mut Plan, template: &Template, params: &Params, draws: &mut Draws) {
    let shift = 0.4 * params.variation;
    let turn = 0.3 * params.variation;
    for k in 0..plan.units.len() {
        let area = plan.units[k];
        for piece in template.iter().take(params.furniture) {
            let base = piece(k);
            for _ in 0..8 {
                let moved = varied(base, draws, shift, turn);
                if plan.place(moved, &area) {
                    break;
                }
            }
        }
    }
}

fn varied(s: Solid, draws: &mut Draws, shift: f64, turn: f64) -> Solid {
    if shift == 0.0 && turn == 0.0 {
        return s;
    }
    let d = DVec2::new(draws.symmetric(shift), draws.symmetric(shift));
    match s {
        Solid::Box {
            center,
            size,
            rotation,
        } => Solid::Box {
            center: center + d,
            size,
            rotation: rotation + draws.symmetric(turn),
        },
        Solid::Circle { center, radius } => Solid::Circle {
            center: center + d,
            radius,
        },
    }
}

/// Landmarks: one distinct solid in each of `params.landmarks` units drawn
/// at random, at a random free position of the unit (50 tries).
fn landmarks(plan: &mut Plan, family: Family, params: &Params, draws: &mut Draws) {
    // The corridor is narrow: its landmarks must fit beside the route.
    let scale = if family == Family::Corridor { 0.6 } else { 1.0 };
    for (i, k) in draws
        .distinct(plan.units.len(), params.landmarks)
        .into_iter()
        .enumerate()
    {
        let area = plan.units[k];
        let placed = plan.place_random(draws, &area, 50, |p, d| {
            if i % 2 == 0 {
                Solid::Box {
                    center: p,
                    size: DVec2::new(0.6, 0.4) * scale,
                    rotation: d.symmetric(PI),
                }
            } else {
                Solid::Circle {
                    center: p,
                    radius: 0.2 * scale,
                }
            }
        });
        plan.landmarks += placed as usize;
    }
}

/// Glass panes: a 1.2 m x 0.05 m partition of glass in each of
/// `params.glass` units drawn at random, at a random free position of the
/// unit, along x or y as walls are (50 tries).
fn glass_panes(plan: &mut Plan, family: Family, params: &Params, draws: &mut Draws) {
    let scale = if family == Family::Corridor { 0.6 } else { 1.0 };
    for k in draws.distinct(plan.units.len(), params.glass) {
        let area = plan.units[k];
        let placed = plan.place_random(draws, &area, 50, |p, d| Solid::Box {
            center: p,
            size: DVec2::new(1.2 * scale, 0.05),
            rotation: if d.below(2) == 0 { 0.0 } else { PI / 2.0 },
        });
        if placed {
            plan.glass.push(plan.solids.len() - 1);
        }
    }
}

/// Offices (rooms on one side) and hotels (both sides): an office row of
/// `room` = [width, depth] metres with a `corridor` metres wide; a hotel's
/// units are the rooms on both sides. The probe is a random room's centre.
fn rooms(
    params: &Params,
    draws: &mut Draws,
    sides: Sides,
    room: [f64; 2],
    corridor: f64,
) -> (Plan, Template) {
    let [r, d] = room;
    let row = OfficeRow {
        placement: Placement {
            origin: DVec2::ZERO,
            rotation: 0.0,
        },
        count: params.units,
        room_width: r,
        room_depth: d,
        door_width: 1.0,
        corridor_width: corridor,
        wall_thickness: WALL,
        sides,
        closed_ends: true,
    };
    let tour = row.generate().tour;
    let h = WALL / 2.0;
    let n = params.units;
    let mut units = Vec::new();
    // (room index along the corridor, +1 left / -1 right)
    let mut which = Vec::new();
    for side in [1.0, -1.0] {
        if (side > 0.0 && sides == Sides::Right) || (side < 0.0 && sides == Sides::Left) {
            continue;
        }
        for i in 0..n {
            let x0 = i as f64 * r;
            units.push(if side > 0.0 {
                rect(x0 + h, corridor + h, x0 + r - h, corridor + d - h)
            } else {
                rect(x0 + h, -d + h, x0 + r - h, -h)
            });
            which.push((i, side));
        }
    }
    let k = draws.below(units.len());
    let c = (units[k].min + units[k].max) * 0.5;
    let probe = (DVec2::new(c.x, c.y), draws.symmetric(PI));
    let mut plan = Plan::new(Structure::OfficeRow(row), tour, probe);
    plan.floor = units.clone();
    plan.floor.push(rect(h, h, n as f64 * r - h, corridor - h));
    plan.units = units;
    // Room-local (u along the corridor from the room's side wall, v from
    // the corridor wall into the room) to the map frame.
    let to_map = move |k: usize, u: f64, v: f64| -> DVec2 {
        let (i, side) = which[k];
        let x = i as f64 * r + u;
        let y = if side > 0.0 { corridor + v } else { -v };
        DVec2::new(x, y)
    };
    let piece = |u: f64, v: f64, sx: f64, sy: f64| -> Box<dyn Fn(usize) -> Solid> {
        let to_map = to_map.clone();
        Box::new(move |k| Solid::aligned(to_map(k, u, v), DVec2::new(sx, sy)))
    };
    let template: Template = vec![
        piece(0.85, d - 0.45, 1.2, 0.6),     // desk in the back corner
        piece(r - 0.5, d - 0.35, 0.6, 0.4),  // cabinet in the other back corner
        piece(0.3, d / 2.0 - 0.2, 0.4, 1.2), // shelf along a side wall
        piece(r - 0.35, 0.9, 0.4, 0.4),      // box by the door wall
    ];
    (plan, template)
}

/// Warehouse: identical shelves (12 m x 1 m) with aisles 2.6 m wide
/// between them and 3 m end zones; the route drives every aisle in a
/// serpentine. The probe is in a random aisle.
fn warehouse(params: &Params, draws: &mut Draws) -> (Plan, Template) {
    const SHELF: f64 = 1.0;
    const AISLE: f64 = 2.6;
    const END: f64 = 3.0;
    const LENGTH: f64 = 12.0;
    let a = params.units;
    let h = WALL / 2.0;
    let pitch = SHELF + AISLE;
    let shelf_y = move |k: usize| h + k as f64 * pitch;
    let aisle_y = move |k: usize| shelf_y(k) + SHELF + AISLE / 2.0;
    let (l, hh) = (2.0 * END + LENGTH, shelf_y(a) + SHELF + h);
    let mut route = Vec::new();
    for k in 0..a {
        let (x0, x1) = if k % 2 == 0 {
            (END / 2.0, l - END / 2.0)
        } else {
            (l - END / 2.0, END / 2.0)
        };
        route.push(DVec2::new(x0, aisle_y(k)));
        route.push(DVec2::new(x1, aisle_y(k)));
    }
    let k = draws.below(a);
    let probe = (
        DVec2::new(draws.between(END + 2.0, l - END - 2.0), aisle_y(k)),
        if draws.below(2) == 0 { 0.0 } else { PI },
    );
    let mut plan = Plan::new(closed_box_walls(l, hh), route, probe);
    for k in 0..=a {
        plan.solids.push(Solid::aligned(
            DVec2::new(l / 2.0, shelf_y(k) + SHELF / 2.0),
            DVec2::new(LENGTH, SHELF),
        ));
    }
    plan.units = (0..a)
        .map(|k| rect(END, shelf_y(k) + SHELF, END + LENGTH, shelf_y(k + 1)))
        .collect();
    plan.floor = plan.units.clone();
    plan.floor.push(rect(h, h, END, hh - h));
    plan.floor.push(rect(l - END, h, l - h, hh - h));
    // Goods in front of the shelf faces, alternating sides.
    let piece = move |x: f64, upper: bool| -> Box<dyn Fn(usize) -> Solid> {
        Box::new(move |k| {
            let y = if upper {
                shelf_y(k + 1) - 0.21
            } else {
                shelf_y(k) + SHELF + 0.21
            };
            Solid::aligned(DVec2::new(END + x, y), DVec2::new(0.8, 0.3))
        })
    };
    let template: Template = vec![
        piece(1.5, false),
        piece(4.5, true),
        piece(7.5, false),
        piece(10.5, true),
    ];
    (plan, template)
}

/// Most pillar rows of a hall (its columns are the units).
const MAX_HALL_ROWS: usize = 8;

/// Hall: an open hall with pillars (radius 0.25 m) on a 4 m grid, `units`
/// columns and about half as many rows (2 to [`MAX_HALL_ROWS`]); the route drives the
/// lanes between the pillar rows. Units are the 4 m bays around each
/// column; the hall has no furniture. The probe is between two pillars.
fn hall(params: &Params, draws: &mut Draws) -> (Plan, Template) {
    const SPACING: f64 = 4.0;
    let n = params.units;
    let m = n.div_ceil(2).clamp(2, MAX_HALL_ROWS);
    let (l, hh) = (SPACING * n as f64 + 2.0, SPACING * m as f64 + 2.0);
    let h = WALL / 2.0;
    let lane = |j: usize| 1.0 + SPACING * j as f64;
    let mut route = Vec::new();
    for j in 0..=m {
        let (x0, x1) = if j % 2 == 0 {
            (1.0, l - 1.0)
        } else {
            (l - 1.0, 1.0)
        };
        route.push(DVec2::new(x0, lane(j)));
        route.push(DVec2::new(x1, lane(j)));
    }
    let (i, j) = (draws.below(n), draws.below(m + 1));
    let probe = (
        DVec2::new(3.0 + SPACING * i as f64 + 2.0, lane(j)),
        draws.symmetric(PI),
    );
    let mut plan = Plan::new(closed_box_walls(l, hh), route, probe);
    for i in 0..n {
        for j in 0..m {
            plan.solids.push(Solid::Circle {
                center: DVec2::new(3.0 + SPACING * i as f64, 3.0 + SPACING * j as f64),
                radius: 0.25,
            });
        }
    }
    plan.units = (0..n)
        .map(|i| {
            let x = 3.0 + SPACING * i as f64;
            rect(x - SPACING / 2.0, h, x + SPACING / 2.0, hh - h)
        })
        .collect();
    plan.floor = vec![rect(h, h, l - h, hh - h)];
    (plan, Vec::new())
}

/// Corridor: `units` sections of 6 m, 2.4 m wide, with few features; the
/// route drives it end to end and back. Furniture is small boxes on the
/// walls at the same place in every section. The probe is a random point
/// of the centre line.
fn corridor(params: &Params, draws: &mut Draws) -> (Plan, Template) {
    const SECTION: f64 = 6.0;
    const WIDTH: f64 = 2.4;
    let l = SECTION * params.units as f64;
    let h = WALL / 2.0;
    let yc = WIDTH / 2.0;
    let route = vec![
        DVec2::new(0.8, yc),
        DVec2::new(l - 0.8, yc),
        DVec2::new(0.8, yc),
    ];
    let probe = (
        DVec2::new(draws.between(1.5, l - 1.5), yc),
        if draws.below(2) == 0 { 0.0 } else { PI },
    );
    let mut plan = Plan::new(closed_box_walls(l, WIDTH), route, probe);
    plan.units = (0..params.units)
        .map(|k| {
            let x = SECTION * k as f64;
            rect(x + h, h, x + SECTION - h, WIDTH - h)
        })
        .collect();
    plan.floor = plan.units.clone();
    let piece = move |u: f64, upper: bool| -> Box<dyn Fn(usize) -> Solid> {
        Box::new(move |k| {
            let y = if upper { WIDTH - h - 0.1 } else { h + 0.1 };
            Solid::aligned(DVec2::new(SECTION * k as f64 + u, y), DVec2::new(0.5, 0.2))
        })
    };
    let template: Template = vec![
        piece(1.5, false),
        piece(4.5, true),
        piece(3.0, false),
        piece(0.8, true),
    ];
    (plan, template)
}
