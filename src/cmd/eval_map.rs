//! `enmbench eval-map`: compare an ENM with the world's exact geometry (SDF
//! and PSDF errors near surfaces, sign accuracy, size, query throughput),
//! write images and a JSON summary. The command reads and checks its
//! arguments and prints; the evaluation and its definitions are in
//! [`crate::evalmap`].

use crate::evalmap::{self, EvalConfig, EvalReport, StageProgress};
use crate::progress;
use crate::summary::write_summary;
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use enm::Enm;
use serde_json::json;
use sim::{DVec2, World};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `enmbench eval-map`.
#[derive(Debug, Args)]
pub struct EvalMapArgs {
    /// Trained model (safetensors).
    #[arg(long)]
    pub model: PathBuf,
    /// World the model was trained in: a built-in name or a path.
    #[arg(long)]
    pub world: String,
    /// Output directory for the images and the JSON summary.
    #[arg(long, default_value = "eval-map")]
    pub out: PathBuf,
    /// Seed of the point, pose and ray-direction draws.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Half-width of the surface band, metres.
    #[arg(long, default_value_t = 0.25)]
    pub band: f64,
    /// Points near surfaces (|exact SDF| <= band) for the SDF metrics (at most 10 million).
    #[arg(long, default_value_t = 200_000)]
    pub band_points: usize,
    /// Random free poses for the PSDF metric.
    #[arg(long, default_value_t = 400)]
    pub poses: usize,
    /// Rays per pose for the PSDF metric (poses x rays at most 10 million).
    #[arg(long, default_value_t = 128)]
    pub rays_per_pose: usize,
    /// Image pixel size, metres.
    #[arg(long, default_value_t = 0.02)]
    pub pixel: f64,
    /// Evaluate only inside this map-frame rectangle `min_x,min_y,max_x,max_y` (metres), e.g.
    /// to zoom the images on one room with a finer --pixel. Default: the world's bounds.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub region: Option<Vec<f64>>,
}

/// Most surface-band points (`--band-points`) an evaluation draws.
pub const MAX_BAND_POINTS: usize = 10_000_000;
/// Most PSDF rays (`--poses` x `--rays-per-pose`) an evaluation casts.
pub const MAX_RAYS: usize = 10_000_000;

/// A stage of the evaluation shows as a progress bar.
impl StageProgress for indicatif::ProgressBar {
    fn inc(&self, n: u64) {
        indicatif::ProgressBar::inc(self, n);
    }
    fn finish(&self) {
        self.finish_and_clear();
    }
}

fn cm(v: Option<f64>) -> String {
    v.map(|m| format!("{:.2} cm", 100.0 * m))
        .unwrap_or_else(|| "n/a".into())
}

fn pct(v: Option<f64>) -> String {
    v.map(|a| format!("{:.2} %", 100.0 * a))
        .unwrap_or_else(|| "n/a".into())
}

pub fn run(args: EvalMapArgs) -> Result<()> {
    let started = Instant::now();
    let cfg = eval_config(&args)?;
    let (model, file_bytes) = load_model(&args.model)?;
    let world = World::load(&args.world)?;
    if world.geometry.shapes().is_empty() {
        return Err(evalmap::EvalError::EmptyWorld.into());
    }
    let bounds = region_bounds(&world, args.region.as_deref())?;
    check_model_overlaps(&model, &world.name, bounds)?;
    // Before any work: the directory is created, must be writable and not the model.
    crate::outputs::prepare_dirs(&[&args.model], &[&args.out])?;

    let evaluation = evalmap::evaluate(
        &model,
        &world,
        bounds,
        &cfg,
        file_bytes,
        &args.out,
        progress::bar,
    )?;
    if evaluation.band_points_found < cfg.band_points {
        eprintln!(
            "warning: only {} of {} band points found in {} candidates (surfaces cover little of the world)",
            evaluation.band_points_found, cfg.band_points, evaluation.band_candidates
        );
    }
    let report = evaluation.report;
    let seconds = started.elapsed().as_secs_f64();

    println!(
        "eval-map: {} vs world `{}` (seed {})",
        args.model.display(),
        world.name,
        cfg.seed
    );
    print_report(&report, &cfg);
    let json_path = args.out.join("eval-map.json");
    let summary = json!({
        "command": "eval-map",
        "model": args.model,
        "world": world.name,
        "region": [bounds.0.x, bounds.0.y, bounds.1.x, bounds.1.y],
        "config": cfg,
        "seconds": seconds,
        "images": {
            "pred": args.out.join(evalmap::IMAGE_PRED),
            "exact": args.out.join(evalmap::IMAGE_EXACT),
            "error": args.out.join(evalmap::IMAGE_ERROR),
        },
        "report": report,
    });
    write_summary(&json_path, &summary)?;
    println!(
        "wrote {} and 3 images in {:.1} s",
        json_path.display(),
        seconds
    );
    if report.sdf_mae_cm.is_none() {
        bail!(
            "the model knows none of the points near the surfaces of world `{}`: was it trained in this world?",
            world.name
        );
    }
    Ok(())
}

