//! ROS 2 bags in MCAP: a safe, deterministic writer and a tolerant reader.
//!
//! Files use profile `ros2`, schema encoding `ros2msg` (full `.msg` text with dependencies,
//! as rosbag2 writes it) and message encoding `cdr`, so `ros2 bag play`, Foxglove and the
//! `mcap` tools read them.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::sans_io::indexed_reader::{IndexedReadEvent, IndexedReader, IndexedReaderOptions};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use mcap::{Compression, Summary, WriteOptions};

use crate::cdr::CdrWriter;
use crate::error::LogError;
use crate::msg::{RosMessage, same_type_name};

/// The 8 bytes every MCAP file starts (and ends) with.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Library string written into the MCAP header.
pub const LIBRARY: &str = concat!("enmbench-logio ", env!("CARGO_PKG_VERSION"));

/// Quality-of-service a topic was "offered" with, recorded in the channel metadata
/// (`offered_qos_profiles`, rosbag2's key) so `ros2 bag play` republishes it the same way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Qos {
    /// Reliable, volatile, keep last 10: ordinary sensor and state topics.
    Reliable,
    /// Reliable, transient-local, keep last 1: latched topics such as `/tf_static` and `/map`,
    /// which late subscribers must still receive.
    Latched,
}

impl Qos {
    /// The default for a topic name: [`Qos::Latched`] for `/tf_static` and `/map`,
    /// [`Qos::Reliable`] otherwise.
    pub fn default_for_topic(topic: &str) -> Self {
        match topic {
            "/tf_static" | "/map" => Qos::Latched,
            _ => Qos::Reliable,
        }
    }

    /// The rosbag2 YAML text for this profile (integer enums, the form Humble writes).
    pub fn rosbag2_yaml(self) -> String {
        let (depth, durability) = match self {
            Qos::Reliable => (10, 2),
            Qos::Latched => (1, 1),
        };
        let inf = "    sec: 2147483647\n    nsec: 4294967295\n";
        format!(
            "- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n  deadline:\n{inf}  lifespan:\n{inf}  liveliness: 1\n  liveliness_lease_duration:\n{inf}  avoid_ros_namespace_conventions: false\n"
        )
    }
}

struct WriterChannel {
    id: u16,
    type_name: String,
    sequence: u32,
}

/// Writes a ROS 2 MCAP file: chunked, zstd-compressed, with a summary and indexes so readers
/// can seek.
///
/// Safety: data goes to a temporary file next to the target, which is renamed over the target
/// only by [`BagWriter::finish`]. A failure, a panic or a crash before that leaves the target
/// untouched (an existing file keeps its old content) and the temporary file is removed when
/// the writer is dropped.
///
/// Determinism: the file holds no wall-clock time; the same calls give identical bytes
/// (compression runs single-threaded for that reason).
pub struct BagWriter {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    path: PathBuf,
    tmp_path: PathBuf,
    channels: HashMap<String, WriterChannel>,
    scratch: CdrWriter,
    message_count: u64,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("tmp_path", &self.tmp_path)
            .field("message_count", &self.message_count)
            .finish_non_exhaustive()
    }
}

fn tmp_path_for(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out.mcap".to_string());
    let tmp_name = format!(".{name}.{}.tmp", std::process::id());
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(tmp_name),
        _ => PathBuf::from(tmp_name),
    }
}

/// Chunk compression of a bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BagCompression {
    /// No compression (largest files, fastest).
    None,
    /// zstd at the given level (1 = fastest; 3 = zstd's default).
    Zstd(u32),
}

/// Options for [`BagWriter::create_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BagOptions {
    /// Chunk compression; default zstd level 1 (see the crate's write benchmark).
    pub compression: BagCompression,
    /// Target uncompressed chunk size in bytes; default 1 MiB.
    pub chunk_size: u64,
}

impl Default for BagOptions {
    fn default() -> Self {
        Self {
            compression: BagCompression::Zstd(1),
            chunk_size: WriteOptions::DEFAULT_CHUNK_SIZE,
        }
    }
}

