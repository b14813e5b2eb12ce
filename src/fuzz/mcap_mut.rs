//! MCAP-aware mutations: record length fields and opcodes, whole records
//! (delete, duplicate, swap), chunk fields (sizes, CRC, compression), the
//! footer's summary offsets and, inside uncompressed chunks, the inner
//! records and the CDR payloads of messages (with the lengths around a
//! shortened payload fixed up). After a mutation the CRCs are usually zeroed
//! (MCAP's "not computed"), so the reader gets past its CRC checks to the
//! code behind them.
//!
//! Layout (MCAP spec): magic (8 bytes), then records `opcode: u8, length: u64 LE, body`;
//! the file ends with the magic again.

use super::mutate::{Rng, interesting, put_uint, rand_len};
use rand::RngExt;
use std::ops::Range;

const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_DATA_END: u8 = 0x0f;

/// Bytes before the first record.
const MAGIC_LEN: usize = 8;
/// Opcode plus length field.
const RECORD_HEADER: usize = 9;
/// Channel id, sequence, log time, publish time.
const MESSAGE_HEADER: usize = 2 + 4 + 8 + 8;

/// One record: where it starts (its opcode), the opcode and its body.
#[derive(Debug, Clone, PartialEq)]
struct Rec {
    start: usize,
    op: u8,
    body: Range<usize>,
}

/// The records in `data[from..to]`, until one does not fit.
fn records(data: &[u8], from: usize, to: usize) -> Vec<Rec> {
    let mut out = Vec::new();
    let mut pos = from;
    while pos + RECORD_HEADER <= to && out.len() < 1 << 20 {
        let len = read_u64(data, pos + 1);
        let body_start = pos + RECORD_HEADER;
        let Some(end) = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l))
            .filter(|&e| e <= to)
        else {
            break;
        };
        out.push(Rec {
            start: pos,
            op: data[pos],
            body: body_start..end,
        });
        pos = end;
    }
    out
}

fn read_u64(data: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(data[at..at + 8].try_into().expect("8 bytes"))
}

fn read_u32(data: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(data[at..at + 4].try_into().expect("4 bytes"))
}

/// Field offsets of a chunk record's body.
struct ChunkLayout {
    /// `uncompressed_size: u64`.
    size: usize,
    /// `uncompressed_crc: u32`.
    crc: usize,
    /// The compression string, without its u32 length prefix.
    compression: Range<usize>,
    /// `records` length (u64) field.
    records_len: usize,
    /// The (compressed) records.
    records: Range<usize>,
}

fn chunk_layout(data: &[u8], rec: &Rec) -> Option<ChunkLayout> {
    let b = rec.body.start;
    let end = rec.body.end;
    if b + 32 > end {
        return None;
    }
    let clen = read_u32(data, b + 28) as usize;
    let comp_start = b + 32;
    let records_len = comp_start.checked_add(clen)?;
    if records_len + 8 > end {
        return None;
    }
    let rlen = usize::try_from(read_u64(data, records_len)).ok()?;
    let rstart = records_len + 8;
    let rend = rstart.checked_add(rlen).filter(|&e| e <= end)?;
    Some(ChunkLayout {
        size: b + 16,
        crc: b + 24,
        compression: comp_start..records_len,
        records_len,
        records: rstart..rend,
    })
}

/// One MCAP-aware mutation; false if `data` has no records to work on.
pub fn mutate(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    if data.len() < MAGIC_LEN + RECORD_HEADER {
        return false;
    }
    let recs = records(data, MAGIC_LEN, data.len());
    if recs.is_empty() {
        return false;
    }
    let applied = match rng.random_range(0..10u32) {
        0 => set_length(data, &recs, rng),
        1 => set_opcode(data, &recs, rng),
        2 => delete_record(data, &recs, rng),
        3 => duplicate_record(data, &recs, rng),
        4 => swap_records(data, &recs, rng),
        5 => chunk_field(data, &recs, rng),
        6 | 7 => inner(data, &recs, rng),
        8 => record_field(data, &recs, rng),
        _ => footer_field(data, &recs, rng),
    };
    if applied && rng.random_bool(0.7) {
        zero_crcs(data);
    }
    applied
}

fn pick_rec<'a>(recs: &'a [Rec], rng: &mut Rng) -> &'a Rec {
    &recs[rng.random_range(0..recs.len())]
}

