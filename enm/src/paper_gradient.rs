//! Specialized training gradient for the paper's network sizes (see
//! [`crate::paper_kernel::is_paper_shape`]), f32 in lanes of 8.
//!
//! Layout: the lanes hold 8 RAYS of a chunk; for each group of 8 rays all the
//! SDF evaluations (every surface sample with its four Eikonal probes, then
//! the free samples) and the PSDF evaluations (surface samples) run layer by
//! layer as small dense matrix products with compile-time sizes, register
//! blocked over samples. Because the 10 surface samples of a ray share its
//! direction, the direction part of the first PSDF layer (`b + W_d PE`) is
//! computed once per ray, and its weight gradient is the outer product of the
//! per-ray sum of the layer's output gradients with the PE. The Eikonal
//! probes only run the SDF branch.
//!
//! Grid gradients are accumulated per chunk into a sparse buffer (one entry
//! per touched corner, in first-touch order), merged by the caller in chunk
//! order: the result is identical for any thread count, and the AVX2 and
//! portable builds give identical bits (same code, only exactly rounded
//! operations in a fixed order).

use crate::lane::{F32s, Lane, simd_dispatch};
use crate::lane_math::{exp_lanes, ln_1p_lanes};
use crate::loss::{
    Batch, ChunkGrad, GRID_BLOCK_SHIFT, Gradient, LossParams, SampleCounts, group_by_block,
    is_eikonal_sample, reduce_chunks,
};
use crate::net::{GridGeom, Network, layer_norm, layer_norm_backward};
use crate::paper_kernel::{D, NS, P, PE, W, is_paper_shape};
use rayon::prelude::*;
use std::sync::Mutex;

/// Rays per parallel chunk of this kernel (fixed: it defines the reduction
/// order).
pub const PAPER_CHUNK_RAYS: usize = 64;

/// Lanes (rays) per vector.
const L: usize = 8;
type V = F32s<L>;

/// BCE with logits `z` and label `y`, lane by lane: `(loss, dloss/dz)`, the
/// same operations as the generic `bce_logits` with the exponential shared
/// by the loss and the sigmoid.
#[inline(always)]
fn bce_logits_lanes(z: V, y: V) -> (V, V) {
    let e = exp_minus_abs(z);
    let log = ln_1p_lanes(e);
    let sig = logistic_from(z, e);
    let mut loss = [0.0f32; L];
    for l in 0..L {
        let (z, y) = (z.0[l], y.0[l]);
        let mz = if z >= 0.0 { z } else { 0.0 };
        loss[l] = mz - z * y + log[l];
    }
    (F32s(loss), sig - y)
}

/// The logistic function lane by lane, the operations of the generic
/// `sigmoid`.
#[inline(always)]
fn sigmoid_lanes(z: V) -> V {
    logistic_from(z, exp_minus_abs(z))
}

/// `exp(-|z|)` lane by lane: the sigmoid's exponential on either side of 0.
#[inline(always)]
fn exp_minus_abs(z: V) -> [f32; L] {
    exp_lanes(z.0.map(|v| -v.abs()))
}

/// The logistic function of `z` from `e = exp(-|z|)`: `1 / (1 + e)` where
/// `z >= 0`, `e / (1 + e)` below.
#[inline(always)]
fn logistic_from(z: V, e: [f32; L]) -> V {
    F32s(std::array::from_fn(|l| {
        if z.0[l] >= 0.0 {
            1.0 / (1.0 + e[l])
        } else {
            e[l] / (1.0 + e[l])
        }
    }))
}

/// `SmoothL1(err)` with beta 1 and its derivative, lane by lane.
#[inline(always)]
fn smooth_l1_lanes(err: V) -> (V, V) {
    let (mut loss, mut d) = ([0.0f32; L], [0.0f32; L]);
    for l in 0..L {
        let err = err.0[l];
        (loss[l], d[l]) = if err < 1.0 && err > -1.0 {
            (0.5 * err * err, err)
        } else if err >= 1.0 {
            (err - 0.5, 1.0)
        } else {
            (-err - 0.5, -1.0)
        };
    }
    (F32s(loss), F32s(d))
}

/// `v` in lanes `< m`, `+0.0` in the others.
#[inline(always)]
fn first_lanes(v: V, m: usize) -> V {
    F32s(std::array::from_fn(|l| if l < m { v.0[l] } else { 0.0 }))
}

/// Adds lanes `0 .. m` of `v` to `sum` in lane order.
#[inline(always)]
fn add_lanes(sum: &mut f64, v: V, m: usize) {
    for &x in &v.0[..m] {
        *sum += x as f64;
    }
}

/// Weights of a paper-size network in fixed-size arrays (plus transposes for
/// the backward pass).
#[derive(Default)]
struct Weights {
    sw: [[[f32; W]; W]; NS],
    sb: [[f32; W]; NS],
    swt: [[[f32; W]; W]; NS],
    shw: [f32; W],
    shb: f32,
    w1e: [[f32; W]; P],
    w1et: [[f32; P]; W],
    w1d: [[f32; PE]; P],
    b1: [f32; P],
    pw: [[[f32; P]; P]; 2],
    pwt: [[[f32; P]; P]; 2],
    pb: [[f32; P]; 2],
    phw: [f32; P],
    phb: f32,
}

impl Weights {
    fn new(net: &Network<f32>) -> Box<Weights> {
        let mut w = Box::new(Weights {
            shb: net.sdf_head.b[0],
            phb: net.psdf_head.b[0],
            ..Weights::default()
        });
        for k in 0..NS {
            for o in 0..W {
                w.sb[k][o] = net.sdf[k].b[o];
                for i in 0..W {
                    w.sw[k][o][i] = net.sdf[k].w[o * W + i];
                    w.swt[k][i][o] = net.sdf[k].w[o * W + i];
                }
            }
        }
        w.shw.copy_from_slice(&net.sdf_head.w);
        let l0 = &net.psdf[0];
        for o in 0..P {
            w.b1[o] = l0.b[o];
            for i in 0..W {
                w.w1e[o][i] = l0.w[o * (W + PE) + i];
                w.w1et[i][o] = l0.w[o * (W + PE) + i];
            }
            for k in 0..PE {
                w.w1d[o][k] = l0.w[o * (W + PE) + W + k];
            }
        }
        for k in 0..2 {
            let l = &net.psdf[k + 1];
            for o in 0..P {
                w.pb[k][o] = l.b[o];
                for i in 0..P {
                    w.pw[k][o][i] = l.w[o * P + i];
                    w.pwt[k][i][o] = l.w[o * P + i];
                }
            }
        }
        w.phw.copy_from_slice(&net.psdf_head.w);
        w
    }
}

