//! Posed scans for ENM training, from ROS 2 MCAP logs or ENM-MCL JSON.

use crate::logs::{
    PoseTrack, TopicFrames, base_frame, beam_stamp, laser_mount, read_pose_track, read_scans,
    topic_frames,
};
use crate::ros::MAP_FRAME;
use crate::tf::{TfTree, frame_name};
use anyhow::{Context, Result, anyhow, bail};
use enm::PosedScan;
use logio::{BagReader, EnmDataset};
use std::path::Path;

/// How to read training scans out of a log.
#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// LaserScan topic.
    pub scan_topic: String,
    /// Pose source topic (map -> base frame), e.g. `/ground_truth`, or [`TF_POSES`].
    pub pose_topic: String,
    /// Robot base frame that the pose topic gives; `None`: the topic's
    /// `child_frame_id` (Odometry), else `base_link`.
    pub base_frame: Option<String>,
}

/// The pose source that takes the laser pose from the transform tree,
/// `map -> ... -> laser` (e.g. `map -> odom -> base_link -> laser` as a SLAM
/// node publishes it), interpolated at each beam time.
pub const TF_POSES: &str = "/tf";

/// How long a `/tf` edge is held past its first or last sample, nanoseconds
/// (a map -> odom edge often starts a little after the first scan).
const TF_HOLD_NS: u64 = 100_000_000;

impl Default for DatasetOptions {
    fn default() -> Self {
        Self {
            scan_topic: "/scan".into(),
            pose_topic: "/ground_truth".into(),
            base_frame: None,
        }
    }
}

/// Scans read from one input, with counts of what had to be left out.
pub struct LoadedScans {
    pub scans: Vec<PosedScan>,
    /// Scans without a pose at their time (outside the pose track).
    pub without_pose: usize,
}

/// Reads posed scans from an MCAP log or an ENM-MCL JSON file (by extension).
pub fn load(path: &Path, opts: &DatasetOptions) -> Result<LoadedScans> {
    let is_json = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if is_json {
        load_enm_json(path)
    } else {
        load_mcap(path, opts)
    }
}

/// A library error as one message. `logio` errors show their cause in
/// their own text and also keep it as their source, so the chain that
/// `main` prints would repeat it ("X: reason: reason").
fn whole(e: logio::LogError) -> anyhow::Error {
    anyhow!("{e}")
}

fn load_enm_json(path: &Path) -> Result<LoadedScans> {
    let data = EnmDataset::load(path)
        .map_err(whole)
        .with_context(|| format!("reading the ENM-MCL JSON dataset {}", path.display()))?;
    let scans = data
        .scans
        .iter()
        .map(|s| PosedScan {
            laser_pose: s.pose_gt,
            sweep_end_pose: None,
            angle_min: data.angle_min as f32,
            angle_increment: data.angle_res as f32,
            range_min: 0.0,
            range_max: data.max_range as f32,
            ranges: s.range_reading.clone(),
        })
        .collect::<Vec<_>>();
    if scans.is_empty() {
        bail!("{} holds no scans", path.display());
    }
    Ok(LoadedScans {
        scans,
        without_pose: 0,
    })
}

fn load_mcap(path: &Path, opts: &DatasetOptions) -> Result<LoadedScans> {
    let bag = BagReader::open(path).map_err(whole)?;
    for w in bag.warnings() {
        eprintln!("warning: {}: {w}", path.display());
    }
    let scans = read_scans(&bag, &opts.scan_topic)?;
    let tree = TfTree::read(&bag)?;
    let laser = frame_name(&scans[0].header.frame_id).to_string();
    if opts.pose_topic == TF_POSES {
        let track = tf_laser_track(&tree, &scans, &laser)
            .with_context(|| format!("taking the training poses from /tf in {}", path.display()))?;
        return Ok(posed_scans(&scans, &track, &mcl::Pose2::identity()));
    }
    let frames = topic_frames(&bag, &opts.pose_topic)?;
    warn_unless_map_frame(path, &opts.pose_topic, &frames);
    let track = read_pose_track(&bag, &opts.pose_topic)?;
    let base = base_frame(opts.base_frame.as_deref(), &frames);
    let mount = laser_mount(&tree, &base, &laser);
    Ok(posed_scans(&scans, &track, &mount))
}

