//! Ray-cast throughput on the shipped `inhouse` world: full 1081-beam,
//! 270 degree scans with 30 m rays from random free poses, single thread.
//!
//! Run: `cargo bench -p sim --bench raycast -- --measurement-time 5`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand_pcg::Pcg64Mcg;
use sim::{DVec2, PosePosition, World};
use std::hint::black_box;

const BEAMS: usize = 1081;
const POSES: usize = 64;

fn scans(c: &mut Criterion) {
    let world = World::load("inhouse").expect("inhouse loads");
    let g = &world.geometry;
    let mut rng = Pcg64Mcg::new(1);
    let poses: Vec<_> = (0..POSES)
        .map(|_| {
            g.sample_free_pose(&mut rng, g.bounds(), 0.3, 10_000)
                .expect("free pose")
        })
        .collect();
    // Beam directions per pose, precomputed so that only ray casting is timed.
    let dirs: Vec<Vec<DVec2>> = poses
        .iter()
        .map(|p| {
            (0..BEAMS)
                .map(|k| {
                    let a = p.yaw - 135f64.to_radians() + k as f64 * 0.25f64.to_radians();
                    DVec2::new(libm::cos(a), libm::sin(a))
                })
                .collect()
        })
        .collect();
    let mut group = c.benchmark_group("raycast");
    group.throughput(Throughput::Elements((BEAMS * POSES) as u64));
    group.bench_function("inhouse_ray_cast_30m", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for (p, ds) in poses.iter().zip(&dirs) {
                let o = p.position();
                for &d in ds {
                    sum += g.ray_cast(o, d, 30.0).unwrap_or(30.0);
                }
            }
            black_box(sum)
        })
    });
    group.bench_function("inhouse_bvh_only_30m", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for (p, ds) in poses.iter().zip(&dirs) {
                let o = p.position();
                for &d in ds {
                    sum += g.ray_cast_bvh(o, d, 30.0).unwrap_or(30.0);
                }
            }
            black_box(sum)
        })
    });
    group.bench_function("inhouse_signed_distance", |b| {
        b.iter(|| {
            let mut sum = 0.0;
            for (p, ds) in poses.iter().zip(&dirs) {
                for &d in ds {
                    sum += g.signed_distance(p.position() + d * 2.0);
                }
            }
            black_box(sum)
        })
    });
    group.finish();
}

criterion_group!(benches, scans);
criterion_main!(benches);
