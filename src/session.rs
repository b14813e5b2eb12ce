//! One localization session: the filter fed scan by scan, and what every
//! caller keeps of it.
//!
//! `enmbench localize` (scans from a log) and the scenario runner (scans from
//! the simulator) drive the same [`Session`]. Each scan goes through
//! [`Session::step`]: the filter update, its rate, the estimate's trajectory
//! and the first declared convergence. [`Session::score`] adds a frame scored
//! against the ground truth, and [`Session::messages`] gives the ROS messages
//! the localizer publishes for the scan. The caller only decides where the
//! scans come from and where the messages go.

use crate::localizer::{Localizer, Step};
use crate::metrics::Frame;
use crate::ros;
use anyhow::Result;
use logio::TumPose;
use logio::msg::{BoolMsg, PoseArray, PoseWithCovarianceStamped, TFMessage};
use mcl::{Estimate, Phase, Pose2};
use planar::LaserScan;
use sim::OdomSample;

/// Filter rates: updates per second of filter time, per phase.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct Rates {
    pub global_hz: Option<f64>,
    pub tracking_hz: Option<f64>,
    pub average_hz: Option<f64>,
    pub global_updates: usize,
    pub tracking_updates: usize,
}

impl Rates {
    /// Accumulates one filter call of `seconds` (wall time) in `phase`; `acc`
    /// holds the filter seconds of the global search and of tracking so far.
    pub fn add(&mut self, acc: &mut [f64; 2], phase: Phase, seconds: f64) {
        match phase {
            Phase::Tracking => {
                self.tracking_updates += 1;
                acc[1] += seconds;
            }
            _ => {
                self.global_updates += 1;
                acc[0] += seconds;
            }
        }
        let hz = |n: usize, s: f64| (n > 0 && s > 0.0).then(|| n as f64 / s);
        self.global_hz = hz(self.global_updates, acc[0]);
        self.tracking_hz = hz(self.tracking_updates, acc[1]);
        self.average_hz = hz(self.global_updates + self.tracking_updates, acc[0] + acc[1]);
    }
}

/// What the localizer publishes, as AMCL does.
#[derive(Clone, Debug)]
pub struct Publish {
    /// Publish `/tf` `map -> <this frame>` from the estimate (the odometry's
    /// frame); `None`: no transform.
    pub tf_odom_frame: Option<String>,
    /// Publish `/mcl/converged`, the filter's convergence flag.
    pub converged: bool,
    /// Particles per `/mcl/particles` message, at most (evenly decimated).
    pub max_particles: usize,
    /// `/mcl/particles` at most this often, nanoseconds (0: after every
    /// observation update).
    pub particles_period_ns: u64,
}

/// The messages of one scan, all stamped with the scan's stamp.
pub struct Messages {
    /// `/tf`: `map -> odom` (with [`Publish::tf_odom_frame`]).
    pub tf: Option<TFMessage>,
    /// `/mcl/pose`: the estimate with its covariance.
    pub pose: PoseWithCovarianceStamped,
    /// `/mcl/converged` (with [`Publish::converged`]).
    pub converged: Option<BoolMsg>,
    /// `/mcl/particles`, after an observation update when the period has
    /// passed.
    pub particles: Option<PoseArray>,
}

/// The filter over a run of scans, with its trajectory, frames and rates.
pub struct Session {
    loc: Localizer,
    /// Stamp that run times count from, nanoseconds.
    t0_ns: u64,
    rate_seconds: [f64; 2],
    last_particles_ns: Option<u64>,
    /// Observation-update rates per phase.
    pub rates: Rates,
    /// The estimate at every scan (map frame).
    pub traj: Vec<TumPose>,
    /// The ground truth at every scored scan (map frame).
    pub gt_traj: Vec<TumPose>,
    /// Estimate against ground truth at every scored scan.
    pub frames: Vec<Frame>,
    /// First declared convergence, seconds after `t0_ns`.
    pub declared_s: Option<f64>,
    /// Re-expansions to the global set.
    pub reexpansions: usize,
    /// Random particles injected by augmented MCL.
    pub injected: usize,
}

impl Session {
    /// A session of `loc`, with run times counted from `t0_ns`.
    pub fn new(loc: Localizer, t0_ns: u64) -> Self {
        Self {
            loc,
            t0_ns,
            rate_seconds: [0.0; 2],
            last_particles_ns: None,
            rates: Rates::default(),
            traj: Vec::new(),
            gt_traj: Vec::new(),
            frames: Vec::new(),
            declared_s: None,
            reexpansions: 0,
            injected: 0,
        }
    }

    /// Seconds of `stamp_ns` after the start.
    fn run_time(&self, stamp_ns: u64) -> f64 {
        (stamp_ns - self.t0_ns) as f64 * 1e-9
    }

    /// Runs the filter on the scan stamped `stamp_ns` with the odometry pose
    /// `odom` (base in the odom frame) at that stamp and the base motion
    /// `sweep` over the sweep (for de-skewing), and keeps its estimate.
    pub fn step(
        &mut self,
        scan: &LaserScan,
        stamp_ns: u64,
        odom: Pose2,
        sweep: Option<Pose2>,
    ) -> Result<Step> {
        let step = self.loc.step(scan, odom, sweep)?;
        if step.updated {
            self.rates
                .add(&mut self.rate_seconds, step.phase, step.seconds);
            self.reexpansions += usize::from(step.stats.reexpanded);
            self.injected += step.stats.injected;
        }
        let e = &step.estimate;
        if e.converged && self.declared_s.is_none() {
            self.declared_s = Some(self.run_time(stamp_ns));
        }
        self.traj
            .push(TumPose::planar(stamp_ns, e.pose.x, e.pose.y, e.pose.yaw));
        Ok(step)
    }

