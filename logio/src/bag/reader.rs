//! The reading side of [`crate::bag`]: [`BagReader`] and its [`Messages`] iterator.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, HashMap, VecDeque};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::records::{self, op};
use super::scan::{self, ChunkRef, LooseMessage};
use super::{MCAP_MAGIC, RawMessage, TopicInfo};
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
fn limit_note() -> String {
    format!(
        "if the file is sound and really holds records this large, raise the limit (default {MAX_RECORD_BYTES}, logio::bag::MAX_RECORD_BYTES) with the environment variable {MAX_RECORD_BYTES_ENV}=<bytes> or with ReadOptions::max_record_bytes in BagReader::open_with"
    )
}

/// Reads a ROS 2 MCAP bag.
///
/// Opening checks the whole file: every chunk is read, decompressed to exactly its declared
/// size and checked against its CRC (`uncompressed_crc`; 0 means "not computed" and is not
/// checked). Chunks are found through the summary's chunk indexes when the summary is intact
/// (its CRC matches), otherwise by reading the file from the start — typically a file cut short
/// by a crash. Messages are then streamed from disk, chunk by chunk, in log-time order.
///
/// Damage never fails the whole file while something can be read: a damaged chunk is skipped,
/// unreadable bytes are stepped over to the next good chunk, and [`BagReader::warnings`] says
/// what was skipped and which log-time range (in seconds) was lost; [`BagReader::is_partial`]
/// is then true. Every size read from the file is bounded by the bytes that remain and by
/// [`ReadOptions::max_record_bytes`] before anything is allocated. If not even one message can
/// be recovered, [`BagReader::open`] fails with [`LogError::Damaged`].
///
/// Limits of what can be detected: a chunk written without a CRC (0) is only checked for
/// structure, and so are messages stored outside chunks (MCAP gives them no CRC of their own).
/// In a file read from the start, messages whose channel was defined only in a damaged chunk
/// cannot be typed; they are dropped with a warning.
pub struct BagReader {
    path: PathBuf,
    topics: Vec<Arc<TopicInfo>>,
    by_id: HashMap<u16, Arc<TopicInfo>>,
    /// Good chunks, sorted by (earliest log time, offset).
    chunks: Arc<[ChunkRef]>,
    loose: Vec<LooseMessage>,
    file_len: u64,
    options: ReadOptions,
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

fn describe_non_mcap(head: &[u8]) -> String {
    if head.is_empty() {
        "the file is empty".to_string()
    } else if head.starts_with(b"SQLite format 3") {
        "it is a SQLite database (a rosbag2 .db3 bag?); convert it with `ros2 bag convert` to the mcap storage".to_string()
    } else if head.starts_with(b"#ROSBAG") {
        "it is a ROS 1 bag; convert it to ROS 2 MCAP first (e.g. with the `rosbags-convert` tool)"
            .to_string()
    } else if head.len() < MCAP_MAGIC.len() && MCAP_MAGIC.starts_with(head) {
        format!("the file is only {} byte(s) long", head.len())
    } else {
        let shown: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
        format!(
            "it starts with bytes {} instead of the MCAP magic 89 4d 43 41 50 30 0d 0a",
            shown.join(" ")
        )
    }
}

impl BagReader {
    /// Opens a bag. `path` may also be a rosbag2 directory holding exactly one `.mcap` file.
    /// Limits are [`ReadOptions::from_env`].
    pub fn open(path: impl AsRef<Path>) -> Result<Self, LogError> {
        Self::open_with(path, ReadOptions::from_env()?)
    }

