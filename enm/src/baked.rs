//! A baked ENM: the network tabulated once as a cache, the SDF over
//! position and the PSDF over position x direction, and interpolated at
//! query time instead of evaluating the MLPs.
//!
//! Lattice (map frame): nodes sit `h = grid_res / subdivision` metres apart,
//! node `(i, j)` at `origin + (i, j) * h`, so every feature-grid corner is a
//! node and each feature cell holds `subdivision^2` lattice cells. The PSDF
//! is tabulated at `directions` map-frame ray angles `-pi + k * 2 pi /
//! directions`, stored direction-major (`[k][node]`) as pairs: entry `(k,
//! node)` holds directions `k` and `k + 1`, so one 8-byte read gives the
//! two directions a query needs at two nodes side by side in a row. That
//! stores each value twice (4 bytes per node and direction against 2): on
//! recorded steady-search queries, one thread, it took 6.1 ns per query
//! against 6.6 ns for one 4-byte read per node in a node-major table,
//! since a gather costs per element.
//!
//! A query:
//! - is *unknown* exactly where the network's is (the same cell arithmetic
//!   and the same known cells, [`crate::Enm`]): it gives
//!   [`UNKNOWN_DISTANCE`] for both outputs, as do non-finite angles;
//! - else interpolates the SDF bilinearly over its lattice cell, and the
//!   PSDF linearly in angle at each of the cell's four nodes, then
//!   bilinearly.
//!
//! Node values come from the network itself. A node on the border of a
//! known feature cell is evaluated a hair (a thousandth of a grid cell)
//! inside a known neighbour, so that it carries the known cell's value even
//! when the cell on its other side is unknown (the network's features are
//! continuous across cells; the shift, 0.1 mm at the paper's grid, moves a
//! value by 0.1 mm per unit of its gradient). Nodes of no known cell are never
//! read and hold [`UNKNOWN_DISTANCE`].
//!
//! Results are deterministic: every query is the same f32 operations in
//! one order, independent of its neighbours and of the thread count.

use half::f16;
use rayon::prelude::*;

use crate::error::EnmError;
use crate::{Enm, UNKNOWN_DISTANCE};

/// Lattice and table size of a [`BakedEnm`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BakeConfig {
    /// Lattice cells per feature-grid cell along each axis, a power of two
    /// (1 puts nodes on the grid corners only; 2 gives 5 cm at the paper's
    /// 0.1 m grid). A power of two keeps the lattice coordinates exact
    /// multiples of the grid's, so that a query's lattice cell always lies
    /// in its feature cell.
    pub subdivision: usize,
    /// Tabulated ray directions over the full turn.
    pub directions: usize,
    /// Largest table, bytes (SDF and PSDF together): baking a larger map
    /// fails with [`EnmError::InvalidConfig`] instead of allocating it.
    pub max_bytes: usize,
}

impl Default for BakeConfig {
    /// 5 cm nodes at the paper's grid, 32 directions (11.25 degrees), at
    /// most 2 GiB.
    fn default() -> Self {
        Self {
            subdivision: 2,
            directions: 32,
            max_bytes: 2 << 30,
        }
    }
}

/// An ENM tabulated on a lattice (see the module docs).
#[derive(Clone, Debug)]
pub struct BakedEnm {
    config: BakeConfig,
    /// Feature grid: corner (0, 0), 1 / cell size, corners along x and y.
    origin: [f32; 2],
    inv_res: f32,
    nx: usize,
    ny: usize,
    /// Known feature cells (the network's), indexed by corner `iy * nx +
    /// ix`: -1 known, 0 unknown (a gather mask).
    known: Vec<i32>,
    /// Nodes along x and y: `(nx - 1) * subdivision + 1`, the same in y.
    nodes_x: usize,
    nodes_y: usize,
    /// SDF at each node, metres, row-major `[j][i]`, then a row and a node
    /// of padding (so that every query's four nodes can be read, also where
    /// the lattice has a single row).
    sdf: Vec<f32>,
    /// PSDF at each direction and node, metres, as pairs of IEEE
    /// half-precision bits, direction-major `[k][j][i]`, each direction's
    /// plane padded as `sdf`: entry `(k, node)` holds the PSDF at `k` in
    /// its low 16 bits and at `k + 1` (wrapping) in its high 16 bits. So
    /// one 64-bit read gives a query's two directions at two nodes side by
    /// side in a row (see [`psdf_entry`]).
    psdf: Vec<u32>,
}

/// Queries per parallel task.
const CHUNK: usize = 4096;

