//! rosbag2 directories: `metadata.yaml` (read to find the storage files, written by
//! [`super::BagWriter`] for a directory output).
//!
//! Reading: `rosbag2_bagfile_information.storage_identifier` must be `mcap` or `sqlite3` (or
//! absent), the files are `relative_file_paths` in order, and a compressed bag
//! (`compression_mode` other than empty or `none`) is refused. A directory without
//! `metadata.yaml`, or whose metadata lists no file, is read as every `.mcap` and `.db3` file
//! in it, in name order (with a warning when there are several, or when the list is empty).
//! What each file holds is told by its first bytes, whatever the storage identifier says.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::LogError;

/// Name of the metadata file of a rosbag2 directory.
pub const METADATA_FILE: &str = "metadata.yaml";

/// Largest `metadata.yaml` read, bytes (a real one is a few kB per topic).
pub const MAX_METADATA_BYTES: u64 = 4 << 20;

/// Deepest nesting of `[`/`{` in `metadata.yaml` (checked before parsing).
const MAX_METADATA_DEPTH: usize = 16;

/// Most storage files one bag may list.
const MAX_FILES: usize = 100_000;

#[derive(Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Information,
}

#[derive(Deserialize)]
struct Information {
    #[serde(default)]
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_mode: String,
    #[serde(default)]
    compression_format: String,
}

/// The storage files of a bag directory, in reading order, and what was odd about it.
pub(super) struct BagFiles {
    pub files: Vec<PathBuf>,
    pub warnings: Vec<String>,
}

fn error(path: &Path, detail: impl Into<String>) -> LogError {
    LogError::Rosbag2 {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

/// True if the file name ends in `.mcap` or `.db3`.
pub(super) fn is_storage_file(path: &Path) -> bool {
    path.extension().is_some_and(|x| x == "mcap" || x == "db3")
}

/// The files to read for the directory `dir`.
pub(super) fn bag_files(dir: &Path) -> Result<BagFiles, LogError> {
    let meta = dir.join(METADATA_FILE);
    if meta.is_file() {
        return files_from_metadata(dir, &meta);
    }
    if meta.exists() {
        // a directory, FIFO or device: never opened (a FIFO would block)
        return Err(error(
            &meta,
            "it is not a regular file, so it cannot be rosbag2 metadata",
        ));
    }
    let files = storage_files_in(dir)?;
    let mut warnings = Vec::new();
    if files.len() > 1 {
        warnings.push(format!(
            "{}: no {METADATA_FILE}; read its {} .mcap/.db3 files in name order",
            dir.display(),
            files.len()
        ));
    }
    Ok(BagFiles { files, warnings })
}

fn storage_files_in(dir: &Path) -> Result<Vec<PathBuf>, LogError> {
    let entries = std::fs::read_dir(dir).map_err(|source| LogError::Open {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_storage_file(p) && p.is_file())
        .take(MAX_FILES + 1)
        .collect();
    if files.len() > MAX_FILES {
        return Err(error(
            dir,
            format!("more than {MAX_FILES} .mcap/.db3 files"),
        ));
    }
    if files.is_empty() {
        return Err(LogError::NotMcap {
            path: dir.to_path_buf(),
            detail: format!(
                "it is a directory without {METADATA_FILE} and without any .mcap or .db3 file"
            ),
        });
    }
    files.sort();
    Ok(files)
}

fn read_metadata_text(meta: &Path) -> Result<String, LogError> {
    use std::io::Read;
    let file = std::fs::File::open(meta).map_err(|source| LogError::Open {
        path: meta.to_path_buf(),
        source,
    })?;
    let mut bytes = Vec::new();
    file.take(MAX_METADATA_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|source| LogError::Io {
            path: meta.to_path_buf(),
            source,
        })?;
    if bytes.len() as u64 > MAX_METADATA_BYTES {
        return Err(error(
            meta,
            format!(
                "it is larger than the limit of {MAX_METADATA_BYTES} bytes for a rosbag2 \
                 metadata file (logio::bag::MAX_METADATA_BYTES); check that this is the right file"
            ),
        ));
    }
    String::from_utf8(bytes).map_err(|_| error(meta, "it is not UTF-8 text"))
}

/// Deepest nesting of flow collections, ignoring quoted text roughly (enough to stop the
/// parser from spending minutes on a hostile file).
fn flow_depth(text: &str) -> usize {
    let (mut depth, mut deepest, mut quote) = (0usize, 0usize, None::<char>);
    for c in text.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), _) => {}
            (None, '"' | '\'') => quote = Some(c),
            (None, '[' | '{') => {
                depth += 1;
                deepest = deepest.max(depth);
            }
            (None, ']' | '}') => depth = depth.saturating_sub(1),
            (None, '\n') => quote = None,
            _ => {}
        }
    }
    deepest
}

