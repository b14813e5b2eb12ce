//! `enmbench simulate`: drive a route in a world and record a ROS 2 bag (an MCAP file, or a
//! rosbag2 directory for an output name that does not end in `.mcap`).

use crate::cli::SimulateArgs;
use crate::events;
use crate::outputs::{self, Batch};
use crate::progress;
use crate::ros::Recorder;
use crate::summary::summary_for;
use anyhow::{Context, Result, bail};
use serde_json::json;
use sim::{Route, SimConfig, Simulation, World};
use std::time::Instant;

pub fn run(args: SimulateArgs) -> Result<()> {
    if !(args.duration.is_finite() && args.duration > 0.0) {
        bail!(
            "--duration must be a positive number of seconds (got {})",
            args.duration
        );
    }
    // Outputs are checked before any work: not an input, directory writable.
    let summary_out = summary_for(&args.out);
    let outs: Vec<&std::path::Path> = summary_out.as_deref().into_iter().collect();
    let ins = outputs::existing_files(&[&args.world, &args.route]);
    let ins: Vec<&std::path::Path> = ins.iter().map(|p| p.as_path()).collect();
    outputs::check_outputs(&ins, &outs, &[args.out.as_path()])?;
    let world = World::load(&args.world)?;
    let route = Route::resolve(&world, &args.route)
        .with_context(|| format!("resolving route '{}'", args.route))?;
    let mut cfg = SimConfig {
        seed: args.seed,
        duration_s: args.duration,
        ..SimConfig::default()
    };
    if let Some(p) = args.dropout {
        cfg.lidar.dropout_probability = p;
    }
    if args.no_noise {
        cfg.lidar = cfg.lidar.noiseless();
    }
    let header = header_event(&args, &world, &route);
    let mut sim = Simulation::new(&world, route, cfg)?;
    let mut rec = Recorder::create(&args.out, &world, sim.base_to_laser())?;
    rec.event(&header)?;
    for p in &world.people {
        rec.event(&events::person(p, "world"))?;
    }

    let started = Instant::now();
    let end_ns = sim.end_ns();
    let bar = progress::bar(end_ns / 1_000_000, "simulate");
    let mut result = Ok(());
    // Step in 1 s slices so the progress bar moves and write errors stop the run early.
    let mut t = 0u64;
    while !sim.is_finished() && result.is_ok() {
        t = (t + 1_000_000_000).min(end_ns);
        sim.step_until(t, |ev| {
            if result.is_ok() {
                result = rec.record(ev);
            }
        });
        bar.set_position(t / 1_000_000);
    }
    result?;
    let stats = sim.stats();
    let collisions: Vec<_> = rec
        .collisions()
        .iter()
        .map(|(t, p)| json!({"t": *t as f64 * 1e-9, "x": p.x, "y": p.y, "yaw": p.yaw}))
        .collect();
    // The bag and its summary appear together, or neither does.
    let mut batch = Batch::default();
    batch.add(rec.finish_pending()?);
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let xrt = stats.simulated_s / wall.max(1e-9);
    let summary = json!({
        "command": "simulate",
        "world": world.name,
        "route": args.route,
        "seed": args.seed,
        "duration_s": args.duration,
        "output": args.out,
        "simulated_s": stats.simulated_s,
        "wall_s": wall,
        "x_real_time": xrt,
        "scans": stats.scans,
        "collisions": stats.collisions,
        "collision_events": collisions,
        "rays_cast": stats.rays_cast,
        "rays_per_s": stats.rays_cast as f64 / wall.max(1e-9),
        "physics_steps": stats.physics_steps,
        "distance_m": stats.distance_m,
    });
    if let Some(p) = &summary_out {
        batch.json(p, &summary)?;
    }
    batch.commit()?;
    println!(
        "simulated {:.1} s in {:.2} s wall ({:.0}x real time): {} scans, {} collisions, {:.1} m driven, {:.1} M rays/s -> {}",
        stats.simulated_s,
        wall,
        xrt,
        stats.scans,
        stats.collisions,
        stats.distance_m,
        stats.rays_cast as f64 / wall.max(1e-9) / 1e6,
        args.out.display()
    );
    Ok(())
}

/// The `/enmbench/events` header of a simulation: no scenario, no expectations.
fn header_event(args: &SimulateArgs, world: &World, route: &Route) -> events::Event {
    events::Event::Header {
        t_s: 0.0,
        header: events::Header {
            version: events::EVENTS_VERSION,
            command: "simulate".into(),
            scenario: None,
            description: format!(
                "enmbench simulate --world {} --route {}",
                args.world, args.route
            ),
            world: world.name.clone(),
            route: route.name.clone(),
            seed: args.seed,
            duration_s: args.duration,
            ..Default::default()
        },
    }
}
