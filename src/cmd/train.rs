//! `enmbench train`: fit an ENM to posed scans from MCAP logs or ENM-MCL JSON.

use crate::cli::TrainArgs;
use crate::dataset::{DatasetOptions, load};
use crate::progress;
use crate::summary::{summary_path, write_summary};
use anyhow::{Result, bail};
use enm::{TrainConfig, train};
use serde_json::json;

pub fn run(args: TrainArgs) -> Result<()> {
    let mut cfg = TrainConfig {
        iterations: args.iterations,
        batch_rays: args.batch_rays,
        frame_step: args.frame_step,
        seed: args.seed,
        ..TrainConfig::default()
    };
    cfg.model.grid_res = args.grid_res;
    if args.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    let opts = DatasetOptions {
        scan_topic: args.scan_topic.clone(),
        pose_topic: args.pose_topic.clone(),
        base_frame: args.base_frame.clone(),
    };
    let mut scans = Vec::new();
    for input in &args.input {
        let loaded = load(input, &opts)?;
        if loaded.without_pose > 0 {
            eprintln!(
                "warning: {}: {} scans have no pose on {} at their time and were skipped",
                input.display(),
                loaded.without_pose,
                opts.pose_topic
            );
        }
        scans.extend(loaded.scans);
    }
    eprintln!(
        "training on {} scans (every {}th used), {} iterations x {} rays",
        scans.len(),
        cfg.frame_step,
        cfg.iterations,
        cfg.batch_rays
    );
    let bar = progress::bar(cfg.iterations as u64, "train");
    let (model, report) = train(&scans, &cfg, &mut |p| {
        bar.set_position(p.iteration as u64);
        if p.iteration % 10 == 0 || p.iteration == p.iterations {
            bar.set_message(format!(
                "loss {:.4} (bce {:.4} l1 {:.4} eik {:.4})",
                p.loss.total, p.loss.bce, p.loss.smooth_l1, p.loss.eikonal
            ));
        }
    })?;
    bar.finish_and_clear();
    model.save(&args.out)?;
    let l = report.final_loss;
    println!(
        "trained {} iterations in {:.1} s: loss {:.5} (bce {:.5}, smooth-l1 {:.5}, eikonal {:.5}); \
         grid {}x{}, {:.1}% known, {} dead-start restarts -> {}",
        report.iterations,
        report.seconds,
        l.total,
        l.bce,
        l.smooth_l1,
        l.eikonal,
        report.grid_size[0],
        report.grid_size[1],
        100.0 * report.known_fraction,
        report.restarts,
        args.out.display()
    );
    let summary = json!({
        "command": "train",
        "inputs": args.input,
        "model": args.out,
        "recipe": cfg,
        "report": report,
    });
    write_summary(&summary_path(&args.out), &summary)
}
