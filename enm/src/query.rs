//! Batched f32 query kernel (the ENM-MCL hot path) and the plain scalar
//! reference it is tested against.
//!
//! Layout: structure of arrays. A chunk of queries is first classified (cell,
//! bilinear fractions, known/unknown); unknown queries get
//! [`crate::UNKNOWN_DISTANCE`] and skip the MLPs, the known ones are packed
//! into groups of [`LANES`] and run through the network in SIMD lanes. The
//! result of a query never depends on the other queries in its group, on the
//! chunking or on the thread count, and the SIMD and portable builds of the
//! kernel are bit-identical (only exactly rounded operations, fixed order).

use crate::UNKNOWN_DISTANCE;
use crate::lane::{F32s, Lane, simd_dispatch};
use crate::net::{MAX_WIDTH, Network, positional_encoding};
use crate::paper_kernel::{D, GROUP, GroupWork, PaperNet};
use rayon::prelude::*;
use std::cell::RefCell;

/// Queries per SIMD group.
pub const LANES: usize = 16;
/// Queries per parallel chunk.
pub const CHUNK: usize = 2048;

type V = F32s<LANES>;

/// Per-corner flag: is the cell whose lower-left corner has this index known
/// (at least one of its four corners has a non-zero feature)?
pub fn known_cells(net: &Network<f32>) -> Vec<bool> {
    let d = net.shape.feature_dim;
    let nx = net.geom.nx;
    let ny = net.geom.ny;
    let nz: Vec<bool> = net
        .features
        .chunks_exact(d)
        .map(|f| f.iter().any(|v| *v != 0.0))
        .collect();
    let mut known = vec![false; nx * ny];
    for iy in 0..ny.saturating_sub(1) {
        for ix in 0..nx.saturating_sub(1) {
            let c = iy * nx + ix;
            known[c] = nz[c] || nz[c + 1] || nz[c + nx] || nz[c + nx + 1];
        }
    }
    known
}

// Cody-Waite split of pi/2 and minimax polynomials on [-pi/4, pi/4].
const TWO_OVER_PI: f32 = std::f32::consts::FRAC_2_PI;
const PIO2_1: f32 = 1.570_312_5;
const PIO2_2: f32 = 4.837_513e-4;
const PIO2_3: f32 = 7.549_79e-8;
const S1: f32 = -1.666_665_5e-1;
const S2: f32 = 8.332_161e-3;
const S3: f32 = -1.951_529_6e-4;
const C1: f32 = 4.166_664_6e-2;
const C2: f32 = -1.388_731_6e-3;
const C3: f32 = 2.443_315_7e-5;

/// Lane-wise (sin x, cos x) for moderate |x| (|x| < 1e4 keeps ~1 ulp).
#[inline(always)]
pub fn sincos<const L: usize>(x: F32s<L>) -> (F32s<L>, F32s<L>) {
    let mut s = [0.0f32; L];
    let mut c = [0.0f32; L];
    for l in 0..L {
        let xv = x.0[l];
        let k = (xv * TWO_OVER_PI).round_ties_even();
        let mut r = k.mul_add(-PIO2_1, xv);
        r = k.mul_add(-PIO2_2, r);
        r = k.mul_add(-PIO2_3, r);
        let q = k as i32;
        let r2 = r * r;
        let ps = S3.mul_add(r2, S2).mul_add(r2, S1) * r2;
        let sv = ps.mul_add(r, r);
        let pc = C3.mul_add(r2, C2).mul_add(r2, C1) * (r2 * r2);
        let cv = (-0.5f32).mul_add(r2, 1.0) + pc;
        let (sv, cv) = if q & 1 != 0 { (cv, sv) } else { (sv, cv) };
        s[l] = if q & 2 != 0 { -sv } else { sv };
        c[l] = if (q + 1) & 2 != 0 { -cv } else { cv };
    }
    (F32s(s), F32s(c))
}

