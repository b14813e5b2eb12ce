//! Properties of every family over many seeds and parameters: the world
//! parses (the simulator's own checks of the start and the mapping route),
//! the route keeps its clearance and passes through every unit, the same
//! seed gives the same bytes, and the symmetry breakers do what they say.

use proptest::prelude::*;
use sim::{DVec2, PosePosition};
use worldgen::{Family, Params, ROUTE_CLEARANCE, Rect, generate};

/// Whether the route passes through `unit` (points every 5 cm).
fn route_enters(route: &[DVec2], unit: &Rect) -> bool {
    route.windows(2).any(|w| {
        let steps = (w[0].distance(w[1]) / 0.05).ceil().max(1.0) as usize;
        (0..=steps).any(|k| unit.contains(w[0].lerp(w[1], k as f64 / steps as f64)))
    })
}

fn family() -> impl Strategy<Value = Family> {
    prop::sample::select(Family::ALL.to_vec())
}

fn params() -> impl Strategy<Value = Params> {
    (
        any::<u64>(),
        1usize..=10,
        0usize..=4,
        0.0f64..=1.0,
        0.0f64..=8.0,
    )
        .prop_flat_map(|(seed, units, furniture, variation, clutter)| {
            (0..=units, 0..=units).prop_map(move |(landmarks, glass)| Params {
                seed,
                units,
                furniture,
                variation,
                landmarks,
                clutter,
                glass,
            })
        })
}

/// What every generated world keeps: it parses (the simulator's own checks
/// of the start and the mapping route), the route keeps its clearance and
/// passes through every unit, [meta] records what was made, and the same
/// seed gives the same bytes.
fn world_properties(f: Family, p: &Params) -> Result<(), TestCaseError> {
    let g = generate(f, p).map_err(|e| TestCaseError::fail(e.to_string()))?;
    let w = &g.world;
    // The start keeps the simulator's clearance (checked by the parser
    // too) and the route its own.
    prop_assert!(
        w.geometry
            .is_free(w.start.position(), sim::world::START_CLEARANCE)
    );
    prop_assert!(
        w.first_blocked_segment(&w.mapping_route, ROUTE_CLEARANCE)
            .is_none()
    );
    // (A rooms floor of up to 10 rooms always has the rooms asked.)
    prop_assert_eq!(
        g.units.len(),
        match f {
            Family::Hotel => 2 * p.units,
            _ => p.units,
        }
    );
    for (k, unit) in g.units.iter().enumerate() {
        prop_assert!(
            route_enters(&w.mapping_route, unit),
            "unit {} not on the route",
            k
        );
    }
    prop_assert!(g.landmarks <= p.landmarks);
    prop_assert!(g.glass <= p.glass);
    // The file's [meta] records what was generated and measured.
    let meta = &w.meta;
    prop_assert_eq!(meta["family"].as_str(), Some(f.name()));
    prop_assert_eq!(meta["units"].as_integer(), Some(p.units as i64));
    prop_assert_eq!(meta["landmarks"].as_integer(), Some(g.landmarks as i64));
    prop_assert_eq!(meta["glass"].as_integer(), Some(g.glass as i64));
    let glass_solids = w
        .geometry
        .kinds()
        .iter()
        .filter(|k| **k == sim::geometry::SolidKind::Glass)
        .count();
    // A pane is one solid; a glass wall of the rooms family is the two
    // pieces either side of its door.
    let per_glass = if f == Family::Rooms { 2 } else { 1 };
    prop_assert_eq!(glass_solids, per_glass * g.glass);
    prop_assert_eq!(
        meta["ambiguity_places"].as_integer(),
        Some(g.ambiguity.places as i64)
    );
    // The same seed, the same bytes.
    let again = generate(f, p).unwrap();
    prop_assert_eq!(&g.text, &again.text);
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn every_world_is_valid_and_its_route_reaches_every_unit(f in family(), p in params()) {
        world_properties(f, &p)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(12))]

    // The rooms family draws its floor plan too: more cases of it alone.
    #[test]
    fn every_rooms_world_is_valid_and_its_route_reaches_every_room(p in params()) {
        world_properties(Family::Rooms, &p)?;
    }
}

