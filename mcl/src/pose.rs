//! Plain 2D poses (metres, radians) and the few rigid-body operations the
//! filter needs. All trigonometry goes through `libm` so results are the
//! same on every platform.

use std::f64::consts::PI;

/// A 2D pose: position (metres) and heading `yaw` (radians, counter-clockwise
/// from the frame's x axis). The frame is given by context (`map`, `odom`,
/// `base_link`, `laser`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    /// x position, metres.
    pub x: f64,
    /// y position, metres.
    pub y: f64,
    /// Heading, radians.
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
    /// to (-pi, pi].
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let (s, c) = (libm::sin(self.yaw), libm::cos(self.yaw));
        Pose2 {
            x: self.x + c * other.x - s * other.y,
            y: self.y + s * other.x + c * other.y,
            yaw: wrap_angle(self.yaw + other.yaw),
        }
    }

    /// Transforms a point given in this pose's frame into the parent frame.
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

/// Wraps an angle (radians) to (-pi, pi]. Non-finite input is returned as is.
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return a;
    }
    if a > -PI && a <= PI {
        return a;
    }
    let two_pi = 2.0 * PI;
    let mut r = a - two_pi * libm::floor((a + PI) / two_pi);
    // r is now in [-pi, pi); map -pi to pi so the interval is (-pi, pi].
    if r <= -PI {
        r += two_pi;
    }
    if r > PI {
        r -= two_pi;
    }
    r
}
