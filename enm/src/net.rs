//! The ENM network: dense feature grid + SDF MLP + PSDF MLP, generic over the
//! scalar type, with hand-written lane-batched forward and backward passes.
//!
//! Conventions (map frame, metres):
//! - Grid corner `(ix, iy)` sits at `origin + (ix, iy) * res`. Features are
//!   stored row-major `[ny][nx][d]` (row = y index), i.e. tensor `[H, W, D]`.
//! - A point is in cell `(floor(u), floor(v))` with `u = (x - ox) * inv_res`,
//!   `v = (y - oy) * inv_res`; the cell must satisfy `0 <= ix < nx - 1`,
//!   `0 <= iy < ny - 1`, otherwise the point is outside the grid.
//! - Bilinear weights `w00 = (1-fx)(1-fy)`, `w10 = fx(1-fy)`, `w01 = (1-fx)fy`,
//!   `w11 = fx fy`.
//! - Layer norm without affine: `z = (f - mean) / sqrt(var + eps)`, biased
//!   variance. Any `eps > 0` maps zero features to a zero vector; the default
//!   `1e-5` is PyTorch's.
//! - Positional encoding of the unit direction `d = (cos a, sin a)`:
//!   `[dx, dy, sin(dx), sin(dy), cos(dx), cos(dy), sin(2dx), sin(2dy), cos(2dx),
//!   cos(2dy), ...]` up to band `2^(L-1)`: `2 + 4L` values.

use crate::lane::{Lane, Real};

/// Largest feature dimension / layer width supported by the kernels.
pub const MAX_WIDTH: usize = 32;

/// Grid geometry (map frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridGeom {
    /// Map-frame position of corner (0, 0), metres.
    pub origin: [f32; 2],
    /// Cell size, metres.
    pub res: f32,
    /// `1 / res` as stored (used by every evaluation path).
    pub inv_res: f32,
    /// Number of corners along x.
    pub nx: usize,
    /// Number of corners along y.
    pub ny: usize,
}

impl GridGeom {
    /// Creates a geometry; `inv_res` is derived from `res`.
    pub fn new(origin: [f32; 2], res: f32, nx: usize, ny: usize) -> Self {
        GridGeom {
            origin,
            res,
            inv_res: 1.0 / res,
            nx,
            ny,
        }
    }

    /// Locates a point: `(cell index of corner (ix, iy), fx, fy)` or `None`
    /// outside the grid (including non-finite input).
    #[inline(always)]
    pub fn locate(&self, x: f32, y: f32) -> Option<(usize, f32, f32)> {
        let u = (x - self.origin[0]) * self.inv_res;
        let v = (y - self.origin[1]) * self.inv_res;
        // `!(a >= b)` also rejects NaN.
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let fu = u.floor();
        let fv = v.floor();
        if !(fu < (self.nx - 1) as f32 && fv < (self.ny - 1) as f32) {
            return None;
        }
        let ix = fu as usize;
        let iy = fv as usize;
        Some((iy * self.nx + ix, u - fu, v - fv))
    }

    /// Map-frame bounds `(min_x, min_y, max_x, max_y)`, metres.
    pub fn bounds(&self) -> [f32; 4] {
        [
            self.origin[0],
            self.origin[1],
            self.origin[0] + (self.nx - 1) as f32 * self.res,
            self.origin[1] + (self.ny - 1) as f32 * self.res,
        ]
    }
}

/// A fully connected layer, weights row-major `[out][in]` (PyTorch layout).
#[derive(Clone, Debug, PartialEq)]
pub struct Linear<S> {
    /// Input width.
    pub n_in: usize,
    /// Output width.
    pub n_out: usize,
    /// `n_out * n_in` weights.
    pub w: Vec<S>,
    /// `n_out` biases.
    pub b: Vec<S>,
}

