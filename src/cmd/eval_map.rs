//! `enmbench eval-map`: compare an ENM with the world's exact geometry (SDF
//! and PSDF errors near surfaces, sign accuracy, size, query throughput),
//! write images and a JSON summary. Definitions in [`crate::evalmap`].

use crate::evalmap::{self, EvalConfig, EvalReport};
use crate::progress;
use crate::summary::write_summary;
use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use enm::Enm;
use serde_json::json;
use std::path::PathBuf;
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
    if !args.model.exists() {
        bail!(
            "model file {} does not exist; pass the .enm.safetensors file written by `enmbench train`",
            args.model.display()
        );
    }
    // As one message: enm's I/O error shows its cause and also keeps it as
    // the source, which the printed chain would repeat.
    let model = Enm::load(&args.model)
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| {
            format!(
                "cannot load the ENM model {}; pass a file written by `enmbench train`",
                args.model.display()
            )
        })?;
    let file_bytes = std::fs::metadata(&args.model)
        .with_context(|| format!("reading {}", args.model.display()))?
        .len();
    let world = sim::World::load(&args.world)?;
    let geometry = &world.geometry;
    if geometry.shapes().is_empty() {
        return Err(evalmap::EvalError::EmptyWorld.into());
    }
    let mut bounds = geometry.bounds();
    if let Some(r) = &args.region {
        if r.len() != 4 {
            bail!("--region takes 4 numbers min_x,min_y,max_x,max_y (metres), got {r:?}");
        }
        let lo = sim::DVec2::new(r[0].max(bounds.0.x), r[1].max(bounds.0.y));
        let hi = sim::DVec2::new(r[2].min(bounds.1.x), r[3].min(bounds.1.y));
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
        bounds = (lo, hi);
    }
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
            world.name,
            bounds.0.x,
            bounds.0.y,
            bounds.1.x,
            bounds.1.y
        );
    }
    // Before any work: the directory is created, must be writable and not the model.
    crate::outputs::prepare_dirs(&[&args.model], &[&args.out])?;

    // SDF band points.
    let bar = progress::bar(cfg.band_points as u64, "exact sdf");
    let mut band_pts = evalmap::sample_band_points(
        geometry,
        bounds,
        cfg.band,
        cfg.band_points,
        cfg.seed,
        &|n| bar.inc(n),
    );
    bar.finish_and_clear();
    if band_pts.xs.len() < cfg.band_points {
        eprintln!(
            "warning: only {} of {} band points found in {} candidates (surfaces cover little of the world)",
            band_pts.xs.len(),
            cfg.band_points,
            band_pts.candidates
        );
    }
    if world.mapping_route.len() >= 2 {
        let viewpoints = evalmap::sample_polyline(&world.mapping_route, 0.5);
        let bar = progress::bar(band_pts.xs.len() as u64, "visibility");
        band_pts.view =
            evalmap::view_quality(geometry, &viewpoints, &band_pts, cfg.max_range, &|n| {
                bar.inc(n)
            });
        bar.finish_and_clear();
    }
    let sdf = evalmap::sdf_metrics(&model, &band_pts, cfg.band, cfg.sign_min);

    // PSDF ray samples.
    let bar = progress::bar(cfg.poses as u64, "rays");
    let psdf_pts = evalmap::sample_psdf_points(geometry, bounds, &cfg, &|n| bar.inc(n));
    bar.finish_and_clear();
    let psdf = evalmap::psdf_metrics(&model, &psdf_pts);

    // Throughput of the batched kernel on the ray samples.
    let (xs, ys, angles) = evalmap::psdf_queries(&psdf_pts);
    let qps = evalmap::query_throughput(&model, &xs, &ys, &angles, cfg.throughput_reps);

    // Images.
    let raster_rows = ((bounds.1.y - bounds.0.y) / cfg.pixel).ceil().max(1.0) as u64;
    let bar = progress::bar(raster_rows, "images");
    let raster = evalmap::rasterize(&model, geometry, bounds, cfg.pixel, &|n| bar.inc(n));
    bar.finish_and_clear();
    evalmap::write_images(&raster, &args.out, cfg.sdf_clip, cfg.error_clip, cfg.band)?;

    let g = model.network().geom;
    let report = EvalReport {
        sdf_mae_cm: sdf.free_side.mae.map(|m| 100.0 * m),
        sdf_mae_two_sided_cm: sdf.two_sided.mae.map(|m| 100.0 * m),
        sign_accuracy: sdf.sign.accuracy,
        sdf_mae_seen_cm: sdf
            .free_side_seen
            .as_ref()
            .and_then(|st| st.mae)
            .map(|m| 100.0 * m),
        phantom_fraction: evalmap::phantom_fraction(&raster, cfg.band),
        psdf_mae_cm: psdf.errors.mae.map(|m| 100.0 * m),
        sdf_unknown_fraction: sdf.free_side.unknown_fraction,
        psdf_unknown_fraction: psdf.errors.unknown_fraction,
        model_file_kb: file_bytes as f64 / 1024.0,
        param_count: model.param_count(),
        param_kb: model.param_count() as f64 * 4.0 / 1024.0,
        grid: (g.nx, g.ny, g.res),
        known_cell_fraction: model.known_fraction(),
        queries_per_second: qps,
        throughput_known_fraction: 1.0 - psdf.errors.unknown_fraction,
        sdf,
        psdf,
        image_pixel: raster.pixel,
        image_size: (raster.width, raster.height),
    };
    let seconds = started.elapsed().as_secs_f64();

    let s = &report.sdf;
    println!(
        "eval-map: {} vs world `{}` (seed {})",
        args.model.display(),
        world.name,
        cfg.seed
    );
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
