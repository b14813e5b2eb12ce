//! Mutations: byte-level ones for every format, token-aware ones for text
//! (numbers, lines, tables, keys, strings, nesting), header-aware ones for
//! PGM images and safetensors files; the MCAP record-aware ones live in
//! [`super::mcap_mut`]. Every choice comes from the one RNG passed in, so a
//! mutation is a pure function of the RNG state and the corpus.

use super::corpus::{Corpus, Dictionary, Input};
use super::mcap_mut;
use super::targets::PartKind;
use rand::RngExt;
use rand_pcg::Pcg64Mcg;
use std::ops::Range;

/// The mutator's RNG: seedable and the same on every machine.
pub type Rng = Pcg64Mcg;

/// A mutated copy of a random seed: a stack of 1, 2, 4 or 8 mutations.
pub fn mutate_input(corpus: &Corpus, rng: &mut Rng) -> Input {
    let base = rng.random_range(0..corpus.seeds.len());
    let mut input = corpus.seeds[base].clone();
    let stack = 1usize << rng.random_range(0..4u32);
    for _ in 0..stack {
        let part = rng.random_range(0..input.len());
        let cx = Cx { corpus, part };
        let kind = corpus.target.parts()[part].kind;
        mutate_part(&mut input[part], kind, &cx, rng);
        input[part].truncate(corpus.max_len);
    }
    input
}

/// What a mutation of one part may draw on.
pub struct Cx<'a> {
    corpus: &'a Corpus,
    part: usize,
}

impl Cx<'_> {
    fn dict(&self) -> &Dictionary {
        &self.corpus.dicts[self.part]
    }

    /// The same part of a random seed (for splicing).
    fn other(&self, rng: &mut Rng) -> &[u8] {
        let k = rng.random_range(0..self.corpus.seeds.len());
        &self.corpus.seeds[k][self.part]
    }
}

fn mutate_part(data: &mut Vec<u8>, kind: PartKind, cx: &Cx, rng: &mut Rng) {
    let done = match kind {
        PartKind::Text => rng.random_bool(0.65) && text_op(data, cx, rng),
        PartKind::Pgm => rng.random_bool(0.5) && pgm_header_op(data, rng),
        PartKind::Mcap => rng.random_bool(0.6) && mcap_mut::mutate(data, rng),
        PartKind::Safetensors => rng.random_bool(0.5) && safetensors_header_op(data, cx, rng),
        PartKind::Bytes => false,
    };
    if !done {
        byte_op(data, cx, rng);
    }
}

// ---------------------------------------------------------------- bytes

const INTERESTING_8: &[u8] = &[0, 1, 0x7f, 0x80, 0xff, 0xfe, 0x10, 0x20, 0x40, 0x64];
const INTERESTING_16: &[u16] = &[0, 1, 0x7fff, 0x8000, 0xffff, 0x00ff, 0x0100, 1024, 4096];
const INTERESTING_32: &[u32] = &[
    0,
    1,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0xffff_fffe,
    0x0001_0000,
    0x0100_0000,
    1 << 20,
    1081,
];
const INTERESTING_64: &[u64] = &[
    0,
    1,
    u64::MAX,
    i64::MAX as u64,
    1 << 63,
    0xffff_ffff,
    1 << 32,
    1 << 40,
];

/// A length for a range operation, biased to short ranges, within 1..=max.
pub fn rand_len(rng: &mut Rng, max: usize) -> usize {
    const CAPS: [usize; 6] = [1, 4, 16, 64, 256, 4096];
    let cap = CAPS[rng.random_range(0..CAPS.len())].min(max).max(1);
    rng.random_range(1..=cap)
}

/// Writes `v` (its low `width` bytes) at `pos`, little- or big-endian.
pub fn put_uint(data: &mut [u8], pos: usize, v: u64, width: usize, big_endian: bool) {
    let le = v.to_le_bytes();
    for k in 0..width {
        let b = if big_endian { le[width - 1 - k] } else { le[k] };
        data[pos + k] = b;
    }
}