fn set_length(data: &mut [u8], recs: &[Rec], rng: &mut Rng) -> bool {
    let r = pick_rec(recs, rng);
    let len = r.body.len();
    let v = if rng.random_bool(0.5) {
        let l = len as u64;
        [
            0,
            l.saturating_sub(1),
            l + 1,
            l + 8,
            l * 2,
            l + (1 << 32),
            data.len() as u64,
        ][rng.random_range(0..7)]
    } else {
        interesting(rng, 8, len)
    };
    put_uint(data, r.start + 1, v, 8, false);
    true
}

fn set_opcode(data: &mut [u8], recs: &[Rec], rng: &mut Rng) -> bool {
    let r = pick_rec(recs, rng);
    data[r.start] = match rng.random_range(0..3u32) {
        0 => rng.random_range(0x00..=0x10),
        1 => [0x7f, 0x80, 0xff][rng.random_range(0..3)],
        _ => rng.random(),
    };
    true
}

fn delete_record(data: &mut Vec<u8>, recs: &[Rec], rng: &mut Rng) -> bool {
    let r = pick_rec(recs, rng);
    data.drain(r.start..r.body.end);
    true
}

fn duplicate_record(data: &mut Vec<u8>, recs: &[Rec], rng: &mut Rng) -> bool {
    let r = pick_rec(recs, rng).clone();
    let copy = data[r.start..r.body.end].to_vec();
    let at = if rng.random_bool(0.6) {
        r.body.end
    } else {
        pick_rec(recs, rng).start
    };
    let times = if rng.random_bool(0.9) {
        1
    } else {
        rand_len(rng, 64)
    };
    data.splice(at..at, copy.repeat(times));
    true
}

fn swap_records(data: &mut Vec<u8>, recs: &[Rec], rng: &mut Rng) -> bool {
    if recs.len() < 2 {
        return false;
    }
    let a = rng.random_range(0..recs.len() - 1);
    let b = if rng.random_bool(0.5) {
        a + 1
    } else {
        rng.random_range(a + 1..recs.len())
    };
    let (ra, rb) = (&recs[a], &recs[b]);
    let mut out = data[..ra.start].to_vec();
    out.extend_from_slice(&data[rb.start..rb.body.end]);
    out.extend_from_slice(&data[ra.body.end..rb.start]);
    out.extend_from_slice(&data[ra.start..ra.body.end]);
    out.extend_from_slice(&data[rb.body.end..]);
    *data = out;
    true
}

fn chunks(data: &[u8], recs: &[Rec]) -> Vec<(Rec, ChunkLayout)> {
    recs.iter()
        .filter(|r| r.op == OP_CHUNK)
        .filter_map(|r| chunk_layout(data, r).map(|l| (r.clone(), l)))
        .collect()
}

fn chunk_field(data: &mut Vec<u8>, recs: &[Rec], rng: &mut Rng) -> bool {
    let cs = chunks(data, recs);
    if cs.is_empty() {
        return false;
    }
    let (rec, lay) = &cs[rng.random_range(0..cs.len())];
    match rng.random_range(0..4u32) {
        0 => {
            let size = read_u64(data, lay.size) as usize;
            let v = interesting(rng, 8, size);
            put_uint(data, lay.size, v, 8, false);
        }
        1 => {
            let v = if rng.random_bool(0.5) {
                0
            } else {
                rng.random::<u32>()
            };
            put_uint(data, lay.crc, u64::from(v), 4, false);
        }
        2 => {
            let len = lay.records.len();
            let v = interesting(rng, 8, len);
            put_uint(data, lay.records_len, v, 8, false);
        }
        _ => {
            // another compression name: rewrite the string and its length, and the
            // record length around it
            let name: &[u8] =
                [&b""[..], b"zstd", b"lz4", b"none", b"gzip", b"zstd\0"][rng.random_range(0..6)];
            let old = lay.compression.len();
            let prefix = lay.compression.start - 4;
            data.splice(lay.compression.clone(), name.iter().copied());
            put_uint(data, prefix, name.len() as u64, 4, false);
            let body = (rec.body.len() + name.len()).saturating_sub(old) as u64;
            put_uint(data, rec.start + 1, body, 8, false);
        }
    }
    true
}