/// Per-group lane buffers, reused across groups (no zeroing per group).
struct GroupScratch {
    f: [V; MAX_WIDTH],
    a: [V; MAX_WIDTH],
    b: [V; MAX_WIDTH],
    x: [V; MAX_WIDTH],
    y: [V; MAX_WIDTH],
}

/// Scratch buffers for one chunk.
struct Scratch {
    group: Box<GroupScratch>,
    work: Box<GroupWork>,
    idx: Vec<u32>,
    feat: Vec<[f32; 4]>,
    cell: Vec<u32>,
    fx: Vec<f32>,
    fy: Vec<f32>,
    /// Truncated queries: SDF embeddings and query indices of the survivors.
    emb: Vec<[f32; 4]>,
    surv: Vec<u32>,
}

impl Scratch {
    fn new() -> Self {
        let z = V::splat(0.0);
        Scratch {
            group: Box::new(GroupScratch {
                f: [z; MAX_WIDTH],
                a: [z; MAX_WIDTH],
                b: [z; MAX_WIDTH],
                x: [z; MAX_WIDTH],
                y: [z; MAX_WIDTH],
            }),
            work: GroupWork::new(),
            idx: Vec::with_capacity(CHUNK),
            feat: Vec::with_capacity(CHUNK),
            cell: Vec::with_capacity(CHUNK),
            fx: Vec::with_capacity(CHUNK),
            fy: Vec::with_capacity(CHUNK),
            emb: Vec::new(),
            surv: Vec::new(),
        }
    }
}

/// Evaluates one chunk. `angles`/`psdf` are `None` for SDF-only queries.
#[inline(always)]
fn chunk_kernel_generic(
    net: &Network<f32>,
    known: &[bool],
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sdf: &mut [f32],
    psdf: Option<&mut [f32]>,
    sc: &mut Scratch,
) {
    let mut psdf = psdf;
    sc.idx.clear();
    sc.cell.clear();
    sc.fx.clear();
    sc.fy.clear();
    for i in 0..xs.len() {
        let ok_angle = angles.is_none_or(|a| a[i].is_finite());
        let loc = net.geom.locate(xs[i], ys[i]);
        match loc {
            Some((c, fx, fy)) if ok_angle && known[c] => {
                sc.idx.push(i as u32);
                sc.cell.push(c as u32);
                sc.fx.push(fx);
                sc.fy.push(fy);
            }
            _ => {
                sdf[i] = UNKNOWN_DISTANCE;
                if let Some(p) = psdf.as_deref_mut() {
                    p[i] = UNKNOWN_DISTANCE;
                }
            }
        }
    }
    let n = sc.idx.len();
    let mut g = 0;
    while g < n {
        let m = (n - g).min(LANES);
        let mut cell = [0u32; LANES];
        let mut fx = V::splat(0.0);
        let mut fy = V::splat(0.0);
        let mut ang = V::splat(0.0);
        for l in 0..LANES {
            // Pad a partial group with copies of its last query.
            let j = g + l.min(m - 1);
            cell[l] = sc.cell[j];
            fx.0[l] = sc.fx[j];
            fy.0[l] = sc.fy[j];
            if let Some(a) = angles {
                ang.0[l] = a[sc.idx[j] as usize];
            }
        }
        let (s, p) = eval_group(net, &mut sc.group, &cell, fx, fy, angles.map(|_| ang));
        for l in 0..m {
            let i = sc.idx[g + l] as usize;
            sdf[i] = s.0[l];
            if let Some(pp) = psdf.as_deref_mut() {
                pp[i] = p.0[l];
            }
        }
        g += LANES;
    }
}

