//! Glass: solids that ray casts see only near normal incidence. Analytic
//! cases, every ray-cast path against the brute-force one on random worlds
//! with glass, the world-file key, and worlds without glass unchanged.

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use sim::geometry::GLASS_MAX_INCIDENCE;
use sim::lidar::{Lidar, LidarConfig, PoseHistory, PoseSample, ScanCaster};
use sim::{DVec2, Pose2, Shape, SolidKind, StaticGeometry, World, WorldError};
use std::f64::consts::{FRAC_PI_4, PI};

use crate::common;
use common::{dir, random_shape, range};

/// Every ray-cast path of `g` for one ray (metres): the grid, the BVH, the
/// brute force and the scan caster's single-ray cast, in that order.
fn all_casts(g: &StaticGeometry, c: &ScanCaster, o: DVec2, d: DVec2, max: f64) -> [Option<f64>; 4] {
    [
        g.ray_cast(o, d, max),
        g.ray_cast_bvh(o, d, max),
        g.ray_cast_brute_force(o, d, max),
        c.cast_ray(o, d, max),
    ]
}

/// Asserts that every path of [`all_casts`] gives `want` (to 1e-9 m).
fn assert_all_casts(g: &StaticGeometry, o: DVec2, d: DVec2, want: Option<f64>) {
    let caster = ScanCaster::new(g);
    for (k, got) in all_casts(g, &caster, o, d, 30.0).into_iter().enumerate() {
        match (got, want) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "path {k}: {a} vs {b}"),
            (None, None) => {}
            _ => panic!("path {k}: o {o:?} d {d:?}: {got:?}, want {want:?}"),
        }
    }
}

/// A glass pane along x = 2 (faces at x = 1.95 and 2.05) with an opaque
/// wall behind it along x = 4 (face at x = 3.95), both from y = -20 to 20.
fn pane_before_wall() -> StaticGeometry {
    let pane = Shape::rect(DVec2::new(1.95, -20.0), DVec2::new(2.05, 20.0));
    let wall = Shape::rect(DVec2::new(3.95, -20.0), DVec2::new(4.05, 20.0));
    StaticGeometry::with_kinds(vec![pane, wall], vec![SolidKind::Glass, SolidKind::Wall])
}

#[test]
fn a_glass_wall_returns_a_beam_at_normal_incidence_and_passes_one_at_45_degrees() {
    let g = pane_before_wall();
    let o = DVec2::ZERO;
    // Head-on: the pane.
    assert_all_casts(&g, o, DVec2::X, Some(1.95));
    // At 45 degrees: through the pane onto the wall behind it.
    assert_all_casts(&g, o, dir(FRAC_PI_4), Some(3.95 * 2f64.sqrt()));
    // Just inside and just outside the limit.
    let inside = GLASS_MAX_INCIDENCE - 1f64.to_radians();
    let outside = GLASS_MAX_INCIDENCE + 1f64.to_radians();
    for sign in [1.0, -1.0] {
        let a = sign * inside;
        assert_all_casts(&g, o, dir(a), Some(1.95 / libm::cos(a)));
        let a = sign * outside;
        assert_all_casts(&g, o, dir(a), Some(3.95 / libm::cos(a)));
    }
    // The same pane, opaque, stops every beam.
    let opaque = StaticGeometry::new(g.shapes().to_vec());
    assert_all_casts(&opaque, o, dir(FRAC_PI_4), Some(1.95 * 2f64.sqrt()));
}

#[test]
fn a_glass_disc_returns_only_beams_near_its_normal() {
    // Glass disc of radius 1 at (5, 0); opaque wall face at x = 10.
    let disc = Shape::Circle {
        center: DVec2::new(5.0, 0.0),
        radius: 1.0,
    };
    let wall = Shape::rect(DVec2::new(10.0, -20.0), DVec2::new(10.5, 20.0));
    let g = StaticGeometry::with_kinds(vec![disc, wall], vec![SolidKind::Glass, SolidKind::Wall]);
    // A beam along +x at height y meets the disc at an angle of incidence
    // asin(y / r): within the limit below y = sin(20 deg) = 0.342.
    let s = libm::sin(GLASS_MAX_INCIDENCE);
    for (y, seen) in [
        (0.0, true),
        (s - 0.01, true),
        (-(s - 0.01), true),
        (s + 0.01, false),
        (0.9, false),
    ] {
        let o = DVec2::new(0.0, y);
        let want = if seen {
            5.0 - libm::sqrt(1.0 - y * y)
        } else {
            10.0
        };
        assert_all_casts(&g, o, DVec2::X, Some(want));
    }
}