impl BakedEnm {
    /// Tabulates `enm` (`directions` network queries per node,
    /// only at the nodes of known cells). Fails for a subdivision that is
    /// not a power of two, a zero direction count, or when the table would
    /// exceed `max_bytes`.
    pub fn bake(enm: &Enm, config: BakeConfig) -> Result<Self, EnmError> {
        let g = enm.net.geom;
        let (sub, nd) = (config.subdivision, config.directions);
        if !sub.is_power_of_two() || nd == 0 {
            return Err(EnmError::InvalidConfig(format!(
                "a baked map needs a subdivision that is a power of two (1, 2, 4, ...) \
                 and a direction count of at least 1 (got {sub} and {nd})"
            )));
        }
        let nodes_x = (g.nx.max(1) - 1).saturating_mul(sub).saturating_add(1);
        let nodes_y = (g.ny.max(1) - 1).saturating_mul(sub).saturating_add(1);
        let slots = nodes_x
            .saturating_mul(nodes_y.saturating_add(1))
            .saturating_add(1);
        // Pairs of half-precision PSDF values, then the f32 SDF (and the
        // known mask).
        let entries = slots.saturating_mul(nd);
        let bytes = entries
            .saturating_mul(4)
            .saturating_add(slots.saturating_mul(4));
        // Table indices are i32 (the gathers'), whatever the limit says.
        if bytes > config.max_bytes || entries > i32::MAX as usize {
            return Err(EnmError::InvalidConfig(format!(
                "the baked map would take {:.1} MiB ({nodes_x} x {nodes_y} nodes x {} pairs), \
                 more than its limit of {:.1} MiB: use fewer directions or a coarser \
                 subdivision, or query the network",
                bytes as f64 / (1 << 20) as f64,
                nd,
                config.max_bytes as f64 / (1 << 20) as f64
            )));
        }
        let mut baked = BakedEnm {
            config,
            origin: g.origin,
            inv_res: g.inv_res,
            nx: g.nx,
            ny: g.ny,
            known: enm.known.iter().map(|&k| -(k as i32)).collect(),
            nodes_x,
            nodes_y,
            sdf: vec![UNKNOWN_DISTANCE; slots],
            psdf: vec![half_pair(UNKNOWN_DISTANCE, UNKNOWN_DISTANCE); slots * nd],
        };
        baked.fill(enm);
        Ok(baked)
    }

    /// Evaluates the network at every node of a known cell (SDF and PSDF
    /// in one query per direction), a block of nodes at a time (bounded
    /// scratch memory).
    fn fill(&mut self, enm: &Enm) {
        const BLOCK: usize = 8192;
        let mut ids = Vec::new();
        let (mut xs, mut ys) = (Vec::new(), Vec::new());
        for j in 0..self.nodes_y {
            for i in 0..self.nodes_x {
                if let Some((x, y)) = self.node_sample_point(i, j) {
                    ids.push(j * self.nodes_x + i);
                    xs.push(x);
                    ys.push(y);
                }
            }
        }
        let nd = self.config.directions;
        let angles: Vec<f32> = (0..nd).map(|k| self.direction(k)).collect();
        let m = BLOCK * nd;
        let (mut qx, mut qy, mut qa) = (
            Vec::with_capacity(m),
            Vec::with_capacity(m),
            Vec::with_capacity(m),
        );
        let (mut s, mut p) = (vec![0.0f32; m], vec![0.0f32; m]);
        for start in (0..ids.len()).step_by(BLOCK) {
            let end = (start + BLOCK).min(ids.len());
            qx.clear();
            qy.clear();
            qa.clear();
            for q in start..end {
                qx.extend(std::iter::repeat_n(xs[q], nd));
                qy.extend(std::iter::repeat_n(ys[q], nd));
                qa.extend_from_slice(&angles);
            }
            let k = qx.len();
            enm.query_batch(&qx, &qy, &qa, &mut s[..k], &mut p[..k]);
            let slots = self.sdf.len();
            for (q, &id) in ids[start..end].iter().enumerate() {
                // The SDF does not depend on the direction.
                self.sdf[id] = s[q * nd];
                for k in 0..nd {
                    let (lo, hi) = (p[q * nd + k], p[q * nd + (k + 1) % nd]);
                    self.psdf[k * slots + id] = half_pair(lo, hi);
                }
            }
        }
    }

    /// Map-frame angle of tabulated direction `k`, radians.
    fn direction(&self, k: usize) -> f32 {
        let nd = self.config.directions as f64;
        (-std::f64::consts::PI + k as f64 * std::f64::consts::TAU / nd) as f32
    }

    /// Where node `(i, j)` is evaluated: the node itself, moved a
    /// thousandth of a cell into a known feature cell it borders when it
    /// lies on a cell edge (preferring the cell the network would locate it
    /// in); `None` when it borders no known cell.
    fn node_sample_point(&self, i: usize, j: usize) -> Option<(f32, f32)> {
        let sub = self.config.subdivision;
        let cells = |n: usize, corners: usize| -> Vec<usize> {
            let c = n / sub;
            let mut v = Vec::with_capacity(2);
            if c + 1 < corners {
                v.push(c);
            }
            if n.is_multiple_of(sub) && c >= 1 {
                v.push(c - 1);
            }
            v
        };
        let (cxs, cys) = (cells(i, self.nx), cells(j, self.ny));
        let (cx, cy) = cys
            .iter()
            .flat_map(|&cy| cxs.iter().map(move |&cx| (cx, cy)))
            .find(|&(cx, cy)| self.known[cy * self.nx + cx] != 0)?;
        let res = 1.0 / self.inv_res as f64;
        let h = res / sub as f64;
        let shift = 1e-3 * res;
        let toward = |node: usize, cell: usize| -> f64 {
            if !node.is_multiple_of(sub) {
                0.0
            } else if node / sub == cell {
                shift
            } else {
                -shift
            }
        };
        let x = self.origin[0] as f64 + i as f64 * h + toward(i, cx);
        let y = self.origin[1] as f64 + j as f64 * h + toward(j, cy);
        Some((x as f32, y as f32))
    }

