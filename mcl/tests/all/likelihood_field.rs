//! Occupancy-grid distance transform and the AMCL likelihood-field model.

use crate::common;

use std::sync::Arc;

use common::{MOUNT, World};
use mcl::rng::{rng_from_seed, uniform};
use mcl::{
    DistanceField, GridMap, LikelihoodField, LikelihoodFieldConfig, ObservationModel, ParticleSet,
    Pose2,
};

fn random_grid(w: usize, h: usize, p_occ: f64, seed: u64) -> GridMap {
    let mut rng = rng_from_seed(seed);
    let cells = (0..w * h)
        .map(|_| {
            let u = uniform(&mut rng);
            if u < p_occ {
                100
            } else if u < p_occ + 0.1 {
                -1
            } else {
                0
            }
        })
        .collect();
    GridMap::new(0.05, -1.0, 2.0, w, h, cells).unwrap()
}

fn brute_force(g: &GridMap, max: f64) -> Vec<f64> {
    let occ: Vec<(usize, usize)> = (0..g.height)
        .flat_map(|j| (0..g.width).map(move |i| (i, j)))
        .filter(|&(i, j)| g.value(i, j) >= 65)
        .collect();
    (0..g.height)
        .flat_map(|j| (0..g.width).map(move |i| (i, j)))
        .map(|(i, j)| {
            occ.iter()
                .map(|&(a, b)| {
                    (((a as f64 - i as f64).powi(2) + (b as f64 - j as f64).powi(2)).sqrt())
                        * g.resolution
                })
                .fold(f64::INFINITY, f64::min)
                .min(max)
        })
        .collect()
}

#[test]
fn distance_transform_matches_brute_force() {
    for (k, &(w, h, p)) in [
        (37, 23, 0.05),
        (64, 64, 0.01),
        (13, 50, 0.3),
        (20, 20, 0.0),
        (1, 30, 0.1),
        (40, 1, 0.1),
    ]
    .iter()
    .enumerate()
    {
        let g = random_grid(w, h, p, 100 + k as u64);
        let df = DistanceField::new(&g, 2.0).unwrap();
        let bf = brute_force(&g, 2.0);
        for (i, (&a, &b)) in df.dist.iter().zip(&bf).enumerate() {
            assert!(
                (a as f64 - b).abs() < 1e-5,
                "grid {k} cell {i}: {a} vs brute force {b}"
            );
        }
    }
}

#[test]
fn bad_grids_are_errors() {
    assert!(GridMap::new(0.05, 0.0, 0.0, 3, 3, vec![0; 8]).is_err());
    assert!(GridMap::new(0.0, 0.0, 0.0, 3, 3, vec![0; 9]).is_err());
    assert!(GridMap::new(f64::NAN, 0.0, 0.0, 3, 3, vec![0; 9]).is_err());
}

/// Rasterizes the test world: a cell is occupied if a wall passes within
/// half a cell of its centre.
fn rasterize(world: &World, res: f64) -> GridMap {
    let (w, h) = (
        ((world.bounds[2] + 1.0) / res) as usize,
        ((world.bounds[3] + 1.0) / res) as usize,
    );
    let mut cells = vec![0i8; w * h];
    for j in 0..h {
        for i in 0..w {
            let (x, y) = (-0.5 + (i as f64 + 0.5) * res, -0.5 + (j as f64 + 0.5) * res);
            if world.distance(x, y) <= 0.5 * res {
                cells[j * w + i] = 100;
            }
        }
    }
    GridMap::new(res, -0.5, -0.5, w, h, cells).unwrap()
}

