//! Planar (x, y, yaw) helpers on top of the ROS 2 geometry types.
//!
//! Transcendental functions come from the `libm` crate, so the results are bit-identical on
//! every machine.

use crate::msg::{Point, Pose, Quaternion, Transform, Vector3};

/// Wraps an angle to [-pi, pi) (radians).
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = 2.0 * core::f64::consts::PI;
    let r = a - two_pi * libm::floor((a + core::f64::consts::PI) / two_pi);
    // guard the rounding edge where r lands exactly on +pi
    if r >= core::f64::consts::PI {
        r - two_pi
    } else {
        r
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;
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

    #[test]
    fn wrap() {
        assert!((wrap_angle(3.0 * PI) + PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_angle(7.0) - (7.0 - 2.0 * PI)).abs() < 1e-12);
        for i in -1000..1000 {
            let w = wrap_angle(f64::from(i) * 0.05);
            assert!((-PI..PI).contains(&w));
        }
    }
}