impl<S: Real> Linear<S> {
    /// Zero layer.
    pub fn zeros(n_in: usize, n_out: usize) -> Self {
        Linear {
            n_in,
            n_out,
            w: vec![S::zero(); n_in * n_out],
            b: vec![S::zero(); n_out],
        }
    }

    /// Converts the scalar type.
    pub fn cast<T: Real>(&self) -> Linear<T> {
        Linear {
            n_in: self.n_in,
            n_out: self.n_out,
            w: self.w.iter().map(|v| T::from_f64(v.to_f64())).collect(),
            b: self.b.iter().map(|v| T::from_f64(v.to_f64())).collect(),
        }
    }

    /// `y = W x + b`, optionally followed by ReLU. Accumulation order: bias
    /// first, then inputs 0, 1, ... with one fused multiply-add each.
    #[inline(always)]
    pub fn forward<V: Lane<S = S>>(&self, x: &[V], y: &mut [V], relu: bool) {
        let ni = self.n_in;
        let mut o = 0;
        // Four outputs at a time share each input load.
        while o + 4 <= self.n_out {
            let w0 = &self.w[o * ni..(o + 1) * ni];
            let w1 = &self.w[(o + 1) * ni..(o + 2) * ni];
            let w2 = &self.w[(o + 2) * ni..(o + 3) * ni];
            let w3 = &self.w[(o + 3) * ni..(o + 4) * ni];
            let mut a0 = V::splat(self.b[o]);
            let mut a1 = V::splat(self.b[o + 1]);
            let mut a2 = V::splat(self.b[o + 2]);
            let mut a3 = V::splat(self.b[o + 3]);
            for i in 0..ni {
                let xi = x[i];
                a0 = V::fma_s(w0[i], xi, a0);
                a1 = V::fma_s(w1[i], xi, a1);
                a2 = V::fma_s(w2[i], xi, a2);
                a3 = V::fma_s(w3[i], xi, a3);
            }
            if relu {
                a0 = a0.relu();
                a1 = a1.relu();
                a2 = a2.relu();
                a3 = a3.relu();
            }
            y[o] = a0;
            y[o + 1] = a1;
            y[o + 2] = a2;
            y[o + 3] = a3;
            o += 4;
        }
        while o < self.n_out {
            let w0 = &self.w[o * ni..(o + 1) * ni];
            let mut a0 = V::splat(self.b[o]);
            for i in 0..ni {
                a0 = V::fma_s(w0[i], x[i], a0);
            }
            y[o] = if relu { a0.relu() } else { a0 };
            o += 1;
        }
    }
}

/// Sizes of the network (see [`crate::ModelConfig`] for the user-facing form).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct NetShape {
    /// Features per grid corner (D).
    pub feature_dim: usize,
    /// Width of the SDF hidden layers.
    pub sdf_width: usize,
    /// Number of SDF hidden layers.
    pub sdf_layers: usize,
    /// Width of the PSDF hidden layers.
    pub psdf_width: usize,
    /// Number of PSDF hidden layers.
    pub psdf_layers: usize,
    /// Positional-encoding bands L.
    pub pe_bands: usize,
}

impl NetShape {
    /// Length of the positional encoding: `2 + 4 L`.
    pub fn pe_len(&self) -> usize {
        2 + 4 * self.pe_bands
    }
    /// Width of the PSDF input: SDF embedding ++ PE.
    pub fn psdf_in(&self) -> usize {
        self.sdf_width + self.pe_len()
    }
}

/// All parameters of an ENM.
#[derive(Clone, Debug, PartialEq)]
pub struct Network<S> {
    /// Sizes.
    pub shape: NetShape,
    /// Grid geometry.
    pub geom: GridGeom,
    /// Corner features `[ny][nx][d]`.
    pub features: Vec<S>,
    /// Layer-norm epsilon.
    pub ln_eps: S,
    /// SDF hidden layers (ReLU).
    pub sdf: Vec<Linear<S>>,
    /// SDF head (`sdf_width -> 1`, no activation).
    pub sdf_head: Linear<S>,
    /// PSDF hidden layers (ReLU).
    pub psdf: Vec<Linear<S>>,
    /// PSDF head (`psdf_width -> 1`, no activation).
    pub psdf_head: Linear<S>,
}

