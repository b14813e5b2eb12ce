//! The machine's single-thread f32 FMA peak, measured with a
//! register-resident loop, so that every kernel figure can be quoted as a
//! share of what this machine can do (machines differ by 2x; DESIGN §6).

use std::hint::black_box;
use std::time::Instant;

/// Peak f32 throughput of one thread, GFLOP/s (an FMA counts as 2 FLOP).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FmaPeak {
    /// 256-bit AVX2 + FMA; `None` when the CPU lacks them.
    pub avx2_gflops: Option<f64>,
    /// 512-bit AVX-512F; `None` when the CPU lacks it.
    pub avx512_gflops: Option<f64>,
}

impl FmaPeak {
    /// The best peak measured (the one a kernel is compared against).
    pub fn best(&self) -> Option<f64> {
        match (self.avx2_gflops, self.avx512_gflops) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }
}

/// FMAs per accumulator per timed call (per lane).
const ROUNDS: u64 = 1 << 22;

/// Measures the peak: each available width is timed `repeats` times (about
/// 25 ms each on a 2 GHz core) and the median is kept.
pub fn measure(repeats: usize) -> FmaPeak {
    let repeats = repeats.max(1);
    FmaPeak {
        avx2_gflops: avx2_available().then(|| median_of(repeats, avx2_gflops_once)),
        avx512_gflops: avx512_available().then(|| median_of(repeats, avx512_gflops_once)),
    }
}

fn median_of(n: usize, f: fn() -> f64) -> f64 {
    let mut v: Vec<f64> = (0..n).map(|_| f()).collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

fn avx512_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Independent accumulators: enough to cover the FMA latency (4-5 cycles)
/// times the FMA ports (2) of current x86 cores.
const ACC: usize = 12;

fn avx2_gflops_once() -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        let t = Instant::now();
        // SAFETY: only called when AVX2 and FMA were detected.
        let sink = unsafe { avx2_loop(black_box(ROUNDS)) };
        let s = t.elapsed().as_secs_f64();
        black_box(sink);
        (ROUNDS * ACC as u64 * 8 * 2) as f64 / s / 1e9
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        0.0
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2_loop(rounds: u64) -> f32 {
    use std::arch::x86_64::*;
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1.0e-7);
    let mut acc = [_mm256_set1_ps(1.0); ACC];
    for (k, v) in acc.iter_mut().enumerate() {
        *v = _mm256_set1_ps(1.0 + k as f32 * 1e-3);
    }
    for _ in 0..rounds {
        for v in acc.iter_mut() {
            *v = _mm256_fmadd_ps(*v, a, b);
        }
    }
    let mut s = _mm256_setzero_ps();
    for v in acc {
        s = _mm256_add_ps(s, v);
    }
    let mut out = [0.0f32; 8];
    // SAFETY: `out` holds 8 floats.
    unsafe { _mm256_storeu_ps(out.as_mut_ptr(), s) };
    out.iter().sum()
}

fn avx512_gflops_once() -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        let t = Instant::now();
        // SAFETY: only called when AVX-512F was detected.
        let sink = unsafe { avx512_loop(black_box(ROUNDS)) };
        let s = t.elapsed().as_secs_f64();
        black_box(sink);
        (ROUNDS * ACC as u64 * 16 * 2) as f64 / s / 1e9
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        0.0
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn avx512_loop(rounds: u64) -> f32 {
    use std::arch::x86_64::*;
    let a = _mm512_set1_ps(0.999_999);
    let b = _mm512_set1_ps(1.0e-7);
    let mut acc = [_mm512_set1_ps(1.0); ACC];
    for (k, v) in acc.iter_mut().enumerate() {
        *v = _mm512_set1_ps(1.0 + k as f32 * 1e-3);
    }
    for _ in 0..rounds {
        for v in acc.iter_mut() {
            *v = _mm512_fmadd_ps(*v, a, b);
        }
    }
    let mut s = _mm512_setzero_ps();
    for v in acc {
        s = _mm512_add_ps(s, v);
    }
    _mm512_reduce_add_ps(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_is_positive_where_the_unit_exists() {
        let p = measure(1);
        assert_eq!(p.avx2_gflops.is_some(), avx2_available());
        for g in [p.avx2_gflops, p.avx512_gflops].into_iter().flatten() {
            assert!(g.is_finite() && g > 0.1, "peak {g} GFLOP/s");
        }
        assert_eq!(p.best().is_some(), avx2_available() || avx512_available());
    }
}
