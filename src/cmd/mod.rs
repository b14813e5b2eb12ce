//! The command line (`enmbench <COMMAND>`) and the subcommand implementations.

pub mod bench;
pub mod campaign;
pub mod compare;
pub mod demo;
pub mod eval_map;
mod export;
pub mod fuzz;
pub mod localize;
pub mod report;
pub mod run;
pub mod score;
mod simulate;
pub mod soak;
pub mod stress;
pub mod test;
mod train;
mod world;

use anyhow::Result;
use clap::{Parser, Subcommand};

/// Simulation-in-the-loop test bench for 2D-LiDAR global localization.
#[derive(Debug, Parser)]
#[command(name = "enmbench", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Simulate a robot driving a route and record a ROS 2 MCAP log.
    Simulate(crate::cli::SimulateArgs),
    /// Export a recorded log to another format (TUM trajectory, ENM-MCL JSON).
    Export(crate::cli::ExportArgs),
    /// Describe a world and optionally render it to PNG.
    World(crate::cli::WorldArgs),
    /// Train an ENM (efficient neural map) from posed scans.
    Train(crate::cli::TrainArgs),
    /// Compare a trained ENM with the exact geometry of its world.
    EvalMap(eval_map::EvalMapArgs),
    /// Run Monte Carlo localization offline over a ROS 2 log.
    Localize(localize::LocalizeArgs),
    /// Write a self-contained HTML report of a results directory (or merge shards).
    Report(report::ReportArgs),
    /// Run the whole pipeline on the built-in default: map, train, localize, compare, report.
    Demo(demo::DemoArgs),
    /// Run one scenario over its seeds (simulation in the loop) and check its expectations.
    Run(run::RunArgs),
    /// Score another localizer's poses (TUM or a bag topic) against a recording, like `run`.
    Score(score::ScoreArgs),
    /// Run the scenario regression suite (or one shard of it); JUnit XML for CI.
    Test(test::TestArgs),
    /// Compare observation models on scenarios (the paper's Table I layout).
    Compare(compare::CompareArgs),
    /// Sweep particle budgets and random-kidnap rates on a scenario.
    Stress(stress::StressArgs),
    /// Global localization over many generated worlds of one family, scored against their ambiguity.
    Campaign(campaign::CampaignArgs),
    /// Track for hours in the loop (default: one hour of inhouse): flat peak RSS, never lost.
    Soak(soak::SoakArgs),
    /// Measure the speed figures (FMA peak, ENM queries, filter rates, simulator, training) as JSON.
    Bench(bench::BenchArgs),
    /// Fuzz a file reader (world, map, scenario, MCAP, ENM-JSON, model, TUM) with mutated seeds.
    Fuzz(fuzz::FuzzArgs),
}

/// Runs the chosen subcommand.
pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Simulate(a) => simulate::run(a),
        Command::Export(a) => export::run(a),
        Command::World(a) => world::run(a),
        Command::Train(a) => train::run(a),
        Command::EvalMap(a) => eval_map::run(a),
        Command::Localize(a) => localize::run(a),
        Command::Report(a) => report::run(a),
        Command::Demo(a) => demo::run(a),
        Command::Run(a) => run::run(a),
        Command::Score(a) => score::run(a),
        Command::Test(a) => test::run(a),
        Command::Campaign(a) => campaign::run(a),
        Command::Compare(a) => compare::run(a),
        Command::Stress(a) => stress::run(a),
        Command::Soak(a) => soak::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Fuzz(a) => fuzz::run(a),
    }
}
