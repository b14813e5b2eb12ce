//! Subcommand implementations.

pub mod eval_map;
mod export;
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
    }
}
