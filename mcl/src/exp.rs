//! `libm::exp` over slices, four entries at a time where the CPU has AVX2.
//!
//! The filter takes the exponential of every particle's log-weight several
//! times per update (weights, log-sum-exps, the effective sample size, the
//! mode floor's draw): about a million calls per update of an
//! 80,000-particle global search. The AVX2 path runs the steps of `libm`'s
//! scalar `exp` (argument reduction by `k ln 2`, the rational
//! approximation, the scaling by `2^k`) on four lanes with the same f64
//! operations in the same order and no fused multiply-adds, so each entry
//! gets `libm::exp`'s bits. A group of four with an entry outside the
//! common range (`|x| >= 708.39`, NaN, infinities) takes the scalar
//! function for all four.

/// `exp(x)` of every entry of `v`, in place: `libm::exp`'s bits.
pub(crate) fn exp_in_place(v: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected at runtime.
        unsafe { avx2::exp_in_place(v) };
        return;
    }
    exp_in_place_scalar(v);
}

/// The portable path (and the reference of the AVX2 one).
fn exp_in_place_scalar(v: &mut [f64]) {
    for x in v {
        *x = libm::exp(*x);
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! `libm`'s `exp` (the FreeBSD/musl algorithm of libm 0.2) on four lanes.

    use std::arch::x86_64::*;

    // The scalar code's constants, by their bits.
    const LN2HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    const INVLN2: f64 = f64::from_bits(0x3ff7_1547_652b_82fe);
    const P1: f64 = f64::from_bits(0x3fc5_5555_5555_553e);
    const P2: f64 = f64::from_bits(0xbf66_c16c_16be_bd93);
    const P3: f64 = f64::from_bits(0x3f11_566a_af25_de2c);
    const P4: f64 = f64::from_bits(0xbebb_bd41_c5d2_6bf1);
    const P5: f64 = f64::from_bits(0x3e66_3769_72be_a4d0);

    /// High words of `|x|` at the range limits of the scalar code.
    const HX_SPECIAL: i64 = 0x4086_232b; // |x| >= 708.39...: overflow, underflow, NaN
    const HX_WIDE: i64 = 0x3ff0_a2b2; // |x| >= 1.5 ln 2: k from the rounding
    const HX_HALF: i64 = 0x3fd6_2e42; // |x| > 0.5 ln 2: k = +-1 below HX_WIDE
    const HX_TINY: i64 = 0x3e30_0000; // |x| <= 2^-28: 1 + x

    /// See the module docs. Safety: the CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn exp_in_place(v: &mut [f64]) {
        let n4 = v.len() / 4 * 4;
        for q in (0..n4).step_by(4) {
            // SAFETY: q + 4 <= v.len().
            let x = unsafe { _mm256_loadu_pd(v.as_ptr().add(q)) };
            match exp4(x) {
                Some(y) => unsafe { _mm256_storeu_pd(v.as_mut_ptr().add(q), y) },
                None => super::exp_in_place_scalar(&mut v[q..q + 4]),
            }
        }
        super::exp_in_place_scalar(&mut v[n4..]);
    }

    /// The four exponentials, or `None` when a lane is outside the common
    /// range (the caller then takes the scalar function).
    #[target_feature(enable = "avx2")]
    fn exp4(x: __m256d) -> Option<__m256d> {
        let bits = _mm256_castpd_si256(x);
        let hx = _mm256_and_si256(
            _mm256_srli_epi64::<32>(bits),
            _mm256_set1_epi64x(0x7fff_ffff),
        );
        let above = |limit: i64| _mm256_cmpgt_epi64(hx, _mm256_set1_epi64x(limit));
        if _mm256_movemask_pd(_mm256_castsi256_pd(above(HX_SPECIAL - 1))) != 0 {
            return None;
        }
        let negative = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_setzero_si256(), bits));
        let (wide, half, not_tiny) = (above(HX_WIDE - 1), above(HX_HALF), above(HX_TINY));
        // k: the rounded x / ln 2 (truncated after adding +-0.5), +-1, or 0.
        let half_signed = _mm256_blendv_pd(_mm256_set1_pd(0.5), _mm256_set1_pd(-0.5), negative);
        let rounded = _mm256_cvttpd_epi32(_mm256_add_pd(
            _mm256_mul_pd(_mm256_set1_pd(INVLN2), x),
            half_signed,
        ));
        let unit = _mm256_castpd_si256(_mm256_blendv_pd(
            _mm256_castsi256_pd(_mm256_set1_epi64x(1)),
            _mm256_castsi256_pd(_mm256_set1_epi64x(-1)),
            negative,
        ));
        let k = _mm256_and_si256(
            half,
            _mm256_blendv_epi8(unit, _mm256_cvtepi32_epi64(rounded), wide),
        );
        let kf = _mm256_cvtepi32_pd(_mm256_castsi256_si128(_mm256_permutevar8x32_epi32(
            k,
            _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6),
        )));
        // k = 0 gives hi = x, lo = 0 and r = x exactly, as the scalar code.
        let hi = _mm256_sub_pd(x, _mm256_mul_pd(kf, _mm256_set1_pd(LN2HI)));
        let lo = _mm256_mul_pd(kf, _mm256_set1_pd(LN2LO));
        let r = _mm256_sub_pd(hi, lo);
        let rr = _mm256_mul_pd(r, r);
        let mut poly = _mm256_set1_pd(P5);
        for p in [P4, P3, P2, P1] {
            poly = _mm256_add_pd(_mm256_set1_pd(p), _mm256_mul_pd(rr, poly));
        }
        let c = _mm256_sub_pd(r, _mm256_mul_pd(rr, poly));
        let one = _mm256_set1_pd(1.0);
        let ratio = _mm256_div_pd(_mm256_mul_pd(r, c), _mm256_sub_pd(_mm256_set1_pd(2.0), c));
        let y = _mm256_add_pd(one, _mm256_add_pd(_mm256_sub_pd(ratio, lo), hi));
        // 2^k (|k| <= 1022 below HX_SPECIAL, a normal number); 2^0 = 1.
        let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(
            k,
            _mm256_set1_epi64x(1023),
        )));
        let scaled = _mm256_mul_pd(y, scale);
        Some(_mm256_blendv_pd(
            _mm256_add_pd(one, x),
            scaled,
            _mm256_castsi256_pd(not_tiny),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{rng_from_seed, uniform};

    fn check(xs: &[f64]) {
        let mut got = xs.to_vec();
        exp_in_place(&mut got);
        for (&x, &g) in xs.iter().zip(&got) {
            let want = libm::exp(x);
            assert!(
                g.to_bits() == want.to_bits() || (g.is_nan() && want.is_nan()),
                "exp({x:e}) = {g:e}, libm gives {want:e}"
            );
        }
    }

    /// Every range of the scalar code and its limits, on every lane.
    #[test]
    fn matches_libm_at_every_range_limit() {
        let hx = |h: u64| f64::from_bits(h << 32);
        let mut xs = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN,
            -1.0e6,
            708.39,
            -708.39,
            709.78,
            709.79,
            -745.13,
            -745.14,
            std::f64::consts::LN_2,
            0.5 * std::f64::consts::LN_2,
            1.5 * std::f64::consts::LN_2,
        ];
        for h in [0x4086_232b_u64, 0x3ff0_a2b2, 0x3fd6_2e42, 0x3e30_0000] {
            for d in [-1i64, 0, 1] {
                let b = (h as i64 + d) as u64;
                for lo in [0u64, 1, 0xffff_ffff] {
                    let x = f64::from_bits(hx(b).to_bits() | lo);
                    xs.extend([x, -x]);
                }
            }
        }
        // Each value on each of the four lanes, beside ordinary values.
        let mut all = Vec::new();
        for &x in &xs {
            for lane in 0..4 {
                let mut group = [0.25, -3.0, 17.5, -40.0];
                group[lane] = x;
                all.extend(group);
            }
        }
        all.push(2.5); // a tail entry
        check(&all);
    }

    /// Random arguments over the whole common range and beyond.
    #[test]
    fn matches_libm_on_random_arguments() {
        let mut rng = rng_from_seed(7);
        let mut xs = Vec::new();
        for scale in [1e-9, 1e-3, 0.3, 1.0, 5.0, 50.0, 300.0, 710.0, 800.0] {
            for _ in 0..40_000 {
                xs.push((2.0 * uniform(&mut rng) - 1.0) * scale);
            }
        }
        check(&xs);
    }
}
