//! The ENM-MCL paper's observation model on an [`enm::Enm`], with an optional
//! truncation of the per-beam cost.
//!
//! Per beam i, `s_i` is the SDF and `psdf_i` the projective SDF (metres)
//! queried at the map-frame end point of the beam along the map-frame beam
//! direction. The paper's likelihood is
//! `ln p = -lambda * mean_i (|s_i| + |psdf_i|) / 2`. With a truncation
//! `tau` (metres; default 1 m, see [`DEFAULT_MAX_COST`]) and an open-space
//! level `l <= tau` (see below) the per-beam cost is
//!
//! - `tau` when `|s_i| >= l` (whatever the PSDF), and
//! - `min((|s_i| + |psdf_i|) / 2, tau)` otherwise,
//!
//! and `ln p = -lambda * mean_i cost_i`. The first rule skips the expensive
//! PSDF branch for those beams ([`Enm::query_batch_truncated`]).
//!
//! - With `l = tau` it is what `min(.., tau)` would give anyway, since
//!   geometrically `|psdf| >= |sdf|` (a distance along a ray is never
//!   shorter than the distance to the nearest surface); the learned PSDF can
//!   be smaller than `|s|` at some points, and the rule makes the cost
//!   exactly `tau` there too.
//! - Open space: the learned SDF is a distance only near surfaces and
//!   flattens out at a plateau farther away ([`Enm::sdf_plateau`]; 0.39 to
//!   0.46 m on the shipped worlds' models). Without the open-space level, a
//!   beam that ends in the middle of a corridor, metres short of or past the
//!   wall the map has along it, costs only about 0.36 m. In a row of
//!   identical rooms such beams (a corridor's end wall seen from a
//!   look-alike pose) are what tells the poses apart. So during global
//!   search ([`ObservationModel::log_likelihoods_global`]) `l` is by default
//!   [`OPEN_SPACE_FRACTION`] of the plateau ([`EnmObservation::open_space`]);
//!   while tracking `l = tau`. The open-space step would bias tracking:
//!   beams that end on a person near a wall cost 1 m or much less depending
//!   on which side of the level their end points fall (measured on
//!   `dynamic_people`: 7.6 cm ATE with the level while tracking, against
//!   3.2 cm without).
//!
//! The truncation makes the likelihood robust to obstacles that are not in
//! the map (one such beam costs at most `tau`), and it equals the paper's
//! likelihood wherever all beam costs are below `tau` and all end points lie
//! nearer than `l` to a surface.
//!
//! lambda = 20, 128 beams evenly decimated over the scan; invalid beams
//! (NaN, inf, out of range) are skipped.

use std::cell::RefCell;
use std::sync::Arc;

use enm::{BakedEnm, Enm};
use rayon::prelude::*;
use std::f64::consts::{PI, TAU};

use crate::Pose2;
use crate::bins::{group_by_rank, rank_few_keys};
use crate::observation::{BeamTerm, ObservationModel, see_through_beams};
use crate::particles::{ParticleSet, map_index};
use crate::scan::{BeamEnds, Scan};
use crate::trig::sin_cos_each;

/// Particles per ENM batch query inside one parallel chunk (keeps the
/// query buffers in cache; does not change results).
const QUERY_PARTICLES: usize = 256;

/// Default truncation of the per-beam cost, metres. It bounds what one beam
/// on an unmapped obstacle costs, is what a beam ending in open space costs
/// (see [`EnmObservation::open_space`]), and equals the paper's cost
/// wherever an end point lies near a surface and costs less than 1 m.
pub const DEFAULT_MAX_COST: f64 = 1.0;

/// Share of the model's open-space SDF level ([`Enm::sdf_plateau`]) from
/// which an end point counts as in open space (see
/// [`EnmObservation::open_space`]).
pub const OPEN_SPACE_FRACTION: f64 = 0.8;

/// ENM observation model.
#[derive(Clone, Debug)]
pub struct EnmObservation {
    enm: Arc<Enm>,
    /// The network tabulated as a cache ([`BakedEnm`]): when set, every
    /// query goes to it instead of the network. `None` (the default)
    /// queries the network.
    baked: Option<Arc<BakedEnm>>,
    /// Scale of the cost, 1/metres (paper: 20).
    pub lambda: f64,
    /// Number of beams, evenly decimated over the scan (paper: 128).
    pub max_beams: usize,
    /// Truncation `tau` of the per-beam cost, metres (see the module docs);
    /// `None` is the paper's untruncated likelihood. Default `Some(1.0)`.
    /// A NaN or non-positive value counts as `None`.
    pub max_cost: Option<f64>,
    /// Two-stage screening of hopeless particles (see [`Screening`]);
    /// `None` evaluates every particle on every beam.
    pub screening: Option<Screening>,
    /// Open-space level, metres: during global search, with a truncation
    /// `tau`, a beam whose end point has `|sdf| >=` this value costs the
    /// full `tau` (see the module docs for why not while tracking). The learned SDF
    /// is a distance only near surfaces and flattens out at
    /// [`Enm::sdf_plateau`] in open space, where the plain cost stays near
    /// `(plateau + psdf) / 2` (about 0.36 m) however far a beam overshoots
    /// the surfaces around it. Such a beam ends in space the map knows to be
    /// free, so its cost is the truncation's. Default:
    /// [`OPEN_SPACE_FRACTION`] of the plateau; `None` (or a value that is
    /// NaN, not positive, or at least `tau`) gives the plain truncated cost.
    pub open_space: Option<f64>,
}

