//! Loss and gradient of a training batch for any network size, in lanes of
//! any [`Lane`] type (`f64` for finite-difference checks, `F32s<8>` in
//! training): hand-written forward and backward passes, parallel over fixed
//! chunks of rays, reduced in chunk order (the result does not depend on the
//! thread count).

use crate::lane::{Lane, Real, simd_dispatch};
use crate::loss::{
    Batch, ChunkGrad, GRID_BLOCK_SHIFT, Gradient, LossParams, LossTerms, SampleCounts, bce_logits,
    is_eikonal_sample, reduce_chunks, sigmoid,
};
use crate::net::{
    MlpGrad, Network, PsdfTape, SdfTape, psdf_backward, psdf_forward, sdf_backward, sdf_forward,
};
use rayon::prelude::*;

/// Rays per parallel chunk (fixed: it defines the reduction order).
pub const CHUNK_RAYS: usize = 32;
/// Lanes of the training kernel (fixed: it defines the summation order).
pub const TRAIN_LANES: usize = 8;

/// Gradient of one chunk of rays `r0..r1`.
#[inline(always)]
fn chunk_gradient<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    lp: &LossParams,
    r0: usize,
    r1: usize,
) -> ChunkGrad<V::S> {
    type S<V> = <V as Lane>::S;
    let n = SampleCounts::of(batch, lp);
    let pel = net.shape.pe_len();
    let k = S::<V>::from_f64(lp.bce_scale);
    let zero = V::S::zero();
    let mut g = MlpGrad::<V>::new(net);
    let mut out = ChunkGrad {
        bce: 0.0,
        sl1: 0.0,
        eik: 0.0,
        mlp: vec![0.0; net.mlp_param_count()],
        corner: Vec::new(),
        val: Vec::new(),
        block_start: Vec::new(),
    };
    let mut tapes: Vec<SdfTape<V>> = (0..5).map(|_| SdfTape::new(net.sdf.len())).collect();
    let mut ptape = PsdfTape::<V>::new(net.psdf.len());
    let (corner, val) = (&mut out.corner, &mut out.val);
    let mut push = |_l: usize, c: usize, gv: &[V::S]| {
        if gv.iter().any(|v| *v != V::S::zero()) {
            corner.push(c as u32);
            val.extend_from_slice(gv);
        }
    };
    // Surface samples.
    let (s0, s1) = (r0 * batch.surf_per_ray, r1 * batch.surf_per_ray);
    let eps = S::<V>::from_f64(lp.eikonal_eps);
    let wbce = S::<V>::from_f64(1.0 / n.all);
    let lw = LossWeights {
        k,
        wbce,
        wsl1: S::<V>::from_f64(1.0 / n.surface),
        weik: S::<V>::from_f64(lp.eikonal_weight / n.eikonal),
        inv2eps: S::<V>::from_f64(0.5 / lp.eikonal_eps),
    };
    let mut pe_buf = [V::splat(zero); crate::net::MAX_WIDTH];
    let mut i = s0;
    while i < s1 {
        let m = (s1 - i).min(V::N);
        let t = surface_forward(
            net,
            batch,
            i,
            m,
            eps,
            &mut pe_buf[..pel],
            &mut tapes,
            &mut ptape,
        );
        let mut ds0 = V::splat(zero);
        let mut dp = V::splat(zero);
        let mut de = [V::splat(zero); 4];
        for l in 0..m {
            let sums = [&mut out.bce, &mut out.sl1, &mut out.eik];
            let eikonal = is_eikonal_sample((i + l) % batch.surf_per_ray, lp.eikonal_stride);
            surface_lane_losses(
                l,
                eikonal,
                &tapes,
                &ptape,
                t.get(l),
                &lw,
                sums,
                &mut ds0,
                &mut dp,
                &mut de,
            );
        }
        for p in 0..4 {
            sdf_backward(net, &tapes[p + 1], de[p], None, &mut g, &mut push);
        }
        let mut demb = [V::splat(zero); crate::net::MAX_WIDTH];
        let e = net.shape.sdf_width;
        psdf_backward(net, &ptape, dp, &mut g, &mut demb[..e]);
        sdf_backward(net, &tapes[0], ds0, Some(&demb[..e]), &mut g, &mut push);
        i += V::N;
    }
    // Free samples.
    let (f0, f1) = (r0 * batch.free_per_ray, r1 * batch.free_per_ray);
    free_samples(
        net,
        batch,
        f0,
        f1,
        k,
        wbce,
        &mut tapes[0],
        &mut g,
        &mut push,
        &mut out.bce,
    );
    g.add_to(&mut out.mlp);
    out
}

