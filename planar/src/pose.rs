//! The 2D pose (metres, radians) and the few rigid-body operations on it.

use crate::angle::wrap_angle;

/// A 2D pose: position (metres) and heading `yaw` (radians, counter-clockwise
/// from the frame's x axis). The frame is given by context (`map`, `odom`,
/// `base_link`, `laser`): a pose of `child` in `parent` is also the transform
/// that takes points from `child` to `parent`.
///
/// With the `serde` feature it serializes as `{"x": .., "y": .., "yaw": ..}`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Pose2 {
    /// x position, metres.
    pub x: f64,
    /// y position, metres.
    pub y: f64,
    /// Heading, radians (not necessarily wrapped).
    pub yaw: f64,
}

impl Pose2 {
    /// Builds a pose from x, y (metres) and yaw (radians).
    pub const fn new(x: f64, y: f64, yaw: f64) -> Self {
        Self { x, y, yaw }
    }

    /// The identity pose (0, 0, 0).
    pub const fn identity() -> Self {
        Self::new(0.0, 0.0, 0.0)
    }

    /// True if every component is finite (no NaN, no infinity).
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }

    /// Composition `self ∘ other`: `other` is expressed in the frame of
    /// `self`; the result is in the parent frame of `self`. The yaw is wrapped
    /// to (-pi, pi] with [`wrap_angle`].
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = (libm::sin(self.yaw), libm::cos(self.yaw));
        Pose2 {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            yaw: wrap_angle(self.yaw + other.yaw),
        }
    }

    /// Transforms a point (metres) given in this pose's frame into the parent
    /// frame.
    pub fn transform_point(&self, px: f64, py: f64) -> (f64, f64) {
        let (s, c) = (libm::sin(self.yaw), libm::cos(self.yaw));
        (self.x + c * px - s * py, self.y + s * px + c * py)
    }

    /// The inverse transform: `self.inverse().compose(self)` is the identity.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = (libm::sin(self.yaw), libm::cos(self.yaw));
        Pose2 {
            x: -c * self.x - s * self.y,
            y: s * self.x - c * self.y,
            yaw: wrap_angle(-self.yaw),
        }
    }

    /// Relative motion from `self` to `to`, expressed in the frame of `self`
    /// (`self.inverse() ∘ to`). For two odometry poses this is the relative
    /// odometry in the robot (`base_link`) frame of the earlier pose.
    pub fn between(&self, to: &Pose2) -> Pose2 {
        self.inverse().compose(to)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_then_compose_is_the_identity_and_between_undoes_compose() {
        let a = Pose2::new(1.5, -2.0, 2.9);
        let b = Pose2::new(-0.3, 0.7, -2.5);
        let id = a.inverse().compose(&a);
        assert!(id.x.abs() < 1e-12 && id.y.abs() < 1e-12 && id.yaw.abs() < 1e-12);
        let d = a.between(&a.compose(&b));
        assert!((d.x - b.x).abs() < 1e-12 && (d.y - b.y).abs() < 1e-12);
        assert!(wrap_angle(d.yaw - b.yaw).abs() < 1e-12);
        let (px, py) = a.transform_point(b.x, b.y);
        let c = a.compose(&b);
        assert_eq!((px, py), (c.x, c.y));
    }
}
