//! The speed figures of the bench in one run (`enmbench bench`), each next to
//! the machine's FMA peak measured in the same run (machines differ by 2x),
//! written as JSON.
//!
//! Figures (medians):
//! - the single-thread f32 FMA peak (AVX2, and AVX-512 where present);
//! - ENM queries/s (every PSDF, and truncated at 1 m);
//! - filter updates per second on a simulated `inhouse` drive: the first
//!   global update from a uniform set of 80,000 particles, the steady state
//!   of a global search (80,000 particles held in the global phase), tracking
//!   with 1,000 particles, and the likelihood field at 80,000; the search as
//!   the localizer runs it, per update and per scan (with its update gate,
//!   the scans it keeps up with per second);
//! - the simulator's speed on the `inhouse` mapping route (1,081 beams);
//! - training seconds: the paper's recipe, and the same with the Eikonal
//!   term on every second surface sample (the default), in turns, the
//!   median of three runs each.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;

use crate::localizer::{Localizer, LocalizerConfig, MapInputs, ObservationKind};
use crate::peak::{self, FmaPeak};
use crate::scenario::suite;
use crate::session::sim_scan_odometry;
use enm::lane::SimdLevel;
use mcl::enm::Enm;
use sim::{Route, SimConfig, SimEvent, Simulation, World};

/// FLOP of one ENM query (SDF + PSDF, direction table; DESIGN §6).
pub const FLOP_PER_QUERY: f64 = 2450.0;

/// Beams per particle of the ENM likelihood (paper).
const BEAMS: f64 = 128.0;

/// What to measure.
#[derive(Clone, Debug, Default)]
pub struct BenchOptions {
    /// A smoke run: the small `box_room` world, short runs, a 1,000-iteration
    /// training, few repetitions (figures only show that each part runs).
    pub quick: bool,
    /// Skip the training figures.
    pub skip_training: bool,
    /// ENM model for the query and filter figures (`None`: the scenario
    /// cache's model of the drive's world, trained when missing).
    pub model: Option<PathBuf>,
}

/// What the quick and the full run differ in.
struct Plan {
    scenario: &'static str,
    mapping_s: f64,
    drive_s: f64,
    repeats: usize,
    /// Global updates timed per figure (their median): 60 in the full run,
    /// since the median of 20 moved by 10 % from run to run on a machine
    /// whose other work comes and goes.
    steady_updates: usize,
    tracking_updates: usize,
    train_iterations: Option<usize>,
    /// Trainings of each recipe, the recipes taking turns (the median is
    /// the figure: one training spreads over +-30 % on a busy machine).
    train_runs: usize,
}

impl Plan {
    fn new(quick: bool) -> Plan {
        if quick {
            Plan {
                scenario: "box_room_global",
                mapping_s: 10.0,
                drive_s: 4.0,
                repeats: 2,
                steady_updates: 3,
                tracking_updates: 20,
                train_iterations: Some(1000),
                train_runs: 1,
            }
        } else {
            Plan {
                scenario: "inhouse_seq1",
                mapping_s: 120.0,
                drive_s: 20.0,
                repeats: 5,
                steady_updates: 60,
                tracking_updates: 300,
                train_iterations: None,
                train_runs: 3,
            }
        }
    }
}

/// One scan of a recorded drive with the odometry and ground truth at its
/// stamp.
struct DriveScan {
    scan: sim::LaserScan,
    odom: mcl::Pose2,
    sweep: mcl::Pose2,
    truth: Option<mcl::Pose2>,
}

