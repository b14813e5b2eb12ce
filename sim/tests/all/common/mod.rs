//! Random numbers and random shapes shared by the geometry tests. Each test
//! file is its own crate and uses only some of them, hence `allow(dead_code)`.
#![allow(dead_code)]

use rand::Rng;
use rand_pcg::Pcg64Mcg;
use sim::{DVec2, Shape};
use std::f64::consts::{PI, TAU};

/// Uniform in [0, 1) from 53 random bits.
pub fn unit(rng: &mut Pcg64Mcg) -> f64 {
    (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64
}

/// Uniform in [a, b).
pub fn range(rng: &mut Pcg64Mcg, a: f64, b: f64) -> f64 {
    a + (b - a) * unit(rng)
}

/// The unit vector at angle `a` (radians).
pub fn dir(a: f64) -> DVec2 {
    DVec2::new(libm::cos(a), libm::sin(a))
}

/// A random valid shape in [0, 20] x [0, 12] (metres): a box (rotated by
/// `rotation(rng)` radians), a disc, a thick segment or a convex polygon.
pub fn random_shape(rng: &mut Pcg64Mcg, rotation: impl FnOnce(&mut Pcg64Mcg) -> f64) -> Shape {
    let c = DVec2::new(range(rng, 0.0, 20.0), range(rng, 0.0, 12.0));
    let s = match rng.next_u64() % 4 {
        0 => {
            let size = DVec2::new(range(rng, 0.05, 2.0), range(rng, 0.05, 2.0));
            Shape::oriented_box(c, size, rotation(rng))
        }
        1 => Shape::Circle {
            center: c,
            radius: range(rng, 0.05, 1.0),
        },
        2 => {
            let b = c + dir(range(rng, -PI, PI)) * range(rng, 0.2, 6.0);
            Shape::thick_segment(c, b, range(rng, 0.02, 0.3)).unwrap()
        }
        _ => {
            let k = 3 + (rng.next_u64() % 6) as usize;
            let mut angles: Vec<f64> = (0..k).map(|_| range(rng, 0.0, TAU)).collect();
            angles.sort_by(f64::total_cmp);
            angles.dedup_by(|a, b| (*a - *b).abs() < 0.05);
            if angles.len() < 3 {
                angles = vec![0.0, 2.0, 4.0];
            }
            let r = range(rng, 0.1, 1.5);
            Shape::Polygon(angles.iter().map(|&a| c + dir(a) * r).collect())
        }
    };
    s.validate().unwrap();
    s
}
