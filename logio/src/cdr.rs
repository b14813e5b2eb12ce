//! A small CDR (XCDR1, "plain CDR") encoder and decoder for ROS 2 messages.
//!
//! Wire format, as used by the ROS 2 middlewares for `cdr` message encoding:
//! - a 4-byte encapsulation header: `00 01 00 00` for little-endian (what we write),
//!   `00 00 00 00` for big-endian (accepted on read);
//! - every primitive is aligned to its own size (1, 2, 4 or 8 bytes), the alignment being
//!   relative to the first byte *after* the encapsulation header;
//! - a string is a `u32` length that counts the terminating NUL, the bytes, then the NUL;
//! - a sequence (`T[]`) is a `u32` element count followed by the elements;
//! - a fixed array (`T[N]`) is the N elements without a count.
//!
//! Decoding never panics: short or garbage input gives a [`CdrError`]. Every length read from
//! the input is checked against the bytes that remain and against a limit
//! ([`MAX_SEQUENCE_LEN`], [`MAX_STRING_LEN`]; see [`CdrReader::with_limits`]) before anything is
//! allocated, and a sequence never reserves more than [`MAX_PREALLOC_BYTES`] up front, so a
//! corrupt count costs no more memory than the elements actually decoded.

use thiserror::Error;

/// Length of the encapsulation header that starts every CDR message.
pub const ENCAPSULATION_LEN: usize = 4;

/// Default limit on the element count of one sequence (`T[]`): 2^28 (268 435 456) elements,
/// e.g. 1 GiB of `float32`. Raise it with [`CdrReader::with_limits`].
pub const MAX_SEQUENCE_LEN: usize = 1 << 28;

/// Default limit on the length of one string, in bytes (NUL included): 64 MiB. Raise it with
/// [`CdrReader::with_limits`].
pub const MAX_STRING_LEN: usize = 1 << 26;

/// Most bytes a sequence reserves before its elements are decoded (64 KiB); longer sequences
/// grow as elements arrive.
pub const MAX_PREALLOC_BYTES: usize = 1 << 16;

/// Errors from decoding a CDR buffer.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CdrError {
    /// The buffer ended before the message did.
    #[error(
        "CDR message is truncated: needed {needed} more byte(s) at offset {offset} but only {available} remain (is the file cut short, or is this the wrong message type?)"
    )]
    Truncated {
        /// Offset (from the end of the encapsulation header) where the read started.
        offset: usize,
        /// Bytes the read needed.
        needed: usize,
        /// Bytes that were left.
        available: usize,
    },
    /// The buffer is shorter than the 4-byte encapsulation header.
    #[error("CDR message of {0} byte(s) is too short for the 4-byte encapsulation header")]
    NoHeader(usize),
    /// The encapsulation header names a representation this decoder does not read.
    #[error(
        "unsupported CDR encapsulation {0:02x} {1:02x}: only plain CDR (00 00 big-endian, 00 01 little-endian) is supported"
    )]
    UnsupportedEncapsulation(u8, u8),
    /// A string's length field is zero or its last byte is not NUL.
    #[error("malformed CDR string at offset {offset}: {reason}")]
    BadString {
        /// Offset of the string's length field.
        offset: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A sequence or string is longer than the decoder's limit.
    #[error(
        "CDR {what} at offset {offset} claims a length of {len}, above the decoder's limit of {limit} (logio::cdr::{constant}); if the message really is that large, decode it with CdrReader::with_limits"
    )]
    LimitExceeded {
        /// `"sequence"` (length in elements) or `"string"` (length in bytes).
        what: &'static str,
        /// Offset of the length field.
        offset: usize,
        /// Claimed length.
        len: u32,
        /// Limit in force.
        limit: usize,
        /// Name of the constant holding the default limit.
        constant: &'static str,
    },
    /// A sequence claims more elements than the remaining bytes could hold.
    #[error(
        "CDR sequence at offset {offset} claims {count} element(s) of at least {min_size} byte(s) each, but only {available} byte(s) remain"
    )]
    SequenceTooLong {
        /// Offset of the count field.
        offset: usize,
        /// Claimed element count.
        count: u32,
        /// Smallest wire size of one element.
        min_size: usize,
        /// Bytes left after the count.
        available: usize,
    },
}