/// The paper-size kernel of one chunk: one branch-free pass locates every
/// query, interpolates its features and compacts the known ones (inside the
/// grid, a cell with a non-zero corner, finite angle); then groups of
/// [`GROUP`] known queries run through [`crate::paper_kernel::eval_group`].
#[inline(always)]
fn chunk_kernel_paper<const ISA: u8>(
    net: &Network<f32>,
    pn: &PaperNet,
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sdf: &mut [f32],
    psdf: Option<&mut [f32]>,
    sc: &mut Scratch,
) {
    let mut psdf = psdf;
    let n = locate_known::<ISA>(net, xs, ys, angles, sdf, psdf.as_deref_mut(), sc);
    let mut g0 = 0;
    while g0 < n {
        let m = (n - g0).min(GROUP);
        let g = gather_group(&sc.feat, &sc.idx, angles, g0, m);
        let mut s = [0.0f32; GROUP];
        let mut p = [0.0f32; GROUP];
        crate::paper_kernel::eval_group::<ISA>(
            pn,
            &g.rows,
            angles.map(|_| &g.ang),
            &mut s,
            &mut p,
            &mut sc.work,
        );
        scatter_group(&sc.idx[g0..g0 + m], &s, &p, sdf, psdf.as_deref_mut());
        g0 += GROUP;
    }
}

/// The inputs of one full group of [`GROUP`] queries, per lane.
struct GroupInput {
    /// Interpolated grid features, or SDF embeddings.
    rows: [[f32; D]; GROUP],
    /// Map-frame ray angles, radians (zero for SDF-only queries).
    ang: [f32; GROUP],
}

/// One full group of compacted queries, entries `start .. start + k`
/// (`1 <= k <= GROUP`): their rows of `rows` (interpolated features or SDF
/// embeddings) and, with `angles`, the map-frame angles (radians) of their
/// queries `idx[j]`. A partial group is padded with copies of its last
/// query.
#[inline(always)]
fn gather_group(
    rows: &[[f32; D]],
    idx: &[u32],
    angles: Option<&[f32]>,
    start: usize,
    k: usize,
) -> GroupInput {
    let mut g = GroupInput {
        rows: [[0.0f32; D]; GROUP],
        ang: [0.0f32; GROUP],
    };
    for l in 0..GROUP {
        // Pad a partial group with copies of its last query.
        let j = start + l.min(k - 1);
        g.rows[l] = rows[j];
        if let Some(a) = angles {
            g.ang[l] = a[idx[j] as usize];
        }
    }
    g
}

/// Writes the results of the queries `idx` (the real lanes of a group, in
/// lane order) to their places: SDF `s` into `sdf` and, if given, PSDF `p`
/// into `psdf` (metres).
#[inline(always)]
fn scatter_group(idx: &[u32], s: &[f32], p: &[f32], sdf: &mut [f32], psdf: Option<&mut [f32]>) {
    let mut psdf = psdf;
    for (l, &i) in idx.iter().enumerate() {
        let i = i as usize;
        sdf[i] = s[l];
        if let Some(pp) = psdf.as_deref_mut() {
            pp[i] = p[l];
        }
    }
}