/// Per-lane gradient accumulators (summed over lanes at the end of a chunk);
/// the default is all zero.
#[derive(Default)]
struct Grads {
    sw: [[[V; W]; W]; NS],
    sb: [[V; W]; NS],
    shw: [V; W],
    shb: V,
    w1e: [[V; W]; P],
    w1d: [[V; PE]; P],
    b1: [V; P],
    pw: [[[V; P]; P]; 2],
    pb: [[V; P]; 2],
    phw: [V; P],
    phb: V,
}

impl Grads {
    /// Sets every accumulator to zero.
    fn zero(&mut self) {
        *self = Grads::default();
    }

    /// Lane sums in the parameter order of [`Network::layers`] (per layer:
    /// weights row-major `[out][in]`, then biases).
    fn flatten(&self, out: &mut Vec<f64>) {
        out.clear();
        for k in 0..NS {
            for o in 0..W {
                out.extend(self.sw[k][o].iter().map(|v| v.sum_f64()));
            }
            out.extend(self.sb[k].iter().map(|v| v.sum_f64()));
        }
        out.extend(self.shw.iter().map(|v| v.sum_f64()));
        out.push(self.shb.sum_f64());
        for o in 0..P {
            out.extend(self.w1e[o].iter().map(|v| v.sum_f64()));
            out.extend(self.w1d[o].iter().map(|v| v.sum_f64()));
        }
        out.extend(self.b1.iter().map(|v| v.sum_f64()));
        for k in 0..2 {
            for o in 0..P {
                out.extend(self.pw[k][o].iter().map(|v| v.sum_f64()));
            }
            out.extend(self.pb[k].iter().map(|v| v.sum_f64()));
        }
        out.extend(self.phw.iter().map(|v| v.sum_f64()));
        out.push(self.phb.sum_f64());
    }
}

/// Forward state of one SDF evaluation (8 lanes).
#[derive(Clone, Copy)]
struct SdfTape {
    cell: [u32; L],
    bw: [V; 4],
    z: [V; D],
    rstd: V,
    h: [[V; W]; NS],
    s: V,
}

/// Sparse grid-gradient accumulator of one chunk: a dense table from
/// corner index to entry (one `u32` per grid corner, 0 for none), entries
/// in first-touch order. Only the touched corners are cleared.
struct SparseGrid {
    /// Entry index + 1 of each corner of the grid, 0 where untouched.
    slot: Vec<u32>,
    corners: Vec<u32>,
    vals: Vec<[f32; D]>,
}

impl SparseGrid {
    fn new(n_corners: usize) -> Self {
        SparseGrid {
            slot: vec![0; n_corners],
            corners: Vec::new(),
            vals: Vec::new(),
        }
    }

    fn clear(&mut self) {
        for &c in &self.corners {
            self.slot[c as usize] = 0;
        }
        self.corners.clear();
        self.vals.clear();
    }

    /// The entries grouped by block of corners, as [`ChunkGrad`] holds them
    /// (corners, values, block starts), straight from first-touch order.
    fn grouped(&self) -> (Vec<u32>, Vec<f32>, Vec<u32>) {
        let vals = self.vals.as_flattened();
        group_by_block(&self.corners, vals, D, GRID_BLOCK_SHIFT, self.slot.len())
    }

    /// Adds `g` to `corner` (a corner of the grid the table was made for).
    #[inline(always)]
    fn add(&mut self, corner: u32, g: [f32; D]) {
        let s = &mut self.slot[corner as usize];
        if *s != 0 {
            let v = &mut self.vals[*s as usize - 1];
            for i in 0..D {
                v[i] += g[i];
            }
        } else {
            self.corners.push(corner);
            self.vals.push(g);
            *s = self.corners.len() as u32;
        }
    }
}

/// Per-thread scratch.
struct Scratch {
    g: Box<Grads>,
    tapes: Vec<SdfTape>,
    ds: Vec<V>,
    emb: Vec<[V; W]>,
    h1: Vec<[V; P]>,
    h2: Vec<[V; P]>,
    h3: Vec<[V; P]>,
    d1: Vec<[V; P]>,
    d2: Vec<[V; P]>,
    d3: Vec<[V; P]>,
    demb: Vec<[V; W]>,
    p: Vec<V>,
    dp: Vec<V>,
    tv: Vec<[f32; L]>,
    grid: SparseGrid,
    /// Surface and free samples per ray, and grid corners, the buffers are
    /// sized for.
    shape: (usize, usize, usize),
}

impl Scratch {
    fn new(spr: usize, fpr: usize, n_corners: usize) -> Self {
        let z = V::splat(0.0);
        let ne = spr * SURFACE_EVALS + fpr;
        let tape = SdfTape {
            cell: [u32::MAX; L],
            bw: [z; 4],
            z: [z; D],
            rstd: z,
            h: [[z; W]; NS],
            s: z,
        };
        let g = Box::<Grads>::default();
        Scratch {
            g,
            tapes: vec![tape; ne],
            ds: vec![z; ne],
            emb: vec![[z; W]; spr],
            h1: vec![[z; P]; spr],
            h2: vec![[z; P]; spr],
            h3: vec![[z; P]; spr],
            d1: vec![[z; P]; spr],
            d2: vec![[z; P]; spr],
            d3: vec![[z; P]; spr],
            demb: vec![[z; W]; spr],
            p: vec![z; spr],
            dp: vec![z; spr],
            tv: vec![[0.0; L]; spr],
            grid: SparseGrid::new(n_corners),
            shape: (spr, fpr, n_corners),
        }
    }
}

