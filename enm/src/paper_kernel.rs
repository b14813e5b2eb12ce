//! Specialized query kernel for the paper's network sizes (D = 4, SDF
//! 3 x 4 + head, PSDF 3 x 22 + head, L = 4 PE bands), with every size a
//! compile-time constant so the small matrix products are fully unrolled and
//! register-blocked.
//!
//! Two things differ from the generic kernel:
//! - The first PSDF layer's direction part `b + W_d PE(a)` depends only on the
//!   map-frame ray angle `a`. It is precomputed (in f64) as a piecewise cubic
//!   over `[-pi, pi)`: per interval, the Hermite cubic through the exact values
//!   and exact derivatives at both ends, stored as monomial coefficients and
//!   evaluated by Horner's rule. The number of intervals is doubled until the
//!   measured error (against f64, at interior points) is below
//!   [`DIR_TABLE_TOL`]. This replaces 396 multiply-adds and 9 sin/cos per
//!   query by 72 lane multiply-adds (24 neurons x 3 Horner steps).
//! - Queries are processed in groups of [`GROUP`]: 6 vectors of 8 lanes with
//!   AVX2 (and in the portable build), 3 vectors of 16 lanes with AVX-512.
//!   The 22 x 22 layers compute 2 outputs x all vectors per pass (12
//!   independent accumulators with AVX2, enough to hide the FMA latency).
//! - The 22 x 22 layers skip inputs that are zero (after the ReLU) in every
//!   query of the group, which is exact (see `dense22`); how often that
//!   happens depends on the trained network.
//!
//! Only exactly rounded operations are used, in a fixed order, and each lane
//! holds one query, so the AVX-512, AVX2 and portable builds give identical
//! bits, and a query's result depends neither on the lane layout nor on the
//! other queries of its group.

use crate::lane::{F32s, Lane, isa};
use crate::net::{NetShape, Network, positional_encoding};
use std::f64::consts::{PI, TAU};

/// Features per corner.
pub(crate) const D: usize = 4;
/// SDF hidden width.
pub(crate) const W: usize = 4;
/// SDF hidden layers.
pub(crate) const NS: usize = 3;
/// PSDF hidden width.
pub(crate) const P: usize = 22;
/// Positional-encoding length (2 + 4 L, L = 4).
pub(crate) const PE: usize = 18;
/// PSDF width padded to a multiple of 8.
const PP: usize = 24;
/// Queries per group: 6 vectors of 8 lanes (AVX2), or 3 of 16 (AVX-512).
pub const GROUP: usize = 48;
/// Largest error (absolute, metres of pre-activation, relative to
/// `max(1, max |b + W_d PE|)`) accepted for the direction table.
pub const DIR_TABLE_TOL: f64 = 1.5e-7;
/// 2^52: the f64 whose unit in the last place is 1.
const TWO_POW_52: f64 = 4_503_599_627_370_496.0;
/// Fewest and most intervals of the direction table.
const MIN_INTERVALS: usize = 256;
const MAX_INTERVALS: usize = 8192;

/// The paper shape, for which this kernel is used.
pub fn is_paper_shape(s: &NetShape) -> bool {
    s.feature_dim == D
        && s.sdf_width == W
        && s.sdf_layers == NS
        && s.psdf_width == P
        && s.psdf_layers == 3
        && s.pe_bands == 4
}

/// Weights of a paper-size network in fixed-size arrays, plus the direction
/// table.
#[derive(Clone)]
pub struct PaperNet {
    ln_eps: f32,
    sdf_w: [[[f32; W]; W]; NS],
    sdf_b: [[f32; W]; NS],
    sdf_hw: [f32; W],
    sdf_hb: f32,
    /// Embedding part of the first PSDF layer, `[out][in]`.
    we: [[f32; W]; P],
    /// PSDF layers 2 and 3, `[layer][out][in]`.
    pw: [[[f32; P]; P]; 2],
    pb: [[f32; P]; 2],
    phw: [f32; P],
    phb: f32,
    /// Direction table: per interval, Horner coefficients c0..c3 (padded to
    /// 24 neurons) in the local coordinate `t` in [0, 1).
    table: Vec<[[f32; PP]; 4]>,
    /// Measured error of the table (see [`DIR_TABLE_TOL`]).
    table_err: f64,
}

impl std::fmt::Debug for PaperNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PaperNet")
            .field("table_intervals", &self.table.len())
            .field("table_err", &self.table_err)
            .finish_non_exhaustive()
    }
}

