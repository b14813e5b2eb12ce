//! The reading side of [`crate::bag`]: [`BagReader`] and its [`Messages`] iterator.
//!
//! A bag is one or more parts (storage files: MCAP in `mcap_part.rs`, rosbag2 sqlite3 in
//! `sqlite.rs`); a rosbag2 directory lists them in `metadata.yaml` (`rosbag2.rs`). The reader
//! merges the parts' topics by name and their messages by log time.

use std::cmp::{Ordering, Reverse};
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::mcap_part::{self, McapPart, describe_non_mcap, file_head};
use super::sqlite::{self, SQLITE_MAGIC, SqlitePart};
use super::{MCAP_MAGIC, RawMessage, TopicInfo, rosbag2};
use crate::error::LogError;
use crate::msg::{RosMessage, same_type_name};

/// Default limit, in bytes, on any single allocation the reader makes from a size found in a
/// file: an MCAP record, a chunk (compressed or decompressed) or the summary section. 1 GiB.
///
/// Sizes are first bounded by the bytes left in the file, so this only matters for sizes a
/// file cannot vouch for (a chunk's uncompressed size) and for records that are large but fit.
/// Raise it with [`ReadOptions::max_record_bytes`] or the environment variable
/// [`MAX_RECORD_BYTES_ENV`].
pub const MAX_RECORD_BYTES: u64 = 1 << 30;

/// Environment variable read by [`BagReader::open`] to replace [`MAX_RECORD_BYTES`]: a number
/// of bytes, e.g. `LOGIO_MAX_RECORD_BYTES=4294967296` for 4 GiB.
pub const MAX_RECORD_BYTES_ENV: &str = "LOGIO_MAX_RECORD_BYTES";

/// Limits of [`BagReader`], against damaged or hostile files.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Largest record, chunk (compressed or decompressed) or summary section the reader
    /// allocates, in bytes; default [`MAX_RECORD_BYTES`]. A chunk above it is skipped with a
    /// warning; a smaller limit never changes what a sound file reads as, only what is refused.
    pub max_record_bytes: u64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            max_record_bytes: MAX_RECORD_BYTES,
        }
    }
}

impl ReadOptions {
    /// The defaults, with [`ReadOptions::max_record_bytes`] taken from the environment
    /// variable [`MAX_RECORD_BYTES_ENV`] when it is set.
    pub fn from_env() -> Result<Self, LogError> {
        let mut o = Self::default();
        if let Some(v) = std::env::var_os(MAX_RECORD_BYTES_ENV) {
            let text = v.to_string_lossy();
            o.max_record_bytes = text.trim().parse().map_err(|_| {
                LogError::Invalid(format!(
                    "environment variable {MAX_RECORD_BYTES_ENV}={text:?} is not a number of bytes; unset it or give one such as 4294967296"
                ))
            })?;
        }
        Ok(o)
    }
}

/// How to raise the record limit, for warnings and errors.
pub(super) fn limit_note() -> String {
    format!(
        "if the file is sound and really holds records this large, raise the limit (default {MAX_RECORD_BYTES}, logio::bag::MAX_RECORD_BYTES) with the environment variable {MAX_RECORD_BYTES_ENV}=<bytes> or with ReadOptions::max_record_bytes in BagReader::open_with"
    )
}

