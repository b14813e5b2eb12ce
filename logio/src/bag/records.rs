//! Bounded parsing of the MCAP records the reader needs, and chunk loading with checks.
//!
//! Every length taken from the file is checked against the bytes that remain (in the file, the
//! record or the chunk) and against the caller's limit *before* anything is allocated, so a
//! damaged length gives an error instead of a huge allocation. Layouts follow the MCAP
//! specification (<https://mcap.dev/spec>), all integers little-endian.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

/// Record opcodes (MCAP spec, "Records").
pub(super) mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const STATISTICS: u8 = 0x0B;
    pub const DATA_END: u8 = 0x0F;
}

/// Opcode byte plus the `u64` record length.
pub(super) const RECORD_PREFIX_LEN: u64 = 9;

/// Footer record (prefix included) plus the closing magic.
pub(super) const FOOTER_AND_MAGIC_LEN: u64 = RECORD_PREFIX_LEN + 20 + 8;

/// Fixed part of a chunk record body before the compression string: start time, end time,
/// uncompressed size, CRC, compression string length.
const CHUNK_FIXED_LEN: usize = 8 + 8 + 8 + 4 + 4;

/// Longest compression name accepted (the registered ones are `zstd` and `lz4`).
const MAX_COMPRESSION_NAME: usize = 32;

/// True for opcodes a well-formed file may contain: the specified ones (0x01..=0x0F) and the
/// ones reserved for applications (0x80..). 0x00 is invalid; 0x10..=0x7F are not defined yet.
pub(super) fn known_opcode(opcode: u8) -> bool {
    matches!(opcode, 0x01..=0x0F | 0x80..=0xFF)
}

/// Reads little-endian fields from a record body, never past its end.
pub(super) struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Cursor<'a> {
    /// A cursor over the body of a `what` record (the name is used in errors).
    pub(super) fn new(data: &'a [u8], what: &'static str) -> Self {
        Self { data, pos: 0, what }
    }

    pub(super) fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    pub(super) fn position(&self) -> usize {
        self.pos
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if self.remaining() < n {
            return Err(format!(
                "{} record is cut short: needs {n} more byte(s) at byte {} of its {}-byte body",
                self.what,
                self.pos,
                self.data.len()
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }

    pub(super) fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    pub(super) fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    pub(super) fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array()?))
    }

    /// A length field, checked against the bytes left in the body.
    fn len_field(&mut self, len: u64, field: &str) -> Result<usize, String> {
        let remaining = self.remaining();
        match usize::try_from(len) {
            Ok(n) if n <= remaining => Ok(n),
            _ => Err(format!(
                "{} record: {field} claims {len} byte(s) but only {remaining} remain in the record",
                self.what
            )),
        }
    }

    /// `uint32` length-prefixed bytes.
    pub(super) fn bytes_u32(&mut self, field: &str) -> Result<&'a [u8], String> {
        let len = u64::from(self.u32()?);
        let n = self.len_field(len, field)?;
        self.take(n)
    }

    /// `uint32` length-prefixed UTF-8 string.
    pub(super) fn string(&mut self, field: &str) -> Result<String, String> {
        let bytes = self.bytes_u32(field)?;
        String::from_utf8(bytes.to_vec())
            .map_err(|_| format!("{} record: {field} is not valid UTF-8", self.what))
    }

    /// A map whose `uint32` prefix counts bytes; `entry` reads one key/value pair.
    fn map<K: Ord, V>(
        &mut self,
        field: &str,
        mut entry: impl FnMut(&mut Cursor<'a>) -> Result<(K, V), String>,
    ) -> Result<BTreeMap<K, V>, String> {
        let len = u64::from(self.u32()?);
        let n = self.len_field(len, field)?;
        let mut inner = Cursor::new(self.take(n)?, self.what);
        let mut out = BTreeMap::new();
        while inner.remaining() > 0 {
            let (k, v) = entry(&mut inner)?;
            out.insert(k, v);
        }
        Ok(out)
    }

    /// All bytes not read yet.
    pub(super) fn rest(&mut self) -> &'a [u8] {
        let s = &self.data[self.pos..];
        self.pos = self.data.len();
        s
    }
}

/// Schema record.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct SchemaRec {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

pub(super) fn parse_schema(body: &[u8]) -> Result<SchemaRec, String> {
    let mut c = Cursor::new(body, "schema");
    Ok(SchemaRec {
        id: c.u16()?,
        name: c.string("the name")?,
        encoding: c.string("the encoding")?,
        data: c.bytes_u32("the schema data")?.to_vec(),
    })
}

/// Channel record.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ChannelRec {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

