//! Damaged MCAP files: truncation, corrupt record lengths, flipped bytes, zeroed blocks and
//! corrupt CDR payloads. The reader must never abort or panic, must return only messages that
//! are exactly as written, and must say which time ranges it lost.

use crate::common;

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

use common::*;
use logio::*;

/// Scan period of the test recordings (ns).
const PERIOD: u64 = 25_000_000;
const BEAMS: usize = 1081;

fn write_scans(path: &Path, n: u64, opts: BagOptions) {
    let mut w = BagWriter::create_with(path, opts).unwrap();
    for i in 0..n {
        w.write("/scan", i * PERIOD, &scan(i, BEAMS)).unwrap();
    }
    w.finish().unwrap();
}

fn small_chunks(compression: BagCompression) -> BagOptions {
    BagOptions {
        compression,
        chunk_size: 16 * 1024,
    }
}

/// Reads every message of `bag`, requires each to be a scan exactly as written (compared as
/// bytes, so a changed range or NaN pattern is caught), and returns the scan numbers read.
fn exact_scans(bag: &BagReader) -> BTreeSet<u64> {
    let mut seen = BTreeSet::new();
    for m in bag.messages().unwrap() {
        let m = m.unwrap();
        assert_eq!(
            m.log_time_ns % PERIOD,
            0,
            "unexpected log time {}",
            m.log_time_ns
        );
        let i = m.log_time_ns / PERIOD;
        let s: LaserScan = m.decode().unwrap();
        assert!(
            encode(&s) == encode(&scan(i, BEAMS)),
            "scan {i} was returned with changed content"
        );
        assert!(seen.insert(i), "scan {i} returned twice");
    }
    assert_eq!(seen.len() as u64, bag.message_count());
    seen
}

/// Time ranges (s) named by the warnings: "from A s to B s", "between A s and B s",
/// "after A s" (open end), "between the start of the recording and B s".
fn warned_ranges(bag: &BagReader) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in bag.warnings() {
        let nums: Vec<f64> = w
            .split(" s")
            .filter_map(|part| part.rsplit(' ').next()?.parse::<f64>().ok())
            .collect();
        let range = match nums.as_slice() {
            [a, b, ..] => (*a, *b),
            [a] if w.contains("start of the recording") => (0.0, *a),
            [a] => (*a, f64::INFINITY),
            [] if w.contains("start of the recording") => (0.0, f64::INFINITY),
            [] => continue,
        };
        out.push(range);
    }
    out
}

/// Every run of missing scans among `0..n` must lie in a range some warning names.
fn assert_losses_are_named(bag: &BagReader, seen: &BTreeSet<u64>, n: u64) {
    let ranges = warned_ranges(bag);
    let missing: Vec<u64> = (0..n).filter(|i| !seen.contains(i)).collect();
    if missing.is_empty() {
        return;
    }
    assert!(
        bag.is_partial(),
        "messages are missing but the read is not partial"
    );
    for i in missing {
        let t = (i * PERIOD) as f64 * 1e-9;
        assert!(
            ranges
                .iter()
                .any(|&(a, b)| a - 0.0005 <= t && t <= b + 0.0005),
            "scan {i} at {t:.3} s is missing but no warning names its time; warnings: {:#?}",
            bag.warnings()
        );
    }
}

fn corrupt_length(bytes: &mut [u8], at: usize, value: u64) {
    bytes[at..at + 8].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn truncated_recording_with_a_corrupt_record_length_does_not_abort() {
    // the tester's recipe: head -c 2/3 ok.mcap, then 8 bytes written at offset 50
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 300, BagOptions::default());
    let full = std::fs::read(&ok).unwrap();
    let t = dir.path().join("t.mcap");
    // 1 TB and 4.6 EB
    for value in [1u64 << 40, 1 << 62, u64::MAX] {
        let mut b = full[..full.len() * 2 / 3].to_vec();
        corrupt_length(&mut b, 50, value);
        std::fs::write(&t, &b).unwrap();
        match BagReader::open(&t) {
            Ok(bag) => {
                assert!(bag.is_partial());
                let seen = exact_scans(&bag);
                assert_losses_are_named(&bag, &seen, 300);
            }
            Err(e) => {
                let text = e.to_string();
                assert!(text.contains("t.mcap"), "{text}");
                assert!(text.contains("truncated"), "{text}");
            }
        }
    }
}