/// Two-stage screening of the particles, for global search: it applies only
/// to the filter's global-phase updates
/// ([`ObservationModel::log_likelihoods_global`]), never while tracking.
///
/// Stage 1 evaluates every particle on every `stride`-th of the beams and
/// takes the mean cost over them as an estimate of its mean cost over all
/// beams. A particle whose estimate is more than `margin` (metres of mean
/// cost) above the best particle's estimate keeps that estimate: its weight
/// is then below `exp(-lambda * margin)` times the best one's (with
/// lambda = 20 and the default 0.3 m: 0.25%). Every other particle is also
/// evaluated on the remaining beams and gets the exact likelihood over all
/// beams, bit for bit what it gets without screening. During a global search
/// most particles are far from the truth, so most stop after stage 1; while
/// tracking, almost every particle survives and the cost is that of one full
/// pass.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Screening {
    /// Every `stride`-th beam goes into stage 1 (default 4: 32 of 128 beams).
    /// Values below 2, or scans with fewer than `4 * stride` valid beams,
    /// turn screening off.
    pub stride: usize,
    /// Metres of mean beam cost above the best stage-1 estimate beyond which
    /// a particle stops after stage 1 (default 0.3). NaN or negative turns
    /// screening off.
    pub margin: f64,
    /// Global-search sets smaller than this are not screened (default
    /// 4,096): a small set, as the KLD bound leaves once the search has
    /// narrowed, has few hopeless particles, and the second pass would only
    /// add overhead.
    pub min_particles: usize,
}

impl Default for Screening {
    fn default() -> Self {
        Self {
            stride: 4,
            margin: 0.3,
            min_particles: 4096,
        }
    }
}

/// Query buffers of one parallel task (reused across its chunks).
#[derive(Default)]
struct Buffers {
    qx: Vec<f32>,
    qy: Vec<f32>,
    qa: Vec<f32>,
    sdf: Vec<f32>,
    psdf: Vec<f32>,
    /// Screening stage 2: the survivors' poses.
    pose: PoseColumns,
    /// Screening stage 2: the full cost sum of each survivor.
    sums: Vec<f64>,
}

/// The poses of the particles of one batch, side by side: x, y (metres,
/// f32), cos and sin of yaw (f32), yaw (radians).
#[derive(Default)]
struct PoseColumns {
    x: Vec<f32>,
    y: Vec<f32>,
    cos: Vec<f32>,
    sin: Vec<f32>,
    yaw: Vec<f64>,
}

impl Buffers {
    fn ensure(&mut self, n: usize) {
        for v in [
            &mut self.qx,
            &mut self.qy,
            &mut self.qa,
            &mut self.sdf,
            &mut self.psdf,
        ] {
            if v.len() < n {
                v.resize(n, 0.0);
            }
        }
    }
}

impl EnmObservation {
    /// A model with the paper's lambda = 20 and 128 beams, and the default
    /// truncation of 1 m ([`DEFAULT_MAX_COST`]).
    pub fn new(enm: Arc<Enm>) -> Self {
        Self {
            lambda: 20.0,
            max_beams: 128,
            max_cost: Some(DEFAULT_MAX_COST),
            screening: Some(Screening::default()),
            open_space: enm.sdf_plateau().map(|p| OPEN_SPACE_FRACTION * p as f64),
            baked: None,
            enm,
        }
    }

    /// Sets the open-space level (metres; `None`: the plain truncated cost).
    pub fn with_open_space(mut self, level: Option<f64>) -> Self {
        self.open_space = level;
        self
    }

    /// Queries `baked` (the model's network tabulated, see [`BakedEnm`])
    /// instead of the network; `None` queries the network.
    pub fn with_baked(mut self, baked: Option<Arc<BakedEnm>>) -> Self {
        self.baked = baked;
        self
    }

    /// Whether the queries go to a baked map.
    pub fn is_baked(&self) -> bool {
        self.baked.is_some()
    }

    /// Sets the two-stage screening (`None`: every particle on every beam).
    pub fn with_screening(mut self, screening: Option<Screening>) -> Self {
        self.screening = screening;
        self
    }

    /// Sets lambda (1/metres).
    pub fn with_lambda(mut self, lambda: f64) -> Self {
        self.lambda = lambda;
        self
    }

    /// Sets the number of beams.
    pub fn with_max_beams(mut self, n: usize) -> Self {
        self.max_beams = n;
        self
    }

    /// Sets the truncation of the per-beam cost (metres); `None` gives the
    /// paper's untruncated likelihood.
    pub fn with_max_cost(mut self, tau: Option<f64>) -> Self {
        self.max_cost = tau;
        self
    }

    /// The truncation in effect (`None` for NaN or non-positive values).
    fn tau(&self) -> Option<f64> {
        self.max_cost.filter(|t| *t > 0.0)
    }

    /// The `|sdf|` from which a beam costs `tau` (f32, the test the
    /// truncated query uses): the open-space level when it is below `tau`.
    fn full_cost_from(&self, tau: f64) -> f32 {
        match self.open_space {
            Some(l) if l > 0.0 && l < tau => l as f32,
            _ => tau as f32,
        }
    }
}

