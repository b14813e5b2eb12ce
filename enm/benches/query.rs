//! `cargo bench -p enm --bench query -- --measurement-time 5`
//! query_batch on 1 M beam end points in known space (SDF + PSDF), and the
//! SDF-only batch.

#[path = "../tests/common/mod.rs"]
mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use enm::{Enm, ModelConfig};

fn bench(c: &mut Criterion) {
    let net = common::random_network(1, 300, 150, 0.0);
    let enm = Enm::from_network(ModelConfig::default(), net, String::new(), String::new());
    let b = enm.bounds();
    let n = 1_000_000;
    let mut s = 0x1234_5678u32;
    let mut u = move || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        (s >> 8) as f32 / 16_777_216.0
    };
    let xs: Vec<f32> = (0..n)
        .map(|_| b[0] + 0.05 + u() * (b[2] - b[0] - 0.1))
        .collect();
    let ys: Vec<f32> = (0..n)
        .map(|_| b[1] + 0.05 + u() * (b[3] - b[1] - 0.1))
        .collect();
    let a: Vec<f32> = (0..n).map(|_| -3.2 + u() * 6.4).collect();
    let mut sdf = vec![0.0; n];
    let mut psdf = vec![0.0; n];
    let mut g = c.benchmark_group("query");
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(10);
    g.bench_function("query_batch_1M_known", |bch| {
        bch.iter(|| enm.query_batch(&xs, &ys, &a, &mut sdf, &mut psdf))
    });
    g.bench_function("sdf_batch_1M_known", |bch| {
        bch.iter(|| enm.sdf_batch(&xs, &ys, &mut sdf))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