/// The evaluation settings of the arguments, checked (also against
/// [`MAX_BAND_POINTS`] and [`MAX_RAYS`]).
fn eval_config(args: &EvalMapArgs) -> Result<EvalConfig> {
    let cfg = EvalConfig {
        seed: args.seed,
        band: args.band,
        band_points: args.band_points,
        poses: args.poses,
        rays_per_pose: args.rays_per_pose,
        pixel: args.pixel,
        ..EvalConfig::default()
    };
    cfg.validate()?;
    if cfg.band_points > MAX_BAND_POINTS {
        bail!(
            "--band-points {} is more than the limit of {MAX_BAND_POINTS}; use fewer points",
            cfg.band_points
        );
    }
    let rays = cfg.poses.saturating_mul(cfg.rays_per_pose);
    if rays > MAX_RAYS {
        bail!(
            "--poses {} x --rays-per-pose {} = {rays} rays, more than the limit of {MAX_RAYS}; \
             use fewer poses or rays per pose",
            cfg.poses,
            cfg.rays_per_pose
        );
    }
    Ok(cfg)
}

/// Loads the model file `path`; returns it with the file's size in bytes.
fn load_model(path: &Path) -> Result<(Enm, u64)> {
    if !path.exists() {
        bail!(
            "model file {} does not exist; pass the .enm.safetensors file written by `enmbench train`",
            path.display()
        );
    }
    // As one message: enm's I/O error shows its cause and also keeps it as
    // the source, which the printed chain would repeat.
    let model = Enm::load(path)
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| {
            format!(
                "cannot load the ENM model {}; pass a file written by `enmbench train`",
                path.display()
            )
        })?;
    let file_bytes = std::fs::metadata(path)
        .with_context(|| format!("reading {}", path.display()))?
        .len();
    Ok((model, file_bytes))
}

/// The evaluated rectangle (min, max corners; `map` frame, metres): the
/// world's bounds, cut to `--region` when given.
fn region_bounds(world: &World, region: Option<&[f64]>) -> Result<(DVec2, DVec2)> {
    let bounds = world.geometry.bounds();
    let Some(r) = region else {
        return Ok(bounds);
    };
    if r.len() != 4 {
        bail!("--region takes 4 numbers min_x,min_y,max_x,max_y (metres), got {r:?}");
    }
    let lo = DVec2::new(r[0].max(bounds.0.x), r[1].max(bounds.0.y));
    let hi = DVec2::new(r[2].min(bounds.1.x), r[3].min(bounds.1.y));
    if !(r.iter().all(|v| v.is_finite()) && hi.x > lo.x && hi.y > lo.y) {
        bail!(
            "--region {r:?} does not overlap world `{}` ({:.2}, {:.2}) .. ({:.2}, {:.2}) m; \
             give min_x,min_y,max_x,max_y in metres",
            world.name,
            bounds.0.x,
            bounds.0.y,
            bounds.1.x,
            bounds.1.y
        );
    }
    Ok((lo, hi))
}

/// Fails when the model's grid misses the evaluated rectangle `bounds`
/// (metres) of world `world_name`: it was trained elsewhere.
fn check_model_overlaps(model: &Enm, world_name: &str, bounds: (DVec2, DVec2)) -> Result<()> {
    let mb = model.bounds();
    if (mb[2] as f64) < bounds.0.x
        || (mb[0] as f64) > bounds.1.x
        || (mb[3] as f64) < bounds.0.y
        || (mb[1] as f64) > bounds.1.y
    {
        bail!(
            "the model's grid [{:.2}, {:.2}] .. [{:.2}, {:.2}] m does not overlap world `{}` \
             ({:.2}, {:.2}) .. ({:.2}, {:.2}) m: was it trained in another world?",
            mb[0],
            mb[1],
            mb[2],
            mb[3],
            world_name,
            bounds.0.x,
            bounds.0.y,
            bounds.1.x,
            bounds.1.y
        );
    }
    Ok(())
}

