//! The planar laser scan: one sweep of a 2D LiDAR in its `laser` frame.

/// One 2D LiDAR scan, fields as in ROS `sensor_msgs/LaserScan` (frame
/// `laser`), with the stamp as nanoseconds instead of a header. Beam `i`
/// points at `angle_min + i * angle_increment` radians, counter-clockwise
/// from the laser's x axis.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LaserScan {
    /// Time of the first beam (nanoseconds, on the clock of the log or of
    /// simulated time).
    pub stamp_ns: u64,
    /// Angle of the first beam (radians, `laser` frame).
    pub angle_min: f32,
    /// Angle of the last beam (radians).
    pub angle_max: f32,
    /// Angle between beams (radians).
    pub angle_increment: f32,
    /// Time between beams (seconds).
    pub time_increment: f32,
    /// Time between scans (seconds).
    pub scan_time: f32,
    /// Minimum valid range (metres).
    pub range_min: f32,
    /// Maximum range (metres).
    pub range_max: f32,
    /// Ranges (metres); `+Inf` no return, `-Inf` too close, `NaN` dropout.
    pub ranges: Vec<f32>,
}

impl LaserScan {
    /// Time of beam `i`: the stamp plus `i` beam periods (`time_increment`,
    /// taken as 0 when negative), nanoseconds rounded to the nearest.
    pub fn beam_stamp_ns(&self, i: usize) -> u64 {
        beam_stamp_ns(self.stamp_ns, self.time_increment, i)
    }

    /// True when at least one range is a return: finite, at or above
    /// `range_min` and below `range_max`.
    pub fn has_valid_beam(&self) -> bool {
        self.ranges
            .iter()
            .any(|&r| r.is_finite() && r >= self.range_min && r < self.range_max)
    }
}

/// Time of beam `i` of a scan stamped `stamp_ns` (nanoseconds) whose beams
/// are `time_increment` seconds apart (taken as 0 when negative):
/// nanoseconds, rounded to the nearest.
pub fn beam_stamp_ns(stamp_ns: u64, time_increment: f32, i: usize) -> u64 {
    let dt = time_increment.max(0.0) as f64 * i as f64;
    stamp_ns + (dt * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn beam_stamps_step_by_the_time_increment_and_never_go_back() {
        let s = LaserScan {
            stamp_ns: 1_000,
            time_increment: 25e-6,
            ranges: vec![1.0; 4],
            range_min: 0.1,
            range_max: 30.0,
            ..LaserScan::default()
        };
        assert_eq!(s.beam_stamp_ns(0), 1_000);
        assert_eq!(s.beam_stamp_ns(3), 1_000 + 75_000);
        assert_eq!(beam_stamp_ns(5, -1.0, 9), 5);
    }

    #[test]
    fn a_scan_without_a_return_has_no_valid_beam() {
        let mut s = LaserScan {
            ranges: vec![f32::NAN, f32::INFINITY, 0.05, 30.0],
            range_min: 0.1,
            range_max: 30.0,
            ..LaserScan::default()
        };
        assert!(!s.has_valid_beam());
        s.ranges[3] = 29.9;
        assert!(s.has_valid_beam());
    }
}