/// Measures every figure, with notes of its progress on stderr; returns the
/// FMA peak and the figures (the JSON summary).
pub fn measure(opts: &BenchOptions) -> Result<(FmaPeak, serde_json::Value)> {
    let plan = Plan::new(opts.quick);
    let threads = rayon::current_num_threads();
    eprintln!("measuring the FMA peak ...");
    let peak = peak::measure(plan.repeats.max(3));
    let best = peak.best();
    let sc = suite::load(plan.scenario)?;

    // The world as its file gives it (its own start pose and people).
    let world = World::load(&sc.world_spec)?;
    eprintln!("simulating the {} mapping route ...", world.name);
    let (sim_fig, mapping_scans) = bench_simulation(&world, plan.mapping_s, plan.repeats)?;
    let (training, training_stride_2) = if opts.skip_training {
        (None, None)
    } else {
        let stride_2 = enm::TrainConfig {
            eikonal_stride: 2,
            ..enm::TrainConfig::paper()
        };
        let [paper, stride_2] =
            bench_trainings(&mapping_scans, [enm::TrainConfig::paper(), stride_2], &plan)?;
        (Some(paper), Some(stride_2))
    };
    let enm = bench_model(opts, &sc, training.as_ref())?;
    eprintln!("ENM queries ...");
    let queries = bench_queries(&enm, plan.repeats, best, threads);

    let drive = record_drive(&sc, plan.drive_s)?;
    let mut maps = suite::maps_for(&sc, ObservationKind::LikelihoodField)?;
    maps.enm = Some(enm.clone());
    let mount = drive_mount(&sc)?;
    let mut filters = serde_json::Map::new();
    // The ENM on its baked map (the default) and on the network, then the
    // likelihood field.
    for (name, obs, baked_map) in [
        ("enm", ObservationKind::Enm, true),
        ("enm_network", ObservationKind::Enm, false),
        ("likelihood_field", ObservationKind::LikelihoodField, false),
    ] {
        eprintln!("filter updates: {name} ...");
        let cfg = LocalizerConfig {
            observation: obs,
            baked_map,
            ..sc.localizer.clone()
        };
        let f = bench_filter(&cfg, &maps, mount, &drive, &plan, best)?;
        filters.insert(name.to_string(), f);
    }
    let out = json!({
        "machine": {
            "threads": threads,
            "fma_peak_gflops": peak,
        },
        "simulation": sim_fig,
        "training": training.as_ref().map(|t| &t.figures),
        "training_eikonal_stride_2": training_stride_2.as_ref().map(|t| &t.figures),
        "enm_queries": queries,
        "filter": filters,
        "drive": { "scenario": plan.scenario, "scans": drive.len() },
    });
    Ok((peak, out))
}

/// Simulated seconds per wall second on the world's mapping route: the
/// median of `runs` runs (each a fraction of a second, so one alone is at
/// the mercy of the machine's other work), and the posed scans of the route.
fn bench_simulation(
    world: &World,
    seconds: f64,
    runs: usize,
) -> Result<(serde_json::Value, Vec<enm::PosedScan>)> {
    let route = Route::resolve(world, "mapping")?;
    let cfg = SimConfig {
        duration_s: seconds,
        ..SimConfig::default()
    };
    let mut walls = Vec::new();
    let mut recorded = None;
    for _ in 0..runs.max(1) {
        let mut sim = Simulation::new(world, route.clone(), cfg.clone())
            .context("setting up the mapping run")?;
        let mut scans = Vec::new();
        let mut gt = Vec::new();
        let t = Instant::now();
        let end = sim.end_ns();
        sim.step_until(end, |ev| match ev {
            SimEvent::Scan(s) => scans.push(crate::ros::scan_msg(s)),
            SimEvent::GroundTruth(g) => gt.push((g.stamp_ns, g.pose)),
            _ => {}
        });
        walls.push(t.elapsed().as_secs_f64());
        // Every run gives the same events.
        recorded.get_or_insert((
            sim.physics_time_ns() as f64 * 1e-9,
            sim.base_to_laser(),
            scans,
            gt,
        ));
    }
    let (simulated, mount, scans, gt) = recorded.context("no simulation run")?;
    let wall = median(walls.clone()).context("no simulation run")?;
    let beams = scans.first().map_or(0, |s| s.ranges.len());
    let rays: f64 = scans.iter().map(|s| s.ranges.len() as f64).sum();
    let track = crate::logs::PoseTrack::from_samples(gt);
    let posed = crate::dataset::posed_scans(&scans, &track, &mount).scans;
    let fig = json!({
        "world": world.name,
        "beams": beams,
        "simulated_s": simulated,
        "runs": walls.len(),
        "wall_s": wall,
        "x_real_time": simulated / wall,
        "rays_per_s": rays / wall,
    });
    Ok((fig, posed))
}

struct Training {
    figures: serde_json::Value,
    model: Enm,
}