/// Forward passes of the surface samples `i .. i + m` (lanes past `m`
/// repeat the last sample): SDF (`tapes[0]`), PSDF (`ptape`, ray encodings
/// in `pe`) and the four Eikonal probes at `eps` metres (+x, -x, +y, -y:
/// `tapes[1..5]`). Returns the samples' targets.
#[inline(always)]
fn surface_forward<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    i: usize,
    m: usize,
    eps: V::S,
    pe: &mut [V],
    tapes: &mut [SdfTape<V>],
    ptape: &mut PsdfTape<V>,
) -> V {
    let zero = V::S::zero();
    let pel = pe.len();
    let mut xs = [zero; 16];
    let mut ys = [zero; 16];
    let mut t = V::splat(zero);
    for l in 0..V::N {
        let j = i + l.min(m - 1);
        xs[l] = batch.surf_x[j];
        ys[l] = batch.surf_y[j];
        t.set(l, batch.surf_t[j]);
        let r = j / batch.surf_per_ray;
        for (q, p) in pe.iter_mut().enumerate() {
            p.set(l, batch.ray_pe[r * pel + q]);
        }
    }
    let n = V::N;
    sdf_forward(net, &xs[..n], &ys[..n], &mut tapes[0]);
    psdf_forward(net, &tapes[0], pe, ptape);
    // Eikonal probes: +x, -x, +y, -y.
    let mut px = xs;
    let mut py = ys;
    for (p, (dx, dy)) in [(eps, zero), (-eps, zero), (zero, eps), (zero, -eps)]
        .into_iter()
        .enumerate()
    {
        for l in 0..n {
            px[l] = xs[l] + dx;
            py[l] = ys[l] + dy;
        }
        sdf_forward(net, &px[..n], &py[..n], &mut tapes[p + 1]);
    }
    t
}

/// Loss constants of a batch: BCE slope `k` and the per-sample weights of
/// the BCE, SmoothL1 and Eikonal terms, and `1 / (2 eikonal_eps)` (1/m).
struct LossWeights<S> {
    k: S,
    wbce: S,
    wsl1: S,
    weik: S,
    inv2eps: S,
}

/// Losses of lane `l` of a group of surface samples (target `tl`, SDF
/// evaluations `tapes[0]` and its four Eikonal probes `tapes[1..5]`, PSDF
/// `ptape`): adds BCE, SmoothL1 and, if `eikonal`, the squared Eikonal
/// residual to `sums`, and sets lane `l` of dL/ds (`ds0`), dL/dpsdf (`dp`)
/// and dL/d(probe) (`de`, left at zero without the Eikonal term).
#[inline(always)]
fn surface_lane_losses<V: Lane>(
    l: usize,
    eikonal: bool,
    tapes: &[SdfTape<V>],
    ptape: &PsdfTape<V>,
    tl: V::S,
    lw: &LossWeights<V::S>,
    sums: [&mut f64; 3],
    ds0: &mut V,
    dp: &mut V,
    de: &mut [V; 4],
) {
    type S<V> = <V as Lane>::S;
    let zero = V::S::zero();
    let s = tapes[0].s.get(l);
    // BCE on occupancy.
    let (lb, dz) = bce_logits(-lw.k * s, sigmoid(-lw.k * tl));
    *sums[0] += lb.to_f64();
    ds0.set(l, -lw.k * dz * lw.wbce);
    // SmoothL1 on the PSDF.
    let e = ptape.p.get(l) - tl;
    let one = S::<V>::from_f64(1.0);
    let (ls, dls) = if e < one && e > -one {
        (S::<V>::from_f64(0.5) * e * e, e)
    } else if e >= one {
        (e - S::<V>::from_f64(0.5), one)
    } else {
        (-e - S::<V>::from_f64(0.5), -one)
    };
    *sums[1] += ls.to_f64();
    dp.set(l, dls * lw.wsl1);
    if !eikonal {
        return;
    }
    // Eikonal.
    let gx = (tapes[1].s.get(l) - tapes[2].s.get(l)) * lw.inv2eps;
    let gy = (tapes[3].s.get(l) - tapes[4].s.get(l)) * lw.inv2eps;
    let gn = (gx * gx + gy * gy).sqrt();
    let r = one - gn;
    *sums[2] += (r * r).to_f64();
    if gn > zero {
        let dg = S::<V>::from_f64(-2.0) * r * lw.weik;
        let cx = dg * gx / gn * lw.inv2eps;
        let cy = dg * gy / gn * lw.inv2eps;
        de[0].set(l, cx);
        de[1].set(l, -cx);
        de[2].set(l, cy);
        de[3].set(l, -cy);
    }
}