impl EnmObservation {
    /// Per-beam costs (metres, exact in f32) of `beams` for the particles
    /// `ids` (indices into `particles`), written beam-major into
    /// `costs[b * ids.len() + j]` (the layout of the queries).
    ///
    /// The queries are laid out beam-major (beam `b` of every particle, then
    /// beam `b + 1`). The callers pass `ids` in [`query_order`], where
    /// neighbouring particles have nearly the same yaw and position, so
    /// consecutive queries have similar end points and angles, and the ENM
    /// kernel's groups skip more zero inputs. Each query's result does not
    /// depend on its neighbours, so the costs are the same bits in any
    /// layout.
    fn beam_costs(
        &self,
        poses: Poses,
        beams: &BeamEnds,
        open: bool,
        buf: &mut Buffers,
        costs: &mut [f32],
    ) {
        let nk = beams.len();
        let np = poses.len();
        let tau = self.tau();
        let tau32 = tau.map(|t| t as f32);
        buf.ensure(np * nk);
        let m = np * nk;
        let (bx, by, ba) = (&beams.x, &beams.y, &beams.angle);
        let max_abs_angle = ba.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        let shift_ok = poses
            .yaw
            .iter()
            .all(|y| y.abs() + max_abs_angle < WRAP_BY_SHIFT);
        let q = [&mut buf.qx[..m], &mut buf.qy[..m], &mut buf.qa[..m]];
        end_points(&poses, [bx, by, ba], shift_ok, q);
        let (qx, qy, qa) = (&buf.qx[..m], &buf.qy[..m], &buf.qa[..m]);
        let (sdf, psdf) = (&mut buf.sdf[..m], &mut buf.psdf[..m]);
        let costs = &mut costs[..m];
        match (tau, tau32) {
            (Some(t), Some(t32)) => {
                let cut = if open { self.full_cost_from(t) } else { t32 };
                match &self.baked {
                    Some(b) => b.query_batch_truncated(qx, qy, qa, cut, sdf, psdf),
                    None => self.enm.query_batch_truncated(qx, qy, qa, cut, sdf, psdf),
                }
                truncated_costs(sdf, psdf, [t32, cut, f32_at_or_above(t)], costs);
            }
            _ => {
                match &self.baked {
                    Some(b) => b.query_batch(qx, qy, qa, sdf, psdf),
                    None => self.enm.query_batch(qx, qy, qa, sdf, psdf),
                }
                plain_costs(sdf, psdf, costs);
            }
        }
    }
}

/// Some rows of [`PoseColumns`].
#[derive(Clone, Copy)]
struct Poses<'a> {
    x: &'a [f32],
    y: &'a [f32],
    cos: &'a [f32],
    sin: &'a [f32],
    yaw: &'a [f64],
}

impl<'a> Poses<'a> {
    fn len(&self) -> usize {
        self.x.len()
    }

    /// The rows `r`.
    fn rows(&self, r: std::ops::Range<usize>) -> Poses<'a> {
        Poses {
            x: &self.x[r.clone()],
            y: &self.y[r.clone()],
            cos: &self.cos[r.clone()],
            sin: &self.sin[r.clone()],
            yaw: &self.yaw[r],
        }
    }
}

/// Particles per task of [`PoseColumns::fill`].
const POSE_TASK: usize = 4096;

impl PoseColumns {
    /// Holds the poses of the particles `ids`, in that order (in parallel
    /// for a large set; each row is computed on its own, so the same bits).
    fn fill(&mut self, particles: &ParticleSet, ids: &[u32]) -> Poses<'_> {
        let n = ids.len();
        for v in [&mut self.x, &mut self.y, &mut self.cos, &mut self.sin] {
            v.resize(n, 0.0);
        }
        self.yaw.resize(n, 0.0);
        if n > POSE_TASK {
            self.x
                .par_chunks_mut(POSE_TASK)
                .zip(self.y.par_chunks_mut(POSE_TASK))
                .zip(self.cos.par_chunks_mut(POSE_TASK))
                .zip(self.sin.par_chunks_mut(POSE_TASK))
                .zip(self.yaw.par_chunks_mut(POSE_TASK))
                .zip(ids.par_chunks(POSE_TASK))
                .for_each(|(((((x, y), c), s), yaw), ids)| {
                    pose_rows(particles, ids, [x, y, c, s], yaw)
                });
        } else {
            let xycs = [&mut self.x[..], &mut self.y, &mut self.cos, &mut self.sin];
            pose_rows(particles, ids, xycs, &mut self.yaw);
        }
        self.view()
    }

    /// Holds the rows `rows` of `from`, in that order.
    fn pick(&mut self, from: Poses, rows: &[usize]) -> Poses<'_> {
        self.x.clear();
        self.y.clear();
        self.cos.clear();
        self.sin.clear();
        self.yaw.clear();
        for &r in rows {
            self.x.push(from.x[r]);
            self.y.push(from.y[r]);
            self.cos.push(from.cos[r]);
            self.sin.push(from.sin[r]);
            self.yaw.push(from.yaw[r]);
        }
        self.view()
    }

    fn view(&self) -> Poses<'_> {
        Poses {
            x: &self.x,
            y: &self.y,
            cos: &self.cos,
            sin: &self.sin,
            yaw: &self.yaw,
        }
    }
}

