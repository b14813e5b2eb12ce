//! Finds and checks every chunk of an MCAP file when it is opened.
//!
//! Two ways to find chunks:
//! - **index**: a footer pointing to a summary section whose CRC matches gives the chunk
//!   indexes; each indexed chunk is read, decompressed and CRC-checked. A bad chunk is skipped
//!   and its time range (from the CRC-checked index) is reported.
//! - **linear**: without a usable summary (truncated file, damaged summary, or none written),
//!   records are read from the start. A record that cannot be right (invalid opcode, length past
//!   the end, bad chunk) is skipped: the scan looks for the next chunk record whose header is
//!   consistent and whose CRC matches, and reports the time gap it could not read.
//!
//! Only I/O errors fail the scan; damage is collected as problems for the reader's warnings.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use super::records::{
    self, ChannelRec, ChunkFault, ChunkIndexRec, FOOTER_AND_MAGIC_LEN, LoadedChunk,
    RECORD_PREFIX_LEN, SchemaRec, known_opcode, op,
};
use crate::error::LogError;

/// Detailed warnings about lost chunks before they are summed up in one line.
const MAX_CHUNK_WARNINGS: usize = 20;

/// A chunk that passed every check at open, with what it holds.
#[derive(Debug, Clone)]
pub(super) struct ChunkRef {
    /// File offset of the chunk record.
    pub offset: u64,
    /// Earliest message log time in the chunk (ns), as found in its records.
    pub min_log: u64,
    /// Channels with messages in the chunk, sorted.
    pub channels: Vec<u16>,
}

/// A message stored outside any chunk.
#[derive(Debug, Clone)]
pub(super) struct LooseMessage {
    pub offset: u64,
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: Vec<u8>,
}

/// What the scan found.
#[derive(Debug, Default)]
pub(super) struct Layout {
    pub schemas: HashMap<u16, SchemaRec>,
    pub channels: BTreeMap<u16, ChannelRec>,
    /// Readable messages per channel (only channels that are defined).
    pub counts: BTreeMap<u16, u64>,
    /// Good chunks in file order.
    pub chunks: Vec<ChunkRef>,
    pub loose: Vec<LooseMessage>,
    /// What was wrong, one sentence each, without the file name.
    pub problems: Vec<String>,
}

struct Summary {
    schemas: Vec<SchemaRec>,
    channels: Vec<ChannelRec>,
    chunk_indexes: Vec<ChunkIndexRec>,
    message_count: Option<u64>,
    /// Where the summary section starts (the data section ends before it).
    start: u64,
}

/// Seconds, for warnings: `12.345 s`.
pub(super) fn secs(ns: u64) -> String {
    format!("{:.3} s", ns as f64 * 1e-9)
}

struct LostChunks {
    count: usize,
    first: u64,
    last: u64,
}

struct Scanner<'a> {
    path: &'a Path,
    file: &'a mut File,
    file_len: u64,
    limit: u64,
    limit_note: &'a dyn Fn() -> String,
    layout: Layout,
    /// Messages per channel id, defined or not yet.
    raw_counts: BTreeMap<u16, u64>,
    /// Largest log time read so far in file order (for the gaps of a linear scan).
    last_good: Option<u64>,
    chunk_warnings: usize,
    more_lost: Option<LostChunks>,
}

/// Scans `file` (`file_len` bytes, magic already checked). `limit` bounds every allocation
/// made from a length read in the file; `limit_note` says how to raise it.
pub(super) fn scan(
    path: &Path,
    file: &mut File,
    file_len: u64,
    limit: u64,
    limit_note: &dyn Fn() -> String,
) -> Result<Layout, LogError> {
    let mut s = Scanner {
        path,
        file,
        file_len,
        limit,
        limit_note,
        layout: Layout::default(),
        raw_counts: BTreeMap::new(),
        last_good: None,
        chunk_warnings: 0,
        more_lost: None,
    };
    match s.read_summary()? {
        Ok(Some(summary)) if !summary.chunk_indexes.is_empty() => {
            let expected = summary.message_count;
            for sc in &summary.schemas {
                s.add_schema(sc.clone());
            }
            for ch in &summary.channels {
                s.add_channel(ch.clone());
            }
            let damaged = s.read_indexed(&summary)?;
            let found: u64 = s.raw_counts.values().sum();
            if let Some(n) = expected
                && !damaged
                && found < n
            {
                // messages outside chunks (allowed by the spec): the index cannot find them
                s.restart_linear(&summary)?;
            }
        }
        Ok(Some(summary)) => {
            // a summary without chunk indexes (an unchunked file): its definitions still help
            for sc in summary.schemas {
                s.add_schema(sc);
            }
            for ch in summary.channels {
                s.add_channel(ch);
            }
            s.read_linear()?;
        }
        Ok(None) => s.read_linear()?,
        Err(reason) => {
            s.problem(format!(
                "no usable summary: {reason}; read the file from the start instead"
            ));
            s.read_linear()?;
        }
    }
    Ok(s.finish())
}