/// An interesting value for a field of `width` bytes (1, 2, 4 or 8), sometimes derived
/// from `len` (a length the format may hold nearby).
pub fn interesting(rng: &mut Rng, width: usize, len: usize) -> u64 {
    if rng.random_bool(0.15) {
        let l = len as u64;
        return [l, l.wrapping_sub(1), l + 1, l * 2, l / 2][rng.random_range(0..5)];
    }
    match width {
        1 => u64::from(INTERESTING_8[rng.random_range(0..INTERESTING_8.len())]),
        2 => u64::from(INTERESTING_16[rng.random_range(0..INTERESTING_16.len())]),
        4 => u64::from(INTERESTING_32[rng.random_range(0..INTERESTING_32.len())]),
        _ => INTERESTING_64[rng.random_range(0..INTERESTING_64.len())],
    }
}

/// One AFL-style byte mutation: bit flips, interesting values, arithmetic, insertions,
/// deletions, duplications, splices with another seed, dictionary words, truncation.
pub fn byte_op(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) {
    if data.is_empty() {
        let n = rand_len(rng, 64);
        data.extend((0..n).map(|_| rng.random::<u8>()));
        return;
    }
    let len = data.len();
    match rng.random_range(0..14u32) {
        0 => {
            for _ in 0..rng.random_range(1..=4) {
                let p = rng.random_range(0..len);
                data[p] ^= 1 << rng.random_range(0..8u32);
            }
        }
        op @ 1..=4 => {
            let width = [1usize, 2, 4, 8][(op - 1) as usize];
            let width = if width > len { 1 } else { width };
            let p = rng.random_range(0..=len - width);
            let v = interesting(rng, width, len);
            let be = rng.random_bool(0.3);
            put_uint(data, p, v, width, be);
        }
        5 => {
            let p = rng.random_range(0..len);
            let d = rng.random_range(1..=35u8);
            data[p] = if rng.random_bool(0.5) {
                data[p].wrapping_add(d)
            } else {
                data[p].wrapping_sub(d)
            };
        }
        6 => {
            let p = rng.random_range(0..len);
            data[p] = rng.random();
        }
        7 => {
            let p = rng.random_range(0..=len);
            let n = rand_len(rng, 4096);
            let bytes: Vec<u8> = if rng.random_bool(0.5) {
                (0..n).map(|_| rng.random()).collect()
            } else {
                vec![INTERESTING_8[rng.random_range(0..INTERESTING_8.len())]; n]
            };
            data.splice(p..p, bytes);
        }
        8 => {
            let p = rng.random_range(0..len);
            let n = rand_len(rng, len - p);
            data.drain(p..p + n);
        }
        9 => {
            let p = rng.random_range(0..len);
            let n = rand_len(rng, len - p);
            let copy = data[p..p + n].to_vec();
            let at = rng.random_range(0..=len);
            data.splice(at..at, copy);
        }
        10 => {
            let from = rng.random_range(0..len);
            let to = rng.random_range(0..len);
            let n = rand_len(rng, len - from.max(to));
            data.copy_within(from..from + n, to);
        }
        11 => {
            let other = cx.other(rng);
            let cut = rng.random_range(0..=len);
            let from = if other.is_empty() {
                0
            } else {
                rng.random_range(0..=other.len())
            };
            let tail = other[from..].to_vec();
            data.truncate(cut);
            data.extend_from_slice(&tail);
        }
        12 => {
            let words = &cx.dict().words;
            if words.is_empty() {
                return;
            }
            let w = words[rng.random_range(0..words.len())].clone();
            let p = rng.random_range(0..=len);
            if rng.random_bool(0.5) {
                data.splice(p..p, w);
            } else {
                let end = (p + w.len()).min(len);
                data.splice(p..end, w);
            }
        }
        _ => {
            let keep = rng.random_range(0..len);
            data.truncate(keep);
        }
    }
}

// ---------------------------------------------------------------- text