    /// Map-frame position of node `(0, 0)`, metres (the feature grid's
    /// corner `(0, 0)`).
    pub fn origin(&self) -> [f32; 2] {
        self.origin
    }

    /// Node spacing, metres.
    pub fn spacing(&self) -> f32 {
        1.0 / self.inv_res / self.config.subdivision as f32
    }

    /// Nodes along x and y.
    pub fn nodes(&self) -> (usize, usize) {
        (self.nodes_x, self.nodes_y)
    }

    /// The SDF stored at node `(i, j)`, metres. Panics outside the lattice.
    pub fn node_sdf(&self, i: usize, j: usize) -> f32 {
        assert!(
            i < self.nodes_x && j < self.nodes_y,
            "node ({i}, {j}) outside the lattice"
        );
        self.sdf[j * self.nodes_x + i]
    }

    /// The PSDF stored at node `(i, j)` for each tabulated direction,
    /// metres (rounded to half precision). Panics outside the lattice.
    pub fn node_psdf(&self, i: usize, j: usize) -> Vec<f32> {
        assert!(
            i < self.nodes_x && j < self.nodes_y,
            "node ({i}, {j}) outside the lattice"
        );
        let n = j * self.nodes_x + i;
        (0..self.config.directions)
            .map(|k| half_to_f32(self.psdf[psdf_entry(self, k, n)] as u16))
            .collect()
    }

    /// The difference from the network near surfaces, on a fixed probe:
    /// the known points of a regular [`ERROR_PROBE`] x [`ERROR_PROBE`]
    /// lattice over the map's bounds (offset from the nodes) where the
    /// network's SDF is within [`ERROR_BAND`] of a surface, each along
    /// [`ERROR_DIRECTIONS`] ray directions between the tabulated ones. The
    /// PSDF counts where the network's is below 1 m (where the filter's
    /// truncated beam cost uses it). Deterministic.
    pub fn error_against(&self, enm: &Enm) -> BakeErrors {
        let [x0, y0, x1, y1] = enm.bounds();
        let n = ERROR_PROBE;
        let (mut xs, mut ys) = (Vec::with_capacity(n * n), Vec::with_capacity(n * n));
        for i in 0..n {
            for j in 0..n {
                xs.push(x0 + (x1 - x0) * (i as f32 + 0.37) / n as f32);
                ys.push(y0 + (y1 - y0) * (j as f32 + 0.61) / n as f32);
            }
        }
        let mut s = vec![0.0f32; xs.len()];
        enm.sdf_batch(&xs, &ys, &mut s);
        let (mut qx, mut qy, mut qa) = (Vec::new(), Vec::new(), Vec::new());
        for q in 0..xs.len() {
            if s[q] != UNKNOWN_DISTANCE && s[q].abs() < ERROR_BAND {
                for k in 0..ERROR_DIRECTIONS {
                    let a = -std::f32::consts::PI
                        + (k as f32 + 0.5 + 0.29 * (q % 3) as f32) * std::f32::consts::TAU
                            / ERROR_DIRECTIONS as f32;
                    qx.push(xs[q]);
                    qy.push(ys[q]);
                    qa.push(a);
                }
            }
        }
        let m = qx.len();
        let (mut s0, mut p0, mut s1, mut p1) =
            (vec![0.0; m], vec![0.0; m], vec![0.0; m], vec![0.0; m]);
        enm.query_batch(&qx, &qy, &qa, &mut s0, &mut p0);
        self.query_batch(&qx, &qy, &qa, &mut s1, &mut p1);
        let mut ds: Vec<f32> = (0..m)
            .step_by(ERROR_DIRECTIONS)
            .map(|q| (s0[q] - s1[q]).abs())
            .collect();
        let mut dp: Vec<f32> = (0..m)
            .filter(|&q| p0[q].abs() < 1.0)
            .map(|q| (p0[q] - p1[q]).abs())
            .collect();
        let (sdf_mean_m, sdf_p99_m, sdf_max_m) = summary(&mut ds);
        let (psdf_mean_m, psdf_p99_m, psdf_max_m) = summary(&mut dp);
        BakeErrors {
            points: ds.len(),
            sdf_mean_m,
            sdf_p99_m,
            sdf_max_m,
            psdf_mean_m,
            psdf_p99_m,
            psdf_max_m,
        }
    }

    /// The settings it was baked with.
    pub fn config(&self) -> BakeConfig {
        self.config
    }