/// Reads a ROS 2 bag: an MCAP file, a rosbag2 sqlite3 file (`.db3`), or a rosbag2 directory.
///
/// **Inputs.** A `.mcap` file; a `.db3` file (read-only; tables `topics` and `messages`, CDR
/// serialization); a rosbag2 directory with `metadata.yaml` (storage `mcap` or `sqlite3`, its
/// `relative_file_paths` read in order; a compressed bag is refused; a listed file that is
/// missing is an error naming it); or a directory without `metadata.yaml`, whose `.mcap` and
/// `.db3` files are all read in name order (with a warning when there are several). The kind
/// of each file is told by its first bytes, not its name.
///
/// **Split bags.** The files of a directory are merged: topics by name (one name with two
/// different types in two files is an error naming both files; the merged topics get channel
/// ids 1, 2, ... in name order), messages in log-time order across files, ties in file order.
/// A bag of a single file keeps that file's channels and ids.
///
/// **Checks.** Opening checks the whole of every MCAP file: every chunk is read, decompressed
/// to exactly its declared size and checked against its CRC (`uncompressed_crc`; 0 means "not
/// computed" and is not checked). Chunks are found through the summary's chunk indexes when
/// the summary is intact (its CRC matches), otherwise by reading the file from the start —
/// typically a file cut short by a crash. A `.db3` file is counted by SQLite queries; message
/// blobs longer than [`ReadOptions::max_record_bytes`] are left out with a warning. Messages
/// are then streamed from disk in log-time order.
///
/// **Damage** never fails the whole bag while something can be read: a damaged chunk is
/// skipped, unreadable bytes are stepped over to the next good chunk, a damaged file of a
/// split bag is skipped, and [`BagReader::warnings`] says what was skipped and which log-time
/// range (in seconds) was lost; [`BagReader::is_partial`] is then true. Every size read from a
/// file is bounded by the bytes that remain and by [`ReadOptions::max_record_bytes`] before
/// anything is allocated. If not even one message can be recovered, [`BagReader::open`] fails
/// ([`LogError::Damaged`], or the error of the only file).
///
/// Limits of what can be detected: a chunk written without a CRC (0) is only checked for
/// structure, and so are messages stored outside chunks (MCAP gives them no CRC of their own).
/// In a file read from the start, messages whose channel was defined only in a damaged chunk
/// cannot be typed; they are dropped with a warning. SQLite pages carry no checksum: damage
/// SQLite itself does not notice is not noticed.
pub struct BagReader {
    path: PathBuf,
    parts: Vec<Part>,
    topics: Vec<Arc<TopicInfo>>,
    /// Per part: its own channel id -> the merged channel.
    channel_maps: Vec<HashMap<u16, Arc<TopicInfo>>>,
    warnings: Vec<String>,
    partial: bool,
}

impl std::fmt::Debug for BagReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagReader")
            .field("path", &self.path)
            .field("topics", &self.topics)
            .field("warnings", &self.warnings)
            .field("partial", &self.partial)
            .finish_non_exhaustive()
    }
}

/// One storage file of a bag.
enum Part {
    Mcap(McapPart),
    Sqlite(SqlitePart),
}

impl Part {
    /// Opens `path`, telling MCAP from SQLite by the first bytes.
    fn open(path: &Path, options: ReadOptions) -> Result<Self, LogError> {
        let head = file_head(path)?;
        if head.starts_with(SQLITE_MAGIC) {
            return Ok(Part::Sqlite(SqlitePart::open(
                path,
                options.max_record_bytes,
            )?));
        }
        if !head.starts_with(MCAP_MAGIC) {
            return Err(LogError::NotMcap {
                path: path.to_path_buf(),
                detail: describe_non_mcap(&head),
            });
        }
        Ok(Part::Mcap(McapPart::open(path, options.max_record_bytes)?))
    }

    fn path(&self) -> &Path {
        match self {
            Part::Mcap(p) => &p.path,
            Part::Sqlite(p) => &p.path,
        }
    }

    fn topics(&self) -> &[Arc<TopicInfo>] {
        match self {
            Part::Mcap(p) => &p.topics,
            Part::Sqlite(p) => &p.topics,
        }
    }

    fn warnings(&self) -> &[String] {
        match self {
            Part::Mcap(p) => &p.warnings,
            Part::Sqlite(p) => &p.warnings,
        }
    }

    fn stream(&self, channels: HashMap<u16, Arc<TopicInfo>>) -> Result<PartStream, LogError> {
        Ok(match self {
            Part::Mcap(p) => PartStream::Mcap(Box::new(p.stream(channels)?)),
            Part::Sqlite(p) => PartStream::Sqlite(Box::new(p.stream(channels)?)),
        })
    }
}