#[test]
fn a_corrupt_chunk_length_is_recovered_from_the_chunk_header() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 300, small_chunks(BagCompression::Zstd(1)));
    let full = std::fs::read(&ok).unwrap();
    assert_eq!(
        full[49], 0x06,
        "the first record after the header is a chunk"
    );
    let t = dir.path().join("t.mcap");
    for value in [1u64 << 40, 1 << 62] {
        let mut b = full[..full.len() * 2 / 3].to_vec();
        corrupt_length(&mut b, 50, value);
        std::fs::write(&t, &b).unwrap();
        let bag = BagReader::open(&t).unwrap();
        assert!(bag.is_partial());
        let text = bag.warnings().join("\n");
        assert!(text.contains("damaged record length"), "{text}");
        assert!(text.contains("t.mcap"), "{text}");
        let seen = exact_scans(&bag);
        // the first chunk (holding the channel definition) and all the others before the cut
        assert!(seen.contains(&0), "first chunk lost: {text}");
        assert!(seen.len() > 150, "only {} scans read: {text}", seen.len());
        assert_losses_are_named(&bag, &seen, 300);
    }
}

#[test]
fn corrupt_lengths_anywhere_in_a_truncated_file_never_abort_or_change_messages() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 300, small_chunks(BagCompression::Zstd(1)));
    let full = std::fs::read(&ok).unwrap();
    let cut = full.len() * 2 / 3;
    let t = dir.path().join("t.mcap");
    let mut opened = 0;
    // every byte of the header and the first chunk's header, then 250 spread positions
    let spread = (cut / 250) | 1;
    for at in (8..200).chain((200..cut - 8).step_by(spread)) {
        let mut b = full[..cut].to_vec();
        corrupt_length(&mut b, at, 1 << 40);
        std::fs::write(&t, &b).unwrap();
        if let Ok(bag) = BagReader::open(&t) {
            opened += 1;
            let seen = exact_scans(&bag);
            assert_losses_are_named(&bag, &seen, 300);
        }
    }
    assert!(opened > 0);
}

/// Offset in `file` of the CDR payload of scan `i` (unique: its stamp differs).
fn payload_offset(file: &[u8], i: u64) -> usize {
    let payload = encode(&scan(i, BEAMS));
    file.windows(payload.len())
        .position(|w| w == payload.as_slice())
        .expect("an uncompressed chunk holds the payload verbatim")
}

#[test]
fn a_flipped_byte_in_a_chunk_skips_that_chunk_and_names_its_time_range() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    let n = 300;
    write_scans(&ok, n, small_chunks(BagCompression::None));
    let mut b = std::fs::read(&ok).unwrap();
    // a range of scan 150: the payload is 4 bytes of encapsulation, then header and fields;
    // ranges start after the 4-byte count that follows the 7 float32 fields
    let victim = 150;
    let at = payload_offset(&b, victim);
    let beam = 100;
    let original = scan(victim, BEAMS).ranges[beam];
    let frame = "laser".len() + 1;
    let ranges_at = at + 4 + 8 + 4 + frame.next_multiple_of(4) + 7 * 4 + 4;
    assert_eq!(b[ranges_at + 4 * beam..][..4], original.to_le_bytes());
    b[ranges_at + 4 * beam + 2] ^= 0x40;
    let flipped = dir.path().join("flipped.mcap");
    std::fs::write(&flipped, &b).unwrap();
    // the same damage without the summary: read linearly
    let no_summary = dir.path().join("flipped_cut.mcap");
    std::fs::write(&no_summary, &b[..b.len() - 100]).unwrap();

    for path in [&flipped, &no_summary] {
        let bag = BagReader::open(path).unwrap();
        assert!(bag.is_partial(), "{}", path.display());
        let seen = exact_scans(&bag);
        assert!(!seen.contains(&victim), "the damaged scan was returned");
        let missing: Vec<u64> = (0..n).filter(|i| !seen.contains(i)).collect();
        let (lo, hi) = (missing[0], *missing.last().unwrap());
        assert_eq!(
            missing.len() as u64,
            hi - lo + 1,
            "one chunk lost: {missing:?}"
        );
        assert!(missing.len() < 10, "too much lost: {missing:?}");
        let text = bag.warnings().join("\n");
        let range = format!(
            "from {:.3} s to {:.3} s",
            (lo * PERIOD) as f64 * 1e-9,
            (hi * PERIOD) as f64 * 1e-9
        );
        assert!(text.contains(&range), "wanted `{range}` in: {text}");
        assert!(text.contains("CRC"), "{text}");
        assert!(text.contains(&path.display().to_string()), "{text}");
    }
}

