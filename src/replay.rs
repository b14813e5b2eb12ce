//! Localizing a recorded log: what the filter reads of a ROS 2 bag, the
//! loop of the filter over its scans (publishing as it goes), and the copy
//! of the input into the output bag (`enmbench localize`).

use crate::localizer::Localizer;
use crate::logs::{PoseTrack, base_frame, laser_mount, read_pose_track, read_scans, topic_frames};
use crate::progress;
use crate::ros;
use crate::session::{Publish, Session};
use crate::tf::{TfTree, frame_name};
use anyhow::{Context, Result};
use logio::msg::{TFMessage, TransformStamped};
use logio::{BagReader, BagWriter};
use std::path::Path;

/// The topics and frames to read a log by.
#[derive(Clone, Debug)]
pub struct LogTopics {
    /// LaserScan topic.
    pub scan: String,
    /// Odometry topic (nav_msgs/Odometry, odom -> base frame).
    pub odom: String,
    /// Ground-truth topic (read when the log has it).
    pub gt: String,
    /// Robot base frame (`None`: the odometry's child frame, else base_link).
    pub base_frame: Option<String>,
}

/// What the filter reads of the input log.
pub struct InputLog {
    /// The log, open.
    pub bag: BagReader,
    /// The scans, in log order.
    pub scans: Vec<planar::LaserScan>,
    /// Odometry: the base pose in `odom_frame`.
    pub odom: PoseTrack,
    /// Ground truth (map frame), if the log has it.
    pub gt: Option<PoseTrack>,
    /// The odometry's frame (the child of the published `map -> odom`).
    pub odom_frame: String,
    /// The laser's pose in the base frame.
    pub mount: mcl::Pose2,
}

impl InputLog {
    /// Reads `path` (any bag [`BagReader`] opens) by `topics`; warns about
    /// what the reader skipped.
    pub fn read(path: &Path, topics: &LogTopics) -> Result<Self> {
        let bag = BagReader::open(path).with_context(|| format!("opening {}", path.display()))?;
        for w in bag.warnings() {
            eprintln!("warning: {}: {w}", path.display());
        }
        let scans = read_scans(&bag, &topics.scan)?;
        let odom = read_pose_track(&bag, &topics.odom).with_context(|| {
            format!(
                "the localizer needs odometry; topics in {}:\n{}",
                path.display(),
                bag.describe_topics()
            )
        })?;
        let gt: Option<PoseTrack> = bag
            .topic(&topics.gt)
            .map(|_| read_pose_track(&bag, &topics.gt))
            .transpose()?;
        let odom_frames = topic_frames(&bag, &topics.odom)?;
        let base = base_frame(topics.base_frame.as_deref(), &odom_frames);
        let odom_frame = Some(odom_frames.frame_id.clone())
            .filter(|f| !f.is_empty())
            .unwrap_or_else(|| ros::ODOM_FRAME.to_string());
        let mount = laser_mount(&TfTree::read(&bag)?, &base, &scans[0].header.frame_id);
        Ok(Self {
            bag,
            scans: scans
                .into_iter()
                .map(logio::LaserScan::into_planar)
                .collect(),
            odom,
            gt,
            odom_frame,
            mount,
        })
    }
}

/// Runs the filter over every scan that has odometry; with `writer`, publishes
/// `map -> odom`, `/mcl/pose` and `/mcl/particles` (at most
/// `max_particles_out` of them per message) as it goes. Returns the session
/// and the number of scans without a usable range.
pub fn track(
    log: &InputLog,
    loc: Localizer,
    mut writer: Option<&mut BagWriter>,
    max_particles_out: usize,
) -> Result<(Session, usize)> {
    /// Odometry and ground truth are held this long past their ends, nanoseconds.
    const TOL: u64 = 50_000_000;
    let publish = Publish {
        tf_odom_frame: Some(log.odom_frame.clone()),
        converged: false,
        max_particles: max_particles_out,
        particles_period_ns: 0,
    };
    let bar = progress::bar(log.scans.len() as u64, "localize");
    let mut session = Session::new(loc, log.scans[0].stamp_ns);
    let mut unusable = 0;
    for (k, s) in log.scans.iter().enumerate() {
        bar.set_position(k as u64);
        let t = s.stamp_ns;
        let Some(o) = log.odom.at(t, TOL) else {
            continue;
        };
        if !s.has_valid_beam() {
            unusable += 1;
        }
        let sweep = log
            .odom
            .at(s.beam_stamp_ns(s.ranges.len().saturating_sub(1)), TOL)
            .map(|end| o.between(&end));
        let step = session.step(s, t, o, sweep)?;
        if let Some(g) = log.gt.as_ref().and_then(|g| g.at(t, TOL)) {
            session.score(t, &step.estimate, g);
        }
        if let Some(w) = writer.as_deref_mut() {
            let m = session.messages(&publish, t, &step, &o);
            if let Some(tf) = &m.tf {
                w.write("/tf", t, tf)?;
            }
            w.write("/mcl/pose", t, &m.pose)?;
            if let Some(p) = &m.particles {
                w.write("/mcl/particles", t, p)?;
            }
        }
    }
    bar.finish_and_clear();
    Ok((session, unusable))
}

/// Copies every input message to the output, except a `map -> odom_frame`
/// transform on `/tf`: the localizer's own estimate takes its place (two
/// publishers of one edge would make the tree jump between them).
pub fn copy_input(bag: &BagReader, w: &mut BagWriter, odom_frame: &str) -> Result<()> {
    let is_replaced = |t: &TransformStamped| {
        frame_name(&t.header.frame_id) == ros::MAP_FRAME
            && frame_name(&t.child_frame_id) == odom_frame
    };
    for raw in bag.messages()? {
        let raw = raw?;
        if raw.topic() != "/tf" {
            w.write_raw(&raw)?;
            continue;
        }
        // a message that does not decode as a transform is passed on as it is
        let Ok(mut msg) = raw.decode::<TFMessage>() else {
            w.write_raw(&raw)?;
            continue;
        };
        if !msg.transforms.iter().any(is_replaced) {
            w.write_raw(&raw)?;
            continue;
        }
        msg.transforms.retain(|t| !is_replaced(t));
        if !msg.transforms.is_empty() {
            w.write("/tf", raw.log_time_ns, &msg)?;
        }
    }
    Ok(())
}
