//! World files (TOML): walls, furniture, generators, people, routes.
//!
//! A world is loaded by built-in name ([`World::builtin_names`]), from a
//! `.toml` file, or straight from a ROS `map_server` `.yaml` map. All
//! coordinates are in the `map` frame, in metres; angles in radians
//! (counter-clockwise from +x); times in seconds; speeds in m/s.
//!
//! # World file format
//!
//! ```toml
//! name = "my_world"            # optional, defaults to the file name
//! map = "floor.yaml"           # optional map_server map (relative to this
//!                              # file); its occupied cells become walls
//! start = [1.0, 2.0, 0.0]      # robot start [x, y, yaw]; optional when a
//!                              # mapping tour exists (then: its first point)
//! mapping_route = [[1, 2], [5, 2], [5, 6]]   # optional authored coverage
//!                              # tour; replaces the generators' tours
//!
//! [meta]                       # optional free-form information (any keys),
//! family = "offices"           # kept in `World::meta`, not used by the
//!                              # simulator
//!
//! [[wall]]                     # a polyline of walls
//! points = [[0, 0], [6, 0], [6, 4], [0, 4]]
//! closed = true                # default false: join the last point to the first
//! thickness = 0.1              # default 0.1 m; each segment becomes a
//!                              # rectangle extended by thickness/2 at both
//!                              # ends, so corners of 90 deg or more close
//! glass = false                # default false; see "Glass" below
//!
//! [[box]]                      # furniture: a rectangle
//! center = [3, 2]
//! size = [0.8, 0.4]            # full width and height
//! rotation = 0.3               # default 0 rad
//! glass = false                # default false
//!
//! [[circle]]                   # furniture: a disc
//! center = [1, 1]
//! radius = 0.2
//! glass = false                # default false
//!
//! [[polygon]]                  # furniture: a convex polygon (any orientation)
//! points = [[2, 2], [3, 2], [2.5, 3]]
//! glass = false                # default false
//!
//! [[office_row]]               # generator: N identical rooms on a corridor
//! origin = [0, 0]              # map position of the corridor start (default [0, 0])
//! rotation = 0.0               # default 0 rad; the corridor runs along +x
//! count = 6
//! room_size = [4.0, 4.0]       # [width along the corridor, depth], centre lines
//! door_width = 1.0             # clear opening (default 1.0 m), centred per room
//! corridor_width = 2.0         # centre lines: wall y = 0 and y = corridor_width
//! wall_thickness = 0.1         # default 0.1 m
//! sides = "left"               # "left" (+y, default), "right" (-y) or "both"
//! closed_ends = true           # default true
//!
//! [[corridor]]                 # generator: a straight corridor
//! origin = [0, 0]
//! rotation = 0.0
//! length = 40.0
//! width = 2.0                  # centre lines
//! wall_thickness = 0.1
//! pillar_spacing = 10.0        # default 0 = no pillars; pillars alternate sides
//! pillar_size = [0.3, 0.2]     # [along, across], default [0.3, 0.2] m
//! closed_ends = true
//!
//! [[person]]                   # dynamic obstacle: seen by the LiDAR, not in the map
//! radius = 0.25
//! path = [[1, 1], [5, 1]]
//! speed = 1.0                  # m/s
//! start_time = 0.0             # s, default 0
//! loop = true                  # default false; true walks the closed path forever
//!
//! [routes]                     # named waypoint routes
//! patrol = [[1, 1], [5, 1], [5, 3]]
//! ```
//!
//! # Glass
//! `glass = true` on a `[[wall]]`, `[[box]]`, `[[circle]]` or `[[polygon]]`
//! makes its solids [`SolidKind::Glass`]: walls for the robot, the routes,
//! the distance queries, renders and the `/map`, but the LiDAR sees a glass
//! surface only when the beam meets it within
//! [`crate::geometry::GLASS_MAX_INCIDENCE`] (20 degrees) of its normal;
//! other beams pass through to whatever lies behind.
//!
//! Generators add their mapping tours (corridor -> each door -> room centre
//! -> back) in file order. Worlds with neither an authored nor a generated
//! tour get an automatic coverage tour over a 0.25 m grid of free points
//! that passes within 1.5 m of every reachable one (see
//! [`generators::auto_tour`]).
//!
//! Validation: unknown keys and wrong types are errors with the file, line
//! and reason; thicknesses, sizes, radii and speeds must be > 0; polygons
//! must be convex and non-degenerate; the start must keep
//! [`START_CLEARANCE`] from solids; route and mapping-route waypoints must
//! keep [`WAYPOINT_CLEARANCE`]; people's waypoints must be outside solids.
//!
//! Limits (checked before anything is allocated from them): coordinates
//! within [`MAX_COORDINATE`] (1,000 km) and solids within twice that; the
//! world's `/map` at [`MAP_RESOLUTION`] (0.05 m) within
//! [`crate::geometry::MAX_RASTER_CELLS`] (250 million cells, about
//! 790 m x 790 m); generators within [`generators::MAX_ROOMS`] rooms and
//! [`generators::MAX_PILLARS`] pillars; imported maps within
//! [`map_import::MAX_MAP_PIXELS`] pixels and [`map_import::MAX_MAP_RECTS`]
//! rectangles; renders within [`crate::render::MAX_RENDER_PIXELS`].

use crate::generators::{self, Corridor, OfficeRow, Placement, Sides};
use crate::geometry::{Pose2, PosePosition, Shape, SolidKind, StaticGeometry};
use crate::map_import;
pub use crate::text::compact;
use crate::toml_error::{column_of, line_of};
use rapier2d::glamx::DVec2;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Minimum clearance (metres) of the start pose from every solid: half the
/// diagonal of a 0.5 m x 0.4 m robot.
pub const START_CLEARANCE: f64 = 0.33;
/// Minimum clearance (metres) of every route waypoint from every solid.
pub const WAYPOINT_CLEARANCE: f64 = 0.25;
/// Grid spacing (metres) of automatic mapping tours in worlds of up to
/// [`AUTO_TOUR_MAX_POINTS`] grid points (125 m x 125 m); larger worlds get a
/// coarser grid and a proportionally larger coverage radius.
pub const AUTO_TOUR_SPACING: f64 = 0.25;
/// Most grid points of an automatic tour: the tour's search is quadratic in
/// the worst case, and 250,000 points keep it under about a second.
pub const AUTO_TOUR_MAX_POINTS: f64 = 250_000.0;
/// Clearance (metres) kept by automatic mapping tours.
pub const AUTO_TOUR_CLEARANCE: f64 = 0.35;
/// Coverage radius (metres) of automatic tours: every reachable free grid
/// point comes within this distance of the tour's walk.
pub const AUTO_TOUR_RADIUS: f64 = 1.5;

