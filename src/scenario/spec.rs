//! Parsing and validation of scenario files (the format is documented in
//! the [`crate::scenario`] module). Every error names the file, the line and
//! the reason.

use crate::localizer::LocalizerConfig;
use serde::Deserialize;
use sim::toml_error::line_of;
use sim::world::compact;
use sim::{
    DVec2, LidarConfig, OdometryConfig, Person, Pose2, PosePosition, Route, SimConfig, Simulation,
    World,
};
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Default number of seeds of a scenario.
pub const DEFAULT_SEEDS: usize = 5;
/// Most seeds of a scenario (the file's `seeds` and `--seeds`).
pub const MAX_SEEDS: usize = 10_000;
/// Longest simulated run, seconds (about 11.6 days): `duration_s` of a
/// scenario or its mapping run, and `--duration`.
pub const MAX_DURATION_S: f64 = 1e6;
/// Most particles of a localizer (`particles`, `tracking_particles`,
/// `--particles`): ten million (the paper's global search uses 80,000).
pub const MAX_PARTICLES: usize = 10_000_000;

/// Thickness of a door panel as the LiDAR sees it: discs of this radius,
/// spaced closer than their diameter along the door segment, metres.
const DOOR_DISC_RADIUS: f64 = 0.03;

/// A scenario file that cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ScenarioError {
    /// The file (or `<built-in scenario NAME>`).
    pub file: String,
    /// 1-based line of the offending key, when known.
    pub line: Option<usize>,
    /// What is wrong and how to fix it.
    pub message: String,
}

// ---------------------------------------------------------------------------
// The file as written (serde). Spanned fields let semantic checks point at
// the key's line.

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSpec {
    name: Option<String>,
    #[serde(default)]
    description: String,
    world: Spanned<String>,
    duration_s: Spanned<f64>,
    seeds: Option<Spanned<i64>>,
    #[serde(default)]
    first_seed: u64,
    mapping: Option<Spanned<MappingSpec>>,
    #[serde(default)]
    robot: RobotSpec,
    lidar: Option<Spanned<LidarConfig>>,
    odometry: Option<Spanned<OdometryConfig>>,
    localizer: Option<Spanned<LocalizerConfig>>,
    #[serde(default)]
    kidnap: Vec<Spanned<KidnapSpec>>,
    random_kidnap_per_m: Option<Spanned<f64>>,
    #[serde(default)]
    likelihood_field_recovery: bool,
    #[serde(default)]
    blackout: Vec<Spanned<IntervalSpec>>,
    #[serde(default)]
    slip: Vec<Spanned<SlipSpec>>,
    #[serde(default)]
    person: Vec<Spanned<PersonSpec>>,
    #[serde(default)]
    door: Vec<Spanned<DoorSpec>>,
    #[serde(default)]
    expect: Expectations,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MappingSpec {
    route: Option<Spanned<String>>,
    duration_s: Option<Spanned<f64>>,
    seed: Option<u64>,
    train: Option<Spanned<enm::TrainConfig>>,
    model: Option<Spanned<String>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSpec {
    start: Option<Spanned<[f64; 3]>>,
    route: Option<Spanned<String>>,
    waypoints: Option<Spanned<Vec<[f64; 2]>>>,
    #[serde(default)]
    looped: bool,
}

#[derive(Debug, Deserialize)]
#[serde(untagged)]
enum TargetSpec {
    Pose([f64; 3]),
    Word(String),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct KidnapSpec {
    at_s: Spanned<f64>,
    to: Spanned<TargetSpec>,
    route_after: Option<Spanned<Vec<[f64; 2]>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct IntervalSpec {
    from_s: Spanned<f64>,
    to_s: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SlipSpec {
    from_s: Spanned<f64>,
    to_s: Spanned<f64>,
    factor: Spanned<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonSpec {
    path: Spanned<Vec<[f64; 2]>>,
    #[serde(default = "default_person_speed")]
    speed: f64,
    #[serde(default)]
    at_s: f64,
    #[serde(default = "default_person_radius")]
    radius: f64,
    #[serde(default)]
    looped: bool,
}

fn default_person_speed() -> f64 {
    1.0
}
fn default_person_radius() -> f64 {
    0.25
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct DoorSpec {
    at_s: Spanned<f64>,
    from: [f64; 2],
    to: [f64; 2],
}

// ---------------------------------------------------------------------------
// The resolved scenario.

/// What a run must achieve (`[expect]`). Absent keys are not checked.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Expectations {
    /// True convergence no later than this, seconds from the start.
    pub converge_within_s: Option<f64>,
    /// ATE location RMSE after true convergence, at most this many cm.
    pub ate_cm_max: Option<f64>,
    /// ATE yaw RMSE after true convergence, at most this many degrees.
    pub yaw_deg_max: Option<f64>,
    /// Every kidnap recovered (true convergence again) within this many seconds.
    pub recover_within_s: Option<f64>,
    /// No frame declared converged with a location error above 1 m (frames
    /// between a kidnap and its recovery are excused: the filter cannot know
    /// it was moved).
    #[serde(default)]
    pub no_false_convergence: bool,
    /// Fraction of seeds with paper-protocol success, at least this (0..1).
    pub success_rate_min: Option<f64>,
}

/// Where the ENM comes from.
#[derive(Clone, Debug)]
pub enum MappingSource {
    /// Simulate a mapping run of the scenario's world and train on it.
    Run {
        route: Route,
        duration_s: f64,
        seed: u64,
        train: Box<enm::TrainConfig>,
    },
    /// A trained model file (safetensors).
    Model(PathBuf),
}

/// Where a kidnapped robot is put.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KidnapTarget {
    /// This pose (map frame; metres, radians).
    Pose(Pose2),
    /// A free pose drawn with the run's seeded scenario RNG.
    Random,
    /// The pose elsewhere whose view looks most like the robot's at the
    /// kidnap (`"look-alike"`: the best match by exact ray casting,
    /// `worldgen::ambiguity`), the hardest kidnap to notice.
    LookAlike,
}

/// One scripted kidnap.
#[derive(Clone, Debug)]
pub struct Kidnap {
    /// Seconds from the start.
    pub at_s: f64,
    pub to: KidnapTarget,
    /// Route to drive after the teleport (default: the rest of the robot's
    /// route from the nearest reachable waypoint).
    pub route_after: Option<Route>,
}

/// Extra odometry slip over an interval.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Slip {
    pub from_s: f64,
    pub to_s: f64,
    /// Multiplier of the slip variance.
    pub factor: f64,
}

/// A validated scenario, ready to run.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// Where it was read from (file path or `<built-in scenario NAME>`).
    pub source: String,
    /// Built-in world name, or world file path: a relative path is taken
    /// from the scenario file's directory when the file is there (as route
    /// and model files are), else as written (from the working directory).
    pub world_spec: String,
    /// The world with the scenario's people and doors added (dynamic, not in the map).
    pub world: World,
    /// The world as loaded (the map the localizer may use).
    pub static_world: World,
    /// Simulated seconds.
    pub duration_s: f64,
    pub seeds: Vec<u64>,
    pub mapping: MappingSource,
    pub route: Route,
    pub lidar: LidarConfig,
    pub odometry: OdometryConfig,
    pub localizer: LocalizerConfig,
    pub kidnaps: Vec<Kidnap>,
    /// Random kidnap probability per metre travelled (Fox et al. 1999).
    pub random_kidnap_per_m: f64,
    /// Keep `localizer.recovery` for the likelihood-field model too (by
    /// default it runs with nav2's defaults: recovery off).
    pub likelihood_field_recovery: bool,
    /// LiDAR blackouts [from, to), seconds.
    pub blackouts: Vec<(f64, f64)>,
    pub slips: Vec<Slip>,
    /// The scenario's `[[person]]` entries (also in `world.people`).
    pub people: Vec<Person>,
    /// The scenario's `[[door]]` entries (in `world.people` as rows of discs).
    pub doors: Vec<Door>,
    pub expect: Expectations,
}

/// A door that closes during a run: a segment of discs not in the map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Door {
    /// Time the door closes, seconds from the start.
    pub at_s: f64,
    /// Ends of the door, `map` frame, metres.
    pub from: DVec2,
    pub to: DVec2,
}

impl Scenario {
    /// Simulator configuration of a run with `seed`.
    pub fn sim_config(&self, seed: u64) -> SimConfig {
        SimConfig {
            lidar: self.lidar.clone(),
            odometry: self.odometry.clone(),
            seed,
            duration_s: self.duration_s,
            ..SimConfig::default()
        }
    }
}

struct Ctx<'a> {
    text: &'a str,
    file: &'a str,
}

impl Ctx<'_> {
    fn err<T>(
        &self,
        span: Option<std::ops::Range<usize>>,
        message: impl Into<String>,
    ) -> Result<T, ScenarioError> {
        Err(ScenarioError {
            file: self.file.to_string(),
            line: span.map(|s| line_of(self.text, s.start)),
            message: message.into(),
        })
    }
}