#[test]
fn a_flipped_byte_in_a_compressed_chunk_never_changes_a_returned_range() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    let n = 300;
    write_scans(&ok, n, small_chunks(BagCompression::Zstd(1)));
    let full = std::fs::read(&ok).unwrap();
    let path = dir.path().join("flipped.mcap");
    let mut damaged_reads = 0;
    for k in 1..40 {
        let mut b = full.clone();
        let at = b.len() * k / 60;
        b[at] ^= 0x10;
        std::fs::write(&path, &b).unwrap();
        let bag = BagReader::open(&path).unwrap();
        let seen = exact_scans(&bag);
        assert_losses_are_named(&bag, &seen, n);
        if seen.len() < n as usize {
            damaged_reads += 1;
            assert!(
                seen.len() > n as usize * 3 / 4,
                "flip at {at}: {}",
                seen.len()
            );
        }
    }
    assert!(damaged_reads > 10, "flips detected: {damaged_reads}");
}

#[test]
fn a_zeroed_4k_block_loses_only_the_chunks_it_hits() {
    let dir = tempfile::tempdir().unwrap();
    for (name, opts, n) in [
        ("default.mcap", BagOptions::default(), 600u64),
        ("small.mcap", small_chunks(BagCompression::None), 300),
    ] {
        let ok = dir.path().join(name);
        write_scans(&ok, n, opts);
        let full = std::fs::read(&ok).unwrap();
        let path = dir.path().join(format!("zeroed-{name}"));
        let cut_path = dir.path().join(format!("zeroed-cut-{name}"));
        let mut blocks = vec![full.len() / 2 / 4096 * 4096];
        blocks.extend((4096..full.len() - 4096 * 2).step_by(4096 * 3));
        for start in blocks {
            let mut b = full.clone();
            b[start..start + 4096].fill(0);
            std::fs::write(&path, &b).unwrap();
            // index path
            let bag = BagReader::open(&path)
                .unwrap_or_else(|e| panic!("{name}: block at {start} rejects the file: {e}"));
            let seen = exact_scans(&bag);
            assert_losses_are_named(&bag, &seen, n);
            let bound = if name == "default.mcap" { n / 2 } else { 20 };
            assert!(
                seen.len() as u64 + bound >= n,
                "{name}: block at {start}: only {} of {n} scans read",
                seen.len()
            );
            // linear path (footer cut off): it must step over the block to the same chunks
            std::fs::write(&cut_path, &b[..b.len() - 64]).unwrap();
            match BagReader::open(&cut_path) {
                Ok(bag) => {
                    let seen_linear = exact_scans(&bag);
                    assert_losses_are_named(&bag, &seen_linear, n);
                    assert!(
                        seen_linear == seen,
                        "{name}: block at {start}: linear read {} scans, indexed {}; {:#?}",
                        seen_linear.len(),
                        seen.len(),
                        bag.warnings()
                    );
                }
                // only when the first chunk, holding the only channel definition, is lost
                Err(e) => assert!(
                    !seen.contains(&0),
                    "{name}: linear read fails with block at {start}: {e}"
                ),
            }
        }
    }
}

#[test]
fn a_chunk_that_does_not_decompress_to_its_declared_size_is_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 200, small_chunks(BagCompression::Zstd(1)));
    let full = std::fs::read(&ok).unwrap();
    // first chunk: opcode, record length, start time, end time, then the uncompressed size
    assert_eq!(full[49], 0x06);
    let size_at = 49 + 1 + 8 + 8 + 8;
    let size = u64::from_le_bytes(full[size_at..size_at + 8].try_into().unwrap());
    let path = dir.path().join("size.mcap");
    for wrong in [size - 1, size + 1, size * 1000] {
        let mut b = full.clone();
        b[size_at..size_at + 8].copy_from_slice(&wrong.to_le_bytes());
        std::fs::write(&path, &b).unwrap();
        let bag = BagReader::open(&path).unwrap();
        let seen = exact_scans(&bag);
        assert!(
            !seen.contains(&0),
            "declared {wrong}, real {size}: chunk was used"
        );
        assert!(seen.len() > 150);
        assert_losses_are_named(&bag, &seen, 200);
        let text = bag.warnings().join("\n");
        assert!(text.contains(&format!("{wrong}")), "{text}");
    }
}

#[test]
fn a_damaged_summary_falls_back_to_reading_every_chunk() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 200, small_chunks(BagCompression::Zstd(1)));
    let mut b = std::fs::read(&ok).unwrap();
    // a byte inside the summary section (just before the summary offsets and footer)
    let at = b.len() - 200;
    b[at] ^= 0xff;
    let path = dir.path().join("bad_summary.mcap");
    std::fs::write(&path, &b).unwrap();
    let bag = BagReader::open(&path).unwrap();
    let text = bag.warnings().join("\n");
    assert!(text.contains("summary"), "{text}");
    assert_eq!(exact_scans(&bag).len(), 200);
}

