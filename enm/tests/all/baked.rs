//! The baked ENM against the network it tabulates: node values, unknown
//! space, the interpolation against a plain f64 reference, truncation, the
//! size limit, and the same bits on every instruction set and thread count.

use enm::{BakeConfig, BakedEnm, Enm, EnmError, ModelConfig, UNKNOWN_DISTANCE};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::common;

/// A random paper-size network on a 4 x 3 m grid with 40 % of the corners
/// left at zero (so unknown cells border known ones), its SDF and PSDF heads
/// shifted so that both cross zero at about half of the known points (as a
/// trained map's do near its surfaces).
fn model() -> Enm {
    let mut net = common::random_network(11, 41, 31, 0.4);
    let probe = |net: &enm::net::Network<f32>| {
        let e = Enm::from_network(
            ModelConfig::default(),
            net.clone(),
            String::new(),
            String::new(),
        );
        let q = queries(20_000, 99);
        let n = q.0.len();
        let (mut s, mut p) = (vec![0.0; n], vec![0.0; n]);
        e.query_batch(&q.0, &q.1, &q.2, &mut s, &mut p);
        let median = |v: Vec<f32>| {
            let mut v: Vec<f32> = v.into_iter().filter(|x| *x != UNKNOWN_DISTANCE).collect();
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        };
        (median(s), median(p))
    };
    let (ms, mp) = probe(&net);
    net.sdf_head.b[0] -= ms;
    net.psdf_head.b[0] -= mp;
    Enm::from_network(ModelConfig::default(), net, String::new(), String::new())
}

fn baked(enm: &Enm, subdivision: usize, directions: usize) -> BakedEnm {
    let cfg = BakeConfig {
        subdivision,
        directions,
        ..BakeConfig::default()
    };
    BakedEnm::bake(enm, cfg).unwrap()
}

/// Random queries over the grid and a margin around it, with angles over
/// several turns.
fn queries(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let xs = (0..n).map(|_| rng.random_range(-1.2f32..3.2)).collect();
    let ys = (0..n).map(|_| rng.random_range(-0.7f32..2.7)).collect();
    let a = (0..n).map(|_| rng.random_range(-10.0f32..10.0)).collect();
    (xs, ys, a)
}

fn query(b: &BakedEnm, q: &(Vec<f32>, Vec<f32>, Vec<f32>)) -> (Vec<f32>, Vec<f32>) {
    let n = q.0.len();
    let (mut s, mut p) = (vec![0.0; n], vec![0.0; n]);
    b.query_batch(&q.0, &q.1, &q.2, &mut s, &mut p);
    (s, p)
}

#[test]
fn unknown_space_is_the_networks() {
    let enm = model();
    let b = baked(&enm, 2, 32);
    let mut q = queries(50_000, 1);
    q.2[7] = f32::NAN;
    q.2[8] = f32::INFINITY;
    let (s, p) = query(&b, &q);
    let n = q.0.len();
    let (mut s0, mut p0) = (vec![0.0; n], vec![0.0; n]);
    enm.query_batch(&q.0, &q.1, &q.2, &mut s0, &mut p0);
    let mut unknown = 0;
    for i in 0..n {
        let net_unknown = s0[i] == UNKNOWN_DISTANCE && p0[i] == UNKNOWN_DISTANCE;
        let baked_unknown = s[i] == UNKNOWN_DISTANCE && p[i] == UNKNOWN_DISTANCE;
        assert_eq!(net_unknown, baked_unknown, "query {i}");
        unknown += net_unknown as usize;
    }
    assert!(unknown > n / 10 && unknown < n * 9 / 10, "{unknown} of {n}");
    assert_eq!(
        (s[7], p[7], s[8], p[8]),
        (
            UNKNOWN_DISTANCE,
            UNKNOWN_DISTANCE,
            UNKNOWN_DISTANCE,
            UNKNOWN_DISTANCE
        )
    );
}

