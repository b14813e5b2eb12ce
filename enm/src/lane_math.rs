//! `exp` and `ln(1 + x)` on lanes of f32 that give, lane by lane, the same
//! bits as the scalar `libm::expf` and `libm::log1pf` the rest of the crate
//! calls, for every input (NaN where they give NaN).
//!
//! The scalar functions reduce the argument, evaluate a short rational
//! approximation and rescale, choosing a route by the argument's range. Here
//! every lane computes each route with the same exactly rounded f32
//! operations in the same order (add, subtract, multiply, divide; no fused
//! multiply-add, as Rust does not contract the scalar code either), and a
//! select keeps the route the scalar code would have taken. A loop without
//! branches over the lanes is what the compiler turns into vector code. The
//! tests compare every lane with the scalar functions at every route
//! threshold and over a sweep of the f32 bit patterns; an ignored test
//! compares all 2^32 of them.

/// `ln 2` in two parts for the reduction of `exp`; `k * EXP_LN2_HI` is
/// exact for the `k` that occur.
const EXP_LN2_HI: f32 = f32::from_bits(0x3f31_7200);
const EXP_LN2_LO: f32 = f32::from_bits(0x35bf_be8e);
const EXP_INV_LN2: f32 = f32::from_bits(0x3fb8_aa3b);
/// The rational approximation's coefficients on `|r| <= ln 2 / 2`.
const EXP_P1: f32 = f32::from_bits(0x3e2a_aa8f);
const EXP_P2: f32 = f32::from_bits(0xbb35_5215);

/// `ln 2` in two parts for `ln(1 + x)`.
const LOG_LN2_HI: f32 = f32::from_bits(0x3f31_7180);
const LOG_LN2_LO: f32 = f32::from_bits(0x3717_f7d1);
/// The series coefficients in `s^2` of `ln((1 + s) / (1 - s))`.
const LG1: f32 = f32::from_bits(0x3f2a_aaaa);
const LG2: f32 = f32::from_bits(0x3ecc_ce13);
const LG3: f32 = f32::from_bits(0x3e91_e9ee);
const LG4: f32 = f32::from_bits(0x3e78_9e26);

/// `2^e` for an integer-valued `e` in `-126 ..= 127` (a normal f32). Adding
/// `2^23` puts the integer `e + 127` into the low mantissa bits exactly.
#[inline(always)]
fn pow2(e: f32) -> f32 {
    let biased = (e + (127.0 + 8_388_608.0)).to_bits() & 0x007f_ffff;
    f32::from_bits(biased << 23)
}

/// `a` where `c`, else `b`: a select the compiler can keep branch-free (both
/// values are computed anyway).
#[inline(always)]
fn pick(c: bool, a: f32, b: f32) -> f32 {
    let m = (c as u32).wrapping_neg();
    f32::from_bits((a.to_bits() & m) | (b.to_bits() & !m))
}

/// `f` on every lane, as a loop the compiler vectorizes when `f` is
/// branch-free and inlined (`array::map` was left as calls).
#[inline(always)]
fn per_lane<const N: usize>(x: [f32; N], f: impl Fn(f32) -> f32) -> [f32; N] {
    let mut out = [0.0f32; N];
    for l in 0..N {
        out[l] = f(x[l]);
    }
    out
}

/// `e^x` lane by lane, bit-identical to `libm::expf`.
#[inline(always)]
pub(crate) fn exp_lanes<const N: usize>(x: [f32; N]) -> [f32; N] {
    per_lane(x, exp_lane)
}