#[test]
fn true_pose_is_more_likely_than_shifted_ones() {
    let world = Arc::new(World::box_room());
    let grid = rasterize(&world, 0.05);
    let lf = LikelihoodField::new(&grid, LikelihoodFieldConfig::default()).unwrap();
    let truth = Pose2::new(2.5, 2.0, 0.3);
    let scan = common::scan(&world, &truth, 1081);
    let mut p = ParticleSet::default();
    let shifts = [
        (0.0, 0.0, 0.0),
        (0.2, 0.0, 0.0),
        (0.0, -0.2, 0.0),
        (0.0, 0.0, 0.1),
        (1.0, 1.0, 0.5),
    ];
    for s in shifts {
        p.push(
            Pose2::new(truth.x + s.0, truth.y + s.1, truth.yaw + s.2),
            0.0,
        );
    }
    let mut out = vec![0.0; p.len()];
    let nb = lf.log_likelihoods(&p, &scan, &MOUNT, &mut out);
    assert!(
        nb > 50 && nb <= 61,
        "AMCL uses about max_beams beams, got {nb}"
    );
    for k in 1..out.len() {
        assert!(
            out[0] > out[k],
            "truth {} not above shift {k} {}",
            out[0],
            out[k]
        );
    }
}

#[test]
fn likelihood_matches_the_amcl_formula_by_hand() {
    // Single occupied cell; one beam; compare with the formula computed here.
    let mut cells = vec![0i8; 40 * 40];
    cells[20 * 40 + 30] = 100; // cell (30, 20), centre (1.525, 1.025) with res 0.05
    let grid = GridMap::new(0.05, 0.0, 0.0, 40, 40, cells).unwrap();
    let cfg = LikelihoodFieldConfig::default();
    let lf = LikelihoodField::new(&grid, cfg.clone()).unwrap();
    let scan = mcl::Scan::new(
        vec![1.0, f64::NAN, 31.0, 0.7],
        vec![0.0, 0.1, 0.2, 0.3],
        0.05,
        30.0,
    )
    .unwrap();
    let mut p = ParticleSet::default();
    p.push(Pose2::new(0.5, 1.0, 0.0), 0.0);
    let mut out = vec![0.0];
    let nb = lf.log_likelihoods(&p, &scan, &Pose2::identity(), &mut out);
    assert_eq!(nb, 2, "NaN and out-of-range beams are skipped");
    let pz = |ex: f64, ey: f64| {
        let (i, j) = ((ex / 0.05).floor(), (ey / 0.05).floor());
        let (cx, cy) = ((i + 0.5) * 0.05, (j + 0.5) * 0.05);
        let d = ((cx - 1.525).powi(2) + (cy - 1.025).powi(2))
            .sqrt()
            .min(2.0);
        0.5 * (-(d * d) / (2.0 * 0.04)).exp() + 0.5 / 100.0
    };
    let p1 = pz(1.5, 1.0);
    let p2 = pz(0.5 + 0.7 * 0.3f64.cos(), 1.0 + 0.7 * 0.3f64.sin());
    let expected = (1.0 + p1.powi(3) + p2.powi(3)).ln();
    // pz^3 is tabulated in f32: relative error below 1e-7 per beam.
    assert!((out[0] - expected).abs() < 1e-7, "{} vs {expected}", out[0]);
    // Normalized scale: mean pz^3 over pz_max^3.
    let q = lf.normalized_log_likelihood(out[0], nb);
    let pmax: f64 = 0.5 + 0.5 / 100.0;
    let q_ref = ((p1.powi(3) + p2.powi(3)) / 2.0 / pmax.powi(3)).ln();
    assert!((q - q_ref).abs() < 1e-5 && q <= 0.0);
}

#[test]
fn beam_selection_follows_amcl_step() {
    let grid = GridMap::new(0.05, 0.0, 0.0, 4, 4, vec![0; 16]).unwrap();
    let lf = LikelihoodField::new(&grid, LikelihoodFieldConfig::default()).unwrap();
    let idx = lf.beam_indices(1081);
    // step = (1081 - 1) / (60 - 1) = 18 -> 0, 18, ..., 1080: 61 beams.
    assert_eq!(idx.len(), 61);
    assert!(idx.windows(2).all(|w| w[1] - w[0] == 18));
    assert_eq!(lf.beam_indices(30).len(), 30);
}
