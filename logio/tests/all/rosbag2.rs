//! rosbag2 inputs and outputs: `.db3` files and rosbag2 directories (sqlite3 and mcap storage,
//! split bags) written by the independent Python `rosbags` library (through
//! tests/foreign_bag.py) read like the MCAP they were converted from; the directory
//! `BagWriter` writes is read by `rosbags`; bad inputs give clear errors or warnings.
//!
//! The tests that need Python are skipped with a SKIPPED line when `rosbags` is missing,
//! except under CI (env var `CI` set), where that is a failure.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::*;
use logio::bag::{MAX_RECORD_BYTES_ENV, METADATA_FILE};
use logio::*;

fn rosbags_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import rosbags"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!("CI is set but `python3 -c 'import rosbags'` fails: pip install rosbags");
        }
        eprintln!("SKIPPED: python3 with rosbags not available");
    }
    ok
}

/// A small recording like ours: 3 s of 720-beam scans at 25 Hz, odometry and TF at 50 Hz and
/// the laser mount on /tf_static.
fn write_source(path: &Path) {
    let mut w = BagWriter::create(path).unwrap();
    w.register::<TFMessage>("/tf_static", Qos::Latched).unwrap();
    w.write("/tf_static", 0, &tf_static()).unwrap();
    for i in 0..150u64 {
        let t = i * 20_000_000;
        w.write("/odom", t, &odom(i, "odom")).unwrap();
        w.write("/tf", t, &tf(i)).unwrap();
        if i % 2 == 0 {
            w.write("/scan", t, &scan(i / 2, 720)).unwrap();
        }
    }
    w.finish().unwrap();
}

fn foreign_bag(input: &Path, out: &Path, extra: &[&str]) {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../tests/foreign_bag.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg(input)
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "foreign_bag.py failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Every message as (log time, topic, type, CDR bytes), in the order read.
fn all_messages(bag: &BagReader) -> Vec<(u64, String, String, Vec<u8>)> {
    bag.messages()
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (
                m.log_time_ns,
                m.topic().to_string(),
                m.type_name().to_string(),
                m.data,
            )
        })
        .collect()
}

/// Topics as (name, type, count).
fn topic_list(bag: &BagReader) -> Vec<(String, String, u64)> {
    bag.topics()
        .iter()
        .map(|t| (t.topic.clone(), t.type_name.clone(), t.message_count))
        .collect()
}

/// Same messages as the source, in log-time order (ties may be ordered differently by
/// another writer, so the comparison is of the sorted lists).
fn assert_same_messages(source: &BagReader, other: &BagReader) {
    assert_eq!(topic_list(source), topic_list(other));
    let a = all_messages(source);
    let b = all_messages(other);
    assert!(
        b.windows(2).all(|w| w[0].0 <= w[1].0),
        "messages are not in log-time order"
    );
    let (mut a, mut b) = (a, b);
    a.sort();
    b.sort();
    assert_eq!(a.len(), b.len());
    assert!(a == b, "messages differ from the source");
}

fn assert_same_scans(source: &BagReader, other: &BagReader) {
    let a = source.read_topic::<LaserScan>("/scan").unwrap();
    let b = other.read_topic::<LaserScan>("/scan").unwrap();
    assert_eq!(a.len(), 75);
    assert_eq!(a.len(), b.len());
    for ((ta, sa), (tb, sb)) in a.iter().zip(&b) {
        assert_eq!(ta, tb);
        assert_eq!(sa.header.stamp, sb.header.stamp);
        assert_eq!(sa.ranges.len(), 720);
        let same = sa
            .ranges
            .iter()
            .zip(&sb.ranges)
            .all(|(x, y)| x.to_bits() == y.to_bits());
        assert!(same, "ranges of the scan at {ta} ns differ");
    }
}

/// Our source bag and its rewrite by `rosbags` (tests/foreign_bag.py with `args`) as the
/// directory `name`, in a fresh temporary directory (kept alive by the first value).
fn converted(name: &str, args: &[&str]) -> (tempfile::TempDir, PathBuf, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.mcap");
    write_source(&src);
    let out = dir.path().join(name);
    foreign_bag(&src, &out, args);
    (dir, src, out)
}