/// Positional encoding of direction angle `a` (radians) into `out`
/// (`2 + 4L` values, see the module docs), with libm sin/cos.
pub fn positional_encoding<S: Real>(a: S, bands: usize, out: &mut [S]) {
    let dx = a.cos();
    let dy = a.sin();
    out[0] = dx;
    out[1] = dy;
    let mut f = S::from_f64(1.0);
    for k in 0..bands {
        let base = 2 + 4 * k;
        out[base] = (f * dx).sin();
        out[base + 1] = (f * dy).sin();
        out[base + 2] = (f * dx).cos();
        out[base + 3] = (f * dy).cos();
        f = f * S::from_f64(2.0);
    }
}

impl<S: Real> Network<S> {
    /// A network with a zero grid and zero MLPs.
    pub fn zeros(shape: NetShape, geom: GridGeom, ln_eps: f64) -> Self {
        let mut sdf = Vec::new();
        let mut n_in = shape.feature_dim;
        for _ in 0..shape.sdf_layers {
            sdf.push(Linear::zeros(n_in, shape.sdf_width));
            n_in = shape.sdf_width;
        }
        let sdf_head = Linear::zeros(n_in, 1);
        let mut psdf = Vec::new();
        let mut n_in = shape.psdf_in();
        for _ in 0..shape.psdf_layers {
            psdf.push(Linear::zeros(n_in, shape.psdf_width));
            n_in = shape.psdf_width;
        }
        let psdf_head = Linear::zeros(n_in, 1);
        Network {
            shape,
            geom,
            features: vec![S::zero(); geom.nx * geom.ny * shape.feature_dim],
            ln_eps: S::from_f64(ln_eps),
            sdf,
            sdf_head,
            psdf,
            psdf_head,
        }
    }

    /// Converts the scalar type.
    pub fn cast<T: Real>(&self) -> Network<T> {
        Network {
            shape: self.shape,
            geom: self.geom,
            features: self
                .features
                .iter()
                .map(|v| T::from_f64(v.to_f64()))
                .collect(),
            ln_eps: T::from_f64(self.ln_eps.to_f64()),
            sdf: self.sdf.iter().map(|l| l.cast()).collect(),
            sdf_head: self.sdf_head.cast(),
            psdf: self.psdf.iter().map(|l| l.cast()).collect(),
            psdf_head: self.psdf_head.cast(),
        }
    }

    /// All MLP layers in the fixed parameter order used for gradients and
    /// Adam: SDF hidden layers, SDF head, PSDF hidden layers, PSDF head.
    pub fn layers(&self) -> Vec<&Linear<S>> {
        let mut v: Vec<&Linear<S>> = self.sdf.iter().collect();
        v.push(&self.sdf_head);
        v.extend(self.psdf.iter());
        v.push(&self.psdf_head);
        v
    }

    /// Mutable version of [`Network::layers`].
    pub fn layers_mut(&mut self) -> Vec<&mut Linear<S>> {
        let mut v: Vec<&mut Linear<S>> = self.sdf.iter_mut().collect();
        v.push(&mut self.sdf_head);
        v.extend(self.psdf.iter_mut());
        v.push(&mut self.psdf_head);
        v
    }

    /// Number of MLP parameters (weights and biases of every layer).
    pub fn mlp_param_count(&self) -> usize {
        self.layers().iter().map(|l| l.w.len() + l.b.len()).sum()
    }
}

