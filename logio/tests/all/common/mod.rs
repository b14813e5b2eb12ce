//! Sample messages of every type, shared by the integration tests.
#![allow(dead_code)]

use logio::*;

pub fn header(t_ns: u64, frame: &str) -> Header {
    Header::new(t_ns, frame)
}

pub fn cov(seed: f64) -> [f64; 36] {
    let mut c = [0.0; 36];
    for (i, v) in c.iter_mut().enumerate() {
        *v = seed * (i as f64 + 1.0) * 1e-3;
    }
    c
}

pub fn scan(i: u64, beams: usize) -> LaserScan {
    let ranges: Vec<f32> = (0..beams)
        .map(|k| match k % 97 {
            13 => f32::INFINITY,
            41 => f32::NAN,
            _ => 0.5 + ((k as u64 * 7 + i * 13) % 2900) as f32 * 0.01,
        })
        .collect();
    LaserScan {
        header: header(i * 25_000_000, "laser"),
        angle_min: -2.356_194_5,
        angle_max: 2.356_194_5,
        angle_increment: 0.004_363_323,
        time_increment: 1.0 / 40.0 / 1440.0,
        scan_time: 0.025,
        range_min: 0.1,
        range_max: 30.0,
        ranges,
        intensities: if i.is_multiple_of(2) {
            vec![]
        } else {
            vec![1.0, 2.0, 3.5]
        },
    }
}

pub fn odom(i: u64, frame: &str) -> Odometry {
    let t = i as f64 * 0.02;
    Odometry {
        header: header(i * 20_000_000, frame),
        child_frame_id: "base_link".into(),
        pose: PoseWithCovariance {
            pose: Pose::planar(t.cos(), t.sin() * 2.0, t * 0.3),
            covariance: cov(1.0 + t),
        },
        twist: TwistWithCovariance {
            twist: Twist {
                linear: Vector3 {
                    x: 0.5,
                    y: 0.0,
                    z: 0.0,
                },
                angular: Vector3 {
                    x: 0.0,
                    y: 0.0,
                    z: -0.25,
                },
            },
            covariance: cov(2.0),
        },
    }
}

pub fn tf(i: u64) -> TFMessage {
    TFMessage {
        transforms: vec![
            TransformStamped {
                header: header(i * 20_000_000, "map"),
                child_frame_id: "odom".into(),
                transform: Transform::planar(0.1, -0.2, 0.01 * i as f64),
            },
            TransformStamped {
                header: header(i * 20_000_000, "odom"),
                child_frame_id: "base_link".into(),
                transform: Transform::planar(i as f64 * 0.01, 0.0, 0.5),
            },
        ],
    }
}

pub fn tf_static() -> TFMessage {
    TFMessage {
        transforms: vec![TransformStamped {
            header: header(0, "base_link"),
            child_frame_id: "laser".into(),
            transform: Transform::planar(0.2, 0.0, 0.0),
        }],
    }
}

pub fn grid() -> OccupancyGrid {
    let (w, h) = (37u32, 23u32);
    OccupancyGrid {
        header: header(0, "map"),
        info: MapMetaData {
            map_load_time: Time::from_nanos(0),
            resolution: 0.05,
            width: w,
            height: h,
            origin: Pose::planar(-1.0, -0.5, 0.0),
        },
        data: (0..w * h)
            .map(|k| match k % 5 {
                0 => -1,
                1 => 100,
                _ => 0,
            })
            .collect(),
    }
}

pub fn marker(id: i32) -> Marker {
    Marker {
        header: header(0, "map"),
        ns: "walls".into(),
        id,
        r#type: Marker::LINE_LIST,
        action: Marker::ADD,
        pose: Pose::default(),
        scale: Vector3 {
            x: 0.05,
            y: 0.0,
            z: 0.0,
        },
        color: ColorRGBA {
            r: 0.2,
            g: 0.3,
            b: 0.9,
            a: 1.0,
        },
        lifetime: Duration::default(),
        frame_locked: id % 2 == 0,
        points: (0..6)
            .map(|k| Point {
                x: k as f64,
                y: (k * id) as f64 * 0.5,
                z: 0.0,
            })
            .collect(),
        colors: vec![ColorRGBA {
            r: 1.0,
            g: 0.0,
            b: 0.0,
            a: 0.5,
        }],
        texture_resource: String::new(),
        texture: CompressedImage {
            header: header(0, ""),
            format: "png".into(),
            data: vec![1, 2, 3],
        },
        uv_coordinates: vec![UVCoordinate { u: 0.25, v: 0.75 }],
        text: "wall ü".into(),
        mesh_resource: String::new(),
        mesh_file: MeshFile {
            filename: "m.stl".into(),
            data: vec![9, 8],
        },
        mesh_use_embedded_materials: true,
    }
}

pub fn markers() -> MarkerArray {
    MarkerArray {
        markers: (0..3).map(marker).collect(),
    }
}

pub fn pose_cov(i: u64) -> PoseWithCovarianceStamped {
    PoseWithCovarianceStamped {
        header: header(i * 25_000_000, "map"),
        pose: PoseWithCovariance {
            pose: Pose::planar(1.0 + i as f64 * 0.01, 2.0, -0.4),
            covariance: cov(0.5),
        },
    }
}

