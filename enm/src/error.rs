//! Errors of the ENM crate.

use std::path::PathBuf;

/// Everything that can go wrong when training, saving or loading an ENM.
#[derive(Debug, thiserror::Error)]
pub enum EnmError {
    /// A configuration field is out of range.
    #[error("invalid ENM configuration: {0}")]
    InvalidConfig(String),
    /// No scan had a usable return.
    #[error(
        "no valid scan returns to train on ({scans} scans, {dropped} returns dropped as NaN/Inf, \
         <= range_min, >= range_max or 0); check the scan topic and the range limits"
    )]
    NoValidScans {
        /// Scans given.
        scans: usize,
        /// Returns dropped.
        dropped: u64,
    },
    /// A scan is malformed.
    #[error("scan {index}: {reason}")]
    BadScan {
        /// Index of the scan in the input.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// Bounds would make an enormous grid.
    #[error(
        "the feature grid would have {nx} x {ny} corners (max {max}); the data spans too large an \
         area for this resolution: set explicit bounds or a coarser grid_res"
    )]
    GridTooLarge {
        /// Corners along x.
        nx: usize,
        /// Corners along y.
        ny: usize,
        /// Limit.
        max: usize,
    },
    /// Every re-initialization started dead.
    #[error(
        "the network started dead (no gradient reaches the grid) after {attempts} \
         re-initializations; try another seed or wider SDF layers"
    )]
    DeadStart {
        /// Attempts made.
        attempts: usize,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// File.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a safetensors file.
    #[error("{path}: not a safetensors ENM model file ({reason})")]
    NotSafetensors {
        /// File.
        path: PathBuf,
        /// Parser message.
        reason: String,
    },
    /// The file is safetensors but not an ENM, or a newer format.
    #[error(
        "{path}: ENM format version {found:?} is not supported (this build reads version \
         {supported}); re-train or convert the model"
    )]
    FormatVersion {
        /// File.
        path: PathBuf,
        /// Version found (None when absent).
        found: Option<String>,
        /// Version this build reads.
        supported: u32,
    },
    /// A metadata entry is missing or unreadable.
    #[error("{path}: metadata entry '{key}' {reason}")]
    BadMetadata {
        /// File.
        path: PathBuf,
        /// Metadata key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// A tensor is missing.
    #[error("{path}: tensor '{name}' is missing; the file is not a complete ENM model")]
    MissingTensor {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
    },
    /// A tensor has the wrong shape or dtype.
    #[error("{path}: tensor '{name}' has {found}, expected {expected}")]
    BadTensor {
        /// File.
        path: PathBuf,
        /// Tensor name.
        name: String,
        /// Expected shape/dtype.
        expected: String,
        /// Found shape/dtype.
        found: String,
    },
}