    /// Like [`BagReader::open`] with explicit limits.
    pub fn open_with(path: impl AsRef<Path>, options: ReadOptions) -> Result<Self, LogError> {
        let mut path = path.as_ref().to_path_buf();
        if path.is_dir() {
            path = Self::single_mcap_in(&path)?;
        }
        let io_err = |source| LogError::Io {
            path: path.clone(),
            source,
        };
        let mut file = File::open(&path).map_err(|source| LogError::Open {
            path: path.clone(),
            source,
        })?;
        let mut head = Vec::with_capacity(16);
        (&mut file)
            .take(16)
            .read_to_end(&mut head)
            .map_err(io_err)?;
        if !head.starts_with(MCAP_MAGIC) {
            return Err(LogError::NotMcap {
                path,
                detail: describe_non_mcap(&head),
            });
        }
        let file_len = file.metadata().map_err(io_err)?.len();
        let layout = scan::scan(
            &path,
            &mut file,
            file_len,
            options.max_record_bytes,
            &limit_note,
        )?;
        let total: u64 = layout.counts.values().sum();
        if total == 0 && !layout.problems.is_empty() {
            return Err(LogError::Damaged {
                path,
                detail: layout.problems.join("; "),
            });
        }
        let warnings: Vec<String> = layout
            .problems
            .iter()
            .map(|p| format!("{}: {p}", path.display()))
            .collect();
        let mut topics: Vec<Arc<TopicInfo>> = layout
            .channels
            .values()
            .map(|ch| {
                let schema = layout.schemas.get(&ch.schema_id);
                Arc::new(TopicInfo {
                    channel_id: ch.id,
                    topic: ch.topic.clone(),
                    type_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
                    message_encoding: ch.message_encoding.clone(),
                    schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
                    schema_data: schema.map(|s| s.data.clone()).unwrap_or_default(),
                    metadata: ch.metadata.clone(),
                    message_count: layout.counts.get(&ch.id).copied().unwrap_or(0),
                })
            })
            .collect();
        topics.sort_by(|a, b| (&a.topic, a.channel_id).cmp(&(&b.topic, b.channel_id)));
        let by_id = topics.iter().map(|t| (t.channel_id, t.clone())).collect();
        let mut chunks = layout.chunks;
        chunks.sort_by_key(|c| (c.min_log, c.offset));
        Ok(Self {
            path,
            topics,
            by_id,
            chunks: chunks.into(),
            loose: layout.loose,
            file_len,
            options,
            partial: !warnings.is_empty(),
            warnings,
        })
    }

