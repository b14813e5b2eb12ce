//! `enmbench stress`: the arguments and the table of a sweep
//! ([`crate::scenario::stress`]).

use crate::localizer::ObservationKind;
use crate::scenario::record::StressPoint;
use crate::scenario::stress::{self, Sweep};
use crate::scenario::suite::{self, fmt_ms};
use anyhow::{Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `enmbench stress`.
#[derive(Debug, Args)]
pub struct StressArgs {
    /// Scenario (shipped name or path).
    pub scenario: String,
    /// Particle budgets for global localization, comma separated (each 1 to 10 million).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "5000,20000,80000",
        value_parser = crate::cli::particle_count
    )]
    pub particles: Vec<usize>,
    /// Random kidnap rates per metre travelled, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub kidnap_rate: Vec<f64>,
    /// Seeds per setting, 1 to 10000.
    #[arg(long, default_value_t = 20, value_parser = crate::cli::seed_count)]
    pub seeds: usize,
    /// Observation model (default: the scenario's).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationKind>,
    /// Results directory (stress.json, stress.csv).
    #[arg(long, default_value = "results/stress")]
    pub out: PathBuf,
}

/// `enmbench stress`: checks the arguments, runs the sweep, prints a row per
/// setting and writes the results.
pub fn run(args: StressArgs) -> Result<()> {
    let sc = suite::load(&args.scenario)?;
    if args.particles.is_empty() || args.particles.contains(&0) {
        bail!("--particles needs positive particle counts, e.g. 5000,20000,80000");
    }
    if args
        .kidnap_rate
        .iter()
        .any(|r| !(r.is_finite() && *r >= 0.0))
    {
        bail!("--kidnap-rate takes probabilities per metre >= 0, e.g. 0,0.05");
    }
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    crate::outputs::prepare_dirs(&[], &[&args.out])?;
    println!(
        "{:>9} {:>8} {:>8} {:>10} {:>15} {:>8} {:>10} {:>12} {:>11}",
        "particles",
        "kidnap/m",
        "success",
        "converged",
        "conv s",
        "kidnaps",
        "recovered",
        "global Hz",
        "track Hz"
    );
    let sweep = Sweep {
        particles: args.particles.clone(),
        kidnap_rates: args.kidnap_rate.clone(),
        seeds: args.seeds,
        observation: args.observation,
    };
    let result = stress::run_sweep(&sc, &sweep, &args.out, print_point)?;
    let [json, csv, svg] = stress::write_results(&result, &args.out)?;
    println!(
        "wrote {}, {} and {}",
        json.display(),
        csv.display(),
        svg.display()
    );
    Ok(())
}

/// Prints a point as a row of the table `run` prints.
fn print_point(p: &StressPoint) {
    println!(
        "{:>9} {:>8} {:>7.0}% {:>9.0}% {:>15} {:>8} {:>10} {:>12} {:>11}",
        p.particles,
        p.kidnap_rate_per_m,
        100.0 * p.success_rate,
        100.0 * p.converged_rate,
        fmt_ms(&p.convergence_s, 2),
        p.kidnaps,
        p.recovered_rate
            .map_or("-".into(), |v| format!("{:.0}%", 100.0 * v)),
        fmt_ms(&p.global_hz, 1),
        fmt_ms(&p.tracking_hz, 0),
    );
}