/// Training poses must be map poses: odometry drifts, and a map trained on it
/// is blurred where the robot came back.
fn warn_unless_map_frame(path: &Path, topic: &str, frames: &TopicFrames) {
    if !frames.frame_id.is_empty() && frames.frame_id != MAP_FRAME {
        eprintln!(
            "warning: {}: the poses on {topic} are in frame '{}', not '{MAP_FRAME}'; odometry \
             drifts, so the map will be blurred. Give a map-frame pose source: ground truth, a \
             SLAM pose topic, or --pose-topic /tf for the {MAP_FRAME} -> odom -> base chain",
            path.display(),
            frames.frame_id
        );
    }
}

/// The laser's pose in the map frame from the transform tree, sampled at the
/// first and last beam time of every scan (exact at those stamps).
fn tf_laser_track(tree: &TfTree, scans: &[logio::LaserScan], laser: &str) -> Result<PoseTrack> {
    if !tree.has_frame(MAP_FRAME) {
        bail!(
            "the log's transform tree has no '{MAP_FRAME}' frame; transforms:\n{}",
            tree.describe()
        );
    }
    let mut samples = Vec::with_capacity(2 * scans.len());
    for s in scans {
        let n = s.ranges.len().max(1);
        for t in [beam_stamp(s, 0), beam_stamp(s, n - 1)] {
            if let Some(p) = tree.lookup(MAP_FRAME, laser, t, TF_HOLD_NS) {
                samples.push((t, p));
            }
        }
    }
    if samples.is_empty() {
        bail!(
            "no scan time has a transform chain {MAP_FRAME} -> {laser}; transforms:\n{}",
            tree.describe()
        );
    }
    Ok(PoseTrack::from_samples(samples))
}