/// Writes one little-endian CDR message, encapsulation header included.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// A writer holding only the little-endian encapsulation header `00 01 00 00`.
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// Like [`CdrWriter::new`] with room for `capacity` payload bytes.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + ENCAPSULATION_LEN);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self { buf }
    }

    /// Clears the payload, keeping the header and the allocation (for reuse in loops).
    pub fn clear(&mut self) {
        self.buf.truncate(ENCAPSULATION_LEN);
    }

    /// Payload bytes written so far (header excluded).
    pub fn payload_len(&self) -> usize {
        self.buf.len() - ENCAPSULATION_LEN
    }

    /// The whole message, header included.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }

    /// Consumes the writer, returning the whole message, header included.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }

    /// Pads with zeros so that the payload length is a multiple of `n`.
    #[inline]
    pub fn align(&mut self, n: usize) {
        let rem = self.payload_len() % n;
        if rem != 0 {
            self.buf.resize(self.buf.len() + (n - rem), 0);
        }
    }

    /// Writes a `uint8`/`byte`/`char`.
    #[inline]
    pub fn write_u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// Writes an `int8`.
    #[inline]
    pub fn write_i8(&mut self, v: i8) {
        self.buf.push(v as u8);
    }
    /// Writes a `bool` as one byte, 0 or 1.
    #[inline]
    pub fn write_bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }
    /// Writes a `uint16`.
    #[inline]
    pub fn write_u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes an `int16`.
    #[inline]
    pub fn write_i16(&mut self, v: i16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `uint32`.
    #[inline]
    pub fn write_u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes an `int32`.
    #[inline]
    pub fn write_i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `uint64`.
    #[inline]
    pub fn write_u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes an `int64`.
    #[inline]
    pub fn write_i64(&mut self, v: i64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float32`.
    #[inline]
    pub fn write_f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float64`.
    #[inline]
    pub fn write_f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// Writes a sequence count.
    ///
    /// # Panics
    /// If `n` exceeds `u32::MAX` (a ROS 2 sequence cannot be that long).
    #[inline]
    pub fn write_len(&mut self, n: usize) {
        let n = u32::try_from(n).expect("a CDR sequence or string holds at most u32::MAX elements");
        self.write_u32(n);
    }

    /// Writes a `string`: length including the NUL, the bytes, the NUL.
    pub fn write_string(&mut self, s: &str) {
        self.write_len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// Writes a `float32[]` in one go (same bytes as element-wise writes).
    pub fn write_f32_seq(&mut self, v: &[f32]) {
        self.write_len(v.len());
        self.buf.reserve(v.len() * 4);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
    }
}

/// Reads one CDR message (either byte order), checking every length against the buffer.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    pos: usize,
    big_endian: bool,
    max_sequence_len: usize,
    max_string_len: usize,
}

macro_rules! read_prim {
    ($name:ident, $t:ty, $n:expr, $doc:expr) => {
        #[doc = $doc]
        #[inline]
        pub fn $name(&mut self) -> Result<$t, CdrError> {
            self.align($n)?;
            let b: [u8; $n] = self.take_array()?;
            Ok(if self.big_endian {
                <$t>::from_be_bytes(b)
            } else {
                <$t>::from_le_bytes(b)
            })
        }
    };
}

impl<'a> CdrReader<'a> {
    /// Parses the encapsulation header of `bytes` and positions the reader after it.
    pub fn new(bytes: &'a [u8]) -> Result<Self, CdrError> {
        if bytes.len() < ENCAPSULATION_LEN {
            return Err(CdrError::NoHeader(bytes.len()));
        }
        let big_endian = match (bytes[0], bytes[1]) {
            (0x00, 0x00) => true,
            (0x00, 0x01) => false,
            (a, b) => return Err(CdrError::UnsupportedEncapsulation(a, b)),
        };
        Ok(Self {
            data: &bytes[ENCAPSULATION_LEN..],
            pos: 0,
            big_endian,
            max_sequence_len: MAX_SEQUENCE_LEN,
            max_string_len: MAX_STRING_LEN,
        })
    }

    /// Replaces the limits [`MAX_SEQUENCE_LEN`] (elements per sequence) and [`MAX_STRING_LEN`]
    /// (bytes per string, NUL included). Lengths are still checked against the bytes left.
    pub fn with_limits(mut self, max_sequence_len: usize, max_string_len: usize) -> Self {
        self.max_sequence_len = max_sequence_len;
        self.max_string_len = max_string_len;
        self
    }

    /// True if the message is big-endian.
    pub fn is_big_endian(&self) -> bool {
        self.big_endian
    }

    /// Current offset from the end of the encapsulation header.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn truncated(&self, needed: usize) -> CdrError {
        CdrError::Truncated {
            offset: self.pos,
            needed,
            available: self.remaining(),
        }
    }

    /// Skips padding so the offset is a multiple of `n`.
    #[inline]
    pub fn align(&mut self, n: usize) -> Result<(), CdrError> {
        let rem = self.pos % n;
        if rem != 0 {
            let pad = n - rem;
            if self.remaining() < pad {
                return Err(self.truncated(pad));
            }
            self.pos += pad;
        }
        Ok(())
    }

    /// Takes the next `n` bytes.
    #[inline]
    pub fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        if self.remaining() < n {
            return Err(self.truncated(n));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    #[inline]
    fn take_array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let s = self.take(N)?;
        let mut out = [0u8; N];
        out.copy_from_slice(s);
        Ok(out)
    }

    /// Reads a `uint8`.
    #[inline]
    pub fn read_u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }
    /// Reads an `int8`.
    #[inline]
    pub fn read_i8(&mut self) -> Result<i8, CdrError> {
        Ok(self.take(1)?[0] as i8)
    }
    /// Reads a `bool` (any non-zero byte is true).
    #[inline]
    pub fn read_bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.take(1)?[0] != 0)
    }
    read_prim!(read_u16, u16, 2, "Reads a `uint16`.");
    read_prim!(read_i16, i16, 2, "Reads an `int16`.");
    read_prim!(read_u32, u32, 4, "Reads a `uint32`.");
    read_prim!(read_i32, i32, 4, "Reads an `int32`.");
    read_prim!(read_u64, u64, 8, "Reads a `uint64`.");
    read_prim!(read_i64, i64, 8, "Reads an `int64`.");
    read_prim!(read_f32, f32, 4, "Reads a `float32`.");
    read_prim!(read_f64, f64, 8, "Reads a `float64`.");

    /// Reads a sequence count and checks it against the limit and that `count * min_size`
    /// bytes can still follow, so a garbage count can never trigger a huge allocation.
    pub fn read_len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        self.align(4)?;
        let offset = self.pos;
        let count = self.read_u32()?;
        if count as usize > self.max_sequence_len {
            return Err(CdrError::LimitExceeded {
                what: "sequence",
                offset,
                len: count,
                limit: self.max_sequence_len,
                constant: "MAX_SEQUENCE_LEN",
            });
        }
        let min_size = min_size.max(1);
        let available = self.remaining();
        if (count as usize).saturating_mul(min_size) > available {
            return Err(CdrError::SequenceTooLong {
                offset,
                count,
                min_size,
                available,
            });
        }
        Ok(count as usize)
    }

    /// Reads a `string`. Invalid UTF-8 is replaced with U+FFFD rather than rejected, so a
    /// stray byte in a real robot's frame id does not make the whole message unreadable.
    /// A length of 0 (written by some encoders for the empty string) reads as "".
    pub fn read_string(&mut self) -> Result<String, CdrError> {
        self.align(4)?;
        let offset = self.pos;
        let len32 = self.read_u32()?;
        let len = len32 as usize;
        if len == 0 {
            return Ok(String::new());
        }
        if len > self.max_string_len {
            return Err(CdrError::LimitExceeded {
                what: "string",
                offset,
                len: len32,
                limit: self.max_string_len,
                constant: "MAX_STRING_LEN",
            });
        }
        let bytes = self.take(len)?;
        let (body, last) = bytes.split_at(len - 1);
        if last != [0] {
            return Err(CdrError::BadString {
                offset,
                reason: "missing NUL terminator",
            });
        }
        Ok(String::from_utf8_lossy(body).into_owned())
    }

    /// Reads a `float32[]`.
    pub fn read_f32_seq(&mut self) -> Result<Vec<f32>, CdrError> {
        let n = self.read_len(4)?;
        let bytes = self.take(n * 4)?;
        let be = self.big_endian;
        Ok(bytes
            .chunks_exact(4)
            .map(|c| {
                let b = [c[0], c[1], c[2], c[3]];
                if be {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                }
            })
            .collect())
    }
}