/// Forward state of one lane-batch of SDF evaluations, kept for backward.
pub struct SdfTape<V: Lane> {
    /// Per lane: corner-(ix, iy) index into the corner array, or `usize::MAX`
    /// when outside the grid.
    pub cell: [usize; 16],
    /// Bilinear weights w00, w10, w01, w11.
    pub bw: [V; 4],
    /// Layer-norm output.
    pub z: [V; MAX_WIDTH],
    /// `1 / sqrt(var + eps)`.
    pub rstd: V,
    /// Hidden activations after ReLU, per layer.
    pub h: Vec<[V; MAX_WIDTH]>,
    /// SDF output.
    pub s: V,
}

/// Interpolated grid features for `V::N` points (lane `l` of `x`, `y`).
/// Returns cell indices (`usize::MAX` outside), bilinear weights, and the
/// features. Outside points get zero features and zero weights.
#[inline(always)]
pub fn interpolate<V: Lane>(
    net: &Network<V::S>,
    x: &[V::S],
    y: &[V::S],
    cell: &mut [usize; 16],
    bw: &mut [V; 4],
    f: &mut [V],
) where
    V::S: Real,
{
    let d = net.shape.feature_dim;
    let nx = net.geom.nx;
    let zero = V::S::zero();
    let one = V::S::from_f64(1.0);
    for i in 0..d {
        f[i] = V::splat(zero);
    }
    for k in 0..4 {
        bw[k] = V::splat(zero);
    }
    for l in 0..V::N {
        let loc = net
            .geom
            .locate(x[l].to_f64() as f32, y[l].to_f64() as f32)
            .map(|(c, _, _)| c);
        let Some(c) = loc else {
            cell[l] = usize::MAX;
            continue;
        };
        // Fractions in the scalar type (exact f64 for the gradient checks).
        let ox = V::S::from_f64(net.geom.origin[0] as f64);
        let oy = V::S::from_f64(net.geom.origin[1] as f64);
        let ir = V::S::from_f64(net.geom.inv_res as f64);
        let u = (x[l] - ox) * ir;
        let v = (y[l] - oy) * ir;
        let ix = c % nx;
        let iy = c / nx;
        let fx = u - V::S::from_f64(ix as f64);
        let fy = v - V::S::from_f64(iy as f64);
        cell[l] = c;
        let w00 = (one - fx) * (one - fy);
        let w10 = fx * (one - fy);
        let w01 = (one - fx) * fy;
        let w11 = fx * fy;
        bw[0].set(l, w00);
        bw[1].set(l, w10);
        bw[2].set(l, w01);
        bw[3].set(l, w11);
        let f00 = &net.features[c * d..c * d + d];
        let f10 = &net.features[(c + 1) * d..(c + 1) * d + d];
        let f01 = &net.features[(c + nx) * d..(c + nx) * d + d];
        let f11 = &net.features[(c + nx + 1) * d..(c + nx + 1) * d + d];
        for i in 0..d {
            let v = w11.fma(f11[i], w01.fma(f01[i], w10.fma(f10[i], w00 * f00[i])));
            f[i].set(l, v);
        }
    }
}

/// Layer norm without affine of `d` lane values in place; returns `rstd`.
#[inline(always)]
pub fn layer_norm<V: Lane>(f: &mut [V], d: usize, eps: V::S) -> V {
    let inv_d = V::splat(V::S::from_f64(1.0 / d as f64));
    let mut sum = f[0];
    for v in f.iter().take(d).skip(1) {
        sum = sum + *v;
    }
    let mean = sum * inv_d;
    let mut var = V::splat(V::S::zero());
    for v in f.iter_mut().take(d) {
        *v = *v - mean;
        var = V::fma(*v, *v, var);
    }
    let rstd = V::splat(V::S::from_f64(1.0)) / (V::fma(var, inv_d, V::splat(eps))).sqrt();
    for v in f.iter_mut().take(d) {
        *v = *v * rstd;
    }
    rstd
}