pub(super) fn parse_channel(body: &[u8]) -> Result<ChannelRec, String> {
    let mut c = Cursor::new(body, "channel");
    Ok(ChannelRec {
        id: c.u16()?,
        schema_id: c.u16()?,
        topic: c.string("the topic")?,
        message_encoding: c.string("the message encoding")?,
        metadata: c.map("the metadata", |m| {
            Ok((m.string("a metadata key")?, m.string("a metadata value")?))
        })?,
    })
}

/// Message record: header fields and the payload.
#[derive(Debug, Clone, Copy)]
pub(super) struct MessageRec<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

pub(super) fn parse_message(body: &[u8]) -> Result<MessageRec<'_>, String> {
    let mut c = Cursor::new(body, "message");
    Ok(MessageRec {
        channel_id: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
        data: c.rest(),
    })
}

/// Checks that a header record body is exactly a profile and a library string.
pub(super) fn check_header(body: &[u8]) -> Result<(), String> {
    let mut c = Cursor::new(body, "header");
    c.string("the profile")?;
    c.string("the library")?;
    if c.remaining() != 0 {
        return Err(format!(
            "header record has {} unexpected byte(s) after its fields",
            c.remaining()
        ));
    }
    Ok(())
}

/// Chunk index record (summary section).
#[derive(Debug, Clone, PartialEq)]
pub(super) struct ChunkIndexRec {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub chunk_start_offset: u64,
    pub chunk_length: u64,
}

pub(super) fn parse_chunk_index(body: &[u8]) -> Result<ChunkIndexRec, String> {
    let mut c = Cursor::new(body, "chunk index");
    let rec = ChunkIndexRec {
        message_start_time: c.u64()?,
        message_end_time: c.u64()?,
        chunk_start_offset: c.u64()?,
        chunk_length: c.u64()?,
    };
    // message index offsets, message index length, compression, sizes: checked for shape only,
    // the chunk record itself is authoritative
    c.map("the message index offsets", |m| Ok((m.u16()?, m.u64()?)))?;
    c.u64()?;
    c.string("the compression")?;
    c.u64()?;
    c.u64()?;
    Ok(rec)
}

/// Statistics record: the total message count (the rest is not needed).
pub(super) fn parse_statistics_message_count(body: &[u8]) -> Result<u64, String> {
    Cursor::new(body, "statistics").u64()
}

/// Footer record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Footer {
    pub summary_start: u64,
    pub summary_crc: u32,
}

/// Parses the footer record and closing magic that end `tail` (the last
/// [`FOOTER_AND_MAGIC_LEN`] bytes of the file).
pub(super) fn parse_footer(tail: &[u8], magic: &[u8; 8]) -> Result<Footer, String> {
    if tail.len() != FOOTER_AND_MAGIC_LEN as usize {
        return Err("the file is too short to hold a footer".to_string());
    }
    if &tail[29..] != magic {
        return Err(
            "the file does not end with the MCAP magic, so it is probably truncated".to_string(),
        );
    }
    let mut c = Cursor::new(&tail[..29], "footer");
    let opcode = c.take(1)?[0];
    let len = c.u64()?;
    if opcode != op::FOOTER || len != 20 {
        return Err(format!(
            "the bytes before the closing magic are not a footer record: opcode {opcode:#04x}, length {len}"
        ));
    }
    let summary_start = c.u64()?;
    let _summary_offset_start = c.u64()?;
    Ok(Footer {
        summary_start,
        summary_crc: c.u32()?,
    })
}

/// Chunk record fields before the compressed records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct ChunkHeader {
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub compressed_size: u64,
    /// Bytes of the record body before the compressed records.
    pub header_len: u64,
}

/// Parses a chunk header from the first bytes of a chunk record body of `body_len` bytes
/// (`None`: the length is unknown or wrong, so the sizes are not checked against it).
/// `Ok(None)` if `head` is too short to tell.
pub(super) fn parse_chunk_header(
    head: &[u8],
    body_len: Option<u64>,
) -> Result<Option<ChunkHeader>, String> {
    if head.len() < CHUNK_FIXED_LEN {
        return Ok(None);
    }
    let mut c = Cursor::new(head, "chunk");
    let message_start_time = c.u64()?;
    let message_end_time = c.u64()?;
    let uncompressed_size = c.u64()?;
    let uncompressed_crc = c.u32()?;
    let name_len = c.u32()? as usize;
    if name_len > MAX_COMPRESSION_NAME {
        return Err(format!(
            "chunk header names a compression of {name_len} bytes; the header is damaged"
        ));
    }
    if c.remaining() < name_len + 8 {
        return Ok(None);
    }
    let compression = String::from_utf8(c.take(name_len)?.to_vec())
        .map_err(|_| "chunk header: the compression name is not UTF-8".to_string())?;
    let compressed_size = c.u64()?;
    let header_len = c.position() as u64;
    if let Some(body_len) = body_len
        && (header_len > body_len || compressed_size > body_len - header_len)
    {
        return Err(format!(
            "chunk header claims {compressed_size} compressed byte(s) but the record holds {}",
            body_len.saturating_sub(header_len)
        ));
    }
    if message_start_time > message_end_time {
        return Err(format!(
            "chunk header has start time {message_start_time} ns after end time {message_end_time} ns"
        ));
    }
    Ok(Some(ChunkHeader {
        message_start_time,
        message_end_time,
        uncompressed_size,
        uncompressed_crc,
        compression,
        compressed_size,
        header_len,
    }))
}