/// Prints the metrics table and the free-side breakdowns.
fn print_report(report: &EvalReport, cfg: &EvalConfig) {
    let s = &report.sdf;
    println!("  {:<44} {:>12}", "metric", "value");
    let rows: Vec<(String, String)> = vec![
        (
            format!("SDF MAE, free side 0 < s <= {} m", cfg.band),
            cm(s.free_side.mae),
        ),
        (
            format!("SDF MAE, two-sided |s| <= {} m", cfg.band),
            cm(s.two_sided.mae),
        ),
        ("SDF MAE, inside solids".into(), cm(s.occupied_side.mae)),
        (
            "SDF MAE, free side, surfaces seen from route".into(),
            cm(report.sdf_mae_seen_cm.map(|c| c / 100.0)),
        ),
        ("SDF abs error p90, free side".into(), cm(s.free_side.p90)),
        (
            format!("sign accuracy, {} <= |s| <= {} m", cfg.sign_min, cfg.band),
            pct(s.sign.accuracy),
        ),
        (
            "PSDF MAE, t <= band before the hit".into(),
            cm(report.psdf.errors.mae),
        ),
        ("PSDF abs error p90".into(), cm(report.psdf.errors.p90)),
        (
            format!("phantom obstacles (exact > {} m)", cfg.band),
            pct(report.phantom_fraction),
        ),
        (
            "unknown band points (free side)".into(),
            pct(Some(s.free_side.unknown_fraction)),
        ),
        (
            "unknown PSDF samples".into(),
            pct(Some(report.psdf.errors.unknown_fraction)),
        ),
        (
            "model file".into(),
            format!("{:.1} KiB", report.model_file_kb),
        ),
        (
            "parameters".into(),
            format!("{} ({:.1} KiB)", report.param_count, report.param_kb),
        ),
        (
            "query_batch throughput (median)".into(),
            format!("{:.2} M/s", report.queries_per_second / 1e6),
        ),
    ];
    for (k, v) in &rows {
        println!("  {k:<44} {v:>12}");
    }
    print_baked(report);
    print_breakdowns(s);
}

/// The baked map's lines: its size and errors against the exact geometry
/// (beside the network's above) and against the network.
fn print_baked(report: &EvalReport) {
    let Some(b) = &report.baked else {
        println!("  baked map: too large to bake; the localizer queries the network");
        return;
    };
    let a = &b.against_network;
    let mm = |m: f64| format!("{:.1}", 1e3 * m);
    println!(
        "  baked map ({:.0} mm nodes, {} directions, {:.1} MiB, {:.2} s): SDF MAE {}, PSDF MAE {}",
        1e3 * b.node_spacing_m,
        b.directions,
        b.bytes as f64 / (1 << 20) as f64,
        b.bake_s,
        cm(b.sdf_mae_cm.map(|c| c / 100.0)),
        cm(b.psdf_mae_cm.map(|c| c / 100.0)),
    );
    println!(
        "  baked map - network within 0.25 m of surfaces, mm: SDF mean {} / p99 {} / max {}, \
         PSDF mean {} / p99 {} / max {}",
        mm(a.sdf_mean_m),
        mm(a.sdf_p99_m),
        mm(a.sdf_max_m),
        mm(a.psdf_mean_m),
        mm(a.psdf_p99_m),
        mm(a.psdf_max_m)
    );
}

/// Prints the free-side MAE by exact distance, near corners, by view from
/// the mapping route and by nearest solid.
fn print_breakdowns(s: &evalmap::SdfMetrics) {
    println!(
        "  free-side MAE by exact distance: {}",
        s.free_side_by_distance
            .iter()
            .map(|(lo, hi, st)| format!("[{:.0},{:.0}) cm {}", 100.0 * lo, 100.0 * hi, cm(st.mae)))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "  free-side MAE near corners (within band): {} ({} points), elsewhere: {} ({} points)",
        cm(s.free_side_near_corner.mae),
        s.free_side_near_corner.points,
        cm(s.free_side_away_from_corners.mae),
        s.free_side_away_from_corners.points
    );
    if !s.free_side_by_view.is_empty() {
        println!(
            "  free-side MAE by view from the mapping route: {}",
            s.free_side_by_view
                .iter()
                .map(|(k, st)| format!(
                    "{k} {} (bias {:+.2} cm, {} points)",
                    cm(st.mae),
                    100.0 * st.bias.unwrap_or(f64::NAN),
                    st.points
                ))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    println!(
        "  free-side MAE by nearest solid: {}",
        s.free_side_by_kind
            .iter()
            .map(|(k, st)| format!("{k} {}", cm(st.mae)))
            .collect::<Vec<_>>()
            .join(", ")
    );
}