/// Attaches laser poses (pose track ∘ mount) at the first and last beam time
/// of every scan, so the trainer can undo the motion during the sweep.
pub fn posed_scans(
    scans: &[logio::LaserScan],
    track: &PoseTrack,
    mount: &mcl::Pose2,
) -> LoadedScans {
    // Hold the end pose for up to one odometry period past the track's ends.
    const TOLERANCE_NS: u64 = 30_000_000;
    let mut out = Vec::with_capacity(scans.len());
    let mut without_pose = 0;
    for s in scans {
        let n = s.ranges.len();
        if n == 0 {
            continue;
        }
        let first = track.at(beam_stamp(s, 0), TOLERANCE_NS);
        let last = track.at(beam_stamp(s, n - 1), TOLERANCE_NS);
        let (Some(first), Some(last)) = (first, last) else {
            without_pose += 1;
            continue;
        };
        let a = first.compose(mount);
        let b = last.compose(mount);
        out.push(PosedScan {
            laser_pose: [a.x, a.y, a.yaw],
            sweep_end_pose: (n > 1 && s.time_increment > 0.0).then_some([b.x, b.y, b.yaw]),
            angle_min: s.angle_min,
            angle_increment: s.angle_increment,
            range_min: s.range_min,
            range_max: s.range_max,
            ranges: s.ranges.clone(),
        });
    }
    LoadedScans {
        scans: out,
        without_pose,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use logio::BagWriter;
    use logio::msg::{Header, LaserScan, Odometry, Pose, TFMessage, Transform, TransformStamped};
    use mcl::Pose2;

    fn tf(parent: &str, child: &str, t: u64, p: Pose2) -> TransformStamped {
        TransformStamped {
            header: Header::new(t, parent),
            child_frame_id: child.into(),
            transform: Transform::planar(p.x, p.y, p.yaw),
        }
    }

    fn odometry(frame: &str, child: &str, t: u64, p: Pose2) -> Odometry {
        let mut m = Odometry {
            header: Header::new(t, frame),
            child_frame_id: child.into(),
            ..Default::default()
        };
        m.pose.pose = Pose::planar(p.x, p.y, p.yaw);
        m
    }

    /// A SLAM-style log of a robot on an arc: scans on `laser`, exact map poses
    /// of `base_footprint` on /ground_truth, and the same poses in the tree as
    /// a drifting `odom -> base_footprint` plus the correcting `map -> odom`
    /// (at a lower rate), with the mount `base_footprint -> base_link -> laser`.
    fn slam_log(path: &Path) {
        let truth = |t: f64| Pose2::new(1.0 + t, 0.5 * t * t, 0.4 * t);
        let drift = |t: f64| Pose2::new(0.1 * t, -0.05 * t, 0.02 * t);
        let mut w = BagWriter::create(path).unwrap();
        let statics = TFMessage {
            transforms: vec![
                tf("base_footprint", "base_link", 0, Pose2::new(-0.1, 0.0, 0.0)),
                tf("base_link", "laser", 0, Pose2::new(0.2, 0.1, 0.3)),
            ],
        };
        w.write("/tf_static", 0, &statics).unwrap();
        for k in 0..=100u64 {
            let t_ns = k * 10_000_000;
            let t = t_ns as f64 * 1e-9;
            let odom = drift(t).inverse().compose(&truth(t));
            let mut transforms = vec![tf("odom", "base_footprint", t_ns, odom)];
            if k % 4 == 0 {
                transforms.push(tf("map", "odom", t_ns, drift(t)));
            }
            w.write("/tf", t_ns, &TFMessage { transforms }).unwrap();
            let gt = odometry("map", "base_footprint", t_ns, truth(t));
            w.write("/ground_truth", t_ns, &gt).unwrap();
            w.write(
                "/odom",
                t_ns,
                &odometry("odom", "base_footprint", t_ns, odom),
            )
            .unwrap();
            if k % 8 == 0 && k < 100 {
                let scan = LaserScan {
                    header: Header::new(t_ns, "laser"),
                    angle_min: -1.0,
                    angle_max: 1.0,
                    angle_increment: 0.5,
                    time_increment: 0.004,
                    range_min: 0.1,
                    range_max: 30.0,
                    ranges: vec![2.0; 5],
                    ..Default::default()
                };
                w.write("/scan", t_ns, &scan).unwrap();
            }
        }
        w.finish().unwrap();
    }

    #[test]
    fn poses_from_the_tf_chain_match_the_ground_truth_and_its_mount() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("slam.mcap");
        slam_log(&path);
        let from_gt = load(&path, &DatasetOptions::default()).unwrap();
        let opts = DatasetOptions {
            pose_topic: TF_POSES.into(),
            ..DatasetOptions::default()
        };
        let from_tf = load(&path, &opts).unwrap();
        assert_eq!(from_gt.scans.len(), 13);
        assert_eq!(from_tf.scans.len(), from_gt.scans.len());
        for (a, b) in from_gt.scans.iter().zip(&from_tf.scans) {
            // Both sources are interpolated linearly between samples (the curved truth
            // on /ground_truth, the chain of a linear drift and a curved odometry on
            // /tf), so they differ by micrometres between samples.
            for k in 0..3 {
                assert!(
                    (a.laser_pose[k] - b.laser_pose[k]).abs() < 1e-5,
                    "{a:?} {b:?}"
                );
                let (ea, eb) = (a.sweep_end_pose.unwrap(), b.sweep_end_pose.unwrap());
                assert!((ea[k] - eb[k]).abs() < 1e-5, "{ea:?} {eb:?}");
            }
        }
        // The base frame came from the ground truth's child_frame_id: with base_link
        // assumed, the mount would miss the base_footprint -> base_link offset.
        let first = from_gt.scans[0].laser_pose;
        let want = Pose2::new(1.0, 0.0, 0.0)
            .compose(&Pose2::new(-0.1, 0.0, 0.0))
            .compose(&Pose2::new(0.2, 0.1, 0.3));
        assert!((first[0] - want.x).abs() < 1e-9 && (first[1] - want.y).abs() < 1e-9);
    }

    #[test]
    fn tf_poses_without_a_map_frame_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("odom_only.mcap");
        let mut w = BagWriter::create(&path).unwrap();
        let scan = LaserScan {
            header: Header::new(0, "laser"),
            angle_min: 0.0,
            angle_max: 0.0,
            angle_increment: 0.1,
            range_min: 0.1,
            range_max: 30.0,
            ranges: vec![1.0],
            ..Default::default()
        };
        w.write("/scan", 0, &scan).unwrap();
        let t = TFMessage {
            transforms: vec![tf("odom", "base_link", 0, Pose2::identity())],
        };
        w.write("/tf", 0, &t).unwrap();
        w.finish().unwrap();
        let opts = DatasetOptions {
            pose_topic: TF_POSES.into(),
            ..DatasetOptions::default()
        };
        let e = format!("{:#}", load(&path, &opts).err().unwrap());
        assert!(
            e.contains("no 'map' frame") && e.contains("odom -> base_link"),
            "{e}"
        );
    }
}