/// Pass 1 of the paper-size kernel (vectorizable): the cell index plus one
/// (`sc.cell`) and the bilinear fractions (`sc.fx`, `sc.fy`) of every query;
/// outside points (and non-finite angles) get 0, and are dropped in pass 2.
#[inline(always)]
fn locate_cells(
    net: &Network<f32>,
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sc: &mut Scratch,
) {
    let g = &net.geom;
    let (nx, ny) = (g.nx, g.ny);
    let (mx, my) = ((nx - 1) as f32, (ny - 1) as f32);
    let n_all = xs.len();
    sc.cell.resize(n_all, 0);
    sc.fx.resize(n_all, 0.0);
    sc.fy.resize(n_all, 0.0);
    // Branch-free so that it vectorizes: `&` instead of `&&`, i32 indices
    // (the grid has fewer than 2^31 cells), a select for the cell.
    let (ox, oy, ir) = (g.origin[0], g.origin[1], g.inv_res);
    let nxi = nx as i32;
    let (xs, ys) = (&xs[..n_all], &ys[..n_all]);
    let (cell, fxs, fys) = (
        &mut sc.cell[..n_all],
        &mut sc.fx[..n_all],
        &mut sc.fy[..n_all],
    );
    for i in 0..n_all {
        // Same arithmetic as `GridGeom::locate` (NaN fails every test).
        let u = (xs[i] - ox) * ir;
        let v = (ys[i] - oy) * ir;
        let (fu, fv) = (u.floor(), v.floor());
        let inside = (u >= 0.0) & (v >= 0.0) & (fu < mx) & (fv < my);
        let c = (fv as i32)
            .wrapping_mul(nxi)
            .wrapping_add(fu as i32)
            .wrapping_add(1) as u32;
        cell[i] = if inside { c } else { 0 };
        fxs[i] = u - fu;
        fys[i] = v - fv;
    }
    if let Some(a) = angles {
        for (c, a) in cell.iter_mut().zip(&a[..n_all]) {
            if !a.is_finite() {
                *c = 0;
            }
        }
    }
}

/// Passes 1 and 2 of the paper-size kernel: every output is set to
/// [`UNKNOWN_DISTANCE`], and the `n` known queries (returned) are compacted
/// into `sc.idx` (query index) and `sc.feat` (interpolated features).
#[inline(always)]
fn locate_known<const ISA: u8>(
    net: &Network<f32>,
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sdf: &mut [f32],
    psdf: Option<&mut [f32]>,
    sc: &mut Scratch,
) -> usize {
    let mut psdf = psdf;
    let nx = net.geom.nx;
    let feats = &net.features;
    let n_all = xs.len();
    sc.idx.resize(n_all, 0);
    sc.feat.resize(n_all, [0.0; D]);
    locate_cells(net, xs, ys, angles, sc);
    // Pass 2: interpolation (with the grid rows of a later query prefetched)
    // and compaction of the known queries.
    const AHEAD: usize = 12;
    let mut n = 0;
    for i in 0..n_all {
        sdf[i] = UNKNOWN_DISTANCE;
        if let Some(p) = psdf.as_deref_mut() {
            p[i] = UNKNOWN_DISTANCE;
        }
        #[cfg(target_arch = "x86_64")]
        if ISA >= crate::lane::isa::AVX2 && i + AHEAD < n_all {
            let c = (sc.cell[i + AHEAD] as usize).saturating_sub(1);
            // SAFETY: prefetching has no effect on memory; the addresses
            // are inside the feature array (cell c and the row above).
            unsafe {
                use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
                _mm_prefetch::<_MM_HINT_T0>(feats.as_ptr().add(c * D) as *const i8);
                _mm_prefetch::<_MM_HINT_T0>(feats.as_ptr().add((c + nx) * D) as *const i8);
            }
        }
        // `cell` is 1 + the corner index, 0 for dropped queries.
        let inside = sc.cell[i] != 0;
        let c = (sc.cell[i] as usize).saturating_sub(1);
        let (fx, fy) = (sc.fx[i], sc.fy[i]);
        let r0 = &feats[c * D..(c + 2) * D];
        let r1 = &feats[(c + nx) * D..(c + nx + 2) * D];
        // Any non-zero feature (+0 and -0 count as zero), as `known_cells`.
        let mut bits = 0u32;
        for k in 0..2 * D {
            bits |= r0[k].to_bits() | r1[k].to_bits();
        }
        let nonzero = bits & 0x7fff_ffff != 0;
        let (gx, gy) = (1.0 - fx, 1.0 - fy);
        let (a00, a10, a01, a11) = (gx * gy, fx * gy, gx * fy, fx * fy);
        // w11*c11 + (w01*c01 + (w10*c10 + w00*c00)), fused, all D features
        // at once (per feature the same operations as a scalar chain).
        type F4 = F32s<4>;
        let row = |r: &[f32], o: usize| F32s([r[o], r[o + 1], r[o + 2], r[o + 3]]);
        let f = F4::fma_s(
            a11,
            row(r1, D),
            F4::fma_s(
                a01,
                row(r1, 0),
                F4::fma_s(a10, row(r0, D), F4::splat(a00) * row(r0, 0)),
            ),
        );
        sc.idx[n] = i as u32;
        sc.feat[n] = f.0;
        n += (inside && nonzero) as usize;
    }
    n
}

