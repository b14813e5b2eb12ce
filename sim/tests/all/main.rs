//! The simulator's tests: geometry against brute force, glass, the LiDAR,
//! odometry, the robot, whole simulations, world files and limits. One
//! test binary, so that the suite compiles and links once.

mod common;

mod geometry;
mod glass;
mod lidar;
mod limits;
mod odometry;
mod robot;
mod simulation;
mod world;
