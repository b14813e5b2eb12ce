//! Simulation speed: 30 s of the `inhouse` mapping run (LiDAR + physics),
//! and the same without the LiDAR to split the cost.
//!
//! `cargo bench -p sim --bench simulate -- --measurement-time 20`
//! x real time = 30 s / the reported time per iteration.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sim::{Route, SimConfig, Simulation, World};
use std::hint::black_box;

const SIM_SECONDS: f64 = 30.0;

fn simulate(c: &mut Criterion) {
    let world = World::load("inhouse").expect("inhouse world");
    let route = Route::resolve(&world, "mapping").expect("mapping route");
    let cfg = SimConfig {
        duration_s: SIM_SECONDS,
        ..SimConfig::default()
    };
    let rays = (SIM_SECONDS * cfg.lidar.rate_hz) as u64 * cfg.lidar.num_beams() as u64;
    let mut group = c.benchmark_group("inhouse_mapping_30s");
    group.sample_size(10);
    group.throughput(Throughput::Elements(rays));
    group.bench_function("lidar_and_physics", |b| {
        b.iter(|| {
            let mut sim = Simulation::new(&world, route.clone(), cfg.clone()).unwrap();
            let mut events = 0u64;
            sim.run(|_| events += 1);
            black_box(events)
        })
    });
    group.bench_function("physics_only", |b| {
        b.iter(|| {
            let mut sim = Simulation::new(&world, route.clone(), cfg.clone()).unwrap();
            sim.set_lidar_enabled(false);
            let mut events = 0u64;
            sim.run(|_| events += 1);
            black_box(events)
        })
    });
    group.finish();
}

criterion_group!(benches, simulate);
criterion_main!(benches);