/// The messages of one part, in log-time order.
enum PartStream {
    Mcap(Box<mcap_part::Stream>),
    Sqlite(Box<sqlite::Stream>),
}

impl Iterator for PartStream {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            PartStream::Mcap(s) => s.next(),
            PartStream::Sqlite(s) => s.next(),
        }
    }
}

/// The storage files of the input `path` and the warnings about how they were found.
fn input_files(path: &Path) -> Result<(Vec<PathBuf>, Vec<String>), LogError> {
    if path.is_dir() {
        let found = rosbag2::bag_files(path)?;
        return Ok((found.files, found.warnings));
    }
    Ok((vec![path.to_path_buf()], Vec::new()))
}

/// Opens every file; with several, a damaged one (not a missing one) is skipped with a
/// warning. Fails if none is left.
fn open_parts(
    input: &Path,
    files: &[PathBuf],
    options: ReadOptions,
    warnings: &mut Vec<String>,
) -> Result<(Vec<Part>, bool), LogError> {
    if let [only] = files {
        return Ok((vec![Part::open(only, options)?], false));
    }
    let mut parts = Vec::new();
    let mut skipped = Vec::new();
    for f in files {
        match Part::open(f, options) {
            Ok(p) => parts.push(p),
            Err(e @ LogError::Open { .. }) => return Err(e),
            Err(e) => {
                warnings.push(format!("skipped a damaged file of the bag: {e}"));
                skipped.push(e.to_string());
            }
        }
    }
    let total: usize = parts.iter().map(|p| p.topics().len()).sum();
    if parts.is_empty() || (total == 0 && !skipped.is_empty()) {
        return Err(LogError::Damaged {
            path: input.to_path_buf(),
            detail: skipped.join("; "),
        });
    }
    Ok((parts, !skipped.is_empty()))
}

/// The merged topics of several parts and, per part, its channel id -> merged channel.
type Merged = (Vec<Arc<TopicInfo>>, Vec<HashMap<u16, Arc<TopicInfo>>>);

/// Merges topics by name (see [`BagReader`]); a single part keeps its own channels.
fn merge_topics(input: &Path, parts: &[Part]) -> Result<Merged, LogError> {
    if let [only] = parts {
        let map = only
            .topics()
            .iter()
            .map(|t| (t.channel_id, t.clone()))
            .collect();
        return Ok((only.topics().to_vec(), vec![map]));
    }
    let mut by_name: BTreeMap<&str, (TopicInfo, &Path)> = BTreeMap::new();
    for part in parts {
        for t in part.topics() {
            merge_one(input, &mut by_name, t, part.path())?;
        }
    }
    if by_name.len() > usize::from(u16::MAX) {
        return Err(LogError::Rosbag2 {
            path: input.to_path_buf(),
            detail: format!("the bag has more than {} topics", u16::MAX),
        });
    }
    let topics: Vec<Arc<TopicInfo>> = by_name
        .into_values()
        .zip(1u16..)
        .map(|((mut t, _), id)| {
            t.channel_id = id;
            Arc::new(t)
        })
        .collect();
    let maps = parts
        .iter()
        .map(|part| {
            let find = |name: &str| topics.iter().find(|t| t.topic == name).cloned();
            part.topics()
                .iter()
                .filter_map(|t| find(&t.topic).map(|m| (t.channel_id, m)))
                .collect()
        })
        .collect();
    Ok((topics, maps))
}