pub fn particles(i: u64) -> PoseArray {
    PoseArray {
        header: header(i * 25_000_000, "map"),
        poses: (0..20)
            .map(|k| Pose::planar(k as f64 * 0.1, -(k as f64) * 0.2, k as f64 * 0.3))
            .collect(),
    }
}

pub fn pose_stamped(i: u64) -> PoseStamped {
    PoseStamped {
        header: header(i, "map"),
        pose: Pose::planar(3.0, 4.0, 1.0),
    }
}

/// Writes one bag holding every message type; returns (topic, type name, count).
pub fn write_every_type(path: &std::path::Path) -> Vec<(&'static str, &'static str, u64)> {
    let mut w = BagWriter::create(path).unwrap();
    w.write("/tf_static", 0, &tf_static()).unwrap();
    w.write("/map", 0, &grid()).unwrap();
    w.write("/world", 0, &markers()).unwrap();
    w.write("/marker", 0, &marker(7)).unwrap();
    w.write("/pose_stamped", 0, &pose_stamped(0)).unwrap();
    for i in 0..40u64 {
        let t = i * 25_000_000;
        w.write("/scan", t, &scan(i, 1081)).unwrap();
        w.write("/odom", t + 1, &odom(i, "odom")).unwrap();
        w.write("/ground_truth", t + 1, &odom(i, "map")).unwrap();
        w.write("/tf", t + 2, &tf(i)).unwrap();
        w.write("/mcl/pose", t + 3, &pose_cov(i)).unwrap();
        w.write("/mcl/particles", t + 3, &particles(i)).unwrap();
    }
    // the remaining geometry types as standalone topics
    w.write(
        "/point",
        0,
        &Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
    )
    .unwrap();
    w.write(
        "/vector",
        0,
        &Vector3 {
            x: 1.0,
            y: -2.0,
            z: 0.5,
        },
    )
    .unwrap();
    w.write("/quat", 0, &Quaternion::from_yaw(0.7)).unwrap();
    w.write("/pose", 0, &Pose::planar(1.0, 2.0, 3.0)).unwrap();
    w.write("/twist", 0, &odom(3, "odom").twist.twist).unwrap();
    w.write("/transform", 0, &Transform::planar(1.0, 1.0, 1.0))
        .unwrap();
    w.write("/transform_stamped", 0, &tf(1).transforms[0])
        .unwrap();
    w.write("/pose_cov", 0, &pose_cov(1).pose).unwrap();
    w.write("/twist_cov", 0, &odom(1, "odom").twist).unwrap();
    w.write("/header", 0, &header(5, "base_link")).unwrap();
    w.write("/time", 0, &Time::from_nanos(1_500_000_000))
        .unwrap();
    w.write("/duration", 0, &Duration { sec: 2, nanosec: 5 })
        .unwrap();
    w.write(
        "/color",
        0,
        &ColorRGBA {
            r: 0.1,
            g: 0.2,
            b: 0.3,
            a: 0.4,
        },
    )
    .unwrap();
    w.write("/map_meta", 0, &grid().info).unwrap();
    w.write(
        "/string",
        0,
        &StringMsg {
            data: "{\"event\":\"header\"}".into(),
        },
    )
    .unwrap();
    w.write("/bool", 0, &BoolMsg { data: true }).unwrap();
    w.finish().unwrap();
    vec![
        ("/bool", "std_msgs/msg/Bool", 1),
        ("/color", "std_msgs/msg/ColorRGBA", 1),
        ("/duration", "builtin_interfaces/msg/Duration", 1),
        ("/ground_truth", "nav_msgs/msg/Odometry", 40),
        ("/header", "std_msgs/msg/Header", 1),
        ("/map", "nav_msgs/msg/OccupancyGrid", 1),
        ("/map_meta", "nav_msgs/msg/MapMetaData", 1),
        ("/marker", "visualization_msgs/msg/Marker", 1),
        ("/mcl/particles", "geometry_msgs/msg/PoseArray", 40),
        (
            "/mcl/pose",
            "geometry_msgs/msg/PoseWithCovarianceStamped",
            40,
        ),
        ("/odom", "nav_msgs/msg/Odometry", 40),
        ("/point", "geometry_msgs/msg/Point", 1),
        ("/pose", "geometry_msgs/msg/Pose", 1),
        ("/pose_cov", "geometry_msgs/msg/PoseWithCovariance", 1),
        ("/pose_stamped", "geometry_msgs/msg/PoseStamped", 1),
        ("/quat", "geometry_msgs/msg/Quaternion", 1),
        ("/scan", "sensor_msgs/msg/LaserScan", 40),
        ("/string", "std_msgs/msg/String", 1),
        ("/tf", "tf2_msgs/msg/TFMessage", 40),
        ("/tf_static", "tf2_msgs/msg/TFMessage", 1),
        ("/time", "builtin_interfaces/msg/Time", 1),
        ("/transform", "geometry_msgs/msg/Transform", 1),
        (
            "/transform_stamped",
            "geometry_msgs/msg/TransformStamped",
            1,
        ),
        ("/twist", "geometry_msgs/msg/Twist", 1),
        ("/twist_cov", "geometry_msgs/msg/TwistWithCovariance", 1),
        ("/vector", "geometry_msgs/msg/Vector3", 1),
        ("/world", "visualization_msgs/msg/MarkerArray", 1),
    ]
}