fn parse_metadata(meta: &Path) -> Result<Information, LogError> {
    let text = read_metadata_text(meta)?;
    if flow_depth(&text) > MAX_METADATA_DEPTH {
        return Err(error(
            meta,
            format!(
                "brackets nest deeper than {MAX_METADATA_DEPTH} levels; it is not rosbag2 metadata"
            ),
        ));
    }
    let parsed: MetadataFile = serde_yaml_ng::from_str(&text).map_err(|e| {
        error(
            meta,
            format!("not valid rosbag2 metadata ({e}); expected rosbag2_bagfile_information with storage_identifier and relative_file_paths"),
        )
    })?;
    Ok(parsed.rosbag2_bagfile_information)
}

fn check_information(meta: &Path, info: &Information) -> Result<(), LogError> {
    if !matches!(info.storage_identifier.as_str(), "mcap" | "sqlite3" | "") {
        return Err(error(
            meta,
            format!(
                "storage_identifier `{}` is not supported; only `mcap` and `sqlite3` bags can be read (convert it with `ros2 bag convert`)",
                info.storage_identifier
            ),
        ));
    }
    let mode = info.compression_mode.to_ascii_lowercase();
    if !(mode.is_empty() || mode == "none") {
        return Err(error(
            meta,
            format!(
                "the bag is compressed (compression_mode `{}`, compression_format `{}`), which is not supported; write an uncompressed copy with `ros2 bag convert` (MCAP's own chunk compression is fine)",
                info.compression_mode, info.compression_format
            ),
        ));
    }
    if info.relative_file_paths.len() > MAX_FILES {
        return Err(error(
            meta,
            format!("relative_file_paths lists more than {MAX_FILES} files"),
        ));
    }
    Ok(())
}

/// A listed file: relative to the directory; older rosbag2 versions also wrote the bag
/// directory's own name in front, so a missing path is retried with its file name alone.
/// The file `listed` in `metadata.yaml`, inside `dir`. A path that would leave the
/// directory (absolute, or through `..`) is only looked up by its file name inside it.
fn locate(dir: &Path, meta: &Path, listed: &str) -> Result<PathBuf, LogError> {
    let inside = Path::new(listed)
        .components()
        .all(|c| matches!(c, Component::Normal(_) | Component::CurDir));
    let direct = dir.join(listed);
    if inside && direct.is_file() {
        return Ok(direct);
    }
    if let Some(name) = Path::new(listed).file_name() {
        let by_name = dir.join(name);
        if by_name.is_file() {
            return Ok(by_name);
        }
    }
    Err(error(
        meta,
        format!(
            "it lists the file {listed}, but {} does not exist (or is not a file); the bag is incomplete",
            direct.display()
        ),
    ))
}

/// A bag lists each of its files once; a file listed again (by any name) would be read
/// twice, its messages doubled.
fn refuse_repeated_files(meta: &Path, files: &[PathBuf]) -> Result<(), LogError> {
    let mut seen: HashMap<PathBuf, usize> = HashMap::with_capacity(files.len());
    for (k, f) in files.iter().enumerate() {
        let key = std::fs::canonicalize(f).unwrap_or_else(|_| f.clone());
        if let Some(first) = seen.insert(key, k) {
            return Err(error(
                meta,
                format!(
                    "relative_file_paths lists {} twice (entries {} and {}); a rosbag2 bag \
                     lists each file once",
                    f.display(),
                    first + 1,
                    k + 1
                ),
            ));
        }
    }
    Ok(())
}

