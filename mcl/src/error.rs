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
    /// The ENM's free-space sampler found no point whose predicted SDF lies
    /// in its free-space band: the model, not the map, is the problem.
    #[error(
        "no free space in the ENM: {attempts} candidate positions inside its grid bounds \
         {bounds:?} were all rejected because the model's predicted distances never reach the \
         free-space band {min_sdf}..{max_sdf} m (over a {probe} x {probe} probe of the grid: \
         largest known SDF {largest}, {known:.1} % of the points known); the model is \
         undertrained or was trained on a bad mapping run: train longer (more iterations) or \
         check the mapping run (scan topic, poses, coverage of the rooms)",
        largest = largest_sdf.map_or("none: no point is known".to_string(), |s| format!("{s:.3} m")),
        known = known_fraction * 100.0
    )]
    EnmNoFreeSpace {
        /// Candidates tried.
        attempts: usize,
        /// Grid bounds searched, [min_x, min_y, max_x, max_y] in metres.
        bounds: [f64; 4],
        /// Lower end of the free-space band, metres.
        min_sdf: f32,
        /// Upper end of the free-space band, metres.
        max_sdf: f32,
        /// Probe points per axis.
        probe: usize,
        /// Largest SDF (metres) at a known probe point, if any is known.
        largest_sdf: Option<f32>,
        /// Share of probe points in known space, 0..1.
        known_fraction: f64,
    },
}