fn merge_one<'a>(
    input: &Path,
    by_name: &mut BTreeMap<&'a str, (TopicInfo, &'a Path)>,
    t: &'a TopicInfo,
    file: &'a Path,
) -> Result<(), LogError> {
    let Some((seen, first_file)) = by_name.get_mut(t.topic.as_str()) else {
        by_name.insert(&t.topic, ((*t).clone(), file));
        return Ok(());
    };
    let both_typed = !seen.type_name.is_empty() && !t.type_name.is_empty();
    if both_typed && !same_type_name(&seen.type_name, &t.type_name) {
        return Err(LogError::Rosbag2 {
            path: input.to_path_buf(),
            detail: format!(
                "topic {} has type {} in {} but {} in {}; the files do not belong to one bag",
                t.topic,
                seen.type_name,
                first_file.display(),
                t.type_name,
                file.display()
            ),
        });
    }
    if seen.type_name.is_empty() {
        seen.type_name.clone_from(&t.type_name);
    }
    if seen.schema_data.is_empty() {
        seen.schema_encoding.clone_from(&t.schema_encoding);
        seen.schema_data.clone_from(&t.schema_data);
    }
    seen.message_count += t.message_count;
    Ok(())
}

impl BagReader {
    /// Opens a bag: a `.mcap` or `.db3` file or a rosbag2 directory (see [`BagReader`]).
    /// Limits are [`ReadOptions::from_env`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self, LogError> {
        Self::open_with(path, ReadOptions::from_env()?)
    }

    /// Like [`BagReader::open`] with explicit limits.
    pub fn open_with(path: impl AsRef<Path>, options: ReadOptions) -> Result<Self, LogError> {
        let input = path.as_ref();
        let (files, mut warnings) = input_files(input)?;
        let (parts, skipped) = open_parts(input, &files, options, &mut warnings)?;
        let (topics, channel_maps) = merge_topics(input, &parts)?;
        let damaged = skipped || parts.iter().any(|p| !p.warnings().is_empty());
        warnings.extend(parts.iter().flat_map(|p| p.warnings().iter().cloned()));
        // one file: its own name, as errors and warnings give it; several: the directory
        let path = match parts.as_slice() {
            [only] => only.path().to_path_buf(),
            _ => input.to_path_buf(),
        };
        Ok(Self {
            path,
            parts,
            topics,
            channel_maps,
            partial: damaged,
            warnings,
        })
    }

    /// Path of the file read; for a bag of several files, the directory given.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// All channels, sorted by topic name.
    pub fn topics(&self) -> &[Arc<TopicInfo>] {
        &self.topics
    }

    /// The first channel named `topic`, if any.
    pub fn topic(&self, topic: &str) -> Option<&TopicInfo> {
        self.topics.iter().find(|t| t.topic == topic).map(|t| &**t)
    }

    /// Total number of readable messages.
    pub fn message_count(&self) -> u64 {
        self.topics.iter().map(|t| t.message_count).sum()
    }

    /// True if a file is truncated or damaged (or a damaged file of a split bag was skipped): some of it could not be read and messages
    /// may be missing. [`BagReader::warnings`] says what was skipped and which time ranges
    /// were lost.
    pub fn is_partial(&self) -> bool {
        self.partial
    }

    /// Problems met while opening, each naming the file (empty for a sound file).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// A human-readable list of the topics, one per line: name, type, message count.
    pub fn describe_topics(&self) -> String {
        if self.topics.is_empty() {
            return "(no topics)".to_string();
        }
        self.topics
            .iter()
            .map(|t| {
                format!(
                    "  {}  [{}]  {} message(s)",
                    t.topic,
                    if t.type_name.is_empty() {
                        "no schema"
                    } else {
                        &t.type_name
                    },
                    t.message_count
                )
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// Returns the channel `topic`, or an error listing the topics that do exist. With
    /// `expected_type` (e.g. `Some("sensor_msgs/msg/LaserScan")`) the type is checked too.
    pub fn require_topic(
        &self,
        topic: &str,
        expected_type: Option<&str>,
    ) -> Result<&TopicInfo, LogError> {
        let Some(info) = self.topic(topic) else {
            return Err(LogError::TopicNotFound {
                wanted: topic.to_string(),
                path: self.path.clone(),
                available: format!("\n{}", self.describe_topics()),
            });
        };
        if let Some(expected) = expected_type
            && !same_type_name(&info.type_name, expected)
        {
            return Err(LogError::WrongType {
                topic: topic.to_string(),
                actual: info.type_name.clone(),
                expected: expected.to_string(),
            });
        }
        Ok(info)
    }

    /// All messages in log-time order (ties in file order).
    pub fn messages(&self) -> Result<Messages, LogError> {
        self.messages_filtered(None)
    }

    /// Messages on the given topics, in log-time order. Unknown topic names are an error that
    /// lists the existing topics.
    pub fn messages_on(&self, topics: &[&str]) -> Result<Messages, LogError> {
        for t in topics {
            self.require_topic(t, None)?;
        }
        self.messages_filtered(Some(topics))
    }

    fn messages_filtered(&self, topics: Option<&[&str]>) -> Result<Messages, LogError> {
        let wanted = |t: &TopicInfo| topics.is_none_or(|ts| ts.contains(&t.topic.as_str()));
        let mut streams = Vec::new();
        for (part, map) in self.parts.iter().zip(&self.channel_maps) {
            let channels: HashMap<u16, Arc<TopicInfo>> = map
                .iter()
                .filter(|(_, t)| wanted(t))
                .map(|(&id, t)| (id, t.clone()))
                .collect();
            if !channels.is_empty() {
                streams.push(part.stream(channels)?);
            }
        }
        Ok(Messages {
            streams,
            heads: BinaryHeap::new(),
            started: false,
            refill: None,
            done: false,
        })
    }

    /// Reads and decodes every message on `topic` as `M`: `(log_time_ns, message)` pairs in
    /// log-time order. Errors name the topic and list the existing ones if it is missing.
    pub fn read_topic<M: RosMessage>(&self, topic: &str) -> Result<Vec<(u64, M)>, LogError> {
        self.require_topic(topic, Some(M::TYPE_NAME))?;
        let mut out = Vec::new();
        for m in self.messages_on(&[topic])? {
            let m = m?;
            out.push((m.log_time_ns, m.decode::<M>()?));
        }
        Ok(out)
    }
}

/// The next message of one part, ordered by (log time, part index): log-time order, ties in
/// file order.
struct Head {
    key: (u64, usize),
    msg: RawMessage,
}

impl PartialEq for Head {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}

impl Eq for Head {}

impl PartialOrd for Head {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Head {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key.cmp(&other.key)
    }
}

/// Iterator over a bag's messages in log-time order (ties in file order, and between files
/// of a split bag in the order of the files). Stops after the first error.
pub struct Messages {
    streams: Vec<PartStream>,
    heads: BinaryHeap<Reverse<Head>>,
    started: bool,
    /// The part whose message was given out last: its next one is queued before the next
    /// message is given out (so a message always comes before the error that follows it).
    refill: Option<usize>,
    done: bool,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("done", &self.done)
            .finish_non_exhaustive()
    }
}

impl Messages {
    /// Queues the next message of part `i`.
    fn pull(&mut self, i: usize) -> Result<(), LogError> {
        if let Some(m) = self.streams[i].next() {
            let msg = m?;
            self.heads.push(Reverse(Head {
                key: (msg.log_time_ns, i),
                msg,
            }));
        }
        Ok(())
    }

    fn step(&mut self) -> Result<Option<RawMessage>, LogError> {
        if !self.started {
            self.started = true;
            for i in 0..self.streams.len() {
                self.pull(i)?;
            }
        }
        if let Some(i) = self.refill.take() {
            self.pull(i)?;
        }
        let Some(Reverse(head)) = self.heads.pop() else {
            return Ok(None);
        };
        self.refill = Some(head.key.1);
        Ok(Some(head.msg))
    }
}

impl Iterator for Messages {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let r = self.step().transpose();
        if !matches!(r, Some(Ok(_))) {
            self.done = true;
        }
        r
    }
}