/// The solids of a world (walls included), as the parser built them.
fn solid_count(g: &worldgen::Generated) -> usize {
    g.world.geometry.shapes().len()
}

#[test]
fn each_control_adds_what_it_names() {
    for f in Family::ALL {
        let base = Params {
            furniture: 0,
            landmarks: 0,
            clutter: 0.0,
            ..Params::defaults(f, 11)
        };
        let plain = generate(f, &base).unwrap();
        let with_landmarks = generate(
            f,
            &Params {
                landmarks: 3,
                ..base
            },
        )
        .unwrap();
        assert_eq!(with_landmarks.landmarks, 3, "{f}");
        assert_eq!(solid_count(&with_landmarks), solid_count(&plain) + 3, "{f}");
        let glazed = generate(f, &Params { glass: 2, ..base }).unwrap();
        assert_eq!(glazed.glass, 2, "{f}");
        let glass_kinds = |g: &worldgen::Generated| {
            g.world
                .geometry
                .kinds()
                .iter()
                .filter(|k| **k == sim::geometry::SolidKind::Glass)
                .count()
        };
        if f == Family::Rooms {
            // Two interior walls turn to glass, both pieces of each.
            assert_eq!(solid_count(&glazed), solid_count(&plain), "{f}");
            assert_eq!(glass_kinds(&glazed), 4, "{f}");
            assert_eq!(glazed.text.matches("glass = true").count(), 4, "{f}");
        } else {
            assert_eq!(solid_count(&glazed), solid_count(&plain) + 2, "{f}");
            assert_eq!(glass_kinds(&glazed), 2, "{f}");
        }
        assert_eq!(glass_kinds(&plain), 0, "{f}");
        let cluttered = generate(
            f,
            &Params {
                clutter: 5.0,
                ..base
            },
        )
        .unwrap();
        assert!(solid_count(&cluttered) > solid_count(&plain), "{f}");
        if f != Family::Hall {
            let furnished = generate(
                f,
                &Params {
                    furniture: 2,
                    ..base
                },
            )
            .unwrap();
            let units = furnished.units.len();
            assert_eq!(
                solid_count(&furnished),
                solid_count(&plain) + 2 * units,
                "{f}"
            );
        }
        // More identical units, a larger world.
        let more = generate(
            f,
            &Params {
                units: base.units + 3,
                ..base
            },
        )
        .unwrap();
        assert!(more.units.len() > plain.units.len(), "{f}");
    }
}

#[test]
fn without_variation_every_unit_has_the_same_furniture() {
    // Offices: each room's furniture is the first room's, moved by the room
    // pitch (4 m); with variation it is not.
    let p = Params {
        furniture: 3,
        landmarks: 0,
        ..Params::defaults(Family::Offices, 5)
    };
    let offsets = |p: &Params| -> Vec<Vec<(i64, i64)>> {
        let g = generate(Family::Offices, p).unwrap();
        g.units
            .iter()
            .map(|u| {
                let mut v: Vec<(i64, i64)> = solid_centres(&g)
                    .into_iter()
                    .filter(|c| u.contains(*c))
                    .map(|c| {
                        let d = c - u.min;
                        ((d.x * 1000.0).round() as i64, (d.y * 1000.0).round() as i64)
                    })
                    .collect();
                v.sort_unstable();
                v
            })
            .collect()
    };
    let same = offsets(&p);
    assert!(
        same.iter().all(|v| v.len() == 3 && *v == same[0]),
        "{same:?}"
    );
    let varied = offsets(&Params {
        variation: 1.0,
        ..p
    });
    assert!(varied.iter().any(|v| *v != varied[0]), "{varied:?}");
}

fn solid_centres(g: &worldgen::Generated) -> Vec<DVec2> {
    let text = &g.text;
    // Centres as written in the file (boxes and circles).
    text.lines()
        .filter_map(|l| l.strip_prefix("center = ["))
        .map(|rest| {
            let v: Vec<f64> = rest
                .trim_end_matches(']')
                .split(',')
                .map(|x| x.trim().parse().unwrap())
                .collect();
            DVec2::new(v[0], v[1])
        })
        .collect()
}

