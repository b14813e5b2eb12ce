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
            (0..=units).prop_map(move |landmarks| Params {
                seed,
                units,
                furniture,
                variation,
                landmarks,
                clutter,
            })
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn every_world_is_valid_and_its_route_reaches_every_unit(f in family(), p in params()) {
        let g = generate(f, &p).map_err(|e| TestCaseError::fail(e.to_string()))?;
        let w = &g.world;
        // The start keeps the simulator's clearance (checked by the parser
        // too) and the route its own.
        prop_assert!(w.geometry.is_free(w.start.position(), sim::world::START_CLEARANCE));
        prop_assert!(w.first_blocked_segment(&w.mapping_route, ROUTE_CLEARANCE).is_none());
        prop_assert_eq!(g.units.len(), match f {
            Family::Hotel => 2 * p.units,
            _ => p.units,
        });
        for (k, unit) in g.units.iter().enumerate() {
            prop_assert!(route_enters(&w.mapping_route, unit), "unit {} not on the route", k);
        }
        prop_assert!(g.landmarks <= p.landmarks);
        // The file's [meta] records what was generated and measured.
        let meta = &w.meta;
        prop_assert_eq!(meta["family"].as_str(), Some(f.name()));
        prop_assert_eq!(meta["units"].as_integer(), Some(p.units as i64));
        prop_assert_eq!(meta["landmarks"].as_integer(), Some(g.landmarks as i64));
        prop_assert_eq!(meta["ambiguity_places"].as_integer(), Some(g.ambiguity.places as i64));
        // The same seed, the same bytes.
        let again = generate(f, &p).unwrap();
        prop_assert_eq!(&g.text, &again.text);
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
