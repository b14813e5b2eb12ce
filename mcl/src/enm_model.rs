//! The ENM-MCL paper's observation model on an [`enm::Enm`], with an optional
//! truncation of the per-beam cost.
//!
//! Per beam i, `s_i` is the SDF and `psdf_i` the projective SDF (metres)
//! queried at the map-frame end point of the beam along the map-frame beam
//! direction. The paper's likelihood is
//! `ln p = -lambda * mean_i (|s_i| + |psdf_i|) / 2`. With a truncation
//! `tau` (metres; default 1 m, see [`DEFAULT_MAX_COST`]) the per-beam cost is
//!
//! - `tau` when `|s_i| >= tau` (whatever the PSDF), and
//! - `min((|s_i| + |psdf_i|) / 2, tau)` otherwise,
//!
//! and `ln p = -lambda * mean_i cost_i`. Geometrically `|psdf| >= |sdf|` (a
//! distance along a ray is never shorter than the distance to the nearest
//! surface), so the first rule is what `min(.., tau)` would give anyway; the
//! learned PSDF can be smaller than `|s|` at some points, and the rule makes
//! the cost exactly `tau` there too. That lets the query skip the expensive
//! PSDF branch for those beams ([`Enm::query_batch_truncated`]). Measured on
//! a trained `inhouse` model, almost no end point reaches |s| >= 1 m (the
//! learned SDF flattens out about 0.5 m from surfaces), so only small `tau`
//! (e.g. 0.3 m: 1.9 -> 2.8 Hz at 80,000 particles) saves time. The truncation
//! also makes the likelihood robust to obstacles that are not in the map
//! (one such beam costs at most `tau`), and it equals the paper's likelihood
//! wherever all beam costs are below `tau`.
//!
//! lambda = 20, 128 beams evenly decimated over the scan; invalid beams
//! (NaN, inf, out of range) are skipped.

use std::cell::RefCell;
use std::sync::Arc;

use enm::Enm;
use rayon::prelude::*;

use crate::observation::ObservationModel;
use crate::particles::ParticleSet;
use crate::pose::Pose2;
use crate::scan::{BeamEnds, Scan};

/// Particles per ENM batch query inside one parallel chunk (keeps the
/// query buffers in cache; does not change results).
const QUERY_PARTICLES: usize = 256;

/// Default truncation of the per-beam cost, metres. A trained ENM's SDF
/// flattens out about 0.5 m from surfaces, so a 1 m cut rarely skips the
/// PSDF branch; it bounds what one beam on an unmapped obstacle costs, and
/// equals the paper's likelihood wherever every beam costs less than 1 m.
pub const DEFAULT_MAX_COST: f64 = 1.0;

/// ENM observation model.
#[derive(Clone, Debug)]
pub struct EnmObservation {
    enm: Arc<Enm>,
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
}

/// Two-stage screening of the particles, for global search.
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
    /// Particle sets smaller than this are not screened (default 4,096): a
    /// tracking set of 1,000 particles has almost no hopeless particles, and
    /// the second pass would only add overhead.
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
            enm,
            lambda: 20.0,
            max_beams: 128,
            max_cost: Some(DEFAULT_MAX_COST),
            screening: Some(Screening::default()),
        }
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
}

/// A selection of the beams of one scan, contiguous: end points in
/// `base_link` (metres, f32) and directions (radians, f64), built once per
/// scan so the per-particle loop has no gathers.
struct Beams {
    x: Vec<f32>,
    y: Vec<f32>,
    angle: Vec<f64>,
    /// Largest `|angle|`.
    max_abs_angle: f64,
}

impl Beams {
    /// The beams `ks` of `ends`.
    fn select(ends: &BeamEnds, ks: impl Iterator<Item = usize>) -> Beams {
        let (mut x, mut y, mut angle) = (Vec::new(), Vec::new(), Vec::new());
        for k in ks {
            x.push(ends.x[k] as f32);
            y.push(ends.y[k] as f32);
            angle.push(ends.angle[k]);
        }
        let max_abs_angle = angle.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        Beams {
            x,
            y,
            angle,
            max_abs_angle,
        }
    }

    fn len(&self) -> usize {
        self.x.len()
    }
}