/// Replacements for a number in a text format.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "1",
    "-1",
    "2",
    "-2",
    "0.0",
    "0.5",
    "3",
    "7",
    "255",
    "256",
    "1024",
    "65535",
    "65536",
    "2147483647",
    "-2147483648",
    "2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551615",
    "18446744073709551616",
    "1e9",
    "1e12",
    "1e18",
    "1e308",
    "-1e308",
    "1.7976931348623157e308",
    "1e309",
    "1e-308",
    "5e-324",
    "1e-9",
    "3.4028235e38",
    "3.5e38",
    "-3.5e38",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "NaN",
    "Infinity",
    "-Infinity",
    "1e400",
    "0x7fffffff",
    "1_000",
    "00",
    "1.",
    "-.5",
    "99999999999999999999999",
];

/// Replacements for a string value.
const STRINGS: &[&str] = &[
    "",
    "a",
    "/dev/zero",
    "/",
    ".",
    "..",
    "../../..",
    "\\u0000",
    "\u{e9}",
    "\u{1f980}",
    "\\\\",
    "nan",
    "true",
    "%s%n",
    "mapping",
    "box_room",
    "inhouse",
    "similar_offices",
    "long_corridor",
    "ros_map",
    "nonexistent_file.yaml",
];

/// One token-aware mutation of a text; false if it did not apply (no such token).
pub fn text_op(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    match rng.random_range(0..13u32) {
        0..=2 => replace_number(data, rng),
        3 => delete_line(data, rng),
        4 => duplicate_line(data, cx, rng),
        5 => swap_lines(data, rng),
        6 => duplicate_block(data, rng),
        7 => change_key(data, cx, rng),
        8 => replace_string(data, cx, rng),
        9 => insert_entry(data, cx, rng),
        10 => deep_nesting(data, rng),
        11 => splice_lines(data, cx, rng),
        _ => number_scale(data, rng),
    }
}

/// Spans of decimal numbers (optionally signed, with fraction and exponent) that do not
/// continue an identifier.
pub fn number_spans(s: &[u8]) -> Vec<Range<usize>> {
    let n = s.len();
    let digit = |i: usize| i < n && s[i].is_ascii_digit();
    let mut out = Vec::new();
    let mut i = 0;
    while i < n {
        let glued = i > 0 && (s[i - 1].is_ascii_alphanumeric() || matches!(s[i - 1], b'_' | b'.'));
        if glued || !(s[i].is_ascii_digit() || matches!(s[i], b'-' | b'+' | b'.')) {
            i += 1;
            continue;
        }
        let start = i;
        let mut j = i;
        if matches!(s[j], b'-' | b'+') {
            j += 1;
        }
        let int_start = j;
        while digit(j) {
            j += 1;
        }
        let mut digits = j - int_start;
        if j < n && s[j] == b'.' {
            let mut m = j + 1;
            while digit(m) {
                m += 1;
            }
            if m > j + 1 || digits > 0 {
                digits += m - j - 1;
                j = m;
            }
        }
        if digits == 0 {
            i += 1;
            continue;
        }
        if j < n && matches!(s[j], b'e' | b'E') {
            let mut k = j + 1;
            if k < n && matches!(s[k], b'-' | b'+') {
                k += 1;
            }
            let m = k;
            while digit(k) {
                k += 1;
            }
            if k > m {
                j = k;
            }
        }
        out.push(start..j);
        i = j.max(i + 1);
    }
    out
}

/// Line spans, each with its trailing newline.
pub fn line_spans(s: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for (i, &b) in s.iter().enumerate() {
        if b == b'\n' {
            out.push(start..i + 1);
            start = i + 1;
        }
    }
    if start < s.len() {
        out.push(start..s.len());
    }
    out
}

