//! Reading recorded robot logs (ROS 2 MCAP) into the plain data the trainer
//! and the localizer need: scans, pose tracks and the laser mount.
//!
//! Works on any ROS 2 bag with `sensor_msgs/msg/LaserScan` and a pose source
//! (`nav_msgs/msg/Odometry`, `geometry_msgs/msg/PoseStamped` or
//! `geometry_msgs/msg/PoseWithCovarianceStamped`), not only on our own
//! recordings.

use crate::tf::{TfTree, frame_name};
use anyhow::{Result, bail};
use logio::BagReader;
use logio::msg::same_type_name;
use logio::msg::{LaserScan, Odometry, PoseStamped, PoseWithCovarianceStamped};
use mcl::Pose2;

pub use crate::track::{PoseTrack, interpolate};

/// Reads a pose track from `topic`, whatever its pose message type.
pub fn read_pose_track(bag: &BagReader, topic: &str) -> Result<PoseTrack> {
    let info = bag.require_topic(topic, None)?;
    let type_name = info.type_name.clone();
    let mut samples = Vec::new();
    for raw in bag.messages_on(&[topic])? {
        let raw = raw?;
        let (stamp, pose) = if same_type_name(&type_name, "nav_msgs/msg/Odometry") {
            let m: Odometry = raw.decode()?;
            (m.header.stamp.to_nanos(), m.pose.pose.to_planar())
        } else if same_type_name(&type_name, "geometry_msgs/msg/PoseStamped") {
            let m: PoseStamped = raw.decode()?;
            (m.header.stamp.to_nanos(), m.pose.to_planar())
        } else if same_type_name(&type_name, "geometry_msgs/msg/PoseWithCovarianceStamped") {
            let m: PoseWithCovarianceStamped = raw.decode()?;
            (m.header.stamp.to_nanos(), m.pose.pose.to_planar())
        } else {
            bail!(
                "topic {topic} has type {type_name}; a pose topic must be nav_msgs/msg/Odometry, \
                 geometry_msgs/msg/PoseStamped or geometry_msgs/msg/PoseWithCovarianceStamped"
            );
        };
        samples.push((stamp, Pose2::new(pose.0, pose.1, pose.2)));
    }
    let track = PoseTrack::from_samples(samples);
    if track.is_empty() {
        bail!("topic {topic} holds no usable (finite) poses");
    }
    Ok(track)
}

/// Reads every LaserScan on `topic`, in log order.
pub fn read_scans(bag: &BagReader, topic: &str) -> Result<Vec<LaserScan>> {
    bag.require_topic(topic, Some("sensor_msgs/msg/LaserScan"))?;
    let scans: Vec<LaserScan> = bag
        .read_topic::<LaserScan>(topic)?
        .into_iter()
        .map(|(_, s)| s)
        .collect();
    if scans.is_empty() {
        bail!("topic {topic} holds no scans");
    }
    Ok(scans)
}

/// Pose of `laser_frame` in `base_frame` (the laser mount) through any chain
/// of frames in `tree`, e.g. `base_footprint -> base_link -> laser`. Static
/// edges are used as they are, `/tf` edges at their first sample. If the
/// frames are not connected the laser is assumed at the base origin, and a
/// warning says so and lists the tree.
pub fn laser_mount(tree: &TfTree, base_frame: &str, laser_frame: &str) -> Pose2 {
    if frame_name(base_frame) == frame_name(laser_frame) {
        return Pose2::identity();
    }
    match tree.lookup_fixed(base_frame, laser_frame) {
        Some(p) => p,
        None => {
            eprintln!(
                "warning: no transform chain {base_frame} -> {laser_frame} in /tf_static or /tf; \
                 assuming the laser sits at the origin of {base_frame}. Transforms in the log:\n{}",
                tree.describe()
            );
            Pose2::identity()
        }
    }
}

/// The frames a pose topic gives: the header's frame (the parent, e.g. `map`
/// or `odom`) and, for `nav_msgs/msg/Odometry`, the `child_frame_id` (the
/// robot's base frame), from its first message.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TopicFrames {
    /// Frame the poses are given in.
    pub frame_id: String,
    /// Frame whose pose is given, if the message type names it.
    pub child_frame_id: Option<String>,
}

/// Reads the [`TopicFrames`] of a pose topic (see [`read_pose_track`] for the
/// types). Empty frames if the topic has no message.
pub fn topic_frames(bag: &BagReader, topic: &str) -> Result<TopicFrames> {
    let info = bag.require_topic(topic, None)?;
    let type_name = info.type_name.clone();
    let Some(raw) = bag.messages_on(&[topic])?.next() else {
        return Ok(TopicFrames::default());
    };
    let raw = raw?;
    let name = |s: &str| frame_name(s).to_string();
    Ok(if same_type_name(&type_name, "nav_msgs/msg/Odometry") {
        let m: Odometry = raw.decode()?;
        TopicFrames {
            frame_id: name(&m.header.frame_id),
            child_frame_id: Some(name(&m.child_frame_id)).filter(|c| !c.is_empty()),
        }
    } else if same_type_name(&type_name, "geometry_msgs/msg/PoseStamped") {
        let m: PoseStamped = raw.decode()?;
        TopicFrames {
            frame_id: name(&m.header.frame_id),
            child_frame_id: None,
        }
    } else {
        let m: PoseWithCovarianceStamped = raw.decode()?;
        TopicFrames {
            frame_id: name(&m.header.frame_id),
            child_frame_id: None,
        }
    })
}

/// The robot's base frame: `explicit` (a `--base-frame`) if given, else the
/// `child_frame_id` of the odometry, else `base_link`. Says which it took
/// when the two given ones disagree.
pub fn base_frame(explicit: Option<&str>, odometry: &TopicFrames) -> String {
    let from_data = odometry.child_frame_id.as_deref();
    match (explicit, from_data) {
        (Some(e), Some(d)) if frame_name(e) != d => {
            eprintln!(
                "warning: --base-frame {e} differs from the odometry's child_frame_id {d}; \
                 using {e}"
            );
            frame_name(e).to_string()
        }
        (Some(e), _) => frame_name(e).to_string(),
        (None, Some(d)) => d.to_string(),
        (None, None) => crate::ros::BASE_FRAME.to_string(),
    }
}

/// Stamp of beam `i` of a scan, nanoseconds (ROS: the header stamp is the
/// time of the first beam; `time_increment` is the time between beams).
pub fn beam_stamp(scan: &LaserScan, i: usize) -> u64 {
    planar::beam_stamp_ns(scan.header.stamp.to_nanos(), scan.time_increment, i)
}