/// `b + W_d PE(a)` and its derivative with respect to `a`, in f64.
fn direction_part(net: &Network<f64>, a: f64, val: &mut [f64; P], der: &mut [f64; P]) {
    let mut pe = [0.0f64; PE];
    positional_encoding(a, 4, &mut pe);
    // d PE / d a, same layout.
    let (c, s) = (libm::cos(a), libm::sin(a));
    let mut dpe = [0.0f64; PE];
    dpe[0] = -s;
    dpe[1] = c;
    let mut fr = 1.0;
    for k in 0..4 {
        let b = 2 + 4 * k;
        // d/da sin(f cos a) = -f sin a cos(f cos a), etc.
        dpe[b] = -fr * s * libm::cos(fr * c);
        dpe[b + 1] = fr * c * libm::cos(fr * s);
        dpe[b + 2] = fr * s * libm::sin(fr * c);
        dpe[b + 3] = -fr * c * libm::sin(fr * s);
        fr *= 2.0;
    }
    let l0 = &net.psdf[0];
    for o in 0..P {
        let row = &l0.w[o * (W + PE)..(o + 1) * (W + PE)];
        let (mut v, mut d) = (l0.b[o], 0.0);
        for k in 0..PE {
            v += row[W + k] * pe[k];
            d += row[W + k] * dpe[k];
        }
        val[o] = v;
        der[o] = d;
    }
}

/// Horner evaluation of one table row at local coordinate `t` (the same
/// operations as the kernel).
#[inline(always)]
fn horner(row: &[[f32; PP]; 4], t: f32, out: &mut [f32; PP]) {
    for o in 0..PP {
        let mut acc = row[3][o];
        acc = acc.mul_add(t, row[2][o]);
        acc = acc.mul_add(t, row[1][o]);
        out[o] = acc.mul_add(t, row[0][o]);
    }
}

fn build_table(net: &Network<f64>, n: usize) -> (Vec<[[f32; PP]; 4]>, f64) {
    let h = TAU / n as f64;
    let mut nodes = Vec::with_capacity(n + 1);
    for j in 0..=n {
        let mut v = [0.0; P];
        let mut d = [0.0; P];
        direction_part(net, -PI + j as f64 * h, &mut v, &mut d);
        nodes.push((v, d));
    }
    let mut table = Vec::with_capacity(n);
    for j in 0..n {
        let ((v0, d0), (v1, d1)) = (&nodes[j], &nodes[j + 1]);
        let mut row = [[0.0f32; PP]; 4];
        for o in 0..P {
            let (p0, m0, p1, m1) = (v0[o], h * d0[o], v1[o], h * d1[o]);
            row[0][o] = p0 as f32;
            row[1][o] = m0 as f32;
            row[2][o] = (-3.0 * p0 - 2.0 * m0 + 3.0 * p1 - m1) as f32;
            row[3][o] = (2.0 * p0 + m0 - 2.0 * p1 + m1) as f32;
        }
        table.push(row);
    }
    // Measured error at interior points, relative to max(1, max |value|).
    let mut err = 0.0f64;
    let mut scale = 1.0f64;
    let mut out = [0.0f32; PP];
    let (mut v, mut d) = ([0.0; P], [0.0; P]);
    for (j, row) in table.iter().enumerate() {
        for t in [0.125, 0.375, 0.5, 0.625, 0.875] {
            direction_part(net, -PI + (j as f64 + t) * h, &mut v, &mut d);
            horner(row, t as f32, &mut out);
            for o in 0..P {
                err = err.max((out[o] as f64 - v[o]).abs());
                scale = scale.max(v[o].abs());
            }
        }
    }
    (table, err / scale)
}

impl PaperNet {
    /// Builds the kernel's data for a paper-size network (`None` for other
    /// shapes).
    pub fn new(net: &Network<f32>) -> Option<PaperNet> {
        if !is_paper_shape(&net.shape) {
            return None;
        }
        let mut sdf_w = [[[0.0; W]; W]; NS];
        let mut sdf_b = [[0.0; W]; NS];
        for k in 0..NS {
            for o in 0..W {
                sdf_b[k][o] = net.sdf[k].b[o];
                for i in 0..W {
                    sdf_w[k][o][i] = net.sdf[k].w[o * W + i];
                }
            }
        }
        let mut sdf_hw = [0.0; W];
        sdf_hw.copy_from_slice(&net.sdf_head.w);
        let mut we = [[0.0; W]; P];
        for o in 0..P {
            for i in 0..W {
                we[o][i] = net.psdf[0].w[o * (W + PE) + i];
            }
        }
        let mut pw = [[[0.0; P]; P]; 2];
        let mut pb = [[0.0; P]; 2];
        for k in 0..2 {
            for o in 0..P {
                pb[k][o] = net.psdf[k + 1].b[o];
                for i in 0..P {
                    pw[k][o][i] = net.psdf[k + 1].w[o * P + i];
                }
            }
        }
        let mut phw = [0.0; P];
        phw.copy_from_slice(&net.psdf_head.w);
        if pw.iter().flatten().flatten().any(|w| !w.is_finite()) {
            // Skipping zero inputs needs finite weights (inf * 0 is NaN).
            return None;
        }
        let net64: Network<f64> = net.cast();
        let mut n = MIN_INTERVALS;
        let (mut table, mut err) = build_table(&net64, n);
        while err > DIR_TABLE_TOL && n < MAX_INTERVALS {
            n *= 2;
            (table, err) = build_table(&net64, n);
        }
        if err > DIR_TABLE_TOL {
            // Extreme weights: keep the generic kernel (exact PE).
            return None;
        }
        Some(PaperNet {
            ln_eps: net.ln_eps,
            sdf_w,
            sdf_b,
            sdf_hw,
            sdf_hb: net.sdf_head.b[0],
            we,
            pw,
            pb,
            phw,
            phb: net.psdf_head.b[0],
            table,
            table_err: err,
        })
    }