impl BagWriter {
    /// Starts a new bag that will appear at `path` when [`BagWriter::finish`] succeeds, with
    /// [`BagOptions::default`].
    ///
    /// Fails at once with [`LogError::Create`] if the directory does not exist or is not
    /// writable, or if `path` is a directory.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        Self::create_with(path, BagOptions::default())
    }

    /// Like [`BagWriter::create`] with explicit options.
    pub fn create_with(path: impl AsRef<Path>, opts: BagOptions) -> Result<Self, LogError> {
        let path = path.as_ref().to_path_buf();
        if path.is_dir() {
            return Err(LogError::Create {
                path,
                source: std::io::Error::other(
                    "the path is a directory; give a file name such as run.mcap",
                ),
            });
        }
        let tmp_path = tmp_path_for(&path);
        let file = File::create(&tmp_path).map_err(|source| LogError::Create {
            path: path.clone(),
            source,
        })?;
        let options = WriteOptions::new()
            .profile("ros2")
            .library(LIBRARY)
            .compression_threads(0)
            .chunk_size(Some(opts.chunk_size.max(1024)));
        let options = match opts.compression {
            BagCompression::None => options.compression(None),
            BagCompression::Zstd(level) => options
                .compression(Some(Compression::Zstd))
                .compression_level(level.max(1)),
        };
        let writer = match options.create(BufWriter::with_capacity(1 << 20, file)) {
            Ok(w) => w,
            Err(source) => {
                let _ = std::fs::remove_file(&tmp_path);
                return Err(LogError::Mcap { path, source });
            }
        };
        Ok(Self {
            writer: Some(writer),
            path,
            tmp_path,
            channels: HashMap::new(),
            scratch: CdrWriter::with_capacity(8192),
            message_count: 0,
        })
    }

    /// Final path of the bag.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn message_count(&self) -> u64 {
        self.message_count
    }

    fn mcap_err(&self, source: mcap::McapError) -> LogError {
        LogError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn inner(&mut self) -> &mut mcap::Writer<BufWriter<File>> {
        self.writer
            .as_mut()
            .expect("BagWriter is only without an inner writer after finish() consumed it")
    }

    /// Registers `topic` with a type given by name and schema text. Returns the channel id.
    fn channel_for(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_encoding: &str,
        schema_data: &[u8],
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16, LogError> {
        if let Some(ch) = self.channels.get(topic) {
            if !same_type_name(&ch.type_name, type_name) {
                return Err(LogError::TopicTypeConflict {
                    topic: topic.to_string(),
                    existing: ch.type_name.clone(),
                    new: type_name.to_string(),
                });
            }
            return Ok(ch.id);
        }
        let schema_id = self
            .inner()
            .add_schema(type_name, schema_encoding, schema_data);
        let schema_id = schema_id.map_err(|e| self.mcap_err(e))?;
        let id = self
            .inner()
            .add_channel(schema_id, topic, message_encoding, metadata);
        let id = id.map_err(|e| self.mcap_err(e))?;
        self.channels.insert(
            topic.to_string(),
            WriterChannel {
                id,
                type_name: type_name.to_string(),
                sequence: 0,
            },
        );
        Ok(id)
    }

    /// Registers `topic` for messages of type `M` with the given QoS. Optional: [`write`]
    /// registers on first use with [`Qos::default_for_topic`].
    ///
    /// [`write`]: BagWriter::write
    pub fn register<M: RosMessage>(&mut self, topic: &str, qos: Qos) -> Result<(), LogError> {
        let mut metadata = BTreeMap::new();
        metadata.insert("offered_qos_profiles".to_string(), qos.rosbag2_yaml());
        let schema = M::schema_text();
        self.channel_for(
            topic,
            M::TYPE_NAME,
            "ros2msg",
            schema.as_bytes(),
            "cdr",
            &metadata,
        )?;
        Ok(())
    }

    fn write_bytes(&mut self, id: u16, topic: &str, log_time_ns: u64) -> Result<(), LogError> {
        let ch = self
            .channels
            .get_mut(topic)
            .expect("channel registered before writing");
        let header = MessageHeader {
            channel_id: id,
            sequence: ch.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        ch.sequence = ch.sequence.wrapping_add(1);
        let writer = self
            .writer
            .as_mut()
            .expect("BagWriter is only without an inner writer after finish() consumed it");
        writer
            .write_to_known_channel(&header, self.scratch.as_bytes())
            .map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.message_count += 1;
        Ok(())
    }

    /// Writes `msg` on `topic` at `log_time_ns` (nanoseconds; simulated time in our runs),
    /// registering the topic's schema and channel on first use.
    pub fn write<M: RosMessage>(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        msg: &M,
    ) -> Result<(), LogError> {
        let id = match self.channels.get(topic) {
            Some(ch) if ch.type_name == M::TYPE_NAME => ch.id,
            _ => {
                self.register::<M>(topic, Qos::default_for_topic(topic))?;
                self.channels[topic].id
            }
        };
        self.scratch.clear();
        msg.encode(&mut self.scratch);
        self.write_bytes(id, topic, log_time_ns)
    }

    /// Copies a message read from another bag, keeping its topic, type, schema, encoding and
    /// channel metadata (for example to pass input topics through to an output bag).
    pub fn write_raw(&mut self, msg: &RawMessage) -> Result<(), LogError> {
        let ch = &msg.channel;
        let id = self.channel_for(
            &ch.topic,
            &ch.type_name,
            &ch.schema_encoding,
            &ch.schema_data,
            &ch.message_encoding,
            &ch.metadata,
        )?;
        // the raw payload already carries its encapsulation header
        let writer = self
            .writer
            .as_mut()
            .expect("BagWriter is only without an inner writer after finish() consumed it");
        let entry = self
            .channels
            .get_mut(&ch.topic)
            .expect("channel registered above");
        let header = MessageHeader {
            channel_id: id,
            sequence: entry.sequence,
            log_time: msg.log_time_ns,
            publish_time: msg.publish_time_ns,
        };
        entry.sequence = entry.sequence.wrapping_add(1);
        writer
            .write_to_known_channel(&header, &msg.data)
            .map_err(|source| LogError::Mcap {
                path: self.path.clone(),
                source,
            })?;
        self.message_count += 1;
        Ok(())
    }

    /// Writes the summary and indexes, flushes to disk and renames the file into place.
    pub fn finish(mut self) -> Result<(), LogError> {
        let mut writer = self
            .writer
            .take()
            .expect("BagWriter is only without an inner writer after finish() consumed it");
        let result = (|| {
            writer.finish().map_err(|e| self.mcap_err(e))?;
            let buf = writer.into_inner();
            let file = buf.into_inner().map_err(|e| LogError::Io {
                path: self.tmp_path.clone(),
                source: e.into_error(),
            })?;
            file.sync_all().map_err(|source| LogError::Io {
                path: self.tmp_path.clone(),
                source,
            })?;
            drop(file);
            std::fs::rename(&self.tmp_path, &self.path).map_err(|source| LogError::Create {
                path: self.path.clone(),
                source,
            })
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&self.tmp_path);
        }
        result
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            // not finished: discard the partial file, leave the target alone
            drop(w);
            let _ = std::fs::remove_file(&self.tmp_path);
        }
    }
}

/// One channel (topic) of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// MCAP channel id.
    pub channel_id: u16,
    /// Topic name, e.g. `/scan`.
    pub topic: String,
    /// Message type name (schema name), e.g. `sensor_msgs/msg/LaserScan`; empty without schema.
    pub type_name: String,
    /// Message encoding, `cdr` for ROS 2.
    pub message_encoding: String,
    /// Schema encoding, `ros2msg` for ROS 2 message definitions.
    pub schema_encoding: String,
    /// Schema text.
    pub schema_data: Vec<u8>,
    /// Channel metadata (rosbag2 stores `offered_qos_profiles` here).
    pub metadata: BTreeMap<String, String>,
    /// Number of messages on the channel.
    pub message_count: u64,
}

