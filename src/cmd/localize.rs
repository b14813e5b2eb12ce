//! `enmbench localize`: run the particle filter offline over a ROS 2 log.

use crate::localizer::{Localizer, LocalizerConfig, MapInputs, ObservationKind};
use crate::maps::{exact_map, grid_from_msg, grid_from_world};
use crate::metrics;
use crate::outputs::{self, Batch};
use crate::replay::{InputLog, LogTopics, copy_input, track};
use crate::session::Rates;
use crate::summary::summary_for;
use anyhow::{Context, Result, bail};
use clap::Args;
use logio::msg::OccupancyGrid;
use logio::tum::write_tum;
use logio::{BagReader, BagWriter};
use mcl::enm::Enm;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Arguments of `enmbench localize`.
#[derive(Debug, Args)]
pub struct LocalizeArgs {
    /// Input ROS 2 log with LaserScan and Odometry topics: a .mcap file, a rosbag2 .db3 file, or a rosbag2 directory (mcap or sqlite3 storage,
    /// split bags merged).
    #[arg(long)]
    pub input: PathBuf,
    /// ENM model (safetensors), for `--observation enm`.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Observation model.
    #[arg(long, value_enum, default_value = "enm")]
    pub observation: ObservationKind,
    /// Occupancy grid for the likelihood field (map_server YAML); default: /map from the bag.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// World (name or path) for `--observation exact`.
    #[arg(long)]
    pub world: Option<String>,
    /// LaserScan topic.
    #[arg(long, default_value = "/scan")]
    pub scan_topic: String,
    /// Odometry topic (nav_msgs/Odometry, odom -> base frame).
    #[arg(long, default_value = "/odom")]
    pub odom_topic: String,
    /// Robot base frame (default: the odometry's child_frame_id, else base_link); the laser
    /// mount is looked up from it through any chain in /tf_static and /tf.
    #[arg(long)]
    pub base_frame: Option<String>,
    /// Ground-truth topic for the ATE, if the bag has it.
    #[arg(long, default_value = "/ground_truth")]
    pub gt_topic: String,
    /// Particles for global localization.
    #[arg(long, default_value_t = 80_000, value_parser = crate::cli::particle_count)]
    pub particles: usize,
    /// Particles after convergence.
    #[arg(long, default_value_t = 1_000, value_parser = crate::cli::particle_count)]
    pub tracking_particles: usize,
    /// Beams per update (default 128 for enm/exact, 60 for the likelihood field); at least 1
    /// (2 for the likelihood field) and at most the beams of one scan.
    #[arg(long)]
    pub beams: Option<usize>,
    /// Seed of the filter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Track from a known pose `x,y,yaw` (map frame) instead of a global search.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    pub initial_pose: Option<[f64; 3]>,
    /// Switch off kidnap recovery (random-particle injection and re-expansion).
    #[arg(long)]
    pub no_recovery: bool,
    /// Do not undo the motion during each LiDAR sweep.
    #[arg(long)]
    pub no_deskew: bool,
    /// Evaluate every particle on every beam during global search (no
    /// two-stage screening of hopeless particles; slower, see README).
    #[arg(long)]
    pub no_screening: bool,
    /// ENM: keep the plain truncated cost for beams that end in open space
    /// (default: they cost the full truncation, see README).
    #[arg(long)]
    pub no_open_space: bool,
    /// Plain resampling during global search (default: every plausible mode
    /// keeps particles, see README).
    #[arg(long)]
    pub no_mode_floor: bool,
    /// ENM: query the network itself (default: the network tabulated once
    /// as a baked map, about twice as fast; see README).
    #[arg(long)]
    pub no_baked_map: bool,
    /// Output bag: the input topics plus what AMCL publishes: /tf map -> odom from the
    /// estimate, /mcl/pose (with covariance) and /mcl/particles; a map -> odom transform of
    /// the input is left out (the estimate replaces it). A name ending in .mcap is one MCAP
    /// file; any other name is a rosbag2 directory (NAME/NAME_0.mcap + metadata.yaml), which
    /// may replace an existing rosbag2 directory but no other one.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Estimated trajectory (TUM).
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Particles written per /mcl/particles message.
    #[arg(long, default_value_t = 500, value_parser = crate::cli::particle_count)]
    pub max_particles_out: usize,
}

/// Parses `x,y,yaw`.
pub fn parse_pose(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("expected x,y,yaw in metres and radians: {e}"))?;
    match v.as_slice() {
        [x, y, yaw] if v.iter().all(|a| a.is_finite()) => Ok([*x, *y, *yaw]),
        _ => Err(format!("expected three finite numbers x,y,yaw, got '{s}'")),
    }
}

