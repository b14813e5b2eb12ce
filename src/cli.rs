//! Command-line arguments of the commands that have no module of their own
//! (simulate, export, world, train) and the value parsers every command uses.

use clap::{Args, Subcommand, ValueEnum};
use std::path::PathBuf;

/// Arguments of `enmbench simulate`.
#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// World: a built-in name (see `enmbench world --list`) or a path to a .toml / map_server .yaml.
    #[arg(long)]
    pub world: String,
    /// Route: `mapping` (coverage tour of every room), a route named in the world file, or a route
    /// TOML file.
    #[arg(long, default_value = "mapping")]
    pub route: String,
    /// Simulated duration, seconds (at most 1e6).
    #[arg(long, allow_negative_numbers = true, value_parser = duration_arg)]
    pub duration: f64,
    /// Seed for every random process (sensor noise, odometry slip, dropouts).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output bag (ROS 2, CDR): a name ending in .mcap is one MCAP file; any other name is a
    /// rosbag2 directory (NAME/NAME_0.mcap + metadata.yaml, for `ros2 bag play`), which may
    /// replace an existing rosbag2 directory but no other directory. A JSON summary is written
    /// next to it (NAME.summary.json).
    #[arg(long)]
    pub out: PathBuf,
    /// Probability that a LiDAR beam returns NaN (dropout).
    #[arg(long)]
    pub dropout: Option<f64>,
    /// Turn LiDAR range noise off (exact ranges).
    #[arg(long)]
    pub no_noise: bool,
}

/// Output formats of `enmbench export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormat {
    /// TUM trajectory: `t x y z qx qy qz qw`, one pose per line.
    Tum,
    /// The original ENM-MCL JSON layout (scans with ground-truth poses and odometry).
    EnmJson,
}

/// Arguments of `enmbench export`.
#[derive(Debug, Args)]
pub struct ExportArgs {
    /// Input ROS 2 log: a .mcap file, a rosbag2 .db3 file, or a rosbag2 directory (mcap or sqlite3 storage,
    /// split bags merged).
    #[arg(long)]
    pub input: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    pub format: ExportFormat,
    /// Pose topic for TUM (`/ground_truth` or `/odom`).
    #[arg(long, default_value = "/ground_truth")]
    pub topic: String,
    /// Scan topic (enm-json).
    #[arg(long, default_value = "/scan")]
    pub scan_topic: String,
    /// Odometry topic (enm-json).
    #[arg(long, default_value = "/odom")]
    pub odom_topic: String,
    /// Output file.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `enmbench world`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct WorldArgs {
    #[command(subcommand)]
    pub command: Option<WorldCommand>,
    /// World name or path. Omit with --list.
    pub world: Option<String>,
    /// List the built-in worlds.
    #[arg(long)]
    pub list: bool,
    /// Render the world to this PNG file.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Rendering scale, pixels per metre.
    #[arg(long, default_value_t = 40.0)]
    pub pixels_per_metre: f64,
    /// Also write the world as a map_server map: this YAML file and a PGM
    /// image beside it with the same stem (5 cm cells; trinary).
    #[arg(long)]
    pub map_yaml: Option<PathBuf>,
}

/// What `enmbench world` can do besides describing a world.
#[derive(Debug, Subcommand)]
pub enum WorldCommand {
    /// Generate a world of a family of floor plans (identical units, and as
    /// much furniture variation, landmarks and clutter as asked) as a world
    /// file; the same seed gives the same bytes.
    Generate(GenerateArgs),
}