/// The rows of [`PoseColumns::fill`] for the particles `ids`: x, y (metres)
/// and the cosine and sine of the yaw in f32 into `xycs`, the yaw (radians)
/// into `yaw`.
fn pose_rows(particles: &ParticleSet, ids: &[u32], xycs: [&mut [f32]; 4], yaw: &mut [f64]) {
    let [x, y, c, s] = xycs;
    for (k, &id) in ids.iter().enumerate() {
        let i = id as usize;
        x[k] = particles.x[i] as f32;
        y[k] = particles.y[i] as f32;
        yaw[k] = particles.yaw[i];
    }
    // The sines and cosines a block at a time (libm's bits, four lanes
    // wide where the CPU has AVX2).
    const BLOCK: usize = 256;
    let (mut sin, mut cos) = ([0.0f64; BLOCK], [0.0f64; BLOCK]);
    for (b, yaws) in yaw.chunks(BLOCK).enumerate() {
        let m = yaws.len();
        sin_cos_each(yaws, &mut sin[..m], &mut cos[..m]);
        let o = b * BLOCK;
        for k in 0..m {
            c[o + k] = cos[k] as f32;
            s[o + k] = sin[k] as f32;
        }
    }
}

/// Defines `$name`, which runs the `#[inline(always)]` function `$body`
/// compiled for AVX2 when the CPU has it, so that its loops run eight f32
/// (four f64) lanes wide, and as it is otherwise. The same operations either
/// way (Rust fuses no multiply-add), so the same bits.
macro_rules! wide {
    ($(#[$m:meta])* fn $name:ident($($a:ident: $t:ty),* $(,)?) => $body:ident) => {
        $(#[$m])*
        fn $name($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn avx2($($a: $t),*) {
                    $body($($a),*)
                }
                if enm::lane::simd_level() != enm::lane::SimdLevel::Portable {
                    // SAFETY: `simd_level` found AVX2 on this CPU.
                    return unsafe { avx2($($a),*) };
                }
            }
            $body($($a),*)
        }
    };
}

wide! {
    /// The map-frame end points (metres) and directions (radians, wrapped to
    /// (-pi, pi]) of every beam for every particle of `poses`, beam-major:
    /// `q = [x, y, angle]`, entry `b * n + j` for beam `b` and particle `j`.
    /// The beams are `beams = [x, y, angle]` in `base_link`. `shift_ok`:
    /// every `yaw + angle` is within [`WRAP_BY_SHIFT`].
    fn end_points(poses: &Poses, beams: [&[f64]; 3], shift_ok: bool, q: [&mut [f32]; 3])
        => end_points_body
}

#[inline(always)]
fn end_points_body(p: &Poses, beams: [&[f64]; 3], shift_ok: bool, q: [&mut [f32]; 3]) {
    let n = p.x.len();
    let [qx, qy, qa] = q;
    let (x, y, c, s) = (&p.x[..n], &p.y[..n], &p.cos[..n], &p.sin[..n]);
    let yaws = &p.yaw[..n];
    for (b, ((&bx, &by), &ba)) in beams[0].iter().zip(beams[1]).zip(beams[2]).enumerate() {
        let (ex, ey) = (bx as f32, by as f32);
        let (qx, qy, qa) = (
            &mut qx[b * n..b * n + n],
            &mut qy[b * n..b * n + n],
            &mut qa[b * n..b * n + n],
        );
        for j in 0..n {
            qx[j] = x[j] + (c[j] * ex - s[j] * ey);
            qy[j] = y[j] + (s[j] * ex + c[j] * ey);
        }
        // The ENM accepts any angle; wrapping keeps f32 precision.
        if shift_ok {
            for (a, &yaw) in qa.iter_mut().zip(yaws) {
                *a = wrap_by_shift(yaw + ba) as f32;
            }
        } else {
            for (a, &yaw) in qa.iter_mut().zip(yaws) {
                *a = crate::wrap_angle(yaw + ba) as f32;
            }
        }
    }
}

wide! {
    /// [`truncated_cost`] of every query: `costs[q]` from `sdf[q]` and
    /// `psdf[q]`, with `cuts = [tau32, cut, f32_at_or_above(tau)]`.
    fn truncated_costs(sdf: &[f32], psdf: &[f32], cuts: [f32; 3], costs: &mut [f32])
        => truncated_costs_body
}

#[inline(always)]
fn truncated_costs_body(sdf: &[f32], psdf: &[f32], cuts: [f32; 3], costs: &mut [f32]) {
    for ((c, &s), &p) in costs.iter_mut().zip(sdf).zip(psdf) {
        *c = truncated_cost(s, p, cuts[2], cuts[0], cuts[1]);
    }
}

/// The smallest f32 at or above `t` (+inf above the f32 range, NaN for
/// NaN): for every f32 `c`, `c < f32_at_or_above(t)` exactly when
/// `(c as f64) < t`, since no f32 lies between `t` and it.
fn f32_at_or_above(t: f64) -> f32 {
    let r = t as f32;
    if (r as f64) < t { r.next_up() } else { r }
}

wide! {
    /// The untruncated cost `(|sdf| + |psdf|) / 2` of every query.
    fn plain_costs(sdf: &[f32], psdf: &[f32], costs: &mut [f32]) => plain_costs_body
}

#[inline(always)]
fn plain_costs_body(sdf: &[f32], psdf: &[f32], costs: &mut [f32]) {
    for ((c, &s), &p) in costs.iter_mut().zip(sdf).zip(psdf) {
        *c = 0.5 * (s.abs() + p.abs());
    }
}

/// What every stage of one evaluation shares: the poses of the particles
/// in the order in which they are evaluated (see [`query_order`]), computed
/// once for all stages, and whether the filter is searching globally (the
/// open-space level and the screening apply).
#[derive(Clone, Copy)]
struct Evaluation<'a> {
    poses: Poses<'a>,
    global: bool,
}