    fn single_mcap_in(dir: &Path) -> Result<PathBuf, LogError> {
        let entries = std::fs::read_dir(dir).map_err(|source| LogError::Open {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut found: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap"))
            .collect();
        found.sort();
        match found.len() {
            1 => Ok(found.remove(0)),
            0 => Err(LogError::NotMcap {
                path: dir.to_path_buf(),
                detail: "it is a directory without any .mcap file".to_string(),
            }),
            _ => Err(LogError::NotMcap {
                path: dir.to_path_buf(),
                detail: format!(
                    "it is a directory with {} .mcap files; pass one of them",
                    found.len()
                ),
            }),
        }
    }

    /// Path of the file read.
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

    /// True if the file is truncated or damaged: some of it could not be read and messages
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
        let channels: HashMap<u16, Arc<TopicInfo>> = self
            .by_id
            .iter()
            .filter(|(_, t)| topics.is_none_or(|ts| ts.contains(&t.topic.as_str())))
            .map(|(&id, t)| (id, t.clone()))
            .collect();
        let todo: VecDeque<usize> = (0..self.chunks.len())
            .filter(|&i| {
                self.chunks[i]
                    .channels
                    .iter()
                    .any(|id| channels.contains_key(id))
            })
            .collect();
        let mut heap = BinaryHeap::new();
        for m in &self.loose {
            if let Some(channel) = channels.get(&m.channel_id) {
                heap.push(Reverse(Queued {
                    key: (m.log_time, m.offset, 0),
                    msg: RawMessage {
                        channel: channel.clone(),
                        log_time_ns: m.log_time,
                        publish_time_ns: m.publish_time,
                        sequence: m.sequence,
                        data: m.data.clone(),
                    },
                }));
            }
        }
        // the file is opened only if a chunk must be read
        let file = if todo.is_empty() {
            None
        } else {
            Some(File::open(&self.path).map_err(|source| LogError::Open {
                path: self.path.clone(),
                source,
            })?)
        };
        Ok(Messages {
            inner: Some(Box::new(Stream {
                path: self.path.clone(),
                file,
                file_len: self.file_len,
                limit: self.options.max_record_bytes,
                channels,
                chunks: self.chunks.clone(),
                todo,
                heap,
            })),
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

/// A message waiting in the merge, ordered by (log time, file offset of its chunk or record,
/// index in the chunk): log-time order, ties in file order.
struct Queued {
    key: (u64, u64, u32),
    msg: RawMessage,
}

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}

impl Eq for Queued {}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        self.key.cmp(&other.key)
    }
}

struct Stream {
    path: PathBuf,
    file: Option<File>,
    file_len: u64,
    limit: u64,
    /// Selected channels.
    channels: HashMap<u16, Arc<TopicInfo>>,
    chunks: Arc<[ChunkRef]>,
    /// Chunks still to read (indexes into `chunks`), by earliest log time.
    todo: VecDeque<usize>,
    heap: BinaryHeap<Reverse<Queued>>,
}

impl Stream {
    /// Reads chunk `ci` and queues its selected messages.
    fn load(&mut self, ci: usize) -> Result<(), LogError> {
        let offset = self.chunks[ci].offset;
        let changed = |detail: String| LogError::ChunkChanged {
            path: self.path.clone(),
            offset,
            detail,
        };
        let file = self
            .file
            .as_mut()
            .expect("the file is opened when there are chunks to read");
        let chunk = match records::load_chunk(file, self.file_len, offset, self.limit, &limit_note)
        {
            Ok(c) => c,
            Err(f) if f.io => {
                return Err(LogError::Io {
                    path: self.path.clone(),
                    source: std::io::Error::other(f.reason),
                });
            }
            Err(f) => return Err(changed(f.reason)),
        };
        let mut index = 0u32;
        for rec in records::split_records(&chunk.records, "chunk") {
            let rec = rec.map_err(changed)?;
            if rec.opcode != op::MESSAGE {
                continue;
            }
            let m = records::parse_message(rec.body).map_err(changed)?;
            index += 1;
            let Some(channel) = self.channels.get(&m.channel_id) else {
                continue;
            };
            self.heap.push(Reverse(Queued {
                key: (m.log_time, offset, index),
                msg: RawMessage {
                    channel: channel.clone(),
                    log_time_ns: m.log_time,
                    publish_time_ns: m.publish_time,
                    sequence: m.sequence,
                    data: m.data.to_vec(),
                },
            }));
        }
        Ok(())
    }
}

/// Iterator over a bag's messages in log-time order (ties in file order). Stops after the
/// first error.
pub struct Messages {
    inner: Option<Box<Stream>>,
}

impl std::fmt::Debug for Messages {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("done", &self.inner.is_none())
            .finish_non_exhaustive()
    }
}

impl Iterator for Messages {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        let s = self.inner.as_mut()?;
        loop {
            // a chunk must be read before the queue's head can be given out if it may hold an
            // earlier (or equally early, earlier in the file) message
            let head_time = s.heap.peek().map(|Reverse(q)| q.key.0);
            if let Some(&ci) = s.todo.front()
                && head_time.is_none_or(|t| s.chunks[ci].min_log <= t)
            {
                s.todo.pop_front();
                if let Err(e) = s.load(ci) {
                    self.inner = None;
                    return Some(Err(e));
                }
                continue;
            }
            return match s.heap.pop() {
                Some(Reverse(q)) => Some(Ok(q.msg)),
                None => {
                    self.inner = None;
                    None
                }
            };
        }
    }
}