/// Spans of keys: `key = ...` / `key: ...` at the start of a line (after indentation and
/// a YAML `- `), and `"key":` anywhere (JSON).
pub fn key_spans(s: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let is_key = |b: u8| b.is_ascii_alphanumeric() || matches!(b, b'_' | b'-' | b'.');
    let sep_after = |mut k: usize| {
        while k < s.len() && matches!(s[k], b' ' | b'\t') {
            k += 1;
        }
        k < s.len() && matches!(s[k], b'=' | b':')
    };
    for line in line_spans(s) {
        let mut i = line.start;
        while i < line.end && matches!(s[i], b' ' | b'\t' | b'-') {
            i += 1;
        }
        let start = i;
        while i < line.end && is_key(s[i]) {
            i += 1;
        }
        if i > start && sep_after(i) {
            out.push(start..i);
        }
    }
    // quoted keys
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'"' {
            let start = i + 1;
            let mut j = start;
            while j < s.len() && s[j] != b'"' && s[j] != b'\n' && j - start < 64 {
                j += if s[j] == b'\\' { 2 } else { 1 };
            }
            if j < s.len() && s[j] == b'"' {
                if sep_after(j + 1) && j > start {
                    out.push(start..j);
                }
                i = j + 1;
                continue;
            }
        }
        i += 1;
    }
    out
}

/// Spans of the contents of double-quoted strings (on one line).
fn string_spans(s: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'"' {
            let start = i + 1;
            let mut j = start;
            while j < s.len() && s[j] != b'"' && s[j] != b'\n' {
                j += if s[j] == b'\\' { 2 } else { 1 };
            }
            if j < s.len() && s[j] == b'"' {
                out.push(start..j);
                i = j + 1;
                continue;
            }
        }
        i += 1;
    }
    out
}

fn pick<T: Clone>(rng: &mut Rng, v: &[T]) -> Option<T> {
    (!v.is_empty()).then(|| v[rng.random_range(0..v.len())].clone())
}

fn replace_number(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let spans = number_spans(data);
    let Some(span) = pick(rng, &spans) else {
        return false;
    };
    let new: Vec<u8> = match rng.random_range(0..4u32) {
        0 => {
            // another number of the same text
            let other = &spans[rng.random_range(0..spans.len())];
            data[other.clone()].to_vec()
        }
        1 => {
            let mag = 10u64.pow(rng.random_range(0..19u32));
            let v = rng.random_range(0..mag.max(1));
            let neg = if rng.random_bool(0.3) { "-" } else { "" };
            format!("{neg}{v}").into_bytes()
        }
        _ => NUMBERS[rng.random_range(0..NUMBERS.len())]
            .as_bytes()
            .to_vec(),
    };
    data.splice(span, new);
    true
}

/// Negates a number, or scales it by a power of ten (textually).
fn number_scale(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let spans = number_spans(data);
    let Some(span) = pick(rng, &spans) else {
        return false;
    };
    match rng.random_range(0..3u32) {
        0 => {
            if matches!(data[span.start], b'-' | b'+') {
                data.remove(span.start);
            } else {
                data.insert(span.start, b'-');
            }
        }
        1 => {
            let zeros = ["000", "000000", "000000000000"][rng.random_range(0..3)];
            data.splice(span.end..span.end, zeros.bytes());
        }
        _ => {
            let exp = ["e30", "e-30", "e300", "e-300"][rng.random_range(0..4)];
            let has_exp = data[span.clone()].iter().any(|b| matches!(b, b'e' | b'E'));
            if has_exp {
                return false;
            }
            data.splice(span.end..span.end, exp.bytes());
        }
    }
    true
}

fn delete_line(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let lines = line_spans(data);
    if lines.is_empty() {
        return false;
    }
    let k = rng.random_range(0..lines.len());
    let n = if rng.random_bool(0.8) {
        1
    } else {
        rand_len(rng, 16)
    };
    let end = lines[(k + n - 1).min(lines.len() - 1)].end;
    data.drain(lines[k].start..end);
    true
}

