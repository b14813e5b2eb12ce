//! Wheel odometry from simulated encoders.
//!
//! Each physics step the true motion of `base_link` (forward displacement
//! and yaw change, from the physics) is turned into the true travel of the
//! left and right wheels. Random slip is added to each wheel's travel with a
//! variance proportional to the distance rolled (`slip_variance_per_m`). The
//! wheels turn by travel / true radius, and the encoders count whole ticks.
//! At each publication the tick deltas are converted back with the
//! *nominal* wheel radius and wheel base, so the true radii (`radius_scale_*`)
//! and the true wheel base (`wheel_base_scale`) are systematic errors, and
//! integrated into a pose in the `odom` frame that starts at the identity
//! (`odom` coincides with the start pose of `base_link`).
//!
//! Sideways sliding (pushed along a wall) is invisible to the wheels, as on
//! a real robot; a teleport moves the robot without turning the wheels.
//!
//! # Drift of the defaults
//! Systematic: wheels 0.12 % / 0.09 % larger than nominal (left / right),
//! effective wheel base 0.2 % wider; random: slip variance 2e-7 m^2 per metre
//! rolled, per wheel; 4096 ticks per revolution of a 0.08 m wheel. On the
//! 100 m straight-and-turning tour of `tests/all/odometry.rs` the position error
//! peaks between 0.1 m and 3 m (measured 0.36-0.68 m over four seeds), the
//! final yaw error stays below 0.2 rad (measured 0.06-0.12 rad), and the
//! error over a stretch grows with its length (mean relative error about
//! 1.4 cm over 5 m, 10 cm over 20 m, 23 cm over 60 m). The test checks these
//! bounds.

use crate::geometry::Pose2;
use crate::noise::{NoiseRng, Stream};
use planar::wrap_angle_shifted;
use serde::{Deserialize, Serialize};

/// Encoder and error model of the wheel odometry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryConfig {
    /// Publication rate (Hz).
    pub rate_hz: f64,
    /// Nominal wheel radius (metres), used to convert ticks to distance.
    pub wheel_radius: f64,
    /// Nominal distance between the wheels (metres).
    pub wheel_base: f64,
    /// Encoder ticks per wheel revolution.
    pub ticks_per_revolution: u32,
    /// True left wheel radius / nominal radius.
    pub radius_scale_left: f64,
    /// True right wheel radius / nominal radius.
    pub radius_scale_right: f64,
    /// True (effective) wheel base / nominal wheel base.
    pub wheel_base_scale: f64,
    /// Variance of the random slip of each wheel per metre it rolls
    /// (m^2 / m).
    pub slip_variance_per_m: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            wheel_radius: 0.08,
            wheel_base: 0.36,
            ticks_per_revolution: 4096,
            radius_scale_left: 1.0012,
            radius_scale_right: 1.0009,
            wheel_base_scale: 1.002,
            slip_variance_per_m: 2.0e-7,
        }
    }
}

impl OdometryConfig {
    /// Perfect odometry (no systematic or random error; quantization stays).
    pub fn ideal(mut self) -> Self {
        self.radius_scale_left = 1.0;
        self.radius_scale_right = 1.0;
        self.wheel_base_scale = 1.0;
        self.slip_variance_per_m = 0.0;
        self
    }

    /// Check every value; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("odometry.rate_hz", self.rate_hz),
            ("odometry.wheel_radius", self.wheel_radius),
            ("odometry.wheel_base", self.wheel_base),
            ("odometry.radius_scale_left", self.radius_scale_left),
            ("odometry.radius_scale_right", self.radius_scale_right),
            ("odometry.wheel_base_scale", self.wheel_base_scale),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive finite number, got {v}"));
            }
        }
        if self.ticks_per_revolution == 0 {
            return Err("odometry.ticks_per_revolution must be at least 1".into());
        }
        if !(self.slip_variance_per_m.is_finite() && self.slip_variance_per_m >= 0.0) {
            return Err(format!(
                "odometry.slip_variance_per_m must be finite and >= 0, got {}",
                self.slip_variance_per_m
            ));
        }
        Ok(())
    }
}