/// The world `spec` of a scenario in `dir`: a built-in name as it is, a
/// relative path from `dir` when that file exists, else as written.
fn resolve_world(spec: &str, dir: &Path) -> String {
    let beside = dir.join(spec);
    let builtin = World::builtin_names().contains(&spec);
    if !builtin && Path::new(spec).is_relative() && beside.is_file() {
        beside.display().to_string()
    } else {
        spec.to_string()
    }
}

fn finite_point(p: [f64; 2]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The `[localizer]` table of `text` over the preset it names (`preset =
/// "paper"`): the preset's settings ([`LocalizerConfig::preset`]) with every
/// key the table sets taken from the table. `parsed` is the table as
/// deserialized (over the bench's defaults), which is the answer for the
/// bench preset or none.
fn localizer_over_preset(text: &str, parsed: LocalizerConfig) -> LocalizerConfig {
    if parsed.preset.is_bench() {
        return parsed;
    }
    let keys = text
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| t.get("localizer")?.as_table().cloned());
    let (Some(keys), Ok(toml::Value::Table(mut merged))) = (
        keys,
        toml::Value::try_from(LocalizerConfig::preset(parsed.preset)),
    ) else {
        return parsed;
    };
    merged.extend(keys);
    // The keys deserialized once already, so they do over the preset too.
    toml::Value::Table(merged).try_into().unwrap_or(parsed)
}

/// Parses and validates a scenario. `file` names the text in errors; `dir`
/// resolves relative paths (model files, route files); `default_name` is
/// used when the file has no `name`.
///
/// The sections are checked in a fixed order (world, run length, seeds,
/// sensors, localizer, robot, people and doors, kidnaps, blackouts and
/// slips, expectations, mapping, name); the first error found is returned.
pub fn parse(
    text: &str,
    file: &str,
    dir: &Path,
    default_name: &str,
) -> Result<Scenario, ScenarioError> {
    let cx = Ctx { text, file };
    let spec: FileSpec = match toml::from_str(text) {
        Ok(s) => s,
        Err(e) => {
            let msg = e.message().trim().to_string();
            return cx.err(e.span(), msg);
        }
    };
    let world_spec = resolve_world(spec.world.get_ref(), dir);
    let static_world = match World::load(&world_spec) {
        Ok(w) => w,
        Err(e) => return cx.err(Some(spec.world.span()), e.to_string()),
    };
    let duration_s = *spec.duration_s.get_ref();
    if let Err(m) = check_duration("duration_s", duration_s) {
        return cx.err(Some(spec.duration_s.span()), m);
    }
    let sections = Sections {
        cx,
        dir,
        world: &static_world,
        world_spec: &world_spec,
        duration_s,
    };
    let seeds = sections.seeds(&spec)?;
    let (lidar, odometry) = sections.sensors(&spec)?;
    let localizer = sections.localizer(spec.localizer.as_ref(), &lidar)?;
    let start = sections.robot_start(&spec.robot)?;
    let (route, route_span) = sections.robot_route(&spec.robot)?;

    let mut world = static_world.clone();
    world.start = start;
    let people = sections.people(&spec.person, &mut world)?;
    let doors = sections.doors(&spec.door, &mut world)?;
    let start_span = spec.robot.start.as_ref().map(|s| s.span());
    let mut probe = sections.probe_simulation(
        &world,
        &route,
        (&lidar, &odometry),
        start_span.or(Some(spec.world.span())),
        route_span,
    )?;
    let kidnaps = sections.kidnaps(&spec.kidnap, &world, &mut probe)?;
    let random_kidnap_per_m = sections.random_kidnap_per_m(spec.random_kidnap_per_m.as_ref())?;
    let blackouts = sections.blackouts(&spec.blackout)?;
    let slips = sections.slips(&spec.slip)?;
    sections.expectations(
        &spec.expect,
        !kidnaps.is_empty() || random_kidnap_per_m != 0.0,
    )?;
    let mapping = sections.mapping(spec.mapping.as_ref())?;
    let name = sections.name(spec.name.as_deref(), default_name)?;
    Ok(Scenario {
        name,
        description: spec.description,
        source: file.to_string(),
        world_spec,
        world,
        static_world,
        duration_s,
        seeds,
        mapping,
        route,
        lidar,
        odometry,
        localizer,
        kidnaps,
        random_kidnap_per_m,
        likelihood_field_recovery: spec.likelihood_field_recovery,
        blackouts,
        slips,
        people,
        doors,
        expect: spec.expect,
    })
}