fn duplicate_line(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    let lines = line_spans(data);
    let Some(l) = pick(rng, &lines) else {
        return false;
    };
    let mut line = data[l.clone()].to_vec();
    if !line.ends_with(b"\n") {
        line.insert(0, b'\n');
    }
    // sometimes many copies (a world with thousands of walls)
    let copies = if rng.random_bool(0.85) {
        1
    } else {
        [10usize, 100, 1000, 10_000][rng.random_range(0..4)]
    };
    let copies = copies.min(cx.corpus.max_len / line.len().max(1)).max(1);
    let at = if rng.random_bool(0.7) {
        l.end
    } else {
        lines[rng.random_range(0..lines.len())].start
    };
    let block: Vec<u8> = line.repeat(copies);
    data.splice(at..at, block);
    true
}

fn swap_lines(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let lines = line_spans(data);
    if lines.len() < 2 {
        return false;
    }
    let a = rng.random_range(0..lines.len());
    let b = rng.random_range(0..lines.len());
    let (a, b) = (a.min(b), a.max(b));
    if a == b {
        return false;
    }
    let mut out = Vec::with_capacity(data.len() + 1);
    for (k, l) in lines.iter().enumerate() {
        let src = if k == a {
            &lines[b]
        } else if k == b {
            &lines[a]
        } else {
            l
        };
        out.extend_from_slice(&data[src.clone()]);
        if !out.ends_with(b"\n") {
            out.push(b'\n');
        }
    }
    *data = out;
    true
}

/// Duplicates a TOML table (a `[header]` line up to the next header), or, in a text
/// without headers, a bracketed `[...]` / `{...}` span.
fn duplicate_block(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    if !data.is_empty() && !data.ends_with(b"\n") {
        data.push(b'\n');
    }
    let lines = line_spans(data);
    let headers: Vec<usize> = lines
        .iter()
        .enumerate()
        .filter(|(_, l)| {
            data[(*l).clone()]
                .iter()
                .find(|b| !b.is_ascii_whitespace())
                .is_some_and(|&b| b == b'[')
        })
        .map(|(k, _)| k)
        .collect();
    let key_lines = lines.len() - headers.len();
    if !headers.is_empty() && key_lines > 0 && rng.random_bool(0.7) {
        let h = headers[rng.random_range(0..headers.len())];
        let next = headers
            .iter()
            .find(|&&k| k > h)
            .map_or(data.len(), |&k| lines[k].start);
        let mut block = data[lines[h].start..next].to_vec();
        if !block.ends_with(b"\n") {
            block.push(b'\n');
        }
        let at = if rng.random_bool(0.5) {
            next
        } else {
            data.len()
        };
        data.splice(at..at, block);
        return true;
    }
    let opens: Vec<usize> = data
        .iter()
        .enumerate()
        .filter(|(_, b)| matches!(b, b'[' | b'{'))
        .map(|(i, _)| i)
        .collect();
    let Some(o) = pick(rng, &opens) else {
        return false;
    };
    let (open, close) = if data[o] == b'[' {
        (b'[', b']')
    } else {
        (b'{', b'}')
    };
    let mut depth = 0usize;
    for i in o..data.len() {
        if data[i] == open {
            depth += 1;
        } else if data[i] == close {
            depth -= 1;
            if depth == 0 {
                let mut span = vec![b','];
                span.extend_from_slice(&data[o..=i]);
                data.splice(i + 1..i + 1, span);
                return true;
            }
        }
    }
    false
}

fn change_key(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    let spans = key_spans(data);
    let Some(span) = pick(rng, &spans) else {
        return false;
    };
    let old = data[span.clone()].to_vec();
    let new: Vec<u8> = match rng.random_range(0..5u32) {
        0..=2 => match pick(rng, &cx.dict().keys) {
            Some(k) => k,
            None => return false,
        },
        3 => {
            let mut k = old.clone();
            match rng.random_range(0..3u32) {
                0 => k.extend_from_slice(b"_x"),
                1 => {
                    k.pop();
                }
                _ => k.make_ascii_uppercase(),
            }
            k
        }
        _ => pick(rng, STRINGS).unwrap_or("").as_bytes().to_vec(),
    };
    data.splice(span, new);
    true
}