/// `y[b] = act(bias + w x[b])` for every sample `b`, bias first, inputs in
/// ascending order; blocked as 2 outputs x `BB` samples.
#[inline(always)]
fn dense_block<const NI: usize, const NO: usize, const BB: usize>(
    w: &[[f32; NI]; NO],
    bias: Option<&[f32; NO]>,
    x: &[[V; NI]],
    y: &mut [[V; NO]],
    b0: usize,
    relu: bool,
) {
    let bv = |o: usize| V::splat(bias.map_or(0.0, |b| b[o]));
    // The block's rows (the caller keeps `b0 + BB` within both), checked
    // once here rather than at every load and store in the loops.
    let x: &[[V; NI]; BB] = x[b0..b0 + BB].try_into().expect("a block of BB rows");
    let y: &mut [[V; NO]; BB] = (&mut y[b0..b0 + BB])
        .try_into()
        .expect("a block of BB rows");
    let mut o = 0;
    while o + 2 <= NO {
        let mut a0 = [bv(o); BB];
        let mut a1 = [bv(o + 1); BB];
        for i in 0..NI {
            let (w0, w1) = (w[o][i], w[o + 1][i]);
            for k in 0..BB {
                let xv = x[k][i];
                a0[k] = V::fma_s(w0, xv, a0[k]);
                a1[k] = V::fma_s(w1, xv, a1[k]);
            }
        }
        for k in 0..BB {
            y[k][o] = if relu { a0[k].relu() } else { a0[k] };
            y[k][o + 1] = if relu { a1[k].relu() } else { a1[k] };
        }
        o += 2;
    }
    if o < NO {
        let mut a0 = [bv(o); BB];
        for i in 0..NI {
            for k in 0..BB {
                a0[k] = V::fma_s(w[o][i], x[k][i], a0[k]);
            }
        }
        for k in 0..BB {
            y[k][o] = if relu { a0[k].relu() } else { a0[k] };
        }
    }
}

#[inline(always)]
fn dense<const NI: usize, const NO: usize>(
    w: &[[f32; NI]; NO],
    bias: Option<&[f32; NO]>,
    x: &[[V; NI]],
    y: &mut [[V; NO]],
    relu: bool,
) {
    // Blocks of 5 samples, then one block of the rest: a block's
    // accumulators are independent chains, and a lone sample's chain would
    // wait on each multiply-add in turn. The blocking does not change any
    // element's operations.
    let nb = x.len();
    let mut b0 = 0;
    while b0 + 5 <= nb {
        dense_block::<NI, NO, 5>(w, bias, x, y, b0, relu);
        b0 += 5;
    }
    match nb - b0 {
        4 => dense_block::<NI, NO, 4>(w, bias, x, y, b0, relu),
        3 => dense_block::<NI, NO, 3>(w, bias, x, y, b0, relu),
        2 => dense_block::<NI, NO, 2>(w, bias, x, y, b0, relu),
        1 => dense_block::<NI, NO, 1>(w, bias, x, y, b0, relu),
        _ => {}
    }
}

/// `g[o][i] += sum_b dy[b][o] x[b][i]` (samples in ascending order), blocked
/// as 2 outputs x 4 inputs; and `gb[o] += sum_b dy[b][o]`.
#[inline(always)]
fn acc_weight_grad<const NI: usize, const NO: usize>(
    g: &mut [[V; NI]; NO],
    gb: &mut [V; NO],
    dy: &[[V; NO]],
    x: &[[V; NI]],
) {
    let nb = dy.len();
    // As long as `dy`, so that the loops over samples need no bounds checks.
    let x = &x[..nb];
    let mut o = 0;
    while o + 2 <= NO {
        let mut i = 0;
        while i + 4 <= NI {
            let mut a = [[V::splat(0.0); 4]; 2];
            for r in 0..2 {
                for c in 0..4 {
                    a[r][c] = g[o + r][i + c];
                }
            }
            for b in 0..nb {
                let (y0, y1) = (dy[b][o], dy[b][o + 1]);
                for c in 0..4 {
                    let xv = x[b][i + c];
                    a[0][c] = V::fma(y0, xv, a[0][c]);
                    a[1][c] = V::fma(y1, xv, a[1][c]);
                }
            }
            for r in 0..2 {
                for c in 0..4 {
                    g[o + r][i + c] = a[r][c];
                }
            }
            i += 4;
        }
        // The last inputs in one block too (the paper's 22 = 5 x 4 + 2).
        if i + 2 <= NI {
            let mut a = [g[o][i], g[o][i + 1], g[o + 1][i], g[o + 1][i + 1]];
            for b in 0..nb {
                let (y0, y1) = (dy[b][o], dy[b][o + 1]);
                let (x0, x1) = (x[b][i], x[b][i + 1]);
                a[0] = V::fma(y0, x0, a[0]);
                a[1] = V::fma(y0, x1, a[1]);
                a[2] = V::fma(y1, x0, a[2]);
                a[3] = V::fma(y1, x1, a[3]);
            }
            [g[o][i], g[o][i + 1], g[o + 1][i], g[o + 1][i + 1]] = a;
            i += 2;
        }
        while i < NI {
            for r in 0..2 {
                let mut a = g[o + r][i];
                for b in 0..nb {
                    a = V::fma(dy[b][o + r], x[b][i], a);
                }
                g[o + r][i] = a;
            }
            i += 1;
        }
        o += 2;
    }
    while o < NO {
        for i in 0..NI {
            let mut a = g[o][i];
            for b in 0..nb {
                a = V::fma(dy[b][o], x[b][i], a);
            }
            g[o][i] = a;
        }
        o += 1;
    }
    for o in 0..NO {
        let mut a = gb[o];
        for b in 0..nb {
            a = a + dy[b][o];
        }
        gb[o] = a;
    }
}

/// Evaluations per surface sample: the sample and its four Eikonal probes
/// (the stride of a surface sample's tapes).
const SURFACE_EVALS: usize = 5;

/// Free samples evaluated in lockstep (the paper's 5 per ray: one block).
const FREE_BLOCK: usize = 5;

/// SDF forward of `N` evaluations (8 lanes of points each, `pts[e]` is
/// `(x, y)` of evaluation `e`) in lockstep: each layer of every evaluation
/// before the next layer, so that the evaluations' short dependency chains
/// overlap. Every lane of every evaluation gets exactly the operations of
/// one evaluation alone.
#[inline(always)]
fn sdf_forward<const ISA: u8, const N: usize>(
    net: &Network<f32>,
    w: &Weights,
    pts: &[([f32; L], [f32; L]); N],
    tapes: &mut [SdfTape],
) {
    let t: &mut [SdfTape; N] = tapes.try_into().expect("one tape per evaluation");
    for e in 0..N {
        let mut f = interpolate::<ISA>(net, &pts[e].0, &pts[e].1, &mut t[e]);
        t[e].rstd = layer_norm(&mut f, D, net.ln_eps);
        t[e].z = f;
    }
    for k in 0..NS {
        for o in 0..W {
            let mut a = [V::splat(w.sb[k][o]); N];
            for i in 0..W {
                for e in 0..N {
                    let x = if k == 0 { t[e].z[i] } else { t[e].h[k - 1][i] };
                    a[e] = V::fma_s(w.sw[k][o][i], x, a[e]);
                }
            }
            for e in 0..N {
                t[e].h[k][o] = a[e].relu();
            }
        }
    }
    let mut s = [V::splat(w.shb); N];
    for i in 0..W {
        for e in 0..N {
            s[e] = V::fma_s(w.shw[i], t[e].h[NS - 1][i], s[e]);
        }
    }
    for e in 0..N {
        t[e].s = s[e];
    }
}