/// One message as stored: channel, times and the raw CDR bytes (header included).
#[derive(Debug, Clone)]
pub struct RawMessage {
    /// The channel the message belongs to.
    pub channel: Arc<TopicInfo>,
    /// Log (record) time, nanoseconds.
    pub log_time_ns: u64,
    /// Publish time, nanoseconds.
    pub publish_time_ns: u64,
    /// Per-channel sequence number.
    pub sequence: u32,
    /// CDR bytes, encapsulation header included.
    pub data: Vec<u8>,
}

impl RawMessage {
    /// Topic name.
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }

    /// Message type name.
    pub fn type_name(&self) -> &str {
        &self.channel.type_name
    }

    /// Decodes the message as `M`, checking the encoding and type name first.
    pub fn decode<M: RosMessage>(&self) -> Result<M, LogError> {
        if self.channel.message_encoding != "cdr" {
            return Err(LogError::Encoding {
                topic: self.channel.topic.clone(),
                encoding: self.channel.message_encoding.clone(),
            });
        }
        if !same_type_name(&self.channel.type_name, M::TYPE_NAME) {
            return Err(LogError::WrongType {
                topic: self.channel.topic.clone(),
                actual: self.channel.type_name.clone(),
                expected: M::TYPE_NAME.to_string(),
            });
        }
        crate::msg::decode::<M>(&self.data).map_err(|source| LogError::Decode {
            topic: self.channel.topic.clone(),
            type_name: M::TYPE_NAME.to_string(),
            log_time_ns: self.log_time_ns,
            source,
        })
    }
}