/// Backward of [`layer_norm`] over the first `d` lane values: from `dz`
/// (dL/d output), the forward's output `z` and its `rstd`, returns dL/d
/// input `df = rstd * (dz - mean(dz) - z * mean(dz . z))` (zero past `d`);
/// sums in ascending order.
#[inline(always)]
pub fn layer_norm_backward<V: Lane, const N: usize>(
    dz: &[V; N],
    z: &[V; N],
    rstd: V,
    d: usize,
) -> [V; N] {
    let zero = V::splat(V::S::zero());
    let inv_d = V::splat(V::S::from_f64(1.0 / d as f64));
    let mut sdz = zero;
    let mut sdzz = zero;
    for i in 0..d {
        sdz = sdz + dz[i];
        sdzz = V::fma(dz[i], z[i], sdzz);
    }
    let mdz = sdz * inv_d;
    let mdzz = sdzz * inv_d;
    let mut df = [zero; N];
    for i in 0..d {
        df[i] = rstd * (dz[i] - mdz - z[i] * mdzz);
    }
    df
}

/// SDF forward for a lane-batch of points, recording the tape.
#[inline(always)]
pub fn sdf_forward<V: Lane>(net: &Network<V::S>, x: &[V::S], y: &[V::S], tape: &mut SdfTape<V>) {
    let d = net.shape.feature_dim;
    interpolate(net, x, y, &mut tape.cell, &mut tape.bw, &mut tape.z);
    tape.rstd = layer_norm(&mut tape.z[..], d, net.ln_eps);
    for k in 0..net.sdf.len() {
        let layer = &net.sdf[k];
        let (done, rest) = tape.h.split_at_mut(k);
        let x: &[V] = if k == 0 {
            &tape.z[..d]
        } else {
            &done[k - 1][..layer.n_in]
        };
        layer.forward(x, &mut rest[0][..layer.n_out], true);
    }
    let prev: &[V] = match net.sdf.len() {
        0 => &tape.z[..d],
        k => &tape.h[k - 1][..net.shape.sdf_width],
    };
    let mut s = [V::splat(V::S::zero())];
    net.sdf_head.forward(prev, &mut s, false);
    tape.s = s[0];
}

impl<V: Lane> SdfTape<V> {
    /// Empty tape for a network with `layers` SDF layers.
    pub fn new(layers: usize) -> Self {
        let z = V::splat(V::S::zero());
        SdfTape {
            cell: [usize::MAX; 16],
            bw: [z; 4],
            z: [z; MAX_WIDTH],
            rstd: z,
            h: vec![[z; MAX_WIDTH]; layers],
            s: z,
        }
    }
}

/// Gradient accumulators for the MLP parameters, per lane (summed over lanes
/// at the end of a chunk in a fixed order).
pub struct MlpGrad<V: Lane> {
    /// One entry per layer (order of [`Network::layers`]): `(dW, db)`.
    pub layers: Vec<(Vec<V>, Vec<V>)>,
}

impl<V: Lane> MlpGrad<V> {
    /// Zero accumulators shaped like `net`.
    pub fn new(net: &Network<V::S>) -> Self {
        let z = V::splat(V::S::zero());
        MlpGrad {
            layers: net
                .layers()
                .iter()
                .map(|l| (vec![z; l.w.len()], vec![z; l.b.len()]))
                .collect(),
        }
    }

    /// Flattens into `out` (f64) in parameter order (per layer: weights, then
    /// biases), adding lane sums.
    pub fn add_to(&self, out: &mut [f64]) {
        let mut k = 0;
        for (w, b) in &self.layers {
            for v in w.iter().chain(b.iter()) {
                out[k] += v.sum_f64();
                k += 1;
            }
        }
    }
}