/// Mutations inside an uncompressed chunk: an inner record's length, a field of a
/// schema or channel record, or a message's CDR payload.
fn inner(data: &mut Vec<u8>, recs: &[Rec], rng: &mut Rng) -> bool {
    let cs: Vec<(Rec, ChunkLayout)> = chunks(data, recs)
        .into_iter()
        .filter(|(_, l)| l.compression.is_empty())
        .collect();
    if cs.is_empty() {
        return false;
    }
    let (chunk, lay) = &cs[rng.random_range(0..cs.len())];
    let inner = records(data, lay.records.start, lay.records.end);
    if inner.is_empty() {
        return false;
    }
    let messages: Vec<&Rec> = inner
        .iter()
        .filter(|r| r.op == OP_MESSAGE && r.body.len() > MESSAGE_HEADER + 4)
        .collect();
    let choice = rng.random_range(0..10u32);
    if choice < 6 && !messages.is_empty() {
        let m = messages[rng.random_range(0..messages.len())].clone();
        if choice == 0 {
            return shorten_payload(data, chunk, lay, &m, rng);
        }
        let payload = m.body.start + MESSAGE_HEADER..m.body.end;
        cdr_payload(&mut data[payload], rng);
        return true;
    }
    let r = pick_rec(&inner, rng).clone();
    if choice < 8 {
        let v = interesting(rng, 8, r.body.len());
        put_uint(data, r.start + 1, v, 8, false);
    } else if matches!(r.op, OP_SCHEMA | OP_CHANNEL) && r.body.len() >= 8 {
        // string / map length prefixes are u32 fields
        let at = r.body.start + rng.random_range(0..=r.body.len() - 4);
        let v = interesting(rng, 4, r.body.len());
        put_uint(data, at, v, 4, false);
    } else {
        let range = if r.body.is_empty() {
            r.start..r.start + 1
        } else {
            r.body.clone()
        };
        let at = rng.random_range(range);
        data[at] ^= 1 << rng.random_range(0..8u32);
    }
    true
}

