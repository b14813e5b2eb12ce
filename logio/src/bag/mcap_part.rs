//! One MCAP file of a bag: opened and checked by [`super::scan`], then streamed chunk by chunk
//! in log-time order.

use std::cmp::{Ordering, Reverse};
use std::collections::{BinaryHeap, HashMap, VecDeque};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::reader::limit_note;
use super::records::{self, op};
use super::scan::{self, ChunkRef, Layout, LooseMessage};
use super::{MCAP_MAGIC, RawMessage, TopicInfo};
use crate::error::LogError;

/// An opened MCAP file: its channels and the chunks that passed every check.
pub(super) struct McapPart {
    pub path: PathBuf,
    /// Channels sorted by (topic, channel id), with the file's own channel ids.
    pub topics: Vec<Arc<TopicInfo>>,
    /// Good chunks, sorted by (earliest log time, offset).
    chunks: Arc<[ChunkRef]>,
    loose: Vec<LooseMessage>,
    file_len: u64,
    /// Largest allocation made from a size in the file, bytes.
    limit: u64,
    /// Problems met while opening, each naming the file.
    pub warnings: Vec<String>,
}

/// What a file that does not start with the MCAP magic seems to be.
pub(super) fn describe_non_mcap(head: &[u8]) -> String {
    if head.is_empty() {
        "the file is empty".to_string()
    } else if head.starts_with(b"#ROSBAG") {
        "it is a ROS 1 bag; convert it to ROS 2 MCAP first (e.g. with the `rosbags-convert` tool)"
            .to_string()
    } else if head.len() < MCAP_MAGIC.len() && MCAP_MAGIC.starts_with(head) {
        format!("the file is only {} byte(s) long", head.len())
    } else {
        let shown: Vec<String> = head.iter().take(8).map(|b| format!("{b:02x}")).collect();
        format!(
            "it starts with bytes {} instead of the MCAP magic 89 4d 43 41 50 30 0d 0a or the \
             SQLite header of a rosbag2 .db3 file",
            shown.join(" ")
        )
    }
}

/// The first 16 bytes of `path` (fewer for a shorter file).
pub(super) fn file_head(path: &Path) -> Result<Vec<u8>, LogError> {
    let file = File::open(path).map_err(|source| LogError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    let mut head = Vec::with_capacity(16);
    file.take(16)
        .read_to_end(&mut head)
        .map_err(|source| LogError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(head)
}

fn topics_of(layout: &Layout) -> Vec<Arc<TopicInfo>> {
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
    topics
}

impl McapPart {
    /// Opens and checks the MCAP file `path`; `limit` bounds every allocation (bytes).
    pub fn open(path: &Path, limit: u64) -> Result<Self, LogError> {
        let io_err = |source| LogError::Io {
            path: path.to_path_buf(),
            source,
        };
        let head = file_head(path)?;
        if !head.starts_with(MCAP_MAGIC) {
            return Err(LogError::NotMcap {
                path: path.to_path_buf(),
                detail: describe_non_mcap(&head),
            });
        }
        let mut file = File::open(path).map_err(|source| LogError::Open {
            path: path.to_path_buf(),
            source,
        })?;
        let file_len = file.metadata().map_err(io_err)?.len();
        let layout = scan::scan(path, &mut file, file_len, limit, &limit_note)?;
        let total: u64 = layout.counts.values().sum();
        if total == 0 && !layout.problems.is_empty() {
            return Err(LogError::Damaged {
                path: path.to_path_buf(),
                detail: layout.problems.join("; "),
            });
        }
        let warnings = layout
            .problems
            .iter()
            .map(|p| format!("{}: {p}", path.display()))
            .collect();
        let topics = topics_of(&layout);
        let mut chunks = layout.chunks;
        chunks.sort_by_key(|c| (c.min_log, c.offset));
        Ok(Self {
            path: path.to_path_buf(),
            topics,
            chunks: chunks.into(),
            loose: layout.loose,
            file_len,
            limit,
            warnings,
        })
    }

    /// Streams the messages of the selected channels (file channel id -> the channel given
    /// out with each message), in log-time order, ties in file order.
    pub fn stream(&self, channels: HashMap<u16, Arc<TopicInfo>>) -> Result<Stream, LogError> {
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
        Ok(Stream {
            path: self.path.clone(),
            file,
            file_len: self.file_len,
            limit: self.limit,
            channels,
            chunks: self.chunks.clone(),
            todo,
            heap,
            failed: false,
        })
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

/// The messages of one MCAP file in log-time order. Stops after the first error.
pub(super) struct Stream {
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
    failed: bool,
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

impl Iterator for Stream {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            // a chunk must be read before the queue's head can be given out if it may hold an
            // earlier (or equally early, earlier in the file) message
            let head_time = self.heap.peek().map(|Reverse(q)| q.key.0);
            if let Some(&ci) = self.todo.front()
                && head_time.is_none_or(|t| self.chunks[ci].min_log <= t)
            {
                self.todo.pop_front();
                if let Err(e) = self.load(ci) {
                    self.failed = true;
                    return Some(Err(e));
                }
                continue;
            }
            return self.heap.pop().map(|Reverse(q)| Ok(q.msg));
        }
    }
}