    /// Intervals of the direction table and its measured relative error.
    pub fn table_stats(&self) -> (usize, f64) {
        (self.table.len(), self.table_err)
    }

    /// Interval indices and local coordinates of a group of map-frame
    /// angles (radians). Written lane-wise in f64 without branches so the
    /// compiler vectorizes it; per angle the same operations as the scalar
    /// rule `j = min(floor(u) as usize, n - 1)`, `t = u - j` (a tiny
    /// negative `u` and NaN give `j = 0`).
    #[inline(always)]
    fn locate_angles(&self, ang: &[f32; GROUP], js: &mut [u32; GROUP], ts: &mut [f32; GROUP]) {
        let n = self.table.len();
        let scale = n as f64 / TAU;
        let last = (n - 1) as f64;
        for l in 0..GROUP {
            let a = ang[l] as f64;
            let r = a - (a * (1.0 / TAU)).round_ties_even() * TAU;
            let u = (r + PI) * scale;
            // `f64::max` ignores NaN: NaN gives 0, as `as usize` does.
            let fj = u.floor().max(0.0).min(last);
            // `fj` is a whole number in [0, n): adding 2^52 puts it in the
            // low bits of the sum, exactly (a conversion that vectorizes,
            // unlike the saturating `as`).
            js[l] = (fj + TWO_POW_52).to_bits() as u32;
            ts[l] = (u - fj) as f32;
        }
    }
}

