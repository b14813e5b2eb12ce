//! Scoring any localizer's poses against a recording (`enmbench score`).
//!
//! The recording (`enmbench run --record`, `enmbench simulate`) gives the
//! truth (`/ground_truth`) and its scripted events (`/enmbench/events`: the
//! scenario, seed, expectations and kidnap times). The estimate is a TUM file
//! or a pose topic of a bag (the recording itself, e.g. `/mcl/pose`, or a bag
//! recorded while the recording played into another localizer, e.g. nav2's
//! `/amcl_pose`). The metrics are the bench's own ([`crate::metrics`]), the
//! pass/fail checks those of `enmbench run`, and the results directory has
//! the layout of `enmbench run`, so `enmbench report` renders it.
//!
//! Time alignment: a frame per estimate, at the estimate's own stamp (its
//! header stamp, or the TUM time), against the ground truth linearly
//! interpolated to that stamp (never across a kidnap: between the two truth
//! samples around a teleport the one on the estimate's side is used).
//! Estimates outside the truth's time span are left out and counted.
//!
//! Declared convergence, in order of preference: the localizer's own flag
//! (`--converged-topic`, `std_msgs/msg/Bool`, the latest flag logged at or
//! before the pose; `/mcl/converged` by default next to `/mcl/pose`); else
//! the pose covariance: declared when `sqrt(var_x + var_y)` is below
//! [`CONVERGED_STD_M`], the spread bound of our filter's own flag; else
//! (a TUM file, a `PoseStamped`, an all-zero covariance) not available.

mod estimate;
mod files;
mod recording;

pub use estimate::DeclaredSource;

use crate::events;
use crate::metrics::{self, Frame, RunMetrics};
use crate::outputs;
use crate::scenario::record::{RunRecord, ScenarioSummary, TimelinePoint};
use crate::scenario::runner::evaluate;
use crate::scenario::suite;
use anyhow::{Result, bail};
use estimate::EstimatePose;
use files::ResultFiles;
use logio::{BagReader, TumPose};
use recording::{Recording, open_recording, read_inputs, scenario_and_seed, truth_at};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Truth topic of a recording.
pub const TRUTH_TOPIC: &str = "/ground_truth";

/// Default estimate topic of `--estimate-bag` (nav2 AMCL's).
pub const DEFAULT_BAG_TOPIC: &str = "/amcl_pose";

/// Default estimate topic in the recording itself (the bench's own filter).
pub const DEFAULT_RECORDING_TOPIC: &str = "/mcl/pose";

/// The bench filter's flag topic, used by default next to [`DEFAULT_RECORDING_TOPIC`].
pub const OWN_FLAG_TOPIC: &str = "/mcl/converged";

/// Declared convergence from a covariance: `sqrt(var_x + var_y)` below this,
/// metres. The same bound as our filter's flag (`mcl` `EstimateConfig::converged_std`).
pub const CONVERGED_STD_M: f64 = 0.3;

/// Accepted estimate message types.
pub(crate) const POSE_TYPES: &str = "geometry_msgs/msg/PoseWithCovarianceStamped, nav_msgs/msg/Odometry or \
                          geometry_msgs/msg/PoseStamped";

/// Where the estimate comes from.
#[derive(Clone, Debug)]
pub enum Source {
    /// A TUM file.
    Tum(PathBuf),
    /// A pose topic of a bag (the recording itself or another).
    Bag {
        /// The bag.
        path: PathBuf,
        /// The pose topic.
        topic: String,
        /// The localizer's convergence flag topic, if given.
        flag_topic: Option<String>,
    },
}

/// A score to make: the recording, the estimate, the label of its results
/// and the results directory.
#[derive(Clone, Debug)]
pub struct ScoreRequest {
    /// The recording with the truth (`enmbench run --record`, `enmbench simulate`).
    pub recording: PathBuf,
    /// The estimate.
    pub source: Source,
    /// The label (checked by [`check_label`]): the results go to
    /// `<out>/<scenario>/<label>/`.
    pub label: String,
    /// The results directory.
    pub out: PathBuf,
}

