//! `cargo bench -p enm --bench query -- --measurement-time 5`
//! query_batch on 1 M beam end points in known space (SDF + PSDF), also
//! with the kernels capped at AVX2 on an AVX-512 CPU, the
//! truncated query (no skip, and half skipped), the SDF-only batch, and this machine's f32 FMA peak measured in the same run
//! (`fma_peak`: throughput in FLOP/s, all rayon threads, AVX2 + FMA).

#[path = "../tests/all/common/mod.rs"]
mod common;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use enm::lane::{SimdLevel, cap_simd_level};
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
    // The same with the kernels capped at AVX2, on a CPU with AVX-512.
    if enm::lane::detected_simd_level() > SimdLevel::Avx2Fma {
        cap_simd_level(Some(SimdLevel::Avx2Fma));
        g.bench_function("query_batch_1M_known_avx2", |bch| {
            bch.iter(|| enm.query_batch(&xs, &ys, &a, &mut sdf, &mut psdf))
        });
        cap_simd_level(None);
    }
    // Truncated query: nothing skipped (overhead of the two-phase kernel),
    // and tau at the median |sdf| (about half the PSDFs skipped).
    let mut mags: Vec<f32> = {
        enm.query_batch(&xs, &ys, &a, &mut sdf, &mut psdf);
        sdf.iter().map(|v| v.abs()).collect()
    };
    mags.sort_by(f32::total_cmp);
    let median = mags[n / 2];
    for (name, tau) in [
        ("query_truncated_1M_known_inf", f32::INFINITY),
        ("query_truncated_1M_known_median", median),
    ] {
        g.bench_function(name, |bch| {
            bch.iter(|| enm.query_batch_truncated(&xs, &ys, &a, tau, &mut sdf, &mut psdf))
        });
    }
    g.bench_function("sdf_batch_1M_known", |bch| {
        bch.iter(|| enm.sdf_batch(&xs, &ys, &mut sdf))
    });
    g.finish();
    fma_peak(c);
}

/// FLOPs of one `fma_loop` call.
const PEAK_ITERS: u64 = 20_000_000;
const PEAK_FLOPS: u64 = PEAK_ITERS * 12 * 8 * 2;

/// 12 independent 8-lane FMA chains (enough to cover the FMA latency).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn fma_loop(seed: f32) -> f32 {
    use std::arch::x86_64::*;
    let mut a = [_mm256_set1_ps(seed); 12];
    let b = _mm256_set1_ps(0.999_999);
    let c = _mm256_set1_ps(1e-7);
    for _ in 0..PEAK_ITERS {
        for v in a.iter_mut() {
            *v = _mm256_fmadd_ps(*v, b, c);
        }
    }
    let mut s = _mm256_setzero_ps();
    for v in a {
        s = _mm256_add_ps(s, v);
    }
    let mut o = [0.0f32; 8];
    // SAFETY: `o` holds 8 floats.
    unsafe { _mm256_storeu_ps(o.as_mut_ptr(), s) };
    o.iter().sum()
}

fn fma_peak(c: &mut Criterion) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
        let threads = rayon::current_num_threads();
        let mut g = c.benchmark_group("peak");
        g.throughput(Throughput::Elements(PEAK_FLOPS * threads as u64));
        g.sample_size(10);
        g.bench_function("fma_peak_flops", |b| {
            b.iter(|| {
                rayon::broadcast(|ctx| {
                    // SAFETY: AVX2 and FMA were detected above.
                    unsafe { fma_loop(ctx.index() as f32 * 1e-3) }
                })
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