    /// Size of the tables, bytes.
    pub fn bytes(&self) -> usize {
        self.sdf.len() * std::mem::size_of::<f32>()
            + self.psdf.len() * std::mem::size_of::<u32>()
            + self.known.len() * std::mem::size_of::<i32>()
    }

    /// Batched query, as [`Enm::query_batch`]: map-frame points (metres) and
    /// ray directions (radians, any finite value) to SDF and PSDF (metres),
    /// interpolated from the tables. Panics if the slices differ in length.
    pub fn query_batch(
        &self,
        xs: &[f32],
        ys: &[f32],
        angles: &[f32],
        sdf: &mut [f32],
        psdf: &mut [f32],
    ) {
        self.query_batch_truncated(xs, ys, angles, f32::INFINITY, sdf, psdf);
    }

    /// Truncated batched query, as [`Enm::query_batch_truncated`]: the PSDF
    /// is interpolated only where `|sdf| < tau`, and is `NaN` at the other
    /// known points; unknown points and non-finite angles give
    /// [`UNKNOWN_DISTANCE`] for both outputs. Panics if the slices differ in
    /// length. Parallel over chunks; results do not depend on the thread
    /// count.
    pub fn query_batch_truncated(
        &self,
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
        sdf.par_chunks_mut(CHUNK)
            .zip(psdf.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (s, p))| {
                let o = c * CHUNK;
                let m = s.len();
                lookup_chunk_dispatched(
                    self,
                    &xs[o..o + m],
                    &ys[o..o + m],
                    &angles[o..o + m],
                    tau,
                    s,
                    p,
                );
            });
    }

    /// The tabulated direction below angle `a` (radians, finite), `k` in
    /// `0..directions`, and the fraction of the way to direction `k + 1`
    /// (stored after it, also for the last).
    #[inline(always)]
    fn direction_interval(&self, a: f32) -> (usize, f32) {
        let nd = self.config.directions;
        let ndf = nd as f32;
        let turns = (a + std::f32::consts::PI) * (1.0 / std::f32::consts::TAU);
        let r = (turns - turns.floor()) * ndf;
        let k = (r.floor() as usize).min(nd - 1);
        let ta = (r - k as f32).clamp(0.0, 1.0);
        (k, ta)
    }
}

/// Points per axis of the probe of [`BakedEnm::error_against`].
pub const ERROR_PROBE: usize = 256;
/// Metres from a surface (network SDF) within which a probe point counts.
pub const ERROR_BAND: f32 = 0.25;
/// Ray directions per probe point.
pub const ERROR_DIRECTIONS: usize = 16;

/// Absolute differences between a baked map and its network
/// ([`BakedEnm::error_against`]), metres.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BakeErrors {
    /// Probe points (known, near a surface).
    pub points: usize,
    /// SDF: mean, 99th percentile and largest difference.
    pub sdf_mean_m: f64,
    pub sdf_p99_m: f64,
    pub sdf_max_m: f64,
    /// PSDF (where the network's is below 1 m): mean, 99th percentile and
    /// largest difference.
    pub psdf_mean_m: f64,
    pub psdf_p99_m: f64,
    pub psdf_max_m: f64,
}

/// Mean, 99th percentile and maximum (0 for an empty set).
fn summary(v: &mut [f32]) -> (f64, f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0, 0.0);
    }
    v.sort_unstable_by(f32::total_cmp);
    let mean = v.iter().map(|x| *x as f64).sum::<f64>() / v.len() as f64;
    (
        mean,
        v[(v.len() - 1) * 99 / 100] as f64,
        v[v.len() - 1] as f64,
    )
}

/// One pass over one chunk, a query at a time: the known test, the lattice
/// cell and the SDF, then the PSDF where the query is known and `|sdf| <
/// tau` (the portable path and the reference of the AVX2 one).
#[inline(always)]
fn lookup_chunk(
    t: &BakedEnm,
    xs: &[f32],
    ys: &[f32],
    angles: &[f32],
    tau: f32,
    sdf: &mut [f32],
    psdf: &mut [f32],
) {
    let n = xs.len();
    let (ys, angles, sdf, psdf) = (&ys[..n], &angles[..n], &mut sdf[..n], &mut psdf[..n]);
    let (st, nx) = (&t.sdf, t.nodes_x);
    for q in 0..n {
        let Some((node, w)) = lattice_cell(t, xs[q], ys[q], angles[q]) else {
            sdf[q] = UNKNOWN_DISTANCE;
            psdf[q] = UNKNOWN_DISTANCE;
            continue;
        };
        let s =
            w[0] * st[node] + w[1] * st[node + 1] + w[2] * st[node + nx] + w[3] * st[node + nx + 1];
        sdf[q] = s;
        psdf[q] = if s.abs() < tau {
            psdf_at(t, angles[q], node, w)
        } else {
            f32::NAN
        };
    }
}

