//! Local refinement of the look-alike modes that the mode floor's fit test
//! is about to drop.
//!
//! Early in a global search a bin's particles are sparse: 80,000 uniform
//! particles over a few hundred square metres leave some 0.3 m and 17 deg
//! between neighbours. The fit test compares each bin's best particle with
//! the best of all, so a true pose that no particle happened to land near
//! fits worse than a look-alike that one did, and its bin dies within a few
//! updates (measured on `inhouse_seq2`: in 2 of 20 seeds the truth's
//! nearest particles stayed 0.2 m off, fitted 0.7 nats per beam below the
//! look-alike's best, and the search converged on the twin office). So
//! before the resampling, the best particle of each bin that the fit test
//! would drop is moved to the best pose a local pattern search finds on the
//! latest scan, and re-weighed: its log-weight keeps the evidence of the
//! earlier scans and takes the latest scan's likelihood at the new pose.
//! The fit test then judges the bin by its best pose rather than by the
//! luck of its particles' placement.

use super::Filter;
use crate::Pose2;
use crate::particles::{MIN_LOG_WEIGHT, ParticleSet};
use crate::resample::{BinnedSet, ModeFloor, fit_test_failures_binned};
use crate::scan::Scan;
use crate::wrap_angle;

/// Rounds of the pattern search.
const ROUNDS: usize = 12;
/// Neighbours per pose and round (plus and minus x, y and yaw).
const NEIGHBOURS: usize = 6;
/// The refinement's poses per update at most, as a share of the set (it
/// costs at most about this share of the update).
const BUDGET_SHARE: usize = 10;

impl Filter {
    /// Refines the best particle of each bin that the fit test of the
    /// global search's [`ModeFloor`] would drop (best fits first, as many
    /// as the budget holds), with `beta` the tempering of this update's
    /// weights and `valid_beams` the beams the scan used. Nothing happens
    /// without a mode floor with a fit margin. When no particle needs it,
    /// returns the set as the fit test binned it, which stays valid until
    /// the particles or their weights change (the resampling's first step).
    pub(super) fn refine_failing_modes(
        &mut self,
        scan: &Scan,
        mount: &Pose2,
        beta: f64,
        valid_beams: usize,
    ) -> Option<BinnedSet> {
        let floor = self.search().and_then(|s| s.mode_floor)?;
        if floor.fit_margin.is_none() || self.fit.len() != self.particles.len() {
            return None;
        }
        let binned = BinnedSet::new(&self.particles, &self.particles.logw, &floor)?;
        let (mut picks, _) = fit_test_failures_binned(&binned, &self.fit, &floor);
        picks.retain(|&i| self.loglik[i].is_finite());
        if picks.is_empty() {
            return Some(binned);
        }
        // Best fits first; the index breaks ties, so the choice is one order.
        picks.sort_by(|&a, &b| self.fit[b].total_cmp(&self.fit[a]).then(a.cmp(&b)));
        let budget = (self.particles.len() / BUDGET_SHARE / (NEIGHBOURS * ROUNDS)).max(1);
        picks.truncate(budget);
        let start: Vec<(Pose2, f64)> = picks
            .iter()
            .map(|&i| (self.particles.pose(i), self.loglik[i]))
            .collect();
        let refined = self.pattern_search(&start, &floor, scan, mount);
        for (&i, (pose, l)) in picks.iter().zip(refined) {
            if l > self.loglik[i] {
                self.particles.x[i] = pose.x;
                self.particles.y[i] = pose.y;
                self.particles.yaw[i] = pose.yaw;
                self.particles.logw[i] += beta * (l - self.loglik[i]);
                self.loglik[i] = l;
                self.fit[i] = self.fit_of(l, valid_beams);
            }
        }
        self.particles.normalize();
        None
    }

    /// The normalized log-likelihood of `loglik` as the fit test reads it
    /// (NaN as the lowest weight, clamped like the weights).
    pub(super) fn fit_of(&self, loglik: f64, valid_beams: usize) -> f64 {
        let q = self
            .observation
            .normalized_log_likelihood(loglik, valid_beams);
        if q.is_nan() {
            MIN_LOG_WEIGHT
        } else {
            q.clamp(MIN_LOG_WEIGHT, 700.0)
        }
    }