#[test]
fn nodes_hold_the_networks_values() {
    let enm = model();
    let (sub, nd) = (2, 16);
    let b = baked(&enm, sub, nd);
    // Lattice nodes strictly inside feature cells (no border shift), at the
    // tabulated directions.
    let h = 0.1 / sub as f64;
    let mut checked = 0;
    for i in (1..80).step_by(2) {
        for j in (1..60).step_by(2) {
            let (x, y) = ((-1.0 + i as f64 * h) as f32, (-0.5 + j as f64 * h) as f32);
            for k in 0..nd {
                let a =
                    (-std::f64::consts::PI + k as f64 * std::f64::consts::TAU / nd as f64) as f32;
                let (mut s, mut p) = ([0.0], [0.0]);
                b.query_batch(&[x], &[y], &[a], &mut s, &mut p);
                let (mut s0, mut p0) = ([0.0], [0.0]);
                enm.query_batch(&[x], &[y], &[a], &mut s0, &mut p0);
                if s0[0] == UNKNOWN_DISTANCE {
                    continue;
                }
                assert!(
                    (s[0] - s0[0]).abs() < 1e-4,
                    "sdf at ({x}, {y}): {} vs {}",
                    s[0],
                    s0[0]
                );
                assert!(
                    (p[0] - p0[0]).abs() < 1e-3 * (1.0 + p0[0].abs()),
                    "psdf at ({x}, {y}, {a}): {} vs {}",
                    p[0],
                    p0[0]
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 5_000, "{checked}");
}

/// The plain reference: the lattice cell and the angle interval in f64,
/// bilinear over the stored node values and linear in angle.
fn reference(b: &BakedEnm, x: f32, y: f32, a: f32) -> (f64, f64) {
    let [ox, oy] = b.origin();
    let h = b.spacing() as f64;
    let (nx, ny) = b.nodes();
    let u = ((x - ox) as f64 / h).clamp(0.0, (nx - 1) as f64 - 1e-9);
    let v = ((y - oy) as f64 / h).clamp(0.0, (ny - 1) as f64 - 1e-9);
    let (i, j) = (u.floor() as usize, v.floor() as usize);
    let (tx, ty) = (u - i as f64, v - j as f64);
    let nd = b.config().directions;
    let t = (a as f64 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        / std::f64::consts::TAU
        * nd as f64;
    let k = (t.floor() as usize).min(nd - 1);
    let ta = t - k as f64;
    let at = |i: usize, j: usize| -> (f64, f64) {
        let p = b.node_psdf(i, j);
        let s = b.node_sdf(i, j) as f64;
        (s, (1.0 - ta) * p[k] as f64 + ta * p[(k + 1) % nd] as f64)
    };
    let c = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
    let w = [
        (1.0 - tx) * (1.0 - ty),
        tx * (1.0 - ty),
        (1.0 - tx) * ty,
        tx * ty,
    ];
    let s = (0..4).map(|n| w[n] * c[n].0).sum();
    let p = (0..4).map(|n| w[n] * c[n].1).sum();
    (s, p)
}

#[test]
fn interpolation_matches_a_plain_reference() {
    let enm = model();
    for (sub, nd) in [(1, 8), (2, 16), (4, 32)] {
        let b = baked(&enm, sub, nd);
        let q = queries(20_000, 3);
        let (s, p) = query(&b, &q);
        let mut checked = 0;
        for i in 0..q.0.len() {
            if s[i] == UNKNOWN_DISTANCE {
                continue;
            }
            let (rs, rp) = reference(&b, q.0[i], q.1[i], q.2[i]);
            let tol = 1e-4 * (1.0 + rs.abs().max(rp.abs()));
            assert!((s[i] as f64 - rs).abs() < tol, "sdf {i}: {} vs {rs}", s[i]);
            assert!((p[i] as f64 - rp).abs() < tol, "psdf {i}: {} vs {rp}", p[i]);
            checked += 1;
        }
        assert!(checked > 5_000, "{checked}");
    }
}

#[test]
fn truncation_skips_the_psdf_where_the_sdf_reaches_tau() {
    let enm = model();
    let b = baked(&enm, 2, 16);
    let q = queries(20_000, 4);
    let (s, p) = query(&b, &q);
    let n = q.0.len();
    let tau = 0.3f32;
    let (mut st, mut pt) = (vec![0.0; n], vec![0.0; n]);
    b.query_batch_truncated(&q.0, &q.1, &q.2, tau, &mut st, &mut pt);
    let (mut cut, mut kept) = (0, 0);
    for i in 0..n {
        assert_eq!(st[i].to_bits(), s[i].to_bits());
        if s[i] == UNKNOWN_DISTANCE {
            assert_eq!(pt[i], UNKNOWN_DISTANCE);
        } else if s[i].abs() < tau {
            assert_eq!(pt[i].to_bits(), p[i].to_bits());
            kept += 1;
        } else {
            assert!(pt[i].is_nan());
            cut += 1;
        }
    }
    assert!(cut > 100 && kept > 100, "{cut} cut, {kept} kept");
}

#[test]
fn the_same_bits_on_every_instruction_set_and_thread_count() {
    let enm = model();
    let b = baked(&enm, 2, 32);
    let q = queries(30_000, 5);
    let reference = query(&b, &q);
    for (level, r) in common::at_lower_simd_levels(|| query(&b, &q)) {
        assert!(
            bits(&r.0) == bits(&reference.0) && bits(&r.1) == bits(&reference.1),
            "{level:?}"
        );
    }
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let r = one.install(|| query(&b, &q));
    assert!(bits(&r.0) == bits(&reference.0) && bits(&r.1) == bits(&reference.1));
    // A baked map is a function of the model: baking again gives the same
    // tables, on a single thread too.
    let again = one.install(|| baked(&enm, 2, 32));
    let r = query(&again, &q);
    assert!(bits(&r.0) == bits(&reference.0) && bits(&r.1) == bits(&reference.1));
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn a_table_beyond_its_limit_is_an_error_not_an_allocation() {
    let enm = model();
    let cfg = BakeConfig {
        subdivision: 4,
        directions: 64,
        max_bytes: 1 << 20,
    };
    let e = BakedEnm::bake(&enm, cfg).unwrap_err();
    assert!(matches!(e, EnmError::InvalidConfig(_)), "{e}");
    assert!(e.to_string().contains("MiB"), "{e}");
    for (sub, nd) in [(0, 8), (3, 8), (6, 8), (2, 0)] {
        let cfg = BakeConfig {
            subdivision: sub,
            directions: nd,
            ..BakeConfig::default()
        };
        assert!(BakedEnm::bake(&enm, cfg).is_err());
    }
    // A huge subdivision saturates instead of overflowing.
    let cfg = BakeConfig {
        subdivision: 1 << (usize::BITS - 2),
        directions: 8,
        ..BakeConfig::default()
    };
    assert!(BakedEnm::bake(&enm, cfg).is_err());
}

#[test]
fn the_baked_map_is_close_to_the_network_near_surfaces() {
    // The error measure the CLI reports, on the random network: finite and
    // ordered (finer tables are no worse on average).
    let enm = model();
    let coarse = baked(&enm, 1, 16).error_against(&enm);
    let fine = baked(&enm, 4, 64).error_against(&enm);
    assert!(coarse.points > 1_000, "{coarse:?}");
    assert!(
        fine.sdf_mean_m <= coarse.sdf_mean_m && fine.psdf_mean_m <= coarse.psdf_mean_m,
        "{coarse:?} {fine:?}"
    );
    assert!(fine.sdf_max_m >= fine.sdf_p99_m && fine.sdf_p99_m >= fine.sdf_mean_m);
}

#[test]
fn nodes_on_the_border_of_known_cells_hold_the_known_cells_values() {
    // Every corner of a known cell is a node read by its queries, also when
    // the cell on its other side is unknown (where the network itself
    // answers UNKNOWN_DISTANCE at the corner).
    let enm = model();
    let sub = 2;
    let b = baked(&enm, sub, 8);
    let (mut checked, mut beside_unknown) = (0, 0);
    for ci in 0..40 {
        for cj in 0..30 {
            let centre = (
                -1.0 + (ci as f32 + 0.5) * 0.1,
                -0.5 + (cj as f32 + 0.5) * 0.1,
            );
            if enm.sdf(centre.0, centre.1) == UNKNOWN_DISTANCE {
                continue;
            }
            for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let (i, j) = ((ci + di) * sub, (cj + dj) * sub);
                // At a corner without features the layer norm makes the
                // network itself jump (any side's value is as good).
                let c = ((cj + dj) * 41 + ci + di) * 4;
                if enm.network().features[c..c + 4].iter().all(|f| *f == 0.0) {
                    continue;
                }
                let corner = (-1.0 + (ci + di) as f32 * 0.1, -0.5 + (cj + dj) as f32 * 0.1);
                let inward = |c: f32, d: usize| if d == 0 { c + 1e-4 } else { c - 1e-4 };
                let inside = enm.sdf(inward(corner.0, di), inward(corner.1, dj));
                let stored = b.node_sdf(i, j);
                assert!(
                    (stored - inside).abs() < 1e-2 * (1.0 + inside.abs()),
                    "corner ({i}, {j}) of cell ({ci}, {cj}): stored {stored}, network inside {inside}"
                );
                beside_unknown += (enm.sdf(corner.0, corner.1) == UNKNOWN_DISTANCE) as usize;
                checked += 1;
            }
        }
    }
    assert!(
        checked > 1_000 && beside_unknown > 50,
        "{checked} corners, {beside_unknown} beside unknown cells"
    );
}
