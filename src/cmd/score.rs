//! `enmbench score`: the arguments and the printout of a score
//! ([`crate::scoring`]).

use crate::events;
use crate::scenario::suite;
use crate::scoring::{
    self, DEFAULT_BAG_TOPIC, DEFAULT_RECORDING_TOPIC, DeclaredSource, Outcome, ScoreRequest,
    Source, default_label,
};
use anyhow::{Result, bail};
use clap::Args;
use std::path::PathBuf;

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

pub fn run(args: ScoreArgs) -> Result<()> {
    let source = resolve_source(&args)?;
    let label = match &args.label {
        Some(l) => l.clone(),
        None => default_label(&source),
    };
    let req = ScoreRequest {
        recording: args.recording.clone(),
        source,
        label,
        out: args.out.clone(),
    };
    let outcome = scoring::score(&req)?;
    print_outcome(&req, &outcome);
    if !outcome.summary.passed {
        bail!(
            "scenario {} failed its expectations with the estimate of {}",
            outcome.record.scenario,
            req.label
        );
    }
    Ok(())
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

/// Prints what was scored, the run and its summary, declared convergence and the kidnaps.
fn print_outcome(req: &ScoreRequest, o: &Outcome) {
    println!(
        "{} ({}, world {}, seed {}, from {}): {} frames of {} estimate poses ({} outside the truth)",
        o.record.scenario,
        o.record.observation,
        o.record.world,
        o.record.seed,
        req.recording.display(),
        o.frames,
        o.poses,
        o.outside
    );
    if !o.has_events {
        eprintln!(
            "warning: {} has no {} topic: no kidnaps known, no expectations checked",
            req.recording.display(),
            events::EVENTS_TOPIC
        );
    }
    suite::print_runs(std::slice::from_ref(&o.record));
    println!("{}", suite::summary_line(&o.summary));
    let m = &o.record.metrics;
    let secs = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2} s"));
    println!(
        "declared convergence ({}): {}; false-convergence frames: {}",
        o.declared.describe(),
        if o.declared == DeclaredSource::Unavailable {
            "n/a".into()
        } else {
            secs(m.declared_convergence_s)
        },
        if o.declared == DeclaredSource::Unavailable {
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
    println!("results in {}", o.dir.display());
}
