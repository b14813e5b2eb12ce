//! Seeded families of floor plans with controlled ambiguity.
//!
//! Each [`Family`] lays out a kind of building from identical units (rooms,
//! shelf aisles, pillar bays, corridor sections; or, in the rooms family,
//! rooms of random sizes from recursive splitting) and then breaks the
//! symmetry as far as [`Params`] asks: furniture per unit and how much it
//! varies from unit to unit, distinct landmarks, and clutter. The result is
//! an ordinary world file (the TOML that `sim::World` reads) with a mapping
//! route and a start pose (the route's first waypoint) that are valid by
//! construction and checked by the simulator's own parser and route test
//! before the text is returned, and the measured [`ambiguity()`] of a probe
//! pose inside a unit drawn at random.
//!
//! Frames and units: the `map` frame, metres and radians. The same family,
//! parameters and seed give the same bytes on every machine (one seeded
//! `Pcg64Mcg` stream, fixed-decimal output).

mod ambiguity;
mod families;
mod layout;
mod rooms;
mod text;

use std::fmt;
use std::str::FromStr;

pub use ambiguity::{
    Ambiguity, LookAlike, MATCH_SLACK as AMBIGUITY_MATCH_SLACK,
    MAX_GRID_POINTS as AMBIGUITY_MAX_GRID_POINTS, MOST_SIMILAR,
    YAW_STEP_DEG as AMBIGUITY_YAW_STEP_DEG, ambiguity,
};
pub use text::Solid;

/// The kinds of building a generator lays out.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Family {
    /// A corridor lined on one side with identical offices.
    Offices,
    /// A long corridor with identical rooms on both sides.
    Hotel,
    /// A hall of identical shelf aisles.
    Warehouse,
    /// An open hall with a regular grid of pillars.
    Hall,
    /// A long corridor with few features.
    Corridor,
    /// A floor of random rooms, from recursive splitting with doors: rooms
    /// of equal size are furnished alike, but the rooms differ in size.
    Rooms,
}

impl Family {
    /// Every family, in a fixed order.
    pub const ALL: [Family; 6] = [
        Family::Offices,
        Family::Hotel,
        Family::Warehouse,
        Family::Hall,
        Family::Corridor,
        Family::Rooms,
    ];

    /// The family's name on the command line and in world files.
    pub fn name(self) -> &'static str {
        match self {
            Family::Offices => "offices",
            Family::Hotel => "hotel",
            Family::Warehouse => "warehouse",
            Family::Hall => "hall",
            Family::Corridor => "corridor",
            Family::Rooms => "rooms",
        }
    }

    /// What the family's identical units are, plural (for messages).
    pub fn units_name(self) -> &'static str {
        match self {
            Family::Offices => "rooms",
            Family::Hotel => "pairs of facing rooms",
            Family::Warehouse => "aisles",
            Family::Hall => "pillar columns",
            Family::Corridor => "6 m sections",
            Family::Rooms => "rooms",
        }
    }

    /// What its glass is, plural form for counts ([`Params::glass`]).
    pub fn glass_name(self) -> &'static str {
        match self {
            Family::Rooms => "glass wall(s)",
            _ => "glass pane(s)",
        }
    }

    /// The default number of identical units.
    pub fn default_units(self) -> usize {
        match self {
            Family::Offices => 8,
            Family::Hotel => 6,
            Family::Warehouse => 5,
            Family::Hall => 5,
            Family::Corridor => 6,
            Family::Rooms => 8,
        }
    }
}

impl fmt::Display for Family {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Family {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Family::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Family::ALL.iter().map(|f| f.name()).collect();
                format!("unknown family '{s}' (one of: {})", names.join(", "))
            })
    }
}

/// Most identical units of one world.
pub const MAX_UNITS: usize = 200;
/// Most furniture pieces per unit.
pub const MAX_FURNITURE: usize = 4;
/// Most clutter items per 100 square metres of floor.
pub const MAX_CLUTTER: f64 = 20.0;

