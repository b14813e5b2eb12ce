//! The error type of this crate.

use std::path::PathBuf;

use thiserror::Error;

use crate::cdr::CdrError;

/// Everything that can go wrong reading or writing robot logs.
#[derive(Debug, Error)]
pub enum LogError {
    /// The output file (or its temporary sibling) could not be created.
    #[error(
        "cannot create output file {}: {source}; check that the directory exists and is writable",
        path.display()
    )]
    Create {
        /// Target path.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The input file could not be opened.
    #[error("cannot open {}: {source}", path.display())]
    Open {
        /// Input path.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// An I/O error while reading or writing.
    #[error("I/O error on {}: {source}", path.display())]
    Io {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The file is not an MCAP file.
    #[error("{} is not an MCAP file: {detail}", path.display())]
    NotMcap {
        /// Input path.
        path: PathBuf,
        /// What was found instead, and what to do.
        detail: String,
    },
    /// A rosbag2 directory (its `metadata.yaml` or the files it lists) cannot be used.
    #[error("{}: {detail}", path.display())]
    Rosbag2 {
        /// The bag directory or the file concerned.
        path: PathBuf,
        /// What is wrong, and what to do.
        detail: String,
    },
    /// A rosbag2 sqlite3 file (`.db3`) cannot be read.
    #[error("{}: {detail}", path.display())]
    Sqlite {
        /// The `.db3` file.
        path: PathBuf,
        /// What SQLite reported, and what to do.
        detail: String,
    },
    /// The MCAP library reported an error.
    #[error("MCAP error in {}: {source}", path.display())]
    Mcap {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: mcap::McapError,
    },
    /// The file is damaged before its first complete message.
    #[error(
        "{} is truncated or damaged and no message could be recovered: {detail}",
        path.display()
    )]
    Damaged {
        /// Input path.
        path: PathBuf,
        /// What failed.
        detail: String,
    },
    /// A chunk that was sound when the bag was opened could not be read again.
    #[error(
        "{}: the chunk at byte {offset} was readable when the file was opened but not now ({detail}); was the file changed or replaced while it was being read? Open it again",
        path.display()
    )]
    ChunkChanged {
        /// Input path.
        path: PathBuf,
        /// File offset of the chunk record.
        offset: u64,
        /// What failed.
        detail: String,
    },
    /// A topic was first written with one type and then with another.
    #[error("topic {topic} was registered with type {existing}, cannot also write {new} on it")]
    TopicTypeConflict {
        /// Topic name.
        topic: String,
        /// Type it was registered with.
        existing: String,
        /// Type of the rejected write.
        new: String,
    },
    /// A wanted topic is not in the file.
    #[error(
        "topic {wanted} not found in {}; the file has: {available}",
        path.display()
    )]
    TopicNotFound {
        /// Topic asked for.
        wanted: String,
        /// Input path.
        path: PathBuf,
        /// Topics that do exist, with their types and counts.
        available: String,
    },
    /// A topic exists but carries another message type.
    #[error("topic {topic} has type {actual}, expected {expected}")]
    WrongType {
        /// Topic name.
        topic: String,
        /// Type in the file.
        actual: String,
        /// Type the caller wanted.
        expected: String,
    },
    /// A channel uses a message encoding other than CDR.
    #[error("topic {topic} uses message encoding `{encoding}`; only `cdr` (ROS 2) is supported")]
    Encoding {
        /// Topic name.
        topic: String,
        /// Its encoding.
        encoding: String,
    },
    /// A message body could not be decoded.
    #[error("cannot decode {type_name} message on {topic} at log time {log_time_ns} ns: {source}")]
    Decode {
        /// Topic name.
        topic: String,
        /// Type decoded as.
        type_name: String,
        /// Log time of the message (ns).
        log_time_ns: u64,
        /// Underlying error.
        source: CdrError,
    },
    /// A text file (TUM) has a malformed line.
    #[error("{}:{line}: {msg}", path.display())]
    Parse {
        /// Input path (or `<input>` for readers).
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// A JSON file is malformed.
    #[error("JSON error in {}: {source}", path.display())]
    Json {
        /// File concerned.
        path: PathBuf,
        /// Underlying error.
        source: serde_json::Error,
    },
    /// A value cannot be represented in the output format.
    #[error("invalid data: {0}")]
    Invalid(String),
}
