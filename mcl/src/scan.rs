//! Laser scans in the `laser` frame and the beam selection the observation
//! models share.
//!
//! A scan takes three shapes on its way to a weight:
//! - the sensor's sweep, `planar::LaserScan` (a ROS message converts to it
//!   in `logio`): evenly spaced beams, f32 ranges, as measured;
//! - the filter's [`Scan`]: f64 ranges with one angle per beam, so that a
//!   de-skewed sweep (each end point moved into the laser frame at the first
//!   beam) keeps its exact directions;
//! - each model's [`BeamEnds`]: its chosen valid beams as end points and
//!   directions in `base_link`.

use crate::Pose2;
use crate::error::MclError;

/// One 2D laser scan, `laser` frame. Ranges follow REP 117: `+inf` means no
/// return, NaN means an invalid reading; both are skipped, as are readings
/// below `range_min` or at/above `range_max`.
#[derive(Clone, Debug, PartialEq)]
pub struct Scan {
    /// Measured ranges, metres.
    pub ranges: Vec<f64>,
    /// Beam angles in the `laser` frame, radians; same length as `ranges`.
    pub angles: Vec<f64>,
    /// Smallest valid range, metres.
    pub range_min: f64,
    /// Largest range the sensor reports, metres; readings >= this are "no return".
    pub range_max: f64,
}

impl Scan {
    /// Builds a scan from ranges and matching beam angles (radians).
    pub fn new(
        ranges: Vec<f64>,
        angles: Vec<f64>,
        range_min: f64,
        range_max: f64,
    ) -> Result<Self, MclError> {
        if ranges.len() != angles.len() {
            return Err(MclError::InvalidScan(format!(
                "{} ranges but {} angles; give one angle per range",
                ranges.len(),
                angles.len()
            )));
        }
        if angles.iter().any(|a| !a.is_finite()) {
            return Err(MclError::InvalidScan(
                "a beam angle is NaN or infinite; check angle_min/angle_increment".into(),
            ));
        }
        if !(range_min.is_finite() && range_max > range_min) {
            return Err(MclError::InvalidScan(format!(
                "range_min {range_min} / range_max {range_max}: need finite range_min < range_max"
            )));
        }
        Ok(Self {
            ranges,
            angles,
            range_min,
            range_max,
        })
    }

    /// Builds a scan from a ROS `sensor_msgs/LaserScan` layout: beam `i` has
    /// angle `angle_min + i * angle_increment` (radians).
    pub fn from_laser_scan(
        ranges: &[f32],
        angle_min: f64,
        angle_increment: f64,
        range_min: f64,
        range_max: f64,
    ) -> Result<Self, MclError> {
        let angles = (0..ranges.len())
            .map(|i| angle_min + i as f64 * angle_increment)
            .collect();
        Self::new(
            ranges.iter().map(|&r| r as f64).collect(),
            angles,
            range_min,
            range_max,
        )
    }

    /// Number of beams.
    pub fn len(&self) -> usize {
        self.ranges.len()
    }

    /// True for a scan without beams.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }

    /// True if range `r` (metres) is a usable return.
    pub fn is_valid_range(&self, r: f64) -> bool {
        r.is_finite() && r >= self.range_min && r < self.range_max
    }

    /// `max_beams` beam indices spread evenly over the whole scan (all beams
    /// if the scan has no more than that): index `floor(k * n / max_beams)`.
    pub fn evenly_decimated(&self, max_beams: usize) -> Vec<usize> {
        let n = self.len();
        if max_beams == 0 || n == 0 {
            return Vec::new();
        }
        if n <= max_beams {
            return (0..n).collect();
        }
        (0..max_beams).map(|k| k * n / max_beams).collect()
    }
}

/// Valid beams of a scan, reduced to what a beam end-point model needs:
/// the end point and the beam direction in the `base_link` frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BeamEnds {
    /// End point x in `base_link`, metres.
    pub x: Vec<f64>,
    /// End point y in `base_link`, metres.
    pub y: Vec<f64>,
    /// Beam direction in `base_link`, radians.
    pub angle: Vec<f64>,
}

impl BeamEnds {
    /// End points of the beams `indices` of `scan` that are valid, moved from
    /// the `laser` frame into `base_link` with `mount` (base_link -> laser).
    pub fn from_scan(scan: &Scan, indices: &[usize], mount: &Pose2) -> Self {
        let mut b = BeamEnds::default();
        for &i in indices {
            let r = scan.ranges[i];
            if !scan.is_valid_range(r) {
                continue;
            }
            let a = scan.angles[i];
            let (px, py) = mount.transform_point(r * libm::cos(a), r * libm::sin(a));
            b.x.push(px);
            b.y.push(py);
            b.angle.push(mount.yaw + a);
        }
        b
    }

    /// End points of the valid beams among `max_beams` spread evenly over
    /// `scan` ([`Scan::evenly_decimated`]), in `base_link` (see
    /// [`BeamEnds::from_scan`]).
    pub fn evenly_decimated(scan: &Scan, max_beams: usize, mount: &Pose2) -> Self {
        Self::from_scan(scan, &scan.evenly_decimated(max_beams), mount)
    }

    /// The end points (metres, map frame) for the robot at `pose` (map
    /// frame): `(x + c bx - s by, y + s bx + c by)` with `c`, `s` the cosine
    /// and sine of its yaw, in beam order.
    #[inline]
    pub fn in_map(&self, pose: &Pose2) -> impl Iterator<Item = (f64, f64)> + '_ {
        let (x, y) = (pose.x, pose.y);
        let (s, c) = (libm::sin(pose.yaw), libm::cos(pose.yaw));
        self.x
            .iter()
            .zip(&self.y)
            .map(move |(bx, by)| (x + c * bx - s * by, y + s * bx + c * by))
    }

    /// The beams `ks` (indices into these beams), in that order.
    pub fn select(&self, ks: impl Iterator<Item = usize>) -> BeamEnds {
        let mut b = BeamEnds::default();
        for k in ks {
            b.x.push(self.x[k]);
            b.y.push(self.y[k]);
            b.angle.push(self.angle[k]);
        }
        b
    }

    /// Number of beams.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// True when no beam is valid.
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
}