simd_dispatch!(
    /// Runs [`chunk_kernel_paper`] compiled for the best instruction set of
    /// the CPU (AVX-512, AVX2 + FMA or portable; runtime detection); all
    /// give identical bits.
    fn chunk_kernel_paper_dispatched(
        net: &Network<f32>,
        pn: &PaperNet,
        xs: &[f32],
        ys: &[f32],
        angles: Option<&[f32]>,
        sdf: &mut [f32],
        psdf: Option<&mut [f32]>,
        sc: &mut Scratch,
    ) -> () => chunk_kernel_paper::<ISA>
);

/// The truncated paper-size kernel of one chunk: the SDF branch for every
/// known query, then the PSDF branch only for the known queries with
/// `|sdf| < tau`, compacted into full groups. Skipped known queries get
/// `psdf = NaN`; unknown ones [`UNKNOWN_DISTANCE`] for both. Computed values
/// are bit-identical to [`chunk_kernel_paper`].
#[inline(always)]
fn chunk_kernel_paper_truncated<const ISA: u8>(
    net: &Network<f32>,
    pn: &PaperNet,
    xs: &[f32],
    ys: &[f32],
    angles: &[f32],
    tau: f32,
    sdf: &mut [f32],
    psdf: &mut [f32],
    sc: &mut Scratch,
) {
    let n = locate_known::<ISA>(net, xs, ys, Some(angles), sdf, Some(&mut *psdf), sc);
    sc.surv.clear();
    sc.emb.clear();
    // Survivors of partly skipped groups wait in `surv`/`emb` and run in
    // full groups; a group whose queries all survive runs at once.
    let mut pending = 0;
    let mut g0 = 0;
    while g0 < n {
        let m = (n - g0).min(GROUP);
        let g = gather_group(&sc.feat, &sc.idx, Some(angles), g0, m);
        let mut e = [[0.0f32; D]; GROUP];
        let (mut s, mut p) = ([0.0f32; GROUP], [0.0f32; GROUP]);
        let all = crate::paper_kernel::eval_group_truncated::<ISA>(
            pn,
            &g.rows,
            &g.ang,
            m,
            tau,
            &mut s,
            &mut p,
            &mut e,
            &mut sc.work,
        );
        if all {
            scatter_group(&sc.idx[g0..g0 + m], &s, &p, sdf, Some(&mut *psdf));
        } else {
            // Branch-free compaction (the survivors' NaN is overwritten
            // when their group runs).
            let mut cnt = sc.surv.len();
            sc.surv.resize(cnt + GROUP, 0);
            sc.emb.resize(cnt + GROUP, [0.0; D]);
            for l in 0..m {
                let i = sc.idx[g0 + l] as usize;
                sdf[i] = s[l];
                psdf[i] = f32::NAN;
                sc.surv[cnt] = i as u32;
                sc.emb[cnt] = e[l];
                cnt += (s[l].abs() < tau) as usize;
            }
            sc.surv.truncate(cnt);
            sc.emb.truncate(cnt);
        }
        g0 += GROUP;
        // Flush full groups of survivors (the last partial one at the end).
        while sc.surv.len() - pending >= GROUP || (g0 >= n && pending < sc.surv.len()) {
            let k = (sc.surv.len() - pending).min(GROUP);
            let e = gather_group(&sc.emb, &sc.surv, Some(angles), pending, k);
            let mut p = [0.0f32; GROUP];
            crate::paper_kernel::eval_psdf_group::<ISA>(pn, &e.rows, &e.ang, &mut p, &mut sc.work);
            for l in 0..k {
                psdf[sc.surv[pending + l] as usize] = p[l];
            }
            pending += k;
        }
    }
}

