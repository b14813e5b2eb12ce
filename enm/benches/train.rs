//! `cargo bench -p enm --bench train -- --measurement-time 10`
//! 20 iterations of the paper recipe (2048 rays, 6/4/5 samples, the Eikonal
//! term on every surface sample) and of the default (on every second one)
//! on the analytic box room, and the call with 0 iterations (data checks,
//! training pool, model wrap-up): ms/iteration = (t20 - t0) / 20.

#[path = "../tests/all/common/mod.rs"]
mod common;

use criterion::{Criterion, criterion_group, criterion_main};

fn bench(c: &mut Criterion) {
    let scans = common::box_room_scans(40, 7);
    let cfg = enm::TrainConfig {
        iterations: 20,
        frame_step: 1,
        ..enm::TrainConfig::paper()
    };
    let default = enm::TrainConfig {
        eikonal_stride: enm::TrainConfig::default().eikonal_stride,
        ..cfg.clone()
    };
    let mut g = c.benchmark_group("train");
    g.sample_size(10);
    g.bench_function("paper_recipe_20_iterations", |b| {
        b.iter(|| enm::train(&scans, &cfg, &mut |_| {}).unwrap())
    });
    g.bench_function("default_recipe_20_iterations", |b| {
        b.iter(|| enm::train(&scans, &default, &mut |_| {}).unwrap())
    });
    let cfg0 = enm::TrainConfig {
        iterations: 0,
        ..cfg.clone()
    };
    g.bench_function("recipe_0_iterations", |b| {
        b.iter(|| enm::train(&scans, &cfg0, &mut |_| {}).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
