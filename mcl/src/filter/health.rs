//! The filter's health: the `w_slow` / `w_fast` averages of the likelihood
//! (with the occlusion-tolerant correction) and the lost test.

use super::update::Weighing;
use super::{Filter, Health};
use crate::Pose2;
use crate::scan::Scan;

impl Filter {
    /// Corrects `w.w_avg` by the cost of occluded beams forgiven on the
    /// heaviest particle (see [`Health`]), sets `w.best_fit`, and moves
    /// `w_slow` and `w_fast` towards `w.w_avg` (they restart from it after a
    /// regime change).
    pub(super) fn update_averages(&mut self, scan: &Scan, mount: &Pose2, w: &mut Weighing) {
        let (best_fit, best_full) = match self.config.recovery.health {
            Health::OcclusionTolerant { margin, short_term } => {
                self.tolerant_best_fit(scan, mount, margin, short_term)
            }
            Health::MeanLikelihood => (f64::NAN, f64::NAN),
        };
        w.best_fit = best_fit;
        let forgiven = best_fit - best_full;
        if forgiven > 0.0 {
            w.w_avg = (w.w_avg * libm::exp(forgiven.min(700.0))).clamp(0.0, 1.0e300);
        }
        if self.w_slow <= 0.0 {
            self.w_slow = w.w_avg;
            self.w_fast = w.w_avg;
        } else {
            self.w_slow += self.config.recovery.alpha_slow * (w.w_avg - self.w_slow);
            self.w_fast += self.config.recovery.alpha_fast * (w.w_avg - self.w_fast);
        }
    }

    /// The lost test: `w_fast < lost_ratio * w_slow` for `lost_updates`
    /// consecutive updates, counted only while below the full global set.
    pub(super) fn lost_test(&mut self) {
        if self.below_global_set() && self.w_slow > 0.0 {
            if self.w_fast < self.config.recovery.lost_ratio * self.w_slow {
                self.lost_count += 1;
            } else {
                self.lost_count = 0;
            }
            self.lost = self.lost_count >= self.config.recovery.lost_updates;
        }
    }

    /// The occlusion-tolerant and the full fit of the heaviest particle (the
    /// first of equal weights), see [`Health::OcclusionTolerant`]; NaN when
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