/// The bilinearly interpolated features of 8 lanes of points, feature-major
/// (zero in a lane outside the grid); records the cells and corner weights
/// in `t`.
#[inline(always)]
fn interpolate<const ISA: u8>(
    net: &Network<f32>,
    x: &[f32; L],
    y: &[f32; L],
    t: &mut SdfTape,
) -> [V; D] {
    let geom = &net.geom;
    let nx = geom.nx;
    let feats = &net.features;
    locate_lanes::<ISA>(geom, x, y, t);
    // Interpolated features per lane: the four of a lane in one short
    // vector, then turned into one vector per feature.
    let mut qs = [[0.0f32; D]; L];
    for l in 0..L {
        if t.cell[l] == u32::MAX {
            continue;
        }
        let c = t.cell[l] as usize;
        let [w00, w10, w01, w11] = t.bw.map(|w| w.0[l]);
        let r0 = &feats[c * D..(c + 2) * D];
        let r1 = &feats[(c + nx) * D..(c + nx + 2) * D];
        qs[l] = std::array::from_fn(|i| {
            w11.mul_add(
                r1[D + i],
                w01.mul_add(r1[i], w10.mul_add(r0[D + i], w00 * r0[i])),
            )
        });
    }
    // Lane-major to feature-major (a lane outside the grid keeps zeros).
    std::array::from_fn(|i| F32s(std::array::from_fn(|l| qs[l][i])))
}

/// The cells (`u32::MAX` outside the grid) and corner weights (zero
/// outside) of 8 lanes of points, into `t`: in AVX2 from level AVX2 of
/// [`isa`](crate::lane::isa) up (where the grid's corner indices fit an
/// `i32`), lane by lane otherwise. Both give the same bits: the same cell
/// test as `GridGeom::locate`, and the same fractions as the generic path
/// (`u - floor(u)` equals `u - ix`).
#[inline(always)]
fn locate_lanes<const ISA: u8>(geom: &GridGeom, x: &[f32; L], y: &[f32; L], t: &mut SdfTape) {
    #[cfg(target_arch = "x86_64")]
    if ISA >= crate::lane::isa::AVX2 && geom.nx * geom.ny <= i32::MAX as usize {
        // SAFETY: levels from AVX2 up run only where the CPU has AVX2 and
        // FMA (see `simd_dispatch`).
        unsafe { locate_lanes_avx2(geom, x, y, t) };
        return;
    }
    let nx = geom.nx;
    let (mx, my) = ((nx - 1) as f32, (geom.ny - 1) as f32);
    t.bw = [V::splat(0.0); 4];
    for l in 0..L {
        let u = (x[l] - geom.origin[0]) * geom.inv_res;
        let v = (y[l] - geom.origin[1]) * geom.inv_res;
        let (fu, fv) = (u.floor(), v.floor());
        if !(u >= 0.0 && v >= 0.0 && fu < mx && fv < my) {
            t.cell[l] = u32::MAX;
            continue;
        }
        t.cell[l] = (fv as usize * nx + fu as usize) as u32;
        let (fx, fy) = (u - fu, v - fv);
        t.bw[0].0[l] = (1.0 - fx) * (1.0 - fy);
        t.bw[1].0[l] = fx * (1.0 - fy);
        t.bw[2].0[l] = (1.0 - fx) * fy;
        t.bw[3].0[l] = fx * fy;
    }
}

/// [`locate_lanes`] in AVX2: the same operations on all 8 lanes at once.
/// Needs `nx * ny <= i32::MAX`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn locate_lanes_avx2(geom: &GridGeom, x: &[f32; L], y: &[f32; L], t: &mut SdfTape) {
    use std::arch::x86_64::*;
    let splat = _mm256_set1_ps;
    // SAFETY (whole body): the loads and stores are of 8 f32 or u32 arrays
    // (`F32s` is `[f32; 8]`); the caller has AVX2.
    unsafe {
        let inv_res = splat(geom.inv_res);
        let u = _mm256_mul_ps(
            _mm256_sub_ps(_mm256_loadu_ps(x.as_ptr()), splat(geom.origin[0])),
            inv_res,
        );
        let v = _mm256_mul_ps(
            _mm256_sub_ps(_mm256_loadu_ps(y.as_ptr()), splat(geom.origin[1])),
            inv_res,
        );
        let (fu, fv) = (_mm256_floor_ps(u), _mm256_floor_ps(v));
        let zero = _mm256_setzero_ps();
        let (mx, my) = (splat((geom.nx - 1) as f32), splat((geom.ny - 1) as f32));
        // Ordered comparisons: a NaN lane is outside, as in the scalar test.
        let inside = _mm256_and_ps(
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GE_OQ>(u, zero),
                _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero),
            ),
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_LT_OQ>(fu, mx),
                _mm256_cmp_ps::<_CMP_LT_OQ>(fv, my),
            ),
        );
        let (fx, fy) = (_mm256_sub_ps(u, fu), _mm256_sub_ps(v, fv));
        let one = splat(1.0);
        let (gx, gy) = (_mm256_sub_ps(one, fx), _mm256_sub_ps(one, fy));
        let weights = [
            _mm256_mul_ps(gx, gy),
            _mm256_mul_ps(fx, gy),
            _mm256_mul_ps(gx, fy),
            _mm256_mul_ps(fx, fy),
        ];
        for (b, w) in t.bw.iter_mut().zip(weights) {
            _mm256_storeu_ps(b.0.as_mut_ptr(), _mm256_and_ps(inside, w));
        }
        // Inside the grid `fu` and `fv` are whole numbers below `nx`, `ny`,
        // and the index fits an i32 (checked by the caller).
        let cell = _mm256_add_epi32(
            _mm256_mullo_epi32(_mm256_cvttps_epi32(fv), _mm256_set1_epi32(geom.nx as i32)),
            _mm256_cvttps_epi32(fu),
        );
        let cell = _mm256_blendv_epi8(_mm256_set1_epi32(-1), cell, _mm256_castps_si256(inside));
        _mm256_storeu_si256(t.cell.as_mut_ptr().cast(), cell);
    }
}