/// One lane of [`exp_lanes`]: every route computed, one selected.
#[inline(always)]
fn exp_lane(x: f32) -> f32 {
    let bits = x.to_bits();
    let negative = bits >> 31 != 0;
    let hx = bits & 0x7fff_ffff;
    // Reduction x = k ln 2 + r: k is x / ln 2 rounded half away from zero
    // beyond 1.5 ln 2, +-1 between 0.5 ln 2 and 1.5 ln 2, 0 below. The
    // scalar code truncates to an integer; `trunc` gives the same value as
    // a float, and the out-of-range lanes it may leave are not selected.
    let half = pick(negative, -0.5, 0.5);
    let k_far = (EXP_INV_LN2 * x + half).trunc();
    let k_mid = pick(hx > 0x3f85_1592, k_far, pick(negative, -1.0, 1.0));
    let reduced = hx > 0x3eb1_7218;
    let hi = pick(reduced, x - k_mid * EXP_LN2_HI, x);
    let lo = pick(reduced, k_mid * EXP_LN2_LO, 0.0);
    let r = pick(reduced, hi - lo, x);
    let k = pick(reduced, k_mid, 0.0);
    let rr = r * r;
    let c = r - rr * (EXP_P1 + rr * EXP_P2);
    let y = 1.0 + (r * c / (2.0 - c) - lo + hi);
    // y * 2^k, in two steps where 2^k is not a normal f32 (k = 128, or
    // k < -126 down to -150), as the scalar scaling does. Lanes whose k is
    // out of range (NaN, inf, huge) are replaced below.
    let (high, low) = (k > 127.0, k < -126.0);
    let pre = pick(high, pow2(127.0), pick(low, pow2(-102.0), 1.0));
    let e = pick(high, k - 127.0, pick(low, k + 102.0, k));
    let scaled = (y * pre) * pow2(e.clamp(-126.0, 127.0));
    let mut out = pick(hx <= 0x3900_0000, 1.0 + x, scaled);
    out = pick(hx >= 0x42cf_f1b5 && negative, 0.0, out);
    out = pick(hx >= 0x42b1_7218 && !negative, x * pow2(127.0), out);
    pick(hx > 0x7f80_0000, x, out)
}

/// `ln(1 + x)` lane by lane, bit-identical to `libm::log1pf` wherever that
/// is a number (NaN where it is NaN).
#[inline(always)]
pub(crate) fn ln_1p_lanes<const N: usize>(x: [f32; N]) -> [f32; N] {
    per_lane(x, ln_1p_lane)
}