impl EnmObservation {
    /// Per-beam costs (metres, exact in f32) of `beams` for the particles
    /// `ids` (indices into `particles`), written particle-major into
    /// `costs[j * beams.len() + b]`.
    fn beam_costs(
        &self,
        particles: &ParticleSet,
        ids: &[u32],
        beams: &Beams,
        buf: &mut Buffers,
        costs: &mut [f32],
    ) {
        let nk = beams.len();
        let tau = self.tau();
        let tau32 = tau.map(|t| t as f32);
        buf.ensure(ids.len() * nk);
        let m = ids.len() * nk;
        let (bx, by, ba) = (&beams.x, &beams.y, &beams.angle);
        for (j, &id) in ids.iter().enumerate() {
            let i = id as usize;
            let yaw = particles.yaw[i];
            let (s, c) = (libm::sin(yaw) as f32, libm::cos(yaw) as f32);
            let (x, y) = (particles.x[i] as f32, particles.y[i] as f32);
            let q = j * nk;
            let (qx, qy, qa) = (
                &mut buf.qx[q..q + nk],
                &mut buf.qy[q..q + nk],
                &mut buf.qa[q..q + nk],
            );
            for b in 0..nk {
                qx[b] = x + (c * bx[b] - s * by[b]);
                qy[b] = y + (s * bx[b] + c * by[b]);
            }
            // Map-frame beam directions; the ENM accepts any angle, wrapping
            // keeps f32 precision.
            if yaw.abs() + beams.max_abs_angle < WRAP_BY_SHIFT {
                for b in 0..nk {
                    qa[b] = wrap_by_shift(yaw + ba[b]) as f32;
                }
            } else {
                for b in 0..nk {
                    qa[b] = crate::pose::wrap_angle(yaw + ba[b]) as f32;
                }
            }
        }
        let (qx, qy, qa) = (&buf.qx[..m], &buf.qy[..m], &buf.qa[..m]);
        let (sdf, psdf) = (&mut buf.sdf[..m], &mut buf.psdf[..m]);
        match (tau, tau32) {
            (Some(t), Some(t32)) => {
                self.enm.query_batch_truncated(qx, qy, qa, t32, sdf, psdf);
                for q in 0..m {
                    costs[q] = truncated_cost(sdf[q], psdf[q], t, t32);
                }
            }
            _ => {
                self.enm.query_batch(qx, qy, qa, sdf, psdf);
                for q in 0..m {
                    costs[q] = 0.5 * (sdf[q].abs() + psdf[q].abs());
                }
            }
        }
    }
}

