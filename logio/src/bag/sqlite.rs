//! One rosbag2 sqlite3 file (`.db3`) of a bag: tables `topics(id, name, type,
//! serialization_format, offered_qos_profiles)` and `messages(id, topic_id, timestamp, data)`,
//! opened read-only and streamed in pages ordered by (timestamp, id).
//!
//! Every blob is bounded before it is read: rows whose `data` is longer than the record limit
//! are left out by the query itself (and counted in a warning when the file is opened).

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OpenFlags, Row};

use super::reader::limit_note;
use super::{RawMessage, TopicInfo};
use crate::error::LogError;

/// The 16 bytes every SQLite database starts with.
pub(super) const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// Most messages fetched by one page query.
const PAGE_ROWS: i64 = 1024;

/// A page stops early once it holds this many bytes of message data.
const PAGE_BYTES: usize = 64 << 20;

/// Largest text of one `topics` row (name, type, format and QoS together), bytes.
const MAX_TOPIC_ROW_BYTES: i64 = 1 << 20;

/// An opened `.db3` file.
pub(super) struct SqlitePart {
    pub path: PathBuf,
    /// Topics sorted by name, with channel ids 1, 2, ... in the order of the table's ids.
    pub topics: Vec<Arc<TopicInfo>>,
    /// Channel id -> `topics.id` in the database.
    db_ids: HashMap<u16, i64>,
    /// Largest message blob read, bytes.
    limit: u64,
    /// Problems met while opening, each naming the file.
    pub warnings: Vec<String>,
}

fn sql_err(path: &Path) -> impl Fn(rusqlite::Error) -> LogError + '_ {
    move |e| LogError::Sqlite {
        path: path.to_path_buf(),
        detail: format!(
            "{e}; the file is damaged, still being written, or not a rosbag2 sqlite3 bag"
        ),
    }
}

fn invalid(path: &Path, detail: String) -> LogError {
    LogError::Sqlite {
        path: path.to_path_buf(),
        detail,
    }
}

/// The blob limit as an SQL integer.
fn sql_limit(limit: u64) -> i64 {
    i64::try_from(limit).unwrap_or(i64::MAX)
}

fn table_names(conn: &Connection, path: &Path) -> Result<Vec<String>, LogError> {
    let mut st = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
        .map_err(sql_err(path))?;
    let names = st
        .query_map([], |r| r.get::<_, String>(0))
        .map_err(sql_err(path))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(sql_err(path))?;
    Ok(names)
}

fn has_column(conn: &Connection, path: &Path, table: &str, column: &str) -> Result<bool, LogError> {
    let n: i64 = conn
        .query_row(
            "SELECT COUNT(*) FROM pragma_table_info(?1) WHERE name = ?2",
            [table, column],
            |r| r.get(0),
        )
        .map_err(sql_err(path))?;
    Ok(n > 0)
}

/// One row of `topics`.
struct TopicRow {
    db_id: i64,
    name: String,
    type_name: String,
    format: String,
    qos: String,
}

fn read_topic_rows(conn: &Connection, path: &Path) -> Result<Vec<TopicRow>, LogError> {
    let qos = if has_column(conn, path, "topics", "offered_qos_profiles")? {
        "offered_qos_profiles"
    } else {
        "''"
    };
    let bounds = format!(
        "SELECT COUNT(*), COALESCE(MAX(length(name) + length(type) + \
         length(serialization_format) + length({qos})), 0) FROM topics"
    );
    let (count, longest): (i64, i64) = conn
        .query_row(&bounds, [], |r| Ok((r.get(0)?, r.get(1)?)))
        .map_err(sql_err(path))?;
    if count > i64::from(u16::MAX) {
        return Err(invalid(
            path,
            format!(
                "the topics table has {count} rows, more than {} topics",
                u16::MAX
            ),
        ));
    }
    if longest > MAX_TOPIC_ROW_BYTES {
        return Err(invalid(
            path,
            format!(
                "a row of the topics table holds {longest} bytes of text, more than the limit \
                 of {MAX_TOPIC_ROW_BYTES}; the file is damaged or not a rosbag2 bag"
            ),
        ));
    }
    let query =
        format!("SELECT id, name, type, serialization_format, {qos} FROM topics ORDER BY id");
    let mut st = conn.prepare(&query).map_err(sql_err(path))?;
    let rows = st
        .query_map([], |r| {
            Ok(TopicRow {
                db_id: r.get(0)?,
                name: r.get(1)?,
                type_name: r.get(2)?,
                format: r.get(3)?,
                qos: r.get(4)?,
            })
        })
        .map_err(sql_err(path))?
        .collect::<Result<Vec<_>, _>>()
        .map_err(sql_err(path))?;
    Ok(rows)
}