/// What a family builds and how much breaks its symmetry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Params {
    /// Seed of every random choice.
    pub seed: u64,
    /// Identical units ([`Family::units_name`]): 1 to [`MAX_UNITS`] (the
    /// rooms family: the rooms asked, of random sizes; a floor that cannot
    /// be split that far has fewer).
    pub units: usize,
    /// Furniture pieces per unit, the same in every unit (0 to
    /// [`MAX_FURNITURE`]; the hall has none).
    pub furniture: usize,
    /// How far each unit's furniture departs from the common layout, 0 to 1:
    /// each piece moves by up to `0.4 * variation` metres along each axis
    /// and turns by up to `0.3 * variation` radians (0: identical units).
    pub variation: f64,
    /// Distinct landmarks, each in a different room, aisle, bay or section
    /// (at most `units`).
    pub landmarks: usize,
    /// Small boxes per 100 square metres of floor, placed at random off
    /// the mapping route (0 to [`MAX_CLUTTER`]).
    pub clutter: f64,
    /// Glass, which the LiDAR sees only within
    /// `sim::geometry::GLASS_MAX_INCIDENCE` (20 deg) of its normal: panes,
    /// each a 1.2 m x 0.05 m partition in a different unit (at most
    /// `units`); in the rooms family, interior walls of glass instead (at
    /// most one per interior wall, both pieces either side of its door).
    pub glass: usize,
}

impl Params {
    /// The family's defaults: its default units, 2 pieces of identical
    /// furniture per unit, one landmark, no clutter.
    pub fn defaults(family: Family, seed: u64) -> Params {
        Params {
            seed,
            units: family.default_units(),
            furniture: 2,
            variation: 0.0,
            landmarks: 1,
            clutter: 0.0,
            glass: 0,
        }
    }

    /// The parameters of world `seed` of a campaign over `family`, drawn
    /// from the seed so that a campaign spans a range of ambiguity: units
    /// uniform in 2 to twice the family's default, variation one of 0,
    /// 0.25, 0.5 and 1, no landmark or one (even odds), 2 pieces of
    /// furniture, clutter 0 or 1 per 100 m2 (even odds), no glass pane or
    /// one (even odds).
    pub fn sampled(family: Family, seed: u64) -> Params {
        let mut d = layout::Draws::new(seed ^ 0x5EED_CA4E_u64);
        let units = 2 + d.below(2 * family.default_units() - 1);
        let variation = [0.0, 0.25, 0.5, 1.0][d.below(4)];
        let landmarks = d.below(2);
        let clutter = d.below(2) as f64;
        let glass = d.below(2);
        Params {
            seed,
            units,
            furniture: 2,
            variation,
            landmarks,
            clutter,
            glass,
        }
    }

    /// Checks the ranges; the error names the parameter.
    pub fn validate(&self) -> Result<(), GenError> {
        let bad = |m: String| Err(GenError::Params(m));
        if self.units == 0 || self.units > MAX_UNITS {
            return bad(format!(
                "units must be 1 to {MAX_UNITS}, got {}",
                self.units
            ));
        }
        if self.furniture > MAX_FURNITURE {
            return bad(format!(
                "furniture must be 0 to {MAX_FURNITURE} pieces per unit, got {}",
                self.furniture
            ));
        }
        if !(0.0..=1.0).contains(&self.variation) {
            return bad(format!("variation must be 0 to 1, got {}", self.variation));
        }
        if self.landmarks > self.units {
            return bad(format!(
                "landmarks ({}) must be at most the units ({}): one per unit",
                self.landmarks, self.units
            ));
        }
        if self.glass > self.units {
            return bad(format!(
                "glass ({}) must be at most the units ({}): a pane per unit (in the rooms \
                 family, a glass wall per interior wall, one fewer than the rooms)",
                self.glass, self.units
            ));
        }
        if !(0.0..=MAX_CLUTTER).contains(&self.clutter) {
            return bad(format!(
                "clutter must be 0 to {MAX_CLUTTER} per 100 m2, got {}",
                self.clutter
            ));
        }
        Ok(())
    }
}

/// Why a world could not be generated.
#[derive(Debug)]
pub enum GenError {
    /// A parameter is out of range.
    Params(String),
    /// The generated text failed the simulator's checks (a generator bug).
    Invalid(String),
}

impl fmt::Display for GenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            GenError::Params(m) => write!(f, "{m}"),
            GenError::Invalid(m) => write!(f, "the generated world is invalid: {m}"),
        }
    }
}

impl std::error::Error for GenError {}

