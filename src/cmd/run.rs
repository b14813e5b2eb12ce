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
    #[command(flatten)]
    pub suite: SuiteOptions,
    /// Also write a ROS 2 MCAP per run (simulation topics plus /mcl/pose and /mcl/particles).
    #[arg(long)]
    pub record: bool,
}

/// The options `enmbench run` and `enmbench test` share: seeds, observation
/// model and results directory.
#[derive(Debug, Args)]
pub struct SuiteOptions {
    /// Number of seeds per scenario, 1 to 10000 (default: the scenario's, usually 5).
    #[arg(long, value_parser = crate::cli::seed_count)]
    pub seeds: Option<usize>,
    /// Observation model (default: the scenario's).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationKind>,
    /// Results directory.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

impl SuiteOptions {
    /// The run settings of these options: the scenario's particles and no
    /// random kidnaps; MCAP recordings when `record`.
    pub fn settings(&self, record: bool) -> RunSettings {
        RunSettings {
            observation: self.observation,
            seeds: self.seeds,
            particles: None,
            kidnap_rate_per_m: None,
            record,
        }
    }
}

pub fn run(args: RunArgs) -> Result<()> {
    let sc = suite::load(&args.scenario)?;
    let out = &args.suite.out;
    crate::outputs::prepare_dirs(&[], &[out])?;
    let settings = args.suite.settings(args.record);
    let r = suite::run_scenario(&sc, &settings, Some(out))?;
    println!(
        "{} ({}, world {}, from {}): {}",
        sc.name, r.summary.observation, sc.world_spec, sc.source, sc.description
    );
    suite::print_runs(&r.records);
    println!("{}", suite::summary_line(&r.summary));
    println!(
        "results in {}",
        out.join(&sc.name).join(&r.summary.observation).display()
    );
    if !r.summary.passed {
        bail!("scenario {} failed its expectations", sc.name);
    }
    Ok(())
}