/// Why a chunk could not be used.
#[derive(Debug, Clone)]
pub(super) struct ChunkFault {
    /// What is wrong, for the warning.
    pub reason: String,
    /// The chunk's header, when it could be read (its times name what is lost).
    pub header: Option<ChunkHeader>,
    /// The record length, when it fits in the file (the reader can then skip the record).
    pub record_len: Option<u64>,
    /// True if the fault is an I/O error rather than bad content.
    pub io: bool,
}

impl ChunkFault {
    fn new(reason: String, header: Option<ChunkHeader>, record_len: Option<u64>) -> Self {
        Self {
            reason,
            header,
            record_len,
            io: false,
        }
    }

    /// A read error: the reader turns it into an I/O error, not a skipped chunk.
    fn io(e: std::io::Error) -> Self {
        Self {
            reason: format!("read error: {e}"),
            header: None,
            record_len: None,
            io: true,
        }
    }
}

/// A chunk read from disk, checked and decompressed.
pub(super) struct LoadedChunk {
    pub header: ChunkHeader,
    /// Total record length, prefix included.
    pub record_len: u64,
    /// The uncompressed records.
    pub records: Vec<u8>,
    /// Set when the record length field was damaged and the header's sizes were used instead
    /// (the CRC matched): what to warn about.
    pub repaired: Option<String>,
}

/// Reads the chunk record at `offset` of `file` (`file_len` bytes), decompresses it to exactly
/// its `uncompressed_size` and checks its `uncompressed_crc` (0 = not computed, not checked).
/// Sizes above `limit` bytes are refused before allocating; the fault then says so.
pub(super) fn load_chunk(
    file: &mut File,
    file_len: u64,
    offset: u64,
    limit: u64,
    limit_note: &dyn Fn() -> String,
) -> Result<LoadedChunk, ChunkFault> {
    let head = read_chunk_head(file, file_len, offset)?;
    let (header, body_len, repaired) = settle_chunk_length(&head, offset)?;
    let record_len = RECORD_PREFIX_LEN + body_len;
    let fault = |reason: String| ChunkFault::new(reason, Some(header.clone()), Some(record_len));
    check_chunk_sizes(&header, limit, limit_note).map_err(fault)?;
    // both sizes are now at most `limit` and the compressed size fits in the file
    let records = read_chunk_records(file, offset, &header)?;
    let records = decompress(&header, records).map_err(fault)?;
    check_chunk_crc(&header, &records, repaired.is_some()).map_err(fault)?;
    Ok(LoadedChunk {
        header,
        record_len,
        records,
        repaired,
    })
}

/// The start of a chunk record as found in the file, before its length is trusted.
struct ChunkHead {
    /// The record length field: bytes of the body after the 9-byte prefix.
    body_len: u64,
    /// Bytes of the file after the prefix.
    body_room: u64,
    /// The first bytes of the body (at most a chunk header's worth, less if the file ends).
    head: Vec<u8>,
}

/// Reads the record prefix at `offset` and the first bytes of the body, which hold the chunk
/// header. Refuses a record that is not a chunk or that starts too close to the end.
fn read_chunk_head(file: &mut File, file_len: u64, offset: u64) -> Result<ChunkHead, ChunkFault> {
    let available = file_len.saturating_sub(offset);
    if available < RECORD_PREFIX_LEN {
        return Err(ChunkFault::new(
            "the file ends before the chunk record starts".to_string(),
            None,
            None,
        ));
    }
    file.seek(SeekFrom::Start(offset)).map_err(ChunkFault::io)?;
    let mut prefix = [0u8; RECORD_PREFIX_LEN as usize];
    file.read_exact(&mut prefix).map_err(ChunkFault::io)?;
    if prefix[0] != op::CHUNK {
        return Err(ChunkFault::new(
            format!(
                "no chunk record there (opcode {:#04x} instead of 0x06)",
                prefix[0]
            ),
            None,
            None,
        ));
    }
    let body_len = u64::from_le_bytes(prefix[1..9].try_into().expect("8 bytes"));
    let body_room = available - RECORD_PREFIX_LEN;
    // the header is small; read what is there of it even if the length is bad, for its times
    let head_len = (CHUNK_FIXED_LEN + MAX_COMPRESSION_NAME + 8).min(body_room as usize);
    let mut head = vec![0u8; head_len];
    file.read_exact(&mut head).map_err(ChunkFault::io)?;
    Ok(ChunkHead {
        body_len,
        body_room,
        head,
    })
}

