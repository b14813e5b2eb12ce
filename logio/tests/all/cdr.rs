//! CDR codec: round trips of every message type, a hand-computed byte layout, big-endian
//! input, and truncated / garbage input that must give errors, never panics.

use crate::common;

use std::fmt::Debug;

use common::*;
use logio::*;
use proptest::prelude::*;

/// Encode -> decode gives an equal message and re-encodes to identical bytes (which also
/// covers NaN ranges, where `==` cannot), and every strict prefix of the buffer fails.
fn check<M: RosMessage + PartialEq + Debug>(m: &M, nan_inside: bool) {
    let bytes = encode(m);
    let back: M = decode(&bytes).unwrap_or_else(|e| panic!("{}: {e}", M::TYPE_NAME));
    if !nan_inside {
        assert_eq!(&back, m, "{}", M::TYPE_NAME);
    }
    assert_eq!(encode(&back), bytes, "{} re-encode", M::TYPE_NAME);
    for cut in 0..bytes.len() {
        assert!(
            decode::<M>(&bytes[..cut]).is_err(),
            "{} decoded from a buffer cut at {cut} of {}",
            M::TYPE_NAME,
            bytes.len()
        );
    }
}

#[test]
fn every_message_type_round_trips_and_rejects_every_cut() {
    check(&Time::from_nanos(1_234_567_890_123), false);
    check(
        &Duration {
            sec: -3,
            nanosec: 7,
        },
        false,
    );
    check(&header(42, "base_link"), false);
    check(
        &ColorRGBA {
            r: 0.1,
            g: 0.2,
            b: 0.3,
            a: 0.4,
        },
        false,
    );
    check(
        &Point {
            x: 1.0,
            y: -2.0,
            z: 3.5,
        },
        false,
    );
    check(&Quaternion::from_yaw(1.2), false);
    check(&Pose::planar(1.0, 2.0, -0.3), false);
    check(
        &Vector3 {
            x: 4.0,
            y: 5.0,
            z: 6.0,
        },
        false,
    );
    check(&odom(3, "odom").twist.twist, false);
    check(&Transform::planar(0.2, 0.0, 0.1), false);
    check(&tf(2).transforms[1], false);
    check(&pose_cov(1).pose, false);
    check(&odom(1, "odom").twist, false);
    check(&pose_cov(5), false);
    check(&particles(2), false);
    check(&pose_stamped(9), false);
    check(&scan(1, 1081), true);
    check(&scan(2, 0), false);
    check(&odom(7, "map"), false);
    check(&grid().info, false);
    check(&grid(), false);
    check(&tf(4), false);
    check(&tf_static(), false);
    check(&marker(3).texture, false);
    check(&UVCoordinate { u: 0.5, v: 0.25 }, false);
    check(&marker(3).mesh_file, false);
    check(&marker(3), false);
    check(&markers(), false);
    check(&MarkerArray::default(), false);
}

/// PoseStamped with stamp (1 s, 2 ns), frame "ab", position (1, 2, 3), identity rotation,
/// laid out by hand.
fn pose_stamped_bytes(big_endian: bool) -> Vec<u8> {
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let f64b = |v: f64| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut b = vec![0x00, if big_endian { 0x00 } else { 0x01 }, 0x00, 0x00];
    b.extend_from_slice(&u32b(1)); // offset 0: stamp.sec
    b.extend_from_slice(&u32b(2)); // offset 4: stamp.nanosec
    b.extend_from_slice(&u32b(3)); // offset 8: string length incl. NUL
    b.extend_from_slice(b"ab\0"); // offset 12..15
    b.push(0); // offset 15: padding so the f64 starts at 16
    for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0] {
        b.extend_from_slice(&f64b(v));
    }
    assert_eq!(b.len(), 4 + 72);
    b
}

