//! MCAP bags: round trip, determinism, schemas, truncation, bad input and write safety.

use crate::common;

use std::collections::BTreeMap;

use common::*;
use logio::*;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

#[test]
fn round_trip_counts_times_and_values() {
    let dir = tmp();
    let path = dir.path().join("run.mcap");
    let expected = write_every_type(&path);
    let bag = BagReader::open(&path).unwrap();
    assert!(!bag.is_partial());
    assert!(bag.warnings().is_empty());
    let listed: Vec<(&str, &str, u64)> = bag
        .topics()
        .iter()
        .map(|t| (t.topic.as_str(), t.type_name.as_str(), t.message_count))
        .collect();
    assert_eq!(listed, expected);
    for t in bag.topics() {
        assert_eq!(t.message_encoding, "cdr");
        assert_eq!(t.schema_encoding, "ros2msg");
    }

    // every message decodes, in non-decreasing log time, and counts per topic match
    let mut last = 0u64;
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut scans = Vec::new();
    for m in bag.messages().unwrap() {
        let m = m.unwrap();
        assert!(m.log_time_ns >= last, "log time went backwards");
        last = m.log_time_ns;
        *counts.entry(m.topic().to_string()).or_default() += 1;
        match m.type_name() {
            "sensor_msgs/msg/LaserScan" => {
                scans.push((m.log_time_ns, m.decode::<LaserScan>().unwrap()))
            }
            "nav_msgs/msg/Odometry" => drop(m.decode::<Odometry>().unwrap()),
            "tf2_msgs/msg/TFMessage" => drop(m.decode::<TFMessage>().unwrap()),
            "nav_msgs/msg/OccupancyGrid" => {
                assert_eq!(m.decode::<OccupancyGrid>().unwrap(), grid())
            }
            "visualization_msgs/msg/MarkerArray" => {
                assert_eq!(m.decode::<MarkerArray>().unwrap(), markers())
            }
            "visualization_msgs/msg/Marker" => assert_eq!(m.decode::<Marker>().unwrap(), marker(7)),
            "geometry_msgs/msg/PoseWithCovarianceStamped" => {
                drop(m.decode::<PoseWithCovarianceStamped>().unwrap())
            }
            "geometry_msgs/msg/PoseArray" => drop(m.decode::<PoseArray>().unwrap()),
            "geometry_msgs/msg/PoseStamped" => drop(m.decode::<PoseStamped>().unwrap()),
            _ => {}
        }
    }
    for (topic, _, n) in &expected {
        assert_eq!(counts[*topic], *n, "{topic}");
    }
    assert_eq!(scans.len(), 40);
    for (i, (t, s)) in scans.iter().enumerate() {
        let want = scan(i as u64, 1081);
        assert_eq!(*t, i as u64 * 25_000_000);
        assert_eq!(s.header, want.header);
        assert_eq!(encode(s), encode(&want));
    }

    // typed helper and topic filter
    let gt = bag.read_topic::<Odometry>("/ground_truth").unwrap();
    assert_eq!(gt.len(), 40);
    assert_eq!(gt[5].1, odom(5, "map"));
    assert_eq!(gt[5].0, 5 * 25_000_000 + 1);
    let only: Vec<_> = bag
        .messages_on(&["/tf", "/odom"])
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(only.len(), 80);
    assert!(
        only.iter()
            .all(|m| m.topic() == "/tf" || m.topic() == "/odom")
    );
}

