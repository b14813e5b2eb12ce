//! The training loss and its gradient containers: a batch of samples
//! ([`Batch`]), the loss weights ([`LossParams`]), the per-term loss values
//! ([`LossTerms`]), per-chunk and full gradients ([`ChunkGrad`],
//! [`Gradient`]) with their fixed-order reduction, and the scalar loss
//! functions shared by the generic ([`crate::gradient`]) and the paper-size
//! ([`crate::paper_gradient`]) gradient kernels. The loss itself is defined in
//! the [`crate::train`] module docs.

use crate::lane::Real;
use crate::net::Network;
use serde::{Deserialize, Serialize};

/// Loss terms of one iteration (means as defined in the [`crate::train`]
/// module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LossTerms {
    /// `bce + smooth_l1 + eikonal_weight * eikonal`.
    pub total: f64,
    /// Occupancy BCE.
    pub bce: f64,
    /// SmoothL1 of the PSDF.
    pub smooth_l1: f64,
    /// Eikonal term (unweighted).
    pub eikonal: f64,
}

/// A batch of training samples (map frame, metres), grouped by ray: ray `r`
/// owns surface samples `r * surf_per_ray ..` and free samples
/// `r * free_per_ray ..`.
#[derive(Clone, Debug)]
pub struct Batch<S> {
    /// Rays in the batch.
    pub n_rays: usize,
    /// Surface samples per ray.
    pub surf_per_ray: usize,
    /// Free samples per ray.
    pub free_per_ray: usize,
    /// Surface sample positions and signed targets `t`.
    pub surf_x: Vec<S>,
    /// See `surf_x`.
    pub surf_y: Vec<S>,
    /// See `surf_x`.
    pub surf_t: Vec<S>,
    /// Positional encoding of each ray direction (`pe_len` per ray).
    pub ray_pe: Vec<S>,
    /// Free sample positions.
    pub free_x: Vec<S>,
    /// See `free_x`.
    pub free_y: Vec<S>,
}

/// Loss weights and constants used by the gradient computation.
#[derive(Clone, Copy, Debug)]
pub struct LossParams {
    /// BCE slope k.
    pub bce_scale: f64,
    /// Eikonal weight.
    pub eikonal_weight: f64,
    /// Eikonal central-difference step, metres.
    pub eikonal_eps: f64,
    /// The Eikonal term is estimated on the surface samples `s` of a ray
    /// with `s % eikonal_stride == 0` (1: on every one); see
    /// [`is_eikonal_sample`].
    pub eikonal_stride: usize,
}

/// Whether surface sample `s` of its ray (`0..surf_per_ray`) carries the
/// Eikonal term at `stride`. A ray's surface samples are independent draws
/// within each of their two groups, so every `stride`-th of them is a random
/// subset and the mean over it estimates the mean over all of them.
#[inline(always)]
pub fn is_eikonal_sample(s: usize, stride: usize) -> bool {
    s.is_multiple_of(stride.max(1))
}

/// Grid corners per block of a chunk's grid entries: `1 << GRID_BLOCK_SHIFT`.
/// Training steps the grid block by block; with the paper's 4 features a
/// block's 4,096 corners take 256 KiB of features, Adam moments and
/// gradient, which stay in a core's L2 cache while the block's gradient is
/// merged and stepped.
pub(crate) const GRID_BLOCK_SHIFT: u32 = 12;

/// Gradient of one chunk: loss sums, MLP gradient (flat, parameter order)
/// and grid-gradient entries (corner index, `feature_dim` values each).
///
/// The entries are grouped by block of corners (`corner >> shift`, blocks in
/// ascending order); within a block they keep the order the kernel made
/// them in. Block `b`'s entries are `block_start[b] .. block_start[b + 1]`.
pub(crate) struct ChunkGrad<S> {
    pub(crate) bce: f64,
    pub(crate) sl1: f64,
    pub(crate) eik: f64,
    pub(crate) mlp: Vec<f64>,
    pub(crate) corner: Vec<u32>,
    pub(crate) val: Vec<S>,
    pub(crate) block_start: Vec<u32>,
}

/// Grid entries (`corner`, `d` values each in `val`, in any order) grouped
/// by block of `1 << shift` corners for a grid of `n_corners`, as
/// [`ChunkGrad`] holds them: corners, values and block starts. A stable
/// counting sort: the entries of one block, and of one corner, keep their
/// order.
pub(crate) fn group_by_block<S: Real>(
    corner: &[u32],
    val: &[S],
    d: usize,
    shift: u32,
    n_corners: usize,
) -> (Vec<u32>, Vec<S>, Vec<u32>) {
    let n_blocks = n_corners.div_ceil(1 << shift);
    let mut start = vec![0u32; n_blocks + 1];
    for &c in corner {
        start[(c >> shift) as usize + 1] += 1;
    }
    for b in 0..n_blocks {
        start[b + 1] += start[b];
    }
    let mut out = (vec![0u32; corner.len()], vec![S::zero(); corner.len() * d]);
    let mut next = start.clone();
    let entries = (corner, val);
    match d {
        // The paper's feature count, as a constant: a 16-byte move per
        // entry rather than a call to copy `d` values.
        4 => place_entries::<S, 4>(entries, 4, shift, &mut next, &mut out),
        _ => place_entries::<S, 0>(entries, d, shift, &mut next, &mut out),
    }
    (out.0, out.1, start)
}