enum Source {
    /// A complete file with chunk indexes: messages are streamed from disk.
    Indexed(Box<Summary>),
    /// A file without usable indexes (truncated, or written unchunked): messages were read
    /// linearly at open and are held in memory, sorted by log time.
    Memory(Vec<RawMessage>),
}

/// Reads a ROS 2 MCAP bag.
///
/// A complete file is read through its summary and chunk indexes. A file without a summary —
/// typically one cut short by a crash — is read from the start instead: every message up to
/// the damage is kept (in memory), [`BagReader::is_partial`] is true and
/// [`BagReader::warnings`] says what happened. If not even one message can be recovered,
/// [`BagReader::open`] fails with [`LogError::Damaged`].
pub struct BagReader {
    path: PathBuf,
    topics: Vec<Arc<TopicInfo>>,
    source: Source,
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

fn read_summary(file: &mut File) -> mcap::McapResult<Option<Summary>> {
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event? {
            SummaryReadEvent::ReadRequest(n) => {
                let read = file.read(reader.insert(n))?;
                reader.notify_read(read);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to)?;
                reader.notify_seeked(pos);
            }
        }
    }
    Ok(reader.finish())
}

fn topic_info(ch: &mcap::Channel<'_>, count: u64) -> TopicInfo {
    let (type_name, schema_encoding, schema_data) = match &ch.schema {
        Some(s) => (s.name.clone(), s.encoding.clone(), s.data.to_vec()),
        None => (String::new(), String::new(), Vec::new()),
    };
    TopicInfo {
        channel_id: ch.id,
        topic: ch.topic.clone(),
        type_name,
        message_encoding: ch.message_encoding.clone(),
        schema_encoding,
        schema_data,
        metadata: ch.metadata.clone(),
        message_count: count,
    }
}

impl BagReader {
    /// Opens a bag. `path` may also be a rosbag2 directory holding exactly one `.mcap` file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let mut path = path.as_ref().to_path_buf();
        if path.is_dir() {
            path = Self::single_mcap_in(&path)?;
        }
        let open_err = |source| LogError::Open {
            path: path.clone(),
            source,
        };
        let mut file = File::open(&path).map_err(open_err)?;
        let mut head = Vec::with_capacity(16);
        (&mut file)
            .take(16)
            .read_to_end(&mut head)
            .map_err(|source| LogError::Io {
                path: path.clone(),
                source,
            })?;
        if !head.starts_with(MCAP_MAGIC) {
            return Err(LogError::NotMcap {
                path,
                detail: describe_non_mcap(&head),
            });
        }

        let summary = read_summary(&mut file);
        let mut warnings = Vec::new();
        match summary {
            Ok(Some(summary)) if !summary.chunk_indexes.is_empty() => {
                drop(file);
                Self::from_summary(path, summary)
            }
            Ok(_) => Self::linear(path, warnings),
            Err(e) => {
                warnings.push(format!(
                    "{}: no readable summary ({e}); the file is probably truncated, reading it from the start",
                    path.display()
                ));
                Self::linear(path, warnings)
            }
        }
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