simd_dispatch!(
    /// Runs [`chunk_kernel_paper_truncated`] with the best instruction set
    /// of the CPU, as [`chunk_kernel_paper_dispatched`].
    fn chunk_kernel_paper_truncated_dispatched(
        net: &Network<f32>,
        pn: &PaperNet,
        xs: &[f32],
        ys: &[f32],
        angles: &[f32],
        tau: f32,
        sdf: &mut [f32],
        psdf: &mut [f32],
        sc: &mut Scratch,
    ) -> () => chunk_kernel_paper_truncated::<ISA>
);

simd_dispatch!(fn chunk_kernel_generic_dispatched(
    net: &Network<f32>,
    known: &[bool],
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sdf: &mut [f32],
    psdf: Option<&mut [f32]>,
    sc: &mut Scratch,
) -> () => chunk_kernel_generic);

/// Network evaluation for one full group of known points.
#[inline(always)]
fn eval_group(
    net: &Network<f32>,
    gs: &mut GroupScratch,
    cell: &[u32; LANES],
    fx: V,
    fy: V,
    ang: Option<V>,
) -> (V, V) {
    let d = net.shape.feature_dim;
    let nx = net.geom.nx;
    let one = V::splat(1.0);
    let gx = one - fx;
    let gy = one - fy;
    let w00 = gx * gy;
    let w10 = fx * gy;
    let w01 = gx * fy;
    let w11 = fx * fy;
    let z0 = V::splat(0.0);
    let GroupScratch { f, a, b, x, y } = gs;
    {
        // Per lane, the same fused operations in the same order as a
        // lane-wise fma chain: w11*c11 + (w01*c01 + (w10*c10 + w00*c00)).
        let feats = &net.features;
        for l in 0..LANES {
            let c = cell[l] as usize;
            let r0 = &feats[c * d..(c + 2) * d];
            let r1 = &feats[(c + nx) * d..(c + nx + 2) * d];
            let (a00, a10, a01, a11) = (w00.0[l], w10.0[l], w01.0[l], w11.0[l]);
            for k in 0..d {
                f[k].0[l] = a11.mul_add(
                    r1[d + k],
                    a01.mul_add(r1[k], a10.mul_add(r0[d + k], a00 * r0[k])),
                );
            }
        }
    }
    crate::net::layer_norm(&mut f[..], d, net.ln_eps);
    let mut cur_is_a = false; // current activations live in `f` first
    let mut width = d;
    for (k, layer) in net.sdf.iter().enumerate() {
        if k == 0 {
            layer.forward(&f[..width], &mut a[..layer.n_out], true);
            cur_is_a = true;
        } else if cur_is_a {
            layer.forward(&a[..width], &mut b[..layer.n_out], true);
            cur_is_a = false;
        } else {
            layer.forward(&b[..width], &mut a[..layer.n_out], true);
            cur_is_a = true;
        }
        width = layer.n_out;
    }
    let emb: &[V] = if net.sdf.is_empty() {
        &f[..width]
    } else if cur_is_a {
        &a[..width]
    } else {
        &b[..width]
    };
    let mut s = [z0];
    net.sdf_head.forward(emb, &mut s, false);
    let Some(ang) = ang else {
        return (s[0], z0);
    };
    // PSDF input: embedding ++ positional encoding.
    x[..width].copy_from_slice(emb);
    let (dy, dx) = sincos(ang);
    x[width] = dx;
    x[width + 1] = dy;
    let mut fr = 1.0f32;
    for k in 0..net.shape.pe_bands {
        let base = width + 2 + 4 * k;
        let (sx, cx) = sincos(dx * V::splat(fr));
        let (sy, cy) = sincos(dy * V::splat(fr));
        x[base] = sx;
        x[base + 1] = sy;
        x[base + 2] = cx;
        x[base + 3] = cy;
        fr *= 2.0;
    }
    let mut n_in = width + net.shape.pe_len();
    for layer in &net.psdf {
        layer.forward(&x[..n_in], &mut y[..layer.n_out], true);
        n_in = layer.n_out;
        x[..n_in].copy_from_slice(&y[..n_in]);
    }
    let mut p = [z0];
    net.psdf_head.forward(&x[..n_in], &mut p, false);
    (s[0], p[0])
}

