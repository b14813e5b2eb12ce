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
use sim::{Route, SimConfig, SimEvent, Simulation, World};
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
    let bar = progress::bar(sim.end_ns() / 1_000_000, "simulate");
    let rec = record_while_simulating(&mut sim, rec, &bar)?;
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

/// Runs `sim` to its end in 1 s slices (the progress bar moves, and a
/// write error stops the run within a slice or two), while `rec` writes
/// each slice's events on a thread of its own, in order: the same bag as
/// writing them in turn, with the compression beside the simulation.
fn record_while_simulating(
    sim: &mut Simulation,
    mut rec: Recorder,
    bar: &indicatif::ProgressBar,
) -> Result<Recorder> {
    // Slices queued for the writer, at most (a slice is 40 scans).
    const QUEUED_SLICES: usize = 4;
    let end_ns = sim.end_ns();
    std::thread::scope(|scope| {
        let (slices, queue) = std::sync::mpsc::sync_channel::<Vec<SimEvent>>(QUEUED_SLICES);
        let writer = scope.spawn(move || -> Result<Recorder> {
            for slice in queue {
                for ev in &slice {
                    rec.record(ev)?;
                }
            }
            Ok(rec)
        });
        let mut t = 0u64;
        while !sim.is_finished() {
            t = (t + 1_000_000_000).min(end_ns);
            let mut slice = Vec::new();
            sim.step_until(t, |ev| slice.push(ev.clone()));
            bar.set_position(t / 1_000_000);
            // A closed queue: the writer stopped at an error, which it returns.
            if slices.send(slice).is_err() {
                break;
            }
        }
        drop(slices);
        writer
            .join()
            .map_err(|_| anyhow::anyhow!("the bag writer panicked"))?
    })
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