/// SDF backward of one evaluation: `ds` is dL/ds, `dh` (optional) adds
/// dL/d(last hidden layer). Returns dL/d(interpolated features).
#[inline(always)]
fn sdf_backward(w: &Weights, t: &SdfTape, ds: V, dh: Option<&[V; W]>, g: &mut Grads) -> [V; D] {
    let z0 = V::splat(0.0);
    g.shb = g.shb + ds;
    let mut d = [z0; W];
    for i in 0..W {
        g.shw[i] = V::fma(ds, t.h[NS - 1][i], g.shw[i]);
        d[i] = V::fma_s(w.shw[i], ds, z0);
    }
    if let Some(e) = dh {
        for i in 0..W {
            d[i] = d[i] + e[i];
        }
    }
    for k in (0..NS).rev() {
        let x = if k == 0 { &t.z } else { &t.h[k - 1] };
        for o in 0..W {
            d[o] = d[o].mask_pos(t.h[k][o]);
            g.sb[k][o] = g.sb[k][o] + d[o];
            for i in 0..W {
                g.sw[k][o][i] = V::fma(d[o], x[i], g.sw[k][o][i]);
            }
        }
        let mut dx = [z0; W];
        for i in 0..W {
            let mut a = z0;
            for o in 0..W {
                a = V::fma_s(w.swt[k][i][o], d[o], a);
            }
            dx[i] = a;
        }
        d = dx;
    }
    layer_norm_backward(&d, &t.z, t.rstd, D)
}

/// The scatter inputs of `E` evaluations in lane-major order: per
/// evaluation and lane, the four corner weights and the four LN-input
/// gradients, each lane's values side by side.
struct LaneMajor<'a, const E: usize> {
    tapes: &'a [SdfTape; E],
    bw: [[[f32; 4]; L]; E],
    df: [[[f32; D]; L]; E],
}

impl<'a, const E: usize> LaneMajor<'a, E> {
    /// Transposes the weights of the evaluations `tapes` and their
    /// gradients `dfs`.
    #[inline(always)]
    fn of(tapes: &'a [SdfTape; E], dfs: &[[V; D]; E]) -> Self {
        let lanes = |v: &[V; 4]| std::array::from_fn(|l| std::array::from_fn(|k| v[k].0[l]));
        LaneMajor {
            tapes,
            bw: std::array::from_fn(|p| lanes(&tapes[p].bw)),
            df: std::array::from_fn(|p| lanes(&dfs[p])),
        }
    }
}

/// Adds the grid gradients of lanes `0..m` of the `E` evaluations `tapes`
/// (LN-input gradients `dfs`) to `grid`, lane by lane.
#[inline(always)]
fn scatter<const E: usize>(
    nx: u32,
    tapes: &[SdfTape],
    dfs: &[[V; D]],
    m: usize,
    grid: &mut SparseGrid,
) {
    let tapes: &[SdfTape; E] = tapes.try_into().expect("E tapes");
    let dfs: &[[V; D]; E] = dfs.try_into().expect("E gradients");
    let ev = LaneMajor::of(tapes, dfs);
    for l in 0..m {
        scatter_lane(nx, &ev, l, grid);
    }
}

/// Adds the grid gradient of lane `l` of the evaluations in `ev` to `grid`.
/// Evaluations in the same cell (a sample and its Eikonal probes, usually)
/// are summed first, in evaluation order.
#[inline(always)]
fn scatter_lane<const E: usize>(nx: u32, ev: &LaneMajor<E>, l: usize, grid: &mut SparseGrid) {
    let mut cells = [u32::MAX; E];
    let mut acc = [[[0.0f32; D]; 4]; E];
    let mut nc = 0;
    for p in 0..E {
        let c = ev.tapes[p].cell[l];
        if c == u32::MAX {
            continue;
        }
        let j = match cells[..nc].iter().position(|&x| x == c) {
            Some(j) => j,
            None => {
                cells[nc] = c;
                nc += 1;
                nc - 1
            }
        };
        let (bw, df) = (&ev.bw[p][l], &ev.df[p][l]);
        for k in 0..4 {
            for i in 0..D {
                acc[j][k][i] += bw[k] * df[i];
            }
        }
    }
    for j in 0..nc {
        let c = cells[j];
        for (k, corner) in [c, c + 1, c + nx, c + nx + 1].into_iter().enumerate() {
            let a = &acc[j][k];
            // Every element tested (no early exit), so that the test is one
            // vector compare.
            if (a[0] != 0.0) | (a[1] != 0.0) | (a[2] != 0.0) | (a[3] != 0.0) {
                grid.add(corner, acc[j][k]);
            }
        }
    }
}

/// Loss sums of a chunk.
#[derive(Default)]
struct Sums {
    bce: f64,
    sl1: f64,
    eik: f64,
}

/// Gradient of the group of rays `ra .. ra + m` (`m <= 8`): the SDF and
/// PSDF forward passes, the losses, then the backward passes; MLP gradients
/// go to `sc.g`, grid gradients to `sc.grid`, loss sums to `sums`.
#[inline(always)]
fn group_gradient<const ISA: u8>(
    net: &Network<f32>,
    w: &Weights,
    batch: &Batch<f32>,
    lp: &LossParams,
    ra: usize,
    m: usize,
    sc: &mut Scratch,
    sums: &mut Sums,
) {
    let (pe, dir) = direction_part(w, batch, ra, m);
    sdf_forward_group::<ISA>(net, w, batch, lp, ra, m, sc);
    psdf_forward_group(w, &dir, batch.surf_per_ray, sc);
    group_losses_dispatched(batch, lp, m, sc, sums);
    psdf_backward_group(w, &pe, batch.surf_per_ray, sc);
    sdf_backward_group(net, w, batch, lp, m, sc);
}

