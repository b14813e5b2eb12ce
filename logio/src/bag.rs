//! ROS 2 bags in MCAP: a safe, deterministic writer and a tolerant reader.
//!
//! Files use profile `ros2`, schema encoding `ros2msg` (full `.msg` text with dependencies,
//! as rosbag2 writes it) and message encoding `cdr`, so `ros2 bag play`, Foxglove and the
//! `mcap` tools read them.
//!
//! The reader ([`BagReader`], in `bag/reader.rs`) parses MCAP itself (`bag/records.rs`) so
//! that every size taken from a file is bounded before it is allocated, checks every chunk's
//! CRC, and reads around damage (`bag/scan.rs`). It also reads rosbag2 sqlite3 files
//! (`bag/sqlite.rs`) and rosbag2 directories, split bags included (`bag/rosbag2.rs`).
//!
//! The writer ([`BagWriter`]) writes one `.mcap` file, or a rosbag2 directory (one MCAP file
//! plus `metadata.yaml`) for a path that does not end in `.mcap` (see [`writes_directory`]).

mod mcap_part;
mod reader;
mod records;
mod rosbag2;
mod scan;
mod sqlite;

pub use reader::{BagReader, MAX_RECORD_BYTES, MAX_RECORD_BYTES_ENV, Messages, ReadOptions};
pub use rosbag2::{MAX_METADATA_BYTES, METADATA_FILE, is_replaceable_bag_dir};

use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions};

use crate::cdr::CdrWriter;
use crate::error::LogError;
use crate::fsutil::{OutputDir, OutputFile, PendingFile};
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
    /// For `metadata.yaml`: message encoding, QoS text and messages written.
    message_encoding: String,
    qos: String,
    count: u64,
}

/// True if [`BagWriter::create`] writes `path` as a rosbag2 directory: the name does not end
/// in `.mcap` and the path (symbolic links followed) is new or a directory. A path ending in
/// `.mcap`, or an existing file, device or FIFO of any name, is written as one MCAP file.
pub fn writes_directory(path: &Path) -> bool {
    if path.extension().is_some_and(|x| x == "mcap") {
        return false;
    }
    let target = crate::fsutil::final_target(path).unwrap_or_else(|_| path.to_path_buf());
    match std::fs::metadata(target) {
        Ok(m) => m.is_dir(),
        Err(_) => true,
    }
}

/// The directory of a bag written as a rosbag2 directory.
struct DirOutput {
    dir: OutputDir,
    /// Name of the MCAP file in it, `<name>_0.mcap`.
    file_name: String,
}

