//! A time-ordered track of planar poses (map or odom frame, whatever the
//! source's frame) with linear interpolation between samples.

use mcl::{Pose2, wrap_angle};

/// A time-ordered track of planar poses (metres, radians) with linear
/// interpolation between samples.
#[derive(Clone, Debug, Default)]
pub struct PoseTrack {
    /// Stamps, nanoseconds, strictly increasing.
    pub stamps: Vec<u64>,
    /// Poses, one per stamp.
    pub poses: Vec<Pose2>,
}

impl PoseTrack {
    /// Builds a track from (stamp, pose) pairs; sorts them and drops
    /// duplicate stamps and non-finite poses.
    pub fn from_samples(mut samples: Vec<(u64, Pose2)>) -> Self {
        samples.sort_by_key(|s| s.0);
        samples.dedup_by_key(|s| s.0);
        samples.retain(|s| s.1.is_finite());
        let (stamps, poses) = samples.into_iter().unzip();
        Self { stamps, poses }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.stamps.len()
    }

    /// True if the track has no samples.
    pub fn is_empty(&self) -> bool {
        self.stamps.is_empty()
    }

    /// Pose at `t_ns`, linearly interpolated (yaw along the shorter arc).
    /// `None` outside the track's time span by more than `tolerance_ns`;
    /// within the tolerance the end pose is held.
    pub fn at(&self, t_ns: u64, tolerance_ns: u64) -> Option<Pose2> {
        let (first, last) = (*self.stamps.first()?, *self.stamps.last()?);
        if t_ns <= first {
            return (first - t_ns <= tolerance_ns).then(|| self.poses[0]);
        }
        if t_ns >= last {
            return (t_ns - last <= tolerance_ns).then(|| self.poses[self.len() - 1]);
        }
        let j = self.stamps.partition_point(|&s| s <= t_ns);
        let (t0, t1) = (self.stamps[j - 1], self.stamps[j]);
        let (a, b) = (self.poses[j - 1], self.poses[j]);
        let f = (t_ns - t0) as f64 / (t1 - t0) as f64;
        Some(interpolate(&a, &b, f))
    }
}

/// Linear interpolation of two poses; yaw along the shorter arc.
pub fn interpolate(a: &Pose2, b: &Pose2, f: f64) -> Pose2 {
    Pose2::new(
        a.x + f * (b.x - a.x),
        a.y + f * (b.y - a.y),
        wrap_angle(a.yaw + f * wrap_angle(b.yaw - a.yaw)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_is_linear_and_takes_the_short_arc() {
        let track = PoseTrack::from_samples(vec![
            (1_000, Pose2::new(0.0, 0.0, 3.0)),
            (3_000, Pose2::new(2.0, -4.0, -3.0)),
        ]);
        let mid = track.at(2_000, 0).unwrap();
        assert!((mid.x - 1.0).abs() < 1e-12 && (mid.y + 2.0).abs() < 1e-12);
        // 3.0 -> -3.0 the short way passes through pi, not through 0.
        assert!(mid.yaw.abs() > 3.1, "yaw {}", mid.yaw);
        assert!(track.at(500, 0).is_none());
        assert_eq!(track.at(3_400, 500).unwrap(), Pose2::new(2.0, -4.0, -3.0));
        assert!(track.at(3_600, 500).is_none());
    }

    #[test]
    fn samples_are_sorted_and_cleaned() {
        let track = PoseTrack::from_samples(vec![
            (5, Pose2::new(1.0, 0.0, 0.0)),
            (1, Pose2::new(0.0, 0.0, 0.0)),
            (3, Pose2::new(f64::NAN, 0.0, 0.0)),
        ]);
        assert_eq!(track.stamps, vec![1, 5]);
    }
}
