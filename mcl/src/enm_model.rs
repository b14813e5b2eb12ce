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

use std::sync::Arc;

use enm::Enm;
use rayon::prelude::*;

use crate::observation::ObservationModel;
use crate::particles::ParticleSet;
use crate::pose::Pose2;
use crate::rng::CHUNK;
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
        }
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

impl ObservationModel for EnmObservation {
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        let beams = BeamEnds::from_scan(scan, &scan.evenly_decimated(self.max_beams), mount);
        let nb = beams.len();
        if nb == 0 {
            return 0;
        }
        // Beam end points (base_link) and directions in f32, once per scan.
        let bx: Vec<f32> = beams.x.iter().map(|&v| v as f32).collect();
        let by: Vec<f32> = beams.y.iter().map(|&v| v as f32).collect();
        let tau = self.tau();
        let tau32 = tau.map(|t| t as f32);
        let enm = &self.enm;
        let lambda = self.lambda;
        out.par_chunks_mut(CHUNK)
            .enumerate()
            .for_each_init(Buffers::default, |b, (ci, o)| {
                let s0 = ci * CHUNK;
                let (xs, ys, yaws) = (
                    &particles.x[s0..s0 + o.len()],
                    &particles.y[s0..s0 + o.len()],
                    &particles.yaw[s0..s0 + o.len()],
                );
                b.ensure(QUERY_PARTICLES.min(o.len()) * nb);
                let mut start = 0;
                while start < o.len() {
                    let end = (start + QUERY_PARTICLES).min(o.len());
                    let m = (end - start) * nb;
                    for (pi, i) in (start..end).enumerate() {
                        let (s, c) = (libm::sin(yaws[i]) as f32, libm::cos(yaws[i]) as f32);
                        let (x, y) = (xs[i] as f32, ys[i] as f32);
                        let q = pi * nb;
                        let (qx, qy) = (&mut b.qx[q..q + nb], &mut b.qy[q..q + nb]);
                        for k in 0..nb {
                            qx[k] = x + (c * bx[k] - s * by[k]);
                            qy[k] = y + (s * bx[k] + c * by[k]);
                        }
                        // Map-frame beam directions; the ENM accepts any
                        // angle, wrapping keeps f32 precision.
                        for (qa, &ba) in b.qa[q..q + nb].iter_mut().zip(&beams.angle) {
                            *qa = crate::pose::wrap_angle(yaws[i] + ba) as f32;
                        }
                    }
                    let (qx, qy, qa) = (&b.qx[..m], &b.qy[..m], &b.qa[..m]);
                    let (sdf, psdf) = (&mut b.sdf[..m], &mut b.psdf[..m]);
                    match (tau, tau32) {
                        (Some(t), Some(t32)) => {
                            enm.query_batch_truncated(qx, qy, qa, t32, sdf, psdf);
                            let scale = lambda / nb as f64;
                            for (pi, i) in (start..end).enumerate() {
                                let q = pi * nb;
                                let (s, p) = (&sdf[q..q + nb], &psdf[q..q + nb]);
                                let mut cost = 0.0f64;
                                for k in 0..nb {
                                    cost += truncated_cost(s[k], p[k], t, t32);
                                }
                                o[i] = -scale * cost;
                            }
                        }
                        _ => {
                            enm.query_batch(qx, qy, qa, sdf, psdf);
                            let scale = lambda / (2.0 * nb as f64);
                            for (pi, i) in (start..end).enumerate() {
                                let q = pi * nb;
                                let (s, p) = (&sdf[q..q + nb], &psdf[q..q + nb]);
                                let mut cost = 0.0f64;
                                for k in 0..nb {
                                    cost += (s[k].abs() + p[k].abs()) as f64;
                                }
                                o[i] = -scale * cost;
                            }
                        }
                    }
                    start = end;
                }
            });
        nb
    }

    fn name(&self) -> &str {
        "enm"
    }
}

/// Per-beam truncated cost (metres): `tau` when `|s| >= tau` (the test is the
/// one the truncated query uses, in f32), else `min((|s| + |p|) / 2, tau)`.
/// A NaN SDF or PSDF gives NaN (the filter then rules the particle out).
#[inline(always)]
fn truncated_cost(s: f32, p: f32, tau: f64, tau32: f32) -> f64 {
    if s.is_nan() {
        return f64::NAN;
    }
    if s.abs() >= tau32 {
        return tau;
    }
    let c = 0.5 * (s.abs() + p.abs()) as f64;
    if c.is_nan() { c } else { c.min(tau) }
}