impl<'a> Evaluation<'a> {
    /// The poses of chunk `k` (of [`QUERY_PARTICLES`]), which holds `n`.
    fn chunk(&self, k: usize, n: usize) -> Poses<'a> {
        let start = k * QUERY_PARTICLES;
        self.poses.rows(start..start + n)
    }
}

/// The beams of a screened evaluation: stage 1 takes every `stride`-th beam
/// (`first`), stage 2 the others (`rest`), both in beam order.
struct Stages {
    first: BeamEnds,
    rest: BeamEnds,
    stride: usize,
}

impl EnmObservation {
    /// The log-likelihoods of the particles of `ev.poses` into `out`, for
    /// the `nb >= 1` beam end points `ends`.
    fn sorted_log_likelihoods(&self, ev: Evaluation, ends: &BeamEnds, out: &mut [f64]) {
        let nb = ends.len();
        let Some((stride, margin)) = self.screening_for(ev.global, nb, out.len()) else {
            // Every particle on every beam.
            self.unscreened(ev, ends, out);
            return;
        };
        // Screening. Stage 1: every particle on every `stride`-th beam.
        let stages = Stages {
            first: ends.select((0..nb).step_by(stride)),
            rest: ends.select((0..nb).filter(|k| k % stride != 0)),
            stride,
        };
        let c1 = self.stage_one(ev, &stages.first, out);
        // Best stage-1 log-likelihood (NaN never wins).
        let best = out
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f64::NEG_INFINITY, f64::max);
        if best == f64::NEG_INFINITY {
            return;
        }
        let cut = best - self.lambda * margin;
        self.stage_two(ev, &stages, &c1, cut, out);
    }

    /// The screening's stride and margin (metres) when it applies: during a
    /// global search (`global`), to `nb` beams and `n` particles (see
    /// [`Screening`]); else `None`.
    #[inline]
    fn screening_for(&self, global: bool, nb: usize, n: usize) -> Option<(usize, f64)> {
        let stride = self.screening.map_or(0, |s| s.stride);
        let margin = self.screening.map_or(f64::NAN, |s| s.margin);
        let min_particles = self.screening.map_or(0, |s| s.min_particles);
        if !global
            || stride < 2
            || nb < 4 * stride
            || margin.is_nan()
            || margin < 0.0
            || n < min_particles
        {
            None
        } else {
            Some((stride, margin))
        }
    }

    /// Every particle on all the beams `all`: `out[k]` is `-lambda` times
    /// the mean cost of the particle of row `k` of `ev.poses`.
    #[inline]
    fn unscreened(&self, ev: Evaluation, all: &BeamEnds, out: &mut [f64]) {
        let nb = all.len();
        let scale = self.lambda / nb as f64;
        out.par_chunks_mut(QUERY_PARTICLES)
            .enumerate()
            .for_each(|(k, o)| {
                with_scratch(|b, costs| {
                    costs.resize(o.len() * nb, 0.0);
                    let poses = ev.chunk(k, o.len());
                    self.beam_costs(poses, all, ev.global, b, costs);
                    sums_in_beam_order(costs, o);
                    for oj in o.iter_mut() {
                        *oj *= -scale;
                    }
                })
            });
    }

    /// Screening stage 1: every particle on the beams `first`. Writes the
    /// stage-1 estimate of each log-likelihood into `out` (kept by the
    /// particles that are screened out) and returns the per-beam costs,
    /// beam-major within each chunk of [`QUERY_PARTICLES`] particles.
    #[inline]
    fn stage_one(&self, ev: Evaluation, first: &BeamEnds, out: &mut [f64]) -> Vec<f32> {
        let n1 = first.len();
        let mut c1 = vec![0.0f32; out.len() * n1];
        c1.par_chunks_mut(QUERY_PARTICLES * n1)
            .zip(out.par_chunks_mut(QUERY_PARTICLES))
            .enumerate()
            .for_each(|(k, (c, o))| {
                with_scratch(|b, _| {
                    let poses = ev.chunk(k, o.len());
                    self.beam_costs(poses, first, ev.global, b, c);
                    // The stage-1 estimate of the mean cost, kept by the
                    // particles that are screened out.
                    sums_in_beam_order(c, o);
                    for oj in o.iter_mut() {
                        *oj = -self.lambda * *oj / n1 as f64;
                    }
                })
            });
        c1
    }

    /// Screening stage 2: the particles whose stage-1 estimate in `out` is
    /// at least `cut` on the remaining beams, then the full mean over all
    /// beams in beam order (the same bits as without screening), with the
    /// stage-1 costs `c1`.
    #[inline]
    fn stage_two(&self, ev: Evaluation, stages: &Stages, c1: &[f32], cut: f64, out: &mut [f64]) {
        let (n1, n2) = (stages.first.len(), stages.rest.len());
        let (nb, stride) = (n1 + n2, stages.stride);
        let scale = self.lambda / nb as f64;
        out.par_chunks_mut(QUERY_PARTICLES)
            .zip(c1.par_chunks(QUERY_PARTICLES * n1))
            .enumerate()
            .for_each(|(k, (o, c))| {
                with_scratch(|b, c2| {
                    let js: Vec<usize> = (0..o.len()).filter(|&j| o[j] >= cut).collect();
                    if js.is_empty() {
                        return;
                    }
                    c2.resize(js.len() * n2, 0.0);
                    // The survivors' poses, out of the buffers while they
                    // are read.
                    let mut columns = std::mem::take(&mut b.pose);
                    let poses = columns.pick(ev.chunk(k, o.len()), &js);
                    self.beam_costs(poses, &stages.rest, ev.global, b, c2);
                    b.pose = columns;
                    let sums = &mut b.sums;
                    sums.clear();
                    sums.resize(js.len(), 0.0);
                    survivor_sums([c, c2], o.len(), &js, stride, sums);
                    for (&j, &cost) in js.iter().zip(sums.iter()) {
                        o[j] = -scale * cost;
                    }
                })
            });
    }
}

