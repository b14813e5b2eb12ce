//! One wall edge against a run of beams: the inner loop of the scan caster.
//!
//! Each beam whose best return so far lies beyond `lower` is intersected
//! with the edge exactly (front faces only, glass only near normal
//! incidence), and its best return lowered to the hit. Where the CPU has
//! AVX2, four beams go at a time with the scalar code's f64 operations in
//! its order and no fused multiply-adds, so every beam gets the scalar
//! code's bits; the last beams of a run take the scalar code.

use super::{Edge, ray_edge};
use rapier2d::glamx::DVec2;

/// Lowers `best[i]` to the distance (metres) at which beam `i` (origin
/// `origins[i]`, unit direction `dirs[i]`, `map` frame) hits `e`, for every
/// beam that hits it nearer than `best[i]` and whose `best[i]` exceeds
/// `lower`. The three slices have the same length.
#[inline]
pub(super) fn lower_to_edge(
    e: &Edge,
    lower: f64,
    origins: &[DVec2],
    dirs: &[DVec2],
    best: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        unsafe { avx2::lower_to_edge(e, lower, origins, dirs, best) };
        return;
    }
    lower_to_edge_scalar(e, lower, origins, dirs, best);
}

/// The portable path, and the reference of the AVX2 one.
fn lower_to_edge_scalar(e: &Edge, lower: f64, origins: &[DVec2], dirs: &[DVec2], best: &mut [f64]) {
    for ((o, d), b) in origins.iter().zip(dirs).zip(best) {
        if *b > lower
            && let Some(t) = ray_edge(*o, *d, e)
            && t < *b
            && e.returns(*d)
        {
            *b = t;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{DVec2, Edge, lower_to_edge_scalar};
    use crate::geometry::GLASS_MIN_COS;
    use std::arch::x86_64::*;

    // `DVec2` is `repr(C)` { x, y }: two beams' vectors are four f64.
    const _: () = assert!(size_of::<DVec2>() == 2 * size_of::<f64>());

    /// See [`super::lower_to_edge`]. Lanes hold beams 0, 2, 1, 3 of a
    /// group (the order the x and y of two-beam loads unpack to). Safety:
    /// the CPU must have AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn lower_to_edge(
        e: &Edge,
        lower: f64,
        origins: &[DVec2],
        dirs: &[DVec2],
        best: &mut [f64],
    ) {
        let n = best.len().min(origins.len()).min(dirs.len());
        let n4 = n / 4 * 4;
        let k = EdgeLanes::new(e, lower);
        for q in (0..n4).step_by(4) {
            // SAFETY: q + 4 <= n, the length of every slice.
            unsafe {
                let (ox, oy) = xy_lanes(origins.as_ptr().add(q));
                let (dx, dy) = xy_lanes(dirs.as_ptr().add(q));
                // Beams 0, 1, 2, 3 to lanes 0, 2, 1, 3, and back.
                let b =
                    _mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_loadu_pd(best.as_ptr().add(q)));
                let b = k.lowered(b, ox, oy, dx, dy);
                _mm256_storeu_pd(
                    best.as_mut_ptr().add(q),
                    _mm256_permute4x64_pd::<0b11_01_10_00>(b),
                );
            }
        }
        lower_to_edge_scalar(e, lower, &origins[n4..n], &dirs[n4..n], &mut best[n4..n]);
    }

    /// The x and y of the four vectors at `p`, in lanes 0, 2, 1, 3.
    /// Safety: `p` must point to four readable vectors.
    #[inline]
    #[target_feature(enable = "avx2")]
    unsafe fn xy_lanes(p: *const DVec2) -> (__m256d, __m256d) {
        let p = p.cast::<f64>();
        // SAFETY: eight f64 from `p` are readable.
        let (v01, v23) = unsafe { (_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))) };
        (_mm256_unpacklo_pd(v01, v23), _mm256_unpackhi_pd(v01, v23))
    }

    /// An edge's terms broadcast to four lanes.
    struct EdgeLanes {
        lower: __m256d,
        ax: __m256d,
        ay: __m256d,
        nx: __m256d,
        ny: __m256d,
        abx: __m256d,
        aby: __m256d,
        glass: bool,
    }

    impl EdgeLanes {
        #[inline]
        #[target_feature(enable = "avx2")]
        fn new(e: &Edge, lower: f64) -> Self {
            let ab = e.b - e.a;
            EdgeLanes {
                lower: _mm256_set1_pd(lower),
                ax: _mm256_set1_pd(e.a.x),
                ay: _mm256_set1_pd(e.a.y),
                nx: _mm256_set1_pd(e.n.x),
                ny: _mm256_set1_pd(e.n.y),
                abx: _mm256_set1_pd(ab.x),
                aby: _mm256_set1_pd(ab.y),
                glass: e.glass,
            }
        }

        /// The best returns `b` of four beams, lowered where the scalar
        /// code lowers them: `ray_edge`'s tests and quotients, then the
        /// `t < b` and glass tests.
        #[inline]
        #[target_feature(enable = "avx2")]
        fn lowered(
            &self,
            b: __m256d,
            ox: __m256d,
            oy: __m256d,
            dx: __m256d,
            dy: __m256d,
        ) -> __m256d {
            let dot = |x, y| _mm256_add_pd(_mm256_mul_pd(x, self.nx), _mm256_mul_pd(y, self.ny));
            let cross =
                |ax, ay, bx, by| _mm256_sub_pd(_mm256_mul_pd(ax, by), _mm256_mul_pd(ay, bx));
            let and = _mm256_and_pd;
            // `best > lower`.
            let mut ok = _mm256_cmp_pd::<_CMP_GT_OQ>(b, self.lower);
            // A front face, from in front of its line: not `d.n >= 0`, not
            // `(o - a).n < 0`.
            let dn = dot(dx, dy);
            let on = dot(_mm256_sub_pd(ox, self.ax), _mm256_sub_pd(oy, self.ay));
            ok = and(ok, _mm256_cmp_pd::<_CMP_NGE_UQ>(dn, _mm256_setzero_pd()));
            ok = and(ok, _mm256_cmp_pd::<_CMP_NLT_UQ>(on, _mm256_setzero_pd()));
            let denom = cross(dx, dy, self.abx, self.aby);
            ok = and(ok, _mm256_cmp_pd::<_CMP_NEQ_UQ>(denom, _mm256_setzero_pd()));
            let (aox, aoy) = (_mm256_sub_pd(self.ax, ox), _mm256_sub_pd(self.ay, oy));
            let t = _mm256_div_pd(cross(aox, aoy, self.abx, self.aby), denom);
            let s = _mm256_div_pd(cross(aox, aoy, dx, dy), denom);
            ok = and(ok, _mm256_cmp_pd::<_CMP_GE_OQ>(t, _mm256_setzero_pd()));
            ok = and(ok, _mm256_cmp_pd::<_CMP_GE_OQ>(s, _mm256_setzero_pd()));
            ok = and(ok, _mm256_cmp_pd::<_CMP_LE_OQ>(s, _mm256_set1_pd(1.0)));
            ok = and(ok, _mm256_cmp_pd::<_CMP_LT_OQ>(t, b));
            if self.glass {
                // `-d.n >= GLASS_MIN_COS`.
                let neg = _mm256_xor_pd(dn, _mm256_set1_pd(-0.0));
                ok = and(
                    ok,
                    _mm256_cmp_pd::<_CMP_GE_OQ>(neg, _mm256_set1_pd(GLASS_MIN_COS)),
                );
            }
            _mm256_blendv_pd(b, t, ok)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// Random edges (opaque and glass) against random runs of beams, with
    /// the degenerate cases mixed in (beams along the edge, from behind it,
    /// through an end point, best returns already nearer or infinite): the
    /// dispatched path gives the scalar path's bits.
    #[test]
    fn the_dispatched_path_matches_the_scalar_one() {
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        let mut u =
            |lo: f64, hi: f64| lo + (hi - lo) * (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let mut lowered = 0;
        for case in 0..400 {
            let a = DVec2::new(u(-3.0, 3.0), u(-3.0, 3.0));
            let b = if case % 7 == 0 {
                a
            } else {
                DVec2::new(u(-3.0, 3.0), u(-3.0, 3.0))
            };
            let len = (b - a).length();
            let n = if len > 0.0 {
                DVec2::new((b - a).y, -(b - a).x) / len
            } else {
                DVec2::ZERO
            };
            let e = Edge {
                a,
                b,
                n,
                glass: case % 3 == 0,
            };
            let beams = 1 + case % 23;
            let mut origins = Vec::new();
            let mut dirs = Vec::new();
            let mut best = Vec::new();
            for k in 0..beams {
                let o = DVec2::new(u(-4.0, 4.0), u(-4.0, 4.0));
                let target = match k % 5 {
                    0 => a,
                    1 => a + (b - a) * u(0.0, 1.0),
                    2 => o + (b - a),
                    _ => DVec2::new(u(-4.0, 4.0), u(-4.0, 4.0)),
                };
                let d = (target - o).normalize_or(DVec2::X);
                origins.push(o);
                dirs.push(d);
                best.push(match k % 4 {
                    0 => f64::INFINITY,
                    1 => u(0.0, 2.0),
                    _ => 30.0,
                });
            }
            let lower = if case % 5 == 0 { 1.0 } else { 0.0 };
            let mut want = best.clone();
            lower_to_edge_scalar(&e, lower, &origins, &dirs, &mut want);
            let mut got = best.clone();
            lower_to_edge(&e, lower, &origins, &dirs, &mut got);
            for i in 0..beams {
                assert_eq!(got[i].to_bits(), want[i].to_bits(), "case {case}, beam {i}");
            }
            lowered += want.iter().zip(&best).filter(|(w, b)| w != b).count();
        }
        // Enough beams hit to exercise the lowering itself.
        assert!(lowered > 300, "{lowered} beams lowered");
    }
}