#[test]
fn a_chunk_above_the_record_limit_is_skipped_with_a_warning_on_how_to_raise_it() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 100, small_chunks(BagCompression::Zstd(1)));
    let limited = ReadOptions {
        max_record_bytes: 8 * 1024,
    };
    // every chunk holds more than 8 KiB uncompressed: nothing is readable
    let e = BagReader::open_with(&ok, limited).unwrap_err();
    let text = e.to_string();
    assert!(text.contains("ok.mcap"), "{text}");
    assert!(text.contains("limit of 8192 byte(s)"), "{text}");
    assert!(text.contains("LOGIO_MAX_RECORD_BYTES"), "{text}");
    assert!(text.contains("open_with"), "{text}");
    // the default limit reads it all
    let bag = BagReader::open_with(&ok, ReadOptions::default()).unwrap();
    assert!(!bag.is_partial());
    assert_eq!(exact_scans(&bag).len(), 100);
}

/// A LaserScan whose CDR length fields are replaced: `(field offset in the payload, value)`.
fn scan_with_bad_length(i: u64, field: usize, value: u32) -> Vec<u8> {
    let mut data = encode(&scan(i, BEAMS));
    data[field..field + 4].copy_from_slice(&value.to_le_bytes());
    data
}

#[test]
fn corrupt_cdr_lengths_in_a_payload_give_a_clear_decode_error() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 3, BagOptions::default());
    let src = BagReader::open(&ok).unwrap();
    let template: Vec<RawMessage> = src.messages().unwrap().map(|m| m.unwrap()).collect();
    let frame_len_at = 4 + 8;
    let frame = "laser".len() + 1;
    let ranges_len_at = 4 + 8 + 4 + frame.next_multiple_of(4) + 7 * 4;
    assert_eq!(
        u32::from_le_bytes(template[0].data[ranges_len_at..][..4].try_into().unwrap()),
        BEAMS as u32
    );
    let cases: [(usize, u32, &str); 4] = [
        (ranges_len_at, 0xFFFF_FFF0, "MAX_SEQUENCE_LEN"),
        (ranges_len_at, 1 << 20, "only"),
        (frame_len_at, 0x7FFF_FFFF, "MAX_STRING_LEN"),
        (frame_len_at, 1 << 20, "truncated"),
    ];
    for (field, value, hint) in cases {
        let path = dir.path().join("bad_cdr.mcap");
        let mut w = BagWriter::create(&path).unwrap();
        for (k, m) in template.iter().enumerate() {
            let mut m = m.clone();
            if k == 1 {
                m.data = scan_with_bad_length(1, field, value);
            }
            w.write_raw(&m).unwrap();
        }
        w.finish().unwrap();
        let bag = BagReader::open(&path).unwrap();
        assert!(!bag.is_partial(), "the MCAP container is sound");
        let e = bag.read_topic::<LaserScan>("/scan").unwrap_err();
        assert!(matches!(e, LogError::Decode { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains("/scan"), "{text}");
        assert!(text.contains(&format!("{} ns", PERIOD)), "{text}");
        assert!(text.contains(hint), "{value:#x} at {field}: {text}");
        if hint.starts_with("MAX_") {
            assert!(text.contains("with_limits"), "{text}");
        }
        // the sound messages around it still decode
        let msgs: Vec<RawMessage> = bag.messages().unwrap().map(|m| m.unwrap()).collect();
        assert_eq!(
            encode(&msgs[0].decode::<LaserScan>().unwrap()),
            encode(&scan(0, BEAMS))
        );
        assert_eq!(
            encode(&msgs[2].decode::<LaserScan>().unwrap()),
            encode(&scan(2, BEAMS))
        );
    }
}

#[test]
fn cdr_limits_can_be_lowered_and_raised() {
    let data = encode(&scan(0, BEAMS));
    let mut r = CdrReader::new(&data).unwrap().with_limits(100, 64);
    let e = <LaserScan as RosMessage>::decode(&mut r).unwrap_err();
    assert!(
        matches!(
            e,
            CdrError::LimitExceeded {
                what: "sequence",
                limit: 100,
                len: 1081,
                ..
            }
        ),
        "{e}"
    );
    let mut r = CdrReader::new(&data).unwrap().with_limits(BEAMS, 6);
    assert!(<LaserScan as RosMessage>::decode(&mut r).is_ok());
    let mut r = CdrReader::new(&data).unwrap().with_limits(BEAMS, 5);
    assert!(matches!(
        <LaserScan as RosMessage>::decode(&mut r),
        Err(CdrError::LimitExceeded { what: "string", .. })
    ));
}

/// Log times (ns) of the messages the Python `mcap` reader yields with CRC checks on, or the
/// name of the exception it raised. `None` without Python's `mcap` (a failure under CI).
fn python_read(path: &Path) -> Option<Result<Vec<u64>, String>> {
    let ready = Command::new("python3")
        .args(["-c", "import mcap"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ready {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but `python3 -c 'import mcap'` fails: pip install mcap"
        );
        eprintln!("SKIPPED: python3 with the mcap package not available");
        return None;
    }
    let script = "import sys\nfrom mcap.reader import make_reader\n\
        try:\n    r = make_reader(open(sys.argv[1], 'rb'), validate_crcs=True)\n    \
        print(' '.join(str(m.log_time) for _, _, m in r.iter_messages(log_time_order=False)))\n\
        except Exception as e:\n    print('ERROR', type(e).__name__)\n";
    let out = Command::new("python3")
        .args(["-c", script])
        .arg(path)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).trim().to_string();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(match text.strip_prefix("ERROR ") {
        Some(name) => Err(name.to_string()),
        None => Ok(text
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect()),
    })
}

#[test]
fn python_mcap_reads_the_sound_file_as_we_do_and_also_fails_the_flipped_chunk_crc() {
    let dir = tempfile::tempdir().unwrap();
    let ok = dir.path().join("ok.mcap");
    write_scans(&ok, 120, small_chunks(BagCompression::None));
    let Some(theirs) = python_read(&ok) else {
        return;
    };
    let ours: Vec<u64> = BagReader::open(&ok)
        .unwrap()
        .messages()
        .unwrap()
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    assert_eq!(theirs.unwrap(), ours);

    let mut b = std::fs::read(&ok).unwrap();
    let at = payload_offset(&b, 60) + 200;
    b[at] ^= 0x40;
    let flipped = dir.path().join("flipped.mcap");
    std::fs::write(&flipped, &b).unwrap();
    assert_eq!(
        python_read(&flipped).unwrap(),
        Err("CRCValidationError".to_string())
    );
    let bag = BagReader::open(&flipped).unwrap();
    assert!(bag.warnings().join("\n").contains("CRC mismatch"));
    assert!(!exact_scans(&bag).contains(&60));
}

/// Writes `n` scans with the `mcap` crate directly, for layouts [`BagWriter`] does not make.
fn write_with_mcap(path: &Path, n: u64, options: mcap::WriteOptions) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = options.profile("ros2").create(file).unwrap();
    let schema = w
        .add_schema(
            LaserScan::TYPE_NAME,
            "ros2msg",
            LaserScan::schema_text().as_bytes(),
        )
        .unwrap();
    let channel = w
        .add_channel(schema, "/scan", "cdr", &Default::default())
        .unwrap();
    for i in 0..n {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: i * PERIOD,
            publish_time: i * PERIOD,
        };
        w.write_to_known_channel(&header, &encode(&scan(i, BEAMS)))
            .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn lz4_chunks_and_messages_outside_chunks_read_like_zstd_ones() {
    let dir = tempfile::tempdir().unwrap();
    let n = 120;
    let lz4 = dir.path().join("lz4.mcap");
    write_with_mcap(
        &lz4,
        n,
        mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Lz4))
            .chunk_size(Some(16 * 1024)),
    );
    let unchunked = dir.path().join("unchunked.mcap");
    write_with_mcap(&unchunked, n, mcap::WriteOptions::new().use_chunks(false));
    for path in [&lz4, &unchunked] {
        let bag = BagReader::open(path).unwrap();
        assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
        assert_eq!(exact_scans(&bag).len() as u64, n, "{}", path.display());
    }

    // damage from the start of a loose message record (opcode, length and the 22-byte header
    // precede the payload): a linear read steps over it to the next message. (Outside chunks
    // there is no CRC, so damage inside a payload whose record stays well-formed goes unseen.)
    let mut b = std::fs::read(&unchunked).unwrap();
    let at = payload_offset(&b, 60);
    b[at - 9 - 22..at + 200].fill(0);
    let cut = dir.path().join("unchunked_damaged.mcap");
    std::fs::write(&cut, &b[..b.len() - 64]).unwrap();
    let bag = BagReader::open(&cut).unwrap();
    let seen = exact_scans(&bag);
    assert!(!seen.contains(&60));
    assert!(
        seen.contains(&59) && seen.contains(&61),
        "{:?}",
        bag.warnings()
    );
    assert_losses_are_named(&bag, &seen, n);
}