/// `message_definitions` (rosbag2 Iron and later): type name -> (encoding, text).
fn read_definitions(
    conn: &Connection,
    path: &Path,
    limit: u64,
) -> Result<HashMap<String, (String, String)>, LogError> {
    let total: i64 = conn
        .query_row(
            "SELECT COALESCE(SUM(length(topic_type) + length(encoding) + \
             length(encoded_message_definition)), 0) FROM message_definitions",
            [],
            |r| r.get(0),
        )
        .map_err(sql_err(path))?;
    if total > sql_limit(limit) {
        return Err(invalid(
            path,
            format!(
                "the message definitions hold {total} bytes, above the limit of {limit} bytes; {}",
                limit_note()
            ),
        ));
    }
    let mut st = conn
        .prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
        .map_err(sql_err(path))?;
    let rows = st
        .query_map([], |r| Ok((r.get(0)?, (r.get(1)?, r.get(2)?))))
        .map_err(sql_err(path))?
        .collect::<Result<HashMap<_, _>, _>>()
        .map_err(sql_err(path))?;
    Ok(rows)
}

/// Per `topics.id`: messages that can be read, and those left out (too large, before 1970).
#[derive(Default)]
struct Counts {
    readable: u64,
    too_large: u64,
    negative_time: u64,
}

fn count_messages(
    conn: &Connection,
    path: &Path,
    limit: u64,
) -> Result<BTreeMap<i64, Counts>, LogError> {
    let mut st = conn
        .prepare(
            "SELECT topic_id, COUNT(*), COALESCE(SUM(length(data) > ?1), 0), \
             COALESCE(SUM(timestamp < 0 AND length(data) <= ?1), 0) \
             FROM messages GROUP BY topic_id",
        )
        .map_err(sql_err(path))?;
    let rows = st
        .query_map([sql_limit(limit)], |r| {
            let (all, big, neg): (i64, i64, i64) = (r.get(1)?, r.get(2)?, r.get(3)?);
            let c = Counts {
                readable: (all - big - neg).max(0) as u64,
                too_large: big.max(0) as u64,
                negative_time: neg.max(0) as u64,
            };
            Ok((r.get::<_, i64>(0)?, c))
        })
        .map_err(sql_err(path))?
        .collect::<Result<BTreeMap<_, _>, _>>()
        .map_err(sql_err(path))?;
    Ok(rows)
}

/// Warnings for the messages left out, each naming the file.
fn skipped_warnings(
    path: &Path,
    rows: &[TopicRow],
    counts: &BTreeMap<i64, Counts>,
    limit: u64,
) -> Vec<String> {
    let name_of = |id: i64| rows.iter().find(|t| t.db_id == id).map(|t| t.name.as_str());
    let mut out = Vec::new();
    for (&id, c) in counts {
        let shown = path.display();
        match name_of(id) {
            None => out.push(format!(
                "{shown}: dropped {} message(s) on topic id {id}, which the topics table does not define",
                c.readable + c.too_large + c.negative_time
            )),
            Some(name) => {
                if c.too_large > 0 {
                    out.push(format!(
                        "{shown}: skipped {} message(s) on {name} larger than the limit of {limit} byte(s); {}",
                        c.too_large,
                        limit_note()
                    ));
                }
                if c.negative_time > 0 {
                    out.push(format!(
                        "{shown}: skipped {} message(s) on {name} with a negative timestamp (before 1970)",
                        c.negative_time
                    ));
                }
            }
        }
    }
    out
}