/// BCE gradient of the free samples `f0..f1` (target: free), in groups of
/// `V::N`; adds the loss to `bce`.
#[inline(always)]
fn free_samples<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    f0: usize,
    f1: usize,
    k: V::S,
    wbce: V::S,
    tape: &mut SdfTape<V>,
    g: &mut MlpGrad<V>,
    push: &mut impl FnMut(usize, usize, &[V::S]),
    bce: &mut f64,
) {
    let zero = V::S::zero();
    let mut i = f0;
    while i < f1 {
        let m = (f1 - i).min(V::N);
        let mut xs = [zero; 16];
        let mut ys = [zero; 16];
        for l in 0..V::N {
            let j = i + l.min(m - 1);
            xs[l] = batch.free_x[j];
            ys[l] = batch.free_y[j];
        }
        let n = V::N;
        sdf_forward(net, &xs[..n], &ys[..n], tape);
        let mut ds = V::splat(zero);
        for l in 0..m {
            let s = tape.s.get(l);
            let (lb, dz) = bce_logits(-k * s, zero);
            *bce += lb.to_f64();
            ds.set(l, -k * dz * wbce);
        }
        sdf_backward(net, tape, ds, None, g, push);
        i += V::N;
    }
}

simd_dispatch!(fn chunk_gradient_dispatched<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    lp: &LossParams,
    r0: usize,
    r1: usize,
) -> ChunkGrad<V::S> => chunk_gradient::<V>);

/// Chunk gradients of a batch in chunk order (parallel), each chunk's grid
/// entries grouped by blocks of `1 << GRID_BLOCK_SHIFT` corners (see
/// [`ChunkGrad`]).
pub(crate) fn batch_chunks<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    lp: &LossParams,
) -> Vec<ChunkGrad<V::S>> {
    let n_chunks = batch.n_rays.div_ceil(CHUNK_RAYS);
    (0..n_chunks)
        .into_par_iter()
        .map(|c| {
            let r0 = c * CHUNK_RAYS;
            let r1 = (r0 + CHUNK_RAYS).min(batch.n_rays);
            let mut c = chunk_gradient_dispatched::<V>(net, batch, lp, r0, r1);
            let corners = net.geom.nx * net.geom.ny;
            c.group_by_block(net.shape.feature_dim, GRID_BLOCK_SHIFT, corners);
            c
        })
        .collect()
}

/// Loss and full gradient of `batch` in lanes of type `V` (e.g. `f64` for
/// finite-difference checks, `F32s<8>` as in training).
pub fn loss_and_gradient<V: Lane>(
    net: &Network<V::S>,
    batch: &Batch<V::S>,
    lp: &LossParams,
) -> Gradient {
    let chunks = batch_chunks::<V>(net, batch, lp);
    reduce_chunks(net, batch, lp, &chunks)
}

/// Loss only (no gradient), in lanes of type `V`.
pub fn loss<V: Lane>(net: &Network<V::S>, batch: &Batch<V::S>, lp: &LossParams) -> LossTerms {
    loss_and_gradient::<V>(net, batch, lp).loss
}