/// The positional encodings of the group's rays (lanes past `m` repeat the
/// last ray) and the direction part of the first PSDF layer
/// (`b + W_d PE`), once per ray.
#[inline(always)]
fn direction_part(w: &Weights, batch: &Batch<f32>, ra: usize, m: usize) -> ([V; PE], [V; P]) {
    let z0 = V::splat(0.0);
    let ray = |l: usize| ra + l.min(m - 1);
    let mut pe = [z0; PE];
    for l in 0..L {
        let r = ray(l);
        for k in 0..PE {
            pe[k].0[l] = batch.ray_pe[r * PE + k];
        }
    }
    let mut dir = [z0; P];
    for o in 0..P {
        let mut a = V::splat(w.b1[o]);
        for k in 0..PE {
            a = V::fma_s(w.w1d[o][k], pe[k], a);
        }
        dir[o] = a;
    }
    (pe, dir)
}

/// SDF forward of every surface sample, with its four Eikonal probes where
/// it carries the Eikonal term (`sc.tapes[5 s .. 5 s + 5]`, else only
/// `sc.tapes[5 s]`), then of the free samples; stores the
/// surface targets in `sc.tv` and the SDF embeddings in `sc.emb`.
#[inline(always)]
fn sdf_forward_group<const ISA: u8>(
    net: &Network<f32>,
    w: &Weights,
    batch: &Batch<f32>,
    lp: &LossParams,
    ra: usize,
    m: usize,
    sc: &mut Scratch,
) {
    let spr = batch.surf_per_ray;
    let fpr = batch.free_per_ray;
    let ray = |l: usize| ra + l.min(m - 1);
    // SDF forward: every surface sample with its four probes, then the free
    // samples.
    let eps = lp.eikonal_eps as f32;
    let tv = &mut sc.tv;
    for s in 0..spr {
        let mut x = [0.0f32; L];
        let mut y = [0.0f32; L];
        for l in 0..L {
            let j = ray(l) * spr + s;
            x[l] = batch.surf_x[j];
            y[l] = batch.surf_y[j];
            tv[s][l] = batch.surf_t[j];
        }
        let e = s * SURFACE_EVALS;
        if is_eikonal_sample(s, lp.eikonal_stride) {
            let probe = |dx: f32, dy: f32| (x.map(|v| v + dx), y.map(|v| v + dy));
            let pts = [
                (x, y),
                probe(eps, 0.0),
                probe(-eps, 0.0),
                probe(0.0, eps),
                probe(0.0, -eps),
            ];
            sdf_forward::<ISA, SURFACE_EVALS>(net, w, &pts, &mut sc.tapes[e..e + SURFACE_EVALS]);
        } else {
            sdf_forward::<ISA, 1>(net, w, &[(x, y)], &mut sc.tapes[e..e + 1]);
        }
        sc.emb[s] = sc.tapes[e].h[NS - 1];
    }
    let free = |f: usize| {
        let j = |l: usize| ray(l) * fpr + f;
        (
            std::array::from_fn(|l| batch.free_x[j(l)]),
            std::array::from_fn(|l| batch.free_y[j(l)]),
        )
    };
    let e0 = spr * SURFACE_EVALS;
    let mut f = 0;
    while f + FREE_BLOCK <= fpr {
        let pts: [_; FREE_BLOCK] = std::array::from_fn(|k| free(f + k));
        sdf_forward::<ISA, FREE_BLOCK>(net, w, &pts, &mut sc.tapes[e0 + f..e0 + f + FREE_BLOCK]);
        f += FREE_BLOCK;
    }
    for f in f..fpr {
        sdf_forward::<ISA, 1>(net, w, &[free(f)], &mut sc.tapes[e0 + f..e0 + f + 1]);
    }
}

/// PSDF forward of the surface samples: the first layer from the
/// embeddings and the per-ray direction part `dir`, then the 22 x 22 layers
/// and the head (`sc.h1`, `sc.h2`, `sc.h3`, `sc.p`).
#[inline(always)]
fn psdf_forward_group(w: &Weights, dir: &[V; P], spr: usize, sc: &mut Scratch) {
    for s in 0..spr {
        for o in 0..P {
            let mut a = dir[o];
            for i in 0..W {
                a = V::fma_s(w.w1e[o][i], sc.emb[s][i], a);
            }
            sc.h1[s][o] = a.relu();
        }
    }
    dense(&w.pw[0], Some(&w.pb[0]), &sc.h1, &mut sc.h2, true);
    dense(&w.pw[1], Some(&w.pb[1]), &sc.h2, &mut sc.h3, true);
    for s in 0..spr {
        let mut a = V::splat(w.phb);
        for i in 0..P {
            a = V::fma_s(w.phw[i], sc.h3[s][i], a);
        }
        sc.p[s] = a;
    }
}

/// Losses of the group and their gradients with respect to every SDF
/// evaluation (`sc.ds`) and PSDF output (`sc.dp`); lanes `>= m` (padding)
/// get zero.
#[inline(always)]
fn group_losses(batch: &Batch<f32>, lp: &LossParams, m: usize, sc: &mut Scratch, sums: &mut Sums) {
    let spr = batch.surf_per_ray;
    let fpr = batch.free_per_ray;
    let z0 = V::splat(0.0);
    let n = SampleCounts::of(batch, lp);
    let k = lp.bce_scale as f32;
    let inv2eps = (0.5 / lp.eikonal_eps) as f32;
    let wbce = (1.0 / n.all) as f32;
    let wsl1 = (1.0 / n.surface) as f32;
    let weik = (lp.eikonal_weight / n.eikonal) as f32;
    for v in sc.ds.iter_mut() {
        *v = z0;
    }
    for s in 0..spr {
        let e = s * SURFACE_EVALS;
        let tl = F32s(sc.tv[s]);
        let (lb, dz) = bce_logits_lanes(
            V::splat(-k) * sc.tapes[e].s,
            sigmoid_lanes(V::splat(-k) * tl),
        );
        add_lanes(&mut sums.bce, lb, m);
        sc.ds[e] = first_lanes(V::splat(-k) * dz * V::splat(wbce), m);
        let (ls, dls) = smooth_l1_lanes(sc.p[s] - tl);
        add_lanes(&mut sums.sl1, ls, m);
        sc.dp[s] = first_lanes(dls * V::splat(wsl1), m);
        if !is_eikonal_sample(s, lp.eikonal_stride) {
            continue;
        }
        let sp = |p: usize| sc.tapes[e + p].s;
        let gx = (sp(1) - sp(2)) * V::splat(inv2eps);
        let gy = (sp(3) - sp(4)) * V::splat(inv2eps);
        let gn = (gx * gx + gy * gy).sqrt();
        let r = V::splat(1.0) - gn;
        add_lanes(&mut sums.eik, r * r, m);
        let dg = V::splat(-2.0) * r * V::splat(weik);
        let cx = dg * gx / gn * V::splat(inv2eps);
        let cy = dg * gy / gn * V::splat(inv2eps);
        // No gradient where the probes agree (gn = 0) or in padding lanes.
        let keep = |v: V| {
            F32s(std::array::from_fn(|l| {
                if l < m && gn.0[l] > 0.0 { v.0[l] } else { 0.0 }
            }))
        };
        let neg = |v: V| F32s(v.0.map(|x| -x));
        sc.ds[e + 1] = keep(cx);
        sc.ds[e + 2] = keep(neg(cx));
        sc.ds[e + 3] = keep(cy);
        sc.ds[e + 4] = keep(neg(cy));
    }
    for f in 0..fpr {
        let e = spr * SURFACE_EVALS + f;
        let (lb, dz) = bce_logits_lanes(V::splat(-k) * sc.tapes[e].s, z0);
        add_lanes(&mut sums.bce, lb, m);
        sc.ds[e] = first_lanes(V::splat(-k) * dz * V::splat(wbce), m);
    }
}