/// Batched query over all inputs, parallel over chunks.
pub fn query(
    net: &Network<f32>,
    paper: Option<&PaperNet>,
    known: &[bool],
    xs: &[f32],
    ys: &[f32],
    angles: Option<&[f32]>,
    sdf: &mut [f32],
    psdf: Option<&mut [f32]>,
) {
    let n = xs.len();
    assert!(
        ys.len() == n && sdf.len() == n,
        "query slices must have equal lengths"
    );
    if let Some(a) = angles {
        assert!(a.len() == n, "query slices must have equal lengths");
    }
    let run = |off: usize, s: &mut [f32], p: Option<&mut [f32]>, sc: &mut Scratch| {
        let m = s.len();
        let a = angles.map(|a| &a[off..off + m]);
        if let Some(pn) = paper {
            let (x, y) = (&xs[off..off + m], &ys[off..off + m]);
            return chunk_kernel_paper_dispatched(net, pn, x, y, a, s, p, sc);
        }
        chunk_kernel_generic_dispatched(
            net,
            known,
            &xs[off..off + m],
            &ys[off..off + m],
            a,
            s,
            p,
            sc,
        );
    };
    for_each_chunk(sdf, psdf, run);
}

thread_local! {
    /// The scratch of this thread, kept between queries: building one zeroes
    /// and moves about 40 KB, which costs more than a query of a few hundred
    /// points. Every kernel writes what it reads, so a used scratch gives
    /// the same bits as a new one.
    static SCRATCH: RefCell<Option<Scratch>> = const { RefCell::new(None) };
}

/// Runs `f` with this thread's scratch (a new one if it is in use).
fn with_scratch<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut kept) => f(kept.get_or_insert_with(Scratch::new)),
        Err(_) => f(&mut Scratch::new()),
    })
}

/// Runs `run(offset, sdf, psdf, scratch)` on every chunk of [`CHUNK`]
/// queries (`offset`: index of the chunk's first query), in parallel when
/// there are several; `psdf`, if given, is split like `sdf`.
fn for_each_chunk<F>(sdf: &mut [f32], psdf: Option<&mut [f32]>, run: F)
where
    F: Fn(usize, &mut [f32], Option<&mut [f32]>, &mut Scratch) + Sync,
{
    let n = sdf.len();
    if n <= CHUNK {
        with_scratch(|sc| run(0, sdf, psdf, sc));
        return;
    }
    match psdf {
        Some(p) => {
            assert!(p.len() == n, "query slices must have equal lengths");
            sdf.par_chunks_mut(CHUNK)
                .zip(p.par_chunks_mut(CHUNK))
                .enumerate()
                .for_each(|(ci, (s, p))| with_scratch(|sc| run(ci * CHUNK, s, Some(p), sc)));
        }
        None => {
            sdf.par_chunks_mut(CHUNK)
                .enumerate()
                .for_each(|(ci, s)| with_scratch(|sc| run(ci * CHUNK, s, None, sc)));
        }
    }
}

