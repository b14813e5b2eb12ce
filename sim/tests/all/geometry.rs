//! Exact geometry queries against brute force and analytic values.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use sim::{DVec2, OccupancyGrid, PosePosition, Shape, StaticGeometry, World};
use std::f64::consts::PI;

use crate::common;
use common::{dir, random_shape, range};

/// A random world of `n` shapes in [0, 20] x [0, 12]: rotated boxes, discs,
/// thick wall segments and convex polygons.
fn random_world(rng: &mut Pcg64Mcg, n: usize) -> StaticGeometry {
    let shapes = (0..n)
        .map(|_| random_shape(rng, |r| range(r, -PI, PI)))
        .collect();
    StaticGeometry::new(shapes)
}

#[test]
fn geometry_is_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<StaticGeometry>();
    check::<World>();
}

#[test]
fn bvh_ray_casts_match_brute_force_on_random_worlds() {
    let mut rng = Pcg64Mcg::new(42);
    let mut hits = 0;
    let mut total = 0;
    for world in 0..60 {
        let g = random_world(&mut rng, 1 + world * 3);
        for _ in 0..400 {
            let o = DVec2::new(range(&mut rng, -2.0, 22.0), range(&mut rng, -2.0, 14.0));
            // Mix of random and axis-aligned directions (walls are often axis-aligned).
            let a = if rng.next_u64().is_multiple_of(4) {
                (rng.next_u64() % 4) as f64 * PI / 2.0
            } else {
                range(&mut rng, -PI, PI)
            };
            let d = if a == 0.0 {
                DVec2::X
            } else if a == PI / 2.0 {
                DVec2::Y
            } else if a == PI {
                -DVec2::X
            } else if a == 1.5 * PI {
                -DVec2::Y
            } else {
                dir(a)
            };
            let max = range(&mut rng, 0.5, 30.0);
            let fast = g.ray_cast(o, d, max);
            let slow = g.ray_cast_brute_force(o, d, max);
            // The BVH path and the grid path agree too.
            let bvh = g.ray_cast_bvh(o, d, max);
            match (bvh, slow) {
                (Some(b), Some(s)) => assert!((b - s).abs() < 1e-9, "bvh {b} vs brute {s}"),
                (None, None) => {}
                _ => panic!(
                    "world {world}: o {o:?} d {d:?} max {max}: bvh {bvh:?} vs brute {slow:?}"
                ),
            }
            total += 1;
            match (fast, slow) {
                (Some(f), Some(s)) => {
                    hits += 1;
                    assert!(
                        (f - s).abs() < 1e-9,
                        "world {world}: o {o:?} d {d:?}: grid {f} vs brute {s}"
                    );
                    assert!(f <= max);
                }
                (None, None) => {}
                _ => panic!(
                    "world {world}: o {o:?} d {d:?} max {max}: grid {fast:?} vs brute {slow:?}"
                ),
            }
        }
    }
    // Both outcomes were exercised.
    assert!(
        hits > total / 5 && hits < total * 19 / 20,
        "{hits} of {total}"
    );
}

#[test]
fn ray_hit_points_lie_on_a_surface() {
    let mut rng = Pcg64Mcg::new(3);
    let g = random_world(&mut rng, 40);
    for _ in 0..2000 {
        let o = DVec2::new(range(&mut rng, 0.0, 20.0), range(&mut rng, 0.0, 12.0));
        if g.signed_distance(o) <= 0.0 {
            continue;
        }
        let d = dir(range(&mut rng, -PI, PI));
        if let Some(t) = g.ray_cast(o, d, 50.0) {
            let sd = g.signed_distance(o + d * t);
            assert!(sd.abs() < 1e-9, "hit point sd {sd}");
            // Nothing is hit earlier: the open segment is free.
            assert!(g.signed_distance(o + d * (t * 0.999)) > 0.0);
        }
    }
}

