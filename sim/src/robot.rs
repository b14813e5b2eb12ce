//! Differential-drive robot: body dimensions, velocity and acceleration
//! limits, and the limiter that turns commanded velocities into the ones the
//! drive actually applies.

use serde::{Deserialize, Serialize};

/// Robot body and drive limits. The body is a rectangle centred on
/// `base_link` (the middle of the wheel axle), `length` along x.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotConfig {
    /// Body length along the driving direction (metres).
    pub length: f64,
    /// Body width (metres).
    pub width: f64,
    /// Mass (kg).
    pub mass: f64,
    /// Maximum forward speed (m/s); reversing is limited to the same value.
    pub v_max: f64,
    /// Maximum turn rate (rad/s).
    pub w_max: f64,
    /// Maximum linear acceleration (m/s^2).
    pub a_max: f64,
    /// Maximum angular acceleration (rad/s^2).
    pub alpha_max: f64,
    /// Coulomb friction coefficient between body and walls.
    pub wall_friction: f64,
    /// Clearance (metres) the route segments must keep from solids to pass
    /// validation.
    pub route_clearance: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            length: 0.5,
            width: 0.4,
            mass: 20.0,
            v_max: 0.8,
            w_max: 1.5,
            a_max: 1.0,
            alpha_max: 3.0,
            wall_friction: 0.3,
            route_clearance: 0.1,
        }
    }
}

impl RobotConfig {
    /// Check every value; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("robot.length", self.length),
            ("robot.width", self.width),
            ("robot.mass", self.mass),
            ("robot.v_max", self.v_max),
            ("robot.w_max", self.w_max),
            ("robot.a_max", self.a_max),
            ("robot.alpha_max", self.alpha_max),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "{name} must be a positive finite number, got {value}"
                ));
            }
        }
        for (name, value) in [
            ("robot.wall_friction", self.wall_friction),
            ("robot.route_clearance", self.route_clearance),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!("{name} must be finite and >= 0, got {value}"));
            }
        }
        Ok(())
    }

    /// Corners and edge midpoints of the body outline, in `base_link`
    /// (metres), for footprint checks.
    pub fn outline_points(&self) -> [(f64, f64); 8] {
        let (hx, hy) = (0.5 * self.length, 0.5 * self.width);
        [
            (hx, hy),
            (0.0, hy),
            (-hx, hy),
            (-hx, 0.0),
            (-hx, -hy),
            (0.0, -hy),
            (hx, -hy),
            (hx, 0.0),
        ]
    }
}

/// Applies velocity and acceleration limits to commanded `(v, w)`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VelocityLimiter {
    /// Last applied forward speed (m/s).
    pub v: f64,
    /// Last applied turn rate (rad/s).
    pub w: f64,
}

impl VelocityLimiter {
    /// Limit the command `(v_cmd, w_cmd)` for a step of `dt` seconds and
    /// return the applied `(v, w)`. Non-finite commands count as zero.
    pub fn apply(&mut self, cfg: &RobotConfig, v_cmd: f64, w_cmd: f64, dt: f64) -> (f64, f64) {
        let v_cmd = if v_cmd.is_finite() { v_cmd } else { 0.0 };
        let w_cmd = if w_cmd.is_finite() { w_cmd } else { 0.0 };
        let v_target = v_cmd.clamp(-cfg.v_max, cfg.v_max);
        let w_target = w_cmd.clamp(-cfg.w_max, cfg.w_max);
        let dv = (v_target - self.v).clamp(-cfg.a_max * dt, cfg.a_max * dt);
        let dw = (w_target - self.w).clamp(-cfg.alpha_max * dt, cfg.alpha_max * dt);
        self.v += dv;
        self.w += dw;
        (self.v, self.w)
    }

    /// Stop immediately (after a teleport).
    pub fn reset(&mut self) {
        self.v = 0.0;
        self.w = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limiter_respects_limits() {
        let cfg = RobotConfig::default();
        let mut lim = VelocityLimiter::default();
        let dt = 0.005;
        let mut prev = (0.0, 0.0);
        for i in 0..2000 {
            let cmd = if i < 1000 { (5.0, -9.0) } else { (-5.0, 9.0) };
            let (v, w) = lim.apply(&cfg, cmd.0, cmd.1, dt);
            assert!(v.abs() <= cfg.v_max + 1e-12 && w.abs() <= cfg.w_max + 1e-12);
            assert!((v - prev.0).abs() <= cfg.a_max * dt + 1e-12);
            assert!((w - prev.1).abs() <= cfg.alpha_max * dt + 1e-12);
            prev = (v, w);
        }
        assert_eq!(prev, (-cfg.v_max, cfg.w_max));
        let (v, w) = lim.apply(&cfg, f64::NAN, f64::INFINITY, dt);
        assert!(v.is_finite() && w.is_finite());
    }
}