/// What the section parsers share: the text and file for errors, the
/// directory relative paths start from, the world as loaded (positions must
/// lie in it) and the run's length.
struct Sections<'a> {
    cx: Ctx<'a>,
    dir: &'a Path,
    /// The world as loaded (the map), without the scenario's people and doors.
    world: &'a World,
    /// The world's name or path as written.
    world_spec: &'a str,
    /// Simulated seconds (already checked).
    duration_s: f64,
}

impl Sections<'_> {
    /// `seeds` and `first_seed`: the seeds of the runs.
    fn seeds(&self, spec: &FileSpec) -> Result<Vec<u64>, ScenarioError> {
        let seeds = match &spec.seeds {
            None => DEFAULT_SEEDS,
            Some(s) if *s.get_ref() >= 1 && *s.get_ref() <= MAX_SEEDS as i64 => {
                *s.get_ref() as usize
            }
            Some(s) => {
                return self.cx.err(
                    Some(s.span()),
                    format!(
                        "seeds must be between 1 and {MAX_SEEDS}, got {}",
                        s.get_ref()
                    ),
                );
            }
        };
        Ok((0..seeds as u64).map(|k| spec.first_seed + k).collect())
    }

    /// `[lidar]` and `[odometry]` (defaults when absent).
    fn sensors(&self, spec: &FileSpec) -> Result<(LidarConfig, OdometryConfig), ScenarioError> {
        let lidar = self.validated(spec.lidar.as_ref(), LidarConfig::validate)?;
        let odometry = self.validated(spec.odometry.as_ref(), OdometryConfig::validate)?;
        Ok((lidar, odometry))
    }

    /// A section checked by `validate` (errors at the section's line), or
    /// its default when absent.
    fn validated<T: Clone + Default>(
        &self,
        section: Option<&Spanned<T>>,
        validate: impl Fn(&T) -> Result<(), String>,
    ) -> Result<T, ScenarioError> {
        match section {
            Some(c) => {
                if let Err(m) = validate(c.get_ref()) {
                    return self.cx.err(Some(c.span()), m);
                }
                Ok(c.get_ref().clone())
            }
            None => Ok(T::default()),
        }
    }

    /// `[localizer]` (defaults when absent), checked against the scan's
    /// beam count and the world.
    fn localizer(
        &self,
        section: Option<&Spanned<LocalizerConfig>>,
        lidar: &LidarConfig,
    ) -> Result<LocalizerConfig, ScenarioError> {
        let Some(l) = section else {
            return Ok(LocalizerConfig::default());
        };
        let cx = &self.cx;
        let c = localizer_over_preset(self.cx.text, l.get_ref().clone());
        let at = |key: &str| key_span(cx.text, key).or(Some(l.span()));
        if c.particles == 0 || c.tracking_particles == 0 {
            return cx.err(
                Some(l.span()),
                "localizer particles and tracking_particles must be at least 1",
            );
        }
        if c.particles > MAX_PARTICLES {
            return cx.err(
                at("particles"),
                format!(
                    "localizer particles = {} is more than the limit of {MAX_PARTICLES}",
                    c.particles
                ),
            );
        }
        if c.tracking_particles > c.particles {
            return cx.err(
                at("tracking_particles"),
                format!(
                    "localizer tracking_particles = {} is more than particles = {}: tracking \
                     keeps fewer particles than the global search; lower tracking_particles \
                     or raise particles",
                    c.tracking_particles, c.particles
                ),
            );
        }
        if c.beams == Some(0) {
            return cx.err(at("beams"), "localizer beams must be at least 1");
        }
        if let Some(b) = c.beams
            && b > lidar.num_beams()
        {
            return cx.err(
                at("beams"),
                format!(
                    "localizer beams = {b} is more than the {} beams of each scan (lidar \
                     angle_min .. angle_max at angle_increment); use at most {}",
                    lidar.num_beams(),
                    lidar.num_beams()
                ),
            );
        }
        if !(c.lambda.is_finite() && c.lambda > 0.0) {
            return cx.err(
                Some(l.span()),
                format!("localizer lambda must be > 0, got {}", c.lambda),
            );
        }
        if !c.initial_std.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return cx.err(
                Some(l.span()),
                "localizer initial_std must be finite and >= 0",
            );
        }
        if let Some(p) = c.initial_pose
            && let Err(m) = self.check_initial_pose(p)
        {
            return cx.err(at("initial_pose"), m);
        }
        if !(c.lost_ratio >= 0.0 && c.lost_ratio <= 1.0) {
            return cx.err(
                Some(l.span()),
                format!(
                    "localizer lost_ratio must be in [0, 1], got {}",
                    c.lost_ratio
                ),
            );
        }
        if !(c.global_tempering > 0.0 && c.global_tempering <= 1.0) {
            return cx.err(
                Some(l.span()),
                format!(
                    "localizer global_tempering must be in (0, 1], got {}",
                    c.global_tempering
                ),
            );
        }
        Ok(c)
    }

    /// `localizer.initial_pose` `[x, y, yaw]` (metres, radians): finite,
    /// within the world and in free space.
    fn check_initial_pose(&self, p: [f64; 3]) -> Result<(), String> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err("localizer initial_pose must be finite".to_string());
        }
        check_in_world(self.world, self.world_spec, p, "localizer initial_pose")?;
        let d = self.world.geometry.signed_distance(DVec2::new(p[0], p[1]));
        if d <= 0.0 {
            return Err(format!(
                "localizer initial_pose ({}, {}, {}) is inside a wall or obstacle of \
                 world `{}`; choose a pose in free space",
                compact(p[0]),
                compact(p[1]),
                compact(p[2]),
                self.world_spec
            ));
        }
        Ok(())
    }

    /// `robot.start` (default: the world's start pose).
    fn robot_start(&self, robot: &RobotSpec) -> Result<Pose2, ScenarioError> {
        match &robot.start {
            Some(s) => {
                let [x, y, yaw] = *s.get_ref();
                if let Err(m) =
                    check_in_world(self.world, self.world_spec, [x, y, yaw], "robot start")
                {
                    return self.cx.err(Some(s.span()), m);
                }
                Ok(Pose2 { x, y, yaw })
            }
            None => Ok(self.world.start),
        }
    }

    /// `robot.route` or `robot.waypoints`: the route, and the span of the
    /// key that gave it.
    fn robot_route(
        &self,
        robot: &RobotSpec,
    ) -> Result<(Route, Option<std::ops::Range<usize>>), ScenarioError> {
        let cx = &self.cx;
        match (&robot.route, &robot.waypoints) {
            (Some(r), Some(w)) => cx.err(
                Some(r.span().start.min(w.span().start)..r.span().end),
                "give either robot.route or robot.waypoints, not both",
            ),
            (Some(r), None) => {
                let name = r.get_ref();
                let from_file = !(self.world.routes.contains_key(name) || name == "mapping");
                let resolved = if from_file {
                    let p = self.dir.join(name);
                    Route::resolve(self.world, &p.to_string_lossy())
                } else {
                    Route::resolve(self.world, name)
                };
                match resolved {
                    Ok(rt) => {
                        if from_file
                            && let Err(m) = check_points_in_world(
                                self.world,
                                self.world_spec,
                                &rt.waypoints,
                                &format!("waypoint of route file {}", rt.name),
                            )
                        {
                            return cx.err(Some(r.span()), m);
                        }
                        Ok((rt, Some(r.span())))
                    }
                    Err(e) => cx.err(Some(r.span()), e.to_string()),
                }
            }
            (None, Some(w)) => {
                let pts: Vec<DVec2> = w.get_ref().iter().map(|p| DVec2::new(p[0], p[1])).collect();
                if let Err(m) =
                    check_points_in_world(self.world, self.world_spec, &pts, "robot waypoint")
                {
                    return cx.err(Some(w.span()), m);
                }
                match Route::new("waypoints", pts, robot.looped) {
                    Ok(rt) => Ok((rt, Some(w.span()))),
                    Err(e) => cx.err(Some(w.span()), e.to_string()),
                }
            }
            (None, None) => cx.err(
                None,
                "[robot] needs a route (a world route name, `mapping`, or a route file) or waypoints = [[x, y], ...]",
            ),
        }
    }

    /// Checks a time of an event (`what`, seconds from the start): finite,
    /// >= 0 and before the end of the run.
    fn check_event_time(
        &self,
        at: f64,
        span: std::ops::Range<usize>,
        what: &str,
    ) -> Result<(), ScenarioError> {
        if !at.is_finite() || at < 0.0 {
            return self.cx.err(
                Some(span),
                format!("{what} must be a time >= 0 seconds, got {}", compact(at)),
            );
        }
        if at >= self.duration_s {
            return self.cx.err(
                Some(span),
                format!(
                    "{what} = {} s is after the end of the run (duration_s = {} s)",
                    compact(at),
                    compact(self.duration_s)
                ),
            );
        }
        Ok(())
    }

    /// `[[person]]`: people walking their paths, added to `world.people`
    /// and returned.
    fn people(
        &self,
        entries: &[Spanned<PersonSpec>],
        world: &mut World,
    ) -> Result<Vec<Person>, ScenarioError> {
        let mut people = Vec::new();
        for p in entries {
            let ps = p.get_ref();
            let span = p.span();
            self.check_event_time(ps.at_s, span.clone(), "person at_s")?;
            let path = ps.path.get_ref();
            if path.is_empty() || !path.iter().all(|q| finite_point(*q)) {
                return self.cx.err(
                    Some(ps.path.span()),
                    "person path needs at least one finite point [x, y]",
                );
            }
            let pts: Vec<DVec2> = path.iter().map(|q| DVec2::new(q[0], q[1])).collect();
            if let Err(m) =
                check_points_in_world(self.world, self.world_spec, &pts, "person path point")
            {
                return self.cx.err(Some(ps.path.span()), m);
            }
            if !(ps.speed.is_finite()
                && ps.speed >= 0.0
                && ps.radius.is_finite()
                && ps.radius > 0.0)
            {
                return self.cx.err(
                    Some(span),
                    "person speed must be >= 0 and radius > 0 (metres, m/s)",
                );
            }
            let person = Person {
                radius: ps.radius,
                path: path.iter().map(|q| DVec2::new(q[0], q[1])).collect(),
                speed: ps.speed,
                start_time: ps.at_s,
                looped: ps.looped,
            };
            world.people.push(person.clone());
            people.push(person);
        }
        Ok(people)
    }

    /// `[[door]]`: doors that close, added to `world.people` as rows of
    /// discs and returned.
    fn doors(
        &self,
        entries: &[Spanned<DoorSpec>],
        world: &mut World,
    ) -> Result<Vec<Door>, ScenarioError> {
        let mut doors = Vec::new();
        for d in entries {
            let ds = d.get_ref();
            self.check_event_time(*ds.at_s.get_ref(), ds.at_s.span(), "door at_s")?;
            let (a, b) = (
                DVec2::new(ds.from[0], ds.from[1]),
                DVec2::new(ds.to[0], ds.to[1]),
            );
            let len = a.distance(b);
            if !finite_point(ds.from)
                || !finite_point(ds.to)
                || len.is_nan()
                || len <= 0.0
                || len > 20.0
            {
                return self.cx.err(
                    Some(d.span()),
                    "door needs from = [x, y] and to = [x, y], 0 to 20 m apart",
                );
            }
            if let Err(m) = check_points_in_world(self.world, self.world_spec, &[a, b], "door end")
            {
                return self.cx.err(Some(d.span()), m);
            }
            doors.push(Door {
                at_s: *ds.at_s.get_ref(),
                from: a,
                to: b,
            });
            let n = (len / (1.5 * DOOR_DISC_RADIUS)).ceil() as usize;
            for k in 0..=n {
                world.people.push(Person {
                    radius: DOOR_DISC_RADIUS,
                    path: vec![a.lerp(b, k as f64 / n as f64)],
                    speed: 0.0,
                    start_time: *ds.at_s.get_ref(),
                    looped: false,
                });
            }
        }
        Ok(doors)
    }

    /// Builds the simulation once, so that the start pose and the route are
    /// known to be drivable; the kidnap checks teleport it. A start in a wall
    /// is reported at `start_span`, other failures at `route_span`.
    fn probe_simulation(
        &self,
        world: &World,
        route: &Route,
        (lidar, odometry): (&LidarConfig, &OdometryConfig),
        start_span: Option<std::ops::Range<usize>>,
        route_span: Option<std::ops::Range<usize>>,
    ) -> Result<Simulation, ScenarioError> {
        let probe_cfg = SimConfig {
            lidar: lidar.clone(),
            odometry: odometry.clone(),
            duration_s: self.duration_s.min(1.0),
            ..SimConfig::default()
        };
        match Simulation::new(world, route.clone(), probe_cfg) {
            Ok(s) => Ok(s),
            Err(sim::SimError::PoseInWall { x, y, yaw }) => self.cx.err(
                start_span,
                format!(
                    "start pose ({x}, {y}, {yaw}) puts the robot inside a wall or obstacle of world `{}`; choose a pose in free space",
                    self.world_spec
                ),
            ),
            Err(e) => self.cx.err(route_span, e.to_string()),
        }
    }

    /// `[[kidnap]]`, sorted by time. `world` is the world with people and
    /// doors; `probe` is teleported to each target to check it.
    fn kidnaps(
        &self,
        entries: &[Spanned<KidnapSpec>],
        world: &World,
        probe: &mut Simulation,
    ) -> Result<Vec<Kidnap>, ScenarioError> {
        let mut kidnaps = Vec::new();
        for k in entries {
            let ks = k.get_ref();
            self.check_event_time(*ks.at_s.get_ref(), ks.at_s.span(), "kidnap at_s")?;
            let to = self.kidnap_target(&ks.to, probe)?;
            let route_after = match &ks.route_after {
                None => None,
                Some(r) => Some(self.kidnap_route_after(r, to, world)?),
            };
            kidnaps.push(Kidnap {
                at_s: *ks.at_s.get_ref(),
                to,
                route_after,
            });
        }
        kidnaps.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        Ok(kidnaps)
    }

    /// A kidnap's `to`: `"random"`, `"look-alike"` or a pose in the world and in free space.
    fn kidnap_target(
        &self,
        to: &Spanned<TargetSpec>,
        probe: &mut Simulation,
    ) -> Result<KidnapTarget, ScenarioError> {
        match to.get_ref() {
            TargetSpec::Word(w) if w == "random" => Ok(KidnapTarget::Random),
            TargetSpec::Word(w) if w == "look-alike" => Ok(KidnapTarget::LookAlike),
            TargetSpec::Word(w) => self.cx.err(
                Some(to.span()),
                format!("kidnap to must be [x, y, yaw], \"random\" or \"look-alike\", got \"{w}\""),
            ),
            TargetSpec::Pose([x, y, yaw]) => {
                if let Err(m) =
                    check_in_world(self.world, self.world_spec, [*x, *y, *yaw], "kidnap target")
                {
                    return self.cx.err(Some(to.span()), m);
                }
                let pose = Pose2 {
                    x: *x,
                    y: *y,
                    yaw: *yaw,
                };
                if probe.teleport(pose).is_err() {
                    return self.cx.err(
                        Some(to.span()),
                        format!(
                            "kidnap target ({x}, {y}, {yaw}) puts the robot inside a wall or obstacle of world `{}`; choose a pose in free space",
                            self.world_spec
                        ),
                    );
                }
                Ok(KidnapTarget::Pose(pose))
            }
        }
    }

    /// A kidnap's `route_after`: waypoints in the world, drivable from the
    /// kidnap target in `world` (with people and doors).
    fn kidnap_route_after(
        &self,
        r: &Spanned<Vec<[f64; 2]>>,
        to: KidnapTarget,
        world: &World,
    ) -> Result<Route, ScenarioError> {
        let clearance = sim::RobotConfig::default().route_clearance;
        let pts: Vec<DVec2> = r.get_ref().iter().map(|p| DVec2::new(p[0], p[1])).collect();
        if let Err(m) = check_points_in_world(
            self.world,
            self.world_spec,
            &pts,
            "kidnap route_after point",
        ) {
            return self.cx.err(Some(r.span()), m);
        }
        let rt = match Route::new("route_after", pts, false) {
            Ok(rt) => rt,
            Err(e) => return self.cx.err(Some(r.span()), e.to_string()),
        };
        if let Err(e) = rt.validate(world, clearance) {
            return self.cx.err(Some(r.span()), e.to_string());
        }
        if let KidnapTarget::Pose(p) = to
            && !world.segment_clear(p.position(), rt.waypoints[0], clearance)
        {
            return self.cx.err(
                Some(r.span()),
                "route_after: the leg from the kidnap target to its first waypoint goes through a wall",
            );
        }
        Ok(rt)
    }

    /// `random_kidnap_per_m` (default 0: none).
    fn random_kidnap_per_m(&self, value: Option<&Spanned<f64>>) -> Result<f64, ScenarioError> {
        match value {
            None => Ok(0.0),
            Some(r) if r.get_ref().is_finite() && *r.get_ref() >= 0.0 => Ok(*r.get_ref()),
            Some(r) => self.cx.err(
                Some(r.span()),
                "random_kidnap_per_m must be a probability per metre >= 0",
            ),
        }
    }

    /// An interval `from_s .. to_s` of `what` (seconds from the start)
    /// within the run.
    fn interval(
        &self,
        f: &Spanned<f64>,
        t: &Spanned<f64>,
        what: &str,
    ) -> Result<(f64, f64), ScenarioError> {
        self.check_event_time(*f.get_ref(), f.span(), &format!("{what} from_s"))?;
        let (a, b) = (*f.get_ref(), *t.get_ref());
        if !(b.is_finite() && b > a) {
            return self.cx.err(
                Some(t.span()),
                format!(
                    "{what} to_s ({}) must be after from_s ({})",
                    compact(b),
                    compact(a)
                ),
            );
        }
        if b > self.duration_s {
            return self.cx.err(
                Some(t.span()),
                format!(
                    "{what} to_s = {} s is after the end of the run (duration_s = {} s)",
                    compact(b),
                    compact(self.duration_s)
                ),
            );
        }
        Ok((a, b))
    }

    /// `[[blackout]]`: LiDAR blackouts `[from, to)`, seconds.
    fn blackouts(
        &self,
        entries: &[Spanned<IntervalSpec>],
    ) -> Result<Vec<(f64, f64)>, ScenarioError> {
        entries
            .iter()
            .map(|b| self.interval(&b.get_ref().from_s, &b.get_ref().to_s, "blackout"))
            .collect()
    }

    /// `[[slip]]`: extra odometry slip over intervals.
    fn slips(&self, entries: &[Spanned<SlipSpec>]) -> Result<Vec<Slip>, ScenarioError> {
        let mut slips = Vec::new();
        for s in entries {
            let ss = s.get_ref();
            let (from_s, to_s) = self.interval(&ss.from_s, &ss.to_s, "slip")?;
            let factor = *ss.factor.get_ref();
            if !(factor.is_finite() && factor >= 0.0) {
                return self.cx.err(
                    Some(ss.factor.span()),
                    format!("slip factor must be >= 0, got {factor}"),
                );
            }
            slips.push(Slip {
                from_s,
                to_s,
                factor,
            });
        }
        Ok(slips)
    }

    /// `[expect]`: bounds >= 0, a success rate in [0, 1] with frames to
    /// score (the run lasts past the success window's start), and
    /// `recover_within_s` only when the scenario `has_kidnaps` (scripted or
    /// random).
    fn expectations(&self, e: &Expectations, has_kidnaps: bool) -> Result<(), ScenarioError> {
        let text = self.cx.text;
        for (name, v) in [
            ("converge_within_s", e.converge_within_s),
            ("ate_cm_max", e.ate_cm_max),
            ("yaw_deg_max", e.yaw_deg_max),
            ("recover_within_s", e.recover_within_s),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return self.cx.err(
                    key_span(text, name),
                    format!("expect.{name} must be >= 0, got {v}"),
                );
            }
        }
        if let Some(r) = e.success_rate_min
            && !(0.0..=1.0).contains(&r)
        {
            return self.cx.err(
                key_span(text, "success_rate_min"),
                format!("expect.success_rate_min is a fraction in [0, 1], got {r}"),
            );
        }
        let after = crate::metrics::success_after_s(e.converge_within_s);
        if e.success_rate_min.is_some_and(|r| r > 0.0) && after >= self.duration_s {
            return self.cx.err(
                key_span(text, "success_rate_min"),
                format!(
                    "expect.success_rate_min scores the frames after {} s (20 s, or \
                     converge_within_s when longer), but the run ends at duration_s = {} s",
                    compact(after),
                    compact(self.duration_s)
                ),
            );
        }
        if e.recover_within_s.is_some() && !has_kidnaps {
            return self.cx.err(
                key_span(text, "recover_within_s"),
                "expect.recover_within_s needs at least one [[kidnap]]",
            );
        }
        Ok(())
    }

    /// `[mapping]`: a model file, or a mapping run (default: the world's
    /// `mapping` route for 600 s with seed 0 and default training).
    fn mapping(
        &self,
        section: Option<&Spanned<MappingSpec>>,
    ) -> Result<MappingSource, ScenarioError> {
        let Some(m) = section else {
            return Ok(MappingSource::Run {
                route: match Route::resolve(self.world, "mapping") {
                    Ok(r) => r,
                    Err(e) => return self.cx.err(None, e.to_string()),
                },
                duration_s: 600.0,
                seed: 0,
                train: Box::default(),
            });
        };
        let ms = m.get_ref();
        let Some(model) = &ms.model else {
            return self.mapping_run(ms, m.span());
        };
        if ms.route.is_some() || ms.train.is_some() || ms.duration_s.is_some() {
            return self.cx.err(
                Some(model.span()),
                "[mapping] takes either model = \"file\" or a mapping run (route, duration_s, seed, [mapping.train]), not both",
            );
        }
        let p = self.dir.join(model.get_ref());
        if !p.is_file() {
            return self.cx.err(
                Some(model.span()),
                format!("model file {} does not exist", p.display()),
            );
        }
        Ok(MappingSource::Model(p))
    }

    /// A `[mapping]` run: route, duration_s, seed and `[mapping.train]`;
    /// `span` is the section's.
    fn mapping_run(
        &self,
        ms: &MappingSpec,
        span: std::ops::Range<usize>,
    ) -> Result<MappingSource, ScenarioError> {
        let route = match &ms.route {
            None => Route::resolve(self.world, "mapping"),
            Some(r) => Route::resolve(self.world, r.get_ref()),
        };
        let route = match route {
            Ok(r) => r,
            Err(e) => {
                return self.cx.err(
                    ms.route.as_ref().map(|r| r.span()).or(Some(span)),
                    e.to_string(),
                );
            }
        };
        if let Some(r) = &ms.route
            && !(self.world.routes.contains_key(r.get_ref()) || r.get_ref() == "mapping")
            && let Err(msg) = check_points_in_world(
                self.world,
                self.world_spec,
                &route.waypoints,
                &format!("waypoint of mapping route file {}", route.name),
            )
        {
            return self.cx.err(Some(r.span()), msg);
        }
        let d = ms.duration_s.as_ref().map_or(600.0, |d| *d.get_ref());
        if let Err(m) = check_duration("mapping duration_s", d) {
            return self.cx.err(ms.duration_s.as_ref().map(|d| d.span()), m);
        }
        let train = ms
            .train
            .as_ref()
            .map(|t| t.get_ref().clone())
            .unwrap_or_default();
        if train.iterations == 0 {
            return self.cx.err(
                ms.train.as_ref().map(|t| t.span()),
                "mapping.train iterations must be at least 1",
            );
        }
        Ok(MappingSource::Run {
            route,
            duration_s: d,
            seed: ms.seed.unwrap_or(0),
            train: Box::new(train),
        })
    }

    /// `name` (default `default_name`): non-empty, no path separators.
    fn name(&self, name: Option<&str>, default_name: &str) -> Result<String, ScenarioError> {
        let name = name.unwrap_or(default_name).to_string();
        if name.is_empty() || name.contains(['/', '\\']) {
            return self.cx.err(
                key_span(self.cx.text, "name"),
                "name must be non-empty and contain no path separators",
            );
        }
        Ok(name)
    }
}