/// A random world of `n` shapes in [0, 20] x [0, 12] (rotated boxes, discs,
/// thick segments, convex polygons), about half of them glass.
fn random_world(rng: &mut Pcg64Mcg, n: usize) -> StaticGeometry {
    let mut shapes = Vec::new();
    let mut kinds = Vec::new();
    for _ in 0..n {
        // Boxes often axis-aligned, so that axis-aligned rays meet glass
        // head-on.
        shapes.push(random_shape(rng, |r| {
            if r.next_u64().is_multiple_of(2) {
                0.0
            } else {
                range(r, -PI, PI)
            }
        }));
        kinds.push(if rng.next_u64().is_multiple_of(2) {
            SolidKind::Glass
        } else {
            SolidKind::Wall
        });
    }
    StaticGeometry::with_kinds(shapes, kinds)
}

/// A random direction: axis-aligned one time in four, else uniform.
fn random_dir(rng: &mut Pcg64Mcg) -> DVec2 {
    if rng.next_u64().is_multiple_of(4) {
        [DVec2::X, DVec2::Y, -DVec2::X, -DVec2::Y][(rng.next_u64() % 4) as usize]
    } else {
        dir(range(rng, -PI, PI))
    }
}

#[test]
fn every_ray_cast_path_matches_brute_force_on_random_worlds_with_glass() {
    let mut rng = Pcg64Mcg::new(17);
    let (mut total, mut hits, mut passed) = (0, 0, 0);
    for world in 0..40 {
        let g = random_world(&mut rng, 1 + world * 3);
        let opaque = StaticGeometry::new(g.shapes().to_vec());
        let caster = ScanCaster::new(&g);
        for _ in 0..400 {
            let o = DVec2::new(range(&mut rng, -2.0, 22.0), range(&mut rng, -2.0, 14.0));
            if g.signed_distance(o) < 0.01 {
                continue; // inside a solid: the caster's contract differs there
            }
            let d = random_dir(&mut rng);
            let max = range(&mut rng, 0.5, 30.0);
            let [grid, bvh, brute, scan] = all_casts(&g, &caster, o, d, max);
            for (name, got) in [("grid", grid), ("bvh", bvh), ("caster", scan)] {
                match (got, brute) {
                    (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "{name} {a} vs brute {b}"),
                    (None, None) => {}
                    _ => panic!(
                        "world {world}: o {o:?} d {d:?} max {max}: {name} {got:?} vs brute {brute:?}"
                    ),
                }
            }
            total += 1;
            hits += brute.is_some() as usize;
            // Glass let the ray through where an opaque world stops it.
            passed += (opaque.ray_cast_brute_force(o, d, max) != brute) as usize;
        }
    }
    // Hits, misses and pass-throughs were all exercised.
    assert!(
        hits > total / 5 && hits < total * 19 / 20,
        "{hits} of {total}"
    );
    assert!(passed > total / 20, "{passed} of {total}");
}

/// A closed opaque room [0, 20] x [0, 12] (walls outside) around `inner`.
fn enclosed(inner: &StaticGeometry) -> StaticGeometry {
    let t = 0.2;
    let mut shapes = vec![
        Shape::rect(DVec2::new(-t, -t), DVec2::new(20.0 + t, 0.0)),
        Shape::rect(DVec2::new(-t, 12.0), DVec2::new(20.0 + t, 12.0 + t)),
        Shape::rect(DVec2::new(-t, 0.0), DVec2::new(0.0, 12.0)),
        Shape::rect(DVec2::new(20.0, 0.0), DVec2::new(20.0 + t, 12.0)),
    ];
    let mut kinds = vec![SolidKind::Wall; 4];
    shapes.extend(inner.shapes().iter().cloned());
    kinds.extend(inner.kinds());
    StaticGeometry::with_kinds(shapes, kinds)
}

/// Scans of a moving (translating and turning) LiDAR over `g` from random
/// free poses, checked beam by beam against the brute-force cast from the
/// exact laser pose at the beam's time. Returns the beams checked.
fn check_scans_against_brute_force(g: &StaticGeometry, rng: &mut Pcg64Mcg, scans: usize) -> usize {
    let cfg = LidarConfig::default().noiseless();
    let mut lidar = Lidar::new(cfg.clone(), g, 1);
    let mut checked = 0;
    for k in 0..scans {
        let Some(p) = g.sample_free_pose(rng, g.bounds(), 0.4, 10_000) else {
            continue;
        };
        let (v, w) = (range(rng, -1.5, 1.5), range(rng, -3.0, 3.0));
        let t0 = k as f64;
        let mut history = PoseHistory::new();
        for (t, s) in [(t0, 0.0), (t0 + 0.03, 0.03)] {
            history.push(PoseSample {
                t,
                x: p.x + v * s * libm::cos(p.yaw),
                y: p.y + v * s * libm::sin(p.yaw),
                yaw: p.yaw + w * s,
                epoch: 0,
            });
        }
        let stamp = (t0 * 1e9) as u64;
        let scan = lidar
            .scan(stamp, &history, &[])
            .expect("history covers the sweep");
        for (i, &r) in scan.ranges.iter().enumerate() {
            let laser: Pose2 = lidar.beam_laser_pose(&history, stamp, i).unwrap();
            let o = DVec2::new(laser.x, laser.y);
            if g.signed_distance(o) < 0.01 {
                continue;
            }
            let d = dir(laser.yaw + cfg.angle_min + i as f64 * cfg.angle_increment);
            match g.ray_cast_brute_force(o, d, cfg.range_max) {
                Some(b) if b >= cfg.range_min => {
                    assert!(
                        (r as f64 - b).abs() < 1e-4 * (1.0 + b),
                        "beam {i}: scan {r} vs {b}"
                    )
                }
                Some(_) => assert_eq!(r, f32::NEG_INFINITY, "beam {i}"),
                None => assert_eq!(r, f32::INFINITY, "beam {i}: scan {r}, brute force no hit"),
            }
            checked += 1;
        }
    }
    checked
}

