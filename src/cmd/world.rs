//! `enmbench world`: list, describe and render worlds, and generate them
//! from a family of floor plans.

use crate::cli::{GenerateArgs, WorldArgs, WorldCommand};
use anyhow::{Result, bail};
use sim::World;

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
    if let Some(png) = &args.png {
        let ins = crate::outputs::existing_files(&[&name]);
        let ins: Vec<&std::path::Path> = ins.iter().map(|p| p.as_path()).collect();
        crate::outputs::check_files(&ins, &[png])?;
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
    };
    let mut outs: Vec<&std::path::Path> = vec![&args.out];
    if let Some(p) = &args.png {
        outs.push(p);
    }
    crate::outputs::check_files(&[], &outs)?;
    let g = worldgen::generate(args.family, &params)?;
    logio::fsutil::write_file(&args.out, g.text.as_bytes())?;
    let (lo, hi) = g.world.geometry.bounds();
    println!(
        "wrote {}: {} world, {} {}, {} landmark(s), {:.1} x {:.1} m, {} solids, mapping tour of {} waypoints; \
         the probe pose has {} look-alike places",
        args.out.display(),
        args.family,
        params.units,
        args.family.units_name(),
        g.landmarks,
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
    Ok(())
}
