//! Subcommand implementations.

pub mod eval_map;
pub mod demo;
mod export;
pub mod report;
pub mod localize;
mod simulate;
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
    }
}
