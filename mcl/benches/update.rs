//! One filter update (motion + observation + resampling) with the
//! likelihood-field model and the ENM model at 80,000 and 1,000 particles.
//! The ENM is trained at start-up on synthetic scans of the same grid world
//! (a short recipe: the map quality barely changes the query cost).

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use std::sync::Arc;

use mcl::{
    EnmFreeSpace, EnmObservation, Filter, FilterConfig, GridFreeSpace, GridMap, LikelihoodField,
    LikelihoodFieldConfig, ObservationModel, Pose2, Scan,
};

/// A 20 m x 12 m office-like grid: outer walls and a few inner walls.
fn grid() -> GridMap {
    let res = 0.05;
    let (w, h) = (400usize, 240usize);
    let mut cells = vec![0i8; w * h];
    let mut wall = |x0: usize, y0: usize, x1: usize, y1: usize| {
        for j in y0..y1 {
            for i in x0..x1 {
                cells[j * w + i] = 100;
            }
        }
    };
    wall(0, 0, w, 2);
    wall(0, h - 2, w, h);
    wall(0, 0, 2, h);
    wall(w - 2, 0, w, h);
    wall(130, 0, 132, 150);
    wall(260, 90, 262, h);
    wall(0, 120, 90, 122);
    wall(300, 60, w, 62);
    GridMap::new(res, 0.0, 0.0, w, h, cells).unwrap()
}

/// Ray cast on the grid (step 1 cm) for a synthetic 1081-beam scan.
fn scan_from(g: &GridMap, pose: Pose2) -> Scan {
    let n = 1081;
    let a0 = -135f64.to_radians();
    let inc = 270f64.to_radians() / (n - 1) as f64;
    let angles: Vec<f64> = (0..n).map(|i| a0 + i as f64 * inc).collect();
    let ranges = angles
        .iter()
        .map(|&a| {
            let (c, s) = ((pose.yaw + a).cos(), (pose.yaw + a).sin());
            let mut r = 0.0;
            while r < 30.0 {
                r += 0.01;
                match g.cell_of(pose.x + r * c, pose.y + r * s) {
                    Some((i, j)) if GridMap::is_occupied_value(g.value(i, j)) => return r,
                    None => return f64::INFINITY,
                    _ => {}
                }
            }
            f64::INFINITY
        })
        .collect();
    Scan::new(ranges, angles, 0.05, 30.0).unwrap()
}

fn train_enm(g: &GridMap) -> Arc<enm::Enm> {
    let free = GridFreeSpace::new(g.clone(), 0.4).unwrap();
    let poses = mcl::sample_free_space(&free, 200, &mut mcl::rng::rng_from_seed(2)).unwrap();
    let scans: Vec<enm::PosedScan> = poses
        .iter()
        .map(|p| {
            let s = scan_from(g, *p);
            enm::PosedScan {
                laser_pose: [p.x, p.y, p.yaw],
                angle_min: s.angles[0] as f32,
                angle_increment: (s.angles[1] - s.angles[0]) as f32,
                range_min: s.range_min as f32,
                range_max: s.range_max as f32,
                ranges: s.ranges.iter().map(|&r| r as f32).collect(),
                sweep_end_pose: None,
            }
        })
        .collect();
    let cfg = enm::TrainConfig {
        iterations: 1000,
        frame_step: 1,
        seed: 1,
        ..Default::default()
    };
    Arc::new(enm::train(&scans, &cfg, &mut |_| {}).unwrap().0)
}

fn run_case(
    c: &mut Criterion,
    name: &str,
    n: usize,
    obs: Box<dyn ObservationModel>,
    free: Box<dyn mcl::FreeSpace>,
    scan: &Scan,
) {
    let cfg = FilterConfig {
        n_global: n,
        n_tracking: n,
        ..Default::default()
    };
    let mut f = Filter::new(cfg, obs, free, 1).unwrap();
    f.init_global().unwrap();
    let mut k = 0u64;
    c.bench_function(name, |b| {
        b.iter(|| {
            k += 1;
            // Alternate forward/back so every call moves > 1 cm and updates.
            let x = if k.is_multiple_of(2) { 0.0 } else { 0.02 };
            let out = f
                .update(Pose2::new(x, 0.0, 0.0), scan, Pose2::identity())
                .unwrap();
            black_box(out.updated)
        })
    });
}

fn bench(c: &mut Criterion) {
    let g = grid();
    let truth = Pose2::new(4.0, 3.0, 0.4);
    let scan = scan_from(&g, truth);
    for (name, n) in [("lf_update_80000", 80_000usize), ("lf_update_1000", 1_000)] {
        let lf = LikelihoodField::new(&g, LikelihoodFieldConfig::default()).unwrap();
        let free = GridFreeSpace::new(g.clone(), 0.2).unwrap();
        run_case(c, name, n, Box::new(lf), Box::new(free), &scan);
    }
    let enm = train_enm(&g);
    for (name, n) in [
        ("enm_update_80000", 80_000usize),
        ("enm_update_1000", 1_000),
    ] {
        let obs = EnmObservation::new(enm.clone());
        let free = EnmFreeSpace::new(enm.clone());
        run_case(c, name, n, Box::new(obs), Box::new(free), &scan);
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