#[test]
fn exact_sdf_matches_brute_force_with_correct_sign() {
    let mut rng = Pcg64Mcg::new(7);
    let (mut inside, mut outside) = (0, 0);
    for world in 0..40 {
        let g = random_world(&mut rng, 1 + world * 4);
        for _ in 0..500 {
            let p = DVec2::new(range(&mut rng, -3.0, 23.0), range(&mut rng, -3.0, 15.0));
            let fast = g.signed_distance(p);
            let slow = g.signed_distance_brute_force(p);
            assert!(
                (fast - slow).abs() < 1e-9,
                "world {world} p {p:?}: {fast} vs {slow}"
            );
            // Sign agrees with a direct containment test over shapes.
            let contained = g.shapes().iter().any(|s| s.signed_distance(p) < 0.0);
            assert_eq!(fast < 0.0, contained, "p {p:?}");
            if fast < 0.0 {
                inside += 1;
            } else {
                outside += 1;
            }
            assert_eq!(g.is_free(p, 0.1), fast > 0.1);
        }
    }
    assert!(inside > 100 && outside > 100, "{inside} / {outside}");
}

#[test]
fn sdf_is_exact_distance_outside_a_box() {
    let g = StaticGeometry::new(vec![Shape::rect(
        DVec2::new(1.0, 1.0),
        DVec2::new(3.0, 2.0),
    )]);
    let cases = [
        (DVec2::new(0.0, 1.5), 1.0),
        (DVec2::new(2.0, 5.0), 3.0),
        (DVec2::new(6.0, 6.0), (9.0f64 + 16.0).sqrt()),
        (DVec2::new(2.0, 1.5), -0.5),
        (DVec2::new(1.2, 1.5), -0.2),
    ];
    for (p, want) in cases {
        let got = g.signed_distance(p);
        assert!((got - want).abs() < 1e-12, "{p:?}: {got} vs {want}");
    }
}

#[test]
fn segment_clear_agrees_with_dense_sampling() {
    let mut rng = Pcg64Mcg::new(11);
    let g = random_world(&mut rng, 30);
    for _ in 0..300 {
        let a = DVec2::new(range(&mut rng, 0.0, 20.0), range(&mut rng, 0.0, 12.0));
        let b = a + dir(range(&mut rng, -PI, PI)) * range(&mut rng, 0.1, 4.0);
        let exact = g.segment_distance(a, b);
        let n = 4000;
        let sampled = (0..=n)
            .map(|k| {
                g.signed_distance(a + (b - a) * (k as f64 / n as f64))
                    .max(0.0)
            })
            .fold(f64::INFINITY, f64::min);
        // Sampling overestimates by at most half a step.
        let step = (b - a).length() / n as f64;
        assert!(exact <= sampled + 1e-9, "{exact} > {sampled}");
        assert!(sampled - exact <= step / 2.0 + 1e-9, "{exact} vs {sampled}");
        let c = 0.3;
        if (exact - c).abs() > 1e-6 {
            assert_eq!(g.segment_clear(a, b, c), exact > c);
        }
    }
}

#[test]
fn box_room_rays_match_analytic_distances() {
    let w = World::load("box_room").unwrap();
    // Wall centre lines at x = 0, 6 and y = 0, 4, thickness 0.1 m.
    let c = DVec2::new(3.0, 2.0);
    let cases = [
        (DVec2::X, 2.95),
        (DVec2::Y, 1.95),
        (-DVec2::X, 2.95),
        (-DVec2::Y, 1.95),
    ];
    for (d, want) in cases {
        let got = w.geometry.ray_cast(c, d, 30.0).unwrap();
        assert!((got - want).abs() < 1e-12, "{d:?}: {got} vs {want}");
    }
    // Oblique ray to the south-west inner corner region: hits y = 0.05.
    let a = -PI / 2.0 - 0.3;
    let got = w.geometry.ray_cast(c, dir(a), 30.0).unwrap();
    let want = 1.95 / libm::cos(0.3);
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    // Beyond the range: no return.
    assert_eq!(w.geometry.ray_cast(c, DVec2::X, 2.9), None);
    // A ray starting inside a solid ignores that solid's exit surface and
    // reports the next solid it enters: from inside the box down to y = 0.05.
    let got = w
        .geometry
        .ray_cast(DVec2::new(5.4, 3.4), -DVec2::Y, 30.0)
        .unwrap();
    assert!((got - 3.35).abs() < 1e-12, "{got}");
    // The asymmetric box (x 5.1..5.7, y 3.2..3.6) is seen from below.
    let got = w
        .geometry
        .ray_cast(DVec2::new(5.4, 1.0), DVec2::Y, 30.0)
        .unwrap();
    assert!((got - 2.2).abs() < 1e-12, "{got}");
}

