//! The enmbench simulator.
//!
//! All quantities are SI: metres, radians, seconds. Poses and points are in the
//! `map` frame unless a doc comment says otherwise. Exact geometry uses `f64`;
//! rapier (physics) uses `f32` internally and is kept inside [`physics`].

pub mod geometry;
pub mod world;

pub use geometry::{OccupancyGrid, Pose2, Shape, StaticGeometry};
pub use rapier2d::glamx::DVec2;
pub use world::{World, WorldError};