impl ObservationModel for EnmObservation {
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        let ends = BeamEnds::from_scan(scan, &scan.evenly_decimated(self.max_beams), mount);
        let nb = ends.len();
        if nb == 0 {
            return 0;
        }
        let scale = self.lambda / nb as f64;
        let stride = self.screening.map_or(0, |s| s.stride);
        let margin = self.screening.map_or(f64::NAN, |s| s.margin);
        let min_particles = self.screening.map_or(0, |s| s.min_particles);
        if stride < 2
            || nb < 4 * stride
            || margin.is_nan()
            || margin < 0.0
            || out.len() < min_particles
        {
            // Every particle on every beam.
            let all = Beams::select(&ends, 0..nb);
            out.par_chunks_mut(QUERY_PARTICLES)
                .enumerate()
                .for_each(|(ci, o)| {
                    with_scratch(|b, costs| {
                        let ids: Vec<u32> = (0..o.len())
                            .map(|j| (ci * QUERY_PARTICLES + j) as u32)
                            .collect();
                        costs.resize(o.len() * nb, 0.0);
                        self.beam_costs(particles, &ids, &all, b, costs);
                        row_sums_in_order(costs, nb, o);
                        for oj in o.iter_mut() {
                            *oj *= -scale;
                        }
                    })
                });
            return nb;
        }
        // Screening. Stage 1: every particle on every `stride`-th beam.
        let first = Beams::select(&ends, (0..nb).step_by(stride));
        let rest = Beams::select(&ends, (0..nb).filter(|k| k % stride != 0));
        let (n1, n2) = (first.len(), rest.len());
        let n = out.len();
        let mut c1 = vec![0.0f32; n * n1];
        c1.par_chunks_mut(QUERY_PARTICLES * n1)
            .zip(out.par_chunks_mut(QUERY_PARTICLES))
            .enumerate()
            .for_each(|(ci, (c, o))| {
                with_scratch(|b, _| {
                    let ids: Vec<u32> = (0..o.len())
                        .map(|j| (ci * QUERY_PARTICLES + j) as u32)
                        .collect();
                    self.beam_costs(particles, &ids, &first, b, c);
                    // The stage-1 estimate of the mean cost, kept by the
                    // particles that are screened out.
                    row_sums_in_order(c, n1, o);
                    for oj in o.iter_mut() {
                        *oj = -self.lambda * *oj / n1 as f64;
                    }
                })
            });
        // Best stage-1 log-likelihood (NaN never wins).
        let best = out
            .iter()
            .copied()
            .filter(|v| !v.is_nan())
            .fold(f64::NEG_INFINITY, f64::max);
        if best == f64::NEG_INFINITY {
            return nb;
        }
        let cut = best - self.lambda * margin;
        // Stage 2: the survivors on the remaining beams, then the full mean
        // over all beams in beam order (the same bits as without screening).
        out.par_chunks_mut(QUERY_PARTICLES)
            .zip(c1.par_chunks(QUERY_PARTICLES * n1))
            .enumerate()
            .for_each(|(ci, (o, c))| {
                with_scratch(|b, c2| {
                    let ids: Vec<u32> = (0..o.len())
                        .filter(|&j| o[j] >= cut)
                        .map(|j| (ci * QUERY_PARTICLES + j) as u32)
                        .collect();
                    if ids.is_empty() {
                        return;
                    }
                    c2.resize(ids.len() * n2, 0.0);
                    self.beam_costs(particles, &ids, &rest, b, c2);
                    for (s, &id) in ids.iter().enumerate() {
                        let j = id as usize - ci * QUERY_PARTICLES;
                        let (a, r) = (&c[j * n1..(j + 1) * n1], &c2[s * n2..(s + 1) * n2]);
                        let mut cost = 0.0f64;
                        // Beam order: beam k is a stage-1 beam when k is
                        // a multiple of `stride` (a counter instead of `%`).
                        let (mut ia, mut ir, mut phase) = (0, 0, 0);
                        for _ in 0..nb {
                            if phase == 0 {
                                cost += a[ia] as f64;
                                ia += 1;
                            } else {
                                cost += r[ir] as f64;
                                ir += 1;
                            }
                            phase += 1;
                            if phase == stride {
                                phase = 0;
                            }
                        }
                        o[j] = -scale * cost;
                    }
                })
            });
        nb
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

/// Sum of per-beam costs in beam order, in f64.
#[inline(always)]
fn sum_in_order(c: &[f32]) -> f64 {
    c.iter().fold(0.0f64, |a, &v| a + v as f64)
}

/// `out[j] = sum_in_order(&c[j * nk..(j + 1) * nk])` for every row `j`:
/// eight rows at a time, so eight independent addition chains overlap. Each
/// row is still summed in f64 in ascending order: the same bits as
/// [`sum_in_order`].
fn row_sums_in_order(c: &[f32], nk: usize, out: &mut [f64]) {
    const R: usize = 8;
    let rows = out.len();
    let mut j = 0;
    while j + R <= rows {
        let block = &c[j * nk..(j + R) * nk];
        let mut acc = [0.0f64; R];
        for k in 0..nk {
            for (r, a) in acc.iter_mut().enumerate() {
                *a += block[r * nk + k] as f64;
            }
        }
        out[j..j + R].copy_from_slice(&acc);
        j += R;
    }
    for (r, o) in out[j..].iter_mut().enumerate() {
        *o = sum_in_order(&c[(j + r) * nk..(j + r + 1) * nk]);
    }
}

/// Per-beam truncated cost (metres): `tau` when `|s| >= tau` (the test is the
/// one the truncated query uses, in f32), else `min((|s| + |p|) / 2, tau)`.
/// A NaN SDF or PSDF gives NaN (the filter then rules the particle out).
#[inline(always)]
fn truncated_cost(s: f32, p: f32, tau: f64, tau32: f32) -> f32 {
    // Written as selects, without early returns, so the loop vectorizes. A
    // NaN SDF fails `>= tau32` and makes `c` NaN, which is kept.
    let sa = s.abs();
    let c = 0.5 * (sa + p.abs());
    let keep = c.is_nan() | ((c as f64) < tau);
    let c = if keep { c } else { tau32 };
    if sa >= tau32 { tau32 } else { c }
}

/// Angles (radians) below this magnitude are wrapped by [`wrap_by_shift`].
const WRAP_BY_SHIFT: f64 = 2.5 * std::f64::consts::PI;

/// [`crate::pose::wrap_angle`] (the same bits) for `|a| < 2.5 pi`, where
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
            let (got, want) = (wrap_by_shift(a), crate::pose::wrap_angle(a));
            assert_eq!(
                got.to_bits(),
                want.to_bits(),
                "angle {a:e}: {got:e} vs {want:e}"
            );
        }
    }

    #[test]
    fn row_sums_match_the_sequential_sum() {
        let nk = 37;
        let rows = 21; // two blocks of 8 and a tail of 5
        let c: Vec<f32> = (0..rows * nk)
            .map(|i| ((i * 7919 % 1000) as f32 * 1.37e-3).sqrt())
            .collect();
        let mut out = vec![0.0; rows];
        row_sums_in_order(&c, nk, &mut out);
        for (j, o) in out.iter().enumerate() {
            let want = sum_in_order(&c[j * nk..(j + 1) * nk]);
            assert_eq!(o.to_bits(), want.to_bits(), "row {j}");
        }
    }
}