/// Yaw buckets of [`query_order`] over (-pi, pi].
const YAW_BUCKETS: f64 = 512.0;
/// Cell size (metres) of the position part of [`query_order`]'s key.
const ORDER_CELL: f64 = 0.25;

/// The order in which the particles are evaluated: by yaw bucket (of
/// 2 pi / 512), then by x and y cell (0.25 m), then by index. Particles that
/// are neighbours in this order have nearly the same beam angles and nearby
/// end points. With the beam-major query layout of `beam_costs`, the ENM
/// kernel's groups of 48 queries then hold similar queries, whose ReLU
/// units tend to be zero together, and the kernel skips inputs that are
/// zero in the whole group. Measured on the trained `inhouse` model
/// (active inputs of the second / third PSDF layer, of 22; one query alone
/// has about 11-13 non-zero): first global updates 20.2 / 18.8 in
/// particle-major index order, 14.7 / 16.6 in this order; tracking
/// 18.3 / 17.3 and 12.0 / 12.9. The order changes no result (each
/// particle's likelihood is computed on its own); it is a deterministic
/// function of the particle set.
fn query_order(particles: &ParticleSet) -> Vec<u32> {
    let n = particles.len();
    let (mut x0, mut y0) = (f64::INFINITY, f64::INFINITY);
    for i in 0..n {
        x0 = x0.min(particles.x[i]);
        y0 = y0.min(particles.y[i]);
    }
    // Saturating float-to-int conversions: NaN gives 0, a huge value the
    // largest bucket; any key is valid.
    let field = |v: f64, lo: f64| -> i64 { (((v - lo) / ORDER_CELL) as i64).min((1 << 20) - 1) };
    let keys = map_index(n, |i| {
        let yb =
            (((particles.yaw[i] + PI) * (YAW_BUCKETS / TAU)) as u64).min(YAW_BUCKETS as u64 - 1);
        (
            yb as i64,
            field(particles.x[i], x0),
            field(particles.y[i], y0),
        )
    });
    // Few distinct keys (a search whose modes have formed): by rank;
    // else (a spread set) by a parallel sort of the packed keys.
    if let Some((distinct, rank)) = rank_few_keys(&keys, n / FEW_KEYS) {
        let (order, _) = group_by_rank(&rank, distinct.len());
        return order.into_iter().map(|i| i as u32).collect();
    }
    let mut keyed: Vec<(u64, u32)> = keys
        .iter()
        .enumerate()
        .map(|(i, &(yb, x, y))| {
            (
                ((yb as u64) << 40) | ((x as u64) << 20) | y as u64,
                i as u32,
            )
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// [`query_order`] groups by rank while there are fewer than one distinct
/// key per this many particles. In the bench's steady global search
/// (80,000 particles in a few modes) that took 1.3 ms against 2.1 ms for
/// the sort; with one distinct key per eight particles (an early update of
/// a search) the hash map took 4.6 ms, twice the sort.
const FEW_KEYS: usize = 64;

impl EnmObservation {
    /// The log-likelihoods of all particles, during a global search
    /// (`global`: with the open-space level and the screening) or while
    /// tracking.
    fn evaluate(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        global: bool,
        out: &mut [f64],
    ) -> usize {
        let ends = BeamEnds::evenly_decimated(scan, self.max_beams, mount);
        let nb = ends.len();
        if nb == 0 {
            return 0;
        }
        // Particles are evaluated in `order` (see `query_order`); `sorted[k]`
        // is the log-likelihood of particle `order[k]`.
        let order = query_order(particles);
        let mut sorted = vec![0.0f64; out.len()];
        let mut columns = PoseColumns::default();
        let ev = Evaluation {
            poses: columns.fill(particles, &order),
            global,
        };
        self.sorted_log_likelihoods(ev, &ends, &mut sorted);
        for (&i, v) in order.iter().zip(&sorted) {
            out[i as usize] = *v;
        }
        nb
    }
}

impl ObservationModel for EnmObservation {
    /// The truncated likelihood without the open-space level (tracking).
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        self.evaluate(particles, scan, mount, false, out)
    }

    /// With the open-space level ([`EnmObservation::open_space`]).
    fn log_likelihoods_global(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        self.evaluate(particles, scan, mount, true, out)
    }

    fn beam_terms(
        &self,
        pose: &Pose2,
        scan: &Scan,
        mount: &Pose2,
        margin: f64,
        out: &mut Vec<BeamTerm>,
    ) -> bool {
        out.clear();
        let ends = BeamEnds::evenly_decimated(scan, self.max_beams, mount);
        let nb = ends.len();
        if nb == 0 {
            return true;
        }
        let mut one = ParticleSet::with_capacity(1);
        one.push(*pose, 0.0);
        let mut costs = vec![0.0f32; nb];
        let mut columns = PoseColumns::default();
        let poses = columns.fill(&one, &[0]);
        self.beam_costs(poses, &ends, false, &mut Buffers::default(), &mut costs);
        let (mut qx, mut qy, mut sdf) = (Vec::new(), Vec::new(), Vec::new());
        let through = see_through_beams(pose, mount, &ends, margin, |xs, ys, d| {
            qx.clear();
            qy.clear();
            qx.extend(xs.iter().map(|&v| v as f32));
            qy.extend(ys.iter().map(|&v| v as f32));
            sdf.resize(xs.len(), 0.0);
            self.enm.sdf_batch(&qx, &qy, &mut sdf);
            for (o, &v) in d.iter_mut().zip(&sdf) {
                *o = v as f64;
            }
        });
        out.extend(costs.iter().zip(&through).map(|(&c, &t)| BeamTerm {
            term: -self.lambda * c as f64,
            see_through: t,
        }));
        true
    }

    fn name(&self) -> &str {
        "enm"
    }
}

thread_local! {
    /// Query buffers and per-beam costs, reused across updates by each
    /// worker thread (a 256-particle task needs about 800 KB).
    static SCRATCH: RefCell<(Buffers, Vec<f32>)> = RefCell::new((Buffers::default(), Vec::new()));
}

/// Runs `f` with this thread's reusable buffers, or with fresh ones when
/// they are in use (a worker that steals another task while it waits inside
/// the nested parallel query). The buffers' old contents never reach a
/// result: every element read is written first.
fn with_scratch<R>(f: impl FnOnce(&mut Buffers, &mut Vec<f32>) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut guard) => {
            let (b, c) = &mut *guard;
            f(b, c)
        }
        Err(_) => f(&mut Buffers::default(), &mut Vec::new()),
    })
}