#[test]
fn schemas_have_rosbag2_layout_and_qos() {
    let dir = tmp();
    let path = dir.path().join("s.mcap");
    write_every_type(&path);
    let bag = BagReader::open(&path).unwrap();
    let scan = bag.topic("/scan").unwrap();
    let text = String::from_utf8(scan.schema_data.clone()).unwrap();
    assert_eq!(text, LaserScan::schema_text());
    assert!(text.starts_with("std_msgs/Header header\nfloat32 angle_min\n"));
    assert!(text.contains(&format!("\n{}\nMSG: std_msgs/Header\n", "=".repeat(80))));
    assert!(text.contains("\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
    let stat = bag.topic("/tf_static").unwrap();
    assert!(stat.metadata["offered_qos_profiles"].contains("durability: 1"));
    assert!(scan.metadata["offered_qos_profiles"].contains("durability: 2"));

    let bytes = std::fs::read(&path).unwrap();
    let lib = LIBRARY_STR.as_bytes();
    assert!(
        bytes.windows(lib.len()).any(|w| w == lib),
        "library string missing"
    );
    assert!(bytes.windows(4).any(|w| w == b"ros2"), "profile missing");
}

const LIBRARY_STR: &str = logio::bag::LIBRARY;

#[test]
fn writing_twice_gives_identical_bytes() {
    let dir = tmp();
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    write_every_type(&a);
    write_every_type(&b);
    let (x, y) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    assert_eq!(x, y);
    // and a different message changes the file
    let c = dir.path().join("c.mcap");
    let mut w = BagWriter::create(&c).unwrap();
    w.write("/scan", 0, &scan(1, 10)).unwrap();
    w.finish().unwrap();
    assert_ne!(std::fs::read(&c).unwrap(), x);
}

#[test]
fn many_chunks_stay_in_log_time_order() {
    // enough scans for several 1 MiB chunks, written with interleaved, out-of-order times
    let dir = tmp();
    let path = dir.path().join("big.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    let n = 800u64;
    for i in 0..n {
        w.write("/scan", i * 25_000_000, &scan(i, 1081)).unwrap();
        // odometry written late by 30 ms (as if from a lagging queue)
        if i >= 2 {
            let j = i - 2;
            w.write("/odom", j * 25_000_000 + 5_000_000, &odom(j, "odom"))
                .unwrap();
        }
    }
    w.finish().unwrap();
    let bag = BagReader::open(&path).unwrap();
    let times: Vec<u64> = bag
        .messages()
        .unwrap()
        .map(|m| m.unwrap().log_time_ns)
        .collect();
    assert_eq!(times.len() as u64, n + n - 2);
    let mut sorted = times.clone();
    sorted.sort_unstable();
    assert_eq!(times, sorted);
}

#[test]
fn truncated_files_give_partial_reads_or_errors_never_panics() {
    let dir = tmp();
    let path = dir.path().join("full.mcap");
    let mut w = BagWriter::create(&path).unwrap();
    for i in 0..600u64 {
        w.write("/scan", i * 25_000_000, &scan(i, 1081)).unwrap();
        w.write("/odom", i * 25_000_000 + 1, &odom(i, "odom"))
            .unwrap();
    }
    w.finish().unwrap();
    let full = std::fs::read(&path).unwrap();
    let total = BagReader::open(&path).unwrap().message_count();
    assert_eq!(total, 1200);

    let cut_path = dir.path().join("cut.mcap");
    let mut partial_seen = 0;
    let mut errors_seen = 0;
    let n = full.len();
    let cuts = [
        8,
        9,
        20,
        40,
        100,
        1000,
        n / 4,
        n / 3,
        n / 2,
        2 * n / 3,
        n - 200,
        n - 30,
        n - 9,
        n - 1,
    ];
    for &cut in &cuts {
        std::fs::write(&cut_path, &full[..cut]).unwrap();
        match BagReader::open(&cut_path) {
            Ok(bag) => {
                assert!(
                    bag.is_partial(),
                    "cut at {cut} of {n} not reported as partial"
                );
                assert!(!bag.warnings().is_empty());
                let msgs: Vec<_> = bag.messages().unwrap().map(|m| m.unwrap()).collect();
                assert!(
                    !msgs.is_empty() && (msgs.len() as u64) <= total,
                    "cut {cut}: {} messages",
                    msgs.len()
                );
                if cut < n / 2 {
                    assert!(
                        (msgs.len() as u64) < total / 2 + 20,
                        "cut {cut}: too many messages"
                    );
                }
                assert_eq!(msgs.len() as u64, bag.message_count());
                // messages are a prefix of the original: decode and compare a few
                for m in msgs.iter().filter(|m| m.topic() == "/odom").take(3) {
                    let o: Odometry = m.decode().unwrap();
                    let i = (m.log_time_ns - 1) / 25_000_000;
                    assert_eq!(o, odom(i, "odom"));
                }
                partial_seen += 1;
            }
            Err(e) => {
                let text = e.to_string();
                assert!(
                    text.contains("truncated") || text.contains("not an MCAP"),
                    "unclear error at cut {cut}: {text}"
                );
                errors_seen += 1;
            }
        }
    }
    assert!(partial_seen >= 5, "partial reads: {partial_seen}");
    assert!(errors_seen >= 1, "a cut inside the header must be an error");
}

#[test]
fn not_mcap_files_give_clear_errors() {
    let dir = tmp();
    let cases: [(&str, &[u8], &str); 3] = [
        ("empty.mcap", b"", "empty"),
        ("text.mcap", b"hello world, not a bag", "MCAP magic"),
        ("old.bag", b"#ROSBAG V2.0\n", "ROS 1"),
    ];
    for (name, content, hint) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, content).unwrap();
        let e = BagReader::open(&p).unwrap_err();
        assert!(matches!(e, LogError::NotMcap { .. }), "{name}: {e}");
        assert!(e.to_string().contains(hint), "{name}: {e}");
    }
    // a SQLite header is read as a rosbag2 .db3 file: this one is not a database
    let p = dir.path().join("bag.db3");
    std::fs::write(&p, b"SQLite format 3\0rest").unwrap();
    let e = BagReader::open(&p).unwrap_err();
    assert!(matches!(e, LogError::Sqlite { .. }), "{e}");
    assert!(e.to_string().contains("bag.db3"), "{e}");
    let e = BagReader::open(dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, LogError::Open { .. }));
}

#[test]
fn rosbag2_directory_with_one_file_opens() {
    let dir = tmp();
    let bagdir = dir.path().join("rosbag");
    std::fs::create_dir(&bagdir).unwrap();
    let mut w = BagWriter::create(bagdir.join("rosbag_0.mcap")).unwrap();
    w.write("/odom", 1, &odom(0, "odom")).unwrap();
    w.finish().unwrap();
    std::fs::write(
        bagdir.join("metadata.yaml"),
        "rosbag2_bagfile_information: {}\n",
    )
    .unwrap();
    let bag = BagReader::open(&bagdir).unwrap();
    assert_eq!(bag.message_count(), 1);
}