/// Writes a ROS 2 MCAP file: chunked, zstd-compressed, with a summary and indexes so readers
/// can seek; or, for a path that does not end in `.mcap` ([`writes_directory`]), a rosbag2
/// directory `PATH/` holding `NAME_0.mcap` (NAME: the last component of PATH) and a `metadata.yaml` (rosbag2 metadata
/// version 5, storage `mcap`) that `ros2 bag info`/`play` read.
///
/// A directory output appears whole or not at all: it is written into a temporary sibling
/// directory `.NAME.PID.tmp` that [`BagWriter::finish`] renames into place. An existing
/// directory at the path is replaced only if it is a rosbag2 bag
/// ([`is_replaceable_bag_dir`]: `metadata.yaml` and `.mcap`/`.db3` files, nothing else);
/// any other existing directory is refused.
///
/// Safety: the output follows the rules of [`crate::fsutil`]: data goes to a temporary file
/// next to the target (next to a symbolic link's target), which is renamed over it only by
/// [`BagWriter::finish`]. A failure, a panic or a crash before that leaves the target untouched
/// (an existing file keeps its old content) and the temporary file is removed when the writer
/// is dropped. A device or FIFO (`/dev/null`, a pipe) is written directly, without seeking.
///
/// Determinism: the file holds no wall-clock time; the same calls give identical bytes
/// (compression runs single-threaded for that reason).
pub struct BagWriter {
    writer: Option<mcap::Writer<BufWriter<OutputFile>>>,
    path: PathBuf,
    tmp_path: Option<PathBuf>,
    channels: HashMap<String, WriterChannel>,
    scratch: CdrWriter,
    message_count: u64,
    /// Earliest and latest log time written (ns).
    time_range: Option<(u64, u64)>,
    /// Set when writing a rosbag2 directory.
    dir: Option<DirOutput>,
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

/// The OS error code (e.g. `ENOSPC`) at the bottom of an error chain, if any.
fn os_error_code(e: &(dyn std::error::Error + 'static)) -> Option<i32> {
    let mut cur = Some(e);
    while let Some(err) = cur {
        if let Some(io) = err.downcast_ref::<std::io::Error>() {
            if let Some(code) = io.raw_os_error() {
                return Some(code);
            }
            if let Some(inner) = io.get_ref() {
                cur = Some(inner);
                continue;
            }
        }
        cur = err.source();
    }
    None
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
    /// writable, or if `path` is a directory or a read-only file.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        Self::create_with(path, BagOptions::default())
    }

    /// Like [`BagWriter::create`] with explicit options.
    pub fn create_with(path: impl AsRef<Path>, opts: BagOptions) -> Result<Self, LogError> {
        let path = path.as_ref().to_path_buf();
        let dir = if writes_directory(&path) {
            let dir = OutputDir::create(&path, is_replaceable_bag_dir)?;
            let name = dir
                .target()
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "bag".to_string());
            Some(DirOutput {
                dir,
                file_name: format!("{name}_0.mcap"),
            })
        } else {
            None
        };
        let file = match &dir {
            Some(d) => OutputFile::create(d.dir.temp_path().join(&d.file_name))?,
            None => OutputFile::create(&path)?,
        };
        let tmp_path = file.temp_path().map(Path::to_path_buf);
        let options = WriteOptions::new()
            .profile("ros2")
            .library(LIBRARY)
            .compression_threads(0)
            .disable_seeking(file.is_direct())
            .chunk_size(Some(opts.chunk_size.max(1024)));
        let options = match opts.compression {
            BagCompression::None => options.compression(None),
            BagCompression::Zstd(level) => options
                .compression(Some(Compression::Zstd))
                .compression_level(level.max(1)),
        };
        // On failure the OutputFile is dropped, which removes the temporary file.
        let writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|source| LogError::Mcap {
                path: path.clone(),
                source,
            })?;
        Ok(Self {
            writer: Some(writer),
            path,
            tmp_path,
            channels: HashMap::new(),
            scratch: CdrWriter::with_capacity(8192),
            message_count: 0,
            time_range: None,
            dir,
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
        // A failed write (a full disk or device) reads best as the plain OS error.
        if let Some(code) = os_error_code(&source) {
            return LogError::Io {
                path: self.path.clone(),
                source: std::io::Error::from_raw_os_error(code),
            };
        }
        LogError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    fn inner(&mut self) -> &mut mcap::Writer<BufWriter<OutputFile>> {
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
                message_encoding: message_encoding.to_string(),
                qos: metadata
                    .get("offered_qos_profiles")
                    .cloned()
                    .unwrap_or_default(),
                count: 0,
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

    /// Writes one message on the registered channel `id` of `topic`, logged
    /// and published at the given times (nanoseconds): `data`, or with
    /// `None` the message just encoded into the scratch buffer.
    fn write_message(
        &mut self,
        id: u16,
        topic: &str,
        (log_time_ns, publish_time_ns): (u64, u64),
        data: Option<&[u8]>,
    ) -> Result<(), LogError> {
        let ch = self
            .channels
            .get_mut(topic)
            .expect("channel registered before writing");
        let header = MessageHeader {
            channel_id: id,
            sequence: ch.sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        ch.sequence = ch.sequence.wrapping_add(1);
        ch.count += 1;
        self.time_range = Some(widen(self.time_range, log_time_ns));
        let writer = self
            .writer
            .as_mut()
            .expect("BagWriter is only without an inner writer after finish() consumed it");
        writer
            .write_to_known_channel(&header, data.unwrap_or(self.scratch.as_bytes()))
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
        self.write_message(id, topic, (log_time_ns, log_time_ns), None)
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
        let times = (msg.log_time_ns, msg.publish_time_ns);
        self.write_message(id, &ch.topic, times, Some(&msg.data))
    }

    /// Writes the summary and indexes, flushes to disk and renames the file into place.
    pub fn finish(self) -> Result<(), LogError> {
        self.finish_pending()?.commit()
    }

    /// Like [`BagWriter::finish`] but leaves the complete file under its temporary name, so
    /// that several outputs of one run can be put in place together with
    /// [`PendingFile::commit`]; dropping the [`PendingFile`] discards the bag.
    pub fn finish_pending(mut self) -> Result<PendingFile, LogError> {
        let mut writer = self
            .writer
            .take()
            .expect("BagWriter is only without an inner writer after finish() consumed it");
        // On an error the OutputFile is dropped with the writer: its temporary file goes too.
        writer.finish().map_err(|e| self.mcap_err(e))?;
        let file = writer.into_inner().into_inner().map_err(|e| LogError::Io {
            path: self.path.clone(),
            source: e.into_error(),
        })?;
        let pending = file.finish()?;
        match self.dir.take() {
            None => Ok(pending),
            Some(d) => {
                // the MCAP file goes into place inside the temporary directory, then the
                // metadata beside it; the directory is what the caller commits
                pending.commit()?;
                let yaml = self.metadata_yaml(&d.file_name)?;
                crate::fsutil::write_file(d.dir.temp_path().join(METADATA_FILE), yaml.as_bytes())?;
                d.dir.finish()
            }
        }
    }

    /// `metadata.yaml` for the topics written, sorted by name.
    fn metadata_yaml(&self, file_name: &str) -> Result<String, LogError> {
        let mut topics: Vec<rosbag2::WrittenTopic> = self
            .channels
            .iter()
            .map(|(name, ch)| rosbag2::WrittenTopic {
                name: name.clone(),
                type_name: ch.type_name.clone(),
                serialization_format: ch.message_encoding.clone(),
                offered_qos_profiles: ch.qos.clone(),
                message_count: ch.count,
            })
            .collect();
        topics.sort_by(|a, b| a.name.cmp(&b.name));
        let (start, end) = self.time_range.unwrap_or((0, 0));
        rosbag2::metadata_yaml(file_name, &topics, start, end)
    }
}

/// `range` widened to hold `t`.
fn widen(range: Option<(u64, u64)>, t: u64) -> (u64, u64) {
    range.map_or((t, t), |(a, b)| (a.min(t), b.max(t)))
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        // Not finished: dropping the writer drops its OutputFile, which removes the partial
        // temporary file and leaves the target alone (and the OutputDir its directory).
        drop(self.writer.take());
        drop(self.dir.take());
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