/// Checks a simulated duration (seconds): finite, > 0 and at most
/// [`MAX_DURATION_S`]. The message names `what` and prints the value
/// compactly.
pub fn check_duration(what: &str, d: f64) -> Result<(), String> {
    if !(d.is_finite() && d > 0.0) {
        return Err(format!(
            "{what} must be a positive number of seconds, got {}",
            compact(d)
        ));
    }
    if d > MAX_DURATION_S {
        return Err(format!(
            "{what} = {} s is longer than the maximum of {} s (about 11.6 days of simulated time)",
            compact(d),
            compact(MAX_DURATION_S)
        ));
    }
    Ok(())
}

/// Checks that a pose `[x, y, yaw]` lies within the bounds of the world's
/// solids (a robot put outside them drives in empty space).
fn check_in_world(world: &World, name: &str, p: [f64; 3], what: &str) -> Result<(), String> {
    let (lo, hi) = world.geometry.bounds();
    let inside = p[0] >= lo.x && p[0] <= hi.x && p[1] >= lo.y && p[1] <= hi.y;
    if inside {
        return Ok(());
    }
    Err(format!(
        "{what} ({}, {}, {}) is outside world `{name}`, whose walls and obstacles span \
         ({}, {}) .. ({}, {}) m; choose a pose inside the building",
        compact(p[0]),
        compact(p[1]),
        compact(p[2]),
        compact(lo.x),
        compact(lo.y),
        compact(hi.x),
        compact(hi.y)
    ))
}