/// The summary written by `localize`: next to `--out`, else `--trajectory`, else the input
/// (`run.localize.summary.json`); none when that output is a device or FIFO.
fn localize_summary_path(args: &LocalizeArgs) -> Option<PathBuf> {
    let base = args
        .out
        .clone()
        .or(args.trajectory.clone())
        .unwrap_or_else(|| args.input.with_extension("localize.mcap"));
    summary_for(&base)
}

/// `enmbench localize`: reads the log, runs the filter over it and writes
/// the outputs together.
pub fn run(args: LocalizeArgs) -> Result<()> {
    check_counts(&args)?;
    // Outputs are checked before any work: none is an input, each directory is writable.
    let summary_out = localize_summary_path(&args);
    check_outputs_first(&args, summary_out.as_deref())?;
    let topics = LogTopics {
        scan: args.scan_topic.clone(),
        odom: args.odom_topic.clone(),
        gt: args.gt_topic.clone(),
        base_frame: args.base_frame.clone(),
    };
    let log = InputLog::read(&args.input, &topics)?;
    check_beams(&args, &log)?;
    let maps = load_maps(&args, &log.bag)?;
    let loc = Localizer::new(&localizer_config(&args), &maps, log.mount, args.seed)?;
    let mut writer = match &args.out {
        Some(p) => Some(BagWriter::create(p)?),
        None => None,
    };
    let (run, unusable) = track(&log, loc, writer.as_mut(), args.max_particles_out)?;
    refuse_if_blind(&args, &run.rates, unusable, log.scans.len())?;
    // Every output goes to a temporary file first and all appear together at the end: a
    // failure in one (e.g. the trajectory) leaves none of them behind.
    let mut batch = Batch::default();
    if let Some(mut w) = writer {
        copy_input(&log.bag, &mut w, &log.odom_frame)?;
        batch.add(w.finish_pending()?);
    }
    if let Some(p) = &args.trajectory {
        batch.write_with(p, |w| {
            write_tum(w, &run.traj).map_err(|e| match e {
                logio::LogError::Io { source, .. } => logio::LogError::Io {
                    path: p.clone(),
                    source,
                },
                other => other,
            })?;
            Ok(())
        })?;
    }
    let m =
        (!run.frames.is_empty()).then(|| metrics::compute(&run.frames, &[], metrics::PAPER_SKIP_S));
    print_result(&run.rates, run.declared_s, m.as_ref());
    let summary = json!({
        "command": "localize",
        "input": args.input,
        "observation": args.observation.name(),
        "particles": args.particles,
        "tracking_particles": args.tracking_particles,
        "seed": args.seed,
        "scans": log.scans.len(),
        "rates": run.rates,
        "declared_convergence_s": run.declared_s,
        "unusable_scans": unusable,
        "metrics": m,
    });
    if let Some(p) = &summary_out {
        batch.json(p, &summary)?;
    }
    batch.commit()
}

/// Refuses counts that cannot work together (each is bounded on its own by clap).
fn check_counts(args: &LocalizeArgs) -> Result<()> {
    if args.beams == Some(0) {
        bail!("--beams must be at least 1 (the beams used per update); got 0");
    }
    if args.tracking_particles > args.particles {
        bail!(
            "--tracking-particles {} is more than --particles {}: the tracking count is what \
             the filter shrinks to after convergence, so give at most {}",
            args.tracking_particles,
            args.particles,
            args.particles
        );
    }
    Ok(())
}

/// `--beams` is at most the beams of a scan.
fn check_beams(args: &LocalizeArgs, log: &InputLog) -> Result<()> {
    let scan_beams = log.scans[0].ranges.len();
    if let Some(b) = args.beams
        && b > scan_beams
    {
        bail!(
            "--beams {b} is more than the {scan_beams} beams of a scan on {} in {}; give \
             at most {scan_beams}",
            args.scan_topic,
            args.input.display()
        );
    }
    Ok(())
}

/// No output is an input, and every output directory is writable.
fn check_outputs_first(args: &LocalizeArgs, summary_out: Option<&Path>) -> Result<()> {
    let world_file = args.world.as_deref().map(PathBuf::from);
    let ins: Vec<&Path> = [
        Some(args.input.as_path()),
        args.model.as_deref(),
        args.map.as_deref(),
        world_file.as_deref(),
    ]
    .into_iter()
    .flatten()
    .collect();
    let outs: Vec<&Path> = [args.trajectory.as_deref(), summary_out]
        .into_iter()
        .flatten()
        .collect();
    let bags: Vec<&Path> = args.out.as_deref().into_iter().collect();
    outputs::check_outputs(&ins, &outs, &bags)
}

