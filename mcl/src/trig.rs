//! `libm::sin` and `libm::cos` of many angles, four at a time where the CPU
//! has AVX2.
//!
//! Every update takes the sine and cosine of each particle's yaw twice (the
//! ENM's beam end points and the estimate's circular mean): 160,000 of each
//! for an 80,000-particle global search. The AVX2 path runs the steps of
//! `libm`'s scalar functions (the FreeBSD/musl algorithm of libm 0.2) for
//! yaws within `5 pi / 4` (every wrapped yaw): the reduction by one or two
//! quarter turns, the sine and cosine polynomials on the reduced argument,
//! the choice by quadrant. The same f64 operations in the same order, no
//! fused multiply-adds, so each entry gets `libm`'s bits. A group of four
//! with an entry outside that range, below `2^-26` in magnitude, at one of
//! the scalar code's special cases (within a hair of `pi / 2` or `pi`), NaN
//! or infinite takes the scalar functions for all four.

use rayon::prelude::*;

/// `(sin a, cos a)` of every entry of `angles` (radians) into `sin` and
/// `cos`: `libm`'s bits. Panics if the slices differ in length.
pub(crate) fn sin_cos_each(angles: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    assert!(
        sin.len() == angles.len() && cos.len() == angles.len(),
        "sin_cos_each: slices of different lengths"
    );
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected at runtime.
        unsafe { avx2::sin_cos_each(angles, sin, cos) };
        return;
    }
    sin_cos_scalar(angles, sin, cos);
}

/// [`sin_cos_each`] in parallel over chunks for a large set (each entry is
/// computed on its own, so the same bits at any thread count).
pub(crate) fn sin_cos_each_par(angles: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    const TASK: usize = 4096;
    assert!(
        sin.len() == angles.len() && cos.len() == angles.len(),
        "sin_cos_each_par: slices of different lengths"
    );
    if angles.len() < 2 * TASK {
        sin_cos_each(angles, sin, cos);
        return;
    }
    angles
        .par_chunks(TASK)
        .zip(sin.par_chunks_mut(TASK))
        .zip(cos.par_chunks_mut(TASK))
        .for_each(|((a, s), c)| sin_cos_each(a, s, c));
}