#[test]
fn db3_and_sqlite3_directory_written_by_rosbags_read_like_the_source_mcap() {
    if !rosbags_ready() {
        return;
    }
    let (_dir, src, out) = converted("sq", &["--storage", "sqlite3"]);
    let source = BagReader::open(&src).unwrap();
    for input in [out.clone(), out.join("sq.db3")] {
        let bag = BagReader::open(&input).unwrap();
        assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
        assert!(!bag.is_partial());
        assert_same_messages(&source, &bag);
        assert_same_scans(&source, &bag);
        let scan = bag
            .require_topic("/scan", Some(LaserScan::TYPE_NAME))
            .unwrap();
        assert_eq!(scan.message_encoding, "cdr");
        assert!(!scan.schema_data.is_empty(), "the schema is carried over");
        let qos = &bag.topic("/tf_static").unwrap().metadata["offered_qos_profiles"];
        assert!(qos.contains("durability"), "{qos}");
    }
}

#[test]
fn split_mcap_directory_is_read_whole_in_order() {
    if !rosbags_ready() {
        return;
    }
    let (_dir, src, out) = converted("split", &["--storage", "mcap", "--split", "3"]);
    let mcaps = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "mcap")
        })
        .count();
    assert_eq!(mcaps, 3, "the bag is split into three files");
    let source = BagReader::open(&src).unwrap();
    let bag = BagReader::open(&out).unwrap();
    assert_eq!(bag.path(), out.as_path());
    assert!(bag.warnings().is_empty(), "{:?}", bag.warnings());
    assert_same_messages(&source, &bag);
    assert_same_scans(&source, &bag);
    // only the topics asked for, still in order across the files
    let odom: Vec<u64> = bag
        .messages_on(&["/odom"])
        .unwrap()
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    assert_eq!(odom, (0..150).map(|i| i * 20_000_000).collect::<Vec<_>>());
}

#[test]
fn split_sqlite3_directory_is_read_whole() {
    if !rosbags_ready() {
        return;
    }
    let (_dir, src, out) = converted("split", &["--storage", "sqlite3", "--split", "2"]);
    let source = BagReader::open(&src).unwrap();
    let bag = BagReader::open(&out).unwrap();
    assert_same_messages(&source, &bag);
}

#[test]
fn foreign_conventions_rename_topics_frames_and_shift_to_the_epoch() {
    if !rosbags_ready() {
        return;
    }
    let (_dir, _src, out) = converted("foreign", &["--storage", "mcap", "--foreign"]);
    let bag = BagReader::open(&out).unwrap();
    let offset = 1_700_000_000 * 1_000_000_000u64;
    let scans = bag.read_topic::<LaserScan>("/base_scan").unwrap();
    assert_eq!(scans.len(), 75);
    assert_eq!(scans[0].0, offset);
    assert_eq!(scans[0].1.header.frame_id, "base_laser_link");
    assert_eq!(scans[1].1.header.stamp.to_nanos(), offset + 25_000_000);
    let odom = bag.read_topic::<Odometry>("/odometry/filtered").unwrap();
    assert_eq!(odom[0].1.child_frame_id, "base_footprint");
    let stat = bag.read_topic::<TFMessage>("/tf_static").unwrap();
    let pairs: Vec<(String, String)> = stat[0]
        .1
        .transforms
        .iter()
        .map(|t| (t.header.frame_id.clone(), t.child_frame_id.clone()))
        .collect();
    assert!(pairs.contains(&("base_footprint".into(), "base_link".into())));
    assert!(pairs.contains(&("base_link".into(), "base_laser_link".into())));
    let tf = bag.read_topic::<TFMessage>("/tf").unwrap();
    assert!(
        tf[0]
            .1
            .transforms
            .iter()
            .any(|t| t.child_frame_id == "base_footprint")
    );
    assert!(bag.topic("/scan").is_none() && bag.topic("/odom").is_none());
}

/// rosbags opens the directory `BagWriter` wrote (validating metadata.yaml) and reports the
/// same topics, types and counts.
#[test]
fn bag_writer_directory_is_read_by_rosbags() {
    if !rosbags_ready() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    write_source(&out);
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["metadata.yaml", "run_0.mcap"]);
    let script = r#"
