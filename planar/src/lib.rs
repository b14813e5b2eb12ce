//! Planar basics shared by the enmbench crates: the 2D pose [`Pose2`], angle
//! wrapping ([`wrap_angle`]), the planar laser scan [`LaserScan`] and a
//! portable normal sampler ([`standard_normal`]).
//!
//! Units are metres and radians throughout; the frame of a pose or scan is
//! given by its context (`map`, `odom`, `base_link`, `laser`). All
//! trigonometry goes through `libm`, so results are the same on every
//! platform.

mod angle;
mod normal;
mod pose;
mod scan;

pub use angle::{wrap_angle, wrap_angle_shifted};
pub use normal::{standard_normal, standard_normals_into};
pub use pose::Pose2;
pub use scan::{LaserScan, beam_stamp_ns};