fn pose_stamped_ref() -> PoseStamped {
    PoseStamped {
        header: Header {
            stamp: Time { sec: 1, nanosec: 2 },
            frame_id: "ab".into(),
        },
        pose: Pose {
            position: Point {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            orientation: Quaternion::default(),
        },
    }
}

#[test]
fn hand_computed_layout_with_padding_and_nul() {
    assert_eq!(encode(&pose_stamped_ref()), pose_stamped_bytes(false));
}

#[test]
fn big_endian_input_decodes() {
    let m: PoseStamped = decode(&pose_stamped_bytes(true)).unwrap();
    assert_eq!(m, pose_stamped_ref());
}

#[test]
fn laser_scan_layout_by_hand() {
    let s = LaserScan {
        header: Header::new(0, "l"),
        angle_min: -1.0,
        angle_max: 1.0,
        angle_increment: 0.5,
        time_increment: 0.0,
        scan_time: 0.025,
        range_min: 0.1,
        range_max: 30.0,
        ranges: vec![1.0, f32::INFINITY],
        intensities: vec![],
    };
    let b = encode(&s);
    // 8 (stamp) + 4 + 2 ("l\0") + 2 pad + 7*4 floats + 4 + 8 + 4
    assert_eq!(b.len(), 4 + 8 + 4 + 2 + 2 + 28 + 4 + 8 + 4);
    assert_eq!(&b[4 + 8..4 + 14], &[2, 0, 0, 0, b'l', 0]);
    assert_eq!(&b[4 + 14..4 + 16], &[0, 0]);
    assert_eq!(&b[4 + 16..4 + 20], &(-1.0f32).to_le_bytes());
    let ranges_at = 4 + 16 + 28;
    assert_eq!(&b[ranges_at..ranges_at + 4], &2u32.to_le_bytes());
    assert_eq!(
        &b[ranges_at + 8..ranges_at + 12],
        &f32::INFINITY.to_le_bytes()
    );
    assert_eq!(&b[b.len() - 4..], &0u32.to_le_bytes());
}

#[test]
fn unknown_encapsulation_is_an_error() {
    let mut b = encode(&pose_stamped_ref());
    b[1] = 0x07; // XCDR2
    assert!(matches!(
        decode::<PoseStamped>(&b),
        Err(CdrError::UnsupportedEncapsulation(0, 7))
    ));
}

fn arb_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -100.0f32..100.0,
        1 => Just(f32::INFINITY),
        1 => Just(f32::NAN),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn laser_scan_round_trip(
        frame in "[a-z_/]{0,12}",
        sec in 0i32..1_000_000,
        nanosec in 0u32..1_000_000_000,
        a in -3.2f32..3.2,
        ranges in proptest::collection::vec(arb_f32(), 0..300),
        intensities in proptest::collection::vec(0.0f32..1000.0, 0..50),
    ) {
        let s = LaserScan {
            header: Header { stamp: Time { sec, nanosec }, frame_id: frame },
            angle_min: a,
            angle_max: -a,
            angle_increment: 0.01,
            time_increment: 1e-5,
            scan_time: 0.025,
            range_min: 0.1,
            range_max: 30.0,
            ranges,
            intensities,
        };
        let bytes = encode(&s);
        let back: LaserScan = decode(&bytes).unwrap();
        prop_assert_eq!(back.ranges.len(), s.ranges.len());
        for (x, y) in back.ranges.iter().zip(&s.ranges) {
            prop_assert_eq!(x.to_bits(), y.to_bits());
        }
        prop_assert_eq!(&back.header, &s.header);
        prop_assert_eq!(&back.intensities, &s.intensities);
        prop_assert_eq!(encode(&back), bytes);
    }

    #[test]
    fn odometry_and_pose_array_round_trip(
        x in -1e3f64..1e3, y in -1e3f64..1e3, yaw in -7.0f64..7.0,
        n in 0usize..40, child in "[a-z]{0,9}",
    ) {
        let mut o = odom(1, "odom");
        o.pose.pose = Pose::planar(x, y, yaw);
        o.child_frame_id = child;
        prop_assert_eq!(decode::<Odometry>(&encode(&o)).unwrap(), o);
        let pa = PoseArray {
            header: Header::new(5, "map"),
            poses: (0..n).map(|k| Pose::planar(x + k as f64, y, yaw)).collect(),
        };
        prop_assert_eq!(decode::<PoseArray>(&encode(&pa)).unwrap(), pa);
    }

    #[test]
    fn garbage_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let mut b = bytes.clone();
        if b.len() >= 2 { b[0] = 0; b[1] &= 1; } // make most inputs pass the header check
        let _ = decode::<LaserScan>(&b);
        let _ = decode::<MarkerArray>(&b);
        let _ = decode::<OccupancyGrid>(&b);
        let _ = decode::<TFMessage>(&b);
        let _ = decode::<Odometry>(&b);
        let _ = decode::<PoseArray>(&bytes);
    }
}