/// A value with a CDR wire representation: primitives, strings, sequences, fixed arrays and
/// ROS 2 message structs.
pub trait CdrCodec: Sized {
    /// The fewest bytes one value can take on the wire (used to reject impossible sequence
    /// counts before allocating).
    const MIN_WIRE_SIZE: usize;
    /// Appends the value.
    fn write_cdr(&self, w: &mut CdrWriter);
    /// Reads a value.
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;
}

macro_rules! prim_codec {
    ($t:ty, $size:expr, $w:ident, $r:ident) => {
        impl CdrCodec for $t {
            const MIN_WIRE_SIZE: usize = $size;
            #[inline]
            fn write_cdr(&self, w: &mut CdrWriter) {
                w.$w(*self);
            }
            #[inline]
            fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                r.$r()
            }
        }
    };
}

prim_codec!(u8, 1, write_u8, read_u8);
prim_codec!(i8, 1, write_i8, read_i8);
prim_codec!(bool, 1, write_bool, read_bool);
prim_codec!(u16, 2, write_u16, read_u16);
prim_codec!(i16, 2, write_i16, read_i16);
prim_codec!(u32, 4, write_u32, read_u32);
prim_codec!(i32, 4, write_i32, read_i32);
prim_codec!(u64, 8, write_u64, read_u64);
prim_codec!(i64, 8, write_i64, read_i64);
prim_codec!(f32, 4, write_f32, read_f32);
prim_codec!(f64, 8, write_f64, read_f64);