/// The map the chosen observation model needs.
fn load_maps(args: &LocalizeArgs, bag: &BagReader) -> Result<MapInputs> {
    let mut maps = MapInputs::default();
    match args.observation {
        ObservationKind::Enm => {
            let path = args
                .model
                .as_ref()
                .context("--observation enm needs --model map.enm.safetensors")?;
            maps.enm = Some(Arc::new(Enm::load(path)?));
        }
        ObservationKind::LikelihoodField => {
            maps.grid = Some(match &args.map {
                Some(yaml) => grid_from_world(&sim::World::load(&yaml.to_string_lossy())?)?,
                None => {
                    let grids = bag.read_topic::<OccupancyGrid>("/map").context(
                        "the likelihood field needs a map: pass --map map.yaml or record /map",
                    )?;
                    let (_, g) = grids.last().context("/map holds no grid")?;
                    grid_from_msg(g)?
                }
            });
        }
        ObservationKind::Exact => {
            let w = args
                .world
                .as_ref()
                .context("--observation exact needs --world <name|path>")?;
            maps.exact = Some(exact_map(&sim::World::load(w)?));
        }
    }
    Ok(maps)
}

fn localizer_config(args: &LocalizeArgs) -> LocalizerConfig {
    LocalizerConfig {
        observation: args.observation,
        particles: args.particles,
        tracking_particles: args.tracking_particles,
        beams: args.beams,
        recovery: !args.no_recovery,
        initial_pose: args.initial_pose,
        deskew: !args.no_deskew,
        screening: !args.no_screening,
        open_space: !args.no_open_space,
        mode_floor: !args.no_mode_floor,
        baked_map: !args.no_baked_map,
        ..LocalizerConfig::default()
    }
}

/// Warns about scans without a valid beam, and fails if no update ran at all.
fn refuse_if_blind(
    args: &LocalizeArgs,
    rates: &Rates,
    unusable: usize,
    scans: usize,
) -> Result<()> {
    if unusable > 0 {
        eprintln!(
            "warning: {unusable} of {scans} scans on {} in {} have no valid beam (every \
             range NaN, +Inf or outside [range_min, range_max)); they give the filter no \
             observation",
            args.scan_topic,
            args.input.display()
        );
    }
    if rates.global_updates + rates.tracking_updates == 0 {
        bail!(
            "no observation update ran over {scans} scans of {}{}: the filter saw nothing; \
             check the scan topic and its ranges (no output was written)",
            args.input.display(),
            if unusable > 0 {
                format!(" ({unusable} scans without a valid beam)")
            } else {
                String::new()
            }
        );
    }
    Ok(())
}

fn fmt_hz(v: Option<f64>) -> String {
    v.map_or("-".into(), |h| format!("{h:.1}"))
}

fn print_result(rates: &Rates, declared: Option<f64>, m: Option<&metrics::RunMetrics>) {
    println!(
        "filter rate: global {} Hz ({} updates), tracking {} Hz ({} updates), average {} Hz",
        fmt_hz(rates.global_hz),
        rates.global_updates,
        fmt_hz(rates.tracking_hz),
        rates.tracking_updates,
        fmt_hz(rates.average_hz)
    );
    println!(
        "declared convergence: {}",
        declared.map_or("never".into(), |t| format!("{t:.2} s"))
    );
    if let Some(m) = m {
        match (&m.true_convergence_s, &m.ate) {
            (Some(t), Some(a)) => println!(
                "true convergence {t:.2} s; ATE after convergence: {:.2} cm, {:.2} deg ({} frames)",
                a.location_cm, a.yaw_deg, a.frames
            ),
            _ => println!(
                "never truly converged (max error {:.2} m)",
                m.max_location_error_m
            ),
        }
        if let Some(p) = &m.paper {
            println!(
                "paper protocol (after 20 s): {:.2} cm, {:.2} deg, {}",
                p.location_cm,
                p.yaw_deg,
                if m.paper_success {
                    "success"
                } else {
                    "failure"
                }
            );
        }
        if m.false_convergence_frames > 0 {
            println!("false convergence in {} frames", m.false_convergence_frames);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse_and_bad_ones_are_explained() {
        assert_eq!(parse_pose("1, -2.5, 0.3").unwrap(), [1.0, -2.5, 0.3]);
        assert!(parse_pose("1,2").unwrap_err().contains("three"));
        assert!(parse_pose("1,2,nan").is_err());
        assert!(parse_pose("a,b,c").unwrap_err().contains("x,y,yaw"));
    }
}
