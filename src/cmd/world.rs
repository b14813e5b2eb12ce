//! `enmbench world`: list, describe and render worlds, and generate them
//! from a family of floor plans.

use crate::cli::{GenerateArgs, WorldArgs, WorldCommand};
use anyhow::{Result, bail};
use sim::World;
use std::path::{Path, PathBuf};

pub fn run(args: WorldArgs) -> Result<()> {
    if let Some(WorldCommand::Generate(g)) = args.command {
        return generate(g);
    }
    if args.list {
        for name in World::builtin_names() {
            println!("{name}");
        }
        return Ok(());
    }
    let Some(name) = args.world else {
        bail!(
            "name a world (one of: {}) or a path, or pass --list",
            World::builtin_names().join(", ")
        );
    };
    let map_files = args.map_yaml.as_deref().map(map_server_paths).transpose()?;
    let mut outs: Vec<&Path> = args.png.iter().map(PathBuf::as_path).collect();
    if let Some((yaml, pgm)) = &map_files {
        outs.extend([yaml.as_path(), pgm.as_path()]);
    }
    if !outs.is_empty() {
        let ins = crate::outputs::existing_files(&[&name]);
        let ins: Vec<&Path> = ins.iter().map(|p| p.as_path()).collect();
        crate::outputs::check_files(&ins, &outs)?;
    }
    let world = World::load(&name)?;
    let (lo, hi) = world.geometry.bounds();
    println!(
        "{}: {:.1} x {:.1} m, {} solids, {} people, {} routes, mapping tour of {} waypoints, start ({:.2}, {:.2}, {:.2})",
        world.name,
        hi.x - lo.x,
        hi.y - lo.y,
        world.geometry.shapes().len(),
        world.people.len(),
        world.routes.len(),
        world.mapping_route.len(),
        world.start.x,
        world.start.y,
        world.start.yaw
    );
    if let Some(png) = args.png {
        if !(args.pixels_per_metre.is_finite() && args.pixels_per_metre > 0.0) {
            bail!("--pixels-per-metre must be positive");
        }
        world.render_png(&png, args.pixels_per_metre)?;
        println!("wrote {}", png.display());
    }
    if let Some(paths) = map_files {
        write_map_server(&world, &paths)?;
    }
    Ok(())
}

/// The YAML path (as given) and the PGM beside it (same stem).
fn map_server_paths(yaml: &Path) -> Result<(PathBuf, PathBuf)> {
    let ext = yaml.extension().and_then(|e| e.to_str()).unwrap_or("");
    if !matches!(ext, "yaml" | "yml") {
        bail!(
            "--map-yaml {} must end in .yaml or .yml (its PGM image goes beside it)",
            yaml.display()
        );
    }
    Ok((yaml.to_path_buf(), yaml.with_extension("pgm")))
}

/// Writes `world` as a map_server map (YAML and PGM, both or neither).
fn write_map_server(world: &World, (yaml, pgm): &(PathBuf, PathBuf)) -> Result<()> {
    let image = pgm
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("map.pgm");
    let (text, bytes) = crate::maps::map_server_files(world, image)?;
    let mut outs = crate::outputs::Batch::default();
    outs.bytes(yaml, text.as_bytes())?;
    outs.bytes(pgm, &bytes)?;
    outs.commit()?;
    println!("wrote {} and {}", yaml.display(), pgm.display());
    Ok(())
}

/// `enmbench world generate`: writes the generated world file (and its
/// picture), then describes it.
fn generate(args: GenerateArgs) -> Result<()> {
    let params = worldgen::Params {
        seed: args.seed,
        units: args.rooms.unwrap_or(args.family.default_units()),
        furniture: args.furniture,
        variation: args.variation,
        landmarks: args.landmarks,
        clutter: args.clutter,
        glass: args.glass,
    };
    let map_files = args.map_yaml.as_deref().map(map_server_paths).transpose()?;
    let mut outs: Vec<&Path> = vec![&args.out];
    outs.extend(args.png.iter().map(PathBuf::as_path));
    if let Some((yaml, pgm)) = &map_files {
        outs.extend([yaml.as_path(), pgm.as_path()]);
    }
    crate::outputs::check_files(&[], &outs)?;
    let g = worldgen::generate(args.family, &params)?;
    logio::fsutil::write_file(&args.out, g.text.as_bytes())?;
    let (lo, hi) = g.world.geometry.bounds();
    println!(
        "wrote {}: {} world, {} {}, {} landmark(s), {} {}, {:.1} x {:.1} m, {} solids, mapping tour of {} waypoints; \
         the probe pose has {} look-alike places",
        args.out.display(),
        args.family,
        g.units.len(),
        args.family.units_name(),
        g.landmarks,
        g.glass,
        args.family.glass_name(),
        hi.x - lo.x,
        hi.y - lo.y,
        g.world.geometry.shapes().len(),
        g.world.mapping_route.len(),
        g.ambiguity.places,
    );
    if let Some(png) = args.png {
        g.world.render_png(&png, 40.0)?;
        println!("wrote {}", png.display());
    }
    if let Some(paths) = map_files {
        write_map_server(&g.world, &paths)?;
    }
    Ok(())
}
