//! The ENM-MCL paper's observation model on an [`enm::Enm`].
//!
//! `ln p = -lambda * mean_i (|s_i| + |psdf_i|) / 2`, with `s_i` the SDF and
//! `psdf_i` the projective SDF queried at the map-frame end point of beam i
//! along the map-frame beam direction. lambda = 20, 128 beams evenly
//! decimated over the scan; invalid beams (NaN, inf, out of range) are
//! skipped.

use std::sync::Arc;

use enm::Enm;

use crate::observation::{ObservationModel, for_each_chunk};
use crate::particles::ParticleSet;
use crate::pose::Pose2;
use crate::scan::{BeamEnds, Scan};

/// Particles per ENM batch query inside one parallel chunk (keeps the
/// query buffers in cache; does not change results).
const QUERY_PARTICLES: usize = 256;

/// ENM observation model.
#[derive(Clone, Debug)]
pub struct EnmObservation {
    enm: Arc<Enm>,
    /// Scale of the cost, 1/metres (paper: 20).
    pub lambda: f64,
    /// Number of beams, evenly decimated over the scan (paper: 128).
    pub max_beams: usize,
}

impl EnmObservation {
    /// A model with the paper's lambda = 20 and 128 beams.
    pub fn new(enm: Arc<Enm>) -> Self {
        Self {
            enm,
            lambda: 20.0,
            max_beams: 128,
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
        let scale = self.lambda / (2.0 * nb as f64);
        for_each_chunk(particles, out, |_, xs, ys, yaws, o| {
            let cap = QUERY_PARTICLES.min(o.len()) * nb;
            let mut qx = vec![0f32; cap];
            let mut qy = vec![0f32; cap];
            let mut qa = vec![0f32; cap];
            let mut sdf = vec![0f32; cap];
            let mut psdf = vec![0f32; cap];
            let mut start = 0;
            while start < o.len() {
                let end = (start + QUERY_PARTICLES).min(o.len());
                let m = (end - start) * nb;
                for (pi, i) in (start..end).enumerate() {
                    let (s, c) = (libm::sin(yaws[i]), libm::cos(yaws[i]));
                    for k in 0..nb {
                        let q = pi * nb + k;
                        qx[q] = (xs[i] + c * beams.x[k] - s * beams.y[k]) as f32;
                        qy[q] = (ys[i] + s * beams.x[k] + c * beams.y[k]) as f32;
                        qa[q] = crate::pose::wrap_angle(yaws[i] + beams.angle[k]) as f32;
                    }
                }
                self.enm
                    .query_batch(&qx[..m], &qy[..m], &qa[..m], &mut sdf[..m], &mut psdf[..m]);
                for (pi, i) in (start..end).enumerate() {
                    let mut cost = 0.0f64;
                    for k in 0..nb {
                        let q = pi * nb + k;
                        cost += (sdf[q].abs() + psdf[q].abs()) as f64;
                    }
                    o[i] = -scale * cost;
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