import json, sys
from pathlib import Path
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader
with Reader(Path(sys.argv[1])) as r:
    meta = {c.topic: [c.msgtype, c.msgcount] for c in r.connections}
    total = r.message_count
    start, end = r.start_time, r.end_time
with AnyReader([Path(sys.argv[1])]) as r:
    seen = {}
    for c, t, d in r.messages():
        seen[c.topic] = seen.get(c.topic, 0) + 1
    first = r.deserialize(next(iter(d for c, t, d in r.messages(connections=[x for x in r.connections if x.topic == '/scan']))), 'sensor_msgs/msg/LaserScan')
print(json.dumps({"meta": meta, "total": total, "seen": seen, "start": start, "end": end, "beams": len(first.ranges)}))
"#;
    let o = Command::new("python3")
        .args(["-c", script])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let ours = BagReader::open(&out).unwrap();
    assert_eq!(v["total"], ours.message_count());
    assert_eq!(v["start"], 0);
    // rosbags gives the end as starting_time + duration + 1 ns (one past the last message)
    assert_eq!(v["end"], 149 * 20_000_000u64 + 1);
    assert_eq!(v["beams"], 720);
    for t in ours.topics() {
        assert_eq!(v["meta"][&t.topic][0], t.type_name.as_str(), "{}", t.topic);
        assert_eq!(v["meta"][&t.topic][1], t.message_count, "{}", t.topic);
        assert_eq!(v["seen"][&t.topic], t.message_count, "{}", t.topic);
    }
    assert_eq!(v["meta"].as_object().unwrap().len(), 4);
}

// ------------------------------------------------------------ without Python: our own files

fn write_small(path: &Path, topic: &str, n: u64, t0: u64) {
    let mut w = BagWriter::create(path).unwrap();
    for i in 0..n {
        w.write(topic, t0 + i * 10, &pose_stamped(t0 + i * 10))
            .unwrap();
    }
    w.finish().unwrap();
}

/// A `.db3` with rosbag2's tables holding `blobs` on one LaserScan topic at 1, 2, ... ns.
fn write_db3(path: &Path, blobs: &[Vec<u8>]) {
    let c = rusqlite::Connection::open(path).unwrap();
    c.execute_batch(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
         serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
         timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         INSERT INTO topics VALUES (7, '/scan', 'sensor_msgs/msg/LaserScan', 'cdr', '');",
    )
    .unwrap();
    for (i, b) in blobs.iter().enumerate() {
        c.execute(
            "INSERT INTO messages(topic_id, timestamp, data) VALUES (7, ?1, ?2)",
            rusqlite::params![i as i64 + 1, b],
        )
        .unwrap();
    }
}

fn metadata(storage: &str, files: &[&str], compression_mode: &str) -> String {
    let list: String = files.iter().map(|f| format!("  - {f}\n")).collect();
    format!(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: {storage}\n  \
         compression_format: ''\n  compression_mode: '{compression_mode}'\n  \
         relative_file_paths:\n{list}"
    )
}

#[test]
fn metadata_naming_a_missing_file_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    write_small(&bag.join("bag_0.mcap"), "/p", 3, 0);
    let yaml = metadata("mcap", &["bag_0.mcap", "bag_1.mcap"], "");
    std::fs::write(bag.join("metadata.yaml"), yaml).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(
        e.contains("bag_1.mcap") && e.contains("does not exist"),
        "{e}"
    );
}

#[test]
fn metadata_paths_that_leave_the_directory_are_not_followed() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    // A bag outside the directory that "../outside.mcap" or an absolute path would reach.
    let outside = dir.path().join("outside.mcap");
    write_small(&outside, "/p", 3, 0);
    for listed in ["../outside.mcap", outside.to_str().unwrap()] {
        std::fs::write(bag.join("metadata.yaml"), metadata("mcap", &[listed], "")).unwrap();
        let e = BagReader::open(&bag).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{listed}: {e}");
    }
    // The file name alone is still found inside (older rosbag2 versions prefix the
    // directory name).
    std::fs::copy(&outside, bag.join("outside.mcap")).unwrap();
    std::fs::write(
        bag.join("metadata.yaml"),
        metadata("mcap", &["../outside.mcap"], ""),
    )
    .unwrap();
    assert_eq!(BagReader::open(&bag).unwrap().message_count(), 3);
}