/// Mutates a CDR payload in place: the encapsulation header, an aligned u32 (sequence and
/// string lengths), an aligned float set to NaN / infinity / huge, or a byte.
fn cdr_payload(p: &mut [u8], rng: &mut Rng) {
    let n = p.len();
    match rng.random_range(0..5u32) {
        0 => {
            // representation id: 0x0001 CDR_LE, 0x0000 CDR_BE, others unknown
            p[1] = [0x00, 0x01, 0x02, 0x03, 0xff][rng.random_range(0..5)];
        }
        1 | 2 if n >= 8 => {
            let slots = (n - 4) / 4;
            let at = 4 + 4 * rng.random_range(0..slots);
            let v = interesting(rng, 4, n);
            put_uint(p, at, v, 4, false);
        }
        3 if n >= 12 => {
            let specials_f64 = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e308, -0.0];
            let specials_f32 = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 3.4e38, -0.0];
            if rng.random_bool(0.5) {
                let at = 4 + 8 * rng.random_range(0..(n - 4) / 8);
                let v = specials_f64[rng.random_range(0..5)];
                p[at..at + 8].copy_from_slice(&v.to_le_bytes());
            } else {
                let at = 4 + 4 * rng.random_range(0..(n - 4) / 4);
                let v = specials_f32[rng.random_range(0..5)];
                p[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        _ => {
            let at = rng.random_range(0..n);
            p[at] = rng.random();
        }
    }
}

/// Cuts the end off a message payload and fixes the message, chunk-records, chunk-size and
/// chunk-record lengths, so the reader decodes a truncated CDR message.
fn shorten_payload(
    data: &mut Vec<u8>,
    chunk: &Rec,
    lay: &ChunkLayout,
    m: &Rec,
    rng: &mut Rng,
) -> bool {
    let payload = m.body.len() - MESSAGE_HEADER;
    let cut = rand_len(rng, payload);
    let at = m.body.end - cut;
    data.drain(at..m.body.end);
    let sub = |data: &mut Vec<u8>, field: usize| {
        let v = read_u64(data, field).wrapping_sub(cut as u64);
        put_uint(data, field, v, 8, false);
    };
    sub(data, m.start + 1);
    sub(data, lay.records_len);
    sub(data, lay.size);
    sub(data, chunk.start + 1);
    true
}

/// An interesting value at an aligned offset inside a random record's body (summary
/// records hold offsets and counts: chunk indexes, statistics, summary offsets).
fn record_field(data: &mut [u8], recs: &[Rec], rng: &mut Rng) -> bool {
    let r = pick_rec(recs, rng);
    let width = [2usize, 4, 8][rng.random_range(0..3)];
    if r.body.len() < width {
        return false;
    }
    let slots = (r.body.len() - width) / width + 1;
    let at = r.body.start + width * rng.random_range(0..slots);
    let v = interesting(rng, width, data.len());
    put_uint(data, at, v, width, false);
    true
}

/// The footer's `summary_start` / `summary_offset_start` / `summary_crc`.
fn footer_field(data: &mut [u8], recs: &[Rec], rng: &mut Rng) -> bool {
    let Some(f) = recs
        .iter()
        .find(|r| r.op == OP_FOOTER && r.body.len() >= 20)
    else {
        return false;
    };
    let field = f.body.start + 8 * rng.random_range(0..3);
    if field == f.body.start + 16 {
        put_uint(data, field, u64::from(rng.random::<u32>()), 4, false);
        return true;
    }
    let v = match rng.random_range(0..3u32) {
        0 => pick_rec(recs, rng).start as u64,
        1 => data.len() as u64,
        _ => interesting(rng, 8, data.len()),
    };
    put_uint(data, field, v, 8, false);
    true
}

/// Zeroes every chunk CRC, the data-section CRC and the summary CRC ("not computed").
fn zero_crcs(data: &mut [u8]) {
    let recs = records(data, MAGIC_LEN, data.len());
    for r in &recs {
        match r.op {
            OP_CHUNK => {
                if let Some(l) = chunk_layout(data, r) {
                    put_uint(data, l.crc, 0, 4, false);
                }
            }
            OP_DATA_END if r.body.len() >= 4 => put_uint(data, r.body.start, 0, 4, false),
            OP_FOOTER if r.body.len() >= 20 => put_uint(data, r.body.start + 16, 0, 4, false),
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A file with one uncompressed chunk holding one message, and a footer.
    fn tiny_mcap() -> Vec<u8> {
        let rec = |op: u8, body: &[u8]| {
            let mut v = vec![op];
            v.extend_from_slice(&(body.len() as u64).to_le_bytes());
            v.extend_from_slice(body);
            v
        };
        let mut msg = vec![0u8; MESSAGE_HEADER];
        msg.extend_from_slice(&[0, 1, 0, 0, 5, 0, 0, 0, b'h', b'e', b'l', b'l', b'o', 0]);
        let inner = rec(OP_MESSAGE, &msg);
        let mut chunk = vec![0u8; 16];
        chunk.extend_from_slice(&(inner.len() as u64).to_le_bytes());
        chunk.extend_from_slice(&0x1234_5678u32.to_le_bytes());
        chunk.extend_from_slice(&0u32.to_le_bytes()); // compression ""
        chunk.extend_from_slice(&(inner.len() as u64).to_le_bytes());
        chunk.extend_from_slice(&inner);
        let mut f = b"\x89MCAP0\r\n".to_vec();
        f.extend(rec(OP_CHUNK, &chunk));
        f.extend(rec(OP_FOOTER, &[0u8; 20]));
        f.extend_from_slice(b"\x89MCAP0\r\n");
        f
    }

    #[test]
    fn records_and_chunk_fields_are_found() {
        let f = tiny_mcap();
        let recs = records(&f, MAGIC_LEN, f.len());
        assert_eq!(recs.iter().map(|r| r.op).collect::<Vec<_>>(), [6, 2]);
        let lay = chunk_layout(&f, &recs[0]).expect("chunk layout");
        assert_eq!(read_u32(&f, lay.crc), 0x1234_5678);
        let inner = records(&f, lay.records.start, lay.records.end);
        assert_eq!(inner.len(), 1);
        assert_eq!(inner[0].op, OP_MESSAGE);
    }

    #[test]
    fn a_shortened_payload_keeps_every_length_consistent() {
        use rand::SeedableRng;
        let mut f = tiny_mcap();
        let recs = records(&f, MAGIC_LEN, f.len());
        let lay = chunk_layout(&f, &recs[0]).expect("chunk layout");
        let m = records(&f, lay.records.start, lay.records.end)[0].clone();
        let before = f.len();
        let mut rng = Rng::seed_from_u64(7);
        assert!(shorten_payload(
            &mut f,
            &recs[0].clone(),
            &lay,
            &m,
            &mut rng
        ));
        assert!(f.len() < before);
        // the file still parses into the same records, with one shorter message
        let recs2 = records(&f, MAGIC_LEN, f.len());
        assert_eq!(recs2.iter().map(|r| r.op).collect::<Vec<_>>(), [6, 2]);
        let lay2 = chunk_layout(&f, &recs2[0]).expect("chunk layout");
        assert_eq!(read_u64(&f, lay2.size) as usize, lay2.records.len());
        let inner = records(&f, lay2.records.start, lay2.records.end);
        assert_eq!(inner.len(), 1);
        assert_eq!(inner[0].body.len(), m.body.len() - (before - f.len()));
    }

    #[test]
    fn zeroing_crcs_clears_the_chunk_crc() {
        let mut f = tiny_mcap();
        zero_crcs(&mut f);
        let recs = records(&f, MAGIC_LEN, f.len());
        let lay = chunk_layout(&f, &recs[0]).expect("chunk layout");
        assert_eq!(read_u32(&f, lay.crc), 0);
    }
}