/// Moves each entry of `from` (corners, `d` values each; `d = D` when
/// `D > 0`) to the next free slot of its block in `to`.
#[inline(always)]
fn place_entries<S: Real, const D: usize>(
    from: (&[u32], &[S]),
    d: usize,
    shift: u32,
    next: &mut [u32],
    to: &mut (Vec<u32>, Vec<S>),
) {
    let d = if D > 0 { D } else { d };
    for (q, &c) in from.0.iter().enumerate() {
        let slot = &mut next[(c >> shift) as usize];
        let k = *slot as usize;
        *slot += 1;
        to.0[k] = c;
        for i in 0..d {
            to.1[k * d + i] = from.1[q * d + i];
        }
    }
}

impl<S: Real> ChunkGrad<S> {
    /// Groups the entries, in any order, by block of `1 << shift` corners
    /// (see [`group_by_block`]).
    pub(crate) fn group_by_block(&mut self, d: usize, shift: u32, n_corners: usize) {
        (self.corner, self.val, self.block_start) =
            group_by_block(&self.corner, &self.val, d, shift, n_corners);
    }

    /// The corners of block `b` and their values (`d` each).
    pub(crate) fn block(&self, b: usize, d: usize) -> (&[u32], &[S]) {
        let (lo, hi) = (
            self.block_start[b] as usize,
            self.block_start[b + 1] as usize,
        );
        (&self.corner[lo..hi], &self.val[lo * d..hi * d])
    }
}

/// Full gradient of a batch: loss terms, MLP gradient (parameter order of
/// [`Network::layers`], per layer weights then biases) and grid gradient
/// (dense, same layout as the features).
pub struct Gradient {
    /// Loss terms.
    pub loss: LossTerms,
    /// MLP gradient.
    pub mlp: Vec<f64>,
    /// Grid-feature gradient.
    pub grid: Vec<f64>,
}

/// Logistic function `1 / (1 + exp(-z))`, evaluated without overflow.
#[inline(always)]
pub(crate) fn sigmoid<S: Real>(z: S) -> S {
    let one = S::from_f64(1.0);
    if z >= S::zero() {
        one / (one + (-z).exp())
    } else {
        let e = z.exp();
        e / (one + e)
    }
}

/// BCE with logits `z` and label `y`: `(loss, dloss/dz)`.
#[inline(always)]
pub(crate) fn bce_logits<S: Real>(z: S, y: S) -> (S, S) {
    let az = if z >= S::zero() { z } else { -z };
    let mz = if z >= S::zero() { z } else { S::zero() };
    let loss = mz - z * y + (-az).exp().ln_1p();
    (loss, sigmoid(z) - y)
}

/// Sample counts of a batch, the divisors of the loss terms' means.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SampleCounts {
    /// All samples (surface and free).
    pub(crate) all: f64,
    /// Surface samples (at least 1).
    pub(crate) surface: f64,
    /// Surface samples with the Eikonal term (at least 1).
    pub(crate) eikonal: f64,
}

impl SampleCounts {
    pub(crate) fn of<S>(batch: &Batch<S>, lp: &LossParams) -> Self {
        // Samples `0, stride, 2 stride, ...` of each ray.
        let eikonal_per_ray = batch.surf_per_ray.div_ceil(lp.eikonal_stride.max(1));
        SampleCounts {
            all: (batch.surf_x.len() + batch.free_x.len()) as f64,
            surface: batch.surf_x.len().max(1) as f64,
            eikonal: (batch.n_rays * eikonal_per_ray).max(1) as f64,
        }
    }
}

/// Loss terms from the sums of one batch with sample counts `n`, Eikonal
/// weight `w`.
pub(crate) fn loss_terms(bce: f64, sl1: f64, eik: f64, n: &SampleCounts, w: f64) -> LossTerms {
    let bce = bce / n.all;
    let smooth_l1 = sl1 / n.surface;
    let eikonal = eik / n.eikonal;
    LossTerms {
        total: bce + smooth_l1 + w * eikonal,
        bce,
        smooth_l1,
        eikonal,
    }
}

/// Fixed-order (chunk order) reduction of chunk gradients.
pub(crate) fn reduce_chunks<S: Real>(
    net: &Network<S>,
    batch: &Batch<S>,
    lp: &LossParams,
    chunks: &[ChunkGrad<S>],
) -> Gradient {
    let mut mlp = vec![0.0; net.mlp_param_count()];
    let mut grid = vec![0.0; net.features.len()];
    let d = net.shape.feature_dim;
    let (mut b, mut s, mut e) = (0.0, 0.0, 0.0);
    for c in chunks {
        b += c.bce;
        s += c.sl1;
        e += c.eik;
        for (a, v) in mlp.iter_mut().zip(&c.mlp) {
            *a += v;
        }
        for (q, &corner) in c.corner.iter().enumerate() {
            for i in 0..d {
                grid[corner as usize * d + i] += c.val[q * d + i].to_f64();
            }
        }
    }
    Gradient {
        loss: loss_terms(b, s, e, &SampleCounts::of(batch, lp), lp.eikonal_weight),
        mlp,
        grid,
    }
}