    fn from_summary(path: PathBuf, summary: Summary) -> Result<Self, LogError> {
        let counts: Option<BTreeMap<u16, u64>> = summary
            .stats
            .as_ref()
            .map(|s| s.channel_message_counts.clone());
        let mut ids: Vec<u16> = summary.channels.keys().copied().collect();
        ids.sort_unstable();
        let mut topics: Vec<TopicInfo> = ids
            .iter()
            .map(|id| {
                let ch = &summary.channels[id];
                let n = counts
                    .as_ref()
                    .and_then(|c| c.get(id).copied())
                    .unwrap_or(0);
                topic_info(ch, n)
            })
            .collect();
        if counts.is_none() {
            // no statistics record: count by reading the message indexes' messages
            let mut per_channel: BTreeMap<u16, u64> = BTreeMap::new();
            let mut it = Messages::indexed(&path, &summary, None, &HashMap::new())?;
            while let Some(item) = it.next_header() {
                let (header, _) = item?;
                *per_channel.entry(header.channel_id).or_default() += 1;
            }
            for t in &mut topics {
                t.message_count = per_channel.get(&t.channel_id).copied().unwrap_or(0);
            }
        }
        topics.sort_by(|a, b| (&a.topic, a.channel_id).cmp(&(&b.topic, b.channel_id)));
        Ok(Self {
            path,
            topics: topics.into_iter().map(Arc::new).collect(),
            source: Source::Indexed(Box::new(summary)),
            warnings: Vec::new(),
            partial: false,
        })
    }

