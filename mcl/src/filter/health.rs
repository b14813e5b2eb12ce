//! The filter's health: the occlusion-tolerant fit of the heaviest particle.

use super::Filter;
use crate::pose::Pose2;
use crate::scan::Scan;

impl Filter {
    /// The occlusion-tolerant and the full fit of the heaviest particle (the
    /// first of equal weights), see [`Health::OcclusionTolerant`](super::Health::OcclusionTolerant); NaN when
    /// the model has no beam terms or no beam was used.
    pub(super) fn tolerant_best_fit(
        &self,
        scan: &Scan,
        mount: &Pose2,
        margin: f64,
        short_term: f64,
    ) -> (f64, f64) {
        let Some(best) = self.particles.heaviest() else {
            return (f64::NAN, f64::NAN);
        };
        let mut terms = Vec::new();
        if !self
            .observation
            .beam_terms(&self.particles.pose(best), scan, mount, margin, &mut terms)
            || terms.is_empty()
        {
            return (f64::NAN, f64::NAN);
        }
        let (mut tolerant, mut full) = (0.0, 0.0);
        for b in &terms {
            full += b.term;
            tolerant += if b.see_through {
                b.term
            } else {
                b.term.max(short_term)
            };
        }
        let n = terms.len() as f64;
        (tolerant / n, full / n)
    }
}
