//! `enmbench world`: list, describe and render worlds.

use crate::cli::WorldArgs;
use anyhow::{Result, bail};
use sim::World;

pub fn run(args: WorldArgs) -> Result<()> {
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