/// The portable path (and the reference of the AVX2 one).
fn sin_cos_scalar(angles: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    for ((&a, s), c) in angles.iter().zip(sin.iter_mut()).zip(cos.iter_mut()) {
        *s = libm::sin(a);
        *c = libm::cos(a);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! `libm`'s `sin` and `cos` on four lanes, for `|x| <= 5 pi / 4`.

    use std::arch::x86_64::*;

    // The scalar code's constants, by their bits: the sine and cosine
    // polynomials on [-pi/4, pi/4], and pi / 2 in two parts.
    const S1: f64 = f64::from_bits(0xbfc5_5555_5555_5549);
    const S2: f64 = f64::from_bits(0x3f81_1111_1110_f8a6);
    const S3: f64 = f64::from_bits(0xbf2a_01a0_19c1_61d5);
    const S4: f64 = f64::from_bits(0x3ec7_1de3_57b1_fe7d);
    const S5: f64 = f64::from_bits(0xbe5a_e5e6_8a2b_9ceb);
    const S6: f64 = f64::from_bits(0x3de5_d93a_5acf_d57c);
    const C1: f64 = f64::from_bits(0x3fa5_5555_5555_554c);
    const C2: f64 = f64::from_bits(0xbf56_c16c_16c1_5177);
    const C3: f64 = f64::from_bits(0x3efa_01a0_19cb_1590);
    const C4: f64 = f64::from_bits(0xbe92_7e4f_809c_52ad);
    const C5: f64 = f64::from_bits(0x3e21_ee9e_bdb4_b1c4);
    const C6: f64 = f64::from_bits(0xbda8_fae9_be88_38d4);
    const PIO2_1: f64 = f64::from_bits(0x3ff9_21fb_5440_0000);
    const PIO2_1T: f64 = f64::from_bits(0x3dd0_b461_1a62_6331);

    /// High words of `|x|` at the scalar code's range limits.
    const HX_TINY: i64 = 0x3e50_0000; // |x| < 2^-26: sin x = x
    const HX_QUARTER: i64 = 0x3fe9_21fb; // |x| ~<= pi / 4: no reduction
    const HX_THREE_EIGHTHS: i64 = 0x4002_d97c; // |x| ~<= 3 pi / 4: one quarter turn
    const HX_FIVE_EIGHTHS: i64 = 0x400f_6a7a; // |x| ~<= 5 pi / 4: two quarter turns
    /// Low 20 bits of the high word near `pi / 2` and `pi`, where the
    /// scalar code takes its general reduction.
    const HX_NEAR_PI: i64 = 0x921fb;

    /// See the module docs. Safety: the CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn sin_cos_each(angles: &[f64], sin: &mut [f64], cos: &mut [f64]) {
        let n = angles.len();
        let n4 = n / 4 * 4;
        for q in (0..n4).step_by(4) {
            // SAFETY: q + 4 <= n for every slice.
            let x = unsafe { _mm256_loadu_pd(angles.as_ptr().add(q)) };
            match sin_cos4(x) {
                Some((s, c)) => unsafe {
                    _mm256_storeu_pd(sin.as_mut_ptr().add(q), s);
                    _mm256_storeu_pd(cos.as_mut_ptr().add(q), c);
                },
                None => {
                    super::sin_cos_scalar(&angles[q..q + 4], &mut sin[q..q + 4], &mut cos[q..q + 4])
                }
            }
        }
        super::sin_cos_scalar(&angles[n4..], &mut sin[n4..], &mut cos[n4..]);
    }

    /// The four sines and cosines, or `None` when a lane needs the scalar
    /// code (see the module docs).
    #[target_feature(enable = "avx2")]
    fn sin_cos4(x: __m256d) -> Option<(__m256d, __m256d)> {
        let hx = _mm256_and_si256(
            _mm256_srli_epi64::<32>(_mm256_castpd_si256(x)),
            _mm256_set1_epi64x(0x7fff_ffff),
        );
        if takes_scalar(hx) {
            return None;
        }
        let r = Reduction::of(x, hx);
        let (ks, kc) = (k_sin(r.y0, r.y1, r.reduced), k_cos(r.y0, r.y1));
        Some(r.by_quadrant(ks, kc))
    }

    /// Whether a lane of high words `hx` (of `|x|`) is outside the range
    /// of the vector path: beyond `5 pi / 4`, tiny, or at the scalar
    /// reduction's special cases.
    #[target_feature(enable = "avx2")]
    fn takes_scalar(hx: __m256i) -> bool {
        let above = |limit: i64| _mm256_cmpgt_epi64(hx, _mm256_set1_epi64x(limit));
        let near_pi = _mm256_cmpeq_epi64(
            _mm256_and_si256(hx, _mm256_set1_epi64x(0xfffff)),
            _mm256_set1_epi64x(HX_NEAR_PI),
        );
        let scalar = _mm256_or_si256(
            _mm256_or_si256(
                above(HX_FIVE_EIGHTHS),
                _mm256_cmpgt_epi64(_mm256_set1_epi64x(HX_TINY), hx),
            ),
            _mm256_and_si256(near_pi, above(HX_QUARTER)),
        );
        _mm256_movemask_pd(_mm256_castsi256_pd(scalar)) != 0
    }

    /// `x = n pi / 2 + y0 + y1` for four lanes within `5 pi / 4`: no
    /// reduction (`n = 0`) up to `pi / 4`, else `n = +-1` up to `3 pi / 4`
    /// and `+-2` beyond (the sign of `x`), as the scalar code reduces.
    struct Reduction {
        y0: __m256d,
        y1: __m256d,
        /// Lane masks: `n != 0`, `|n| = 2`, `x < 0`.
        reduced: __m256d,
        two: __m256d,
        negative: __m256d,
    }

    impl Reduction {
        #[target_feature(enable = "avx2")]
        fn of(x: __m256d, hx: __m256i) -> Reduction {
            let mask =
                |limit: i64| _mm256_castsi256_pd(_mm256_cmpgt_epi64(hx, _mm256_set1_epi64x(limit)));
            let (reduced, two) = (mask(HX_QUARTER), mask(HX_THREE_EIGHTHS));
            let negative = _mm256_cmp_pd::<_CMP_LT_OQ>(x, _mm256_setzero_pd());
            // -n pi / 2 in two parts: x - p for a positive x, x + p for a
            // negative one, as `x + (-p)` (the same bits).
            let part = |one: f64| {
                let p = _mm256_blendv_pd(_mm256_set1_pd(-one), _mm256_set1_pd(-2.0 * one), two);
                _mm256_blendv_pd(p, _mm256_xor_pd(p, _mm256_set1_pd(-0.0)), negative)
            };
            let (p1, p1t) = (part(PIO2_1), part(PIO2_1T));
            let z = _mm256_add_pd(x, p1);
            let y0 = _mm256_add_pd(z, p1t);
            let y1 = _mm256_add_pd(_mm256_sub_pd(z, y0), p1t);
            Reduction {
                y0: _mm256_blendv_pd(x, y0, reduced),
                y1: _mm256_blendv_pd(_mm256_setzero_pd(), y1, reduced),
                reduced,
                two,
                negative,
            }
        }

        /// Sine and cosine from the polynomials of the reduced argument by
        /// quadrant `n & 3`: 0 (`ks`, `kc`), 1 (`kc`, `-ks`), 2 (`-ks`,
        /// `-kc`), 3 (`-kc`, `ks`); `n = 1` for a positive `x` reduced by
        /// one quarter turn, 3 for a negative one, 2 for two.
        #[target_feature(enable = "avx2")]
        fn by_quadrant(&self, ks: __m256d, kc: __m256d) -> (__m256d, __m256d) {
            let neg = |v: __m256d| _mm256_xor_pd(v, _mm256_set1_pd(-0.0));
            let one = _mm256_andnot_pd(self.two, self.reduced);
            let odd_s = _mm256_blendv_pd(kc, neg(kc), self.negative);
            let odd_c = _mm256_blendv_pd(neg(ks), ks, self.negative);
            let s = _mm256_blendv_pd(_mm256_blendv_pd(ks, odd_s, one), neg(ks), self.two);
            let c = _mm256_blendv_pd(_mm256_blendv_pd(kc, odd_c, one), neg(kc), self.two);
            (s, c)
        }
    }

    /// The sine polynomial of `x + y` (`|x| <= pi / 4`, `y` the tail of the
    /// reduction): the scalar code's `iy = 1` form in the lanes of
    /// `reduced`, its `iy = 0` form (no tail) in the others.
    #[target_feature(enable = "avx2")]
    fn k_sin(x: __m256d, y: __m256d, reduced: __m256d) -> __m256d {
        let (add, sub, mul, set) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd, _mm256_set1_pd);
        let z = mul(x, x);
        let w = mul(z, z);
        let r = add(
            add(set(S2), mul(z, add(set(S3), mul(z, set(S4))))),
            mul(mul(z, w), add(set(S5), mul(z, set(S6)))),
        );
        let v = mul(z, x);
        let plain = add(x, mul(v, add(set(S1), mul(z, r))));
        let tail = sub(
            x,
            sub(
                sub(mul(z, sub(mul(set(0.5), y), mul(v, r))), y),
                mul(v, set(S1)),
            ),
        );
        _mm256_blendv_pd(plain, tail, reduced)
    }

    /// The cosine polynomial of `x + y` (`|x| <= pi / 4`).
    #[target_feature(enable = "avx2")]
    fn k_cos(x: __m256d, y: __m256d) -> __m256d {
        let (add, sub, mul, set) = (_mm256_add_pd, _mm256_sub_pd, _mm256_mul_pd, _mm256_set1_pd);
        let z = mul(x, x);
        let w = mul(z, z);
        let r = add(
            mul(z, add(set(C1), mul(z, add(set(C2), mul(z, set(C3)))))),
            mul(
                mul(w, w),
                add(set(C4), mul(z, add(set(C5), mul(z, set(C6))))),
            ),
        );
        let hz = mul(set(0.5), z);
        let w = sub(set(1.0), hz);
        add(w, add(sub(sub(set(1.0), w), hz), sub(mul(z, r), mul(x, y))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{rng_from_seed, uniform};
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn check(xs: &[f64]) {
        let (mut s, mut c) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        sin_cos_each(xs, &mut s, &mut c);
        for (i, &x) in xs.iter().enumerate() {
            let (ws, wc) = (libm::sin(x), libm::cos(x));
            assert!(
                s[i].to_bits() == ws.to_bits() || (s[i].is_nan() && ws.is_nan()),
                "sin({x:e}) = {:e}, libm {ws:e}",
                s[i]
            );
            assert!(
                c[i].to_bits() == wc.to_bits() || (c[i].is_nan() && wc.is_nan()),
                "cos({x:e}) = {:e}, libm {wc:e}",
                c[i]
            );
        }
    }

    /// `v` and its neighbours up to `k` ulps away on both sides.
    fn around(v: f64, k: u64, out: &mut Vec<f64>) {
        for d in 0..=k {
            out.push(f64::from_bits(v.to_bits() + d));
            out.push(f64::from_bits(v.to_bits().saturating_sub(d)));
        }
    }

    #[test]
    fn matches_libm_at_every_range_limit() {
        let mut xs = vec![
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            1e300,
            -1e-300,
        ];
        // The high-word limits, from both sides, and the special cases
        // near pi / 2 and pi.
        for hx in [
            0x3e50_0000u64,
            0x3fe9_21fb,
            0x3fe9_21fc,
            0x4002_d97c,
            0x4002_d97d,
            0x400f_6a7a,
            0x400f_6a7b,
            0x3ff9_21fb,
            0x4009_21fb,
        ] {
            for lo in [0u64, 1, 0x5444_2d18, 0xffff_ffff] {
                around(f64::from_bits(hx << 32 | lo), 2, &mut xs);
            }
        }
        for k in -10..=10 {
            around(k as f64 * FRAC_PI_4, 3, &mut xs);
        }
        around(FRAC_PI_2, 3, &mut xs);
        around(PI, 3, &mut xs);
        let negated: Vec<f64> = xs.iter().map(|x| -x).collect();
        xs.extend(negated);
        // In groups of four with ordinary angles, so that each one takes
        // the vector path unless it needs the scalar code itself.
        let mut grouped = Vec::new();
        for &x in &xs {
            grouped.extend([x, 0.3, -1.2, 2.9]);
        }
        check(&xs);
        check(&grouped);
    }

    #[test]
    fn matches_libm_on_random_arguments() {
        let mut rng = rng_from_seed(11);
        let yaws: Vec<f64> = (0..200_003)
            .map(|_| PI * (2.0 * uniform(&mut rng) - 1.0))
            .collect();
        check(&yaws);
        let wide: Vec<f64> = (0..100_001)
            .map(|_| 12.0 * (2.0 * uniform(&mut rng) - 1.0))
            .collect();
        check(&wide);
        let small: Vec<f64> = (0..50_000)
            .map(|_| (2.0 * uniform(&mut rng) - 1.0) * 10f64.powf(-12.0 * uniform(&mut rng)))
            .collect();
        check(&small);
    }
}