/// Training times of the recipes `cfgs` (or of shorter runs of them,
/// `plan.train_iterations`): `plan.train_runs` rounds in which each recipe
/// trains once, in turn, so that a slow spell of the machine falls on both.
/// Each figure is the median of its recipe's runs, with every run's
/// seconds; the model is that of its first run.
fn bench_trainings<const N: usize>(
    scans: &[enm::PosedScan],
    mut cfgs: [enm::TrainConfig; N],
    plan: &Plan,
) -> Result<[Training; N]> {
    for cfg in &mut cfgs {
        if let Some(n) = plan.train_iterations {
            cfg.iterations = n;
        }
    }
    let mut runs: [Vec<f64>; N] = std::array::from_fn(|_| Vec::new());
    let mut models: [Option<Enm>; N] = std::array::from_fn(|_| None);
    for round in 0..plan.train_runs.max(1) {
        for (k, cfg) in cfgs.iter().enumerate() {
            eprintln!(
                "training an ENM, Eikonal stride {} (run {} of {}) ...",
                cfg.eikonal_stride,
                round + 1,
                plan.train_runs.max(1)
            );
            let bar = crate::progress::bar(cfg.iterations as u64, "train ENM");
            let t = Instant::now();
            let (model, _) = enm::train(scans, cfg, &mut |p| bar.set_position(p.iteration as u64))?;
            runs[k].push(t.elapsed().as_secs_f64());
            bar.finish_and_clear();
            models[k].get_or_insert(model);
        }
    }
    let mut out = Vec::with_capacity(N);
    for ((cfg, seconds), model) in cfgs.iter().zip(runs).zip(models) {
        out.push(Training {
            figures: json!({
                "iterations": cfg.iterations,
                "batch_rays": cfg.batch_rays,
                "seconds": median(seconds.clone()),
                "runs_s": seconds,
                "eikonal_stride": cfg.eikonal_stride,
                "full_length": plan.train_iterations.is_none(),
            }),
            model: model.context("a training run gave no model")?,
        });
    }
    out.try_into()
        .map_err(|_| anyhow::anyhow!("one figure per training recipe"))
}

/// The model for the query and filter figures.
fn bench_model(
    opts: &BenchOptions,
    sc: &crate::scenario::spec::Scenario,
    training: Option<&Training>,
) -> Result<Arc<Enm>> {
    if let Some(p) = &opts.model {
        return Ok(Arc::new(
            Enm::load(p).with_context(|| format!("loading the model {}", p.display()))?,
        ));
    }
    if opts.quick
        && let Some(t) = training
    {
        return Ok(Arc::new(t.model.clone()));
    }
    suite::maps_for(sc, ObservationKind::Enm)?
        .enm
        .context("the scenario gave no model")
}