    /// A compass search from each pose of `start` (with its log-likelihood):
    /// at each round every pose still searching weighs its six neighbours
    /// (plus and minus the step in x, y and yaw), moves to the best one if it
    /// is better, and halves its steps otherwise. The steps start at an
    /// eighth of the floor's bin (12.5 cm and 3.75 deg for 1 m and 30 deg)
    /// and the search of a pose ends below a 64th. All poses of a round go
    /// to the observation model in one set. Returns the final poses with
    /// their log-likelihoods.
    fn pattern_search(
        &self,
        start: &[(Pose2, f64)],
        floor: &ModeFloor,
        scan: &Scan,
        mount: &Pose2,
    ) -> Vec<(Pose2, f64)> {
        let mut best: Vec<(Pose2, f64)> = start.to_vec();
        let mut step: Vec<[f64; 2]> = vec![[floor.cell / 8.0, floor.yaw_bin / 8.0]; start.len()];
        let min_step = floor.cell / 64.0;
        let mut set = ParticleSet::with_capacity(start.len() * NEIGHBOURS);
        let mut out = Vec::new();
        for _ in 0..ROUNDS {
            let active: Vec<usize> = (0..best.len())
                .filter(|&k| step[k][0] >= min_step)
                .collect();
            if active.is_empty() {
                break;
            }
            set.clear();
            for &k in &active {
                let (p, [s, t]) = (best[k].0, step[k]);
                let moves = [
                    [s, 0.0, 0.0],
                    [-s, 0.0, 0.0],
                    [0.0, s, 0.0],
                    [0.0, -s, 0.0],
                    [0.0, 0.0, t],
                    [0.0, 0.0, -t],
                ];
                for d in moves {
                    set.push(
                        Pose2::new(p.x + d[0], p.y + d[1], wrap_angle(p.yaw + d[2])),
                        0.0,
                    );
                }
            }
            out.resize(set.len(), 0.0);
            self.observation
                .log_likelihoods_global(&set, scan, mount, &mut out);
            for (j, &k) in active.iter().enumerate() {
                let around = &out[j * NEIGHBOURS..(j + 1) * NEIGHBOURS];
                // The first of equal neighbours; NaN never wins.
                let (n, l) = around.iter().copied().enumerate().fold(
                    (usize::MAX, best[k].1),
                    |acc, (n, l)| {
                        if l > acc.1 { (n, l) } else { acc }
                    },
                );
                if n == usize::MAX {
                    step[k] = [step[k][0] / 2.0, step[k][1] / 2.0];
                } else {
                    best[k] = (set.pose(j * NEIGHBOURS + n), l);
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::resample::fit_test_failures;
    use crate::{ExactObservation, FilterConfig, FnFreeSpace, GlobalSearch};

    /// Two empty 4 m x 3 m rooms, x in [0, 4] and [5, 9]: every pose has an
    /// exact twin 5 m to the right.
    fn room_x(x: f64) -> f64 {
        if x < 4.5 { x } else { x - 5.0 }
    }

    fn distance(x: f64, y: f64) -> f64 {
        let x = room_x(x);
        x.abs()
            .min((4.0 - x).abs())
            .min(y.abs())
            .min((3.0 - y).abs())
    }

    /// The range from (x, y) (inside a room) along `a` to the room's walls.
    fn ray(x: f64, y: f64, a: f64) -> f64 {
        let (x, dx, dy) = (room_x(x), libm::cos(a), libm::sin(a));
        let along = |p: f64, d: f64, hi: f64| {
            if d > 1e-12 {
                (hi - p) / d
            } else if d < -1e-12 {
                -p / d
            } else {
                f64::INFINITY
            }
        };
        along(x, dx, 4.0).min(along(y, dy, 3.0))
    }

    /// A filter in global search with the default mode floor on the exact
    /// model of the twin rooms, 64 beams.
    fn filter() -> Filter {
        let obs = ExactObservation::new(Arc::new(distance)).with_max_beams(64);
        let free = FnFreeSpace::new(
            [0.0, 0.0, 9.0, 3.0],
            Arc::new(|x, y| distance(x, y) > 0.3 && !(4.0..=5.0).contains(&x)),
        );
        let cfg = FilterConfig {
            global_search: GlobalSearch {
                mode_floor: Some(ModeFloor::default()),
                ..GlobalSearch::default()
            },
            ..FilterConfig::default()
        };
        let mut f = Filter::new(cfg, Box::new(obs), Box::new(free), 3).unwrap();
        f.init_global().unwrap();
        f
    }

    /// A 270-degree scan of 181 beams from `robot` (laser at the base).
    fn scan(robot: &Pose2) -> Scan {
        let (a0, inc) = (-135f64.to_radians(), 1.5f64.to_radians());
        let angles: Vec<f64> = (0..181).map(|i| a0 + i as f64 * inc).collect();
        let ranges = angles
            .iter()
            .map(|&a| ray(robot.x, robot.y, robot.yaw + a))
            .collect();
        Scan::new(ranges, angles, 0.05, 30.0).unwrap()
    }

    /// The truth's room holds particles 16 cm and 3 deg off the truth (the
    /// nearest a sparse uniform set may leave) that earlier scans left 12
    /// nats behind, its twin one particle on the twin pose: the fit test
    /// drops the truth's bin, until the refinement moves its best particle
    /// onto the truth.
    #[test]
    fn the_refinement_finds_the_peak_of_a_mode_the_fit_test_would_drop() {
        let mut f = filter();
        let truth = Pose2::new(1.5, 1.4, 0.1);
        let twin = Pose2::new(6.5, 1.4, 0.1);
        f.particles.clear();
        for k in 0..40 {
            let e = 0.002 * k as f64;
            f.particles
                .push(Pose2::new(1.63 + e, 1.5 - e, 0.1 + 0.05 - e), -12.0);
        }
        f.particles.push(twin, 0.0);
        for k in 1..40 {
            let e = 0.004 * k as f64;
            f.particles.push(Pose2::new(6.5 + e, 1.4, 0.1 + e), 0.0);
        }
        f.particles.normalize();
        let s = scan(&truth);
        let mount = Pose2::identity();
        let beams = f.observe(&s, &mount);
        let w = f.weigh(beams);
        let floor = ModeFloor::default();
        let (failing, cut) = fit_test_failures(&f.particles, &f.particles.logw, &f.fit, &floor);
        assert_eq!(failing.len(), 1, "{failing:?}");
        let i = failing[0];
        assert!(i < 40 && f.fit[i] < cut, "{i} fit {} cut {cut}", f.fit[i]);
        let (lead, loglik) = (f.particles.logw[i] - f.particles.logw[40], f.loglik[i]);

        assert!(
            f.refine_failing_modes(&s, &mount, w.beta, beams).is_none(),
            "particles moved: their bins are stale"
        );
        let p = f.particles.pose(i);
        let (dx, dyaw) = (
            (p.x - truth.x).hypot(p.y - truth.y),
            (p.yaw - truth.yaw).abs(),
        );
        assert!(dx < 0.02 && dyaw < 0.5f64.to_radians(), "{p:?}");
        assert!(f.fit[i] >= cut, "fit {} cut {cut}", f.fit[i]);
        assert_eq!(f.fit[i], f.fit_of(f.loglik[i], beams));
        // The weight takes the new likelihood in place of the old one; the
        // other particles keep theirs.
        let gain = f.loglik[i] - loglik;
        assert!(gain > 0.0);
        let now = f.particles.logw[i] - f.particles.logw[40];
        assert!(
            (now - (lead + w.beta * gain)).abs() < 1e-9,
            "{now} {lead} {gain}"
        );
        let (failing, _) = fit_test_failures(&f.particles, &f.particles.logw, &f.fit, &floor);
        assert!(failing.is_empty(), "{failing:?}");
        assert!(
            f.refine_failing_modes(&s, &mount, w.beta, beams).is_some(),
            "nothing left to refine: the fit test's bins come back"
        );
    }

    /// With nothing to refine (the truth's room and its twin equally
    /// weighted, both fitting the scan), the refinement leaves the set as it
    /// is and hands back the fit test's bins, from which the resampling
    /// draws what it draws binning afresh.
    #[test]
    fn an_unrefined_set_hands_its_bins_to_the_resampling() {
        let mut f = filter();
        let truth = Pose2::new(1.5, 1.4, 0.1);
        f.particles.clear();
        for k in 0..40 {
            let e = 0.002 * k as f64;
            f.particles.push(Pose2::new(1.5 + e, 1.4 - e, 0.1 + e), 0.0);
            f.particles.push(Pose2::new(6.5 + e, 1.4 - e, 0.1 + e), 0.0);
        }
        f.particles.normalize();
        let s = scan(&truth);
        let mount = Pose2::identity();
        let beams = f.observe(&s, &mount);
        let w = f.weigh(beams);
        let floor = ModeFloor::default();
        let before = (f.particles.clone(), f.fit.clone());
        let binned = f
            .refine_failing_modes(&s, &mount, w.beta, beams)
            .expect("the bins of an unchanged set");
        assert_eq!((f.particles.clone(), f.fit.clone()), before);
        let fit = Some(f.fit.as_slice());
        let draw = |binned: Option<&BinnedSet>| {
            let mut rng = crate::rng::rng_from_seed(7);
            let r = &crate::SystematicResampler;
            match binned {
                Some(b) => {
                    crate::resample::floored_resample_binned(b, fit, |_| 60, &floor, r, &mut rng)
                }
                None => crate::resample::floored_resample_sized(
                    &f.particles,
                    &f.particles.logw,
                    fit,
                    |_| 60,
                    &floor,
                    r,
                    &mut rng,
                ),
            }
        };
        assert_eq!(draw(Some(&binned)), draw(None));
    }
}
