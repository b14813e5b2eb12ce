//! `enmbench score`: score any localizer's poses against a recording.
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

use crate::metrics::{self, Frame, RunMetrics};
use crate::outputs::{self, Batch};
use crate::progress;
use crate::scenario::record::{RunRecord, ScenarioSummary, TimelinePoint};
use crate::scenario::runner::evaluate;
use crate::scenario::spec::Expectations;
use crate::scenario::suite;
use crate::{events, logs::PoseTrack};
use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use logio::msg::{BoolMsg, Odometry, PoseStamped, PoseWithCovarianceStamped, same_type_name};
use logio::{BagReader, TumPose};
use mcl::Pose2;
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
const POSE_TYPES: &str = "geometry_msgs/msg/PoseWithCovarianceStamped, nav_msgs/msg/Odometry or \
                          geometry_msgs/msg/PoseStamped";

/// Arguments of `enmbench score`.
#[derive(Debug, Args)]
pub struct ScoreArgs {
    /// Recording (any bag `--input` takes) from `enmbench run --record` or `simulate`: the truth
    /// (/ground_truth) and the scripted events (/enmbench/events).
    #[arg(long)]
    pub recording: PathBuf,
    /// Estimate as a TUM trajectory (`t x y z qx qy qz qw`, t in the recording's seconds).
    #[arg(long, conflicts_with_all = ["estimate_bag", "topic", "converged_topic"])]
    pub estimate: Option<PathBuf>,
    /// Estimate as a pose topic of this ROS 2 bag (an .mcap or .db3 file, or a rosbag2
    /// directory in either storage, split or not). Without --estimate and --estimate-bag the
    /// recording itself is read.
    #[arg(long)]
    pub estimate_bag: Option<PathBuf>,
    /// Pose topic (PoseWithCovarianceStamped, Odometry or PoseStamped). Default: /amcl_pose
    /// in --estimate-bag, /mcl/pose in the recording.
    #[arg(long)]
    pub topic: Option<String>,
    /// std_msgs/msg/Bool topic with the localizer's own convergence flag (default:
    /// /mcl/converged when the topic is /mcl/pose and the bag has it).
    #[arg(long)]
    pub converged_topic: Option<String>,
    /// Name of the localizer in the results (a directory name). Default: from the topic
    /// (`/amcl_pose` -> `amcl_pose`) or the TUM file name.
    #[arg(long)]
    pub label: Option<String>,
    /// Results directory (`<out>/<scenario>/<label>/seed-<n>/metrics.json`, as `enmbench run`).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// One pose of the estimate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatePose {
    /// Stamp of the pose (header stamp or TUM time), nanoseconds.
    pub stamp_ns: u64,
    /// Log time of its message, nanoseconds (0 for TUM).
    pub log_ns: u64,
    /// Pose of base_link in map (metres, radians).
    pub pose: Pose2,
    /// `sqrt(var_x + var_y)` of the message's covariance, metres (`None`:
    /// no covariance, or all zero).
    pub position_std: Option<f64>,
    /// Declared converged (filled in by [`apply_declared`]).
    pub declared: bool,
}

/// Where declared convergence came from.
#[derive(Clone, Debug, PartialEq)]
pub enum DeclaredSource {
    /// The localizer's own flag topic.
    Flag(String),
    /// The pose covariance and [`CONVERGED_STD_M`].
    Covariance,
    /// Nothing carries it.
    Unavailable,
}

impl DeclaredSource {
    /// Human-readable description (printed and written to `score.json`).
    pub fn describe(&self) -> String {
        match self {
            Self::Flag(t) => format!("the localizer's flag on {t}"),
            Self::Covariance => {
                format!("the pose covariance: sqrt(var_x + var_y) < {CONVERGED_STD_M} m")
            }
            Self::Unavailable => "not available (no flag topic, no covariance)".into(),
        }
    }
}