#[test]
fn wall_corners_are_closed() {
    // An L of two thick segments: the outer corner square is solid.
    let a = Shape::thick_segment(DVec2::new(0.0, 0.0), DVec2::new(4.0, 0.0), 0.2).unwrap();
    let b = Shape::thick_segment(DVec2::new(0.0, 0.0), DVec2::new(0.0, 3.0), 0.2).unwrap();
    let g = StaticGeometry::new(vec![a, b]);
    assert!(g.signed_distance(DVec2::new(-0.09, -0.09)) < 0.0);
    assert!((g.signed_distance(DVec2::new(-0.2, -0.1)) - 0.1).abs() < 1e-12);
    // A ray along the outside of the corner hits the extended end.
    let t = g.ray_cast(DVec2::new(-1.0, -0.05), DVec2::X, 10.0).unwrap();
    assert!((t - 0.9).abs() < 1e-12, "{t}");
}

/// Reference rasterization rule check.
fn check_grid_rule(g: &StaticGeometry, grid: &OccupancyGrid) {
    let half_diag = grid.resolution * std::f64::consts::SQRT_2 / 2.0;
    for j in 0..grid.height {
        for i in 0..grid.width {
            let c = grid.cell_center(i, j);
            let sd = g.signed_distance(c);
            let v = grid.get(i, j).unwrap();
            if sd < -1e-6 {
                assert_eq!(v, 100, "centre inside a solid: ({i}, {j}) sd {sd}");
            }
            if sd > half_diag + 1e-6 {
                assert_eq!(v, 0, "cell far from solids: ({i}, {j}) sd {sd}");
            }
            assert!(v == 0 || v == 100);
        }
    }
}

#[test]
fn rasterization_marks_box_cells_and_leaves_far_cells_free() {
    let g = StaticGeometry::new(vec![Shape::rect(
        DVec2::new(1.0, 1.0),
        DVec2::new(2.0, 1.5),
    )]);
    let grid = g.rasterize(0.1, (DVec2::ZERO, DVec2::new(3.0, 3.0)));
    assert_eq!((grid.width, grid.height), (30, 30));
    // Exactly the 10 x 5 cells covering the box (edges on cell borders).
    let occupied: usize = grid.data.iter().filter(|&&v| v == 100).count();
    assert_eq!(occupied, 50);
    assert_eq!(grid.get(15, 12), Some(100));
    assert_eq!(grid.get(10, 10), Some(100));
    assert_eq!(grid.get(9, 10), Some(0), "touching the border only");
    assert_eq!(grid.get(25, 25), Some(0));
    assert_eq!(grid.cell_of(DVec2::new(1.55, 1.25)), Some((15, 12)));

    // A thin rotated wall narrower than a cell still marks the cells it crosses.
    let thin = StaticGeometry::new(vec![
        Shape::thick_segment(DVec2::new(0.2, 0.3), DVec2::new(2.7, 2.1), 0.02).unwrap(),
        Shape::Circle {
            center: DVec2::new(2.5, 0.5),
            radius: 0.03,
        },
    ]);
    let grid = thin.rasterize(0.1, (DVec2::ZERO, DVec2::new(3.0, 3.0)));
    check_grid_rule(&thin, &grid);
    let (i, j) = grid.cell_of(DVec2::new(1.45, 1.2)).unwrap();
    assert_eq!(grid.get(i, j), Some(100));
    let (i, j) = grid.cell_of(DVec2::new(2.5, 0.5)).unwrap();
    assert_eq!(grid.get(i, j), Some(100), "small disc inside one cell");
}

#[test]
fn rasterization_of_random_worlds_follows_the_rule() {
    let mut rng = Pcg64Mcg::new(5);
    for n in [5, 20, 60] {
        let g = random_world(&mut rng, n);
        let grid = g.rasterize(0.13, (DVec2::new(-1.0, -1.0), DVec2::new(21.0, 13.0)));
        check_grid_rule(&g, &grid);
    }
    // Whole shipped world at the map resolution.
    let w = World::load("inhouse").unwrap();
    let grid = w.geometry.rasterize(0.05, w.geometry.bounds());
    check_grid_rule(&w.geometry, &grid);
}

