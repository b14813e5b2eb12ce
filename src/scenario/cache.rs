//! The ENM cache: a model trained from a simulated mapping run is stored
//! under a key made from everything that determines it (the world's
//! geometry, the mapping route, duration and seed, the sensor models, the
//! training recipe and the model format version), so a suite never retrains
//! what it has.
//!
//! The cache directory is `$ENMBENCH_CACHE`, or `.enmbench-cache/` under the
//! current directory. Entries are `<key>.enm.safetensors`, written through a
//! temporary file and a rename so that a crash never leaves a broken entry;
//! an entry that fails to load is retrained (with a warning).

use crate::dataset::posed_scans;
use crate::logs::PoseTrack;
use crate::progress;
use anyhow::{Context, Result};
use enm::PosedScan;
use mcl::enm::Enm;
use sha2::{Digest, Sha256};
use sim::{PosePosition, Route, SimConfig, SimEvent, Simulation, World};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Version of the cache key layout (bump when the mapping pipeline changes).
const CACHE_LAYOUT: u32 = 1;

/// The cache directory (`$ENMBENCH_CACHE` or `./.enmbench-cache`).
pub fn cache_dir() -> PathBuf {
    match std::env::var_os("ENMBENCH_CACHE") {
        Some(d) if !d.is_empty() => PathBuf::from(d),
        _ => PathBuf::from(".enmbench-cache"),
    }
}

/// What a mapping run and its training depend on.
pub struct MappingJob<'a> {
    /// The world as mapped (static geometry + its own people).
    pub world: &'a World,
    pub route: &'a Route,
    /// Simulated seconds (the run ends earlier when the route is done).
    pub duration_s: f64,
    pub seed: u64,
    pub train: &'a enm::TrainConfig,
}

impl MappingJob<'_> {
    fn sim_config(&self) -> SimConfig {
        SimConfig {
            seed: self.seed,
            duration_s: self.duration_s,
            ..SimConfig::default()
        }
    }

    /// The cache key (hex SHA-256 prefix).
    pub fn key(&self) -> String {
        let mut h = Sha256::new();
        let mut put = |label: &str, s: &str| {
            h.update(label.as_bytes());
            h.update((s.len() as u64).to_le_bytes());
            h.update(s.as_bytes());
        };
        put("layout", &CACHE_LAYOUT.to_string());
        put("enm-format", &enm::io::FORMAT_VERSION.to_string());
        put("world-name", &self.world.name);
        // Debug output of plain f64 data is exact (shortest round-trip).
        put(
            "world-shapes",
            &format!("{:?}", self.world.geometry.shapes()),
        );
        put("world-people", &format!("{:?}", self.world.people));
        put("world-start", &format!("{:?}", self.world.start));
        put("route", &format!("{:?}", self.route));
        put("duration", &format!("{:?}", self.duration_s));
        put("sim", &format!("{:?}", self.sim_config()));
        put(
            "train",
            &serde_json::to_string(self.train).unwrap_or_default(),
        );
        let d = h.finalize();
        d.iter().take(12).map(|b| format!("{b:02x}")).collect()
    }
}

/// Serializes training across threads (two scenarios of one suite asking for
/// the same model train it once).
static TRAIN_LOCK: Mutex<()> = Mutex::new(());