/// Where the estimate comes from, resolved from the arguments.
#[derive(Clone, Debug)]
enum Source {
    Tum(PathBuf),
    Bag {
        path: PathBuf,
        topic: String,
        flag_topic: Option<String>,
    },
}

pub fn run(args: ScoreArgs) -> Result<()> {
    let started = Instant::now();
    let source = resolve_source(&args)?;
    let label = match &args.label {
        Some(l) => l.clone(),
        None => default_label(&source),
    };
    check_label(&label, "--label")?;
    let (Source::Tum(est_path) | Source::Bag { path: est_path, .. }) = &source;
    let inputs: [&Path; 2] = [&args.recording, est_path];
    outputs::prepare_dirs(&inputs, &[&args.out])?;

    let rec = open_recording(&args.recording)?;
    let events = events::read(&rec)?;
    let (scenario, seed) = scenario_and_seed(&args.recording, events.as_ref())?;
    let mut files = ResultFiles::new(&args.out, &scenario, &label, seed);
    let outcome = files
        .check(&inputs)
        .and_then(|()| score_and_write(&args, &source, &rec, &files, events, &label, started));
    if outcome.is_err() {
        files.remove_created();
    }
    let (record, summary) = outcome?;
    if !summary.passed {
        bail!(
            "scenario {} failed its expectations with the estimate of {label}",
            record.scenario
        );
    }
    Ok(())
}

/// Reads the inputs, scores, writes the results and prints them.
fn score_and_write(
    args: &ScoreArgs,
    source: &Source,
    rec: &BagReader,
    files: &ResultFiles,
    events: Option<events::Recorded>,
    label: &str,
    started: Instant,
) -> Result<(RunRecord, ScenarioSummary)> {
    let scenario = files.scenario.clone();
    let (truth, estimate, declared) = read_inputs(args, source, rec)?;
    let ctx = Recording::new(&args.recording, scenario, events, truth);
    let scored = score(&ctx, &estimate, &declared)?;
    let record = run_record(&ctx, label, &scored, &declared, started);
    let mut summary = suite::summarize_as(
        &record.scenario,
        label,
        &ctx.expect,
        record.duration_s,
        std::slice::from_ref(&record),
    );
    summary.wall_s = record.wall_s;
    let details = details_json(args, source, &declared, &scored, &ctx);
    files.write(&record, &summary, &scored, &details)?;
    print_outcome(&ctx, &record, &summary, &declared, &scored, &files.dir);
    Ok((record, summary))
}