#[test]
fn different_seeds_give_different_worlds() {
    for f in Family::ALL {
        let a = generate(
            f,
            &Params {
                clutter: 3.0,
                ..Params::defaults(f, 1)
            },
        )
        .unwrap();
        let b = generate(
            f,
            &Params {
                clutter: 3.0,
                ..Params::defaults(f, 2)
            },
        )
        .unwrap();
        assert_ne!(a.text, b.text, "{f}");
    }
}

#[test]
fn bad_parameters_are_refused_with_their_name() {
    let ok = Params::defaults(Family::Offices, 0);
    for (bad, word) in [
        (Params { units: 0, ..ok }, "units"),
        (
            Params {
                units: 100_000,
                ..ok
            },
            "units",
        ),
        (Params { furniture: 9, ..ok }, "furniture"),
        (Params { glass: 99, ..ok }, "glass"),
        (
            Params {
                variation: 1.5,
                ..ok
            },
            "variation",
        ),
        (
            Params {
                variation: f64::NAN,
                ..ok
            },
            "variation",
        ),
        (
            Params {
                landmarks: 99,
                ..ok
            },
            "landmarks",
        ),
        (
            Params {
                clutter: -1.0,
                ..ok
            },
            "clutter",
        ),
    ] {
        let e = generate(Family::Offices, &bad)
            .err()
            .expect("accepted")
            .to_string();
        assert!(e.contains(word), "{e}");
    }
}

/// The ambiguity of the start among `units` identical offices (no
/// landmark), with furniture varied by `variation`.
fn office_places(units: usize, variation: f64, seed: u64) -> usize {
    let p = Params {
        units,
        variation,
        landmarks: 0,
        ..Params::defaults(Family::Offices, seed)
    };
    generate(Family::Offices, &p).unwrap().ambiguity.places
}

#[test]
fn more_identical_rooms_give_more_look_alikes() {
    for seed in 0..4 {
        let counts: Vec<usize> = [2, 4, 8]
            .iter()
            .map(|&n| office_places(n, 0.0, seed))
            .collect();
        assert!(
            counts.windows(2).all(|w| w[1] > w[0]),
            "seed {seed}: {counts:?}"
        );
        // Every other room looks like the start's, give or take one.
        assert!(
            counts[2] + 2 >= 8 && counts[2] <= 7,
            "seed {seed}: {counts:?}"
        );
    }
}

#[test]
fn furniture_that_varies_from_room_to_room_breaks_the_symmetry() {
    // Over seeds: a start that faces the door sees only the corridor, which
    // the variation does not change, so single seeds may tie.
    let seeds = 0..6;
    let same: usize = seeds.clone().map(|s| office_places(8, 0.0, s)).sum();
    let varied: usize = seeds.map(|s| office_places(8, 1.0, s)).sum();
    assert!(
        4 * varied < 3 * same,
        "{varied} look-alikes varied, {same} identical"
    );
}

#[test]
fn a_unique_view_has_no_look_alike() {
    // One office: nothing else to mistake it for.
    assert_eq!(office_places(1, 0.0, 0), 0);
}

#[test]
fn sampled_campaign_worlds_span_the_controls_and_are_valid() {
    for f in Family::ALL {
        let ps: Vec<Params> = (0..24).map(|s| Params::sampled(f, s)).collect();
        assert!(ps.iter().all(|p| p.validate().is_ok()), "{f}");
        assert!(ps.iter().any(|p| p.landmarks == 0) && ps.iter().any(|p| p.landmarks == 1));
        assert!(ps.iter().any(|p| p.variation == 0.0) && ps.iter().any(|p| p.variation == 1.0));
        let (lo, hi) = (
            ps.iter().map(|p| p.units).min().unwrap(),
            ps.iter().map(|p| p.units).max().unwrap(),
        );
        assert!(
            lo >= 2 && hi <= 2 * f.default_units() && hi > lo + 2,
            "{f}: {lo}..{hi}"
        );
        assert_eq!(Params::sampled(f, 5), Params::sampled(f, 5));
        for p in ps.iter().take(4) {
            generate(f, p).unwrap();
        }
    }
}