/// 8 x 8 transpose: `out[n][q] = m[q][n]`; AVX2 shuffles from level AVX2 of
/// [`isa`] up (the caller must run with AVX2 enabled), plain moves
/// otherwise.
#[inline(always)]
fn transpose8<const ISA: u8>(m: &[[f32; 8]; 8]) -> [[f32; 8]; 8] {
    #[cfg(target_arch = "x86_64")]
    if ISA >= isa::AVX2 {
        // SAFETY: the dispatcher only passes these levels after detecting AVX2;
        // loads and stores stay inside the arrays.
        return unsafe { transpose8_avx(m) };
    }
    let mut out = [[0.0f32; 8]; 8];
    for q in 0..8 {
        for n in 0..8 {
            out[n][q] = m[q][n];
        }
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn transpose8_avx(m: &[[f32; 8]; 8]) -> [[f32; 8]; 8] {
    use std::arch::x86_64::*;
    let r: [__m256; 8] = std::array::from_fn(|q| unsafe { _mm256_loadu_ps(m[q].as_ptr()) });
    let t0 = _mm256_unpacklo_ps(r[0], r[1]);
    let t1 = _mm256_unpackhi_ps(r[0], r[1]);
    let t2 = _mm256_unpacklo_ps(r[2], r[3]);
    let t3 = _mm256_unpackhi_ps(r[2], r[3]);
    let t4 = _mm256_unpacklo_ps(r[4], r[5]);
    let t5 = _mm256_unpackhi_ps(r[4], r[5]);
    let t6 = _mm256_unpacklo_ps(r[6], r[7]);
    let t7 = _mm256_unpackhi_ps(r[6], r[7]);
    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    let o = [
        _mm256_permute2f128_ps::<0x20>(u0, u4),
        _mm256_permute2f128_ps::<0x20>(u1, u5),
        _mm256_permute2f128_ps::<0x20>(u2, u6),
        _mm256_permute2f128_ps::<0x20>(u3, u7),
        _mm256_permute2f128_ps::<0x31>(u0, u4),
        _mm256_permute2f128_ps::<0x31>(u1, u5),
        _mm256_permute2f128_ps::<0x31>(u2, u6),
        _mm256_permute2f128_ps::<0x31>(u3, u7),
    ];
    let mut out = [[0.0f32; 8]; 8];
    for n in 0..8 {
        unsafe { _mm256_storeu_ps(out[n].as_mut_ptr(), o[n]) };
    }
    out
}

/// The buffers of one group in the lane layout `NV` vectors of `VW` lanes
/// (`VW * NV = GROUP`): `F32s<VW>` vector `v`, lane `k` holds query
/// `v * VW + k`.
#[repr(C, align(64))]
struct Work<const VW: usize, const NV: usize> {
    dir: [[f32; PP]; GROUP],
    dirt: [[F32s<VW>; NV]; PP],
    h1: [[F32s<VW>; NV]; P],
    h2: [[F32s<VW>; NV]; P],
}

impl<const VW: usize, const NV: usize> Work<VW, NV> {
    const LAYOUT_FITS: () = assert!(VW * NV == GROUP && VW.is_multiple_of(8));

    fn zeroed() -> Self {
        let () = Self::LAYOUT_FITS;
        let z = F32s::<VW>::splat(0.0);
        Work {
            dir: [[0.0; PP]; GROUP],
            dirt: [[z; NV]; PP],
            h1: [[z; NV]; P],
            h2: [[z; NV]; P],
        }
    }
}

/// Reused buffers of one group, in the lane layout of each instruction set:
/// 6 vectors of 8 lanes (AVX2, and the portable build), 3 vectors of 16
/// lanes (AVX-512). A query's result does not depend on the layout.
pub struct GroupWork {
    narrow: Work<8, 6>,
    wide: Work<16, 3>,
}

impl GroupWork {
    /// Zeroed buffers (boxed: about 27 KB).
    pub fn new() -> Box<GroupWork> {
        Box::new(GroupWork {
            narrow: Work::zeroed(),
            wide: Work::zeroed(),
        })
    }
}

/// Defines, from one signature and body, the lane-generic `$inner<ISA, VW,
/// NV>(args.., $ws: &mut Work<VW, NV>)` and the public `$name<const ISA:
/// u8>(args.., $ws: &mut GroupWork)`, which runs `$inner` in the lane layout
/// of `ISA` (a level of [`isa`]) with that layout's buffers. At level AVX512
/// the call goes through a function compiled for AVX-512; the caller must
/// run with the features of its level.
macro_rules! in_each_layout {
    (
        $(#[$m:meta])*
        pub fn $name:ident / $inner:ident($($a:ident: $t:ty),*; $ws:ident) -> $r:ty $body:block
    ) => {
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        fn $inner<const ISA: u8, const VW: usize, const NV: usize>(
            $($a: $t,)*
            $ws: &mut Work<VW, NV>,
        ) -> $r $body

        $(#[$m])*
        #[inline(always)]
        pub fn $name<const ISA: u8>($($a: $t,)* $ws: &mut GroupWork) -> $r {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
                fn wide($($a: $t,)* $ws: &mut Work<16, 3>) -> $r {
                    $inner::<{ isa::AVX512 }, 16, 3>($($a,)* $ws)
                }
                if ISA == isa::AVX512 {
                    // SAFETY: the dispatcher passes AVX512 only after
                    // detecting these features.
                    return unsafe { wide($($a,)* &mut $ws.wide) };
                }
            }
            $inner::<ISA, 8, 6>($($a,)* &mut $ws.narrow)
        }
    };
}

/// Indices (ascending) of the inputs that are non-zero in some query of the
/// group; returns their count. The inputs are ReLU outputs, so every value
/// is either positive or +0.0.
#[inline(always)]
fn active_inputs<const VW: usize, const NV: usize>(
    x: &[[F32s<VW>; NV]; P],
    idx: &mut [u8; P],
) -> usize {
    let mut m = 0;
    for (i, xi) in x.iter().enumerate() {
        let mut bits = 0u32;
        for v in xi {
            for l in v.0 {
                bits |= l.to_bits();
            }
        }
        idx[m] = i as u8;
        m += (bits != 0) as usize;
    }
    m
}

/// One 22 -> 22 ReLU layer over the group: bias first, then the active
/// inputs in ascending order (one FMA each), for 12 accumulators at a time
/// (2 outputs x 6 vectors of 8 lanes, or 4 outputs x 3 vectors of 16),
/// enough to hide the FMA latency.
///
/// Skipping an input that is +0.0 in every query is exact: with a finite
/// weight `w` (checked in [`PaperNet::new`]), `fma(w, +0, acc)` equals `acc`
/// except that it may turn an accumulator of -0.0 into +0.0, and the ReLU
/// that every accumulator passes through maps both to +0.0. In tracking
/// about a third of the inputs are zero in the whole group.
#[inline(always)]
fn dense22<const VW: usize, const NV: usize>(
    w: &[[f32; P]; P],
    b: &[f32; P],
    x: &[[F32s<VW>; NV]; P],
    y: &mut [[F32s<VW>; NV]; P],
) {
    if NV <= 3 {
        dense22_by::<VW, NV, true>(w, b, x, y);
    } else {
        dense22_by::<VW, NV, false>(w, b, x, y);
    }
}

/// [`dense22`] with 4 outputs per pass (`QUADS`) or 2, then pairs for the
/// outputs left over.
#[inline(always)]
fn dense22_by<const VW: usize, const NV: usize, const QUADS: bool>(
    w: &[[f32; P]; P],
    b: &[f32; P],
    x: &[[F32s<VW>; NV]; P],
    y: &mut [[F32s<VW>; NV]; P],
) {
    let mut idx = [0u8; P];
    let m = active_inputs(x, &mut idx);
    let idx = &idx[..m];
    let mut o0 = 0;
    if QUADS {
        while o0 + 4 <= P {
            let [a0, a1, a2, a3] = output_quad(w, b, x, idx, o0);
            for v in 0..NV {
                y[o0][v] = a0[v].relu();
                y[o0 + 1][v] = a1[v].relu();
                y[o0 + 2][v] = a2[v].relu();
                y[o0 + 3][v] = a3[v].relu();
            }
            o0 += 4;
        }
    }
    while o0 < P {
        let (a0, a1) = output_pair(w, b, x, idx, o0);
        for v in 0..NV {
            y[o0][v] = a0[v].relu();
            y[o0 + 1][v] = a1[v].relu();
        }
        o0 += 2;
    }
}

/// Pre-activations of the outputs `o0` and `o0 + 1` of a 22 -> 22 layer
/// over the group: bias first, then the active inputs `idx` (see
/// [`active_inputs`]) in ascending order, one FMA each.
#[inline(always)]
fn output_pair<const VW: usize, const NV: usize>(
    w: &[[f32; P]; P],
    b: &[f32; P],
    x: &[[F32s<VW>; NV]; P],
    idx: &[u8],
    o0: usize,
) -> ([F32s<VW>; NV], [F32s<VW>; NV]) {
    type V<const N: usize> = F32s<N>;
    let o1 = o0 + 1;
    let mut a0 = [V::<VW>::splat(b[o0]); NV];
    let mut a1 = [V::<VW>::splat(b[o1]); NV];
    for &i in idx {
        let i = i as usize;
        let (w0, w1) = (w[o0][i], w[o1][i]);
        for v in 0..NV {
            a0[v] = V::fma_s(w0, x[i][v], a0[v]);
            a1[v] = V::fma_s(w1, x[i][v], a1[v]);
        }
    }
    (a0, a1)
}

/// The outputs `o0 .. o0 + 4`, each as in [`output_pair`].
#[inline(always)]
fn output_quad<const VW: usize, const NV: usize>(
    w: &[[f32; P]; P],
    b: &[f32; P],
    x: &[[F32s<VW>; NV]; P],
    idx: &[u8],
    o0: usize,
) -> [[F32s<VW>; NV]; 4] {
    type V<const N: usize> = F32s<N>;
    let mut a0 = [V::<VW>::splat(b[o0]); NV];
    let mut a1 = [V::<VW>::splat(b[o0 + 1]); NV];
    let mut a2 = [V::<VW>::splat(b[o0 + 2]); NV];
    let mut a3 = [V::<VW>::splat(b[o0 + 3]); NV];
    for &i in idx {
        let i = i as usize;
        let (w0, w1, w2, w3) = (w[o0][i], w[o0 + 1][i], w[o0 + 2][i], w[o0 + 3][i]);
        for v in 0..NV {
            let xv = x[i][v];
            a0[v] = V::fma_s(w0, xv, a0[v]);
            a1[v] = V::fma_s(w1, xv, a1[v]);
            a2[v] = V::fma_s(w2, xv, a2[v]);
            a3[v] = V::fma_s(w3, xv, a3[v]);
        }
    }
    [a0, a1, a2, a3]
}

in_each_layout!(
    /// Evaluates one full group of known queries from their interpolated
    /// grid features, and (for SDF + PSDF) their map-frame angles. Writes
    /// SDF and, if `ang` is given, PSDF.
    pub fn eval_group / group_in(
        pn: &PaperNet,
        feat: &[[f32; D]; GROUP],
        ang: Option<&[f32; GROUP]>,
        s_out: &mut [f32; GROUP],
        p_out: &mut [f32; GROUP];
        ws
    ) -> () {
        let emb = sdf_part(pn, feat, s_out);
        if let Some(ang) = ang {
            psdf_part::<ISA, VW, NV>(pn, &emb, ang, ws, p_out);
        }
    }
);

in_each_layout!(
    /// SDF of one full group, then, if every query of the first `m` has
    /// `|sdf| < tau`, its PSDF too (returns true; the same operations as
    /// [`eval_group`]). Otherwise returns false and writes the per-query SDF
    /// embeddings into `emb_out` for [`eval_psdf_group`].
    pub fn eval_group_truncated / group_truncated_in(
        pn: &PaperNet,
        feat: &[[f32; D]; GROUP],
        ang: &[f32; GROUP],
        m: usize,
        tau: f32,
        s_out: &mut [f32; GROUP],
        p_out: &mut [f32; GROUP],
        emb_out: &mut [[f32; W]; GROUP];
        ws
    ) -> bool {
        let emb = sdf_part(pn, feat, s_out);
        if s_out[..m].iter().all(|s| s.abs() < tau) {
            psdf_part::<ISA, VW, NV>(pn, &emb, ang, ws, p_out);
            return true;
        }
        for l in 0..GROUP {
            for i in 0..W {
                emb_out[l][i] = emb[i][l / VW].0[l % VW];
            }
        }
        false
    }
);

in_each_layout!(
    /// The PSDF branch of one full group from per-query SDF embeddings (as
    /// written by [`eval_group_truncated`]) and map-frame angles (radians):
    /// gives the same bits as [`eval_group`] for the same queries.
    pub fn eval_psdf_group / psdf_group_in(
        pn: &PaperNet,
        emb_in: &[[f32; W]; GROUP],
        ang: &[f32; GROUP],
        p_out: &mut [f32; GROUP];
        ws
    ) -> () {
        let mut emb = [[F32s::<VW>::splat(0.0); NV]; W];
        for l in 0..GROUP {
            for i in 0..W {
                emb[i][l / VW].0[l % VW] = emb_in[l][i];
            }
        }
        psdf_part::<ISA, VW, NV>(pn, &emb, ang, ws, p_out);
    }
);

/// Layer norm and SDF MLP of one group: writes the SDF (metres) and returns
/// the SDF embeddings (the input of the PSDF branch) in lanes.
#[inline(always)]
fn sdf_part<const VW: usize, const NV: usize>(
    pn: &PaperNet,
    feat: &[[f32; D]; GROUP],
    s_out: &mut [f32; GROUP],
) -> [[F32s<VW>; NV]; W] {
    type V<const N: usize> = F32s<N>;
    // The features in lanes over queries.
    let mut z = [[V::<VW>::splat(0.0); NV]; D];
    for l in 0..GROUP {
        for k in 0..D {
            z[k][l / VW].0[l % VW] = feat[l][k];
        }
    }
    // Layer norm (no affine), then the SDF MLP, each step over every
    // vector of the group at once (independent chains in flight).
    let inv_d = V::<VW>::splat(1.0 / D as f32);
    let eps = V::<VW>::splat(pn.ln_eps);
    let one = V::<VW>::splat(1.0);
    for v in 0..NV {
        let mean = (((z[0][v] + z[1][v]) + z[2][v]) + z[3][v]) * inv_d;
        let mut var = V::<VW>::splat(0.0);
        for zk in z.iter_mut() {
            zk[v] = zk[v] - mean;
            var = V::fma(zk[v], zk[v], var);
        }
        let rstd = one / V::fma(var, inv_d, eps).sqrt();
        for zk in z.iter_mut() {
            zk[v] = zk[v] * rstd;
        }
    }
    for layer in 0..NS {
        let (w, b) = (&pn.sdf_w[layer], &pn.sdf_b[layer]);
        let mut y = [[V::<VW>::splat(0.0); NV]; W];
        for o in 0..W {
            let mut acc = [V::<VW>::splat(b[o]); NV];
            for i in 0..W {
                for v in 0..NV {
                    acc[v] = V::fma_s(w[o][i], z[i][v], acc[v]);
                }
            }
            for v in 0..NV {
                y[o][v] = acc[v].relu();
            }
        }
        z = y;
    }
    let mut s = [V::<VW>::splat(pn.sdf_hb); NV];
    for i in 0..W {
        for v in 0..NV {
            s[v] = V::fma_s(pn.sdf_hw[i], z[i][v], s[v]);
        }
    }
    for v in 0..NV {
        s_out[v * VW..(v + 1) * VW].copy_from_slice(&s[v].0);
    }
    z
}

/// The direction part of the first PSDF layer of every query of a group,
/// from the table, transposed into lanes over queries (`ws.dirt`).
#[inline(always)]
fn direction_lanes<const ISA: u8, const VW: usize, const NV: usize>(
    pn: &PaperNet,
    ang: &[f32; GROUP],
    ws: &mut Work<VW, NV>,
) {
    let mut js = [0u32; GROUP];
    let mut ts = [0.0f32; GROUP];
    pn.locate_angles(ang, &mut js, &mut ts);
    for l in 0..GROUP {
        horner(&pn.table[js[l] as usize], ts[l], &mut ws.dir[l]);
    }
    // Transpose in 8 x 8 blocks (data movement only).
    for v in 0..NV {
        for half in 0..VW / 8 {
            let q0 = v * VW + half * 8;
            for ob in 0..PP / 8 {
                let mut blk = [[0.0f32; 8]; 8];
                for q in 0..8 {
                    blk[q].copy_from_slice(&ws.dir[q0 + q][ob * 8..ob * 8 + 8]);
                }
                let t = transpose8::<ISA>(&blk);
                for n in 0..8 {
                    ws.dirt[ob * 8 + n][v].0[half * 8..half * 8 + 8].copy_from_slice(&t[n]);
                }
            }
        }
    }
}

/// PSDF branch of one group from lane embeddings.
#[inline(always)]
fn psdf_part<const ISA: u8, const VW: usize, const NV: usize>(
    pn: &PaperNet,
    emb: &[[F32s<VW>; NV]; W],
    ang: &[f32; GROUP],
    ws: &mut Work<VW, NV>,
    p_out: &mut [f32; GROUP],
) {
    type V<const N: usize> = F32s<N>;
    direction_lanes::<ISA, VW, NV>(pn, ang, ws);
    // First PSDF layer: direction part + embedding part, ReLU.
    for o in 0..P {
        let w = &pn.we[o];
        for v in 0..NV {
            let mut acc = ws.dirt[o][v];
            for i in 0..W {
                acc = V::fma_s(w[i], emb[i][v], acc);
            }
            ws.h1[o][v] = acc.relu();
        }
    }
    dense22(&pn.pw[0], &pn.pb[0], &ws.h1, &mut ws.h2);
    // The third layer (back into `h1`), then the head, its inputs in
    // ascending order.
    dense22(&pn.pw[1], &pn.pb[1], &ws.h2, &mut ws.h1);
    let mut p = [V::<VW>::splat(pn.phb); NV];
    for o in 0..P {
        for v in 0..NV {
            p[v] = V::fma_s(pn.phw[o], ws.h1[o][v], p[v]);
        }
    }
    for v in 0..NV {
        p_out[v * VW..(v + 1) * VW].copy_from_slice(&p[v].0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NV: usize = 6;
    type V8 = F32s<8>;

    /// The plain layer: every input, one FMA each, in ascending order.
    fn dense22_all(w: &[[f32; P]; P], b: &[f32; P], x: &[[V8; NV]; P], y: &mut [[V8; NV]; P]) {
        for o in 0..P {
            for v in 0..NV {
                let mut a = V8::splat(b[o]);
                for i in 0..P {
                    a = V8::fma_s(w[o][i], x[i][v], a);
                }
                y[o][v] = a.relu();
            }
        }
    }

    /// A paper-size network with weights from a xorshift generator.
    fn random_paper_net(seed: u64) -> PaperNet {
        use crate::net::{GridGeom, NetShape};
        let shape = NetShape {
            feature_dim: D,
            sdf_width: W,
            sdf_layers: NS,
            psdf_width: P,
            psdf_layers: 3,
            pe_bands: 4,
        };
        let mut net = Network::<f32>::zeros(shape, GridGeom::new([0.0, 0.0], 0.1, 4, 4), 1e-5);
        let mut r = seed | 1;
        for l in net.layers_mut() {
            let scale = 1.5 / (l.n_in as f32).sqrt();
            for w in l.w.iter_mut().chain(l.b.iter_mut()) {
                r ^= r << 13;
                r ^= r >> 7;
                r ^= r << 17;
                *w = ((r >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale;
            }
        }
        PaperNet::new(&net).expect("paper shape")
    }

    /// The wide lane layout (AVX-512) gives the bits of the narrow one
    /// (AVX2, portable), here both in the portable build, so that the check
    /// runs on any CPU.
    #[test]
    fn both_lane_layouts_give_the_same_bits() {
        const PORT: u8 = isa::PORTABLE;
        let pn = random_paper_net(7);
        let (mut narrow, mut wide) = (Work::<8, 6>::zeroed(), Work::<16, 3>::zeroed());
        for case in 0..20u32 {
            let feat: [[f32; D]; GROUP] = std::array::from_fn(|l| {
                std::array::from_fn(|k| ((l * 7 + k * 3 + case as usize) as f32 * 0.37).sin())
            });
            let ang: [f32; GROUP] =
                std::array::from_fn(|l| ((l as u32 * 13 + case) as f32 * 0.71).sin() * 3.2);
            let out =
                |s: &[f32; GROUP], p: &[f32; GROUP]| (s.map(f32::to_bits), p.map(f32::to_bits));
            let (mut s8, mut p8, mut s16, mut p16) =
                ([0.0; GROUP], [0.0; GROUP], [0.0; GROUP], [0.0; GROUP]);
            group_in::<PORT, 8, 6>(&pn, &feat, Some(&ang), &mut s8, &mut p8, &mut narrow);
            group_in::<PORT, 16, 3>(&pn, &feat, Some(&ang), &mut s16, &mut p16, &mut wide);
            assert_eq!(out(&s8, &p8), out(&s16, &p16), "case {case}");
            // The truncated pair, and the PSDF from the embeddings.
            let tau = 0.5;
            let (mut e8, mut e16) = ([[0.0; W]; GROUP], [[0.0; W]; GROUP]);
            let all8 = group_truncated_in::<PORT, 8, 6>(
                &pn,
                &feat,
                &ang,
                GROUP,
                tau,
                &mut s8,
                &mut p8,
                &mut e8,
                &mut narrow,
            );
            let all16 = group_truncated_in::<PORT, 16, 3>(
                &pn, &feat, &ang, GROUP, tau, &mut s16, &mut p16, &mut e16, &mut wide,
            );
            assert_eq!(all8, all16);
            assert_eq!(
                e8.map(|e| e.map(f32::to_bits)),
                e16.map(|e| e.map(f32::to_bits))
            );
            psdf_group_in::<PORT, 8, 6>(&pn, &e8, &ang, &mut p8, &mut narrow);
            psdf_group_in::<PORT, 16, 3>(&pn, &e16, &ang, &mut p16, &mut wide);
            assert_eq!(p8.map(f32::to_bits), p16.map(f32::to_bits), "case {case}");
        }
    }

    /// The interval index of every angle is the one of the scalar rule
    /// `min(floor(u) as usize, n - 1)`, at the ends and for NaN too.
    #[test]
    fn angles_find_the_interval_of_the_scalar_rule() {
        let pn = random_paper_net(3);
        let n = pn.table.len();
        let mut angles: Vec<f32> = (0..4800).map(|k| -3.3 + k as f32 * 0.0014).collect();
        let edges = [
            -PI as f32,
            PI as f32,
            0.0,
            -0.0,
            f32::NAN,
            1e30,
            -1e30,
            f32::MIN_POSITIVE,
        ];
        angles.extend(edges);
        for chunk in angles.chunks(GROUP) {
            let mut ang = [0.0f32; GROUP];
            ang[..chunk.len()].copy_from_slice(chunk);
            let (mut js, mut ts) = ([0u32; GROUP], [0.0f32; GROUP]);
            pn.locate_angles(&ang, &mut js, &mut ts);
            for l in 0..GROUP {
                let a = ang[l] as f64;
                let r = a - (a * (1.0 / TAU)).round_ties_even() * TAU;
                let u = (r + PI) * (n as f64 / TAU);
                let want = (u.floor() as usize).min(n - 1);
                assert_eq!(js[l] as usize, want, "angle {}", ang[l]);
            }
        }
    }

    #[test]
    fn skipping_zero_inputs_is_exact() {
        let mut rng = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for case in 0..50 {
            let mut w = [[0.0f32; P]; P];
            let mut b = [0.0f32; P];
            for o in 0..P {
                // Some biases of -0.0, and outputs whose accumulator stays
                // at -0.0 when every input is skipped.
                b[o] = if o % 5 == 0 { -0.0 } else { next() };
                for i in 0..P {
                    w[o][i] = next();
                }
            }
            let mut x = [[V8::splat(0.0); NV]; P];
            for (i, xi) in x.iter_mut().enumerate() {
                // Inputs zero in the whole group in varying patterns, and
                // inputs zero in some lanes only.
                if (i + case) % 3 == 0 || case % 7 == 0 {
                    continue;
                }
                for v in xi.iter_mut() {
                    for l in v.0.iter_mut() {
                        let r = next();
                        *l = if r < -0.3 { 0.0 } else { r.abs() };
                    }
                }
            }
            let (mut y1, mut y2) = ([[V8::splat(0.0); NV]; P], [[V8::splat(0.0); NV]; P]);
            dense22(&w, &b, &x, &mut y1);
            dense22_all(&w, &b, &x, &mut y2);
            for o in 0..P {
                for v in 0..NV {
                    let (a, e) = (y1[o][v].0.map(f32::to_bits), y2[o][v].0.map(f32::to_bits));
                    assert_eq!(a, e, "case {case}, output {o}, vector {v}");
                }
            }
        }
    }
}