/// Parses the chunk header and decides the body length: the record length field if the
/// header agrees with it, else the length the header's own sizes imply (then the CRC must
/// match later, and the returned note says what was repaired).
fn settle_chunk_length(
    chunk: &ChunkHead,
    offset: u64,
) -> Result<(ChunkHeader, u64, Option<String>), ChunkFault> {
    let ChunkHead {
        body_len,
        body_room,
        ref head,
    } = *chunk;
    // times as the header says, for the warning, even if the record length is wrong
    let lenient = parse_chunk_header(head, None).ok().flatten();
    let fits = body_len <= body_room;
    let strict = if fits {
        parse_chunk_header(head, Some(body_len))
    } else {
        Err(format!(
            "its record length of {body_len} byte(s) runs past the end of the file, where {body_room} byte(s) remain"
        ))
    };
    let reason = match strict {
        Ok(Some(h)) => return Ok((h, body_len, None)),
        Err(r) => r,
        Ok(None) => format!("the record of {body_len} byte(s) is too short for a chunk header"),
    };
    // The record length disagrees with the header. The header's own sizes give the
    // length again; it is used only if the records' CRC then matches (checked later).
    let implied = lenient
        .as_ref()
        .filter(|h| h.uncompressed_crc != 0)
        .and_then(|h| h.header_len.checked_add(h.compressed_size))
        .filter(|&n| n <= body_room && n != body_len);
    match (implied, lenient) {
        (Some(n), Some(h)) => {
            let note = format!(
                "the chunk at byte {offset} has a damaged record length: {reason}; its header's sizes give {n} byte(s) and its CRC matches, so it was read"
            );
            Ok((h, n, Some(note)))
        }
        (_, lenient) => {
            let len = fits.then_some(RECORD_PREFIX_LEN + body_len);
            Err(ChunkFault::new(reason, lenient, len))
        }
    }
}

/// Refuses a chunk whose compressed or uncompressed size is above `limit` bytes, before
/// anything of that size is allocated.
fn check_chunk_sizes(
    header: &ChunkHeader,
    limit: u64,
    limit_note: &dyn Fn() -> String,
) -> Result<(), String> {
    for (what, size) in [
        ("compressed", header.compressed_size),
        ("uncompressed", header.uncompressed_size),
    ] {
        if size > limit {
            return Err(format!(
                "its {what} size of {size} byte(s) is above the limit of {limit} byte(s); {}",
                limit_note()
            ));
        }
    }
    Ok(())
}

/// Reads the compressed records of the chunk at `offset` (sizes already checked).
fn read_chunk_records(
    file: &mut File,
    offset: u64,
    header: &ChunkHeader,
) -> Result<Vec<u8>, ChunkFault> {
    file.seek(SeekFrom::Start(
        offset + RECORD_PREFIX_LEN + header.header_len,
    ))
    .map_err(ChunkFault::io)?;
    let mut compressed = vec![0u8; header.compressed_size as usize];
    file.read_exact(&mut compressed).map_err(ChunkFault::io)?;
    Ok(compressed)
}

/// Checks the records against the header's CRC: always when the length was `repaired`,
/// otherwise only if a CRC was computed (non-zero).
fn check_chunk_crc(header: &ChunkHeader, records: &[u8], repaired: bool) -> Result<(), String> {
    if header.uncompressed_crc != 0 || repaired {
        let crc = crc32fast::hash(records);
        if crc != header.uncompressed_crc {
            return Err(format!(
                "CRC mismatch: the records hash to {crc:#010x}, the chunk header says {:#010x}",
                header.uncompressed_crc
            ));
        }
    }
    Ok(())
}