    fn linear(path: PathBuf, mut warnings: Vec<String>) -> Result<Self, LogError> {
        let file = File::open(&path).map_err(|source| LogError::Open {
            path: path.clone(),
            source,
        })?;
        let mut channels: BTreeMap<u16, Arc<TopicInfo>> = BTreeMap::new();
        let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
        let mut raw: Vec<(u16, u64, u64, u32, Vec<u8>)> = Vec::new();
        let mut failure = None;
        for m in mcap::io::MessageReader::new(BufReader::new(file)) {
            match m {
                Ok(m) => {
                    let id = m.channel.id;
                    channels
                        .entry(id)
                        .or_insert_with(|| Arc::new(topic_info(&m.channel, 0)));
                    *counts.entry(id).or_default() += 1;
                    raw.push((
                        id,
                        m.log_time,
                        m.publish_time,
                        m.sequence,
                        m.data.into_owned(),
                    ));
                }
                Err(e) => {
                    failure = Some(e);
                    break;
                }
            }
        }
        let mut partial = false;
        if let Some(e) = failure {
            if raw.is_empty() {
                return Err(LogError::Damaged {
                    path,
                    detail: e.to_string(),
                });
            }
            partial = true;
            warnings.push(format!(
                "{}: the file is truncated or damaged ({e}); using the {} message(s) before that point",
                path.display(),
                raw.len()
            ));
        }
        // attach final counts
        let channels: BTreeMap<u16, Arc<TopicInfo>> = channels
            .into_iter()
            .map(|(id, t)| {
                let mut t = (*t).clone();
                t.message_count = counts.get(&id).copied().unwrap_or(0);
                (id, Arc::new(t))
            })
            .collect();
        let mut msgs: Vec<RawMessage> = raw
            .into_iter()
            .map(|(id, log, publish, seq, data)| RawMessage {
                channel: channels[&id].clone(),
                log_time_ns: log,
                publish_time_ns: publish,
                sequence: seq,
                data,
            })
            .collect();
        msgs.sort_by_key(|m| m.log_time_ns); // stable: file order among equal times
        let mut topics: Vec<Arc<TopicInfo>> = channels.into_values().collect();
        topics.sort_by(|a, b| (&a.topic, a.channel_id).cmp(&(&b.topic, b.channel_id)));
        Ok(Self {
            path,
            topics,
            source: Source::Memory(msgs),
            warnings,
            partial,
        })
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

    /// Total number of messages.
    pub fn message_count(&self) -> u64 {
        self.topics.iter().map(|t| t.message_count).sum()
    }

    /// True if the file was damaged and only the messages before the damage are available.
    pub fn is_partial(&self) -> bool {
        self.partial
    }

    /// Problems met while opening (empty for a sound file).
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
        match &self.source {
            Source::Indexed(summary) => {
                let by_id: HashMap<u16, Arc<TopicInfo>> = self
                    .topics
                    .iter()
                    .map(|t| (t.channel_id, t.clone()))
                    .collect();
                Messages::indexed(&self.path, summary, topics, &by_id)
            }
            Source::Memory(msgs) => {
                let selected: Vec<RawMessage> = msgs
                    .iter()
                    .filter(|m| topics.is_none_or(|ts| ts.contains(&m.topic())))
                    .cloned()
                    .collect();
                Ok(Messages {
                    inner: MessagesInner::Memory(selected.into_iter()),
                    done: false,
                })
            }
        }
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

enum MessagesInner {
    Indexed {
        path: PathBuf,
        file: File,
        reader: Box<IndexedReader>,
        channels: HashMap<u16, Arc<TopicInfo>>,
        buf: Vec<u8>,
    },
    Memory(std::vec::IntoIter<RawMessage>),
}

/// Iterator over a bag's messages in log-time order. Stops after the first error.
pub struct Messages {
    inner: MessagesInner,
    done: bool,
}

enum Step {
    Read(u64, usize),
    Done,
}

impl Messages {
    fn indexed(
        path: &Path,
        summary: &Summary,
        topics: Option<&[&str]>,
        channels: &HashMap<u16, Arc<TopicInfo>>,
    ) -> Result<Self, LogError> {
        let mut options = IndexedReaderOptions::new();
        if let Some(ts) = topics {
            options = options.include_topics(ts.iter().map(|s| s.to_string()));
        }
        let reader =
            IndexedReader::new_with_options(summary, options).map_err(|source| LogError::Mcap {
                path: path.to_path_buf(),
                source,
            })?;
        let file = File::open(path).map_err(|source| LogError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            inner: MessagesInner::Indexed {
                path: path.to_path_buf(),
                file,
                reader: Box::new(reader),
                channels: channels.clone(),
                buf: Vec::new(),
            },
            done: false,
        })
    }

    fn next_header(&mut self) -> Option<Result<(MessageHeader, Vec<u8>), LogError>> {
        if self.done {
            return None;
        }
        let MessagesInner::Indexed {
            path,
            file,
            reader,
            buf,
            ..
        } = &mut self.inner
        else {
            return None;
        };
        loop {
            let step = match reader.next_event() {
                None => Step::Done,
                Some(Err(source)) => {
                    self.done = true;
                    return Some(Err(LogError::Mcap {
                        path: path.clone(),
                        source,
                    }));
                }
                Some(Ok(IndexedReadEvent::ReadChunkRequest { offset, length })) => {
                    Step::Read(offset, length)
                }
                Some(Ok(IndexedReadEvent::Message { header, data })) => {
                    return Some(Ok((header, data.to_vec())));
                }
            };
            match step {
                Step::Done => {
                    self.done = true;
                    return None;
                }
                Step::Read(offset, length) => {
                    let io = (|| -> std::io::Result<()> {
                        file.seek(SeekFrom::Start(offset))?;
                        buf.resize(length, 0);
                        file.read_exact(buf)
                    })();
                    if let Err(source) = io {
                        self.done = true;
                        return Some(Err(LogError::Io {
                            path: path.clone(),
                            source,
                        }));
                    }
                    if let Err(source) = reader.insert_chunk_record_data(offset, buf) {
                        self.done = true;
                        return Some(Err(LogError::Mcap {
                            path: path.clone(),
                            source,
                        }));
                    }
                }
            }
        }
    }
}

impl Iterator for Messages {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        if let MessagesInner::Memory(it) = &mut self.inner {
            return it.next().map(Ok);
        }
        let (header, data) = match self.next_header()? {
            Ok(x) => x,
            Err(e) => return Some(Err(e)),
        };
        let MessagesInner::Indexed { path, channels, .. } = &self.inner else {
            return None;
        };
        let Some(channel) = channels.get(&header.channel_id).cloned() else {
            self.done = true;
            return Some(Err(LogError::Damaged {
                path: path.clone(),
                detail: format!(
                    "a message refers to channel {} which the summary does not define",
                    header.channel_id
                ),
            }));
        };
        Some(Ok(RawMessage {
            channel,
            log_time_ns: header.log_time,
            publish_time_ns: header.publish_time,
            sequence: header.sequence,
            data,
        }))
    }
}
