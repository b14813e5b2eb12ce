//! The recording scored against: its truth and its scripted events.

use super::estimate::{
    DeclaredSource, EstimatePose, open_bag, read_bag_estimate, read_poses, read_tum_estimate,
};
use super::{Source, TRUTH_TOPIC, check_label, default_label};
use crate::events;
use crate::logs::PoseTrack;
use crate::progress;
use crate::scenario::spec::Expectations;
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use logio::BagReader;
use mcl::Pose2;
use std::path::{Path, PathBuf};

/// What the recording says about the run.
pub(super) struct Recording {
    pub(super) recording: PathBuf,
    pub(super) scenario: String,
    pub(super) world: String,
    pub(super) seed: u64,
    pub(super) duration_s: f64,
    pub(super) expect: Expectations,
    /// Kidnap teleport times, seconds and nanoseconds.
    pub(super) kidnaps_s: Vec<f64>,
    pub(super) kidnaps_ns: Vec<u64>,
    /// The recording has an events topic.
    pub(super) has_events: bool,
    pub(super) truth: PoseTrack,
}

impl Recording {
    pub(super) fn new(
        recording: &Path,
        scenario: String,
        ev: Option<events::Recorded>,
        truth: PoseTrack,
    ) -> Self {
        let span_s = truth.stamps.last().copied().unwrap_or(0) as f64 * 1e-9;
        let h = ev
            .as_ref()
            .and_then(|e| e.header.clone())
            .unwrap_or_default();
        let kidnaps_ns: Vec<u64> = ev.as_ref().map_or_else(Vec::new, |e| {
            e.events
                .iter()
                .filter_map(|x| match x {
                    events::Event::Kidnap { t_ns, .. } => Some(*t_ns),
                    _ => None,
                })
                .collect()
        });
        Self {
            recording: recording.to_path_buf(),
            scenario,
            world: if h.world.is_empty() {
                "unknown".into()
            } else {
                h.world.clone()
            },
            seed: h.seed,
            duration_s: if h.duration_s > 0.0 {
                h.duration_s
            } else {
                span_s
            },
            expect: h.expect.clone(),
            kidnaps_s: ev.as_ref().map(|e| e.kidnap_times()).unwrap_or_default(),
            kidnaps_ns,
            has_events: ev.is_some(),
            truth,
        }
    }
}

/// The truth at `t_ns`: interpolated, but never across a kidnap (between the
/// two samples around a teleport, the one on `t_ns`'s side). `None` outside
/// the truth's time span.
pub fn truth_at(truth: &PoseTrack, t_ns: u64, kidnaps_ns: &[u64]) -> Option<Pose2> {
    let p = truth.at(t_ns, 0)?;
    let j = truth.stamps.partition_point(|&s| s <= t_ns);
    if j == 0 || j >= truth.len() || truth.stamps[j - 1] == t_ns {
        return Some(p);
    }
    let (t0, t1) = (truth.stamps[j - 1], truth.stamps[j]);
    match kidnaps_ns.iter().find(|&&k| k > t0 && k <= t1) {
        Some(&k) if t_ns < k => Some(truth.poses[j - 1]),
        Some(_) => Some(truth.poses[j]),
        None => Some(p),
    }
}

/// The truth of a recording as a track.
pub(super) fn read_truth(rec: &BagReader, bar: &ProgressBar) -> Result<PoseTrack> {
    let poses = read_poses(rec, TRUTH_TOPIC, bar)?;
    let track = PoseTrack::from_samples(poses.iter().map(|p| (p.stamp_ns, p.pose)).collect());
    if track.len() < 2 {
        bail!(
            "{}: {TRUTH_TOPIC} holds {} usable pose(s); at least 2 are needed",
            rec.path().display(),
            track.len()
        );
    }
    Ok(track)
}

/// Opens the recording; it must have the truth topic.
pub(super) fn open_recording(path: &Path) -> Result<BagReader> {
    let rec = open_bag(path, "--recording")?;
    if rec.topic(TRUTH_TOPIC).is_none() {
        bail!(
            "{} has no {TRUTH_TOPIC} topic, so there is no truth to score against; give a \
             recording written by `enmbench run --record` or `enmbench simulate`. Its topics:\n{}",
            path.display(),
            rec.describe_topics()
        );
    }
    Ok(rec)
}

/// The scenario name (the header's, else the recording's file name) and the seed.
pub(super) fn scenario_and_seed(
    recording: &Path,
    ev: Option<&events::Recorded>,
) -> Result<(String, u64)> {
    let header = ev.and_then(|e| e.header.as_ref());
    let name = match header.and_then(|h| h.scenario.clone()) {
        Some(n) => n,
        None => default_label(&Source::Tum(recording.to_path_buf())),
    };
    check_label(&name, "the recording's scenario name")?;
    Ok((name, header.map_or(0, |h| h.seed)))
}

/// The truth, the estimate and where its declared convergence comes from,
/// with a progress bar over the messages.
pub(super) fn read_inputs(
    recording: &Path,
    source: &Source,
    rec: &BagReader,
) -> Result<(PoseTrack, Vec<EstimatePose>, DeclaredSource)> {
    let est_bag = match source {
        Source::Bag { path, .. } if path != recording => Some(open_bag(path, "--estimate-bag")?),
        _ => None,
    };
    let count = |bag: &BagReader, topic: &str| bag.topic(topic).map_or(0, |t| t.message_count);
    let mut total = count(rec, TRUTH_TOPIC);
    if let Source::Bag { topic, .. } = source {
        total += count(est_bag.as_ref().unwrap_or(rec), topic);
    }
    let bar = progress::bar(total, "score");
    let truth = read_truth(rec, &bar)?;
    let (estimate, declared) = match source {
        Source::Tum(p) => (read_tum_estimate(p)?, DeclaredSource::Unavailable),
        Source::Bag {
            path,
            topic,
            flag_topic,
        } => {
            let bag = est_bag.as_ref().unwrap_or(rec);
            read_bag_estimate(bag, path, topic, flag_topic.as_deref(), &bar)?
        }
    };
    bar.finish_and_clear();
    Ok((truth, estimate, declared))
}
