//! Typed errors of the `mcl` crate. Messages say what to change.

use thiserror::Error;

/// Everything that can go wrong when building or running a filter.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum MclError {
    /// A configuration value is out of its valid range.
    #[error("invalid filter configuration: {0}")]
    InvalidConfig(String),
    /// The occupancy grid is malformed.
    #[error("invalid occupancy grid: {0}")]
    InvalidGrid(String),
    /// The scan is malformed.
    #[error("invalid scan: {0}")]
    InvalidScan(String),
    /// A pose or covariance contains NaN or infinity, or is otherwise unusable.
    #[error("invalid pose or covariance: {0}")]
    InvalidPose(String),
    /// Rejection sampling found no free space to place particles in.
    #[error(
        "no free space found: {attempts} candidate positions inside the map bounds \
         {bounds:?} were all rejected; check that the map has free cells (and that the \
         clearance band is not too strict) and that its bounds are right"
    )]
    NoFreeSpace {
        /// Candidates tried.
        attempts: usize,
        /// Map bounds searched, [min_x, min_y, max_x, max_y] in metres.
        bounds: [f64; 4],
    },
}