/// One lane of [`ln_1p_lanes`].
#[inline(always)]
fn ln_1p_lane(x: f32) -> f32 {
    let ix = x.to_bits();
    let negative = ix >> 31 != 0;
    // Near zero (-0.2929 <= x < 0.4142) the series runs on x itself (k = 0);
    // elsewhere on u = 1 + x = 2^k m with m in [sqrt(2)/2, sqrt(2)), plus a
    // correction c for what rounding 1 + x lost.
    let direct = ix < 0x3ed4_13d0 || (negative && ix <= 0xbe95_f619);
    let u = 1.0 + x;
    let iu = u.to_bits().wrapping_add(0x3f80_0000 - 0x3f35_04f3);
    let ku = (iu >> 23) as i32 - 0x7f;
    let lost = pick(ku >= 2, 1.0 - (u - x), x - (u - 1.0));
    let cu = pick(ku < 25, lost / u, 0.0);
    let fu = f32::from_bits((iu & 0x007f_ffff) + 0x3f35_04f3) - 1.0;
    let dk = pick(direct, 0.0, ku as f32);
    let c = pick(direct, 0.0, cu);
    let f = pick(direct, x, fu);
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * LG4);
    let t2 = z * (LG1 + w * LG3);
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    let series = s * (hfsq + r) + (dk * LOG_LN2_LO + c) - hfsq + f + dk * LOG_LN2_HI;
    // |x| < 2^-24, +inf and NaN without the sign bit: x itself; x <= -1 (and
    // NaN with the sign bit): -inf at -1, NaN below.
    let mut out = pick((ix << 1) < (0x3380_0000 << 1), x, series);
    out = pick(ix >= 0x7f80_0000 && !negative, x, out);
    let below = pick(x == -1.0, f32::NEG_INFINITY, f32::NAN);
    pick(ix >= 0xbf80_0000, below, out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lane::simd_dispatch;

    #[inline(always)]
    fn exp8(x: [f32; 8]) -> [f32; 8] {
        exp_lanes(x)
    }
    #[inline(always)]
    fn ln_1p8(x: [f32; 8]) -> [f32; 8] {
        ln_1p_lanes(x)
    }
    simd_dispatch!(
        /// [`exp_lanes`] compiled for AVX2 where the CPU has it.
        fn exp8_dispatched(x: [f32; 8]) -> [f32; 8] => exp8
    );
    simd_dispatch!(
        /// [`ln_1p_lanes`] compiled for AVX2 where the CPU has it.
        fn ln_1p8_dispatched(x: [f32; 8]) -> [f32; 8] => ln_1p8
    );

    /// Every `stride`-th f32 bit pattern from `start`, in lanes of 8.
    fn sweep(start: u32, stride: u32, mut check: impl FnMut(&[f32; 8])) {
        let mut lanes = [0.0f32; 8];
        let mut n = 0;
        let mut b = start as u64;
        while b <= u32::MAX as u64 {
            lanes[n] = f32::from_bits(b as u32);
            n += 1;
            if n == 8 {
                check(&lanes);
                n = 0;
            }
            b += stride as u64;
        }
    }

    fn same(lane: f32, scalar: f32) -> bool {
        lane.to_bits() == scalar.to_bits() || (lane.is_nan() && scalar.is_nan())
    }

    /// Inputs at and around every threshold the routes switch on.
    fn edges() -> Vec<f32> {
        let mut v = vec![
            0.0,
            -0.0,
            1.0,
            -1.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        for b in [
            0x3900_0000u32,
            0x3eb1_7218,
            0x3f85_1592,
            0x42ae_ac50,
            0x42b1_7218,
            0x42cf_f1b5,
            0x3380_0000,
            0x3ed4_13d0,
            0x3e95_f619,
            0x3f80_0000,
            0x7f7f_ffff,
            0x0000_0001,
            0x0080_0000,
        ] {
            for d in -3i64..=3 {
                let c = (b as i64 + d).clamp(0, 0x7fff_ffff) as u32;
                v.push(f32::from_bits(c));
                v.push(-f32::from_bits(c));
            }
        }
        v
    }

    fn check_all(lanes_fn: fn([f32; 8]) -> [f32; 8], scalar: fn(f32) -> f32, name: &str) {
        let mut bad = Vec::new();
        let mut check = |x: &[f32; 8]| {
            let got = lanes_fn(*x);
            for l in 0..8 {
                if !same(got[l], scalar(x[l])) && bad.len() < 8 {
                    bad.push((x[l], got[l], scalar(x[l])));
                }
            }
        };
        for c in edges().chunks(8) {
            let mut x = [0.5f32; 8];
            x[..c.len()].copy_from_slice(c);
            check(&x);
        }
        // 2^32 / 997 patterns: every sign, exponent and route.
        sweep(11, 997, &mut check);
        assert!(bad.is_empty(), "{name}: (x, lanes, scalar) {bad:?}");
    }

    /// The portable build and, where the CPU has it, the AVX2 build.
    #[test]
    fn lane_exp_gives_the_scalar_bits() {
        check_all(exp8, libm::expf, "exp");
        check_all(exp8_dispatched, libm::expf, "exp, dispatched");
    }

    #[test]
    fn lane_ln_1p_gives_the_scalar_bits() {
        check_all(ln_1p8, libm::log1pf, "ln_1p");
        check_all(ln_1p8_dispatched, libm::log1pf, "ln_1p, dispatched");
    }

    /// The kernel's input range, densely: `exp(-|z|)` for every logit
    /// magnitude up to 104 (beyond it the result is 0) and `ln(1 + e)` for
    /// `e` in `[0, 1]`, every 31st f32 bit pattern there.
    #[test]
    fn the_loss_range_gives_the_scalar_bits() {
        let mut bad = Vec::new();
        for (top, f) in [
            (0x42d0_0000u32, (|v: f32| -v) as fn(f32) -> f32),
            (0x3f80_0000, |v: f32| v),
        ] {
            let mut x = [0.0f32; 8];
            for b in (0..=top).step_by(31 * 8) {
                for (l, v) in x.iter_mut().enumerate() {
                    *v = f(f32::from_bits((b + 31 * l as u32).min(top)));
                }
                let (e, lp) = (exp8_dispatched(x), ln_1p8_dispatched(x));
                for l in 0..8 {
                    if !same(e[l], libm::expf(x[l])) || !same(lp[l], libm::log1pf(x[l])) {
                        bad.push(x[l]);
                    }
                }
            }
        }
        assert!(
            bad.is_empty(),
            "{} inputs differ, e.g. {:?}",
            bad.len(),
            &bad[..bad.len().min(8)]
        );
    }

    /// Every f32 bit pattern (2^32 of each function; about a minute on two
    /// cores): `cargo test --release -p enm -- --ignored every_pattern`.
    #[test]
    #[ignore]
    fn every_pattern_gives_the_scalar_bits() {
        use rayon::prelude::*;
        let bad: usize = (0u32..1 << 16)
            .into_par_iter()
            .map(|hi| {
                let mut bad = 0;
                for lo in (0u32..1 << 16).step_by(8) {
                    let x: [f32; 8] =
                        std::array::from_fn(|l| f32::from_bits(hi << 16 | (lo + l as u32)));
                    let (e, lp) = (exp8_dispatched(x), ln_1p8_dispatched(x));
                    for l in 0..8 {
                        bad += usize::from(!same(e[l], libm::expf(x[l])));
                        bad += usize::from(!same(lp[l], libm::log1pf(x[l])));
                    }
                }
                bad
            })
            .sum();
        assert_eq!(bad, 0);
    }
}