/// Backward through one ReLU linear layer (or a head without activation):
/// given `dy` (w.r.t. the layer output, post-activation), the layer input `x`
/// and output `y`, accumulates parameter gradients and writes `dx` (first
/// `need_dx` inputs) if requested.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn linear_backward<V: Lane>(
    layer: &Linear<V::S>,
    x: &[V],
    y: &[V],
    relu: bool,
    dy: &mut [V],
    gw: &mut [V],
    gb: &mut [V],
    dx: Option<(&mut [V], usize)>,
) {
    let ni = layer.n_in;
    let no = layer.n_out;
    if relu {
        for o in 0..no {
            dy[o] = dy[o].mask_pos(y[o]);
        }
    }
    for o in 0..no {
        let g = dy[o];
        gb[o] = gb[o] + g;
        let row = &mut gw[o * ni..(o + 1) * ni];
        for i in 0..ni {
            row[i] = V::fma(g, x[i], row[i]);
        }
    }
    if let Some((dx, need)) = dx {
        // dx[i] = sum_o w[o][i] dy[o], accumulated over o in ascending order;
        // the loop over i inside gives independent chains.
        let dx = &mut dx[..need];
        for v in dx.iter_mut() {
            *v = V::splat(V::S::zero());
        }
        for o in 0..no {
            let g = dy[o];
            let row = &layer.w[o * ni..o * ni + need];
            for (v, &w) in dx.iter_mut().zip(row) {
                *v = V::fma_s(w, g, *v);
            }
        }
    }
}

/// SDF backward for a lane-batch: `ds` is dL/ds, `dh_extra` (optional) adds
/// dL/d(last hidden layer) from the PSDF branch. Accumulates MLP gradients
/// into `g` (SDF layers are entries `0..=sdf_layers`) and calls
/// `grid(lane, corner_index, weight, dfeat)` for every touched corner.
#[inline(always)]
pub fn sdf_backward<V: Lane>(
    net: &Network<V::S>,
    tape: &SdfTape<V>,
    ds: V,
    dh_extra: Option<&[V]>,
    g: &mut MlpGrad<V>,
    grid_grad: &mut impl FnMut(usize, usize, &[V::S]),
) {
    let nl = net.sdf.len();
    let w = net.shape.sdf_width;
    let d = net.shape.feature_dim;
    let zero = V::splat(V::S::zero());
    // Head.
    let last: &[V] = if nl == 0 {
        &tape.z[..d]
    } else {
        &tape.h[nl - 1][..w]
    };
    let mut dh = [zero; MAX_WIDTH];
    {
        let (gw, gb) = &mut g.layers[nl];
        let mut dsv = [ds];
        linear_backward(
            &net.sdf_head,
            last,
            &[tape.s],
            false,
            &mut dsv,
            gw,
            gb,
            Some((&mut dh[..], last.len())),
        );
    }
    if let Some(extra) = dh_extra {
        for i in 0..last.len() {
            dh[i] = dh[i] + extra[i];
        }
    }
    for k in (0..nl).rev() {
        let layer = &net.sdf[k];
        let x: &[V] = if k == 0 {
            &tape.z[..d]
        } else {
            &tape.h[k - 1][..w]
        };
        let mut dx = [zero; MAX_WIDTH];
        let (gw, gb) = &mut g.layers[k];
        linear_backward(
            layer,
            x,
            &tape.h[k][..layer.n_out],
            true,
            &mut dh[..layer.n_out],
            gw,
            gb,
            Some((&mut dx[..], layer.n_in)),
        );
        let n = layer.n_in.min(MAX_WIDTH);
        dh[..n].copy_from_slice(&dx[..n]);
    }
    let df = layer_norm_backward(&dh, &tape.z, tape.rstd, d);
    let nx = net.geom.nx;
    let mut buf = [V::S::zero(); MAX_WIDTH];
    for l in 0..V::N {
        let c = tape.cell[l];
        if c == usize::MAX {
            continue;
        }
        for (k, corner) in [c, c + 1, c + nx, c + nx + 1].into_iter().enumerate() {
            let wk = tape.bw[k].get(l);
            for i in 0..d {
                buf[i] = wk * df[i].get(l);
            }
            grid_grad(l, corner, &buf[..d]);
        }
    }
}