#[test]
fn the_largest_worlds_keep_the_ambiguity_grid_bounded() {
    // 200 corridor sections (1.2 km): the 0.25 m grid would hold about
    // 46,000 free points; the bound holds whatever the size.
    let p = Params {
        units: worldgen::MAX_UNITS,
        ..Params::defaults(Family::Corridor, 1)
    };
    let g = generate(Family::Corridor, &p).unwrap();
    let headings = 360 / worldgen::AMBIGUITY_YAW_STEP_DEG;
    assert!(g.ambiguity.poses > 0);
    assert!(
        g.ambiguity.poses as f64 <= headings as f64 * worldgen::AMBIGUITY_MAX_GRID_POINTS,
        "{} poses",
        g.ambiguity.poses
    );
}

/// The `[[wall]]` polylines of a world file: points (metres) and whether
/// each is closed.
fn wall_polylines(text: &str) -> Vec<(Vec<DVec2>, bool)> {
    let mut walls: Vec<(Vec<DVec2>, bool)> = Vec::new();
    let mut in_wall = false;
    for line in text.lines() {
        if line.starts_with('[') {
            in_wall = line == "[[wall]]";
        } else if let (true, Some(rest)) = (in_wall, line.strip_prefix("points = ")) {
            let nums: Vec<f64> = rest
                .split(['[', ']', ','])
                .filter(|t| !t.trim().is_empty())
                .map(|t| t.trim().parse().unwrap())
                .collect();
            let pts = nums.chunks(2).map(|c| DVec2::new(c[0], c[1])).collect();
            walls.push((pts, false));
        } else if in_wall && line == "closed = true" {
            walls.last_mut().unwrap().1 = true;
        }
    }
    walls
}

fn rooms(units: usize, seed: u64) -> worldgen::Generated {
    let p = Params {
        units,
        ..Params::defaults(Family::Rooms, seed)
    };
    generate(Family::Rooms, &p).unwrap()
}

#[test]
fn the_rooms_family_is_named_and_parsed() {
    assert_eq!("rooms".parse::<Family>().unwrap(), Family::Rooms);
    assert_eq!(Family::Rooms.to_string(), "rooms");
    assert_eq!(Family::Rooms.units_name(), "rooms");
    assert!(Family::ALL.contains(&Family::Rooms));
    let e = "castle".parse::<Family>().unwrap_err();
    assert!(
        e.contains("offices, hotel, warehouse, hall, corridor, rooms"),
        "{e}"
    );
}

#[test]
fn a_rooms_floor_has_the_rooms_asked_and_they_differ_in_size() {
    for units in [1, 2, 3, 5, 8, 13, 21, 40] {
        for seed in 0..3 {
            let g = rooms(units, seed);
            assert_eq!(g.units.len(), units, "{units} rooms, seed {seed}");
            assert_eq!(g.world.meta["units"].as_integer(), Some(units as i64));
            let mut areas: Vec<i64> = g
                .units
                .iter()
                .map(|u| (u.area() * 100.0).round() as i64)
                .collect();
            areas.sort_unstable();
            areas.dedup();
            assert!(units < 3 || areas.len() > 1, "{units} rooms of one size");
            // Every room at least 2.5 m a side between wall centre lines.
            for u in &g.units {
                let d = u.max - u.min;
                assert!(d.x >= 2.4 - 1e-9 && d.y >= 2.4 - 1e-9, "{u:?}");
            }
        }
    }
}

#[test]
fn the_rooms_route_has_a_waypoint_in_every_room() {
    for seed in 0..6 {
        let p = Params {
            units: 4 + 3 * seed as usize,
            clutter: 2.0,
            furniture: 4,
            variation: 0.5,
            ..Params::defaults(Family::Rooms, seed)
        };
        let g = generate(Family::Rooms, &p).unwrap();
        let w = &g.world;
        for (k, u) in g.units.iter().enumerate() {
            assert!(
                w.mapping_route.iter().any(|&q| u.contains(q)),
                "seed {seed}: no waypoint in room {k}"
            );
        }
        assert!(
            w.first_blocked_segment(&w.mapping_route, ROUTE_CLEARANCE)
                .is_none()
        );
    }
}

