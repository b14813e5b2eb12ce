//! Posed scans for ENM training, from ROS 2 MCAP logs or ENM-MCL JSON.

use crate::logs::{PoseTrack, beam_stamp, laser_mount, read_pose_track, read_scans};
use anyhow::{Context, Result, anyhow, bail};
use enm::PosedScan;
use logio::{BagReader, EnmDataset};
use std::path::Path;

/// How to read training scans out of a log.
#[derive(Clone, Debug)]
pub struct DatasetOptions {
    /// LaserScan topic.
    pub scan_topic: String,
    /// Pose source topic (map -> base_link), e.g. `/ground_truth`.
    pub pose_topic: String,
    /// Robot base frame that the pose topic gives, e.g. `base_link`.
    pub base_frame: String,
}

impl Default for DatasetOptions {
    fn default() -> Self {
        Self {
            scan_topic: "/scan".into(),
            pose_topic: "/ground_truth".into(),
            base_frame: "base_link".into(),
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
    let track = read_pose_track(&bag, &opts.pose_topic)?;
    let frame = scans[0].header.frame_id.clone();
    let mount = laser_mount(&bag, &opts.base_frame, &frame)?;
    Ok(posed_scans(&scans, &track, &mount))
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
