//! `enmbench train`: fit an ENM to posed scans from MCAP logs or ENM-MCL JSON.

use crate::cli::TrainArgs;
use crate::dataset::{DatasetOptions, load};
use crate::outputs::{self, Batch};
use crate::progress;
use crate::summary::summary_for;
use anyhow::{Result, bail};
use enm::{TrainConfig, train};
use serde_json::json;

pub fn run(args: TrainArgs) -> Result<()> {
    let mut cfg = TrainConfig {
        iterations: args.iterations,
        batch_rays: args.batch_rays,
        frame_step: args.frame_step,
        eikonal_stride: args.eikonal_stride,
        seed: args.seed,
        ..TrainConfig::default()
    };
    cfg.model.grid_res = args.grid_res;
    if args.iterations == 0 {
        bail!("--iterations must be at least 1");
    }
    cfg.validate()?;
    // Outputs are checked before the (long) training: not an input, directory writable.
    let summary_out = summary_for(&args.out);
    let mut outs = vec![args.out.as_path()];
    outs.extend(summary_out.as_deref());
    let ins: Vec<&std::path::Path> = args.input.iter().map(|p| p.as_path()).collect();
    outputs::check_files(&ins, &outs)?;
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
    // The model and its summary appear together, or neither does.
    let mut batch = Batch::default();
    batch.bytes(&args.out, &model.to_bytes()?)?;
    let summary = json!({
        "command": "train",
        "inputs": args.input,
        "model": args.out,
        "recipe": cfg,
        "report": report,
    });
    if let Some(p) = &summary_out {
        batch.json(p, &summary)?;
    }
    batch.commit()?;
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
    Ok(())
}
