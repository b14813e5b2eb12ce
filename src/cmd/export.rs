//! `enmbench export`: TUM trajectories and ENM-MCL JSON from a recorded log.

use crate::cli::{ExportArgs, ExportFormat};
use crate::logs::{PoseTrack, base_frame, laser_mount, read_pose_track, read_scans, topic_frames};
use crate::tf::TfTree;
use anyhow::{Context, Result, bail};
use logio::tum::save_tum;
use logio::{BagReader, EnmDataset, EnmScan, TumPose};

pub fn run(args: ExportArgs) -> Result<()> {
    crate::outputs::check_files(&[&args.input], &[&args.out])?;
    let bag = BagReader::open(&args.input)
        .with_context(|| format!("opening {}", args.input.display()))?;
    for w in bag.warnings() {
        eprintln!("warning: {}: {w}", args.input.display());
    }
    match args.format {
        ExportFormat::Tum => {
            let track = read_pose_track(&bag, &args.topic)?;
            let poses: Vec<TumPose> = track
                .stamps
                .iter()
                .zip(&track.poses)
                .map(|(&t, p)| TumPose::planar(t, p.x, p.y, p.yaw))
                .collect();
            save_tum(&args.out, &poses)?;
            println!(
                "wrote {} poses from {} to {}",
                poses.len(),
                args.topic,
                args.out.display()
            );
        }
        ExportFormat::EnmJson => {
            let scans = read_scans(&bag, &args.scan_topic)?;
            let gt = read_pose_track(&bag, &args.topic)?;
            let odom = read_pose_track(&bag, &args.odom_topic)?;
            let base = base_frame(None, &topic_frames(&bag, &args.odom_topic)?);
            let mount = laser_mount(&TfTree::read(&bag)?, &base, &scans[0].header.frame_id);
            let data = enm_dataset(&scans, &gt, &odom, &mount)?;
            data.save(&args.out)?;
            println!(
                "wrote {} scans ({} beams) to {}",
                data.scans.len(),
                data.num_beams,
                args.out.display()
            );
        }
    }
    Ok(())
}

/// The ENM-MCL JSON layout: `pose_gt` is the LASER pose in the map frame at
/// the scan stamp (the original code casts rays from it), `odom_reading` the
/// base pose in the odom frame.
fn enm_dataset(
    scans: &[logio::LaserScan],
    gt: &PoseTrack,
    odom: &PoseTrack,
    mount: &mcl::Pose2,
) -> Result<EnmDataset> {
    const TOL: u64 = 30_000_000;
    let first = &scans[0];
    let mut out = Vec::new();
    for s in scans {
        if s.ranges.len() != first.ranges.len() {
            bail!("scans with different beam counts cannot share one ENM-JSON file");
        }
        let t = s.header.stamp.to_nanos();
        let (Some(g), Some(o)) = (gt.at(t, TOL), odom.at(t, TOL)) else {
            continue;
        };
        let l = g.compose(mount);
        out.push(EnmScan::new(
            t as f64 * 1e-9,
            [l.x, l.y, l.yaw],
            [o.x, o.y, o.yaw],
            &s.ranges,
        ));
    }
    if out.is_empty() {
        bail!("no scan has both a ground-truth and an odometry pose at its time");
    }
    Ok(EnmDataset {
        num_beams: first.ranges.len(),
        angle_min: first.angle_min as f64,
        angle_max: first.angle_max as f64,
        angle_res: first.angle_increment as f64,
        max_range: first.range_max as f64,
        scans: out,
    })
}