/// Schema text for a topic type: the file's own definition, else ours for the types we know.
fn schema_for(type_name: &str, defs: &HashMap<String, (String, String)>) -> (String, Vec<u8>) {
    match defs.get(type_name) {
        Some((enc, text)) if !enc.is_empty() && enc != "unknown" && !text.is_empty() => {
            (enc.clone(), text.clone().into_bytes())
        }
        _ => match crate::msg::schema_text_for(type_name) {
            Some(text) => ("ros2msg".to_string(), text.into_bytes()),
            None => (String::new(), Vec::new()),
        },
    }
}

/// True if the database header says WAL journal mode (file format bytes 18 and 19 are 2).
fn wal_mode(path: &Path) -> bool {
    use std::io::Read;
    let mut head = [0u8; 20];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .is_ok_and(|()| head[18] == 2 && head[19] == 2)
}

/// An SQLite URI naming `path` as an immutable file (nothing is written beside it).
fn immutable_uri(path: &Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut uri = String::from("file:");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            uri.push(char::from(b));
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri + "?immutable=1"
}

/// Opens `path` read-only. A WAL-mode file that was closed cleanly (no `-wal` file beside
/// it) is opened as immutable, because SQLite would otherwise create `-wal` and `-shm` files
/// next to the input (and fail on read-only media).
fn open_read_only(path: &Path) -> Result<Connection, LogError> {
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    if wal_mode(path) && !Path::new(&wal).exists() {
        let uri = immutable_uri(path);
        let flags = flags | OpenFlags::SQLITE_OPEN_URI;
        return Connection::open_with_flags(Path::new(&uri), flags).map_err(sql_err(path));
    }
    Connection::open_with_flags(path, flags).map_err(sql_err(path))
}

