//! `enmbench bench`: the arguments and the table of the speed figures
//! ([`crate::bench`]).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::bench::{self, BenchOptions, FLOP_PER_QUERY};
use crate::peak::FmaPeak;
use crate::summary::write_summary;

/// Arguments of `enmbench bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// JSON file for the figures.
    #[arg(long, default_value = "bench.json")]
    pub out: PathBuf,
    /// Skip the training figures (the paper's recipe, and with the Eikonal
    /// term on every second surface sample; about 70 s on two cores).
    #[arg(long)]
    pub skip_training: bool,
    /// A smoke run: the small `box_room` world, short runs, a 1,000-iteration
    /// training, few repetitions (figures only show that each part runs).
    #[arg(long)]
    pub quick: bool,
    /// ENM model for the query and filter figures (default: the scenario
    /// cache's model of the drive's world, trained when missing).
    #[arg(long)]
    pub model: Option<PathBuf>,
}

/// Runs the benchmark, prints the table and writes the JSON figures.
pub fn run(args: BenchArgs) -> Result<()> {
    let opts = BenchOptions {
        quick: args.quick,
        skip_training: args.skip_training,
        model: args.model.clone(),
    };
    let (peak, out) = bench::measure(&opts)?;
    print_table(&peak, &out);
    write_summary(&args.out, &out)?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

fn print_table(peak: &FmaPeak, v: &serde_json::Value) {
    let g = |x: &serde_json::Value| x.as_f64().map_or("-".to_string(), |f| format!("{f:.1}"));
    println!(
        "FMA peak, one thread: AVX2 {} GFLOP/s, AVX-512 {} GFLOP/s",
        peak.avx2_gflops.map_or("-".into(), |p| format!("{p:.1}")),
        peak.avx512_gflops.map_or("-".into(), |p| format!("{p:.1}"))
    );
    let s = &v["simulation"];
    println!(
        "simulation ({}, {} beams): {} x real time, {} M rays/s (median of {} runs)",
        s["world"].as_str().unwrap_or("?"),
        s["beams"],
        g(&s["x_real_time"]),
        s["rays_per_s"]
            .as_f64()
            .map_or("-".into(), |r| format!("{:.2}", r / 1e6)),
        s["runs"]
    );
    for key in ["training", "training_eikonal_stride_2"] {
        if let Some(t) = v[key].as_object() {
            let paper = if t["eikonal_stride"] == 1 {
                ", the paper's recipe"
            } else if t["eikonal_stride"] == enm::TrainConfig::default().eikonal_stride {
                ", the default"
            } else {
                ""
            };
            let runs: Vec<String> = t["runs_s"]
                .as_array()
                .map(|r| r.iter().map(g).collect())
                .unwrap_or_default();
            println!(
                "training (Eikonal stride {}{paper}): {} iterations in {} s (median of {}: {})",
                t["eikonal_stride"],
                t["iterations"],
                g(&t["seconds"]),
                runs.len(),
                runs.join(", ")
            );
        }
    }
    let q = &v["enm_queries"];
    println!(
        "ENM queries ({} threads): {:.2} M/s ({:.0}% of the one-thread peak at {FLOP_PER_QUERY} FLOP \
         each); truncated at 1 m {:.2} M/s",
        q["threads"],
        q["network_per_s"].as_f64().unwrap_or(0.0) / 1e6,
        100.0 * q["network_share_of_peak"].as_f64().unwrap_or(0.0),
        q["network_truncated_1m_per_s"].as_f64().unwrap_or(0.0) / 1e6,
    );
    if let Some(levels) = q["network_per_s_by_simd_level"].as_object() {
        let each: Vec<String> = levels
            .iter()
            .map(|(name, r)| format!("{name} {:.2} M/s", r.as_f64().unwrap_or(0.0) / 1e6))
            .collect();
        println!(
            "ENM queries by instruction set (default {}): {}",
            q["simd_level"].as_str().unwrap_or("?"),
            each.join(", ")
        );
    }
    print_baked(&q["baked"]);
    println!(
        "{:<18} {:>10} {:>13} {:>14} {:>10} {:>22} {:>13}",
        "filter (Hz)",
        "particles",
        "global first",
        "global steady",
        "tracking",
        "search (particles)",
        "search scans"
    );
    if let Some(f) = v["filter"].as_object() {
        for (name, r) in f {
            println!(
                "{:<18} {:>10} {:>13} {:>14} {:>10} {:>12} ({:>7}) {:>13}",
                name,
                r["global_particles"],
                g(&r["global_first_hz"]),
                g(&r["global_steady_hz"]),
                g(&r["tracking_hz"]),
                g(&r["search_hz"]),
                g(&r["search_particles_median"]),
                g(&r["search_scans_hz"]),
            );
        }
    }
}

/// The baked map's line: size, speed against the network, error.
fn print_baked(b: &serde_json::Value) {
    if let Some(e) = b["error"].as_str() {
        println!("baked ENM: {e}");
        return;
    }
    let mm = |k: &str| b["error_against_network"][k].as_f64().unwrap_or(f64::NAN) * 1e3;
    println!(
        "baked ENM ({:.0} mm nodes, {} directions, {:.1} MiB, baked in {:.2} s): {:.2} M/s, {:.2}x the \
         network; truncated at 1 m {:.2} M/s",
        b["node_spacing_m"].as_f64().unwrap_or(0.0) * 1e3,
        b["directions"],
        b["bytes"].as_f64().unwrap_or(0.0) / (1 << 20) as f64,
        b["bake_s"].as_f64().unwrap_or(0.0),
        b["per_s"].as_f64().unwrap_or(0.0) / 1e6,
        b["speedup_over_network"].as_f64().unwrap_or(0.0),
        b["truncated_1m_per_s"].as_f64().unwrap_or(0.0) / 1e6,
    );
    println!(
        "baked ENM against the network within 0.25 m of surfaces: SDF mean {:.1} / p99 {:.1} / max \
         {:.1} mm, PSDF mean {:.1} / p99 {:.1} / max {:.1} mm",
        mm("sdf_mean_m"),
        mm("sdf_p99_m"),
        mm("sdf_max_m"),
        mm("psdf_mean_m"),
        mm("psdf_p99_m"),
        mm("psdf_max_m"),
    );
}
