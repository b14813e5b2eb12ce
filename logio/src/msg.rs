//! ROS 2 message types as plain Rust structs, with their CDR codec and `ros2msg` schema text.
//!
//! Field names, types and order follow the ROS 2 interface definitions (Humble and later), so
//! the CDR bytes are what a ROS 2 node publishes and what `ros2 bag play` replays.

use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};

/// A ROS 2 message type: name, `.msg` definition, and CDR codec.
pub trait RosMessage: CdrCodec {
    /// Full type name as ROS 2 spells it, e.g. `"sensor_msgs/msg/LaserScan"`.
    const TYPE_NAME: &'static str;
    /// This type's own field list in `.msg` syntax (no comments, dependencies not included).
    const DEFINITION: &'static str;

    /// Adds every message type this one uses (recursively) to `deps`.
    fn collect_dependencies(deps: &mut Dependencies);

    /// The `ros2msg` schema text, laid out as rosbag2 writes it: this type's definition, then
    /// for each dependency a line of 80 `=`, a line `MSG: pkg/Type`, and its definition.
    fn schema_text() -> String {
        let mut deps = Dependencies::default();
        Self::collect_dependencies(&mut deps);
        let mut text = String::from(Self::DEFINITION);
        for (name, def) in &deps.list {
            text.push('\n');
            text.push_str(&"=".repeat(80));
            text.push_str("\nMSG: ");
            text.push_str(&short_type_name(name));
            text.push('\n');
            text.push_str(def);
        }
        text
    }

    /// Appends the message body (no encapsulation header) to `w`.
    fn encode(&self, w: &mut CdrWriter) {
        self.write_cdr(w);
    }

    /// Reads the message body from `r`.
    fn decode(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Self::read_cdr(r)
    }
}

/// The dependency set of a message type, in depth-first order of first use.
#[derive(Debug, Default, Clone)]
pub struct Dependencies {
    list: Vec<(&'static str, &'static str)>,
}

impl Dependencies {
    /// Adds `M` and, recursively, its dependencies (each type once).
    pub fn add<M: RosMessage>(&mut self) {
        if self.list.iter().any(|(n, _)| *n == M::TYPE_NAME) {
            return;
        }
        self.list.push((M::TYPE_NAME, M::DEFINITION));
        M::collect_dependencies(self);
    }

    /// Type names collected so far.
    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.list.iter().map(|(n, _)| *n)
    }
}

/// `"pkg/msg/Type"` -> `"pkg/Type"` (the form used in `MSG:` lines); other names unchanged.
pub fn short_type_name(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// True if two type names denote the same type, ignoring the optional `/msg/` part
/// (`"nav_msgs/Odometry"` equals `"nav_msgs/msg/Odometry"`).
pub fn same_type_name(a: &str, b: &str) -> bool {
    short_type_name(a) == short_type_name(b)
}

/// Encodes a message to a complete CDR buffer (little-endian header included).
pub fn encode<M: RosMessage>(msg: &M) -> Vec<u8> {
    let mut w = CdrWriter::new();
    msg.encode(&mut w);
    w.into_bytes()
}

/// Decodes a complete CDR buffer (header included, either byte order). Trailing bytes after
/// the message (alignment padding some middlewares append) are ignored.
pub fn decode<M: RosMessage>(bytes: &[u8]) -> Result<M, CdrError> {
    let mut r = CdrReader::new(bytes)?;
    M::decode(&mut r)
}

macro_rules! ros_message {
    (
        type_name: $type_name:literal,
        definition: $def:expr,
        deps: [$($dep:ty),* $(,)?],
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[$fmeta:meta])* pub $field:ident : $fty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $fty, )*
        }

        impl CdrCodec for $name {
            const MIN_WIRE_SIZE: usize = 0 $( + <$fty as CdrCodec>::MIN_WIRE_SIZE )*;
            fn write_cdr(&self, w: &mut CdrWriter) {
                $( self.$field.write_cdr(w); )*
            }
            fn read_cdr(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
                Ok(Self { $( $field: <$fty as CdrCodec>::read_cdr(r)?, )* })
            }
        }

        impl RosMessage for $name {
            const TYPE_NAME: &'static str = $type_name;
            const DEFINITION: &'static str = $def;
            #[allow(unused_variables)]
            fn collect_dependencies(deps: &mut Dependencies) {
                $( deps.add::<$dep>(); )*
            }
        }
    };
}