/// Truncated batched query (see [`crate::Enm::query_batch_truncated`]),
/// parallel over chunks of [`CHUNK`].
pub fn query_truncated(
    net: &Network<f32>,
    paper: Option<&PaperNet>,
    known: &[bool],
    xs: &[f32],
    ys: &[f32],
    angles: &[f32],
    tau: f32,
    sdf: &mut [f32],
    psdf: &mut [f32],
) {
    let n = xs.len();
    assert!(
        ys.len() == n && angles.len() == n && sdf.len() == n && psdf.len() == n,
        "query slices must have equal lengths"
    );
    let run = |off: usize, s: &mut [f32], p: Option<&mut [f32]>, sc: &mut Scratch| {
        let p = p.expect("the PSDF chunks are split like the SDF chunks");
        let m = s.len();
        let (x, y, a) = (&xs[off..off + m], &ys[off..off + m], &angles[off..off + m]);
        if let Some(pn) = paper {
            return chunk_kernel_paper_truncated_dispatched(net, pn, x, y, a, tau, s, p, sc);
        }
        // Other sizes: the full generic kernel, then the skipped known
        // queries are marked (same values, no saving).
        chunk_kernel_generic_dispatched(net, known, x, y, Some(a), s, Some(&mut *p), sc);
        for i in 0..m {
            let is_known = a[i].is_finite()
                && net
                    .geom
                    .locate(x[i], y[i])
                    .is_some_and(|(c, _, _)| known[c]);
            if is_known && s[i].abs().partial_cmp(&tau) != Some(std::cmp::Ordering::Less) {
                p[i] = f32::NAN;
            }
        }
    };
    for_each_chunk(sdf, Some(psdf), run);
}

/// Plain scalar reference of one query (SDF, PSDF): straightforward f32 code
/// with separate multiply and add, libm sin/cos, no batching, no tricks.
/// Unknown space (outside the grid, or a cell whose four corners are all
/// zero) gives [`UNKNOWN_DISTANCE`] for both.
pub fn reference(net: &Network<f32>, x: f32, y: f32, angle: f32) -> (f32, f32) {
    let d = net.shape.feature_dim;
    let nx = net.geom.nx;
    let Some((c, fx, fy)) = net.geom.locate(x, y) else {
        return (UNKNOWN_DISTANCE, UNKNOWN_DISTANCE);
    };
    let corners = [c, c + 1, c + nx, c + nx + 1];
    let all_zero = corners
        .iter()
        .all(|&k| net.features[k * d..(k + 1) * d].iter().all(|v| *v == 0.0));
    if all_zero || !angle.is_finite() {
        return (UNKNOWN_DISTANCE, UNKNOWN_DISTANCE);
    }
    let w = [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ];
    let mut f = vec![0.0f32; d];
    for (k, &corner) in corners.iter().enumerate() {
        for i in 0..d {
            f[i] += w[k] * net.features[corner * d + i];
        }
    }
    let mean = f.iter().sum::<f32>() / d as f32;
    let var = f.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
    let r = 1.0 / (var + net.ln_eps).sqrt();
    let mut h: Vec<f32> = f.iter().map(|v| (v - mean) * r).collect();
    let dense = |l: &crate::net::Linear<f32>, x: &[f32], relu: bool| -> Vec<f32> {
        (0..l.n_out)
            .map(|o| {
                let mut acc = l.b[o];
                for i in 0..l.n_in {
                    acc += l.w[o * l.n_in + i] * x[i];
                }
                if relu { acc.max(0.0) } else { acc }
            })
            .collect()
    };
    for l in &net.sdf {
        h = dense(l, &h, true);
    }
    let s = dense(&net.sdf_head, &h, false)[0];
    let mut pe = vec![0.0f32; net.shape.pe_len()];
    positional_encoding(angle, net.shape.pe_bands, &mut pe);
    let mut x: Vec<f32> = h.iter().copied().chain(pe).collect();
    for l in &net.psdf {
        x = dense(l, &x, true);
    }
    let p = dense(&net.psdf_head, &x, false)[0];
    (s, p)
}