/// The lattice cell of a known query (map-frame point `(x, y)`, metres;
/// angle `a`, radians): its node `(i, j)` and the bilinear weights of the
/// cell's nodes `00, 10, 01, 11`; `None` for unknown points and non-finite
/// angles. The network's cell arithmetic (`GridGeom::locate`).
#[inline(always)]
fn lattice_cell(t: &BakedEnm, x: f32, y: f32, a: f32) -> Option<(usize, [f32; 4])> {
    let u = (x - t.origin[0]) * t.inv_res;
    let v = (y - t.origin[1]) * t.inv_res;
    let (fu, fv) = (u.floor(), v.floor());
    let (mx, my) = ((t.nx - 1) as f32, (t.ny - 1) as f32);
    let inside = (u >= 0.0) & (v >= 0.0) & (fu < mx) & (fv < my) & a.is_finite();
    if !inside {
        return None;
    }
    let (cu, cv) = (fu as usize, fv as usize);
    if t.known[cv * t.nx + cu] == 0 {
        return None;
    }
    // Lattice coordinates: exact, since the subdivision is a power of two,
    // so the lattice cell lies in the feature cell `(cu, cv)`.
    let subf = t.config.subdivision as f32;
    let (lu, lv) = (u * subf, v * subf);
    let (flu, flv) = (lu.floor(), lv.floor());
    let node = flv as usize * t.nodes_x + flu as usize;
    let (tx, ty) = (lu - flu, lv - flv);
    let (gx, gy) = (1.0 - tx, 1.0 - ty);
    Some((node, [gx * gy, tx * gy, gx * ty, tx * ty]))
}

/// The PSDF of one query at angle `a` (radians, finite), linear in
/// angle at the four nodes of the lattice cell from `node`, then bilinear
/// with the weights `w`.
#[inline(always)]
fn psdf_at(t: &BakedEnm, a: f32, node: usize, w: [f32; 4]) -> f32 {
    let (k, ta) = t.direction_interval(a);
    let at = |node: usize| -> f32 {
        let pair = t.psdf[psdf_entry(t, k, node)];
        (1.0 - ta) * half_to_f32(pair as u16) + ta * half_to_f32((pair >> 16) as u16)
    };
    let nx = t.nodes_x;
    w[0] * at(node) + w[1] * at(node + 1) + w[2] * at(node + nx) + w[3] * at(node + nx + 1)
}