// ---------------------------------------------------------------- builtin_interfaces

ros_message! {
    type_name: "builtin_interfaces/msg/Time",
    definition: "int32 sec\nuint32 nanosec\n",
    deps: [],
    /// A point in time: `sec` seconds plus `nanosec` nanoseconds (0..1e9).
    #[derive(Default, Copy, Eq, Hash, PartialOrd, Ord)]
    pub struct Time {
        /// Whole seconds.
        pub sec: i32,
        /// Nanoseconds past `sec`, in 0..1_000_000_000.
        pub nanosec: u32,
    }
}

impl Time {
    /// From nanoseconds since the epoch of the log (seconds saturate at `i32::MAX`).
    pub fn from_nanos(ns: u64) -> Self {
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        Self {
            sec,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    /// Nanoseconds; negative times clamp to 0.
    pub fn to_nanos(&self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }
    /// Seconds as f64.
    pub fn as_secs_f64(&self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

ros_message! {
    type_name: "builtin_interfaces/msg/Duration",
    definition: "int32 sec\nuint32 nanosec\n",
    deps: [],
    /// A time span: `sec` seconds plus `nanosec` nanoseconds. Zero = forever for markers.
    #[derive(Default, Copy, Eq, Hash)]
    pub struct Duration {
        /// Whole seconds.
        pub sec: i32,
        /// Nanoseconds past `sec`, in 0..1_000_000_000.
        pub nanosec: u32,
    }
}

// ---------------------------------------------------------------- std_msgs

ros_message! {
    type_name: "std_msgs/msg/Header",
    definition: "builtin_interfaces/Time stamp\nstring frame_id\n",
    deps: [Time],
    /// Stamp and coordinate frame of a message.
    #[derive(Default)]
    pub struct Header {
        /// Time of the data.
        pub stamp: Time,
        /// Frame the data is expressed in (e.g. `map`, `odom`, `base_link`, `laser`).
        pub frame_id: String,
    }
}

impl Header {
    /// A header stamped `stamp_ns` nanoseconds, in frame `frame_id`.
    pub fn new(stamp_ns: u64, frame_id: &str) -> Self {
        Self {
            stamp: Time::from_nanos(stamp_ns),
            frame_id: frame_id.to_string(),
        }
    }
}

ros_message! {
    type_name: "std_msgs/msg/String",
    definition: "string data\n",
    deps: [],
    /// A plain text message (enmbench writes its scripted-event JSON in these, one object per
    /// message, so that any ROS 2 install can play and echo them).
    #[derive(Default, Eq)]
    pub struct StringMsg {
        /// The text (UTF-8).
        pub data: String,
    }
}

ros_message! {
    type_name: "std_msgs/msg/Bool",
    definition: "bool data\n",
    deps: [],
    /// A flag (enmbench writes its filter's declared-convergence flag in these).
    #[derive(Default, Copy, Eq)]
    pub struct BoolMsg {
        /// The flag.
        pub data: bool,
    }
}

ros_message! {
    type_name: "std_msgs/msg/ColorRGBA",
    definition: "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    deps: [],
    /// A colour, each channel in 0..1.
    #[derive(Default, Copy)]
    pub struct ColorRGBA {
        /// Red.
        pub r: f32,
        /// Green.
        pub g: f32,
        /// Blue.
        pub b: f32,
        /// Alpha (1 = opaque).
        pub a: f32,
    }
}

// ---------------------------------------------------------------- geometry_msgs

ros_message! {
    type_name: "geometry_msgs/msg/Point",
    definition: "float64 x\nfloat64 y\nfloat64 z\n",
    deps: [],
    /// A position in metres.
    #[derive(Default, Copy)]
    pub struct Point {
        /// x (m).
        pub x: f64,
        /// y (m).
        pub y: f64,
        /// z (m).
        pub z: f64,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/Quaternion",
    definition: "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    deps: [],
    /// A rotation as a unit quaternion (x, y, z, w). The default is the identity.
    #[derive(Copy)]
    pub struct Quaternion {
        /// x.
        pub x: f64,
        /// y.
        pub y: f64,
        /// z.
        pub z: f64,
        /// w (scalar part).
        pub w: f64,
    }
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/Pose",
    definition: "Point position\nQuaternion orientation\n",
    deps: [Point, Quaternion],
    /// A position (m) and orientation.
    #[derive(Default, Copy)]
    pub struct Pose {
        /// Position (m).
        pub position: Point,
        /// Orientation.
        pub orientation: Quaternion,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/Vector3",
    definition: "float64 x\nfloat64 y\nfloat64 z\n",
    deps: [],
    /// A 3-vector (units depend on use: m, m/s, rad/s, ...).
    #[derive(Default, Copy)]
    pub struct Vector3 {
        /// x.
        pub x: f64,
        /// y.
        pub y: f64,
        /// z.
        pub z: f64,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/Twist",
    definition: "Vector3 linear\nVector3 angular\n",
    deps: [Vector3],
    /// Velocity: linear (m/s) and angular (rad/s).
    #[derive(Default, Copy)]
    pub struct Twist {
        /// Linear velocity (m/s).
        pub linear: Vector3,
        /// Angular velocity (rad/s).
        pub angular: Vector3,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/Transform",
    definition: "Vector3 translation\nQuaternion rotation\n",
    deps: [Vector3, Quaternion],
    /// A rigid transform: translation (m) and rotation.
    #[derive(Default, Copy)]
    pub struct Transform {
        /// Translation (m).
        pub translation: Vector3,
        /// Rotation.
        pub rotation: Quaternion,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/TransformStamped",
    definition: "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
    deps: [Header, Transform],
    /// The pose of frame `child_frame_id` in frame `header.frame_id`.
    #[derive(Default)]
    pub struct TransformStamped {
        /// Stamp and parent frame.
        pub header: Header,
        /// Child frame.
        pub child_frame_id: String,
        /// Child pose in the parent frame.
        pub transform: Transform,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/PoseWithCovariance",
    definition: "Pose pose\nfloat64[36] covariance\n",
    deps: [Pose],
    /// A pose with a 6x6 row-major covariance over (x, y, z, roll, pitch, yaw), in m² / rad².
    #[derive(Copy)]
    pub struct PoseWithCovariance {
        /// The pose.
        pub pose: Pose,
        /// Row-major 6x6 covariance.
        pub covariance: [f64; 36],
    }
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/TwistWithCovariance",
    definition: "Twist twist\nfloat64[36] covariance\n",
    deps: [Twist],
    /// A twist with a 6x6 row-major covariance over (vx, vy, vz, wx, wy, wz).
    #[derive(Copy)]
    pub struct TwistWithCovariance {
        /// The twist.
        pub twist: Twist,
        /// Row-major 6x6 covariance.
        pub covariance: [f64; 36],
    }
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/PoseWithCovarianceStamped",
    definition: "std_msgs/Header header\nPoseWithCovariance pose\n",
    deps: [Header, PoseWithCovariance],
    /// An estimated pose with covariance (e.g. `/mcl/pose` in frame `map`).
    #[derive(Default)]
    pub struct PoseWithCovarianceStamped {
        /// Stamp and frame.
        pub header: Header,
        /// Pose and covariance.
        pub pose: PoseWithCovariance,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/PoseArray",
    definition: "std_msgs/Header header\nPose[] poses\n",
    deps: [Header, Pose],
    /// A set of poses (e.g. `/mcl/particles` in frame `map`).
    #[derive(Default)]
    pub struct PoseArray {
        /// Stamp and frame.
        pub header: Header,
        /// The poses.
        pub poses: Vec<Pose>,
    }
}

ros_message! {
    type_name: "geometry_msgs/msg/PoseStamped",
    definition: "std_msgs/Header header\nPose pose\n",
    deps: [Header, Pose],
    /// A stamped pose.
    #[derive(Default)]
    pub struct PoseStamped {
        /// Stamp and frame.
        pub header: Header,
        /// The pose.
        pub pose: Pose,
    }
}

// ---------------------------------------------------------------- sensor_msgs

ros_message! {
    type_name: "sensor_msgs/msg/LaserScan",
    definition: "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\nfloat32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\nfloat32 range_max\nfloat32[] ranges\nfloat32[] intensities\n",
    deps: [Header],
    /// A planar laser scan in frame `header.frame_id` (e.g. `laser`); angles in radians,
    /// counter-clockwise from the frame's x axis; ranges in metres. Per REP 117, `+inf` means
    /// no return and NaN an invalid measurement.
    #[derive(Default)]
    pub struct LaserScan {
        /// Stamp of the first beam and the laser frame.
        pub header: Header,
        /// Angle of the first beam (rad).
        pub angle_min: f32,
        /// Angle of the last beam (rad).
        pub angle_max: f32,
        /// Angle between beams (rad).
        pub angle_increment: f32,
        /// Time between beams (s).
        pub time_increment: f32,
        /// Time between scans (s).
        pub scan_time: f32,
        /// Minimum valid range (m).
        pub range_min: f32,
        /// Maximum valid range (m).
        pub range_max: f32,
        /// Ranges (m).
        pub ranges: Vec<f32>,
        /// Intensities (device units), empty if the sensor has none.
        pub intensities: Vec<f32>,
    }
}

ros_message! {
    type_name: "sensor_msgs/msg/CompressedImage",
    definition: "std_msgs/Header header\nstring format\nuint8[] data\n",
    deps: [Header],
    /// A compressed image (used inside [`Marker`] for textures).
    #[derive(Default)]
    pub struct CompressedImage {
        /// Stamp and frame.
        pub header: Header,
        /// Format, e.g. `png`, `jpeg`.
        pub format: String,
        /// Compressed bytes.
        pub data: Vec<u8>,
    }
}

// ---------------------------------------------------------------- nav_msgs

ros_message! {
    type_name: "nav_msgs/msg/Odometry",
    definition: "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    deps: [Header, PoseWithCovariance, TwistWithCovariance],
    /// Pose of `child_frame_id` (e.g. `base_link`) in `header.frame_id` (e.g. `odom` or
    /// `map`), and its velocity expressed in `child_frame_id`.
    #[derive(Default)]
    pub struct Odometry {
        /// Stamp and parent frame.
        pub header: Header,
        /// Child (body) frame.
        pub child_frame_id: String,
        /// Pose in the parent frame.
        pub pose: PoseWithCovariance,
        /// Velocity in the child frame.
        pub twist: TwistWithCovariance,
    }
}

ros_message! {
    type_name: "nav_msgs/msg/MapMetaData",
    definition: "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
    deps: [Time, Pose],
    /// Geometry of an occupancy grid.
    #[derive(Default)]
    pub struct MapMetaData {
        /// When the map was loaded.
        pub map_load_time: Time,
        /// Cell size (m/cell).
        pub resolution: f32,
        /// Cells along x.
        pub width: u32,
        /// Cells along y.
        pub height: u32,
        /// Pose of cell (0, 0)'s outer corner in the map frame.
        pub origin: Pose,
    }
}

ros_message! {
    type_name: "nav_msgs/msg/OccupancyGrid",
    definition: "std_msgs/Header header\nMapMetaData info\nint8[] data\n",
    deps: [Header, MapMetaData],
    /// A 2D occupancy grid, row-major from the origin; cells 0..100 (occupancy %) or -1
    /// (unknown).
    #[derive(Default)]
    pub struct OccupancyGrid {
        /// Stamp and frame (usually `map`).
        pub header: Header,
        /// Grid geometry.
        pub info: MapMetaData,
        /// Cells, `width * height` of them.
        pub data: Vec<i8>,
    }
}

// ---------------------------------------------------------------- tf2_msgs

ros_message! {
    type_name: "tf2_msgs/msg/TFMessage",
    definition: "geometry_msgs/TransformStamped[] transforms\n",
    deps: [TransformStamped],
    /// A batch of transforms (`/tf`, `/tf_static`).
    #[derive(Default)]
    pub struct TFMessage {
        /// The transforms.
        pub transforms: Vec<TransformStamped>,
    }
}

// ---------------------------------------------------------------- visualization_msgs

ros_message! {
    type_name: "visualization_msgs/msg/UVCoordinate",
    definition: "float32 u\nfloat32 v\n",
    deps: [],
    /// A texture coordinate in 0..1.
    #[derive(Default, Copy)]
    pub struct UVCoordinate {
        /// u.
        pub u: f32,
        /// v.
        pub v: f32,
    }
}

ros_message! {
    type_name: "visualization_msgs/msg/MeshFile",
    definition: "string filename\nuint8[] data\n",
    deps: [],
    /// A mesh file embedded in a marker.
    #[derive(Default)]
    pub struct MeshFile {
        /// File name (its extension selects the parser).
        pub filename: String,
        /// Raw file bytes.
        pub data: Vec<u8>,
    }
}

ros_message! {
    type_name: "visualization_msgs/msg/Marker",
    definition: "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\nstd_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\nUVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\nbool mesh_use_embedded_materials\n",
    deps: [Header, Pose, Vector3, ColorRGBA, Duration, Point, CompressedImage, UVCoordinate, MeshFile],
    /// A visualization primitive (e.g. walls as a `LINE_LIST` in frame `map`, metres).
    #[derive(Default)]
    pub struct Marker {
        /// Stamp and frame.
        pub header: Header,
        /// Namespace; (ns, id) identifies the marker.
        pub ns: String,
        /// Id within the namespace.
        pub id: i32,
        /// One of the shape constants ([`Marker::LINE_LIST`], ...).
        pub r#type: i32,
        /// [`Marker::ADD`], [`Marker::DELETE`] or [`Marker::DELETEALL`].
        pub action: i32,
        /// Pose of the marker in the frame.
        pub pose: Pose,
        /// Size (m); for line lists `scale.x` is the line width.
        pub scale: Vector3,
        /// Colour.
        pub color: ColorRGBA,
        /// How long the marker lives; zero = forever.
        pub lifetime: Duration,
        /// Re-transform into the frame every frame.
        pub frame_locked: bool,
        /// Points (m) for line/point/list types.
        pub points: Vec<Point>,
        /// Per-point colours (empty = use `color`).
        pub colors: Vec<ColorRGBA>,
        /// Texture URI.
        pub texture_resource: String,
        /// Embedded texture.
        pub texture: CompressedImage,
        /// Texture coordinates per point.
        pub uv_coordinates: Vec<UVCoordinate>,
        /// Text for `TEXT_VIEW_FACING`.
        pub text: String,
        /// Mesh URI for `MESH_RESOURCE`.
        pub mesh_resource: String,
        /// Embedded mesh.
        pub mesh_file: MeshFile,
        /// Use the mesh's own materials.
        pub mesh_use_embedded_materials: bool,
    }
}

impl Marker {
    /// Arrow.
    pub const ARROW: i32 = 0;
    /// Cube.
    pub const CUBE: i32 = 1;
    /// Sphere.
    pub const SPHERE: i32 = 2;
    /// Cylinder.
    pub const CYLINDER: i32 = 3;
    /// Connected line through `points`.
    pub const LINE_STRIP: i32 = 4;
    /// Separate segments, one per pair of `points`.
    pub const LINE_LIST: i32 = 5;
    /// Cubes at `points`.
    pub const CUBE_LIST: i32 = 6;
    /// Spheres at `points`.
    pub const SPHERE_LIST: i32 = 7;
    /// Points.
    pub const POINTS: i32 = 8;
    /// Text facing the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// Mesh.
    pub const MESH_RESOURCE: i32 = 10;
    /// Triangles, one per triple of `points`.
    pub const TRIANGLE_LIST: i32 = 11;
    /// Add or modify.
    pub const ADD: i32 = 0;
    /// Same as ADD.
    pub const MODIFY: i32 = 0;
    /// Delete this marker.
    pub const DELETE: i32 = 2;
    /// Delete all markers.
    pub const DELETEALL: i32 = 3;
}

ros_message! {
    type_name: "visualization_msgs/msg/MarkerArray",
    definition: "Marker[] markers\n",
    deps: [Marker],
    /// A batch of markers (`/world`).
    #[derive(Default)]
    pub struct MarkerArray {
        /// The markers.
        pub markers: Vec<Marker>,
    }
}

/// The `ros2msg` schema text (with dependencies) of a message type this crate knows, by name
/// (`pkg/msg/Type` or `pkg/Type`); `None` for other types. For bags whose storage keeps no
/// schema (older rosbag2 sqlite3 files), so that a copied topic still carries one.
pub fn schema_text_for(type_name: &str) -> Option<String> {
    fn text<M: RosMessage>(name: &str) -> Option<String> {
        same_type_name(name, M::TYPE_NAME).then(M::schema_text)
    }
    text::<LaserScan>(type_name)
        .or_else(|| text::<Odometry>(type_name))
        .or_else(|| text::<TFMessage>(type_name))
        .or_else(|| text::<OccupancyGrid>(type_name))
        .or_else(|| text::<MarkerArray>(type_name))
        .or_else(|| text::<Marker>(type_name))
        .or_else(|| text::<PoseStamped>(type_name))
        .or_else(|| text::<PoseArray>(type_name))
        .or_else(|| text::<PoseWithCovarianceStamped>(type_name))
        .or_else(|| text::<TransformStamped>(type_name))
        .or_else(|| text::<CompressedImage>(type_name))
        .or_else(|| text::<MapMetaData>(type_name))
        .or_else(|| text::<Header>(type_name))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_text_layout() {
        let text = PoseStamped::schema_text();
        let sep = format!("\n{}\n", "=".repeat(80));
        let parts: Vec<&str> = text.split(&sep).collect();
        assert_eq!(parts[0], "std_msgs/Header header\nPose pose\n");
        let names: Vec<&str> = parts[1..]
            .iter()
            .map(|p| p.lines().next().unwrap())
            .collect();
        assert_eq!(
            names,
            [
                "MSG: std_msgs/Header",
                "MSG: builtin_interfaces/Time",
                "MSG: geometry_msgs/Pose",
                "MSG: geometry_msgs/Point",
                "MSG: geometry_msgs/Quaternion"
            ]
        );
    }

    #[test]
    fn dependencies_are_unique() {
        let mut d = Dependencies::default();
        MarkerArray::collect_dependencies(&mut d);
        let names: Vec<_> = d.names().collect();
        let mut sorted = names.clone();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), names.len());
        assert!(names.contains(&"builtin_interfaces/msg/Time"));
        assert!(names.contains(&"sensor_msgs/msg/CompressedImage"));
    }

    #[test]
    fn type_names() {
        assert_eq!(
            short_type_name("nav_msgs/msg/Odometry"),
            "nav_msgs/Odometry"
        );
        assert!(same_type_name("nav_msgs/Odometry", "nav_msgs/msg/Odometry"));
        assert!(!same_type_name("nav_msgs/Odometry", "nav_msgs/msg/Path"));
    }

    #[test]
    fn string_and_bool_round_trip_through_cdr() {
        let m = StringMsg {
            data: "{\"event\":\"kidnap\",\"t_s\":10.5} \u{e9}".into(),
        };
        let bytes = encode(&m);
        // Header (4), length (4) including the terminating NUL, the UTF-8 bytes, the NUL.
        assert_eq!(bytes.len(), 8 + m.data.len() + 1);
        assert_eq!(decode::<StringMsg>(&bytes).unwrap(), m);
        let empty = StringMsg::default();
        assert_eq!(decode::<StringMsg>(&encode(&empty)).unwrap(), empty);
        for flag in [true, false] {
            let b = encode(&BoolMsg { data: flag });
            assert_eq!(b.len(), 5);
            assert_eq!(b[4], u8::from(flag));
            assert_eq!(decode::<BoolMsg>(&b).unwrap().data, flag);
        }
        assert_eq!(StringMsg::schema_text(), "string data\n");
        assert_eq!(BoolMsg::TYPE_NAME, "std_msgs/msg/Bool");
    }

    #[test]
    fn time_nanos() {
        let t = Time::from_nanos(12_345_678_901);
        assert_eq!((t.sec, t.nanosec), (12, 345_678_901));
        assert_eq!(t.to_nanos(), 12_345_678_901);
    }
}