/// The two pieces of each interior wall (written one after the other)
/// and its door: (piece ending at the door, piece starting after it).
fn interior_walls(g: &worldgen::Generated) -> Vec<([DVec2; 2], [DVec2; 2])> {
    let open: Vec<[DVec2; 2]> = wall_polylines(&g.text)
        .into_iter()
        .filter(|(_, closed)| !closed)
        .map(|(p, _)| [p[0], p[1]])
        .collect();
    assert_eq!(open.len() % 2, 0);
    open.chunks(2).map(|c| (c[0], c[1])).collect()
}

#[test]
fn every_interior_wall_of_a_rooms_floor_has_a_door_the_route_crosses() {
    for (units, seed) in [(2, 0), (6, 1), (12, 2), (25, 3)] {
        let g = rooms(units, seed);
        let walls = interior_walls(&g);
        // One wall per split: the rooms are its leaves.
        assert_eq!(walls.len(), units - 1);
        let route = &g.world.mapping_route;
        for (a, b) in &walls {
            // Collinear, with a 1.0 m clear opening (1.1 m between the
            // centre-line ends, each wall reaching 5 cm past its ends).
            let along = (a[1] - a[0]).normalize();
            assert!((b[1] - b[0]).normalize().abs_diff_eq(along, 1e-3));
            assert!((a[1].distance(b[0]) - 1.1).abs() < 2e-3, "{a:?} {b:?}");
            let door = (a[1] + b[0]) * 0.5;
            let across = along.perp();
            let w = &g.world;
            // Straight across at the door: free; across either piece: a wall.
            assert!(w.segment_clear(door - across, door + across, ROUTE_CLEARANCE));
            for piece in [a, b] {
                let m = (piece[0] + piece[1]) * 0.5;
                assert!(!w.segment_clear(m - across, m + across, 0.0), "{m:?}");
            }
            // The route passes the door's centre, perpendicular to the wall.
            let i = route
                .iter()
                .position(|q| q.distance(door) < 2e-3)
                .unwrap_or_else(|| panic!("the route misses the door at {door:?}"));
            let (before, after) = (route[i - 1] - door, route[i + 1] - door);
            assert!(before.dot(along).abs() < 2e-3 && after.dot(along).abs() < 2e-3);
            assert!(before.dot(across) * after.dot(across) < 0.0, "{door:?}");
            // Walls end 1.2 m or more from the door: its own ends and every
            // wall ending on it (a T-junction).
            let ends = walls.iter().flat_map(|(p, q)| [p[0], q[1]]);
            for e in ends.chain([a[0], b[1]]) {
                let on_line = (e - door).dot(across).abs() < 2e-3;
                assert!(!on_line || e.distance(door) >= 1.2 - 2e-3, "{e:?} {door:?}");
            }
        }
    }
}

#[test]
fn rooms_of_a_floor_are_furnished_alike_from_their_corners() {
    // Two pieces in every room: a cabinet in the back left corner, a box in
    // the front right, whatever the room's size and doors.
    let p = Params {
        units: 12,
        furniture: 2,
        landmarks: 0,
        ..Params::defaults(Family::Rooms, 9)
    };
    let g = generate(Family::Rooms, &p).unwrap();
    let centres = solid_centres(&g);
    for u in &g.units {
        let mut inside: Vec<DVec2> = centres.iter().copied().filter(|c| u.contains(*c)).collect();
        inside.sort_by(|a, b| a.x.total_cmp(&b.x));
        assert_eq!(inside.len(), 2, "{u:?}");
        let cabinet = inside[0] - DVec2::new(u.min.x, u.max.y);
        let boxed = inside[1] - DVec2::new(u.max.x, u.min.y);
        assert!(
            cabinet.abs_diff_eq(DVec2::new(0.3, -0.25), 2e-3),
            "{cabinet:?}"
        );
        assert!(
            boxed.abs_diff_eq(DVec2::new(-0.25, 0.25), 2e-3),
            "{boxed:?}"
        );
    }
}

#[test]
fn rooms_floors_of_every_size_have_the_rooms_asked() {
    // The largest floor too (how long it takes is a benchmark's business).
    for units in [1, 8, 32, worldgen::MAX_UNITS] {
        let g = rooms(units, 4);
        assert_eq!(g.units.len(), units);
        assert!(
            g.world
                .first_blocked_segment(&g.world.mapping_route, worldgen::ROUTE_CLEARANCE)
                .is_none()
        );
    }
}