/// [`lookup_chunk`] with AVX2 gathers where the CPU has AVX2 and FMA (the
/// same operations per query, so the same bits), else the portable loop.
fn lookup_chunk_dispatched(
    t: &BakedEnm,
    xs: &[f32],
    ys: &[f32],
    angles: &[f32],
    tau: f32,
    sdf: &mut [f32],
    psdf: &mut [f32],
) {
    #[cfg(target_arch = "x86_64")]
    if crate::lane::simd_level() >= crate::lane::SimdLevel::Avx2Fma
        && std::arch::is_x86_feature_detected!("f16c")
    {
        // SAFETY: AVX2, FMA and F16C were detected at runtime.
        unsafe { avx2::lookup_chunk(t, xs, ys, angles, tau, sdf, psdf) };
        return;
    }
    lookup_chunk(t, xs, ys, angles, tau, sdf, psdf);
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    //! [`super::lookup_chunk`] eight queries at a time, in one pass: the
    //! lattice cell and the SDF of all eight, then the PSDF of the lanes
    //! that need it (none when no lane does). The same f32 operations in
    //! the same order per query (no fused multiply-adds), the table reads
    //! as gathers: the SDF of a row's two nodes as one 64-bit element, as is
    //! the PSDF of a row's two nodes at both directions (for the SDF half
    //! the elements of one gather per node; in turns within one run of the
    //! steady global search, about 4 % off the update). The last `n % 8`
    //! queries take the portable loop.
    //!
    //! The loop is bound by the latency of its chain of gathers, not by
    //! their throughput (on a Zen 3 core, the same queries at one point
    //! took 8 % less time than at their own points, and scalar loads in
    //! place of the PSDF gathers 6 % more). So no gather waits for another
    //! one it need not: the SDF gathers do not wait for the known test,
    //! and the PSDF gathers read every lane inside the grid (its table is
    //! padded for them) instead of waiting for the SDF to tell which lanes
    //! need them. Both run their sums in the lane order their gathers give
    //! (the SDF's [`swap_middle`], the PSDF's [`odd_lanes_last`]). Measured single-threaded on one core, on 983,040
    //! queries recorded from the bench's steady global search: 7.65 ns per
    //! query before, 6.90 ns with the gathers decoupled, 6.72 with the
    //! lattice cell from one multiply ([`super::BakeConfig::subdivision`]),
    //! 6.58 in the gathers' lane order; the same bits. Past that, locating
    //! a block of 16 to 128 queries before gathering for any of them gained
    //! nothing (6.5 to 6.7 ns). Measured against the former two passes (the
    //! PSDF lanes
    //! compacted, then gathered again): `inhouse_seq4` global 16.2 against
    //! 11.6 Hz and tracking 612 against 429 Hz; 15 s of
    //! `long_corridor_global` 35 against 42 s (two runs each, in turn).

    use std::arch::x86_64::*;

    use super::{BakedEnm, UNKNOWN_DISTANCE};

    /// See the module docs. Safety: the CPU must have AVX2, FMA and F16C.
    #[target_feature(enable = "avx2,fma,f16c")]
    pub(super) unsafe fn lookup_chunk(
        t: &BakedEnm,
        xs: &[f32],
        ys: &[f32],
        angles: &[f32],
        tau: f32,
        sdf: &mut [f32],
        psdf: &mut [f32],
    ) {
        let n = xs.len();
        assert!(ys.len() == n && angles.len() == n && sdf.len() == n && psdf.len() == n);
        let n8 = n / 8 * 8;
        let unknown = _mm256_set1_ps(UNKNOWN_DISTANCE);
        let abs = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let offs = [0, 1, t.nodes_x as i32, t.nodes_x as i32 + 1];
        let st = t.sdf.as_ptr();
        for q in (0..n8).step_by(8) {
            // SAFETY (all loads and stores): q + 8 <= n for every slice.
            let (x, y, a) = unsafe {
                (
                    _mm256_loadu_ps(xs.as_ptr().add(q)),
                    _mm256_loadu_ps(ys.as_ptr().add(q)),
                    _mm256_loadu_ps(angles.as_ptr().add(q)),
                )
            };
            let (inside, known, nd00, ws) = lattice_cell(t, x, y, a);
            // SAFETY: node + offset is within the padded table for every
            // node of the lattice (and for node 0).
            let rows = [0, 1].map(|r| unsafe {
                node_pairs(st, _mm256_add_epi32(nd00, _mm256_set1_epi32(offs[2 * r])))
            });
            // The gathers give their lanes in the order of `swap_middle`:
            // the sums run in that order, and only their result is put
            // back.
            let wp = ws.map(|w| swap_middle(w));
            let s = swap_middle(bilinear(&wp, |k| rows[k / 2][k % 2]));
            let needs = _mm256_and_ps(
                known,
                _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(s, abs), _mm256_set1_ps(tau)),
            );
            let mut p = _mm256_blendv_ps(unknown, _mm256_set1_ps(f32::NAN), known);
            if _mm256_movemask_ps(needs) != 0 {
                // SAFETY: the lanes of `inside` have finite angles and a
                // cell inside the grid; the others read nothing.
                let v = unsafe { psdf_x8(t, a, nd00, ws.map(|w| odd_lanes_last(w)), inside) };
                p = _mm256_blendv_ps(p, v, needs);
            }
            unsafe {
                _mm256_storeu_ps(sdf.as_mut_ptr().add(q), _mm256_blendv_ps(unknown, s, known));
                _mm256_storeu_ps(psdf.as_mut_ptr().add(q), p);
            }
        }
        if n8 < n {
            super::lookup_chunk(
                t,
                &xs[n8..],
                &ys[n8..],
                &angles[n8..],
                tau,
                &mut sdf[n8..],
                &mut psdf[n8..],
            );
        }
    }

    /// The table values at the nodes `i` and `i + 1` for eight node
    /// indices `i`: one 64-bit gather per four lanes (the pair sits side by
    /// side in a row), then the pairs split into two vectors.
    /// Safety: AVX2; `i` and `i + 1` lie inside `table` for every lane.
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn node_pairs(table: *const f32, i: __m256i) -> [__m256; 2] {
        let table = table as *const i64;
        // SAFETY: the caller's.
        let (lo, hi) = unsafe {
            (
                _mm256_i32gather_epi64::<4>(table, _mm256_castsi256_si128(i)),
                _mm256_i32gather_epi64::<4>(table, _mm256_extracti128_si256::<1>(i)),
            )
        };
        let (lo, hi) = (_mm256_castsi256_ps(lo), _mm256_castsi256_ps(hi));
        // Per 128-bit half: lanes (0, 1, 4, 5), then (2, 3, 6, 7).
        [
            _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi),
            _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi),
        ]
    }

    /// Swaps the middle two 64-bit quarters of `v`: lanes in the order
    /// (0, 1, 4, 5, 2, 3, 6, 7), the order in which [`node_pairs`] splits
    /// its gathers. Its own inverse.
    #[target_feature(enable = "avx2,fma,f16c")]
    fn swap_middle(v: __m256) -> __m256 {
        _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(v)))
    }

    /// The PSDF of the lanes `mask` of eight located queries (angles `a`,
    /// radians; node `nd00` of [`lattice_cell`], its weights `w` in the
    /// lane order of [`odd_lanes_last`]): linear in angle at the four nodes,
    /// then bilinear; other lanes give garbage. Each row's two nodes come
    /// from one 64-bit gather per lane (both directions at both nodes).
    /// Safety: AVX2 and F16C; the lanes of `mask` have finite angles and a
    /// cell inside the grid.
    #[target_feature(enable = "avx2,fma,f16c")]
    unsafe fn psdf_x8(
        t: &BakedEnm,
        a: __m256,
        nd00: __m256i,
        w: [__m256; 4],
        mask: __m256,
    ) -> __m256 {
        let (k0, ta) = direction_interval(a, t.config.directions as i32);
        let ta = odd_lanes_last(ta);
        let ga = _mm256_sub_ps(_mm256_set1_ps(1.0), ta);
        let plane = _mm256_set1_epi32(t.sdf.len() as i32);
        let base = _mm256_add_epi32(_mm256_mullo_epi32(k0, plane), nd00);
        let pt = t.psdf.as_ptr() as *const i64;
        let mask = _mm256_castps_si256(mask);
        let masks = [
            _mm256_cvtepi32_epi64(_mm256_castsi256_si128(mask)),
            _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(mask)),
        ];
        let interp =
            |p0: __m256, p1: __m256| _mm256_add_ps(_mm256_mul_ps(ga, p0), _mm256_mul_ps(ta, p1));
        // SAFETY: for the lanes of `mask`, both nodes of each row of the
        // query lie inside its direction's padded plane (an 8-byte gather
        // at entry i reads entries i and i + 1); the other lanes are not
        // read.
        let row = |offset: i32| unsafe {
            let idx = _mm256_add_epi32(base, _mm256_set1_epi32(offset));
            let zero = _mm256_setzero_si256();
            let g0 =
                _mm256_mask_i32gather_epi64::<4>(zero, pt, _mm256_castsi256_si128(idx), masks[0]);
            let g1 = _mm256_mask_i32gather_epi64::<4>(
                zero,
                pt,
                _mm256_extracti128_si256::<1>(idx),
                masks[1],
            );
            let [a, b, c, d] = transpose_pairs(g0, g1);
            [interp(a, b), interp(c, d)]
        };
        let rows = [row(0), row(t.nodes_x as i32)];
        odd_lanes_back(bilinear(&w, |k| rows[k / 2][k % 2]))
    }

    /// The PSDF entries of one row for eight queries, gathered as 8 bytes
    /// per lane (queries 0-3 in `g0`, 4-7 in `g1`), as f32 vectors of
    /// node `i` at directions `k` and `k + 1`, then node `i + 1` at both,
    /// in the lane order of [`odd_lanes_last`].
    #[target_feature(enable = "avx2,fma,f16c")]
    fn transpose_pairs(g0: __m256i, g1: __m256i) -> [__m256; 4] {
        // Queries 0 | 1, 2 | 3, 4 | 5 and 6 | 7 by 128-bit half, each as
        // (i, k), (i, k + 1), (i + 1, k), (i + 1, k + 1).
        let f = [
            _mm256_cvtph_ps(_mm256_castsi256_si128(g0)),
            _mm256_cvtph_ps(_mm256_extracti128_si256::<1>(g0)),
            _mm256_cvtph_ps(_mm256_castsi256_si128(g1)),
            _mm256_cvtph_ps(_mm256_extracti128_si256::<1>(g1)),
        ];
        let (t0, t1) = (
            _mm256_unpacklo_ps(f[0], f[1]),
            _mm256_unpacklo_ps(f[2], f[3]),
        );
        let (t2, t3) = (
            _mm256_unpackhi_ps(f[0], f[1]),
            _mm256_unpackhi_ps(f[2], f[3]),
        );
        [
            _mm256_shuffle_ps::<0x44>(t0, t1),
            _mm256_shuffle_ps::<0xee>(t0, t1),
            _mm256_shuffle_ps::<0x44>(t2, t3),
            _mm256_shuffle_ps::<0xee>(t2, t3),
        ]
    }

    /// Lanes `(0, 2, 4, 6, 1, 3, 5, 7)` of `v`: the order in which
    /// [`psdf_x8`] transposes its gathers.
    #[target_feature(enable = "avx2,fma,f16c")]
    fn odd_lanes_last(v: __m256) -> __m256 {
        _mm256_permutevar8x32_ps(v, _mm256_setr_epi32(0, 2, 4, 6, 1, 3, 5, 7))
    }

    /// The inverse of [`odd_lanes_last`].
    #[target_feature(enable = "avx2,fma,f16c")]
    fn odd_lanes_back(v: __m256) -> __m256 {
        _mm256_permutevar8x32_ps(v, _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7))
    }

    /// The known test and the lattice cell of eight queries (map-frame
    /// points `x`, `y`, metres; angles `a`, radians): the mask of the ones
    /// with a finite angle in a cell of the grid, the mask of the known ones,
    /// their node `(i, j)` (0 for those outside the grid) and the bilinear
    /// weights of its four nodes, as the portable pass computes them.
    #[target_feature(enable = "avx2,fma,f16c")]
    fn lattice_cell(
        t: &BakedEnm,
        x: __m256,
        y: __m256,
        a: __m256,
    ) -> (__m256, __m256, __m256i, [__m256; 4]) {
        let subf = _mm256_set1_ps(t.config.subdivision as f32);
        let zero = _mm256_setzero_ps();
        let one = _mm256_set1_ps(1.0);
        let ir = _mm256_set1_ps(t.inv_res);
        let u = _mm256_mul_ps(_mm256_sub_ps(x, _mm256_set1_ps(t.origin[0])), ir);
        let v = _mm256_mul_ps(_mm256_sub_ps(y, _mm256_set1_ps(t.origin[1])), ir);
        let (fu, fv) = (_mm256_floor_ps(u), _mm256_floor_ps(v));
        let abs = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fff_ffff));
        let finite =
            _mm256_cmp_ps::<_CMP_LT_OQ>(_mm256_and_ps(a, abs), _mm256_set1_ps(f32::INFINITY));
        let ge0 = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(u, zero),
            _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero),
        );
        let below = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_LT_OQ>(fu, _mm256_set1_ps((t.nx - 1) as f32)),
            _mm256_cmp_ps::<_CMP_LT_OQ>(fv, _mm256_set1_ps((t.ny - 1) as f32)),
        );
        let inside = _mm256_and_ps(_mm256_and_ps(ge0, below), finite);
        let cu = _mm256_cvttps_epi32(_mm256_and_ps(fu, inside));
        let cv = _mm256_cvttps_epi32(_mm256_and_ps(fv, inside));
        let cell = _mm256_add_epi32(_mm256_mullo_epi32(cv, _mm256_set1_epi32(t.nx as i32)), cu);
        // SAFETY: `cell` is a corner index of a cell (0 outside the grid).
        let known = unsafe {
            _mm256_mask_i32gather_epi32::<4>(
                _mm256_setzero_si256(),
                t.known.as_ptr(),
                cell,
                _mm256_castps_si256(inside),
            )
        };
        let known = _mm256_and_ps(_mm256_castsi256_ps(known), inside);
        // Lattice coordinates (exact, see the portable pass), node (0, 0)
        // outside.
        let (lu, lv) = (_mm256_mul_ps(u, subf), _mm256_mul_ps(v, subf));
        let (flu, flv) = (_mm256_floor_ps(lu), _mm256_floor_ps(lv));
        let (tx, ty) = (_mm256_sub_ps(lu, flu), _mm256_sub_ps(lv, flv));
        let col = _mm256_cvttps_epi32(_mm256_and_ps(flu, inside));
        let row = _mm256_cvttps_epi32(_mm256_and_ps(flv, inside));
        let nd00 = _mm256_add_epi32(
            _mm256_mullo_epi32(row, _mm256_set1_epi32(t.nodes_x as i32)),
            col,
        );
        let (gx, gy) = (_mm256_sub_ps(one, tx), _mm256_sub_ps(one, ty));
        let ws = [
            _mm256_mul_ps(gx, gy),
            _mm256_mul_ps(tx, gy),
            _mm256_mul_ps(gx, ty),
            _mm256_mul_ps(tx, ty),
        ];
        (inside, known, nd00, ws)
    }

    /// `((w0 v0 + w1 v1) + w2 v2) + w3 v3` per lane, the portable order,
    /// with `v(k)` the value at node `k` (00, 10, 01, 11).
    #[target_feature(enable = "avx2,fma,f16c")]
    fn bilinear(w: &[__m256; 4], v: impl Fn(usize) -> __m256) -> __m256 {
        _mm256_add_ps(
            _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(w[0], v(0)), _mm256_mul_ps(w[1], v(1))),
                _mm256_mul_ps(w[2], v(2)),
            ),
            _mm256_mul_ps(w[3], v(3)),
        )
    }

    /// [`BakedEnm::direction_interval`](super::BakedEnm) for eight angles
    /// (finite, radians): the two direction indices and the fraction.
    #[target_feature(enable = "avx2,fma,f16c")]
    fn direction_interval(a: __m256, nd: i32) -> (__m256i, __m256) {
        let turns = _mm256_mul_ps(
            _mm256_add_ps(a, _mm256_set1_ps(std::f32::consts::PI)),
            _mm256_set1_ps(1.0 / std::f32::consts::TAU),
        );
        let r = _mm256_mul_ps(
            _mm256_sub_ps(turns, _mm256_floor_ps(turns)),
            _mm256_set1_ps(nd as f32),
        );
        let k = _mm256_min_epi32(
            _mm256_cvttps_epi32(_mm256_floor_ps(r)),
            _mm256_set1_epi32(nd - 1),
        );
        let ta = _mm256_max_ps(
            _mm256_min_ps(_mm256_sub_ps(r, _mm256_cvtepi32_ps(k)), _mm256_set1_ps(1.0)),
            _mm256_setzero_ps(),
        );
        (k, ta)
    }
}

/// Index into [`BakedEnm::psdf`] of direction `k` at node `node`.
#[inline(always)]
fn psdf_entry(t: &BakedEnm, k: usize, node: usize) -> usize {
    k * t.sdf.len() + node
}

/// Two PSDF values, metres, rounded to half precision: `lo` in the low 16
/// bits, `hi` in the high 16.
fn half_pair(lo: f32, hi: f32) -> u32 {
    f16::from_f32(lo).to_bits() as u32 | (f16::from_f32(hi).to_bits() as u32) << 16
}

/// The f32 value of half-precision bits (exact).
#[inline(always)]
fn half_to_f32(h: u16) -> f32 {
    f16::from_bits(h).to_f32()
}