/// A finished score: what was written, and what the printout says.
pub struct Outcome {
    /// The run record (`metrics.json`).
    pub record: RunRecord,
    /// The one-run summary (`summary.json`).
    pub summary: ScenarioSummary,
    /// Where declared convergence came from.
    pub declared: DeclaredSource,
    /// Frames scored.
    pub frames: usize,
    /// Estimate poses read.
    pub poses: usize,
    /// Estimate poses outside the truth's time span.
    pub outside: usize,
    /// The recording has an events topic.
    pub has_events: bool,
    /// The results directory of this label.
    pub dir: PathBuf,
}

/// Scores the estimate against the recording and writes the results. On an
/// error, nothing is left behind: the results are written together, and
/// the directories made for them are removed.
pub fn score(req: &ScoreRequest) -> Result<Outcome> {
    let started = Instant::now();
    check_label(&req.label, "--label")?;
    let (Source::Tum(est_path) | Source::Bag { path: est_path, .. }) = &req.source;
    let inputs: [&Path; 2] = [&req.recording, est_path];
    outputs::prepare_dirs(&inputs, &[&req.out])?;

    let rec = open_recording(&req.recording)?;
    let events = events::read(&rec)?;
    let (scenario, seed) = scenario_and_seed(&req.recording, events.as_ref())?;
    let mut files = ResultFiles::new(&req.out, &scenario, &req.label, seed);
    let outcome = files
        .check(&inputs)
        .and_then(|()| score_and_write(req, &rec, &files, events, started));
    if outcome.is_err() {
        files.remove_created();
    }
    outcome
}

/// Reads the inputs, scores and writes the results.
fn score_and_write(
    req: &ScoreRequest,
    rec: &BagReader,
    files: &ResultFiles,
    events: Option<events::Recorded>,
    started: Instant,
) -> Result<Outcome> {
    let scenario = files.scenario.clone();
    let (truth, estimate, declared) = read_inputs(&req.recording, &req.source, rec)?;
    let ctx = Recording::new(&req.recording, scenario, events, truth);
    let scored = score_frames(&ctx, &estimate, &declared)?;
    let record = run_record(&ctx, &req.label, &scored, &declared, started);
    let mut summary = suite::summarize_as(
        &record.scenario,
        &req.label,
        &ctx.expect,
        record.duration_s,
        std::slice::from_ref(&record),
    );
    summary.wall_s = record.wall_s;
    let details = details_json(&req.recording, &req.source, &declared, &scored, &ctx);
    files.write(&record, &summary, &scored, &details)?;
    Ok(Outcome {
        record,
        summary,
        declared,
        frames: scored.frames.len(),
        poses: scored.poses,
        outside: scored.outside,
        has_events: ctx.has_events,
        dir: files.dir.clone(),
    })
}

/// The label from the topic (`/amcl_pose` -> `amcl_pose`) or the TUM file name.
pub fn default_label(source: &Source) -> String {
    let raw = match source {
        Source::Tum(p) => p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        Source::Bag { topic, .. } => topic.trim_matches('/').replace('/', "_"),
    };
    let clean: String = raw
        .chars()
        .map(|c| if label_char(c) { c } else { '_' })
        .collect();
    if clean.is_empty() || clean.starts_with('.') {
        format!("estimate{clean}")
    } else {
        clean
    }
}

fn label_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.')
}

/// A label (or scenario name) is one directory name: 1 to 64 letters,
/// digits, `_`, `-`, `.`, not starting with `.`. `what` names it in the error.
pub fn check_label(label: &str, what: &str) -> Result<()> {
    if label.is_empty()
        || label.len() > 64
        || label.starts_with('.')
        || !label.chars().all(label_char)
    {
        bail!(
            "{what} `{label}` must be 1 to 64 letters, digits, `_`, `-` or `.` (not starting \
             with `.`): it names a results directory"
        );
    }
    Ok(())
}

/// The scored frames and what went into them.
struct Scored {
    frames: Vec<Frame>,
    metrics: RunMetrics,
    /// Estimates outside the truth's time span.
    outside: usize,
    /// Estimate poses read.
    poses: usize,
    est: Vec<TumPose>,
    gt: Vec<TumPose>,
}