wide! {
    /// The sum over all beams, in beam order and in f64, of the cost of each
    /// survivor `s` of a screened chunk (chunk particle `js[s]`), into
    /// `sums[s]`: beam `k` is stage-1 beam `k / stride` when `stride`
    /// divides `k`, else the next remaining beam. Both cost arrays are
    /// beam-major: stage-1 beam `ia` of chunk particle `j` is
    /// `c[0][ia * np + j]` (`np` chunk particles), remaining beam `ir` of
    /// survivor `s` is `c[1][ir * ns + s]` (`ns` survivors). The survivors
    /// are summed side by side, beam after beam: per survivor the same
    /// additions in the same order as a loop over its beams.
    fn survivor_sums(c: [&[f32]; 2], np: usize, js: &[usize], stride: usize, sums: &mut [f64])
        => survivor_sums_body
}

#[inline(always)]
fn survivor_sums_body(c: [&[f32]; 2], np: usize, js: &[usize], stride: usize, sums: &mut [f64]) {
    let ns = js.len();
    if ns == 0 || np == 0 {
        return;
    }
    let [c1, c2] = c;
    let (n1, n2) = (c1.len() / np, c2.len() / ns);
    let (mut ia, mut ir) = (0, 0);
    for k in 0..n1 + n2 {
        if k % stride == 0 {
            let row = &c1[ia * np..ia * np + np];
            if ns == np {
                // Every particle survived (`js` is `0..np`): the row as is.
                for (sum, &v) in sums.iter_mut().zip(row) {
                    *sum += v as f64;
                }
            } else {
                for (sum, &j) in sums.iter_mut().zip(js) {
                    *sum += row[j] as f64;
                }
            }
            ia += 1;
        } else {
            let row = &c2[ir * ns..ir * ns + ns];
            for (sum, &v) in sums.iter_mut().zip(row) {
                *sum += v as f64;
            }
            ir += 1;
        }
    }
}

wide! {
    /// `out[j]` = the sum over beams, in ascending beam order and in f64, of
    /// the beam-major costs `c[b * out.len() + j]`: per particle the same
    /// additions in the same order as a sequential loop over its beams, with
    /// the particles side by side (so the loop vectorizes).
    fn sums_in_beam_order(c: &[f32], out: &mut [f64]) => sums_in_beam_order_body
}

#[inline(always)]
fn sums_in_beam_order_body(c: &[f32], out: &mut [f64]) {
    let np = out.len();
    out.fill(0.0);
    if np == 0 {
        return;
    }
    for row in c.chunks_exact(np) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v as f64;
        }
    }
}

/// Per-beam truncated cost (metres): `tau` when `|s| >= cut` (`cut <= tau`,
/// the test the truncated query uses, in f32), else
/// `min((|s| + |p|) / 2, tau)`. A NaN SDF or PSDF gives NaN (the filter then
/// rules the particle out). `below` is [`f32_at_or_above`] of `tau`, so the
/// comparison with the f64 `tau` runs in f32.
#[inline(always)]
fn truncated_cost(s: f32, p: f32, below: f32, tau32: f32, cut: f32) -> f32 {
    // Written as selects, without early returns, so the loop vectorizes. A
    // NaN SDF fails `>= cut` and makes `c` NaN, which is kept.
    let sa = s.abs();
    let c = 0.5 * (sa + p.abs());
    let keep = c.is_nan() | (c < below);
    let c = if keep { c } else { tau32 };
    if sa >= cut { tau32 } else { c }
}