/// Forward state of the PSDF branch.
pub struct PsdfTape<V: Lane> {
    /// Layer input (embedding ++ PE).
    pub input: [V; MAX_WIDTH],
    /// Hidden activations after ReLU.
    pub h: Vec<[V; MAX_WIDTH]>,
    /// Output.
    pub p: V,
}

impl<V: Lane> PsdfTape<V> {
    /// Empty tape.
    pub fn new(layers: usize) -> Self {
        let z = V::splat(V::S::zero());
        PsdfTape {
            input: [z; MAX_WIDTH],
            h: vec![[z; MAX_WIDTH]; layers],
            p: z,
        }
    }
}

/// PSDF forward. `pe` holds the positional encoding per input (lane vectors).
#[inline(always)]
pub fn psdf_forward<V: Lane>(net: &Network<V::S>, sdf: &SdfTape<V>, pe: &[V], t: &mut PsdfTape<V>) {
    let e = net.shape.sdf_width;
    let nl = net.sdf.len();
    let emb: &[V] = if nl == 0 {
        &sdf.z[..e]
    } else {
        &sdf.h[nl - 1][..e]
    };
    t.input[..e].copy_from_slice(emb);
    t.input[e..e + pe.len()].copy_from_slice(pe);
    let n_in = e + pe.len();
    for k in 0..net.psdf.len() {
        let layer = &net.psdf[k];
        let (done, rest) = t.h.split_at_mut(k);
        let x: &[V] = if k == 0 {
            &t.input[..n_in]
        } else {
            &done[k - 1][..layer.n_in]
        };
        layer.forward(x, &mut rest[0][..layer.n_out], true);
    }
    let last: &[V] = match net.psdf.len() {
        0 => &t.input[..n_in],
        k => &t.h[k - 1][..net.shape.psdf_width],
    };
    let mut p = [V::splat(V::S::zero())];
    net.psdf_head.forward(last, &mut p, false);
    t.p = p[0];
}

/// PSDF backward: accumulates the PSDF parameter gradients and returns
/// dL/d(embedding) in `demb` (length `sdf_width`).
#[inline(always)]
pub fn psdf_backward<V: Lane>(
    net: &Network<V::S>,
    t: &PsdfTape<V>,
    dp: V,
    g: &mut MlpGrad<V>,
    demb: &mut [V],
) {
    let zero = V::splat(V::S::zero());
    let base = net.sdf.len() + 1;
    let nl = net.psdf.len();
    let n_in = net.shape.psdf_in();
    let wdt = net.shape.psdf_width;
    let last: &[V] = if nl == 0 {
        &t.input[..n_in]
    } else {
        &t.h[nl - 1][..wdt]
    };
    let mut dh = [zero; MAX_WIDTH];
    {
        let (gw, gb) = &mut g.layers[base + nl];
        let mut dpv = [dp];
        let need = if nl == 0 { net.shape.sdf_width } else { wdt };
        linear_backward(
            &net.psdf_head,
            last,
            &[t.p],
            false,
            &mut dpv,
            gw,
            gb,
            Some((&mut dh[..], need)),
        );
    }
    for k in (0..nl).rev() {
        let layer = &net.psdf[k];
        let x: &[V] = if k == 0 {
            &t.input[..n_in]
        } else {
            &t.h[k - 1][..wdt]
        };
        // Only the embedding part of the first layer's input needs dx.
        let need = if k == 0 { net.shape.sdf_width } else { wdt };
        let mut dx = [zero; MAX_WIDTH];
        let (gw, gb) = &mut g.layers[base + k];
        linear_backward(
            layer,
            x,
            &t.h[k][..layer.n_out],
            true,
            &mut dh[..layer.n_out],
            gw,
            gb,
            Some((&mut dx[..], need)),
        );
        let n = layer.n_in.min(MAX_WIDTH);
        dh[..n].copy_from_slice(&dx[..n]);
    }
    demb.copy_from_slice(&dh[..net.shape.sdf_width]);
}