#[test]
fn missing_topic_error_lists_existing_topics() {
    let dir = tmp();
    let path = dir.path().join("t.mcap");
    write_every_type(&path);
    let bag = BagReader::open(&path).unwrap();
    let e = bag.require_topic("/scan_front", None).unwrap_err();
    let text = e.to_string();
    assert!(text.contains("/scan_front"));
    assert!(
        text.contains("/scan  [sensor_msgs/msg/LaserScan]  40 message(s)"),
        "{text}"
    );
    assert!(text.contains("/odom  [nav_msgs/msg/Odometry]"), "{text}");
    assert!(bag.messages_on(&["/nope"]).is_err());
    assert!(bag.read_topic::<LaserScan>("/nope").is_err());
    // wrong type
    let e = bag
        .require_topic("/odom", Some("sensor_msgs/LaserScan"))
        .unwrap_err();
    assert!(matches!(e, LogError::WrongType { .. }));
    assert!(bag.read_topic::<LaserScan>("/odom").is_err());
    assert!(
        bag.require_topic("/odom", Some("nav_msgs/Odometry"))
            .is_ok()
    );
    let m = bag
        .messages_on(&["/odom"])
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    assert!(matches!(
        m.decode::<LaserScan>(),
        Err(LogError::WrongType { .. })
    ));
}

#[test]
fn unwritable_path_fails_at_create() {
    let dir = tmp();
    let e = BagWriter::create(dir.path().join("no/such/dir/run.mcap")).unwrap_err();
    assert!(matches!(e, LogError::Create { .. }));
    assert!(e.to_string().contains("writable"), "{e}");
    let e = BagWriter::create(dir.path()).unwrap_err();
    assert!(e.to_string().contains("directory"), "{e}");
}

#[test]
fn existing_file_survives_a_failed_or_abandoned_write() {
    let dir = tmp();
    let path = dir.path().join("keep.mcap");
    write_every_type(&path);
    let before = std::fs::read(&path).unwrap();
    {
        let mut w = BagWriter::create(&path).unwrap();
        w.write("/scan", 0, &scan(0, 100)).unwrap();
        // a type conflict is a failure before finish
        let e = w.write("/scan", 1, &odom(0, "odom")).unwrap_err();
        assert!(matches!(e, LogError::TopicTypeConflict { .. }));
        // dropped without finish()
    }
    assert_eq!(std::fs::read(&path).unwrap(), before);
    // no temporary files are left behind
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert_eq!(names, ["keep.mcap"]);
    // a finished write replaces it
    let mut w = BagWriter::create(&path).unwrap();
    w.write("/scan", 0, &scan(0, 100)).unwrap();
    w.finish().unwrap();
    assert_eq!(BagReader::open(&path).unwrap().message_count(), 1);
}

#[test]
fn raw_pass_through_copies_foreign_topics() {
    let dir = tmp();
    let src = dir.path().join("in.mcap");
    write_every_type(&src);
    let out = dir.path().join("out.mcap");
    let bag = BagReader::open(&src).unwrap();
    let mut w = BagWriter::create(&out).unwrap();
    for m in bag.messages_on(&["/scan", "/tf_static"]).unwrap() {
        w.write_raw(&m.unwrap()).unwrap();
    }
    w.write("/mcl/pose", 7, &pose_cov(0)).unwrap();
    w.finish().unwrap();
    let copy = BagReader::open(&out).unwrap();
    assert_eq!(copy.topic("/scan").unwrap().message_count, 40);
    assert_eq!(
        copy.topic("/scan").unwrap().schema_data,
        bag.topic("/scan").unwrap().schema_data
    );
    assert_eq!(
        copy.topic("/tf_static").unwrap().metadata,
        bag.topic("/tf_static").unwrap().metadata
    );
    let a = bag.read_topic::<LaserScan>("/scan").unwrap();
    let b = copy.read_topic::<LaserScan>("/scan").unwrap();
    for ((ta, sa), (tb, sb)) in a.iter().zip(&b) {
        assert_eq!(ta, tb);
        assert_eq!(encode(sa), encode(sb));
    }
}

#[test]
fn dense_cut_sweep_never_panics() {
    let dir = tmp();
    let path = dir.path().join("all.mcap");
    write_every_type(&path);
    let full = std::fs::read(&path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut opened = 0;
    for cut in (0..full.len())
        .step_by(173)
        .chain(full.len() - 64..full.len())
    {
        std::fs::write(&cut_path, &full[..cut]).unwrap();
        if let Ok(bag) = BagReader::open(&cut_path) {
            opened += 1;
            for m in bag.messages().unwrap() {
                let m = m.unwrap();
                assert_eq!(m.data.first(), Some(&0u8));
            }
        }
    }
    assert!(opened > 0);
}