/// Simulates the mapping run and returns its posed scans (ground-truth laser
/// poses at the first and last beam of every scan).
pub fn mapping_scans(job: &MappingJob<'_>) -> Result<Vec<PosedScan>> {
    let mut world = job.world.clone();
    if let Some(first) = job.route.waypoints.first()
        && world.start.position().distance(*first) > 1e-6
        && !world.segment_clear(world.start.position(), *first, 0.0)
    {
        // Start the mapping run at the route's first waypoint.
        world.start.x = first.x;
        world.start.y = first.y;
    }
    let mut sim = Simulation::new(&world, job.route.clone(), job.sim_config())
        .context("setting up the mapping run")?;
    let mount = sim.base_to_laser();
    let total_ms = (job.duration_s * 1000.0) as u64;
    let bar = progress::bar(total_ms, "mapping run");
    let mut scans = Vec::new();
    let mut gt = Vec::new();
    let slice_ns = 500_000_000u64;
    let mut t = 0u64;
    let mut done_at: Option<u64> = None;
    while !sim.is_finished() {
        t += slice_ns;
        sim.step_until(t, |ev| match ev {
            SimEvent::Scan(s) => scans.push(crate::ros::scan_msg(s)),
            SimEvent::GroundTruth(g) => gt.push((g.stamp_ns, g.pose)),
            _ => {}
        });
        bar.set_position(t / 1_000_000);
        // Stop one second after the route is done.
        if sim.route_finished() {
            let d = *done_at.get_or_insert(t);
            if t >= d + 1_000_000_000 {
                break;
            }
        }
    }
    bar.finish_and_clear();
    let track = PoseTrack::from_samples(gt);
    let loaded = posed_scans(&scans, &track, &mount);
    anyhow::ensure!(
        !loaded.scans.is_empty(),
        "the mapping run produced no scans"
    );
    Ok(loaded.scans)
}

/// Trains (or loads from the cache) the ENM of a mapping job. Returns the
/// model and whether it came from the cache.
pub fn model_for(job: &MappingJob<'_>, dir: &Path) -> Result<(Enm, bool)> {
    let _guard = TRAIN_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let key = job.key();
    let path = dir.join(format!("{}-{key}.enm.safetensors", job.world.name));
    if path.is_file() {
        match Enm::load(&path) {
            Ok(m) => return Ok((m, true)),
            Err(e) => eprintln!(
                "warning: cached model {} is unreadable ({e}); retraining",
                path.display()
            ),
        }
    }
    let scans = mapping_scans(job)?;
    let bar = progress::bar(job.train.iterations as u64, "train ENM");
    let (model, report) = enm::train(&scans, job.train, &mut |p| {
        bar.set_position(p.iteration as u64);
    })
    .context("training the ENM on the mapping run")?;
    bar.finish_and_clear();
    eprintln!(
        "trained ENM for {} on {} scans: {} iterations in {:.1} s, loss {:.4}",
        job.world.name,
        scans.len(),
        report.iterations,
        report.seconds,
        report.final_loss.total
    );
    std::fs::create_dir_all(dir)
        .with_context(|| format!("creating the cache directory {}", dir.display()))?;
    crate::outputs::clean_stale_temps(dir);
    // `save` writes a temporary sibling and renames it into place, so a
    // concurrent reader never sees half a model and an interrupted run leaves
    // no temporary file (the SIGINT/SIGTERM handler removes it).
    model
        .save(&path)
        .with_context(|| format!("writing the model into the cache at {}", path.display()))?;
    Ok((model, false))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_key_changes_with_every_input() {
        let world = World::load("box_room").unwrap();
        let route = Route::resolve(&world, "mapping").unwrap();
        let train = enm::TrainConfig::default();
        let job = |d: f64, seed: u64, t: &enm::TrainConfig, r: &Route| {
            MappingJob {
                world: &world,
                route: r,
                duration_s: d,
                seed,
                train: t,
            }
            .key()
        };
        let k0 = job(60.0, 0, &train, &route);
        assert_eq!(k0, job(60.0, 0, &train, &route));
        assert_ne!(k0, job(61.0, 0, &train, &route));
        assert_ne!(k0, job(60.0, 1, &train, &route));
        let t2 = enm::TrainConfig {
            iterations: 401,
            ..train.clone()
        };
        assert_ne!(k0, job(60.0, 0, &t2, &route));
        let r2 = Route::resolve(&world, "square").unwrap();
        assert_ne!(k0, job(60.0, 0, &train, &r2));
        let other = World::load("similar_offices").unwrap();
        let r3 = Route::resolve(&other, "mapping").unwrap();
        let k_other = MappingJob {
            world: &other,
            route: &r3,
            duration_s: 60.0,
            seed: 0,
            train: &train,
        }
        .key();
        assert_ne!(k0, k_other);
    }
}