    /// Scores the estimate `e` of the scan stamped `stamp_ns` against the
    /// ground truth `gt` (map frame), and returns the frame.
    pub fn score(&mut self, stamp_ns: u64, e: &Estimate, gt: Pose2) -> &Frame {
        self.gt_traj
            .push(TumPose::planar(stamp_ns, gt.x, gt.y, gt.yaw));
        self.frames.push(Frame {
            t: self.run_time(stamp_ns),
            est: e.pose,
            gt,
            declared: e.converged,
        });
        self.frames.last().expect("a frame was just pushed")
    }

    /// The messages that `publish` asks for after `step` of the scan stamped
    /// `stamp_ns`, whose odometry pose was `odom`.
    pub fn messages(
        &mut self,
        publish: &Publish,
        stamp_ns: u64,
        step: &Step,
        odom: &Pose2,
    ) -> Messages {
        let e = &step.estimate;
        let particles_due = step.updated
            && self
                .last_particles_ns
                .is_none_or(|l| stamp_ns >= l + publish.particles_period_ns);
        let particles = particles_due.then(|| {
            self.last_particles_ns = Some(stamp_ns);
            ros::particles_msg(
                stamp_ns,
                self.loc.filter().particles(),
                publish.max_particles,
            )
        });
        Messages {
            tf: publish
                .tf_odom_frame
                .as_deref()
                .map(|f| ros::map_to_odom_msg(stamp_ns, &e.pose, odom, f)),
            pose: ros::pose_msg(stamp_ns, e),
            converged: publish.converged.then_some(BoolMsg { data: e.converged }),
            particles,
        }
    }
}

/// Planar motion of a constant twist (v m/s, w rad/s) over `dt` seconds, in
/// the frame at its start (exact arc).
pub fn arc(v: f64, w: f64, dt: f64) -> Pose2 {
    let th = w * dt;
    let d = v * dt;
    let chord = if th.abs() < 1e-9 {
        d
    } else {
        d * libm::sin(0.5 * th) / (0.5 * th)
    };
    Pose2::new(chord * libm::cos(0.5 * th), chord * libm::sin(0.5 * th), th)
}

/// The odometry pose at `stamp_ns`: the sample extrapolated with its twist.
pub fn odom_at(o: &OdomSample, stamp_ns: u64) -> Pose2 {
    let p = o.pose;
    if stamp_ns <= o.stamp_ns {
        return p;
    }
    let dt = (stamp_ns - o.stamp_ns) as f64 * 1e-9;
    p.compose(&arc(o.v, o.w, dt))
}

/// What the filter gets with a simulated scan, from the latest odometry
/// sample `o`: the odometry pose at the scan stamp and the base motion over
/// the sweep (the twist times the sweep duration).
pub fn sim_scan_odometry(o: &OdomSample, s: &sim::LaserScan) -> (Pose2, Pose2) {
    let sweep_s = s.ranges.len().saturating_sub(1) as f64 * s.time_increment as f64;
    (odom_at(o, s.stamp_ns), arc(o.v, o.w, sweep_s))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_split_by_phase() {
        let mut r = Rates::default();
        let mut acc = [0.0; 2];
        r.add(&mut acc, Phase::Global, 0.5);
        r.add(&mut acc, Phase::Global, 0.5);
        r.add(&mut acc, Phase::Tracking, 0.01);
        assert_eq!(r.global_hz, Some(2.0));
        assert!((r.tracking_hz.unwrap() - 100.0).abs() < 1e-9);
        assert!((r.average_hz.unwrap() - 3.0 / 1.01).abs() < 1e-9);
    }

    #[test]
    fn arc_matches_small_step_integration() {
        let (v, w, dt) = (0.7, 0.9, 0.5);
        let mut p = Pose2::new(0.0, 0.0, 0.0);
        let n = 100_000;
        let h = dt / n as f64;
        for _ in 0..n {
            p = Pose2::new(
                p.x + v * h * (p.yaw + 0.5 * w * h).cos(),
                p.y + v * h * (p.yaw + 0.5 * w * h).sin(),
                p.yaw + w * h,
            );
        }
        let a = arc(v, w, dt);
        assert!(
            (a.x - p.x).abs() < 1e-9 && (a.y - p.y).abs() < 1e-9,
            "{a:?} {p:?}"
        );
        assert!((a.yaw - 0.45).abs() < 1e-12);
        let s = arc(1.0, 0.0, 2.0);
        assert!((s.x - 2.0).abs() < 1e-12 && s.y == 0.0);
    }

    #[test]
    fn odometry_is_extrapolated_to_the_scan_stamp() {
        let o = OdomSample {
            stamp_ns: 1_000_000_000,
            pose: sim::Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: std::f64::consts::FRAC_PI_2,
            },
            v: 0.5,
            w: 0.0,
        };
        // At or before the sample: the sample itself.
        assert_eq!(odom_at(&o, 1_000_000_000), Pose2::new(1.0, 2.0, o.pose.yaw));
        // 10 ms later, driving north at 0.5 m/s: 5 mm further north.
        let p = odom_at(&o, 1_010_000_000);
        assert!(
            (p.x - 1.0).abs() < 1e-12 && (p.y - 2.005).abs() < 1e-12,
            "{p:?}"
        );
    }
}
