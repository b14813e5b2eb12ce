//! `enmbench run`: one scenario over its seeds, in parallel; writes the
//! results directory, prints a table, fails when an expectation fails.

use crate::localizer::ObservationKind;
use crate::scenario::suite::{self, RunSettings};
use anyhow::{Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `enmbench run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Scenario: a shipped name (e.g. inhouse_seq1) or a scenario .toml path.
    pub scenario: String,
    /// Number of seeds, 1 to 10000 (default: the scenario's, usually 5).
    #[arg(long, value_parser = crate::cli::seed_count)]
    pub seeds: Option<usize>,
    /// Observation model (default: the scenario's).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationKind>,
    /// Results directory.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Also write a ROS 2 MCAP per run (simulation topics plus /mcl/pose and /mcl/particles).
    #[arg(long)]
    pub record: bool,
}

pub fn run(args: RunArgs) -> Result<()> {
    let sc = suite::load(&args.scenario)?;
    crate::outputs::prepare_dirs(&[], &[&args.out])?;
    let settings = RunSettings {
        observation: args.observation,
        seeds: args.seeds,
        particles: None,
        kidnap_rate_per_m: None,
        record: args.record,
    };
    let r = suite::run_scenario(&sc, &settings, Some(&args.out))?;
    println!(
        "{} ({}, world {}, from {}): {}",
        sc.name, r.summary.observation, sc.world_spec, sc.source, sc.description
    );
    suite::print_runs(&r.records);
    println!("{}", suite::summary_line(&r.summary));
    println!(
        "results in {}",
        args.out
            .join(&sc.name)
            .join(&r.summary.observation)
            .display()
    );
    if !r.summary.passed {
        bail!("scenario {} failed its expectations", sc.name);
    }
    Ok(())
}
