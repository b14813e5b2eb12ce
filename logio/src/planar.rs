//! Planar (x, y, yaw) helpers on top of the ROS 2 geometry types.
//!
//! Transcendental functions come from the `libm` crate, so the results are bit-identical on
//! every machine.

use crate::msg::{Header, LaserScan, Point, Pose, Quaternion, Transform, Vector3};

/// The quaternion of a rotation by `yaw` radians about +z.
pub fn yaw_to_quaternion(yaw: f64) -> Quaternion {
    let h = 0.5 * yaw;
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: libm::sin(h),
        w: libm::cos(h),
    }
}

/// The yaw (rotation about +z, radians in [-pi, pi]) of a quaternion, using the z-y-x
/// (yaw-pitch-roll) convention; exact for pure-yaw quaternions. Need not be normalized.
pub fn quaternion_to_yaw(q: &Quaternion) -> f64 {
    let siny = 2.0 * (q.w * q.z + q.x * q.y);
    let cosy = 1.0 - 2.0 * (q.y * q.y + q.z * q.z);
    libm::atan2(siny, cosy)
}

impl Quaternion {
    /// Rotation by `yaw` radians about +z.
    pub fn from_yaw(yaw: f64) -> Self {
        yaw_to_quaternion(yaw)
    }
    /// Yaw about +z (radians).
    pub fn yaw(&self) -> f64 {
        quaternion_to_yaw(self)
    }
}

impl Pose {
    /// A planar pose at (x, y) metres, z = 0, heading `yaw` radians.
    pub fn planar(x: f64, y: f64, yaw: f64) -> Self {
        Self {
            position: Point { x, y, z: 0.0 },
            orientation: yaw_to_quaternion(yaw),
        }
    }
    /// (x, y, yaw) in metres and radians.
    pub fn to_planar(&self) -> (f64, f64, f64) {
        (self.position.x, self.position.y, self.orientation.yaw())
    }
}

impl Transform {
    /// A planar transform: translation (x, y) metres, rotation `yaw` radians.
    pub fn planar(x: f64, y: f64, yaw: f64) -> Self {
        Self {
            translation: Vector3 { x, y, z: 0.0 },
            rotation: yaw_to_quaternion(yaw),
        }
    }
    /// (x, y, yaw) in metres and radians.
    pub fn to_planar(&self) -> (f64, f64, f64) {
        (self.translation.x, self.translation.y, self.rotation.yaw())
    }
}

impl LaserScan {
    /// The ROS message of a planar scan, in frame `frame_id`, without
    /// intensities.
    pub fn from_planar(s: &::planar::LaserScan, frame_id: &str) -> Self {
        Self {
            header: Header::new(s.stamp_ns, frame_id),
            angle_min: s.angle_min,
            angle_max: s.angle_max,
            angle_increment: s.angle_increment,
            time_increment: s.time_increment,
            scan_time: s.scan_time,
            range_min: s.range_min,
            range_max: s.range_max,
            ranges: s.ranges.clone(),
            intensities: Vec::new(),
        }
    }

    /// The planar scan of this message: the stamp (nanoseconds, see
    /// [`crate::Time::to_nanos`]) and the beams; the frame name and the
    /// intensities are dropped.
    pub fn to_planar(&self) -> ::planar::LaserScan {
        self.clone().into_planar()
    }

    /// [`Self::to_planar`], moving the ranges instead of copying them.
    pub fn into_planar(self) -> ::planar::LaserScan {
        ::planar::LaserScan {
            stamp_ns: self.header.stamp.to_nanos(),
            angle_min: self.angle_min,
            angle_max: self.angle_max,
            angle_increment: self.angle_increment,
            time_increment: self.time_increment,
            scan_time: self.scan_time,
            range_min: self.range_min,
            range_max: self.range_max,
            ranges: self.ranges,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ::planar::wrap_angle;
    use core::f64::consts::PI;

    #[test]
    fn yaw_round_trip() {
        for i in -100..=100 {
            let yaw = f64::from(i) * 0.0314;
            let back = quaternion_to_yaw(&yaw_to_quaternion(yaw));
            assert!((wrap_angle(back - yaw)).abs() < 1e-12, "{yaw} -> {back}");
        }
    }

    #[test]
    fn a_planar_scan_survives_the_ros_message() {
        let s = ::planar::LaserScan {
            stamp_ns: 12_345_678_901,
            angle_min: -1.5,
            angle_max: 1.5,
            angle_increment: 0.75,
            time_increment: 1e-4,
            scan_time: 0.025,
            range_min: 0.1,
            range_max: 30.0,
            ranges: vec![1.0, f32::INFINITY, f32::NAN, 2.5, 0.0],
        };
        let m = LaserScan::from_planar(&s, "laser");
        assert_eq!(m.header.frame_id, "laser");
        assert!(m.intensities.is_empty());
        let back = m.to_planar();
        assert_eq!(back.ranges.len(), s.ranges.len());
        for (a, b) in back.ranges.iter().zip(&s.ranges) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        assert_eq!(
            ::planar::LaserScan {
                ranges: Vec::new(),
                ..back
            },
            ::planar::LaserScan {
                ranges: Vec::new(),
                ..s
            }
        );
    }

    #[test]
    fn known_quaternions() {
        let q = yaw_to_quaternion(PI / 2.0);
        let s = 0.5f64.sqrt();
        assert!((q.z - s).abs() < 1e-15 && (q.w - s).abs() < 1e-15);
        assert_eq!(yaw_to_quaternion(0.0), Quaternion::default());
        // a rotation of pi about z, as a non-normalized quaternion
        let q = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 2.0,
            w: 0.0,
        };
        assert!((quaternion_to_yaw(&q).abs() - PI).abs() < 1e-12);
    }
}