fn replace_string(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    let spans = string_spans(data);
    let Some(span) = pick(rng, &spans) else {
        return false;
    };
    let new: Vec<u8> = match rng.random_range(0..4u32) {
        0 | 1 => pick(rng, STRINGS).unwrap_or("").as_bytes().to_vec(),
        2 => match pick(rng, &cx.dict().words) {
            Some(w) => w.into_iter().filter(|&b| b != b'"').collect(),
            None => return false,
        },
        _ => {
            let n = [100usize, 10_000, 100_000][rng.random_range(0..3)];
            let old = data[span.clone()].to_vec();
            if old.is_empty() {
                vec![b'x'; n]
            } else {
                old.repeat(n / old.len() + 1)
            }
        }
    };
    data.splice(span, new);
    true
}

/// Inserts a new `key = value` (or `key: value`) line, or a dictionary word.
fn insert_entry(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    let lines = line_spans(data);
    let at = pick(rng, &lines).map_or(data.len(), |l| l.start);
    let colon = data.iter().filter(|&&b| b == b':').count();
    let equals = data.iter().filter(|&&b| b == b'=').count();
    let entry: Vec<u8> = if rng.random_bool(0.6) {
        let Some(key) = pick(rng, &cx.dict().keys) else {
            return false;
        };
        let value = match rng.random_range(0..3u32) {
            0 => pick(rng, NUMBERS).unwrap_or("0").to_string(),
            1 => format!("\"{}\"", pick(rng, STRINGS).unwrap_or("")),
            _ => "[]".to_string(),
        };
        let sep = if colon > equals { ": " } else { " = " };
        let mut e = key;
        e.extend_from_slice(sep.as_bytes());
        e.extend_from_slice(value.as_bytes());
        e.push(b'\n');
        e
    } else {
        let Some(w) = pick(rng, &cx.dict().words) else {
            return false;
        };
        let at = rng.random_range(0..=data.len());
        data.splice(at..at, w);
        return true;
    };
    data.splice(at..at, entry);
    true
}

/// Inserts a long run of openers (`[`, `{`, `- `, `a = [`) that a recursive parser may
/// follow until its stack runs out.
fn deep_nesting(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let unit: &[u8] = [&b"["[..], b"{", b"- ", b"[{\"a\":", b"a = ["][rng.random_range(0..5)];
    let n = [32usize, 200, 5_000, 50_000][rng.random_range(0..4)];
    let at = rng.random_range(0..=data.len());
    data.splice(at..at, unit.repeat(n));
    true
}

/// Replaces the tail of this text, from a line, by the tail of another seed from a line.
fn splice_lines(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    let other = cx.other(rng).to_vec();
    let (mine, theirs) = (line_spans(data), line_spans(&other));
    let (Some(a), Some(b)) = (pick(rng, &mine), pick(rng, &theirs)) else {
        return false;
    };
    data.truncate(a.start);
    data.extend_from_slice(&other[b.start..]);
    true
}

// ---------------------------------------------------------------- PGM

/// Spans of the PGM/PNM header tokens: magic, width, height and (except P1/P4) maxval,
/// skipping `#` comments.
pub fn pnm_header_tokens(s: &[u8]) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    let mut i = 0;
    let want = if s.len() >= 2 && matches!(s[1], b'1' | b'4') {
        3
    } else {
        4
    };
    while i < s.len() && out.len() < want {
        if s[i] == b'#' {
            while i < s.len() && s[i] != b'\n' {
                i += 1;
            }
        } else if s[i].is_ascii_whitespace() {
            i += 1;
        } else {
            let start = i;
            while i < s.len() && !s[i].is_ascii_whitespace() && s[i] != b'#' {
                i += 1;
            }
            out.push(start..i);
        }
    }
    out
}