#[test]
fn lidar_scans_through_glass_match_per_beam_brute_force_casts() {
    let mut rng = Pcg64Mcg::new(5);
    let mut checked = 0;
    for n in [5, 20, 40] {
        let g = enclosed(&random_world(&mut rng, n));
        assert!(g.kinds().contains(&SolidKind::Glass));
        checked += check_scans_against_brute_force(&g, &mut rng, 6);
    }
    assert!(checked > 10_000, "{checked}");
}

#[test]
fn a_world_without_glass_scans_as_the_brute_force_cast_says() {
    let mut rng = Pcg64Mcg::new(6);
    let mut checked = 0;
    for n in [5, 30] {
        let inner = random_world(&mut rng, n);
        let g = enclosed(&StaticGeometry::new(inner.shapes().to_vec()));
        assert!(!g.kinds().contains(&SolidKind::Glass));
        checked += check_scans_against_brute_force(&g, &mut rng, 6);
    }
    assert!(checked > 8_000, "{checked}");
}

#[test]
fn glass_changes_ray_casts_only() {
    let mut rng = Pcg64Mcg::new(8);
    let glass = random_world(&mut rng, 30);
    let opaque = StaticGeometry::new(glass.shapes().to_vec());
    for _ in 0..2000 {
        let p = DVec2::new(range(&mut rng, -1.0, 21.0), range(&mut rng, -1.0, 13.0));
        let q = p + dir(range(&mut rng, -PI, PI)) * range(&mut rng, 0.0, 3.0);
        assert_eq!(glass.signed_distance(p), opaque.signed_distance(p));
        assert_eq!(glass.is_free(p, 0.3), opaque.is_free(p, 0.3));
        assert_eq!(glass.segment_distance(p, q), opaque.segment_distance(p, q));
    }
    let b = glass.bounds();
    assert_eq!(glass.rasterize(0.1, b), opaque.rasterize(0.1, b));
}

// ---------------------------------------------------------------------------
// World files.

const ROOM: &str = "start = [1.0, 1.0, 0.0]\n\n[[wall]]\npoints = [[0, 0], [6, 0], [6, 4], [0, 4]]\nclosed = true\n";

#[test]
fn the_glass_key_marks_walls_boxes_circles_and_polygons() {
    let text = format!(
        "{ROOM}\n[[wall]]\npoints = [[3, 0], [3, 1.5]]\nglass = true\n\
         \n[[box]]\ncenter = [4.5, 3]\nsize = [0.4, 0.4]\nglass = true\n\
         \n[[box]]\ncenter = [1.5, 3]\nsize = [0.4, 0.4]\n\
         \n[[circle]]\ncenter = [5, 1]\nradius = 0.2\nglass = true\n\
         \n[[polygon]]\npoints = [[2, 2.5], [2.5, 2.5], [2.2, 3]]\nglass = false\n"
    );
    let w = World::from_toml_str(&text, "glass.toml").unwrap();
    use SolidKind::{Furniture, Glass, Wall};
    let want = [
        Wall, Wall, Wall, Wall, Glass, Glass, Furniture, Glass, Furniture,
    ];
    assert_eq!(w.geometry.kinds(), want);
    // The LiDAR sees the glass wall (face x = 2.95) head-on, and looks
    // through it at 0.4 rad (23 degrees) to the outer wall's inner face at
    // x = 5.95.
    let g = &w.geometry;
    let o = DVec2::new(1.0, 0.3);
    assert_all_casts(g, o, DVec2::X, Some(1.95));
    assert_all_casts(g, o, dir(0.4), Some(4.95 / libm::cos(0.4)));
}

#[test]
fn a_glass_value_that_is_not_a_boolean_names_file_line_and_type() {
    let text = format!("{ROOM}\n[[wall]]\npoints = [[3, 0], [3, 1.5]]\nglass = \"yes\"\n");
    let e = World::from_toml_str(&text, "test.toml").expect_err("a string is not a boolean");
    let msg = e.to_string();
    assert!(matches!(e, WorldError::Syntax { line: 9, .. }), "{msg}");
    assert!(msg.starts_with("test.toml:9:"), "{msg}");
    assert!(msg.contains("boolean"), "{msg}");
}