/// Decompresses the records of a chunk, requiring exactly `uncompressed_size` bytes out.
fn decompress(header: &ChunkHeader, compressed: Vec<u8>) -> Result<Vec<u8>, String> {
    let want = header.uncompressed_size;
    let out = match header.compression.as_str() {
        "" => compressed,
        "zstd" => {
            let dec = zstd::stream::read::Decoder::with_buffer(&compressed[..])
                .map_err(|e| format!("cannot start zstd: {e}"))?;
            read_exactly(dec, want, "zstd")?
        }
        "lz4" => {
            let dec =
                lz4::Decoder::new(&compressed[..]).map_err(|e| format!("cannot start lz4: {e}"))?;
            read_exactly(dec, want, "lz4")?
        }
        other => {
            return Err(format!(
                "unsupported chunk compression `{other}` (this reader knows zstd and lz4)"
            ));
        }
    };
    if out.len() as u64 != want {
        return Err(format!(
            "the records are {} byte(s) long, the chunk header says {want}",
            out.len()
        ));
    }
    Ok(out)
}

/// Reads up to `want + 1` bytes from a decoder: more than `want` or an early end is an error
/// the caller reports. Beyond the first 16 MiB, memory grows with the bytes actually produced,
/// not with `want` (which the file cannot vouch for).
fn read_exactly(dec: impl Read, want: u64, name: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(want.min(1 << 24) as usize);
    dec.take(want + 1)
        .read_to_end(&mut out)
        .map_err(|e| format!("the {name} data does not decompress: {e}"))?;
    if out.len() as u64 > want {
        return Err(format!(
            "the {name} data decompresses to more than the {want} byte(s) the chunk header says"
        ));
    }
    Ok(out)
}

/// One record inside a chunk's uncompressed data (or the data section).
pub(super) struct RawRecord<'a> {
    pub opcode: u8,
    pub body: &'a [u8],
}

/// Splits the records of a chunk's uncompressed data or of the summary section (`what` names it
/// in errors); a length past the end or an invalid opcode is an error and ends the iteration.
pub(super) fn split_records<'a>(
    data: &'a [u8],
    what: &'static str,
) -> impl Iterator<Item = Result<RawRecord<'a>, String>> {
    let mut pos = 0usize;
    let mut failed = false;
    std::iter::from_fn(move || {
        if failed || pos >= data.len() {
            return None;
        }
        let rest = &data[pos..];
        if rest.len() < RECORD_PREFIX_LEN as usize {
            failed = true;
            return Some(Err(format!(
                "the {what} ends with {} stray byte(s)",
                rest.len()
            )));
        }
        let opcode = rest[0];
        let len = u64::from_le_bytes(rest[1..9].try_into().expect("8 bytes"));
        let room = (rest.len() - RECORD_PREFIX_LEN as usize) as u64;
        if len > room || !known_opcode(opcode) {
            failed = true;
            return Some(Err(format!(
                "the record at byte {pos} of the {what} (opcode {opcode:#04x}) claims {len} byte(s), {room} remain"
            )));
        }
        let body = &rest[9..9 + len as usize];
        pos += 9 + len as usize;
        Some(Ok(RawRecord { opcode, body }))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_longer_than_its_record_is_an_error() {
        let mut body = vec![1, 0];
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(b"abc");
        let e = parse_schema(&body).unwrap_err();
        assert!(e.contains("claims 4294967295"), "{e}");
    }

    #[test]
    fn records_split_and_stop_at_a_bad_length() {
        let mut data = vec![op::MESSAGE];
        data.extend_from_slice(&2u64.to_le_bytes());
        data.extend_from_slice(&[7, 7]);
        data.push(op::MESSAGE);
        data.extend_from_slice(&(1u64 << 40).to_le_bytes());
        let out: Vec<_> = split_records(&data, "chunk").collect();
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].as_ref().unwrap().body, &[7, 7]);
        assert!(out[1].is_err());
    }

    #[test]
    fn chunk_header_with_an_impossible_compressed_size_is_rejected() {
        let mut head = Vec::new();
        for v in [1u64, 2, 100] {
            head.extend_from_slice(&v.to_le_bytes());
        }
        head.extend_from_slice(&0u32.to_le_bytes());
        head.extend_from_slice(&4u32.to_le_bytes());
        head.extend_from_slice(b"zstd");
        head.extend_from_slice(&1000u64.to_le_bytes());
        let len = head.len() as u64;
        assert!(
            parse_chunk_header(&head, Some(len + 1000))
                .unwrap()
                .is_some()
        );
        assert!(parse_chunk_header(&head, Some(len + 999)).is_err());
        assert!(parse_chunk_header(&head, None).unwrap().is_some());
        assert!(
            parse_chunk_header(&head[..20], Some(len + 1000))
                .unwrap()
                .is_none()
        );
    }
}