fn pgm_header_op(data: &mut Vec<u8>, rng: &mut Rng) -> bool {
    let tokens = pnm_header_tokens(data);
    if tokens.is_empty() {
        return false;
    }
    const VALUES: &[&str] = &[
        "0",
        "1",
        "2",
        "255",
        "256",
        "65535",
        "65536",
        "4294967295",
        "4294967296",
        "100000",
        "-1",
        "999999999999",
        "1e3",
        "x",
    ];
    match rng.random_range(0..4u32) {
        0 => {
            let magic: &[u8] = [
                &b"P1"[..],
                b"P2",
                b"P3",
                b"P4",
                b"P5",
                b"P6",
                b"P7",
                b"PF",
                b"P0",
            ][rng.random_range(0..9)];
            data.splice(tokens[0].clone(), magic.iter().copied());
        }
        1 => {
            let end = tokens[0].end;
            data.splice(end..end, b"\n# a comment\n".iter().copied());
        }
        _ => {
            if tokens.len() < 2 {
                return false;
            }
            let k = rng.random_range(1..tokens.len());
            let v = VALUES[rng.random_range(0..VALUES.len())];
            data.splice(tokens[k].clone(), v.bytes());
        }
    }
    true
}

// ---------------------------------------------------------------- safetensors

/// Mutates the JSON header of a safetensors file as text, then (mostly) rewrites the
/// 8-byte header length so the file stays parseable that far.
fn safetensors_header_op(data: &mut Vec<u8>, cx: &Cx, rng: &mut Rng) -> bool {
    if data.len() < 8 {
        return false;
    }
    let n = u64::from_le_bytes(data[..8].try_into().expect("8 bytes"));
    let Some(n) = usize::try_from(n).ok().filter(|&n| n <= data.len() - 8) else {
        return false;
    };
    let mut header = data[8..8 + n].to_vec();
    let mut applied = false;
    for _ in 0..4 {
        if text_op(&mut header, cx, rng) {
            applied = true;
            break;
        }
    }
    if !applied {
        return false;
    }
    let new_len = if rng.random_bool(0.9) {
        header.len() as u64
    } else {
        n as u64
    };
    let mut out = Vec::with_capacity(data.len() + header.len());
    out.extend_from_slice(&new_len.to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&data[8 + n..]);
    *data = out;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spans_text(s: &str, spans: &[Range<usize>]) -> Vec<String> {
        spans.iter().map(|r| s[r.clone()].to_string()).collect()
    }

    #[test]
    fn numbers_are_found_whole_and_not_inside_identifiers() {
        let s = "a = [1.5, -2, 3e-4]\nseq1 = 0.05 # x2\nz = -.5e+3";
        assert_eq!(
            spans_text(s, &number_spans(s.as_bytes())),
            vec!["1.5", "-2", "3e-4", "0.05", "-.5e+3"]
        );
    }

    #[test]
    fn keys_are_found_in_toml_yaml_and_json() {
        let s = "name = \"x\"\n  origin: [1, 2]\n- image: a.pgm\n{\"num_beams\": 3, \"scans\":[]}";
        assert_eq!(
            spans_text(s, &key_spans(s.as_bytes())),
            vec!["name", "origin", "image", "num_beams", "scans"]
        );
    }

    #[test]
    fn pgm_header_tokens_skip_comments() {
        let s = b"P5\n# enmbench\n300 200\n255\n\x00\x01";
        let t = pnm_header_tokens(s);
        let words: Vec<&[u8]> = t.iter().map(|r| &s[r.clone()]).collect();
        assert_eq!(words, vec![&b"P5"[..], b"300", b"200", b"255"]);
    }

    #[test]
    fn interesting_values_are_written_in_either_byte_order() {
        let mut d = [0u8; 6];
        put_uint(&mut d, 1, 0x0102_0304, 4, false);
        assert_eq!(d, [0, 4, 3, 2, 1, 0]);
        put_uint(&mut d, 1, 0x0102_0304, 4, true);
        assert_eq!(d, [0, 1, 2, 3, 4, 0]);
    }
}