pub use crate::limits::MAX_COORDINATE;
/// Cell size of the `/map` occupancy grid that every recording carries,
/// metres. A world must rasterize at this resolution within
/// [`crate::geometry::MAX_RASTER_CELLS`] cells (including
/// [`MAP_MARGIN`]), which is checked when it is loaded.
pub const MAP_RESOLUTION: f64 = 0.05;
/// Free border around the solids' bounds in the `/map` grid, metres.
pub const MAP_MARGIN: f64 = 0.5;
/// Error loading or validating a world.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Any other problem, described by the message.
    #[error("{0}")]
    Invalid(String),
    /// The TOML could not be parsed, has an unknown key or a wrong type.
    #[error("{file}:{line}:{column}: {message}")]
    Syntax {
        file: String,
        line: usize,
        column: usize,
        message: String,
    },
    /// A value is out of range or the world is inconsistent.
    #[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
    Validation {
        file: String,
        line: Option<usize>,
        message: String,
    },
    /// Neither a built-in world nor an existing file.
    #[error(
        "unknown world `{name}`: built-in worlds are {available}; or pass the path of a .toml world file or a map_server .yaml map"
    )]
    UnknownWorld { name: String, available: String },
    /// A file could not be read. The message includes the reason (it is not
    /// kept as a separate source, so that chains print it once).
    #[error("cannot read `{path}`: {reason}")]
    Io { path: String, reason: String },
    /// The PNG could not be rendered or written.
    #[error("cannot render `{path}`: {message}")]
    Render { path: String, message: String },
}

/// A person (dynamic obstacle) walking a path at constant speed.
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    /// Body radius, metres.
    pub radius: f64,
    /// Waypoints, `map` frame, metres.
    pub path: Vec<DVec2>,
    /// Walking speed, m/s.
    pub speed: f64,
    /// Time the person appears at `path[0]`, seconds.
    pub start_time: f64,
    /// Walk the closed path (last point back to the first) forever instead
    /// of leaving at its end.
    pub looped: bool,
}

impl Person {
    /// Position (metres, `map` frame) at time `t` (seconds), or `None` when
    /// not present: before `start_time`, or after the end of a non-looped
    /// path. A single-point path is a person standing there from
    /// `start_time` on.
    pub fn position_at(&self, t: f64) -> Option<DVec2> {
        if t.is_nan() || t < self.start_time || self.path.is_empty() {
            return None;
        }
        let n = self.path.len();
        let legs = if self.looped { n } else { n - 1 };
        let total: f64 = (0..legs)
            .map(|i| (self.path[(i + 1) % n] - self.path[i]).length())
            .sum();
        if legs == 0 || total <= 0.0 {
            return Some(self.path[0]);
        }
        let mut s = (t - self.start_time) * self.speed;
        if self.looped {
            s -= (s / total).floor() * total;
        } else if s > total {
            return None;
        }
        for i in 0..legs {
            let a = self.path[i];
            let b = self.path[(i + 1) % n];
            let l = (b - a).length();
            if s <= l {
                return Some(if l > 0.0 { a + (b - a) * (s / l) } else { a });
            }
            s -= l;
        }
        Some(if self.looped {
            self.path[0]
        } else {
            self.path[n - 1]
        })
    }
}

/// A loaded world.
#[derive(Clone, Debug)]
pub struct World {
    pub name: String,
    /// Static solids: walls, furniture, imported map cells.
    pub geometry: StaticGeometry,
    /// Dynamic obstacles: seen by the LiDAR, not in the map.
    pub people: Vec<Person>,
    /// Named waypoint routes from the world file (`map` frame, metres).
    pub routes: BTreeMap<String, Vec<DVec2>>,
    /// Default robot start pose (`map` frame).
    pub start: Pose2,
    /// Coverage tour visiting every room (authored, generated or automatic).
    pub mapping_route: Vec<DVec2>,
    /// The file's `[meta]` table: free-form information about the world
    /// (e.g. a generator's family, parameters and measured ambiguity). The
    /// simulator does not use it.
    pub meta: toml::Table,
}

// ---------------------------------------------------------------------------
// Built-in worlds (embedded so they load from any working directory).

const BUILTIN: &[(&str, &str)] = &[
    ("box_room", include_str!("../../worlds/box_room.toml")),
    (
        "similar_offices",
        include_str!("../../worlds/similar_offices.toml"),
    ),
    (
        "long_corridor",
        include_str!("../../worlds/long_corridor.toml"),
    ),
    ("inhouse", include_str!("../../worlds/inhouse.toml")),
    ("ros_map", include_str!("../../worlds/ros_map.toml")),
];

/// Files referenced by built-in worlds (maps and their images).
const BUILTIN_FILES: &[(&str, &[u8])] = &[
    ("ros_map.yaml", include_bytes!("../../worlds/ros_map.yaml")),
    ("ros_map.pgm", include_bytes!("../../worlds/ros_map.pgm")),
];

const BUILTIN_NAMES: &[&str] = &[
    "box_room",
    "similar_offices",
    "long_corridor",
    "inhouse",
    "ros_map",
];

/// Where files referenced by a world (maps, images) come from.
enum Source {
    /// Relative to this directory on disk.
    Dir(PathBuf),
    /// From the embedded built-in files.
    Builtin,
}

impl Source {
    /// Reads `rel` with at most `limit` bytes from disk (regular files only,
    /// see [`map_import::read_bounded`]); also returns where files it
    /// references come from.
    fn read(&self, rel: &str, limit: u64) -> Result<(Vec<u8>, Source), String> {
        match self {
            Source::Builtin => BUILTIN_FILES
                .iter()
                .find(|(n, _)| *n == rel)
                .map(|(_, b)| (b.to_vec(), Source::Builtin))
                .ok_or_else(|| format!("built-in file `{rel}` does not exist")),
            Source::Dir(dir) => {
                let p = dir.join(rel);
                let bytes = map_import::read_bounded(&p, limit)?;
                let parent = p.parent().map(Path::to_path_buf).unwrap_or_default();
                Ok((bytes, Source::Dir(parent)))
            }
        }
    }
}