/// An odometry or ground-truth sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdomSample {
    /// Simulated time (nanoseconds).
    pub stamp_ns: u64,
    /// Pose of `base_link`: in `odom` for odometry, in `map` for ground
    /// truth (metres, radians).
    pub pose: Pose2,
    /// Forward velocity in `base_link` (m/s).
    pub v: f64,
    /// Angular velocity (rad/s).
    pub w: f64,
}

/// Simulated wheel encoders and odometry integration.
#[derive(Clone, Debug)]
pub struct WheelOdometry {
    cfg: OdometryConfig,
    rng: NoiseRng,
    /// True wheel rotation angles (radians) including slip.
    angle_left: f64,
    angle_right: f64,
    /// Encoder counts at the last publication.
    last_ticks: (i64, i64),
    /// Integrated pose in `odom`.
    pose: Pose2,
    last_stamp_ns: Option<u64>,
    /// Distance rolled by the robot centre (metres, true).
    distance: f64,
    /// Multiplier of `slip_variance_per_m` (1 = the configured slip), for
    /// scripted slippery stretches.
    slip_factor: f64,
}

impl WheelOdometry {
    /// Encoders at zero, pose at the `odom` origin, slip stream from `seed`.
    pub fn new(cfg: OdometryConfig, seed: u64) -> Self {
        Self {
            cfg,
            rng: NoiseRng::new(seed, Stream::OdometrySlip),
            angle_left: 0.0,
            angle_right: 0.0,
            last_ticks: (0, 0),
            pose: Pose2::default(),
            last_stamp_ns: None,
            distance: 0.0,
            slip_factor: 1.0,
        }
    }

    /// Scale the random slip variance by `factor` from now on (1 restores
    /// the configured slip; e.g. 1000 for a wet floor). The random sequence
    /// stays aligned with time whatever the factor. Errors if `factor` is
    /// negative or not finite.
    pub fn set_slip_factor(&mut self, factor: f64) -> Result<(), String> {
        if !(factor.is_finite() && factor >= 0.0) {
            return Err(format!(
                "slip factor must be a finite number >= 0, got {factor}"
            ));
        }
        self.slip_factor = factor;
        Ok(())
    }

    /// The current slip variance multiplier.
    pub fn slip_factor(&self) -> f64 {
        self.slip_factor
    }

    /// The configuration.
    pub fn config(&self) -> &OdometryConfig {
        &self.cfg
    }

    /// True distance driven by `base_link` (metres).
    pub fn distance(&self) -> f64 {
        self.distance
    }

    /// Feed the true motion of `base_link` over one physics step: forward
    /// displacement `ds` (metres, along the mean heading) and yaw change
    /// `dyaw` (radians).
    pub fn integrate_true_motion(&mut self, ds: f64, dyaw: f64) {
        let base = self.cfg.wheel_base * self.cfg.wheel_base_scale;
        let mut dl = ds - 0.5 * base * dyaw;
        let mut dr = ds + 0.5 * base * dyaw;
        // One draw per wheel per step, whatever the motion, keeps the slip
        // sequence aligned with time.
        let zl = self.rng.standard_normal();
        let zr = self.rng.standard_normal();
        let k = self.cfg.slip_variance_per_m * self.slip_factor;
        dl += libm::sqrt(k * dl.abs()) * zl;
        dr += libm::sqrt(k * dr.abs()) * zr;
        self.angle_left += dl / (self.cfg.wheel_radius * self.cfg.radius_scale_left);
        self.angle_right += dr / (self.cfg.wheel_radius * self.cfg.radius_scale_right);
        self.distance += ds.abs();
    }

    fn ticks(&self, angle: f64) -> i64 {
        libm::floor(angle / (2.0 * std::f64::consts::PI) * self.cfg.ticks_per_revolution as f64)
            as i64
    }