simd_dispatch!(
    /// [`group_losses`] out of line, so that its lane math does not enlarge
    /// the kernel body around it.
    fn group_losses_dispatched(
        batch: &Batch<f32>,
        lp: &LossParams,
        m: usize,
        sc: &mut Scratch,
        sums: &mut Sums,
    ) -> () => group_losses
);

/// PSDF backward: MLP gradients of the PSDF branch (the first layer's
/// direction part per ray, from the rays' encodings `pe`) and the
/// embedding gradients `sc.demb`.
#[inline(always)]
fn psdf_backward_group(w: &Weights, pe: &[V; PE], spr: usize, sc: &mut Scratch) {
    let z0 = V::splat(0.0);
    let g = &mut *sc.g;
    // Here and below, each sum over the samples is the innermost loop (the
    // samples in ascending order, as before). A loop over the 22 units that
    // carries no sum from one unit to the next is vectorized by LLVM across
    // the units, with 8 x 8 transposes in and out that cost more than the
    // arithmetic.
    for s in 0..spr {
        g.phb = g.phb + sc.dp[s];
    }
    for i in 0..P {
        let mut a = g.phw[i];
        for s in 0..spr {
            let dp = sc.dp[s];
            a = V::fma(dp, sc.h3[s][i], a);
            sc.d3[s][i] = V::fma_s(w.phw[i], dp, z0).mask_pos(sc.h3[s][i]);
        }
        g.phw[i] = a;
    }
    acc_weight_grad(&mut g.pw[1], &mut g.pb[1], &sc.d3, &sc.h2);
    dense(&w.pwt[1], None, &sc.d3, &mut sc.d2, false);
    for s in 0..spr {
        for i in 0..P {
            sc.d2[s][i] = sc.d2[s][i].mask_pos(sc.h2[s][i]);
        }
    }
    acc_weight_grad(&mut g.pw[0], &mut g.pb[0], &sc.d2, &sc.h1);
    dense(&w.pwt[0], None, &sc.d2, &mut sc.d1, false);
    let dsum: [V; P] = std::array::from_fn(|o| {
        let mut a = z0;
        for s in 0..spr {
            let d = sc.d1[s][o].mask_pos(sc.h1[s][o]);
            sc.d1[s][o] = d;
            a = a + d;
        }
        a
    });
    // First layer: embedding part per sample, direction part per ray.
    let mut unused = [z0; P];
    acc_weight_grad(&mut g.w1e, &mut unused, &sc.d1, &sc.emb);
    for o in 0..P {
        g.b1[o] = g.b1[o] + dsum[o];
        for kk in 0..PE {
            g.w1d[o][kk] = V::fma(dsum[o], pe[kk], g.w1d[o][kk]);
        }
    }
    dense(&w.w1et, None, &sc.d1, &mut sc.demb, false);
}

/// SDF backward of every evaluation, with the grid gradients scattered per
/// lane (`m` real lanes), a sample with its probes at once.
#[inline(always)]
fn sdf_backward_group(
    net: &Network<f32>,
    w: &Weights,
    batch: &Batch<f32>,
    lp: &LossParams,
    m: usize,
    sc: &mut Scratch,
) {
    let spr = batch.surf_per_ray;
    let fpr = batch.free_per_ray;
    let z0 = V::splat(0.0);
    let g = &mut *sc.g;
    let nx = net.geom.nx as u32;
    let mut dfs = [[z0; D]; SURFACE_EVALS];
    for s in 0..spr {
        let e = s * SURFACE_EVALS;
        // The probes first (if the sample has them), then the sample.
        let evals = if is_eikonal_sample(s, lp.eikonal_stride) {
            SURFACE_EVALS
        } else {
            1
        };
        for p in 1..evals {
            dfs[p] = sdf_backward(w, &sc.tapes[e + p], sc.ds[e + p], None, g);
        }
        let demb = sc.demb[s];
        dfs[0] = sdf_backward(w, &sc.tapes[e], sc.ds[e], Some(&demb), g);
        let (tapes, dfs) = (&sc.tapes[e..e + evals], &dfs[..evals]);
        if evals == SURFACE_EVALS {
            scatter::<SURFACE_EVALS>(nx, tapes, dfs, m, &mut sc.grid);
        } else {
            scatter::<1>(nx, tapes, dfs, m, &mut sc.grid);
        }
    }
    for f in 0..fpr {
        let e = spr * SURFACE_EVALS + f;
        dfs[0] = sdf_backward(w, &sc.tapes[e], sc.ds[e], None, g);
        scatter::<1>(nx, &sc.tapes[e..e + 1], &dfs[..1], m, &mut sc.grid);
    }
}

