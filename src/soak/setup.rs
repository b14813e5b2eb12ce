//! What a soak needs before its loop: the scenario whose settings it uses,
//! the model, the simulator and the filter.

use super::Settings;
use crate::localizer::{Localizer, LocalizerConfig, MapInputs, ObservationKind};
use crate::scenario::spec::{MappingSource, Scenario};
use crate::scenario::suite;
use anyhow::{Context, Result, bail};
use mcl::enm::Enm;
use sim::{Route, SimConfig, Simulation, World};
use std::path::Path;
use std::sync::Arc;

/// The shipped scenario whose mapping settings (and localizer settings) a
/// soak of `world` uses: `inhouse_seq1` for inhouse, else the first shipped
/// scenario on that world.
fn scenario_for(world: &World) -> Result<Option<Scenario>> {
    let preferred = format!("{}_seq1", world.name);
    let mut names = suite::builtin_names();
    names.sort_by_key(|n| *n != preferred);
    for name in names {
        let sc = suite::load(name)?;
        if sc.static_world.name == world.name {
            return Ok(Some(sc));
        }
    }
    Ok(None)
}

/// Starts `route` again from where the robot stands; if the leg back to its
/// first waypoint is blocked, drives it backwards instead.
pub(super) fn restart(sim: &mut Simulation, route: &Route) -> Result<()> {
    let forward = match sim.set_route(route.clone()) {
        Ok(()) => return Ok(()),
        Err(e) => e,
    };
    let mut back = route.waypoints.clone();
    back.reverse();
    let reversed = Route::new(&format!("{} (backwards)", route.name), back, false)?;
    sim.set_route(reversed).map_err(|e| {
        anyhow::anyhow!(
            "cannot drive route `{}` again from where it ends: {forward}; backwards: {e}. \
             Pass a route that ends where it starts, or one with `loop = true`",
            route.name
        )
    })
}

/// The scenario that gives the mapping and localizer settings: `--scenario`
/// (`name`), which must run in `world`, else the one [`scenario_for`] picks.
pub(super) fn choose_scenario(name: Option<&str>, world: &World) -> Result<Option<Scenario>> {
    let Some(name) = name else {
        return scenario_for(world);
    };
    let sc = suite::load(name)?;
    if sc.static_world.name != world.name {
        bail!(
            "scenario {} runs in world {}, not {}; pass --world {} or another --scenario",
            sc.name,
            sc.static_world.name,
            world.name,
            sc.world_spec
        );
    }
    Ok(Some(sc))
}

/// The ENM of the soak and where it came from (the report's `model`): the
/// `--model` file if given, else the scenario's model file or its cached
/// mapping run.
pub(super) fn load_maps(
    model: Option<&Path>,
    sc: Option<&Scenario>,
    world: &World,
) -> Result<(MapInputs, String)> {
    match (model, sc) {
        (Some(p), _) => {
            let enm = Enm::load(p).with_context(|| {
                format!(
                    "loading the model {} (train one with `enmbench train`)",
                    p.display()
                )
            })?;
            let maps = MapInputs {
                enm: Some(Arc::new(enm)),
                ..MapInputs::default()
            };
            Ok((maps, p.display().to_string()))
        }
        (None, Some(sc)) => {
            let source = match &sc.mapping {
                MappingSource::Model(p) => p.display().to_string(),
                MappingSource::Run { .. } => format!("scenario cache ({} mapping)", sc.name),
            };
            Ok((suite::maps_for(sc, ObservationKind::Enm)?, source))
        }
        (None, None) => bail!(
            "no shipped scenario runs in world {}, so there is no cached model for it; \
             pass --model with a trained ENM (`enmbench simulate` a mapping run, then `enmbench train`) \
             or --scenario with a scenario file for this world",
            world.name
        ),
    }
}

/// The simulator driving `route` in `world` for the soak's duration, and the
/// filter with the scenario's localizer settings (ENM observation), started
/// at the true initial pose plus the offset. Also returns those settings.
pub(super) fn start_simulation(
    settings: &Settings,
    seed: u64,
    world: &World,
    route: &Route,
    sc: Option<&Scenario>,
    maps: &MapInputs,
) -> Result<(Simulation, LocalizerConfig, Localizer)> {
    let sim_cfg = SimConfig {
        seed,
        duration_s: settings.duration_s,
        ..SimConfig::default()
    };
    let sim = Simulation::new(world, route.clone(), sim_cfg)
        .with_context(|| format!("setting up the soak in world {}", world.name))?;
    let start = sim.start_pose();
    let offset = settings.offset;
    let mut cfg = sc.map(|s| s.localizer.clone()).unwrap_or_default();
    cfg.observation = ObservationKind::Enm;
    cfg.initial_pose = Some([
        start.x + offset[0],
        start.y + offset[1],
        start.yaw + offset[2],
    ]);
    let mount = sim.base_to_laser();
    let loc = Localizer::new(&cfg, maps, mount, seed)?;
    Ok((sim, cfg, loc))
}