fn files_from_metadata(dir: &Path, meta: &Path) -> Result<BagFiles, LogError> {
    let info = parse_metadata(meta)?;
    check_information(meta, &info)?;
    if info.relative_file_paths.is_empty() {
        let files = storage_files_in(dir)?;
        let warnings = vec![format!(
            "{}: relative_file_paths lists no file; read the {} .mcap/.db3 file(s) of the directory in name order",
            meta.display(),
            files.len()
        )];
        return Ok(BagFiles { files, warnings });
    }
    let files = info
        .relative_file_paths
        .iter()
        .map(|p| locate(dir, meta, p))
        .collect::<Result<Vec<_>, _>>()?;
    refuse_repeated_files(meta, &files)?;
    Ok(BagFiles {
        files,
        warnings: Vec::new(),
    })
}

// ------------------------------------------------------------------------------ writing

/// What [`super::BagWriter`] recorded on one topic, for `metadata.yaml`.
#[derive(Debug, Clone)]
pub(super) struct WrittenTopic {
    pub name: String,
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: String,
    pub message_count: u64,
}

#[derive(Serialize)]
struct OutMetadata {
    rosbag2_bagfile_information: OutInformation,
}

#[derive(Serialize)]
struct Nanoseconds {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct SinceEpoch {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct OutTopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    serialization_format: String,
    offered_qos_profiles: String,
}

#[derive(Serialize)]
struct OutTopic {
    topic_metadata: OutTopicMetadata,
    message_count: u64,
}

#[derive(Serialize)]
struct OutFile {
    path: String,
    starting_time: SinceEpoch,
    duration: Nanoseconds,
    message_count: u64,
}

#[derive(Serialize)]
struct OutInformation {
    version: u32,
    storage_identifier: &'static str,
    duration: Nanoseconds,
    starting_time: SinceEpoch,
    message_count: u64,
    topics_with_message_count: Vec<OutTopic>,
    compression_format: &'static str,
    compression_mode: &'static str,
    relative_file_paths: Vec<String>,
    files: Vec<OutFile>,
}

/// The `metadata.yaml` text (rosbag2 metadata version 5) of a bag of one MCAP file
/// `file_name` holding `topics`, with log times from `start_ns` to `end_ns` (nanoseconds;
/// both 0 for an empty bag).
pub(super) fn metadata_yaml(
    file_name: &str,
    topics: &[WrittenTopic],
    start_ns: u64,
    end_ns: u64,
) -> Result<String, LogError> {
    let message_count = topics.iter().map(|t| t.message_count).sum();
    let duration = end_ns.saturating_sub(start_ns);
    let info = OutInformation {
        version: 5,
        storage_identifier: "mcap",
        duration: Nanoseconds {
            nanoseconds: duration,
        },
        starting_time: SinceEpoch {
            nanoseconds_since_epoch: start_ns,
        },
        message_count,
        topics_with_message_count: topics
            .iter()
            .map(|t| OutTopic {
                topic_metadata: OutTopicMetadata {
                    name: t.name.clone(),
                    type_name: t.type_name.clone(),
                    serialization_format: t.serialization_format.clone(),
                    offered_qos_profiles: t.offered_qos_profiles.clone(),
                },
                message_count: t.message_count,
            })
            .collect(),
        compression_format: "",
        compression_mode: "",
        relative_file_paths: vec![file_name.to_string()],
        files: vec![OutFile {
            path: file_name.to_string(),
            starting_time: SinceEpoch {
                nanoseconds_since_epoch: start_ns,
            },
            duration: Nanoseconds {
                nanoseconds: duration,
            },
            message_count,
        }],
    };
    serde_yaml_ng::to_string(&OutMetadata {
        rosbag2_bagfile_information: info,
    })
    .map_err(|e| LogError::Invalid(format!("cannot write rosbag2 metadata: {e}")))
}

/// True if `dir` looks like a rosbag2 bag that a new one may replace: it holds
/// `metadata.yaml` and nothing but regular `.mcap`/`.db3` files besides.
pub fn is_replaceable_bag_dir(dir: &Path) -> bool {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return false;
    };
    let mut has_metadata = false;
    for e in entries {
        let Ok(e) = e else { return false };
        let Ok(kind) = e.file_type() else {
            return false;
        };
        let path = e.path();
        let is_meta = e.file_name() == METADATA_FILE;
        if !kind.is_file() || !(is_meta || is_storage_file(&path)) {
            return false;
        }
        has_metadata |= is_meta;
    }
    has_metadata
}