/// Arguments of `enmbench world generate`.
#[derive(Debug, Args)]
pub struct GenerateArgs {
    /// Family: offices (a corridor lined with identical offices), hotel
    /// (identical rooms on both sides of a corridor), warehouse (identical
    /// shelf aisles), hall (a grid of pillars), corridor (few features),
    /// rooms (a floor of random rooms, from recursive splitting with doors).
    #[arg(long, value_parser = parse_family)]
    pub family: worldgen::Family,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Identical units: rooms (offices), pairs of facing rooms (hotel),
    /// aisles (warehouse), pillar columns (hall), 6 m sections (corridor) or
    /// rooms of random sizes (rooms); 1 to 200 (default: 8, 6, 5, 5, 6, 8).
    #[arg(long)]
    pub rooms: Option<usize>,
    /// Furniture pieces per unit, the same in every unit (0 to 4; the hall
    /// has none).
    #[arg(long, default_value_t = 2)]
    pub furniture: usize,
    /// How far each unit's furniture departs from the common layout, 0 to
    /// 1 (up to 0.4 m and 0.3 rad at 1; 0: identical units).
    #[arg(long, default_value_t = 0.0)]
    pub variation: f64,
    /// Distinct landmarks, each in a different unit (0: none).
    #[arg(long, default_value_t = 1)]
    pub landmarks: usize,
    /// Small boxes per 100 square metres of floor, off the mapping route
    /// (0 to 20).
    #[arg(long, default_value_t = 0.0)]
    pub clutter: f64,
    /// Glass panes, each in a different unit (0: none): a 1.2 m partition
    /// of glass, which the LiDAR sees only within 20 deg of its normal. In
    /// the rooms family: interior walls of glass instead.
    #[arg(long, default_value_t = 0)]
    pub glass: usize,
    /// Output world file (TOML).
    #[arg(long)]
    pub out: PathBuf,
    /// Also render the world to this PNG file (40 pixels per metre).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Also write the world as a map_server map: this YAML file and a PGM
    /// image beside it with the same stem (5 cm cells; trinary).
    #[arg(long)]
    pub map_yaml: Option<PathBuf>,
}

pub(crate) fn parse_family(s: &str) -> Result<worldgen::Family, String> {
    s.parse()
}

/// Arguments of `enmbench train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Input log: a ROS 2 bag with LaserScan + a pose topic (.mcap, rosbag2 .db3, or a
    /// rosbag2 directory) or ENM-MCL JSON (.json). Repeatable.
    #[arg(long, required = true)]
    pub input: Vec<PathBuf>,
    /// Output model (safetensors).
    #[arg(long)]
    pub out: PathBuf,
    /// Adam iterations.
    #[arg(long, default_value_t = 5000)]
    pub iterations: usize,
    /// Rays per iteration.
    #[arg(long, default_value_t = 2048)]
    pub batch_rays: usize,
    /// Use every n-th scan.
    #[arg(long, default_value_t = 50)]
    pub frame_step: usize,
    /// Feature-grid resolution, metres.
    #[arg(long, default_value_t = 0.1)]
    pub grid_res: f32,
    /// The Eikonal term on every n-th surface sample of a ray: 2 (the default)
    /// trains 1.1x to 1.3x faster than the paper's 1, maps as accurate (see
    /// the README's ENM section).
    #[arg(long, default_value_t = enm::TrainConfig::default().eikonal_stride)]
    pub eikonal_stride: usize,
    /// Seed of initialization and ray sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pose source in the map frame: a topic of Odometry, PoseStamped or
    /// PoseWithCovarianceStamped (map -> base frame), or `/tf` for the transform chain
    /// map -> odom -> base -> laser that SLAM nodes publish, interpolated at each beam.
    #[arg(long, default_value = "/ground_truth")]
    pub pose_topic: String,
    /// LaserScan topic.
    #[arg(long, default_value = "/scan")]
    pub scan_topic: String,
    /// Base frame of the pose topic (default: its child_frame_id, else base_link); the
    /// laser mount is looked up from it through any chain in /tf_static and /tf.
    #[arg(long)]
    pub base_frame: Option<String>,
}

/// `--duration` (seconds): a number no longer than
/// [`crate::scenario::spec::MAX_DURATION_S`]. Zero, negative and NaN values
/// pass here; the command rejects them with its own message.
pub fn duration_arg(s: &str) -> Result<f64, String> {
    let d: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if d > crate::scenario::spec::MAX_DURATION_S {
        return Err(format!(
            "{} s is longer than the maximum of {} s",
            sim::world::compact(d),
            sim::world::compact(crate::scenario::spec::MAX_DURATION_S)
        ));
    }
    Ok(d)
}

/// `--seeds`: a count from 1 to [`crate::scenario::spec::MAX_SEEDS`] (the
/// same cap as a scenario file's `seeds`).
pub fn seed_count(s: &str) -> Result<usize, String> {
    let max = crate::scenario::spec::MAX_SEEDS;
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!("give a number of seeds from 1 to {max}")),
    }
}

/// A particle count from 1 to [`crate::scenario::spec::MAX_PARTICLES`].
pub fn particle_count(s: &str) -> Result<usize, String> {
    let max = crate::scenario::spec::MAX_PARTICLES;
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!("give a particle count from 1 to {max}")),
    }
}