#[test]
fn a_file_listed_twice_is_refused_rather_than_read_twice() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    write_small(&bag.join("bag_0.mcap"), "/p", 3, 0);
    let listed = ["bag_0.mcap", "bag_0.mcap"];
    std::fs::write(bag.join("metadata.yaml"), metadata("mcap", &listed, "")).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("twice") && e.contains("entries 1 and 2"), "{e}");
    // the same file by another name (older rosbag2 prefixes the directory name)
    let listed = ["bag_0.mcap", "bag/bag_0.mcap"];
    std::fs::write(bag.join("metadata.yaml"), metadata("mcap", &listed, "")).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("twice"), "{e}");
}

#[test]
fn unknown_storage_and_compressed_bags_are_refused_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    write_small(&bag.join("bag_0.mcap"), "/p", 3, 0);
    let meta = bag.join("metadata.yaml");
    std::fs::write(&meta, metadata("rosbag_v2", &["bag_0.mcap"], "")).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("storage_identifier `rosbag_v2`"), "{e}");
    assert!(e.contains("metadata.yaml"), "{e}");
    std::fs::write(&meta, metadata("mcap", &["bag_0.mcap"], "file")).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(
        e.contains("compressed") && e.contains("ros2 bag convert"),
        "{e}"
    );
    std::fs::write(
        &meta,
        "rosbag2_bagfile_information: [[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]",
    )
    .unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("metadata.yaml"), "{e}");
    std::fs::write(&meta, "just: text\n").unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("not valid rosbag2 metadata"), "{e}");
    std::fs::remove_file(&meta).unwrap();
    std::fs::create_dir(&meta).unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
}

#[test]
fn split_files_merge_by_topic_and_time_and_conflicting_types_name_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    // the second file's messages interleave with the first's
    write_small(&bag.join("b.mcap"), "/p", 5, 5);
    write_small(&bag.join("a.mcap"), "/p", 5, 0);
    std::fs::write(
        bag.join("metadata.yaml"),
        metadata("mcap", &["a.mcap", "b.mcap"], ""),
    )
    .unwrap();
    let r = BagReader::open(&bag).unwrap();
    assert_eq!(r.topics().len(), 1);
    assert_eq!(r.topic("/p").unwrap().message_count, 10);
    let times: Vec<u64> = r
        .messages()
        .unwrap()
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    let mut sorted = times.clone();
    sorted.sort();
    assert_eq!(times, sorted);
    assert_eq!(times.len(), 10);

    let mut w = BagWriter::create(bag.join("b.mcap")).unwrap();
    w.write("/p", 3, &scan(0, 10)).unwrap();
    w.finish().unwrap();
    let e = BagReader::open(&bag).unwrap_err().to_string();
    assert!(
        e.contains("a.mcap") && e.contains("b.mcap") && e.contains("/p"),
        "{e}"
    );
}

#[test]
fn directory_without_metadata_reads_every_file_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    write_small(&dir.path().join("x1.mcap"), "/a", 2, 0);
    write_small(&dir.path().join("x2.mcap"), "/b", 3, 0);
    let r = BagReader::open(dir.path()).unwrap();
    assert_eq!(r.message_count(), 5);
    assert!(
        r.warnings().iter().any(|w| w.contains("no metadata.yaml")),
        "{:?}",
        r.warnings()
    );
    assert!(!r.is_partial());
}

#[test]
fn corrupt_db3_files_give_errors_that_name_them() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.db3");
    write_db3(&good, &[encode(&scan(0, 100)), encode(&scan(1, 100))]);
    let r = BagReader::open(&good).unwrap();
    assert_eq!(r.read_topic::<LaserScan>("/scan").unwrap().len(), 2);

    let mut bytes = std::fs::read(&good).unwrap();
    let bad = dir.path().join("bad.db3");
    for b in &mut bytes[100..] {
        *b = 0xA5;
    }
    std::fs::write(&bad, &bytes).unwrap();
    let e = BagReader::open(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.db3"), "{e}");

    let not_bag = dir.path().join("other.db3");
    rusqlite::Connection::open(&not_bag)
        .unwrap()
        .execute_batch("CREATE TABLE t(x);")
        .unwrap();
    let e = BagReader::open(&not_bag).unwrap_err().to_string();
    assert!(
        e.contains("other.db3") && e.contains("`topics` table"),
        "{e}"
    );

    // a damaged file of a split bag is skipped with a warning
    let bag = dir.path().join("bag");
    std::fs::create_dir(&bag).unwrap();
    std::fs::copy(&good, bag.join("p0.db3")).unwrap();
    std::fs::copy(&bad, bag.join("p1.db3")).unwrap();
    std::fs::write(
        bag.join("metadata.yaml"),
        metadata("sqlite3", &["p0.db3", "p1.db3"], ""),
    )
    .unwrap();
    let r = BagReader::open(&bag).unwrap();
    assert!(r.is_partial());
    assert!(
        r.warnings().iter().any(|w| w.contains("p1.db3")),
        "{:?}",
        r.warnings()
    );
    assert_eq!(r.message_count(), 2);
}