/// Frames at the estimate stamps and the metrics over them.
fn score_frames(
    ctx: &Recording,
    est: &[EstimatePose],
    declared: &DeclaredSource,
) -> Result<Scored> {
    if est.is_empty() {
        bail!("the estimate holds no usable (finite) poses");
    }
    let mut frames = Vec::with_capacity(est.len());
    let (mut est_tum, mut gt_tum) = (Vec::new(), Vec::new());
    for e in est {
        let Some(gt) = truth_at(&ctx.truth, e.stamp_ns, &ctx.kidnaps_ns) else {
            continue;
        };
        frames.push(Frame {
            t: e.stamp_ns as f64 * 1e-9,
            est: e.pose,
            gt,
            declared: e.declared && *declared != DeclaredSource::Unavailable,
        });
        est_tum.push(TumPose::planar(e.stamp_ns, e.pose.x, e.pose.y, e.pose.yaw));
        gt_tum.push(TumPose::planar(e.stamp_ns, gt.x, gt.y, gt.yaw));
    }
    if frames.is_empty() {
        let span = |a: u64, b: u64| format!("{:.3} .. {:.3} s", a as f64 * 1e-9, b as f64 * 1e-9);
        let (t0, t1) = (ctx.truth.stamps[0], ctx.truth.stamps[ctx.truth.len() - 1]);
        bail!(
            "no overlap in time: the estimate's stamps span {} but the truth of {} spans {}; \
             the estimate must be stamped in the recording's time (play it with `ros2 bag play \
             --clock` and run the localizer with use_sim_time:=true)",
            span(est[0].stamp_ns, est[est.len() - 1].stamp_ns),
            ctx.recording.display(),
            span(t0, t1)
        );
    }
    let after = metrics::success_after_s(ctx.expect.converge_within_s);
    let metrics = metrics::compute(&frames, &ctx.kidnaps_s, after);
    Ok(Scored {
        outside: est.len() - frames.len(),
        poses: est.len(),
        frames,
        metrics,
        est: est_tum,
        gt: gt_tum,
    })
}

/// The run record of a score, in the layout `enmbench run` writes.
fn run_record(
    ctx: &Recording,
    label: &str,
    s: &Scored,
    declared: &DeclaredSource,
    started: Instant,
) -> RunRecord {
    let mut checks = evaluate(&ctx.expect, &s.metrics, &s.frames);
    if *declared == DeclaredSource::Unavailable {
        checks.retain(|c| c.name != "no_false_convergence");
    }
    let passed = checks.iter().all(|c| c.passed);
    let timeline = s.frames.iter().map(TimelinePoint::of_frame).collect();
    RunRecord {
        scenario: ctx.scenario.clone(),
        world: ctx.world.clone(),
        observation: label.to_string(),
        seed: ctx.seed,
        duration_s: ctx.duration_s,
        metrics: s.metrics.clone(),
        global_hz: None,
        tracking_hz: None,
        average_hz: None,
        kidnap_times: ctx.kidnaps_s.clone(),
        checks,
        passed,
        wall_s: started.elapsed().as_secs_f64(),
        reexpansions: 0,
        injected_particles: 0,
        timeline,
    }
}

/// `score.json`: what was scored and how.
fn details_json(
    recording: &Path,
    source: &Source,
    declared: &DeclaredSource,
    s: &Scored,
    ctx: &Recording,
) -> serde_json::Value {
    let (estimate, topic) = match source {
        Source::Tum(p) => (p.clone(), None),
        Source::Bag { path, topic, .. } => (path.clone(), Some(topic.clone())),
    };
    let unchecked: Vec<&str> = match declared {
        DeclaredSource::Unavailable if ctx.expect.no_false_convergence => {
            vec!["no_false_convergence"]
        }
        _ => vec![],
    };
    json!({
        "command": "score",
        "recording": recording,
        "estimate": estimate,
        "topic": topic,
        "events_topic": ctx.has_events,
        "declared_convergence": declared.describe(),
        "declared_available": *declared != DeclaredSource::Unavailable,
        "time_alignment": "frames at the estimate's stamps; truth interpolated to them (not across a kidnap)",
        "estimate_poses": s.poses,
        "frames": s.frames.len(),
        "outside_truth_span": s.outside,
        "kidnap_times_s": ctx.kidnaps_s,
        "unchecked": unchecked,
    })
}

