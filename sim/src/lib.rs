//! The enmbench simulator.
//!
//! All quantities are SI: metres, radians, seconds. Poses and points are in the
//! `map` frame unless a doc comment says otherwise. Exact geometry uses `f64`;
//! rapier (physics) uses `f32` internally and is kept inside [`physics`].

mod bvh;
pub mod generators;
pub mod geometry;
pub mod limits;
pub mod map_import;
pub mod render;
pub mod text;
pub mod toml_error;
pub mod world;

pub use geometry::{OccupancyGrid, Pose2, PosePosition, Shape, SolidKind, StaticGeometry};
pub use rapier2d::glamx::DVec2;
pub use world::{Person, World, WorldError};

pub mod lidar;
pub mod noise;
pub mod odometry;
pub mod physics;
pub mod robot;
pub mod route;
pub mod simulation;

pub use lidar::{LaserScan, LidarConfig};
pub use odometry::{OdomSample, OdometryConfig};
pub use robot::RobotConfig;
pub use route::{FollowerConfig, Route, RouteError};
pub use simulation::{CollisionEvent, SimConfig, SimError, SimEvent, SimStats, Simulation};