/// Gradient of rays `r0..r1` (one chunk), at the instruction-set level
/// `ISA` (a level of [`isa`](crate::lane::isa); it picks the path of
/// [`locate_lanes`], every level giving the same bits).
#[inline(always)]
fn chunk_gradient<const ISA: u8>(
    net: &Network<f32>,
    w: &Weights,
    batch: &Batch<f32>,
    lp: &LossParams,
    r0: usize,
    r1: usize,
    sc: &mut Scratch,
) -> ChunkGrad<f32> {
    sc.g.zero();
    sc.grid.clear();
    let mut sums = Sums::default();
    let mut ra = r0;
    while ra < r1 {
        let m = (r1 - ra).min(L);
        group_gradient::<ISA>(net, w, batch, lp, ra, m, sc, &mut sums);
        ra += L;
    }
    let mut mlp = Vec::with_capacity(net.mlp_param_count());
    sc.g.flatten(&mut mlp);
    let (corner, val, block_start) = sc.grid.grouped();
    ChunkGrad {
        bce: sums.bce,
        sl1: sums.sl1,
        eik: sums.eik,
        mlp,
        corner,
        val,
        block_start,
    }
}

simd_dispatch!(fn chunk_gradient_dispatched(
    net: &Network<f32>,
    w: &Weights,
    batch: &Batch<f32>,
    lp: &LossParams,
    r0: usize,
    r1: usize,
    sc: &mut Scratch,
) -> ChunkGrad<f32> => chunk_gradient::<ISA>);

/// Per-thread scratch of the training kernel, kept from one batch to the
/// next so that a training step allocates and clears no buffers. Holds one
/// slot per thread of the rayon pool it was made in; its state never changes
/// a result (every chunk starts from zeroed accumulators).
pub(crate) struct PaperWorkspace {
    slots: Vec<Mutex<Option<Scratch>>>,
}

impl PaperWorkspace {
    /// One empty slot per thread of the current rayon pool.
    pub(crate) fn new() -> Self {
        PaperWorkspace {
            slots: (0..rayon::current_num_threads())
                .map(|_| Mutex::new(None))
                .collect(),
        }
    }

    /// Runs `f` on this thread's scratch, made (or remade) for `shape`:
    /// surface and free samples per ray, and grid corners.
    fn with_scratch<R>(
        &self,
        shape: (usize, usize, usize),
        f: impl FnOnce(&mut Scratch) -> R,
    ) -> R {
        let i = rayon::current_thread_index().unwrap_or(0) % self.slots.len();
        // A poisoned slot only means a panic elsewhere left it; its buffers
        // are rebuilt or cleared before use either way.
        let mut slot = self.slots[i].lock().unwrap_or_else(|e| e.into_inner());
        if slot.as_ref().is_none_or(|sc| sc.shape != shape) {
            let (spr, fpr, n_corners) = shape;
            *slot = Some(Scratch::new(spr, fpr, n_corners));
        }
        f(slot.as_mut().expect("scratch was just made"))
    }
}

/// Chunk gradients of a batch in chunk order (parallel), or `None` when the
/// network does not have the paper shape. `ws` is best made in the rayon
/// pool this runs in (made elsewhere, threads may share a slot and wait).
pub(crate) fn batch_chunks(
    net: &Network<f32>,
    batch: &Batch<f32>,
    lp: &LossParams,
    ws: &PaperWorkspace,
) -> Option<Vec<ChunkGrad<f32>>> {
    if !is_paper_shape(&net.shape) || batch.n_rays == 0 {
        return None;
    }
    let w = Weights::new(net);
    let shape = (
        batch.surf_per_ray,
        batch.free_per_ray,
        net.geom.nx * net.geom.ny,
    );
    let n_chunks = batch.n_rays.div_ceil(PAPER_CHUNK_RAYS);
    Some(
        (0..n_chunks)
            .into_par_iter()
            .map(|c| {
                let r0 = c * PAPER_CHUNK_RAYS;
                let r1 = (r0 + PAPER_CHUNK_RAYS).min(batch.n_rays);
                ws.with_scratch(shape, |sc| {
                    chunk_gradient_dispatched(net, &w, batch, lp, r0, r1, sc)
                })
            })
            .collect(),
    )
}

/// Loss and full gradient of `batch` with the specialized f32 kernel used in
/// training (for tests against the generic f64 path), or `None` when the
/// network does not have the paper shape.
pub fn loss_and_gradient_paper(
    net: &Network<f32>,
    batch: &Batch<f32>,
    lp: &LossParams,
) -> Option<Gradient> {
    let chunks = batch_chunks(net, batch, lp, &PaperWorkspace::new())?;
    Some(reduce_chunks(net, batch, lp, &chunks))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lane::isa;

    fn located<const ISA: u8>(
        geom: &GridGeom,
        x: &[f32; L],
        y: &[f32; L],
    ) -> ([u32; L], [u32; 32]) {
        let z = V::splat(-1.0);
        let mut t = SdfTape {
            cell: [7; L],
            bw: [z; 4],
            z: [z; D],
            rstd: z,
            h: [[z; W]; NS],
            s: z,
        };
        locate_lanes::<ISA>(geom, x, y, &mut t);
        let bits = std::array::from_fn(|i| t.bw[i / L].0[i % L].to_bits());
        (t.cell, bits)
    }

    #[test]
    fn both_cell_paths_give_the_same_bits_inside_on_and_outside_the_grid() {
        if crate::lane::detected_simd_level() < crate::lane::SimdLevel::Avx2Fma {
            return;
        }
        let geom = GridGeom::new([-1.1, -0.7], 0.1, 31, 17);
        // Edges, corners, just outside, far outside, NaN and infinities,
        // then a sweep across the grid and past its far edges.
        let special = [
            -1.1,
            -0.7,
            -1.2,
            1.9,
            2.0,
            0.9,
            1.0,
            -1.0e30,
            1.0e30,
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            -0.0,
            0.0,
        ];
        let mut xs: Vec<f32> = special.to_vec();
        xs.extend((0..400).map(|k| -1.3 + 0.00937 * k as f32));
        let mut checked = 0;
        for i in 0..xs.len() {
            let x: [f32; L] = std::array::from_fn(|l| xs[(i + 3 * l) % xs.len()]);
            let y: [f32; L] = std::array::from_fn(|l| xs[(5 * i + 7 * l + 1) % xs.len()]);
            let fast = located::<{ isa::AVX2 }>(&geom, &x, &y);
            let reference = located::<{ isa::PORTABLE }>(&geom, &x, &y);
            assert_eq!(fast, reference, "points x {x:?} y {y:?}");
            checked += fast.0.iter().filter(|&&c| c != u32::MAX).count();
        }
        assert!(checked > 1000, "only {checked} lanes inside the grid");
    }
}
