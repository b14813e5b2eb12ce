//! Beam end-point model on a caller-provided distance function (for example
//! the simulator's exact SDF). It is an upper bound for map-based models:
//! the map is perfect.
//!
//! Same form as the ENM likelihood with the SDF term only:
//! `ln p = -lambda * mean_beams |d(e_i)|`, `e_i` the map-frame end point of
//! beam i.

use std::sync::Arc;

use crate::Pose2;
use crate::observation::{BeamTerm, ObservationModel, per_pose_log_likelihoods, see_through_beams};
use crate::particles::ParticleSet;
use crate::scan::{BeamEnds, Scan};

/// Distance (metres) from a map-frame point (x, y) to the nearest surface.
/// The sign is ignored by [`ExactObservation`].
pub type DistanceFn = Arc<dyn Fn(f64, f64) -> f64 + Send + Sync>;

/// Exact-map observation model.
#[derive(Clone)]
pub struct ExactObservation {
    dist: DistanceFn,
    /// Scale of the cost, 1/metres (paper: 20).
    pub lambda: f64,
    /// Number of beams, evenly decimated over the scan (paper: 128).
    pub max_beams: usize,
}

impl ExactObservation {
    /// A model with the paper's lambda = 20 and 128 beams.
    pub fn new(dist: DistanceFn) -> Self {
        Self {
            dist,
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

impl std::fmt::Debug for ExactObservation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExactObservation")
            .field("lambda", &self.lambda)
            .field("max_beams", &self.max_beams)
            .finish_non_exhaustive()
    }
}

impl ExactObservation {
    /// The end points of the used beams of `scan` in `base_link`.
    fn beams(&self, scan: &Scan, mount: &Pose2) -> BeamEnds {
        BeamEnds::evenly_decimated(scan, self.max_beams, mount)
    }
}

impl ObservationModel for ExactObservation {
    fn log_likelihoods(
        &self,
        particles: &ParticleSet,
        scan: &Scan,
        mount: &Pose2,
        out: &mut [f64],
    ) -> usize {
        let beams = self.beams(scan, mount);
        let inv_n = 1.0 / beams.len() as f64;
        per_pose_log_likelihoods(particles, &beams, out, |pose| {
            let cost = beams
                .in_map(pose)
                .fold(0.0, |cost, (ex, ey)| cost + (self.dist)(ex, ey).abs());
            -self.lambda * cost * inv_n
        })
    }

    fn beam_terms(
        &self,
        pose: &Pose2,
        scan: &Scan,
        mount: &Pose2,
        margin: f64,
        out: &mut Vec<BeamTerm>,
    ) -> bool {
        let beams = self.beams(scan, mount);
        let through = see_through_beams(pose, mount, &beams, margin, |xs, ys, d| {
            for ((x, y), o) in xs.iter().zip(ys).zip(d.iter_mut()) {
                *o = (self.dist)(*x, *y);
            }
        });
        out.clear();
        out.extend(
            beams
                .in_map(pose)
                .zip(through)
                .map(|((ex, ey), see_through)| BeamTerm {
                    term: -self.lambda * (self.dist)(ex, ey).abs(),
                    see_through,
                }),
        );
        true
    }

    fn name(&self) -> &str {
        "exact"
    }
}