    /// Read the encoders at `stamp_ns` and integrate the odometry pose;
    /// returns the published sample (pose in `odom`, twist over the period
    /// since the previous publication).
    pub fn publish(&mut self, stamp_ns: u64) -> OdomSample {
        let ticks = (self.ticks(self.angle_left), self.ticks(self.angle_right));
        let per_tick = 2.0 * std::f64::consts::PI * self.cfg.wheel_radius
            / self.cfg.ticks_per_revolution as f64;
        let dl = (ticks.0 - self.last_ticks.0) as f64 * per_tick;
        let dr = (ticks.1 - self.last_ticks.1) as f64 * per_tick;
        self.last_ticks = ticks;
        let ds = 0.5 * (dl + dr);
        let dth = (dr - dl) / self.cfg.wheel_base;
        // Exact arc integration (midpoint heading).
        let mid = self.pose.yaw + 0.5 * dth;
        let chord = if dth.abs() < 1e-9 {
            ds
        } else {
            ds * libm::sin(0.5 * dth) / (0.5 * dth)
        };
        self.pose.x += chord * libm::cos(mid);
        self.pose.y += chord * libm::sin(mid);
        self.pose.yaw = wrap_angle_shifted(self.pose.yaw + dth);
        let dt = match self.last_stamp_ns {
            Some(prev) if stamp_ns > prev => (stamp_ns - prev) as f64 * 1e-9,
            _ => 0.0,
        };
        self.last_stamp_ns = Some(stamp_ns);
        let (v, w) = if dt > 0.0 {
            (ds / dt, dth / dt)
        } else {
            (0.0, 0.0)
        };
        OdomSample {
            stamp_ns,
            pose: self.pose,
            v,
            w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_straight_line_is_quantized_exact() {
        let mut o = WheelOdometry::new(OdometryConfig::default().ideal(), 1);
        for _ in 0..1000 {
            o.integrate_true_motion(0.004, 0.0);
        }
        let s = o.publish(1_000_000_000);
        let quantum = 2.0 * std::f64::consts::PI * 0.08 / 4096.0;
        assert!((s.pose.x - 4.0).abs() <= quantum + 1e-9, "{:?}", s.pose);
        assert!(s.pose.y.abs() < 1e-12 && s.pose.yaw.abs() < 1e-12);
    }

    #[test]
    fn ideal_turn_in_place() {
        let mut o = WheelOdometry::new(OdometryConfig::default().ideal(), 1);
        for _ in 0..100 {
            o.integrate_true_motion(0.0, 0.01);
        }
        let s = o.publish(1_000_000_000);
        assert!((s.pose.yaw - 1.0).abs() < 2e-3, "{:?}", s.pose);
        assert!(s.pose.x.abs() < 1e-3 && s.pose.y.abs() < 1e-3);
    }

    #[test]
    fn wheel_base_error_scales_rotation() {
        let mut cfg = OdometryConfig::default().ideal();
        cfg.wheel_base_scale = 1.01;
        let mut o = WheelOdometry::new(cfg, 1);
        for _ in 0..100 {
            o.integrate_true_motion(0.0, 0.01);
        }
        let s = o.publish(1_000_000_000);
        assert!((s.pose.yaw - 1.01).abs() < 2e-3, "{:?}", s.pose);
    }

    /// Position error after driving 20 m straight with the given slip factor.
    fn straight_error(factor: f64, seed: u64) -> f64 {
        let mut cfg = OdometryConfig::default().ideal();
        cfg.slip_variance_per_m = 2.0e-7;
        let mut o = WheelOdometry::new(cfg, seed);
        o.set_slip_factor(factor).unwrap();
        for _ in 0..5000 {
            o.integrate_true_motion(0.004, 0.0);
        }
        let s = o.publish(1_000_000_000);
        (s.pose.x - 20.0).hypot(s.pose.y)
    }

    #[test]
    fn slip_factor_scales_the_random_slip() {
        // Yaw random walk: wheel difference std sqrt(2 k d) over d metres;
        // the lateral error grows like d * that / b. With k scaled by 1e4
        // the errors grow by about sqrt(1e4) = 100 on average.
        let seeds = 0..8u64;
        let base: f64 = seeds.clone().map(|s| straight_error(1.0, s)).sum();
        let slip: f64 = seeds.clone().map(|s| straight_error(1e4, s)).sum();
        assert!(slip > 20.0 * base, "base {base} slip {slip}");
        assert!(straight_error(0.0, 3) < 2e-3, "{}", straight_error(0.0, 3));
        let mut o = WheelOdometry::new(OdometryConfig::default(), 0);
        assert!(o.set_slip_factor(-1.0).is_err());
        assert!(o.set_slip_factor(f64::NAN).is_err());
        assert_eq!(o.slip_factor(), 1.0);
    }
}
