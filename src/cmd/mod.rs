//! Subcommand implementations.

pub mod bench;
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

use crate::cli::{Cli, Command};
use anyhow::Result;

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
        Command::Compare(a) => compare::run(a),
        Command::Stress(a) => stress::run(a),
        Command::Soak(a) => soak::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Fuzz(a) => fuzz::run(a),
    }
}
