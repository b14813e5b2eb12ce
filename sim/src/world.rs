//! World files (TOML): walls, furniture, generators, people, routes.
//!
//! API STUB: filled in by the world/geometry work.

/// Error loading or validating a world.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("{0}")]
    Invalid(String),
}

/// A loaded world.
#[derive(Clone, Debug)]
pub struct World {}