#[test]
fn shapes_are_validated() {
    let bad = [
        Shape::Polygon(vec![DVec2::ZERO, DVec2::X]),
        Shape::Polygon(vec![DVec2::ZERO, DVec2::Y, DVec2::X]),
        Shape::Polygon(vec![DVec2::ZERO, DVec2::X, DVec2::new(2.0, 0.0)]),
        Shape::Polygon(vec![
            DVec2::ZERO,
            DVec2::new(2.0, 0.0),
            DVec2::new(1.0, 0.2),
            DVec2::new(2.0, 1.0),
            DVec2::new(0.0, 1.0),
        ]),
        Shape::Circle {
            center: DVec2::ZERO,
            radius: 0.0,
        },
    ];
    for s in bad {
        assert!(s.validate().is_err(), "{s:?}");
    }
    assert!(Shape::thick_segment(DVec2::ZERO, DVec2::ZERO, 0.1).is_none());
    assert!(Shape::thick_segment(DVec2::ZERO, DVec2::X, -0.1).is_none());
}

#[test]
fn free_pose_sampling_is_deterministic_and_free() {
    let w = World::load("inhouse").unwrap();
    let b = w.geometry.bounds();
    let mut r1 = Pcg64Mcg::new(99);
    let mut r2 = Pcg64Mcg::new(99);
    for _ in 0..200 {
        let p = w.geometry.sample_free_pose(&mut r1, b, 0.35, 1000).unwrap();
        let q = w.geometry.sample_free_pose(&mut r2, b, 0.35, 1000).unwrap();
        assert_eq!(p, q);
        assert!(w.geometry.signed_distance(p.position()) > 0.35);
        assert!((-PI..PI).contains(&p.yaw));
    }
    let empty = StaticGeometry::new(vec![]);
    assert_eq!(empty.ray_cast(DVec2::ZERO, DVec2::X, 10.0), None);
    assert_eq!(empty.signed_distance(DVec2::ZERO), f64::INFINITY);
    assert!(empty.is_free(DVec2::ZERO, 1.0));
}

#[test]
fn rays_from_many_threads_agree() {
    let w = World::load("inhouse").unwrap();
    let g = &w.geometry;
    let serial: Vec<Option<f64>> = (0..1081)
        .map(|k| {
            g.ray_cast(
                w.start.position(),
                dir(k as f64 * 0.25f64.to_radians()),
                30.0,
            )
        })
        .collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..4)
            .map(|_| {
                s.spawn(|| {
                    (0..1081)
                        .map(|k| {
                            g.ray_cast(
                                w.start.position(),
                                dir(k as f64 * 0.25f64.to_radians()),
                                30.0,
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for h in handles {
            assert_eq!(h.join().unwrap(), serial);
        }
    });
}

#[test]
fn sparse_huge_world_is_exact_too() {
    // Two boxes 5 km apart force a coarse grid; results stay exact.
    let g = StaticGeometry::new(vec![
        Shape::rect(DVec2::new(0.0, 0.0), DVec2::new(1.0, 1.0)),
        Shape::oriented_box(DVec2::new(5000.0, 3000.0), DVec2::new(2.0, 0.5), 0.7),
        Shape::Circle {
            center: DVec2::new(2500.0, 1500.0),
            radius: 3.0,
        },
    ]);
    let mut rng = Pcg64Mcg::new(8);
    let mut hits = 0;
    for _ in 0..3000 {
        let target = [
            DVec2::new(0.5, 0.5),
            DVec2::new(5000.0, 3000.0),
            DVec2::new(2500.0, 1500.0),
        ][(rng.next_u64() % 3) as usize];
        let o = target + dir(range(&mut rng, -PI, PI)) * range(&mut rng, 1.0, 40.0);
        let d = dir(range(&mut rng, -PI, PI));
        let (a, b) = (g.ray_cast(o, d, 50.0), g.ray_cast_brute_force(o, d, 50.0));
        match (a, b) {
            (Some(x), Some(y)) => {
                hits += 1;
                assert!((x - y).abs() < 1e-9, "{x} vs {y}");
            }
            (None, None) => {}
            _ => panic!("o {o:?} d {d:?}: {a:?} vs {b:?}"),
        }
        assert_eq!(g.ray_cast_bvh(o, d, 50.0).is_some(), b.is_some());
    }
    assert!(hits > 100, "{hits}");
}