/// Angles (radians) below this magnitude are wrapped by [`wrap_by_shift`].
const WRAP_BY_SHIFT: f64 = 2.5 * std::f64::consts::PI;

/// [`crate::wrap_angle`] (the same bits) for `|a| < 2.5 pi`, where
/// `floor((a + pi) / 2 pi)` is -1, 0 or 1 away from any rounding edge: a
/// single shift by `2 pi` chosen with selects. No `floor` (the baseline
/// x86-64 target has it only as a library call) and no branch, so the
/// per-beam loop vectorizes.
#[inline(always)]
fn wrap_by_shift(a: f64) -> f64 {
    use std::f64::consts::PI;
    let two_pi = 2.0 * PI;
    let r = if a > PI {
        a - two_pi
    } else if a <= -PI {
        a + two_pi
    } else {
        a
    };
    // The same final corrections as `wrap_angle`.
    let r = if r <= -PI { r + two_pi } else { r };
    if r > PI { r - two_pi } else { r }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrap_by_shift_matches_wrap_angle_bit_for_bit() {
        let mut edges = vec![0.0, -0.0, PI, -PI, 2.0 * PI, -2.0 * PI, 2.5 * PI, -2.5 * PI];
        for k in -3..=3 {
            let c = PI * k as f64;
            for d in 1..4u64 {
                edges.push(f64::from_bits(c.to_bits() + d));
                edges.push(f64::from_bits(c.to_bits().saturating_sub(d)));
            }
        }
        let sweep = (0..200_001).map(|i| -7.85 + 15.7 * i as f64 / 200_000.0);
        for a in edges.into_iter().chain(sweep) {
            if a.abs() >= WRAP_BY_SHIFT {
                continue;
            }
            let (got, want) = (wrap_by_shift(a), crate::wrap_angle(a));
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "angle {a:e}: {got:e} vs {want:e}"
            );
        }
    }

    /// The slow, obvious [`query_order`]: every particle's key, then a sort
    /// by (key, index).
    fn query_order_by_sort(p: &ParticleSet) -> Vec<u32> {
        let x0 = p.x.iter().copied().fold(f64::INFINITY, f64::min);
        let y0 = p.y.iter().copied().fold(f64::INFINITY, f64::min);
        let cell = |v: f64, lo: f64| (((v - lo) / ORDER_CELL).floor() as u64).min((1 << 20) - 1);
        let mut idx: Vec<u32> = (0..p.len() as u32).collect();
        idx.sort_by_key(|&i| {
            let i = i as usize;
            let yb = (((p.yaw[i] + PI) / TAU * YAW_BUCKETS).floor() as u64).min(511);
            ((yb, cell(p.x[i], x0), cell(p.y[i], y0)), i)
        });
        idx
    }

    #[test]
    fn query_order_is_a_sort_by_key_then_index() {
        let mut rng = crate::rng::rng_from_seed(3);
        // A spread set (a sort of all particles) and one in three tight
        // modes, copies side by side (grouped by rank).
        let mut spread = ParticleSet::default();
        let mut modes = ParticleSet::default();
        for i in 0..20_000 {
            let u = |r: &mut crate::rng::McRng| crate::rng::uniform(r);
            spread.push(
                Pose2::new(
                    30.0 * u(&mut rng),
                    20.0 * u(&mut rng),
                    PI * (2.0 * u(&mut rng) - 1.0),
                ),
                0.0,
            );
            let m = ((i / 7) % 3) as f64;
            let jitter = 0.3 * u(&mut rng);
            modes.push(
                Pose2::new(5.0 * m + jitter, 2.0 - m + jitter, m - 1.0 + 0.05 * jitter),
                0.0,
            );
        }
        for p in [&spread, &modes] {
            assert_eq!(query_order(p), query_order_by_sort(p));
        }
    }

    #[test]
    fn the_f32_at_or_above_a_cut_compares_as_the_f64_cut() {
        let f32s = |c: f32| {
            [
                c,
                c.next_up(),
                c.next_up().next_up(),
                c.next_down(),
                -c,
                0.0,
                f32::INFINITY,
                f32::NAN,
            ]
        };
        for t in [
            1.0,
            0.3,
            0.1 + 1e-12,
            1e-50,
            1e300,
            f64::INFINITY,
            1e-40,
            0.0,
            2.5e38,
        ] {
            let at = f32_at_or_above(t);
            assert!(at as f64 >= t, "{t:e}: {at:e}");
            for c in f32s(t as f32).into_iter().chain(f32s(at)) {
                assert_eq!(c < at, (c as f64) < t, "{t:e}, {c:e}");
            }
        }
        assert!(f32_at_or_above(f64::NAN).is_nan());
    }

    #[test]
    fn beam_order_sums_match_the_sequential_sum() {
        let nk = 37;
        let np = 21;
        let c: Vec<f32> = (0..np * nk)
            .map(|i| ((i * 7919 % 1000) as f32 * 1.37e-3).sqrt())
            .collect();
        let mut out = vec![0.0; np];
        sums_in_beam_order(&c, &mut out);
        for (j, o) in out.iter().enumerate() {
            // Particle j alone: its beams in order, from 0.0, in f64.
            let want = (0..nk).fold(0.0f64, |a, b| a + c[b * np + j] as f64);
            assert_eq!(o.to_bits(), want.to_bits(), "particle {j}");
        }
    }
}