// ---------------------------------------------------------------------------
// File format (serde).

type P2 = [f64; 2];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldSpec {
    name: Option<String>,
    map: Option<Spanned<String>>,
    start: Option<Spanned<[f64; 3]>>,
    mapping_route: Option<Spanned<Vec<P2>>>,
    #[serde(default)]
    wall: Vec<Spanned<WallSpec>>,
    #[serde(default, rename = "box")]
    boxes: Vec<Spanned<BoxSpec>>,
    #[serde(default)]
    circle: Vec<Spanned<CircleSpec>>,
    #[serde(default)]
    polygon: Vec<Spanned<PolygonSpec>>,
    #[serde(default)]
    office_row: Vec<Spanned<OfficeRowSpec>>,
    #[serde(default)]
    corridor: Vec<Spanned<CorridorSpec>>,
    #[serde(default)]
    person: Vec<Spanned<PersonSpec>>,
    #[serde(default)]
    routes: BTreeMap<String, Spanned<Vec<P2>>>,
    #[serde(default)]
    meta: toml::Table,
}

fn default_thickness() -> f64 {
    0.1
}
fn default_door() -> f64 {
    1.0
}
fn default_true() -> bool {
    true
}
fn default_pillar() -> P2 {
    [0.3, 0.2]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WallSpec {
    points: Vec<P2>,
    #[serde(default)]
    closed: bool,
    #[serde(default = "default_thickness")]
    thickness: f64,
    #[serde(default)]
    glass: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BoxSpec {
    center: P2,
    size: P2,
    #[serde(default)]
    rotation: f64,
    #[serde(default)]
    glass: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CircleSpec {
    center: P2,
    radius: f64,
    #[serde(default)]
    glass: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PolygonSpec {
    points: Vec<P2>,
    #[serde(default)]
    glass: bool,
}

/// The kind of a solid of the world file: [`SolidKind::Glass`] when it is
/// marked `glass = true`, else `opaque`.
fn kind_of(glass: bool, opaque: SolidKind) -> SolidKind {
    if glass { SolidKind::Glass } else { opaque }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct OfficeRowSpec {
    #[serde(default)]
    origin: P2,
    #[serde(default)]
    rotation: f64,
    count: usize,
    room_size: P2,
    #[serde(default = "default_door")]
    door_width: f64,
    corridor_width: f64,
    #[serde(default = "default_thickness")]
    wall_thickness: f64,
    #[serde(default)]
    sides: SidesSpec,
    #[serde(default = "default_true")]
    closed_ends: bool,
}

#[derive(Debug, Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "lowercase")]
enum SidesSpec {
    #[default]
    Left,
    Right,
    Both,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CorridorSpec {
    #[serde(default)]
    origin: P2,
    #[serde(default)]
    rotation: f64,
    length: f64,
    width: f64,
    #[serde(default = "default_thickness")]
    wall_thickness: f64,
    #[serde(default)]
    pillar_spacing: f64,
    #[serde(default = "default_pillar")]
    pillar_size: P2,
    #[serde(default = "default_true")]
    closed_ends: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PersonSpec {
    radius: f64,
    path: Vec<P2>,
    speed: f64,
    #[serde(default)]
    start_time: f64,
    #[serde(default, rename = "loop")]
    looped: bool,
}

fn v(p: P2) -> DVec2 {
    DVec2::new(p[0], p[1])
}

/// Validation error context: file name and text for line numbers.
struct Ctx<'a> {
    file: &'a str,
    text: &'a str,
}

impl Ctx<'_> {
    /// Narrow an element's span to the line of `key = ...` in its table
    /// (up to the next table header), when the key starts a line there;
    /// otherwise keep the element's span.
    fn at_key(
        &self,
        span: Option<std::ops::Range<usize>>,
        key: &str,
    ) -> Option<std::ops::Range<usize>> {
        let span = span?;
        let body = self.text.get(span.start..)?;
        let mut off = span.start;
        for (i, line) in body.split_inclusive('\n').enumerate() {
            let t = line.trim_start();
            // A table header (`[name]` / `[[name]]`), not an array row.
            let header = t.starts_with('[')
                && t.trim_start_matches('[')
                    .starts_with(|c: char| c.is_alphabetic() || c == '_' || c == '"');
            if i > 0 && header {
                break;
            }
            if let Some(rest) = t.strip_prefix(key)
                && rest.trim_start().starts_with('=')
            {
                let pos = off + (line.len() - t.len());
                return Some(pos..pos + key.len());
            }
            off += line.len();
        }
        Some(span)
    }

    fn err<T>(
        &self,
        span: Option<std::ops::Range<usize>>,
        message: impl Into<String>,
    ) -> Result<T, WorldError> {
        Err(WorldError::Validation {
            file: self.file.to_string(),
            line: span.map(|s| line_of(self.text, s.start)),
            message: message.into(),
        })
    }
}

impl Ctx<'_> {
    /// Checks that a point of the file is finite and within
    /// [`MAX_COORDINATE`]; `what` names the element, `label` the point.
    fn coord(&self, span: Spn, what: &str, label: &str, p: P2) -> Result<(), WorldError> {
        if !finite_all(&p) {
            return self.err(
                span,
                format!(
                    "{what}: {label} [{}, {}] is not a finite number",
                    compact(p[0]),
                    compact(p[1])
                ),
            );
        }
        if p.iter().any(|v| v.abs() > MAX_COORDINATE) {
            return self.err(
                span,
                format!(
                    "{what}: {label} [{}, {}] lies beyond the world limit of {} m from the origin \
                     on either axis (sim::world::MAX_COORDINATE); coordinates are metres in the map \
                     frame: check the value",
                    compact(p[0]),
                    compact(p[1]),
                    compact(MAX_COORDINATE)
                ),
            );
        }
        Ok(())
    }

    /// [`Ctx::coord`] for each point of a list (`point 1`, `point 2`, ...).
    fn coords(&self, span: Spn, what: &str, pts: &[P2]) -> Result<(), WorldError> {
        for (i, p) in pts.iter().enumerate() {
            self.coord(span.clone(), what, &format!("point {}", i + 1), *p)?;
        }
        Ok(())
    }

    /// Checks that the solids an element produced stay within
    /// [`MAX_COORDINATE`]; `hint` says which values to check.
    fn extent(
        &self,
        span: Spn,
        what: &str,
        shapes: &[Shape],
        hint: &str,
    ) -> Result<(), WorldError> {
        let b = shapes
            .iter()
            .fold(crate::bvh::Aabb::EMPTY, |b, s| b.union(s.aabb()));
        if shapes.is_empty() {
            return Ok(());
        }
        let limit = 2.0 * MAX_COORDINATE;
        let inside = b.min.is_finite()
            && b.max.is_finite()
            && b.min.min_element() >= -limit
            && b.max.max_element() <= limit;
        if !inside {
            return self.err(
                span,
                format!(
                    "{what} reaches from [{}, {}] to [{}, {}] m, beyond the limit of {} m from the \
                     origin on either axis for solids (twice sim::world::MAX_COORDINATE): {hint}",
                    compact(b.min.x),
                    compact(b.min.y),
                    compact(b.max.x),
                    compact(b.max.y),
                    compact(limit)
                ),
            );
        }
        Ok(())
    }
}

fn finite_all(vals: &[f64]) -> bool {
    vals.iter().all(|x| x.is_finite())
}

impl World {
    /// Names of the built-in worlds, loadable with [`World::load`].
    pub fn builtin_names() -> &'static [&'static str] {
        BUILTIN_NAMES
    }

    /// Load a built-in world by name, or a `.toml` world file / a
    /// `map_server` `.yaml` map by path.
    pub fn load(name_or_path: &str) -> Result<World, WorldError> {
        if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            return Self::parse(
                text,
                &format!("<built-in world {name_or_path}>"),
                Source::Builtin,
                None,
            );
        }
        let path = Path::new(name_or_path);
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let looks_like_path =
            name_or_path.contains('/') || name_or_path.contains('\\') || !ext.is_empty();
        if !path.is_file() {
            if looks_like_path {
                return Err(WorldError::Io {
                    path: name_or_path.to_string(),
                    reason: if path.is_dir() {
                        "it is a directory, not a world file".into()
                    } else {
                        "no such file; pass a .toml world file, a map_server .yaml map or a built-in name".into()
                    },
                });
            }
            return Err(WorldError::UnknownWorld {
                name: name_or_path.to_string(),
                available: BUILTIN_NAMES.join(", "),
            });
        }
        let text = std::fs::read_to_string(path).map_err(|e| WorldError::Io {
            path: name_or_path.to_string(),
            reason: e.to_string(),
        })?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("world")
            .to_string();
        match ext.as_str() {
            "yaml" | "yml" => Self::from_map_yaml(&text, name_or_path, Source::Dir(dir), &stem),
            _ => Self::parse(&text, name_or_path, Source::Dir(dir), Some(stem)),
        }
    }

    /// Parse a world from TOML text. `source` names the text in error
    /// messages; a `map = ...` entry is resolved relative to the current
    /// directory.
    pub fn from_toml_str(text: &str, source: &str) -> Result<World, WorldError> {
        Self::parse(text, source, Source::Dir(PathBuf::from(".")), None)
    }

    /// Load a world from a `map_server` YAML text; its image is resolved
    /// relative to `dir`.
    pub fn from_map_yaml_str(text: &str, source: &str, dir: &Path) -> Result<World, WorldError> {
        let name = Path::new(source)
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("map")
            .to_string();
        Self::from_map_yaml(text, source, Source::Dir(dir.to_path_buf()), &name)
    }

    fn from_map_yaml(text: &str, file: &str, src: Source, name: &str) -> Result<World, WorldError> {
        let (shapes, kinds) = import_shapes(text, file, &src)?;
        let ctx = Ctx { file, text };
        finish(
            &ctx,
            name.to_string(),
            shapes,
            kinds,
            Vec::new(),
            None,
            None,
            BTreeMap::new(),
        )
    }

    fn parse(
        text: &str,
        file: &str,
        src: Source,
        default_name: Option<String>,
    ) -> Result<World, WorldError> {
        let spec: WorldSpec = toml::from_str(text).map_err(|e| {
            let pos = e.span().map_or(0, |s| s.start);
            WorldError::Syntax {
                file: file.to_string(),
                line: line_of(text, pos),
                column: column_of(text, pos),
                message: e.message().trim().to_string(),
            }
        })?;
        let ctx = Ctx { file, text };
        let mut solids = Solids::default();
        for (k, w) in spec.wall.iter().enumerate() {
            solids.add_wall(&ctx, k, w)?;
        }
        for (k, b) in spec.boxes.iter().enumerate() {
            solids.add_box(&ctx, k, b)?;
        }
        for (k, c) in spec.circle.iter().enumerate() {
            solids.add_circle(&ctx, k, c)?;
        }
        for (k, p) in spec.polygon.iter().enumerate() {
            solids.add_polygon(&ctx, k, p)?;
        }
        for (k, o) in spec.office_row.iter().enumerate() {
            solids.add_office_row(&ctx, k, o)?;
        }
        for (k, c) in spec.corridor.iter().enumerate() {
            solids.add_corridor(&ctx, k, c)?;
        }
        if let Some(map) = &spec.map {
            solids.add_map(&ctx, &src, map)?;
        }
        let people = (spec.person.iter().enumerate())
            .map(|(k, p)| person(&ctx, k, p))
            .collect::<Result<Vec<_>, _>>()?;
        check_route_coordinates(&ctx, &spec)?;
        let mut routes = BTreeMap::new();
        for (name, r) in &spec.routes {
            routes.insert(
                name.clone(),
                (
                    Some(r.span()),
                    r.get_ref().iter().map(|&p| v(p)).collect::<Vec<_>>(),
                ),
            );
        }
        let authored_tour = spec.mapping_route.as_ref().map(|r| {
            (
                Some(r.span()),
                r.get_ref().iter().map(|&p| v(p)).collect::<Vec<_>>(),
            )
        });
        let start = spec.start.as_ref().map(|s| (Some(s.span()), *s.get_ref()));
        let name = spec.name.clone().or(default_name).unwrap_or_else(|| {
            Path::new(file)
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("world")
                .to_string()
        });
        let Solids {
            shapes,
            kinds,
            tours,
        } = solids;
        let tour = authored_tour.or((!tours.is_empty()).then_some((None, tours)));
        let mut world = finish(&ctx, name, shapes, kinds, people, tour, start, routes)?;
        world.meta = spec.meta;
        Ok(world)
    }

    /// True if the straight path `a -> b` keeps more than `clearance` metres
    /// from every static solid.
    pub fn segment_clear(&self, a: DVec2, b: DVec2, clearance: f64) -> bool {
        self.geometry.segment_clear(a, b, clearance)
    }

    /// Index of the first segment (`route[i] -> route[i + 1]`) that comes
    /// within `clearance` metres of a static solid, if any.
    pub fn first_blocked_segment(&self, route: &[DVec2], clearance: f64) -> Option<usize> {
        route
            .windows(2)
            .position(|w| !self.geometry.segment_clear(w[0], w[1], clearance))
    }
}

/// Solids collected from a world file, in file order, with the mapping
/// waypoints of its generators (map frame, metres).
#[derive(Default)]
struct Solids {
    shapes: Vec<Shape>,
    kinds: Vec<SolidKind>,
    tours: Vec<DVec2>,
}

impl Solids {
    /// Adds the thick segments of wall #`k + 1` (0-based `k`).
    fn add_wall(&mut self, ctx: &Ctx, k: usize, w: &Spanned<WallSpec>) -> Result<(), WorldError> {
        let span = Some(w.span());
        let w = w.get_ref();
        let what = format!("wall #{}", k + 1);
        if !(w.thickness > 0.0 && w.thickness.is_finite()) {
            return ctx.err(
                ctx.at_key(span, "thickness"),
                format!("{what}: thickness must be > 0 m, got {}", w.thickness),
            );
        }
        if w.points.len() < 2 {
            return ctx.err(
                span,
                format!("{what}: needs at least 2 points, got {}", w.points.len()),
            );
        }
        if w.closed && w.points.len() < 3 {
            return ctx.err(
                span,
                format!("{what}: a closed wall needs at least 3 points"),
            );
        }
        ctx.coords(ctx.at_key(span.clone(), "points"), &what, &w.points)?;
        let pts: Vec<DVec2> = w.points.iter().map(|&p| v(p)).collect();
        let first = self.shapes.len();
        let n = pts.len();
        let segs = if w.closed { n } else { n - 1 };
        for i in 0..segs {
            let (a, b) = (pts[i], pts[(i + 1) % n]);
            match Shape::thick_segment(a, b, w.thickness) {
                Some(s) => {
                    self.shapes.push(s);
                    self.kinds.push(kind_of(w.glass, SolidKind::Wall));
                }
                None => {
                    return ctx.err(
                        span,
                        format!(
                            "{what}: segment {} has zero length (repeated point [{}, {}])",
                            i + 1,
                            compact(a.x),
                            compact(a.y)
                        ),
                    );
                }
            }
        }
        ctx.extent(
            ctx.at_key(span, "thickness"),
            &what,
            &self.shapes[first..],
            "check its thickness",
        )?;
        Ok(())
    }

    /// Adds box #`k + 1` (0-based `k`).
    fn add_box(&mut self, ctx: &Ctx, k: usize, b: &Spanned<BoxSpec>) -> Result<(), WorldError> {
        let span = Some(b.span());
        let b = b.get_ref();
        let what = format!("box #{}", k + 1);
        ctx.coord(
            ctx.at_key(span.clone(), "center"),
            &what,
            "center",
            b.center,
        )?;
        if !finite_all(&[b.center[0], b.center[1], b.rotation, b.size[0], b.size[1]]) {
            return ctx.err(span, format!("box #{}: values must be finite", k + 1));
        }
        if !(b.size[0] > 0.0 && b.size[1] > 0.0) {
            return ctx.err(
                ctx.at_key(span, "size"),
                format!("box #{}: size must be > 0 m, got {:?}", k + 1, b.size),
            );
        }
        let shape = Shape::oriented_box(v(b.center), v(b.size), b.rotation);
        ctx.extent(
            ctx.at_key(span, "size"),
            &what,
            std::slice::from_ref(&shape),
            "check its size",
        )?;
        self.shapes.push(shape);
        self.kinds.push(kind_of(b.glass, SolidKind::Furniture));
        Ok(())
    }

    /// Adds circle #`k + 1` (0-based `k`).
    fn add_circle(
        &mut self,
        ctx: &Ctx,
        k: usize,
        c: &Spanned<CircleSpec>,
    ) -> Result<(), WorldError> {
        let span = Some(c.span());
        let c = c.get_ref();
        let what = format!("circle #{}", k + 1);
        ctx.coord(
            ctx.at_key(span.clone(), "center"),
            &what,
            "center",
            c.center,
        )?;
        let s = Shape::Circle {
            center: v(c.center),
            radius: c.radius,
        };
        if let Err(e) = s.validate() {
            return ctx.err(span, format!("{what}: {e}"));
        }
        ctx.extent(
            ctx.at_key(span, "radius"),
            &what,
            std::slice::from_ref(&s),
            "check its radius",
        )?;
        self.shapes.push(s);
        self.kinds.push(kind_of(c.glass, SolidKind::Furniture));
        Ok(())
    }

    /// Adds polygon #`k + 1` (0-based `k`), counter-clockwise.
    fn add_polygon(
        &mut self,
        ctx: &Ctx,
        k: usize,
        p: &Spanned<PolygonSpec>,
    ) -> Result<(), WorldError> {
        let span = Some(p.span());
        ctx.coords(
            ctx.at_key(span.clone(), "points"),
            &format!("polygon #{}", k + 1),
            &p.get_ref().points,
        )?;
        let mut pts: Vec<DVec2> = p.get_ref().points.iter().map(|&p| v(p)).collect();
        if pts.len() >= 3 && crate::geometry::polygon_area(&pts) < 0.0 {
            pts.reverse();
        }
        let s = Shape::Polygon(pts);
        if let Err(e) = s.validate() {
            return ctx.err(span, format!("polygon #{}: {e}", k + 1));
        }
        self.shapes.push(s);
        self.kinds
            .push(kind_of(p.get_ref().glass, SolidKind::Furniture));
        Ok(())
    }

    /// Adds the walls (and tour waypoints) of office row #`k + 1` (0-based `k`).
    fn add_office_row(
        &mut self,
        ctx: &Ctx,
        k: usize,
        o: &Spanned<OfficeRowSpec>,
    ) -> Result<(), WorldError> {
        let span = Some(o.span());
        let o = o.get_ref();
        let g = OfficeRow {
            placement: Placement {
                origin: v(o.origin),
                rotation: o.rotation,
            },
            count: o.count,
            room_width: o.room_size[0],
            room_depth: o.room_size[1],
            door_width: o.door_width,
            corridor_width: o.corridor_width,
            wall_thickness: o.wall_thickness,
            sides: match o.sides {
                SidesSpec::Left => Sides::Left,
                SidesSpec::Right => Sides::Right,
                SidesSpec::Both => Sides::Both,
            },
            closed_ends: o.closed_ends,
        };
        let what = format!("office_row #{}", k + 1);
        ctx.coord(
            ctx.at_key(span.clone(), "origin"),
            &what,
            "origin",
            o.origin,
        )?;
        if !o.rotation.is_finite() {
            return ctx.err(
                ctx.at_key(span, "rotation"),
                format!("{what}: rotation must be finite, got {}", o.rotation),
            );
        }
        if let Err(e) = g.validate() {
            return ctx.err(span, format!("{what}: {e}"));
        }
        let out = g.generate();
        ctx.extent(
            span,
            &what,
            &out.walls,
            "check count, room_size and corridor_width",
        )?;
        push_generated(&mut self.shapes, &mut self.kinds, &mut self.tours, out);
        Ok(())
    }

    /// Adds the walls, pillars (and tour waypoints) of corridor #`k + 1` (0-based `k`).
    fn add_corridor(
        &mut self,
        ctx: &Ctx,
        k: usize,
        c: &Spanned<CorridorSpec>,
    ) -> Result<(), WorldError> {
        let span = Some(c.span());
        let c = c.get_ref();
        let g = Corridor {
            placement: Placement {
                origin: v(c.origin),
                rotation: c.rotation,
            },
            length: c.length,
            width: c.width,
            wall_thickness: c.wall_thickness,
            pillar_spacing: c.pillar_spacing,
            pillar_size: v(c.pillar_size),
            closed_ends: c.closed_ends,
        };
        let what = format!("corridor #{}", k + 1);
        ctx.coord(
            ctx.at_key(span.clone(), "origin"),
            &what,
            "origin",
            c.origin,
        )?;
        if !c.rotation.is_finite() {
            return ctx.err(
                ctx.at_key(span, "rotation"),
                format!("{what}: rotation must be finite, got {}", c.rotation),
            );
        }
        if let Err(e) = g.validate() {
            return ctx.err(span, format!("{what}: {e}"));
        }
        let out = g.generate();
        ctx.extent(span, &what, &out.walls, "check length and width")?;
        push_generated(&mut self.shapes, &mut self.kinds, &mut self.tours, out);
        Ok(())
    }

    /// Adds the occupied cells of the map_server map named by `map` (a path
    /// relative to the world file's `src`).
    fn add_map(
        &mut self,
        ctx: &Ctx,
        src: &Source,
        map: &Spanned<String>,
    ) -> Result<(), WorldError> {
        let (data, src2) = src
            .read(map.get_ref(), map_import::MAX_MAP_YAML_BYTES as u64)
            .or_else(|e| ctx.err(Some(map.span()), e))?;
        let yaml = String::from_utf8(data).or_else(|_| {
            ctx.err(
                Some(map.span()),
                format!("map `{}` is not UTF-8 YAML", map.get_ref()),
            )
        })?;
        let (s, k) = import_shapes(&yaml, map.get_ref(), &src2)?;
        self.shapes.extend(s);
        self.kinds.extend(k);
        Ok(())
    }
}

/// Person #`k + 1` (0-based `k`) of a world file, with its span.
fn person(ctx: &Ctx, k: usize, p: &Spanned<PersonSpec>) -> Result<(Spn, Person), WorldError> {
    let span = Some(p.span());
    let p = p.get_ref();
    let what = format!("person #{}", k + 1);
    if !(p.radius > 0.0 && p.radius.is_finite()) {
        return ctx.err(
            ctx.at_key(span, "radius"),
            format!("{what}: radius must be > 0 m, got {}", p.radius),
        );
    }
    if !(p.speed > 0.0 && p.speed.is_finite()) {
        return ctx.err(
            ctx.at_key(span, "speed"),
            format!("{what}: speed must be > 0 m/s, got {}", p.speed),
        );
    }
    if !(p.start_time >= 0.0 && p.start_time.is_finite()) {
        return ctx.err(
            ctx.at_key(span, "start_time"),
            format!("{what}: start_time must be >= 0 s, got {}", p.start_time),
        );
    }
    if p.path.is_empty() {
        return ctx.err(span, format!("{what}: path needs at least one point"));
    }
    ctx.coords(ctx.at_key(span.clone(), "path"), &what, &p.path)?;
    Ok((
        span,
        Person {
            radius: p.radius,
            path: p.path.iter().map(|&q| v(q)).collect(),
            speed: p.speed,
            start_time: p.start_time,
            looped: p.looped,
        },
    ))
}

/// Checks that the routes, the mapping route and the start of a world file
/// are finite and within [`MAX_COORDINATE`].
fn check_route_coordinates(ctx: &Ctx, spec: &WorldSpec) -> Result<(), WorldError> {
    for (name, r) in &spec.routes {
        ctx.coords(Some(r.span()), &format!("route `{name}`"), r.get_ref())?;
    }
    if let Some(r) = &spec.mapping_route {
        ctx.coords(Some(r.span()), "mapping_route", r.get_ref())?;
    }
    if let Some(st) = &spec.start {
        let [x, y, yaw] = *st.get_ref();
        ctx.coord(Some(st.span()), "start", "position", [x, y])?;
        if !yaw.is_finite() {
            return ctx.err(
                Some(st.span()),
                format!("start: yaw must be finite, got {yaw}"),
            );
        }
    }
    Ok(())
}

fn push_generated(
    shapes: &mut Vec<Shape>,
    kinds: &mut Vec<SolidKind>,
    tours: &mut Vec<DVec2>,
    g: generators::Generated,
) {
    kinds.extend(std::iter::repeat_n(SolidKind::Wall, g.walls.len()));
    shapes.extend(g.walls);
    kinds.extend(std::iter::repeat_n(SolidKind::Furniture, g.furniture.len()));
    shapes.extend(g.furniture);
    tours.extend(g.tour);
}

fn import_shapes(
    yaml: &str,
    file: &str,
    src: &Source,
) -> Result<(Vec<Shape>, Vec<SolidKind>), WorldError> {
    let load = |rel: &str| {
        src.read(rel, map_import::MAX_MAP_IMAGE_BYTES)
            .map(|(b, _)| b)
    };
    let m = map_import::import_map(yaml, &load).map_err(|e| WorldError::Validation {
        file: file.to_string(),
        line: e.key.and_then(|k| yaml_key_line(yaml, k)),
        message: e.message,
    })?;
    let n = m.rects.len();
    Ok((m.rects, vec![SolidKind::MapCell; n]))
}

/// 1-based line of the first top-level `key:` of a YAML text.
fn yaml_key_line(yaml: &str, key: &str) -> Option<usize> {
    yaml.lines()
        .position(|l| {
            l.strip_prefix(key)
                .is_some_and(|rest| rest.trim_start().starts_with(':'))
        })
        .map(|i| i + 1)
}

type Spn = Option<std::ops::Range<usize>>;

#[allow(clippy::too_many_arguments)]
fn finish(
    ctx: &Ctx,
    name: String,
    shapes: Vec<Shape>,
    kinds: Vec<SolidKind>,
    people: Vec<(Spn, Person)>,
    tour: Option<(Spn, Vec<DVec2>)>,
    start: Option<(Spn, [f64; 3])>,
    routes: BTreeMap<String, (Spn, Vec<DVec2>)>,
) -> Result<World, WorldError> {
    if shapes.is_empty() {
        return ctx.err(
            None,
            "the world has no walls or obstacles: add [[wall]], [[box]], a generator or a map",
        );
    }
    check_map_size(ctx, &shapes)?;
    let geometry = StaticGeometry::with_kinds(shapes, kinds);
    for (name, (span, pts)) in &routes {
        if pts.is_empty() {
            return ctx.err(span.clone(), format!("route `{name}` is empty"));
        }
        check_waypoints(
            ctx,
            &geometry,
            &format!("route `{name}`"),
            span,
            pts,
            WAYPOINT_CLEARANCE,
        )?;
    }
    for (k, (span, p)) in people.iter().enumerate() {
        check_waypoints(
            ctx,
            &geometry,
            &format!("person #{} path", k + 1),
            span,
            &p.path,
            0.0,
        )?;
    }
    if let Some((span, t)) = &tour {
        check_waypoints(ctx, &geometry, "mapping_route", span, t, WAYPOINT_CLEARANCE)?;
    }
    let start = start_pose(ctx, &geometry, start, &tour)?;
    let mapping_route = mapping_route_or_auto_tour(&geometry, &start, tour);
    Ok(World {
        name,
        geometry,
        people: people.into_iter().map(|(_, p)| p).collect(),
        routes: routes.into_iter().map(|(k, (_, v))| (k, v)).collect(),
        start,
        mapping_route,
        meta: toml::Table::new(),
    })
}

/// Checks that every waypoint of `pts` (map frame, metres) is finite and
/// keeps `clearance` metres from every solid; `what` names the path.
fn check_waypoints(
    ctx: &Ctx,
    geometry: &StaticGeometry,
    what: &str,
    span: &Spn,
    pts: &[DVec2],
    clearance: f64,
) -> Result<(), WorldError> {
    for (i, p) in pts.iter().enumerate() {
        if !p.is_finite() {
            return ctx.err(
                span.clone(),
                format!("{what}: waypoint {} is not finite", i + 1),
            );
        }
        if !geometry.is_free(*p, clearance) {
            let d = geometry.signed_distance(*p);
            return ctx.err(
                span.clone(),
                format!(
                    "{what}: waypoint {} [{}, {}] is {} (needs {clearance} m clearance, has {:.3} m)",
                    i + 1,
                    p.x,
                    p.y,
                    if d <= 0.0 { "inside a wall or obstacle" } else { "too close to a wall or obstacle" },
                    d
                ),
            );
        }
    }
    Ok(())
}

/// The start pose (map frame): the file's `start` (which must keep
/// [`START_CLEARANCE`]), else the first waypoint of the mapping `tour`
/// facing the second, else the most open point of the world facing +x; an
/// implicit start must keep [`START_CLEARANCE`] too.
fn start_pose(
    ctx: &Ctx,
    geometry: &StaticGeometry,
    start: Option<(Spn, [f64; 3])>,
    tour: &Option<(Spn, Vec<DVec2>)>,
) -> Result<Pose2, WorldError> {
    let start = match start {
        Some((span, s)) => {
            if !finite_all(&s) {
                return ctx.err(span, "start must be finite [x, y, yaw]");
            }
            let p = DVec2::new(s[0], s[1]);
            if !geometry.is_free(p, START_CLEARANCE) {
                let d = geometry.signed_distance(p);
                return ctx.err(
                    span,
                    format!(
                        "start [{}, {}] is {}: it needs {START_CLEARANCE} m clearance (has {d:.3} m); move it into free space",
                        s[0],
                        s[1],
                        if d <= 0.0 { "inside a wall or obstacle" } else { "too close to a wall or obstacle" }
                    ),
                );
            }
            Pose2::new(s[0], s[1], s[2])
        }
        None => match tour {
            Some((_, t)) if !t.is_empty() => pose_along(t),
            _ => match most_open_point(geometry) {
                Some(p) => Pose2::new(p.x, p.y, 0.0),
                None => {
                    return ctx.err(
                        None,
                        format!(
                            "no free start found: no point keeps {START_CLEARANCE} m from every solid; add `start = [x, y, yaw]`"
                        ),
                    );
                }
            },
        },
    };
    if !geometry.is_free(start.position(), START_CLEARANCE) {
        return ctx.err(
            None,
            format!(
                "the implicit start [{}, {}] (first mapping waypoint) needs {START_CLEARANCE} m clearance; add `start = [x, y, yaw]`",
                start.x, start.y
            ),
        );
    }
    Ok(start)
}

/// The mapping route: the authored (or generated) `tour`, else an automatic
/// tour from `start` over the whole world.
fn mapping_route_or_auto_tour(
    geometry: &StaticGeometry,
    start: &Pose2,
    tour: Option<(Spn, Vec<DVec2>)>,
) -> Vec<DVec2> {
    match tour {
        Some((_, t)) => t,
        None => {
            let (lo, hi) = geometry.bounds();
            let scale = tour_grid_scale(hi - lo);
            generators::auto_tour(
                geometry,
                start.position(),
                AUTO_TOUR_SPACING * scale,
                AUTO_TOUR_CLEARANCE,
                AUTO_TOUR_RADIUS * scale,
            )
        }
    }
}

/// Checks that the `/map` of a world with `shapes` (at [`MAP_RESOLUTION`],
/// with [`MAP_MARGIN`]) fits in [`crate::geometry::MAX_RASTER_CELLS`].
fn check_map_size(ctx: &Ctx, shapes: &[Shape]) -> Result<(), WorldError> {
    let b = shapes
        .iter()
        .fold(crate::bvh::Aabb::EMPTY, |b, s| b.union(s.aabb()));
    let m = DVec2::splat(MAP_MARGIN);
    match crate::geometry::raster_size(MAP_RESOLUTION, (b.min - m, b.max + m)) {
        Ok(_) => Ok(()),
        Err(e) => ctx.err(
            None,
            format!(
                "the world spans {} x {} m (solids from [{}, {}] to [{}, {}]); at {MAP_RESOLUTION} m \
                 per cell the /map occupancy grid of its recordings would have {} cells, more than \
                 the limit of {} (sim::geometry::MAX_RASTER_CELLS, about 790 m x 790 m); make the \
                 world smaller",
                compact(b.max.x - b.min.x),
                compact(b.max.y - b.min.y),
                compact(b.min.x),
                compact(b.min.y),
                compact(b.max.x),
                compact(b.max.y),
                compact(e.cells),
                compact(crate::geometry::MAX_RASTER_CELLS as f64)
            ),
        ),
    }
}

/// Pose at the first waypoint, facing the second (yaw 0 if there is none).
fn pose_along(t: &[DVec2]) -> Pose2 {
    let yaw = t
        .iter()
        .skip(1)
        .find(|p| **p != t[0])
        .map_or(0.0, |p| libm::atan2(p.y - t[0].y, p.x - t[0].x));
    Pose2::new(t[0].x, t[0].y, yaw)
}

/// How much coarser than [`AUTO_TOUR_SPACING`] the automatic tour's grid is
/// over bounds `size` (metres): 1, or enough for [`AUTO_TOUR_MAX_POINTS`].
fn tour_grid_scale(size: DVec2) -> f64 {
    let points = (size.x * size.y).max(0.0) / (AUTO_TOUR_SPACING * AUTO_TOUR_SPACING);
    libm::sqrt(points / AUTO_TOUR_MAX_POINTS).max(1.0)
}

/// Grid spacing of the automatic start search in a world of up to
/// [`START_SEARCH_MAX_POINTS`] x 0.0625 m² (about 1.6 ha), metres.
const START_SEARCH_STEP: f64 = 0.25;
/// Most grid points the automatic start search visits (about 0.1 s of distance
/// queries); a larger world is searched on a coarser grid.
const START_SEARCH_MAX_POINTS: f64 = 250_000.0;

/// Grid spacing of the automatic start search over bounds `size` (metres):
/// 0.25 m, or coarser so that at most [`START_SEARCH_MAX_POINTS`] are visited.
fn start_search_step(size: DVec2) -> f64 {
    let area = (size.x * size.y).max(0.0);
    START_SEARCH_STEP.max(libm::sqrt(area / START_SEARCH_MAX_POINTS))
}

/// The point of a grid over the bounds (see [`start_search_step`]) that is
/// farthest from every solid while enclosed (used as the start of map-only
/// worlds): points with a ray that escapes in one of 8 directions are only
/// used when no enclosed point exists, so that the start is inside the mapped
/// building.
fn most_open_point(g: &StaticGeometry) -> Option<DVec2> {
    let (min, max) = g.bounds();
    let step = start_search_step(max - min);
    let nx = ((max.x - min.x) / step) as usize;
    let ny = ((max.y - min.y) / step) as usize;
    let diag = (max - min).length();
    let mut best: Option<(f64, DVec2)> = None;
    let mut best_open: Option<(f64, DVec2)> = None;
    for j in 0..=ny {
        for i in 0..=nx {
            let p = min + DVec2::new(i as f64, j as f64) * step;
            let d = g.signed_distance(p);
            if d <= START_CLEARANCE {
                continue;
            }
            if best_open.is_none_or(|(b, _)| d > b) {
                best_open = Some((d, p));
            }
            if best.is_some_and(|(b, _)| d <= b) {
                continue;
            }
            let enclosed = (0..8).all(|k| {
                let a = k as f64 * std::f64::consts::FRAC_PI_4;
                g.ray_cast(p, DVec2::new(libm::cos(a), libm::sin(a)), diag)
                    .is_some()
            });
            if enclosed {
                best = Some((d, p));
            }
        }
    }
    best.or(best_open).map(|(_, p)| p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grid points of a search with `step` over `size` (as the loops count them).
    fn points(size: DVec2, step: f64) -> f64 {
        ((size.x / step).floor() + 1.0) * ((size.y / step).floor() + 1.0)
    }

    #[test]
    fn automatic_grids_keep_their_spacing_in_buildings_and_bound_large_worlds() {
        // a building (the shipped inhouse world is 32 x 17 m) keeps the fine grids
        let house = DVec2::new(32.0, 17.0);
        assert_eq!(tour_grid_scale(house), 1.0);
        assert_eq!(start_search_step(house), START_SEARCH_STEP);
        // a campus-sized map and the largest coordinates a world may hold
        for size in [DVec2::new(280.0, 200.0), DVec2::new(2e6, 2e6)] {
            let tour = AUTO_TOUR_SPACING * tour_grid_scale(size);
            assert!(
                points(size, tour) <= 1.01 * AUTO_TOUR_MAX_POINTS,
                "{size:?}"
            );
            let start = start_search_step(size);
            assert!(
                points(size, start) <= 1.01 * START_SEARCH_MAX_POINTS,
                "{size:?}"
            );
        }
    }
}