impl Scanner<'_> {
    fn io(&self, source: std::io::Error) -> LogError {
        LogError::Io {
            path: self.path.to_path_buf(),
            source,
        }
    }

    fn problem(&mut self, text: String) {
        self.layout.problems.push(text);
    }

    /// Reports a chunk skipped for `reason`, naming the time range it held.
    fn lost_chunk(&mut self, offset: u64, range: Option<(u64, u64)>, reason: &str) {
        if self.chunk_warnings >= MAX_CHUNK_WARNINGS {
            let (a, b) = range.unwrap_or((u64::MAX, 0));
            let m = self.more_lost.get_or_insert(LostChunks {
                count: 0,
                first: u64::MAX,
                last: 0,
            });
            m.count += 1;
            m.first = m.first.min(a);
            m.last = m.last.max(b);
            return;
        }
        self.chunk_warnings += 1;
        let lost = match range {
            Some((a, b)) => format!(
                "the messages logged from {} to {} in it are lost",
                secs(a),
                secs(b)
            ),
            None => "its time range is unknown".to_string(),
        };
        self.problem(format!(
            "skipped the damaged chunk at byte {offset} ({reason}); {lost}"
        ));
    }

    fn add_schema(&mut self, s: SchemaRec) {
        if s.id != 0 {
            self.layout.schemas.entry(s.id).or_insert(s);
        }
    }

    fn add_channel(&mut self, c: ChannelRec) {
        self.layout.channels.entry(c.id).or_insert(c);
    }

    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), LogError> {
        let r = self
            .file
            .seek(SeekFrom::Start(offset))
            .and_then(|_| self.file.read_exact(buf));
        r.map_err(|e| self.io(e))
    }

    /// Opcode and length of the record at `offset` (at least 9 bytes must remain).
    fn prefix_at(&mut self, offset: u64) -> Result<(u8, u64), LogError> {
        let mut p = [0u8; RECORD_PREFIX_LEN as usize];
        self.read_at(offset, &mut p)?;
        Ok((
            p[0],
            u64::from_le_bytes(p[1..].try_into().expect("8 bytes")),
        ))
    }

    /// Footer, then summary section. The outer error is I/O; the inner one says why the
    /// summary cannot be used.
    fn read_summary(&mut self) -> Result<Result<Option<Summary>, String>, LogError> {
        let magic_len = super::MCAP_MAGIC.len() as u64;
        if self.file_len < magic_len + FOOTER_AND_MAGIC_LEN {
            return Ok(Err(format!(
                "the file is only {} byte(s) long, too short for a footer, so it is probably truncated",
                self.file_len
            )));
        }
        let footer_pos = self.file_len - FOOTER_AND_MAGIC_LEN;
        let mut tail = vec![0u8; FOOTER_AND_MAGIC_LEN as usize];
        self.read_at(footer_pos, &mut tail)?;
        let footer = match records::parse_footer(&tail, super::MCAP_MAGIC) {
            Ok(f) => f,
            Err(reason) => return Ok(Err(reason)),
        };
        if footer.summary_start == 0 {
            return Ok(Ok(None));
        }
        if footer.summary_start < magic_len || footer.summary_start > footer_pos {
            return Ok(Err(format!(
                "the footer puts the summary at byte {}, outside the file's {} bytes",
                footer.summary_start, self.file_len
            )));
        }
        let len = footer_pos - footer.summary_start;
        if len > self.limit {
            return Ok(Err(format!(
                "the summary section of {len} byte(s) is above the limit of {} byte(s); {}",
                self.limit,
                (self.limit_note)()
            )));
        }
        // summary records, then the footer up to (not including) its CRC field
        let mut bytes = vec![0u8; (len + RECORD_PREFIX_LEN + 16) as usize];
        self.read_at(footer.summary_start, &mut bytes)?;
        if footer.summary_crc != 0 {
            let crc = crc32fast::hash(&bytes);
            if crc != footer.summary_crc {
                return Ok(Err(format!(
                    "the summary section's CRC is {crc:#010x} but the footer says {:#010x}, so it is damaged",
                    footer.summary_crc
                )));
            }
        }
        let mut summary = Summary {
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_indexes: Vec::new(),
            message_count: None,
            start: footer.summary_start,
        };
        for rec in records::split_records(&bytes[..len as usize], "summary section") {
            let parsed = rec.and_then(|r| {
                match r.opcode {
                    op::SCHEMA => summary.schemas.push(records::parse_schema(r.body)?),
                    op::CHANNEL => summary.channels.push(records::parse_channel(r.body)?),
                    op::CHUNK_INDEX => summary
                        .chunk_indexes
                        .push(records::parse_chunk_index(r.body)?),
                    op::STATISTICS => {
                        summary.message_count =
                            Some(records::parse_statistics_message_count(r.body)?)
                    }
                    _ => {}
                }
                Ok(())
            });
            if let Err(reason) = parsed {
                return Ok(Err(format!("the summary section is malformed: {reason}")));
            }
        }
        Ok(Ok(Some(summary)))
    }

    /// Reads every indexed chunk. Returns true if some chunk was damaged.
    fn read_indexed(&mut self, summary: &Summary) -> Result<bool, LogError> {
        let mut indexes = summary.chunk_indexes.clone();
        indexes.sort_by_key(|c| c.chunk_start_offset);
        indexes.dedup_by_key(|c| c.chunk_start_offset);
        let magic_len = super::MCAP_MAGIC.len() as u64;
        let mut damaged = false;
        for ci in indexes {
            let range = Some((ci.message_start_time, ci.message_end_time));
            let inside = ci.chunk_start_offset >= magic_len
                && ci.chunk_length >= RECORD_PREFIX_LEN
                && ci
                    .chunk_start_offset
                    .checked_add(ci.chunk_length)
                    .is_some_and(|end| end <= summary.start);
            if !inside {
                damaged = true;
                self.lost_chunk(
                    ci.chunk_start_offset,
                    range,
                    "the summary's chunk index points outside the data section",
                );
                continue;
            }
            match self.load(ci.chunk_start_offset)? {
                Ok(chunk) if chunk.record_len != ci.chunk_length => {
                    damaged = true;
                    let reason = format!(
                        "the chunk record is {} byte(s) long, the index says {}",
                        chunk.record_len, ci.chunk_length
                    );
                    self.lost_chunk(ci.chunk_start_offset, range, &reason);
                }
                Ok(chunk) => {
                    if let Err(reason) = self.absorb(ci.chunk_start_offset, &chunk) {
                        damaged = true;
                        self.lost_chunk(ci.chunk_start_offset, range, &reason);
                    }
                }
                Err(fault) => {
                    damaged = true;
                    self.lost_chunk(ci.chunk_start_offset, range, &fault.reason);
                }
            }
        }
        Ok(damaged)
    }

    /// Throws away what the index gave and reads the file linearly, keeping the summary's
    /// definitions.
    fn restart_linear(&mut self, summary: &Summary) -> Result<(), LogError> {
        let expected = summary.message_count.unwrap_or(0);
        let found: u64 = self.raw_counts.values().sum();
        self.layout.chunks.clear();
        self.layout.loose.clear();
        self.raw_counts.clear();
        self.last_good = None;
        self.read_linear()?;
        let now: u64 = self.raw_counts.values().sum();
        if now < expected {
            self.problem(format!(
                "the summary counts {expected} message(s) but only {} could be found ({found} through the chunk index)",
                now
            ));
        }
        Ok(())
    }

    fn load(&mut self, offset: u64) -> Result<Result<LoadedChunk, ChunkFault>, LogError> {
        match records::load_chunk(
            self.file,
            self.file_len,
            offset,
            self.limit,
            self.limit_note,
        ) {
            Err(f) if f.io => Err(self.io(std::io::Error::other(f.reason))),
            r => Ok(r),
        }
    }

    /// Takes the definitions and message counts of a good chunk. All or nothing: a record
    /// that does not parse rejects the whole chunk.
    fn absorb(&mut self, offset: u64, chunk: &LoadedChunk) -> Result<(), String> {
        let mut schemas = Vec::new();
        let mut channels = Vec::new();
        let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
        let mut times: Option<(u64, u64)> = None;
        for rec in records::split_records(&chunk.records, "chunk") {
            let rec = rec?;
            match rec.opcode {
                op::SCHEMA => schemas.push(records::parse_schema(rec.body)?),
                op::CHANNEL => channels.push(records::parse_channel(rec.body)?),
                op::MESSAGE => {
                    let m = records::parse_message(rec.body)?;
                    *counts.entry(m.channel_id).or_default() += 1;
                    let (a, b) = times.get_or_insert((m.log_time, m.log_time));
                    *a = (*a).min(m.log_time);
                    *b = (*b).max(m.log_time);
                }
                _ => {}
            }
        }
        if let Some(note) = &chunk.repaired {
            self.problem(note.clone());
        }
        for s in schemas {
            self.add_schema(s);
        }
        for c in channels {
            self.add_channel(c);
        }
        if let Some((min_log, max_log)) = times {
            for (&id, &n) in &counts {
                *self.raw_counts.entry(id).or_default() += n;
            }
            self.layout.chunks.push(ChunkRef {
                offset,
                min_log,
                channels: counts.keys().copied().collect(),
            });
            self.last_good = Some(self.last_good.map_or(max_log, |t| t.max(max_log)));
        }
        Ok(())
    }

    /// True if a record could start at `offset`: the end of the file, or a known opcode with
    /// a length that fits.
    fn plausible_record_at(&mut self, offset: u64) -> Result<bool, LogError> {
        if offset == self.file_len {
            return Ok(true);
        }
        if self.file_len - offset < RECORD_PREFIX_LEN {
            return Ok(false);
        }
        let (opcode, len) = self.prefix_at(offset)?;
        Ok(known_opcode(opcode) && len <= self.file_len - offset - RECORD_PREFIX_LEN)
    }

    /// The opcode at `offset`, `None` at the end of the file.
    fn opcode_at(&mut self, offset: u64) -> Result<Option<u8>, LogError> {
        if offset >= self.file_len {
            return Ok(None);
        }
        let mut b = [0u8; 1];
        self.read_at(offset, &mut b)?;
        Ok(Some(b[0]))
    }

    /// Reads the data section from the start.
    fn read_linear(&mut self) -> Result<(), LogError> {
        let mut pos = Some(super::MCAP_MAGIC.len() as u64);
        let mut first = true;
        while let Some(at) = pos {
            pos = self.linear_record(at, std::mem::replace(&mut first, false))?;
        }
        Ok(())
    }

    /// The record at `pos` during a linear scan (`first`: the first record of the file, which
    /// must be the header). Returns where to go on, `None` at the end.
    fn linear_record(&mut self, pos: u64, first: bool) -> Result<Option<u64>, LogError> {
        let Some((opcode, len)) = self.linear_prefix_at(pos)? else {
            return Ok(None);
        };
        let room = self.file_len - pos - RECORD_PREFIX_LEN;
        let next = pos.saturating_add(RECORD_PREFIX_LEN).saturating_add(len);
        if !known_opcode(opcode) || (first && opcode != op::HEADER) {
            let reason = format!("no valid record starts there (opcode {opcode:#04x})");
            return self.resync(pos, &reason, None);
        }
        if opcode == op::CHUNK {
            return self.linear_chunk(pos);
        }
        if len > room {
            let reason = format!(
                "a record (opcode {opcode:#04x}) claims {len} byte(s) but only {room} remain in the file"
            );
            return self.resync(pos, &reason, None);
        }
        match opcode {
            op::FOOTER | op::DATA_END => Ok(None),
            op::HEADER if first && len <= 1 << 20 => {
                let body = self.linear_body(pos, len)?;
                match records::check_header(&body) {
                    Ok(()) => Ok(Some(next)),
                    Err(reason) => self.resync(pos, &reason, None),
                }
            }
            op::SCHEMA | op::CHANNEL | op::MESSAGE => {
                if len > self.limit {
                    let note = (self.limit_note)();
                    self.problem(format!(
                        "skipped a record of {len} byte(s) at byte {pos}: it is above the limit of {} byte(s); {note}",
                        self.limit
                    ));
                    return Ok(Some(next));
                }
                let body = self.linear_body(pos, len)?;
                match self.top_level(pos, opcode, &body) {
                    Ok(()) => Ok(Some(next)),
                    Err(reason) => self.resync(pos, &reason, None),
                }
            }
            _ => {
                // header, indexes, attachments, metadata, unknown: not needed, skipped if
                // a record can start after it (the next round checks that one's length)
                if self.opcode_at(next)?.is_none_or(known_opcode) {
                    return Ok(Some(next));
                }
                let reason = format!(
                    "the record (opcode {opcode:#04x}) of {len} byte(s) is not followed by a valid record"
                );
                self.resync(pos, &reason, None)
            }
        }
    }

    /// Opcode and length of the record at `pos` during a linear scan; `None` (with the
    /// problem noted) if the file ends there or too soon for a record prefix.
    fn linear_prefix_at(&mut self, pos: u64) -> Result<Option<(u8, u64)>, LogError> {
        if pos >= self.file_len {
            self.problem(format!(
                "the file ends at byte {} without its data-end and footer records (it is probably truncated)",
                self.file_len
            ));
            return Ok(None);
        }
        let room = self.file_len - pos;
        if room < RECORD_PREFIX_LEN {
            self.problem(format!(
                "the file ends with {room} stray byte(s) at byte {pos} (it is probably truncated)"
            ));
            return Ok(None);
        }
        self.prefix_at(pos).map(Some)
    }

    /// The body of the record at `pos`, `len` bytes that the caller has bounded (by the file
    /// length and by the limit or a fixed size).
    fn linear_body(&mut self, pos: u64, len: u64) -> Result<Vec<u8>, LogError> {
        let mut body = vec![0u8; len as usize];
        self.read_at(pos + RECORD_PREFIX_LEN, &mut body)?;
        Ok(body)
    }

    /// A schema, channel or message record outside chunks.
    fn top_level(&mut self, pos: u64, opcode: u8, body: &[u8]) -> Result<(), String> {
        match opcode {
            op::SCHEMA => {
                let s = records::parse_schema(body)?;
                self.add_schema(s);
            }
            op::CHANNEL => {
                let c = records::parse_channel(body)?;
                self.add_channel(c);
            }
            _ => {
                let m = records::parse_message(body)?;
                *self.raw_counts.entry(m.channel_id).or_default() += 1;
                self.last_good = Some(self.last_good.map_or(m.log_time, |t| t.max(m.log_time)));
                self.layout.loose.push(LooseMessage {
                    offset: pos,
                    channel_id: m.channel_id,
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.to_vec(),
                });
            }
        }
        Ok(())
    }

    /// The chunk record at `pos` during a linear scan. Returns where to go on, `None` at the
    /// end.
    fn linear_chunk(&mut self, pos: u64) -> Result<Option<u64>, LogError> {
        let fault = match self.load(pos)? {
            Ok(chunk) => match self.absorb(pos, &chunk) {
                Ok(()) => return Ok(Some(pos + chunk.record_len)),
                Err(reason) => {
                    let h = &chunk.header;
                    let range = Some((h.message_start_time, h.message_end_time));
                    self.lost_chunk(pos, range, &reason);
                    return Ok(Some(pos + chunk.record_len));
                }
            },
            Err(fault) => fault,
        };
        let range = fault
            .header
            .as_ref()
            .map(|h| (h.message_start_time, h.message_end_time));
        if let (Some(len), Some(_)) = (fault.record_len, &fault.header) {
            // the header is consistent with the record length: trust the length if a record
            // follows
            if self.plausible_record_at(pos + len)? {
                self.lost_chunk(pos, range, &fault.reason);
                return Ok(Some(pos + len));
            }
        }
        self.resync(pos, &format!("bad chunk: {}", fault.reason), range)
    }

    /// Looks for the next readable record after damage at `from`. Reports the bytes and time
    /// range skipped and returns where to go on; `None` if nothing readable follows.
    /// `lost_from` is the start time of the damaged chunk when its header could be read.
    fn resync(
        &mut self,
        from: u64,
        reason: &str,
        lost_from: Option<(u64, u64)>,
    ) -> Result<Option<u64>, LogError> {
        let found = self.find_next_record(from + 1)?;
        // what is known about the start of the loss: the damaged chunk's own start time, or
        // the latest time read before it
        let (before, lost) = match (lost_from, self.last_good) {
            (Some((a, _)), _) => (
                secs(a),
                format!("messages logged from {} on are lost", secs(a)),
            ),
            (None, Some(t)) => (
                secs(t),
                format!("messages logged after {} are lost", secs(t)),
            ),
            (None, None) => (
                "the start of the recording".to_string(),
                "all messages are lost".to_string(),
            ),
        };
        match found {
            Some((q, t)) => {
                let after = t.map_or("the next readable record".to_string(), secs);
                self.problem(format!(
                    "bytes {from}..{q} cannot be read and were skipped: {reason}; messages logged between {before} and {after} may be lost"
                ));
                Ok(Some(q))
            }
            None => {
                self.problem(format!(
                    "nothing from byte {from} to the end of the file (byte {}) can be read: {reason}; the file is probably truncated, and {lost}",
                    self.file_len
                ));
                Ok(None)
            }
        }
    }

    /// The next offset at or after `from` where a good chunk, a data-end record or (in a file
    /// with messages outside chunks) a message record starts, with its first log time if known.
    fn find_next_record(&mut self, from: u64) -> Result<Option<(u64, Option<u64>)>, LogError> {
        const BLOCK: usize = 1 << 20;
        // longest chunk header: prefix, fixed fields, compression name, compressed size
        const OVERLAP: usize = 9 + 32 + 32 + 8;
        let loose = !self.layout.loose.is_empty();
        let mut start = from;
        let mut buf = Vec::new();
        while start < self.file_len {
            let n = ((self.file_len - start) as usize).min(BLOCK + OVERLAP);
            buf.resize(n, 0);
            self.read_at(start, &mut buf)?;
            let scan_len = if n > BLOCK { BLOCK } else { n };
            for i in 0..scan_len {
                let opcode = buf[i];
                if opcode != op::CHUNK
                    && opcode != op::DATA_END
                    && !(loose && opcode == op::MESSAGE)
                {
                    continue;
                }
                let q = start + i as u64;
                if let Some(t) = self.candidate(q, &buf[i..])? {
                    return Ok(Some((q, t)));
                }
            }
            start += scan_len as u64;
        }
        Ok(None)
    }

    /// Checks a possible record start `q` whose bytes begin `head`. `Some(time)` if it is good.
    fn candidate(&mut self, q: u64, head: &[u8]) -> Result<Option<Option<u64>>, LogError> {
        if head.len() < RECORD_PREFIX_LEN as usize {
            return Ok(None);
        }
        let len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
        let room = self.file_len - q - RECORD_PREFIX_LEN;
        if len > room {
            return Ok(None);
        }
        let next = q + RECORD_PREFIX_LEN + len;
        match head[0] {
            op::CHUNK => {
                let Ok(Some(h)) = records::parse_chunk_header(&head[9..], Some(len)) else {
                    return Ok(None);
                };
                if !matches!(h.compression.as_str(), "" | "zstd" | "lz4") {
                    return Ok(None);
                }
                // the definitive test: it decompresses and its CRC matches
                Ok(match self.load(q)? {
                    Ok(_) => Some(Some(h.message_start_time)),
                    Err(_) => None,
                })
            }
            op::DATA_END => Ok((len == 4 && self.plausible_record_at(next)?).then_some(None)),
            _ => {
                if !(22..=self.limit).contains(&len) || head.len() < 9 + 22 {
                    return Ok(None);
                }
                let Ok(m) = records::parse_message(&head[9..9 + 22]) else {
                    return Ok(None);
                };
                let known = self.layout.channels.contains_key(&m.channel_id);
                Ok((known && self.plausible_record_at(next)?).then_some(Some(m.log_time)))
            }
        }
    }

    fn finish(mut self) -> Layout {
        if let Some(m) = self.more_lost.take() {
            self.problem(format!(
                "skipped {} more damaged chunk(s) holding messages logged from {} to {}",
                m.count,
                secs(m.first.min(m.last)),
                secs(m.last)
            ));
        }
        let mut counts = BTreeMap::new();
        let mut undefined: BTreeSet<u16> = BTreeSet::new();
        for (&id, &n) in &self.raw_counts {
            if self.layout.channels.contains_key(&id) {
                counts.insert(id, n);
            } else {
                undefined.insert(id);
            }
        }
        for id in undefined {
            let n = self.raw_counts[&id];
            self.problem(format!(
                "dropped {n} message(s) on channel id {id}: the file does not define that channel (its definition may be in a damaged part)"
            ));
        }
        let missing: Vec<(String, u16)> = self
            .layout
            .channels
            .values()
            .filter(|c| c.schema_id != 0 && !self.layout.schemas.contains_key(&c.schema_id))
            .map(|c| (c.topic.clone(), c.schema_id))
            .collect();
        for (topic, id) in missing {
            self.problem(format!(
                "topic {topic} refers to schema id {id}, which the file does not define (its definition may be in a damaged part); its type is unknown"
            ));
        }
        self.layout.counts = counts;
        self.layout
    }
}