#[cfg(test)]
mod tests {
    use super::estimate::{apply_flags, declared_by_covariance, position_std, sorted_unique};
    use super::*;
    use crate::logs::PoseTrack;
    use mcl::Pose2;

    fn est(stamp_ns: u64, log_ns: u64) -> EstimatePose {
        EstimatePose {
            stamp_ns,
            log_ns,
            pose: Pose2::new(stamp_ns as f64, 0.0, 0.0),
            position_std: None,
            declared: false,
        }
    }

    #[test]
    fn truth_is_interpolated_but_not_across_a_kidnap() {
        let truth = PoseTrack::from_samples(vec![
            (0, Pose2::new(0.0, 0.0, 0.0)),
            (100, Pose2::new(1.0, 0.0, 0.0)),
            (200, Pose2::new(9.0, 5.0, 0.0)),
        ]);
        // No kidnap: linear.
        let p = truth_at(&truth, 150, &[]).unwrap();
        assert!((p.x - 5.0).abs() < 1e-12 && (p.y - 2.5).abs() < 1e-12);
        // Teleport at 160: before it the old side, from it on the new one.
        assert_eq!(truth_at(&truth, 150, &[160]).unwrap().x, 1.0);
        assert_eq!(truth_at(&truth, 170, &[160]).unwrap().x, 9.0);
        // Exactly on a sample: the sample.
        assert_eq!(truth_at(&truth, 100, &[160]).unwrap().x, 1.0);
        assert!(truth_at(&truth, 201, &[]).is_none());
    }

    #[test]
    fn flags_are_the_latest_logged_at_or_before_the_pose() {
        let mut e = vec![est(10, 5), est(20, 15), est(30, 30), est(40, 35)];
        apply_flags(&mut e, &[(15, true), (30, false), (35, true)]);
        let got: Vec<bool> = e.iter().map(|e| e.declared).collect();
        assert_eq!(got, [false, true, false, true]);
    }

    #[test]
    fn duplicate_stamps_keep_the_last_logged_pose() {
        let mut a = est(10, 1);
        a.pose.y = 1.0;
        let mut b = est(10, 2);
        b.pose.y = 2.0;
        let out = sorted_unique(vec![est(20, 0), a, b, est(5, 3)]);
        let stamps: Vec<u64> = out.iter().map(|e| e.stamp_ns).collect();
        assert_eq!(stamps, [5, 10, 20]);
        assert_eq!(out[1].pose.y, 2.0);
    }

    #[test]
    fn position_std_and_labels() {
        assert_eq!(position_std(0.03, 0.06), 0.09f64.sqrt());
        assert!(position_std(-0.1, 0.0).is_nan() && position_std(f64::NAN, 0.0).is_nan());
        // NaN never counts as declared.
        assert!(!declared_by_covariance(Some(position_std(-1.0, 0.0))));
        assert!(declared_by_covariance(Some(0.29)) && !declared_by_covariance(Some(0.3)));
        assert!(!declared_by_covariance(None));
        assert!(check_label("amcl_pose", "l").is_ok() && check_label("beluga-1.2", "l").is_ok());
        for bad in ["", "..", ".x", "a/b", "a b"] {
            assert!(check_label(bad, "--label").is_err(), "{bad}");
        }
        let bag = |t: &str| Source::Bag {
            path: "x.mcap".into(),
            topic: t.into(),
            flag_topic: None,
        };
        assert_eq!(default_label(&bag("/amcl_pose")), "amcl_pose");
        assert_eq!(default_label(&bag("/mcl/pose")), "mcl_pose");
        assert_eq!(default_label(&Source::Tum("runs/est.tum".into())), "est");
    }

    #[test]
    fn covariance_is_the_bound_of_our_filters_flag() {
        assert_eq!(
            CONVERGED_STD_M,
            mcl::EstimateConfig::default().converged_std
        );
    }
}