/// Checks that every point (metres, `map` frame) lies within the bounds of
/// the world's solids; the error names the first one outside (`what` and
/// its 1-based number). Non-finite points are left to the caller's own
/// check.
fn check_points_in_world(
    world: &World,
    name: &str,
    pts: &[DVec2],
    what: &str,
) -> Result<(), String> {
    let (lo, hi) = world.geometry.bounds();
    for (i, p) in pts.iter().enumerate() {
        let inside = p.x >= lo.x && p.x <= hi.x && p.y >= lo.y && p.y <= hi.y;
        if !inside && p.is_finite() {
            return Err(format!(
                "{what} {} ({}, {}) is outside world `{name}`, whose walls and obstacles span \
                 ({}, {}) .. ({}, {}) m; choose points inside the building",
                i + 1,
                compact(p.x),
                compact(p.y),
                compact(lo.x),
                compact(lo.y),
                compact(hi.x),
                compact(hi.y)
            ));
        }
    }
    Ok(())
}

/// Span of the first line that assigns `key` (`key =` at the start of a
/// line), for errors about values deserialized without spans.
fn key_span(text: &str, key: &str) -> Option<std::ops::Range<usize>> {
    let mut offset = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        if let Some(rest) = t.strip_prefix(key)
            && rest.trim_start().starts_with('=')
        {
            return Some(offset..offset + line.len());
        }
        offset += line.len();
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
world = "box_room"
duration_s = 20.0
seeds = 2

[mapping]
duration_s = 30.0
[mapping.train]
iterations = 10

[robot]
route = "square"

[localizer]
particles = 500
tracking_particles = 100

[[kidnap]]
at_s = 10.0
to = [4.0, 2.0, 1.0]

[[kidnap]]
at_s = 12.0
to = "random"

[expect]
converge_within_s = 8.0
recover_within_s = 10.0
"#;

    fn parse_str(s: &str) -> Result<Scenario, ScenarioError> {
        parse(s, "t.toml", Path::new("."), "t")
    }

    #[test]
    fn a_good_file_parses() {
        let s = parse_str(GOOD).unwrap();
        assert_eq!(s.name, "t");
        assert_eq!(s.seeds, vec![0, 1]);
        assert_eq!(s.kidnaps.len(), 2);
        assert_eq!(s.kidnaps[1].to, KidnapTarget::Random);
        assert_eq!(s.localizer.particles, 500);
        let s = parse_str(&GOOD.replace("\"random\"", "\"look-alike\"")).unwrap();
        assert_eq!(s.kidnaps[1].to, KidnapTarget::LookAlike);
        assert!(
            matches!(s.mapping, MappingSource::Run { duration_s, ref train, .. } if duration_s == 30.0 && train.iterations == 10)
        );
    }

    #[test]
    fn a_relative_world_path_is_taken_from_the_scenario_directory() {
        let dir = tempfile::tempdir().unwrap();
        let world = include_str!("../../worlds/box_room.toml");
        std::fs::create_dir(dir.path().join("w")).unwrap();
        std::fs::write(dir.path().join("w/room.toml"), world).unwrap();
        let text = GOOD.replace("world = \"box_room\"", "world = \"w/room.toml\"");
        let s = parse(&text, "t.toml", dir.path(), "t").unwrap();
        assert_eq!(
            s.world_spec,
            dir.path().join("w/room.toml").display().to_string()
        );
        // Not beside the scenario: the working directory's (here: none).
        let e = parse(&text, "t.toml", Path::new("."), "t").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        // A built-in name stays a name.
        assert_eq!(parse_str(GOOD).unwrap().world_spec, "box_room");
    }

    /// Replaces `from` in GOOD and returns the error.
    fn bad(from: &str, to: &str) -> ScenarioError {
        assert!(GOOD.contains(from), "{from}");
        parse_str(&GOOD.replace(from, to)).unwrap_err()
    }

    fn line_containing(text: &str, needle: &str) -> usize {
        text.lines().position(|l| l.contains(needle)).unwrap() + 1
    }

    #[test]
    fn errors_name_the_line() {
        let e = bad("world = \"box_room\"", "world = \"no_such_world\"");
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.to_string().contains("unknown world"), "{e}");

        let e = bad("seeds = 2", "seeds = 2\ncolour = 3");
        assert_eq!(e.line, Some(5), "{e}");
        assert!(e.to_string().contains("colour"), "{e}");

        let txt = GOOD.replace("to = [4.0, 2.0, 1.0]", "to = [0.0, 2.0, 1.0]");
        let e = parse_str(&txt).unwrap_err();
        assert_eq!(e.line, Some(line_containing(&txt, "to = [0.0")), "{e}");
        assert!(e.message.contains("inside a wall"), "{e}");

        let txt = GOOD.replace("at_s = 12.0", "at_s = 25.0");
        let e = parse_str(&txt).unwrap_err();
        assert_eq!(e.line, Some(line_containing(&txt, "at_s = 25.0")), "{e}");
        assert!(e.message.contains("after the end"), "{e}");

        let e = bad("duration_s = 20.0", "duration_s = -1.0");
        assert_eq!(e.line, Some(3));
        let e = bad(
            "route = \"square\"",
            "route = \"square\"\nstart = [0.02, 2.0, 0.0]",
        );
        assert!(e.message.contains("inside a wall"), "{e}");
        assert_eq!(
            e.line,
            Some(line_containing(
                &GOOD.replace(
                    "route = \"square\"",
                    "route = \"square\"\nstart = [0.02, 2.0, 0.0]"
                ),
                "start = [0.02"
            ))
        );
        let e = bad("recover_within_s = 10.0", "recover_within_s = -3.0");
        assert!(e.message.contains("recover_within_s"), "{e}");
        assert!(e.line.is_some());
        // A success rate needs frames after the window's start: 20 s, or
        // converge_within_s when longer.
        let rate = "recover_within_s = 10.0\nsuccess_rate_min = 0.8";
        let e = bad("recover_within_s = 10.0", rate);
        assert!(e.message.contains("after 20 s"), "{e}");
        assert_eq!(
            e.line,
            Some(line_containing(
                &GOOD.replace("recover_within_s = 10.0", rate),
                "success_rate_min"
            ))
        );
        let longer = GOOD
            .replace("recover_within_s = 10.0", rate)
            .replace("duration_s = 20.0", "duration_s = 25.0");
        parse_str(&longer).unwrap();
        let e = parse_str(&longer.replace("converge_within_s = 8.0", "converge_within_s = 25.0"))
            .unwrap_err();
        assert!(e.message.contains("after 25 s"), "{e}");
        let e = bad("to = \"random\"", "to = \"anywhere\"");
        assert!(e.message.contains("random"), "{e}");
        assert!(e.to_string().starts_with("t.toml:"), "{e}");
    }

    #[test]
    fn doors_and_people_become_dynamic_obstacles() {
        let txt = format!(
            "{GOOD}\n[[door]]\nat_s = 5.0\nfrom = [3.0, 0.0]\nto = [3.0, 0.9]\n[[person]]\npath = [[1.0, 1.0], [5.0, 1.0]]\nat_s = 2.0\n"
        );
        let s = parse_str(&txt).unwrap();
        let base = s.static_world.people.len();
        let added = &s.world.people[base..];
        let (person, door) = added.split_at(1);
        // The panel: discs from (3, 0) to (3, 0.9), gaps no wider than 1.5 radii.
        assert!(door.len() >= 21, "{}", door.len());
        let at = |p: &Person| p.position_at(6.0).unwrap();
        assert_eq!(at(&door[0]), DVec2::new(3.0, 0.0));
        assert!(at(door.last().unwrap()).distance(DVec2::new(3.0, 0.9)) < 1e-12);
        for w in door.windows(2) {
            assert!(at(&w[0]).distance(at(&w[1])) <= 1.5 * DOOR_DISC_RADIUS + 1e-12);
        }
        assert_eq!(door[0].position_at(4.9), None);
        assert!(door[0].position_at(5.1).is_some());
        assert_eq!(person[0].start_time, 2.0);
        assert_eq!(person[0].position_at(3.0), Some(DVec2::new(2.0, 1.0)));
        // Both are also kept as entries of their own (for the events topic).
        assert_eq!(s.people, vec![person[0].clone()]);
        assert_eq!(
            s.doors,
            vec![Door {
                at_s: 5.0,
                from: DVec2::new(3.0, 0.0),
                to: DVec2::new(3.0, 0.9)
            }]
        );
    }

    #[test]
    fn waypoints_far_outside_the_world_are_rejected_at_once_on_their_line() {
        let started = std::time::Instant::now();
        for far in [
            "[3.4028235e38, 1.1]",
            "[12.0e30, 8.5]",
            "[18446744073709551615, 2.6]",
            "[2e9, 1.0]",
            "[1.0, -2147483648]",
        ] {
            let key = format!("waypoints = [[1.0, 1.0], {far}]");
            let e = bad("route = \"square\"", &key);
            assert!(e.message.contains("robot waypoint 2"), "{e}");
            assert!(e.message.contains("outside world `box_room`"), "{e}");
            assert_eq!(e.line, Some(line_containing(GOOD, "route = \"square\"")));
            let e = bad(
                "to = [4.0, 2.0, 1.0]",
                &format!("to = [4.0, 2.0, 1.0]\nroute_after = [{far}]"),
            );
            assert!(e.message.contains("kidnap route_after point 1"), "{e}");
            let e = parse_str(&format!("{GOOD}\n[[person]]\npath = [[1.0, 1.0], {far}]\n"))
                .unwrap_err();
            assert!(e.message.contains("person path point 2"), "{e}");
        }
        let e = parse_str(&format!(
            "{GOOD}\n[[door]]\nat_s = 1.0\nfrom = [2e9, 1.0]\nto = [2e9, 2.0]\n"
        ))
        .unwrap_err();
        assert!(e.message.contains("door end 1"), "{e}");
        assert!(
            started.elapsed().as_secs_f64() < 5.0,
            "{:?}",
            started.elapsed()
        );
    }

    #[test]
    fn a_route_file_with_a_far_waypoint_is_rejected_naming_the_file() {
        let dir = std::env::temp_dir().join(format!("enmbench-spec-route-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let text = GOOD.replace("route = \"square\"", "route = \"far.toml\"");
        let mut errors = Vec::new();
        for far in ["[2e5, 8.5]", "[12.0e30, 8.5]"] {
            let route = format!("waypoints = [[1.0, 1.0], {far}]\n");
            std::fs::write(dir.join("far.toml"), route).unwrap();
            errors.push(parse(&text, "t.toml", &dir, "t").unwrap_err());
        }
        std::fs::remove_dir_all(&dir).ok();
        for e in &errors {
            assert!(e.message.contains("far.toml"), "{e}");
            assert_eq!(e.line, Some(line_containing(&text, "far.toml")), "{e}");
        }
        assert!(
            errors[0].message.contains("outside world `box_room`"),
            "{}",
            errors[0]
        );
        assert!(
            errors[1].message.contains("MAX_COORDINATE"),
            "{}",
            errors[1]
        );
    }

    #[test]
    fn a_scenario_naming_a_preset_gets_it_and_its_keys_override_it() {
        use crate::localizer::Preset;
        let with = |lines: &str| {
            let text = GOOD.replace(
                "[localizer]\nparticles = 500\ntracking_particles = 100\n",
                &format!("[localizer]\n{lines}"),
            );
            assert_ne!(text, GOOD);
            parse_str(&text).unwrap().localizer
        };
        // No preset, or the bench's: today's defaults.
        assert_eq!(with(""), LocalizerConfig::default());
        assert_eq!(with("preset = \"bench\"\n"), LocalizerConfig::bench());
        // A preset alone gives exactly its settings.
        assert_eq!(with("preset = \"paper\"\n"), LocalizerConfig::paper());
        assert_eq!(
            with("preset = \"nav2_amcl\"\n"),
            LocalizerConfig::nav2_amcl()
        );
        // Keys set next to it override it, the others stay the preset's.
        let c = with(
            "preset = \"paper\"\nparticles = 500\ntracking_particles = 100\nmode_floor = true\n",
        );
        assert_eq!(
            c,
            LocalizerConfig {
                particles: 500,
                tracking_particles: 100,
                mode_floor: true,
                ..LocalizerConfig::paper()
            }
        );
        assert_eq!(c.preset, Preset::Paper);
        assert!(!c.recovery && !c.screening && c.global_tempering == 1.0);
        // A key is validated after the preset is applied.
        let text = GOOD.replace(
            "[localizer]\n",
            "[localizer]\npreset = \"paper\"\nglobal_tempering = 2.0\n",
        );
        assert!(parse_str(&text).is_err());
        // An unknown preset names the line.
        let text = GOOD.replace("[localizer]\n", "[localizer]\npreset = \"amcl\"\n");
        let e = parse_str(&text).unwrap_err();
        assert_eq!(e.line, Some(line_containing(&text, "preset")), "{e}");
    }
}