/// A generated world: its file text and the world the simulator parsed
/// from it.
pub struct Generated {
    /// The world file (TOML).
    pub text: String,
    /// The parsed world (start pose, mapping route, geometry).
    pub world: sim::World,
    /// The interiors of the identical units (map frame, metres), in order.
    pub units: Vec<Rect>,
    /// Landmarks placed (at most [`Params::landmarks`]: a unit too small
    /// for one keeps none).
    pub landmarks: usize,
    /// Glass panes, or in the rooms family glass walls, placed (at most
    /// [`Params::glass`], as landmarks).
    pub glass: usize,
    /// The pose whose ambiguity was measured, inside a unit drawn at
    /// random (position metres, yaw radians): a start for global
    /// localization.
    pub probe: (sim::DVec2, f64),
    /// The measured ambiguity of the probe pose (see [`ambiguity()`]).
    pub ambiguity: Ambiguity,
}

/// An axis-aligned rectangle, metres (map frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub min: sim::DVec2,
    pub max: sim::DVec2,
}

impl Rect {
    /// Whether `p` lies inside.
    pub fn contains(&self, p: sim::DVec2) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// Width times height, square metres.
    pub fn area(&self) -> f64 {
        (self.max.x - self.min.x).max(0.0) * (self.max.y - self.min.y).max(0.0)
    }
}

/// Clearance the mapping route keeps from every solid, metres (the
/// simulator's automatic tours keep the same).
pub const ROUTE_CLEARANCE: f64 = sim::world::AUTO_TOUR_CLEARANCE;

/// The units made, counted as [`Family::units_name`] counts them: the
/// units asked, except in a rooms floor that could not be split that far.
fn units_made(family: Family, plan: &layout::Plan) -> usize {
    match family {
        Family::Hotel => plan.units.len() / 2,
        _ => plan.units.len(),
    }
}

/// The `[meta]` table of a generated world: family, parameters (the units
/// made), probe pose and its ambiguity.
fn meta_table(
    family: Family,
    params: &Params,
    plan: &layout::Plan,
    amb: &Ambiguity,
) -> Vec<(&'static str, String)> {
    let (p, yaw) = plan.probe;
    vec![
        ("family", format!("\"{}\"", family.name())),
        // A string: TOML integers stop at 2^63 - 1.
        ("seed", format!("\"{}\"", params.seed)),
        ("units", units_made(family, plan).to_string()),
        ("furniture", params.furniture.to_string()),
        ("variation", format!("{:.3}", params.variation)),
        ("landmarks", plan.landmarks.to_string()),
        ("glass", plan.glass_count().to_string()),
        ("clutter", format!("{:.3}", params.clutter)),
        ("probe", format!("[{:.3}, {:.3}, {:.4}]", p.x, p.y, yaw)),
        ("ambiguity_places", amb.places.to_string()),
        (
            "ambiguity_self_distance",
            format!("{:.4}", amb.self_distance),
        ),
    ]
}

/// Generates a world of `family` with `params`.
pub fn generate(family: Family, params: &Params) -> Result<Generated, GenError> {
    params.validate()?;
    let plan = families::plan(family, params);
    let name = format!("{}_s{}", family.name(), params.seed);
    let comment = vec![
        format!(
            "Generated by `enmbench world generate --family {} --seed {}`:",
            family.name(),
            params.seed
        ),
        format!(
            "{} {}, {} furniture per unit (variation {}), {} landmark(s) and {} {} placed, clutter {} per 100 m2.",
            units_made(family, &plan),
            family.units_name(),
            params.furniture,
            params.variation,
            plan.landmarks,
            plan.glass_count(),
            family.glass_name(),
            params.clutter
        ),
    ];
    let text = plan.text(&name, &comment);
    let world =
        sim::World::from_toml_str(&text, &name).map_err(|e| GenError::Invalid(e.to_string()))?;
    let route = sim::Route::new("mapping", world.mapping_route.clone(), false)
        .map_err(|e| GenError::Invalid(e.to_string()))?;
    route
        .validate(&world, ROUTE_CLEARANCE)
        .map_err(|e| GenError::Invalid(e.to_string()))?;
    let ambiguity = ambiguity(&world, plan.probe);
    let text = text::with_meta(text, &meta_table(family, params, &plan, &ambiguity));
    // The file as written, [meta] included, is the world returned.
    let world =
        sim::World::from_toml_str(&text, &name).map_err(|e| GenError::Invalid(e.to_string()))?;
    Ok(Generated {
        text,
        world,
        units: plan.units.clone(),
        landmarks: plan.landmarks,
        glass: plan.glass_count(),
        probe: plan.probe,
        ambiguity,
    })
}