/// Median of `f` over `n` runs, seconds.
fn median_seconds(n: usize, mut f: impl FnMut() -> f64) -> f64 {
    let mut v: Vec<f64> = (0..n.max(1)).map(|_| f()).collect();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// ENM queries per second on random points of the model's known area with
/// random directions: every PSDF, and truncated at 1 m.
fn bench_queries(
    enm: &Arc<Enm>,
    repeats: usize,
    peak: Option<f64>,
    threads: usize,
) -> serde_json::Value {
    let n = 1 << 20;
    let [x0, y0, x1, y1] = enm.bounds();
    let mut rng = mcl::rng::rng_from_seed(11);
    let (mut xs, mut ys, mut aa) = (Vec::with_capacity(n), Vec::new(), Vec::new());
    while xs.len() < n {
        let m = n;
        let cx: Vec<f32> = (0..m)
            .map(|_| x0 + (x1 - x0) * mcl::rng::uniform(&mut rng) as f32)
            .collect();
        let cy: Vec<f32> = (0..m)
            .map(|_| y0 + (y1 - y0) * mcl::rng::uniform(&mut rng) as f32)
            .collect();
        let mut s = vec![0.0f32; m];
        enm.sdf_batch(&cx, &cy, &mut s);
        for k in 0..m {
            if s[k] < enm::UNKNOWN_DISTANCE && xs.len() < n {
                xs.push(cx[k]);
                ys.push(cy[k]);
                aa.push((std::f64::consts::TAU * (mcl::rng::uniform(&mut rng) - 0.5)) as f32);
            }
        }
    }
    let (mut s, mut p) = (vec![0.0f32; n], vec![0.0f32; n]);
    let net_full = median_seconds(repeats, || {
        let t = Instant::now();
        enm.query_batch(&xs, &ys, &aa, &mut s, &mut p);
        t.elapsed().as_secs_f64()
    });
    let net_trunc = median_seconds(repeats, || {
        let t = Instant::now();
        enm.query_batch_truncated(&xs, &ys, &aa, 1.0, &mut s, &mut p);
        t.elapsed().as_secs_f64()
    });
    let q = n as f64;
    // The full query again on each instruction set this CPU has (from
    // AVX2 up), the levels taking turns so that the machine's drift falls
    // on each alike: the kernels' paths compared in the same run.
    let levels: Vec<(&str, SimdLevel)> =
        [("avx512", SimdLevel::Avx512), ("avx2", SimdLevel::Avx2Fma)]
            .into_iter()
            .filter(|&(_, l)| l <= enm::lane::detected_simd_level())
            .collect();
    let mut times = vec![Vec::new(); levels.len()];
    for _ in 0..repeats.max(9) {
        for (t, &(_, level)) in times.iter_mut().zip(&levels) {
            enm::lane::cap_simd_level(Some(level));
            let start = Instant::now();
            enm.query_batch(&xs, &ys, &aa, &mut s, &mut p);
            t.push(start.elapsed().as_secs_f64());
        }
    }
    enm::lane::cap_simd_level(None);
    let by_level: serde_json::Map<String, serde_json::Value> = levels
        .iter()
        .zip(times)
        .map(|(&(name, _), t)| (name.to_string(), json!(median(t).map(|t| q / t))))
        .collect();
    let share = |qps: f64| peak.map(|pk| qps * FLOP_PER_QUERY / 1e9 / pk);
    let baked = bench_baked(enm, &xs, &ys, &aa, repeats, q / net_full);
    json!({
        "baked": baked,
        "queries": n,
        "threads": threads,
        "simd_level": format!("{:?}", enm::lane::simd_level()),
        "network_per_s_by_simd_level": by_level,
        "network_per_s": q / net_full,
        "network_share_of_peak": share(q / net_full),
        "network_truncated_1m_per_s": q / net_trunc,
        "network_truncated_1m_share_of_peak": share(q / net_trunc),
    })
}

/// The baked map ([`enm::BakedEnm`], default lattice) of `enm`: bake
/// seconds, size, its queries per second on the same queries as the
/// network's (`network_per_s` measured beside), and its difference from the
/// network near surfaces.
fn bench_baked(
    enm: &Enm,
    xs: &[f32],
    ys: &[f32],
    aa: &[f32],
    repeats: usize,
    network_per_s: f64,
) -> serde_json::Value {
    let t = Instant::now();
    let baked = match enm::BakedEnm::bake(enm, enm::BakeConfig::default()) {
        Ok(b) => b,
        Err(e) => return json!({ "error": e.to_string() }),
    };
    let bake_s = t.elapsed().as_secs_f64();
    let n = xs.len();
    let (mut s, mut p) = (vec![0.0f32; n], vec![0.0f32; n]);
    let full = median_seconds(repeats, || {
        let t = Instant::now();
        baked.query_batch(xs, ys, aa, &mut s, &mut p);
        t.elapsed().as_secs_f64()
    });
    let trunc = median_seconds(repeats, || {
        let t = Instant::now();
        baked.query_batch_truncated(xs, ys, aa, 1.0, &mut s, &mut p);
        t.elapsed().as_secs_f64()
    });
    let cfg = baked.config();
    json!({
        "subdivision": cfg.subdivision,
        "directions": cfg.directions,
        "node_spacing_m": baked.spacing(),
        "bytes": baked.bytes(),
        "bake_s": bake_s,
        "per_s": n as f64 / full,
        "truncated_1m_per_s": n as f64 / trunc,
        "speedup_over_network": n as f64 / full / network_per_s,
        "error_against_network": baked.error_against(enm),
    })
}

/// The base_link -> laser mount of the scenario's robot.
fn drive_mount(sc: &crate::scenario::spec::Scenario) -> Result<mcl::Pose2> {
    let sim = Simulation::new(&sc.world, sc.route.clone(), sc.sim_config(0))?;
    Ok(sim.base_to_laser())
}

/// The first `seconds` of the scenario's drive (seed 0): scans with the
/// odometry, the sweep motion and the ground truth at their stamps.
fn record_drive(sc: &crate::scenario::spec::Scenario, seconds: f64) -> Result<Vec<DriveScan>> {
    let mut cfg = sc.sim_config(0);
    cfg.duration_s = seconds.min(sc.duration_s);
    let mut sim = Simulation::new(&sc.world, sc.route.clone(), cfg)?;
    let (mut odom, mut gt) = (None, None);
    let mut out = Vec::new();
    let mut pending: Vec<sim::LaserScan> = Vec::new();
    let end = sim.end_ns();
    let slice = 25_000_000u64;
    let mut t = 0;
    while t < end {
        t = (t + slice).min(end);
        sim.step_until(t, |ev| match ev {
            SimEvent::Odometry(o) => odom = Some(*o),
            SimEvent::GroundTruth(g) => gt = Some(*g),
            SimEvent::Scan(s) => pending.push(s.clone()),
            _ => {}
        });
        for s in pending.drain(..) {
            let Some(o) = odom else { continue };
            let (odom, sweep) = sim_scan_odometry(&o, &s);
            let truth = gt
                .filter(|g: &sim::OdomSample| g.stamp_ns == s.stamp_ns)
                .map(|g| g.pose);
            out.push(DriveScan {
                odom,
                sweep,
                truth,
                scan: s,
            });
        }
    }
    anyhow::ensure!(out.len() > 2, "the drive produced no scans");
    Ok(out)
}

/// The observation updates of a run of a localizer over a drive.
#[derive(Default)]
struct Updates {
    /// Seconds of each counted update.
    seconds: Vec<f64>,
    /// Particles of each counted update.
    particles: Vec<f64>,
    /// Scans from the first counted update to the last (the update gate
    /// skips the observation step for some of them).
    scans: usize,
    /// Filter seconds of those scans, skipped ones included.
    scan_seconds: f64,
}

/// The observation updates of `loc` over `drive` (repeated up to four
/// times), from update `skip` on, at most `take` of them, counting only
/// updates that start in the global phase when `global_only`.
fn update_seconds(
    loc: &mut Localizer,
    drive: &[DriveScan],
    skip: usize,
    take: usize,
    global_only: bool,
) -> Result<Updates> {
    let mut u = Updates::default();
    let mut updates = 0;
    for d in drive.iter().cycle().take(drive.len() * 4) {
        let step = loc.step(&d.scan, d.odom, Some(d.sweep))?;
        if global_only && step.phase != mcl::Phase::Global {
            break;
        }
        if updates >= skip {
            u.scans += 1;
            u.scan_seconds += step.seconds;
        }
        if !step.updated {
            continue;
        }
        updates += 1;
        if updates > skip {
            u.seconds.push(step.seconds);
            u.particles.push(step.particles as f64);
        }
        if u.seconds.len() >= take {
            break;
        }
    }
    Ok(u)
}

/// Filter update rates of one configuration: first global update, steady
/// global search, tracking.
fn bench_filter(
    cfg: &LocalizerConfig,
    maps: &MapInputs,
    mount: mcl::Pose2,
    drive: &[DriveScan],
    plan: &Plan,
    peak: Option<f64>,
) -> Result<serde_json::Value> {
    let n_global = cfg.particles;
    let mut first = Vec::new();
    for r in 0..plan.repeats {
        let mut loc = Localizer::new(cfg, maps, mount, r as u64)?;
        first.extend(update_seconds(&mut loc, drive, 0, 1, true)?.seconds);
    }
    // Steady state at the full count: held at the global one (no KLD bound,
    // no shrink), so the search stays in its global phase.
    let mut loc = Localizer::new_with(cfg, maps, mount, 0, |f| {
        f.count = mcl::CountPolicy::Fixed;
        f.tracking.particles = f.global_search.particles;
        f.global_search.kld = None;
    })?;
    let steady = update_seconds(&mut loc, drive, 5, plan.steady_updates, true)?.seconds;
    // The search as the localizer runs it: the global updates after the
    // first, with the count and the update gate that the configuration
    // gives them, and the scans it keeps up with.
    let mut loc = Localizer::new(cfg, maps, mount, 0)?;
    let search = update_seconds(&mut loc, drive, 1, plan.steady_updates, true)?;
    let search_scans_hz =
        (search.scan_seconds > 0.0).then(|| search.scans as f64 / search.scan_seconds);
    let (search_n, search_scans) = (search.particles, search.scans);
    let search = search.seconds;
    let truth = drive
        .iter()
        .find_map(|d| d.truth)
        .context("the drive has no ground truth")?;
    let tcfg = LocalizerConfig {
        initial_pose: Some([truth.x, truth.y, truth.yaw]),
        ..cfg.clone()
    };
    let mut loc = Localizer::new(&tcfg, maps, mount, 0)?;
    let tracking = update_seconds(&mut loc, drive, 10, plan.tracking_updates, false)?.seconds;
    let n_tracking = loc.filter().len();
    let hz = |v: Vec<f64>| median(v).map(|s| 1.0 / s);
    let search_updates = search.len();
    let (f, s, t, g) = (hz(first), hz(steady), hz(tracking), hz(search));
    let share = |hz: Option<f64>, n: usize| match (hz, peak) {
        (Some(h), Some(p)) if cfg.observation == ObservationKind::Enm => {
            Some(h * n as f64 * BEAMS * FLOP_PER_QUERY / 1e9 / p)
        }
        _ => None,
    };
    Ok(json!({
        "global_particles": n_global,
        "tracking_particles": n_tracking,
        "global_first_hz": f,
        "global_steady_hz": s,
        "tracking_hz": t,
        "search_hz": g,
        "search_particles_median": median(search_n),
        "search_updates": search_updates,
        "search_scans": search_scans,
        "search_scans_hz": search_scans_hz,
        "global_steady_paper_equivalent_share_of_peak": share(s, n_global),
        "tracking_paper_equivalent_share_of_peak": share(t, n_tracking),
    }))
}
