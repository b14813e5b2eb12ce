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
