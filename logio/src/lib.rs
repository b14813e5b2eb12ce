//! Robot log I/O for enmbench, independent of the simulator, the map and the filter, so it
//! works on real robots' logs:
//!
//! - [`msg`] — ROS 2 message types (LaserScan, Odometry, TFMessage, OccupancyGrid, markers,
//!   poses, ...) as plain structs with a hand-written CDR codec ([`cdr`]) and the `ros2msg`
//!   schema text rosbag2 writes;
//! - [`bag`] — [`BagWriter`] (chunked zstd MCAP, profile `ros2`, crash-safe, deterministic)
//!   and [`BagReader`] (topics with types and counts, messages in log-time order, typed
//!   decoding, a documented fallback for truncated files);
//! - [`tum`] — TUM trajectories (`t x y z qx qy qz qw`);
//! - [`enm_json`] — the original ENM-MCL JSON dataset layout;
//! - [`planar`] — yaw <-> quaternion and other planar helpers (bit-identical via `libm`);
//! - [`fsutil`] — how every output is written without destroying data (temporary sibling and
//!   rename, devices and FIFOs written through, symbolic links kept, no temporary file left).

pub mod bag;
pub mod cdr;
pub mod enm_json;
pub mod error;
pub mod fsutil;
pub mod msg;
pub mod planar;
pub mod tum;

pub use crate::planar::{quaternion_to_yaw, yaw_to_quaternion};
pub use ::planar::wrap_angle;
pub use bag::{
    BagCompression, BagOptions, BagReader, BagWriter, Messages, Qos, RawMessage, ReadOptions,
    TopicInfo,
};
pub use cdr::{CdrError, CdrReader, CdrWriter};
pub use enm_json::{EnmDataset, EnmScan};
pub use error::LogError;
pub use msg::{
    BoolMsg, ColorRGBA, CompressedImage, Duration, Header, LaserScan, MapMetaData, Marker,
    MarkerArray, MeshFile, OccupancyGrid, Odometry, Point, Pose, PoseArray, PoseStamped,
    PoseWithCovariance, PoseWithCovarianceStamped, Quaternion, RosMessage, StringMsg, TFMessage,
    Time, Transform, TransformStamped, Twist, TwistWithCovariance, UVCoordinate, Vector3, decode,
    encode,
};
pub use tum::TumPose;