#[test]
fn a_wal_mode_db3_is_read_without_writing_beside_it() {
    let dir = tempfile::tempdir().unwrap();
    let sub = dir.path().join("odd name?#%");
    std::fs::create_dir(&sub).unwrap();
    let path = sub.join("w.db3");
    write_db3(&path, &[encode(&scan(0, 10))]);
    let c = rusqlite::Connection::open(&path).unwrap();
    let mode: String = c
        .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    drop(c);
    let listing = || {
        let mut v: Vec<String> = std::fs::read_dir(&sub)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    };
    assert_eq!(listing(), ["w.db3"]);
    let r = BagReader::open(&path).unwrap();
    assert_eq!(r.read_topic::<LaserScan>("/scan").unwrap().len(), 1);
    drop(r);
    assert_eq!(
        listing(),
        ["w.db3"],
        "no -wal/-shm file is left beside the input"
    );
}

#[test]
fn db3_blobs_above_the_record_limit_are_skipped_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("big.db3");
    let small = encode(&scan(0, 10));
    let big = encode(&scan(1, 1000));
    write_db3(&path, &[small.clone(), big, small.clone()]);
    let opts = ReadOptions {
        max_record_bytes: small.len() as u64 + 10,
    };
    let r = BagReader::open_with(&path, opts).unwrap();
    assert_eq!(r.message_count(), 2);
    assert!(r.is_partial());
    let w = r.warnings().join("\n");
    assert!(
        w.contains("big.db3") && w.contains(MAX_RECORD_BYTES_ENV),
        "{w}"
    );
    assert_eq!(r.read_topic::<LaserScan>("/scan").unwrap().len(), 2);

    let tiny = ReadOptions {
        max_record_bytes: 8,
    };
    let e = BagReader::open_with(&path, tiny).unwrap_err().to_string();
    assert!(e.contains("big.db3") && e.contains("limit"), "{e}");
}

#[test]
fn bag_writer_directories_appear_whole_and_replace_only_bags() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // dropped before finish: nothing appears
    let mut w = BagWriter::create(&out).unwrap();
    w.write("/p", 1, &pose_stamped(1)).unwrap();
    drop(w);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    write_small(&out, "/p", 4, 0);
    assert_eq!(BagReader::open(&out).unwrap().message_count(), 4);
    let yaml = std::fs::read_to_string(out.join(METADATA_FILE)).unwrap();
    assert!(
        yaml.contains("storage_identifier: mcap") && yaml.contains("message_count: 4"),
        "{yaml}"
    );
    // an existing rosbag2 directory is replaced
    write_small(&out, "/q", 2, 0);
    let r = BagReader::open(&out).unwrap();
    assert_eq!(
        topic_list(&r),
        [("/q".to_string(), PoseStamped::TYPE_NAME.to_string(), 2)]
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no temporary left"
    );
    // any other directory is refused
    let other = dir.path().join("photos");
    std::fs::create_dir(&other).unwrap();
    std::fs::write(other.join("a.jpg"), "x").unwrap();
    let e = BagWriter::create(&other).unwrap_err().to_string();
    assert!(e.contains("not a rosbag2 bag"), "{e}");
    assert!(other.join("a.jpg").exists());
    // a name ending in .mcap stays one file
    write_small(&dir.path().join("one.mcap"), "/p", 1, 0);
    assert!(dir.path().join("one.mcap").is_file());
}