/// Opens the recording; it must have the truth topic.
fn open_recording(path: &Path) -> Result<BagReader> {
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
fn scenario_and_seed(recording: &Path, ev: Option<&events::Recorded>) -> Result<(String, u64)> {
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
fn read_inputs(
    args: &ScoreArgs,
    source: &Source,
    rec: &BagReader,
) -> Result<(PoseTrack, Vec<EstimatePose>, DeclaredSource)> {
    let est_bag = match source {
        Source::Bag { path, .. } if path != &args.recording => {
            Some(open_bag(path, "--estimate-bag")?)
        }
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

/// The estimate source from the arguments, with the default topics.
fn resolve_source(args: &ScoreArgs) -> Result<Source> {
    if let Some(p) = &args.estimate {
        return Ok(Source::Tum(p.clone()));
    }
    let (path, default_topic) = match &args.estimate_bag {
        Some(p) => (p.clone(), DEFAULT_BAG_TOPIC),
        None => (args.recording.clone(), DEFAULT_RECORDING_TOPIC),
    };
    let topic = args.topic.clone().unwrap_or_else(|| default_topic.into());
    Ok(Source::Bag {
        path,
        topic,
        flag_topic: args.converged_topic.clone(),
    })
}

fn open_bag(path: &Path, what: &str) -> Result<BagReader> {
    let bag =
        BagReader::open(path).with_context(|| format!("opening {what} {}", path.display()))?;
    for w in bag.warnings() {
        eprintln!("warning: {w}");
    }
    Ok(bag)
}

/// The label from the topic (`/amcl_pose` -> `amcl_pose`) or the TUM file name.
fn default_label(source: &Source) -> String {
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

/// One decoded pose message: stamp (ns), pose, covariance position std.
type Decoded = (u64, Pose2, Option<f64>);

/// Decodes a pose message of any accepted type.
fn decode_pose(raw: &logio::bag::RawMessage, type_name: &str) -> Result<Decoded> {
    let (stamp, (x, y, yaw), cov) = if same_type_name(type_name, "nav_msgs/msg/Odometry") {
        let m: Odometry = raw.decode()?;
        let c = m.pose.covariance;
        (m.header.stamp, m.pose.pose.to_planar(), Some((c[0], c[7])))
    } else if same_type_name(type_name, "geometry_msgs/msg/PoseWithCovarianceStamped") {
        let m: PoseWithCovarianceStamped = raw.decode()?;
        let c = m.pose.covariance;
        (m.header.stamp, m.pose.pose.to_planar(), Some((c[0], c[7])))
    } else {
        let m: PoseStamped = raw.decode()?;
        (m.header.stamp, m.pose.to_planar(), None)
    };
    let std = cov
        .filter(|&(vx, vy)| vx != 0.0 || vy != 0.0)
        .map(|(vx, vy)| position_std(vx, vy));
    Ok((stamp.to_nanos(), Pose2::new(x, y, yaw), std))
}

/// `sqrt(var_x + var_y)`, metres; NaN for a negative or non-finite variance.
pub fn position_std(var_x: f64, var_y: f64) -> f64 {
    if var_x.is_finite() && var_y.is_finite() && var_x >= 0.0 && var_y >= 0.0 {
        (var_x + var_y).sqrt()
    } else {
        f64::NAN
    }
}

/// Every pose on `topic` in log order; the type must be one of [`POSE_TYPES`].
fn read_poses(bag: &BagReader, topic: &str, bar: &ProgressBar) -> Result<Vec<EstimatePose>> {
    let info = bag.require_topic(topic, None)?;
    let type_name = info.type_name.clone();
    let known = [
        "nav_msgs/msg/Odometry",
        "geometry_msgs/msg/PoseWithCovarianceStamped",
    ];
    if !known.iter().any(|k| same_type_name(&type_name, k))
        && !same_type_name(&type_name, "geometry_msgs/msg/PoseStamped")
    {
        bail!(
            "{}: topic {topic} has type {type_name}; a pose topic must be {POSE_TYPES}",
            bag.path().display()
        );
    }
    let mut out = Vec::new();
    for raw in bag.messages_on(&[topic])? {
        let raw = raw?;
        bar.inc(1);
        let (stamp_ns, pose, position_std) = decode_pose(&raw, &type_name)
            .with_context(|| format!("{}: decoding {topic}", bag.path().display()))?;
        if pose.is_finite() {
            out.push(EstimatePose {
                stamp_ns,
                log_ns: raw.log_time_ns,
                pose,
                position_std,
                declared: false,
            });
        }
    }
    Ok(out)
}

/// The truth of a recording as a track.
fn read_truth(rec: &BagReader, bar: &ProgressBar) -> Result<PoseTrack> {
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

/// A TUM estimate (no covariance: declared convergence is not available).
fn read_tum_estimate(path: &Path) -> Result<Vec<EstimatePose>> {
    let poses: Vec<TumPose> = logio::tum::load_tum(path)?;
    let est = poses
        .iter()
        .map(|p| {
            let (x, y, yaw) = p.to_planar();
            EstimatePose {
                stamp_ns: p.stamp_ns,
                log_ns: 0,
                pose: Pose2::new(x, y, yaw),
                position_std: None,
                declared: false,
            }
        })
        .filter(|p| p.pose.is_finite())
        .collect();
    Ok(sorted_unique(est))
}

/// A bag estimate and where its declared convergence comes from.
fn read_bag_estimate(
    bag: &BagReader,
    path: &Path,
    topic: &str,
    flag_topic: Option<&str>,
    bar: &ProgressBar,
) -> Result<(Vec<EstimatePose>, DeclaredSource)> {
    if bag.topic(topic).is_none() {
        bail!(
            "{} has no estimate topic {topic}; choose one with --topic ({POSE_TYPES}). Its \
             topics:\n{}",
            path.display(),
            bag.describe_topics()
        );
    }
    let mut est = read_poses(bag, topic, bar)?;
    let flag_topic = match flag_topic {
        Some(t) => Some(t.to_string()),
        None if topic == DEFAULT_RECORDING_TOPIC && bag.topic(OWN_FLAG_TOPIC).is_some() => {
            Some(OWN_FLAG_TOPIC.to_string())
        }
        None => None,
    };
    let declared = match flag_topic {
        Some(t) => {
            bag.require_topic(&t, Some("std_msgs/msg/Bool"))?;
            let flags: Vec<(u64, bool)> = bag
                .read_topic::<BoolMsg>(&t)?
                .into_iter()
                .map(|(log, m)| (log, m.data))
                .collect();
            apply_flags(&mut est, &flags);
            DeclaredSource::Flag(t)
        }
        None if est.iter().any(|e| e.position_std.is_some()) => {
            for e in &mut est {
                e.declared = declared_by_covariance(e.position_std);
            }
            DeclaredSource::Covariance
        }
        None => DeclaredSource::Unavailable,
    };
    Ok((sorted_unique(est), declared))
}

/// The covariance rule: declared while `sqrt(var_x + var_y)` is below
/// [`CONVERGED_STD_M`] (never for a NaN spread or a pose without covariance).
pub fn declared_by_covariance(position_std: Option<f64>) -> bool {
    position_std.is_some_and(|s| s < CONVERGED_STD_M)
}

/// Sets each pose's flag to the latest flag logged at or before the pose's
/// message (`flags` in log order; no flag yet: not declared).
pub fn apply_flags(est: &mut [EstimatePose], flags: &[(u64, bool)]) {
    for e in est {
        let n = flags.partition_point(|f| f.0 <= e.log_ns);
        e.declared = n > 0 && flags[n - 1].1;
    }
}

/// Sorted by stamp; of several poses with one stamp the last one logged is kept.
pub fn sorted_unique(mut est: Vec<EstimatePose>) -> Vec<EstimatePose> {
    est.sort_by_key(|e| e.stamp_ns);
    est.reverse();
    est.dedup_by_key(|e| e.stamp_ns);
    est.reverse();
    est
}

/// What the recording says about the run.
struct Recording {
    recording: PathBuf,
    scenario: String,
    world: String,
    seed: u64,
    duration_s: f64,
    expect: Expectations,
    /// Kidnap teleport times, seconds and nanoseconds.
    kidnaps_s: Vec<f64>,
    kidnaps_ns: Vec<u64>,
    /// The recording has an events topic.
    has_events: bool,
    truth: PoseTrack,
}

impl Recording {
    fn new(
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
fn score(ctx: &Recording, est: &[EstimatePose], declared: &DeclaredSource) -> Result<Scored> {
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
    let metrics = metrics::compute(&frames, &ctx.kidnaps_s);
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
    let timeline = s
        .frames
        .iter()
        .map(|f| TimelinePoint {
            t: f.t,
            est: [f.est.x, f.est.y, f.est.yaw],
            gt: [f.gt.x, f.gt.y, f.gt.yaw],
            err_m: f.location_error(),
            err_deg: f.yaw_error().to_degrees(),
            declared: f.declared,
            fit: f64::NAN,
            ..Default::default()
        })
        .collect();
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
    args: &ScoreArgs,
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
        "recording": args.recording,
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

/// The outputs of a score: `<dir>/seed-<n>/{metrics.json, est.tum, gt.tum,
/// score.json}` and `<dir>/summary.json`.
struct ResultFiles {
    scenario: String,
    dir: PathBuf,
    run_dir: PathBuf,
    /// Directories [`ResultFiles::check`] created, deepest first.
    created: Vec<PathBuf>,
}

impl ResultFiles {
    fn new(out: &Path, scenario: &str, label: &str, seed: u64) -> Self {
        let dir = out.join(scenario).join(label);
        Self {
            scenario: scenario.to_string(),
            run_dir: dir.join(format!("seed-{seed}")),
            dir,
            created: Vec::new(),
        }
    }

    /// Removes the directories [`ResultFiles::check`] created, if still empty.
    fn remove_created(&self) {
        for d in &self.created {
            let _ = std::fs::remove_dir(d);
        }
    }

    fn paths(&self) -> [PathBuf; 5] {
        let r = |n: &str| self.run_dir.join(n);
        [
            r("metrics.json"),
            r("est.tum"),
            r("gt.tum"),
            r("score.json"),
            self.dir.join("summary.json"),
        ]
    }

    /// Creates the directories and checks the outputs (writable, none of them an input).
    fn check(&mut self, inputs: &[&Path]) -> Result<()> {
        self.created = self
            .run_dir
            .ancestors()
            .take_while(|d| !d.exists())
            .map(Path::to_path_buf)
            .collect();
        std::fs::create_dir_all(&self.run_dir)
            .with_context(|| format!("creating {}", self.run_dir.display()))?;
        let paths = self.paths();
        let outs: Vec<&Path> = paths.iter().map(PathBuf::as_path).collect();
        outputs::check_files(inputs, &outs)
    }

    /// Writes every output; they are put in place together.
    fn write(
        &self,
        record: &RunRecord,
        summary: &ScenarioSummary,
        s: &Scored,
        details: &serde_json::Value,
    ) -> Result<()> {
        let [metrics, est, gt, score, summary_path] = self.paths();
        let mut batch = Batch::default();
        batch.json(&metrics, record)?;
        for (path, poses) in [(est, &s.est), (gt, &s.gt)] {
            batch.write_with(&path, |w| {
                logio::tum::write_tum(w, poses)?;
                Ok(())
            })?;
        }
        batch.json(&score, details)?;
        batch.json(&summary_path, summary)?;
        batch.commit()
    }
}

fn print_outcome(
    ctx: &Recording,
    record: &RunRecord,
    summary: &ScenarioSummary,
    declared: &DeclaredSource,
    s: &Scored,
    dir: &Path,
) {
    println!(
        "{} ({}, world {}, seed {}, from {}): {} frames of {} estimate poses ({} outside the truth)",
        record.scenario,
        record.observation,
        record.world,
        record.seed,
        ctx.recording.display(),
        s.frames.len(),
        s.poses,
        s.outside
    );
    if !ctx.has_events {
        eprintln!(
            "warning: {} has no {} topic: no kidnaps known, no expectations checked",
            ctx.recording.display(),
            events::EVENTS_TOPIC
        );
    }
    suite::print_runs(std::slice::from_ref(record));
    println!("{}", suite::summary_line(summary));
    let m = &record.metrics;
    let o = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2} s"));
    println!(
        "declared convergence ({}): {}; false-convergence frames: {}",
        declared.describe(),
        if *declared == DeclaredSource::Unavailable {
            "n/a".into()
        } else {
            o(m.declared_convergence_s)
        },
        if *declared == DeclaredSource::Unavailable {
            "n/a".into()
        } else {
            m.false_convergence_frames.to_string()
        }
    );
    for (k, r) in m.kidnaps.iter().enumerate() {
        println!(
            "kidnap {k} at {:.2} s: recovered {}",
            r.at_s,
            r.recovery_s
                .map_or("never".into(), |v| format!("after {v:.2} s"))
        );
    }
    println!("results in {}", dir.display());
}

#[cfg(test)]
mod tests {
    use super::*;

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