impl CdrCodec for String {
    const MIN_WIRE_SIZE: usize = 4;
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_string(self);
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        r.read_string()
    }
}

impl<T: CdrCodec> CdrCodec for Vec<T> {
    const MIN_WIRE_SIZE: usize = 4;
    fn write_cdr(&self, w: &mut CdrWriter) {
        w.write_len(self.len());
        for x in self {
            x.write_cdr(w);
        }
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let n = r.read_len(T::MIN_WIRE_SIZE)?;
        // in memory an element can be larger than on the wire (a String is 24 bytes, its
        // shortest encoding 4): reserve a bounded amount and let real elements grow the rest
        let mut out = Vec::with_capacity(n.min(MAX_PREALLOC_BYTES / size_of::<T>().max(1)));
        for _ in 0..n {
            out.push(T::read_cdr(r)?);
        }
        Ok(out)
    }
}

impl<T: CdrCodec + Copy + Default, const N: usize> CdrCodec for [T; N] {
    const MIN_WIRE_SIZE: usize = T::MIN_WIRE_SIZE * N;
    fn write_cdr(&self, w: &mut CdrWriter) {
        for x in self {
            x.write_cdr(w);
        }
    }
    fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let mut out = [T::default(); N];
        for x in &mut out {
            *x = T::read_cdr(r)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_is_relative_to_payload_start() {
        let mut w = CdrWriter::new();
        w.write_u8(7);
        w.write_f64(1.0);
        let b = w.into_bytes();
        // header, one byte, 7 bytes padding, 8 bytes of f64
        assert_eq!(b.len(), 4 + 1 + 7 + 8);
        assert_eq!(&b[..5], &[0, 1, 0, 0, 7]);
        assert!(b[5..12].iter().all(|&x| x == 0));
        assert_eq!(&b[12..], &1.0f64.to_le_bytes());
    }

    #[test]
    fn big_endian_reads() {
        let mut b = vec![0, 0, 0, 0];
        b.extend_from_slice(&0x01020304u32.to_be_bytes());
        b.extend_from_slice(&[0, 0, 0, 0]); // pad to 8
        b.extend_from_slice(&2.5f64.to_be_bytes());
        b.extend_from_slice(&3u32.to_be_bytes());
        b.extend_from_slice(b"ab\0");
        let mut r = CdrReader::new(&b).unwrap();
        assert!(r.is_big_endian());
        assert_eq!(r.read_u32().unwrap(), 0x01020304);
        assert_eq!(r.read_f64().unwrap(), 2.5);
        assert_eq!(r.read_string().unwrap(), "ab");
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn huge_sequence_count_is_rejected_without_allocating() {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(
            Vec::<f64>::read_cdr(&mut r),
            Err(CdrError::LimitExceeded {
                what: "sequence",
                limit: MAX_SEQUENCE_LEN,
                ..
            })
        ));
        // under the limit but more than the bytes left
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&1000u32.to_le_bytes());
        b.extend_from_slice(&[0; 16]);
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(
            Vec::<f64>::read_cdr(&mut r),
            Err(CdrError::SequenceTooLong {
                count: 1000,
                available: 16,
                ..
            })
        ));
    }

    #[test]
    fn string_without_nul_is_rejected() {
        let mut b = vec![0, 1, 0, 0];
        b.extend_from_slice(&2u32.to_le_bytes());
        b.extend_from_slice(b"ab");
        let mut r = CdrReader::new(&b).unwrap();
        assert!(matches!(r.read_string(), Err(CdrError::BadString { .. })));
    }

    #[test]
    fn unsupported_encapsulation() {
        assert!(matches!(
            CdrReader::new(&[0, 7, 0, 0]),
            Err(CdrError::UnsupportedEncapsulation(0, 7))
        ));
        assert!(matches!(
            CdrReader::new(&[0, 1]),
            Err(CdrError::NoHeader(2))
        ));
    }
}