impl SqlitePart {
    /// Opens `path` read-only and counts its messages; `limit` bounds every blob (bytes).
    pub fn open(path: &Path, limit: u64) -> Result<Self, LogError> {
        let conn = open_read_only(path)?;
        let tables = table_names(&conn, path)?;
        for needed in ["topics", "messages"] {
            if !tables.iter().any(|t| t == needed) {
                return Err(invalid(
                    path,
                    format!(
                        "the SQLite file has no `{needed}` table, so it is not a rosbag2 sqlite3 bag"
                    ),
                ));
            }
        }
        let rows = read_topic_rows(&conn, path)?;
        let defs = if tables.iter().any(|t| t == "message_definitions") {
            read_definitions(&conn, path, limit)?
        } else {
            HashMap::new()
        };
        let counts = count_messages(&conn, path, limit)?;
        let warnings = skipped_warnings(path, &rows, &counts, limit);
        let mut db_ids = HashMap::new();
        let mut topics = Vec::new();
        for (i, row) in rows.iter().enumerate() {
            let channel_id = u16::try_from(i + 1).expect("at most u16::MAX topics, checked");
            db_ids.insert(channel_id, row.db_id);
            topics.push(Arc::new(topic_info(channel_id, row, &defs, &counts)));
        }
        topics.sort_by(|a, b| (&a.topic, a.channel_id).cmp(&(&b.topic, b.channel_id)));
        let total: u64 = topics.iter().map(|t| t.message_count).sum();
        if total == 0 && !warnings.is_empty() {
            return Err(LogError::Damaged {
                path: path.to_path_buf(),
                detail: warnings.join("; "),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            topics,
            db_ids,
            limit,
            warnings,
        })
    }

    /// Streams the messages of the selected channels (channel id -> the channel given out with
    /// each message) in (timestamp, id) order.
    pub fn stream(&self, channels: HashMap<u16, Arc<TopicInfo>>) -> Result<Stream, LogError> {
        let selected: BTreeMap<i64, Arc<TopicInfo>> = channels
            .into_iter()
            .filter_map(|(id, t)| self.db_ids.get(&id).map(|&db| (db, t)))
            .collect();
        let ids: Vec<String> = selected.keys().map(i64::to_string).collect();
        let query = format!(
            "SELECT id, topic_id, timestamp, data FROM messages \
             WHERE timestamp >= 0 AND length(data) <= ?1 AND (timestamp, id) > (?2, ?3) \
             AND topic_id IN ({}) ORDER BY timestamp, id LIMIT ?4",
            ids.join(", ")
        );
        Ok(Stream {
            path: self.path.clone(),
            conn: open_read_only(&self.path)?,
            query,
            limit: self.limit,
            sequences: selected.keys().map(|&k| (k, 0)).collect(),
            channels: selected,
            after: (-1, -1),
            page: VecDeque::new(),
            done: false,
        })
    }
}

fn topic_info(
    channel_id: u16,
    row: &TopicRow,
    defs: &HashMap<String, (String, String)>,
    counts: &BTreeMap<i64, Counts>,
) -> TopicInfo {
    let (schema_encoding, schema_data) = schema_for(&row.type_name, defs);
    let mut metadata = BTreeMap::new();
    if !row.qos.is_empty() {
        metadata.insert("offered_qos_profiles".to_string(), row.qos.clone());
    }
    TopicInfo {
        channel_id,
        topic: row.name.clone(),
        type_name: row.type_name.clone(),
        message_encoding: row.format.clone(),
        schema_encoding,
        schema_data,
        metadata,
        message_count: counts.get(&row.db_id).map_or(0, |c| c.readable),
    }
}

/// The messages of one `.db3` file, fetched page by page. Stops after the first error.
pub(super) struct Stream {
    path: PathBuf,
    conn: Connection,
    query: String,
    limit: u64,
    /// Selected topics by `topics.id`.
    channels: BTreeMap<i64, Arc<TopicInfo>>,
    /// Next sequence number per `topics.id`.
    sequences: HashMap<i64, u32>,
    /// (timestamp, id) of the last row fetched.
    after: (i64, i64),
    page: VecDeque<RawMessage>,
    done: bool,
}

/// One row of a page: (id, topic id, timestamp, data).
fn page_row(r: &Row<'_>) -> rusqlite::Result<(i64, i64, i64, Vec<u8>)> {
    Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?))
}

impl Stream {
    /// Fetches the next page; returns false at the end.
    fn fetch(&mut self) -> Result<bool, LogError> {
        let mut st = self
            .conn
            .prepare_cached(&self.query)
            .map_err(sql_err(&self.path))?;
        let params = (sql_limit(self.limit), self.after.0, self.after.1, PAGE_ROWS);
        let mut rows = st.query(params).map_err(sql_err(&self.path))?;
        let mut bytes = 0usize;
        while bytes < PAGE_BYTES {
            let Some(r) = rows.next().map_err(sql_err(&self.path))? else {
                break;
            };
            let (id, topic_id, stamp, data) = page_row(r).map_err(sql_err(&self.path))?;
            self.after = (stamp, id);
            bytes += data.len();
            let Some(channel) = self.channels.get(&topic_id) else {
                continue;
            };
            let seq = self.sequences.entry(topic_id).or_default();
            let sequence = *seq;
            *seq = seq.wrapping_add(1);
            self.page.push_back(RawMessage {
                channel: channel.clone(),
                log_time_ns: stamp as u64,
                publish_time_ns: stamp as u64,
                sequence,
                data,
            });
        }
        Ok(!self.page.is_empty())
    }
}

impl Iterator for Stream {
    type Item = Result<RawMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        if self.page.is_empty() {
            match self.fetch() {
                Ok(true) => {}
                Ok(false) => {
                    self.done = true;
                    return None;
                }
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        self.page.pop_front().map(Ok)
    }
}
