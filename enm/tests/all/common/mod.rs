//! Shared test helpers: an analytic box room (rectangle room with a box
//! inside), its exact ray caster and SDF, and random networks.
#![allow(dead_code)]

use enm::PosedScan;
use enm::net::{GridGeom, NetShape, Network};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Room interior [0, W] x [0, H] (metres), box [BX0, BX1] x [BY0, BY1].
pub const ROOM: [f64; 4] = [0.0, 0.0, 8.0, 6.0];
pub const BOX: [f64; 4] = [3.0, 2.0, 4.0, 3.5];

/// Exact distance along the ray from (ox, oy) in direction a to the first
/// surface (room walls from inside, box from outside).
pub fn cast(ox: f64, oy: f64, a: f64) -> f64 {
    let (dx, dy) = (a.cos(), a.sin());
    let mut best = f64::INFINITY;
    // Room walls (the origin is inside).
    if dx > 0.0 {
        best = best.min((ROOM[2] - ox) / dx);
    }
    if dx < 0.0 {
        best = best.min((ROOM[0] - ox) / dx);
    }
    if dy > 0.0 {
        best = best.min((ROOM[3] - oy) / dy);
    }
    if dy < 0.0 {
        best = best.min((ROOM[1] - oy) / dy);
    }
    // Box (slab test, origin outside).
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for (o, d, lo, hi) in [(ox, dx, BOX[0], BOX[2]), (oy, dy, BOX[1], BOX[3])] {
        if d.abs() < 1e-12 {
            if o < lo || o > hi {
                return best;
            }
        } else {
            let (a, b) = ((lo - o) / d, (hi - o) / d);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    if t0 <= t1 && t0 > 0.0 {
        best = best.min(t0);
    }
    best
}

/// Exact signed distance (positive in free space).
pub fn sdf(x: f64, y: f64) -> f64 {
    let room = (x - ROOM[0])
        .min(ROOM[2] - x)
        .min(y - ROOM[1])
        .min(ROOM[3] - y);
    // Box SDF (positive outside).
    let cx = (BOX[0] + BOX[2]) / 2.0;
    let cy = (BOX[1] + BOX[3]) / 2.0;
    let qx = (x - cx).abs() - (BOX[2] - BOX[0]) / 2.0;
    let qy = (y - cy).abs() - (BOX[3] - BOX[1]) / 2.0;
    let out = (qx.max(0.0).powi(2) + qy.max(0.0).powi(2)).sqrt();
    let boxd = out + qx.max(qy).min(0.0);
    room.min(boxd)
}

/// Scans from `n` poses spread over the free space of the box room, 1081
/// beams over 270 degrees, max range 30 m.
pub fn box_room_scans(n: usize, seed: u64) -> Vec<PosedScan> {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut u = move || (rng.next_u32() >> 8) as f64 / 16_777_216.0;
    let mut scans = Vec::new();
    while scans.len() < n {
        let x = 0.5 + u() * 7.0;
        let y = 0.5 + u() * 5.0;
        if sdf(x, y) < 0.4 {
            continue;
        }
        let yaw = u() * std::f64::consts::TAU;
        let angle_min = -135f32.to_radians();
        let inc = 0.25f32.to_radians();
        let ranges = (0..1081)
            .map(|i| {
                let a = yaw + angle_min as f64 + i as f64 * inc as f64;
                let r = cast(x, y, a);
                if r < 30.0 { r as f32 } else { f32::INFINITY }
            })
            .collect();
        scans.push(PosedScan {
            laser_pose: [x, y, yaw],
            sweep_end_pose: None,
            angle_min,
            angle_increment: inc,
            range_min: 0.023,
            range_max: 30.0,
            ranges,
        });
    }
    scans
}

/// Paper-size network over a small grid with random features (some corners
/// left at zero) and random MLP weights.
pub fn random_network(seed: u64, nx: usize, ny: usize, zero_fraction: f64) -> Network<f32> {
    let shape = NetShape {
        feature_dim: 4,
        sdf_width: 4,
        sdf_layers: 3,
        psdf_width: 22,
        psdf_layers: 3,
        pe_bands: 4,
    };
    let geom = GridGeom::new([-1.0, -0.5], 0.1, nx, ny);
    let mut net = Network::<f32>::zeros(shape, geom, 1e-5);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut u = move || (rng.next_u32() >> 8) as f32 / 16_777_216.0;
    for c in net.features.chunks_mut(4) {
        if (u() as f64) < zero_fraction {
            continue;
        }
        for v in c {
            *v = 2.0 * u() - 1.0;
        }
    }
    for l in net.layers_mut() {
        let b = 1.0 / (l.n_in as f32).sqrt();
        for w in l.w.iter_mut() {
            *w = (2.0 * u() - 1.0) * b * 1.5;
        }
        for w in l.b.iter_mut() {
            *w = (2.0 * u() - 1.0) * b;
        }
    }
    net
}

/// Runs `f` with the kernels capped at each level below the one this CPU
/// uses (AVX2 and portable on an AVX-512 CPU), and returns each level with
/// its result, so that a test can compare every path with the default one.
pub fn at_lower_simd_levels<R>(f: impl Fn() -> R) -> Vec<(enm::lane::SimdLevel, R)> {
    use enm::lane::{SimdLevel, cap_simd_level, detected_simd_level};
    let levels = [SimdLevel::Portable, SimdLevel::Avx2Fma];
    let out = levels
        .into_iter()
        .filter(|&l| l < detected_simd_level())
        .map(|l| {
            cap_simd_level(Some(l));
            (l, f())
        })
        .collect();
    cap_simd_level(None);
    out
}
