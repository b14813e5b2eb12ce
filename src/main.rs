//! `enmbench`: simulation-in-the-loop test bench for 2D-LiDAR global
//! localization with an efficient neural map (ENM-MCL).

mod cli;
mod cmd;
mod dataset;
mod logs;
mod progress;
mod ros;
mod summary;

use clap::Parser;

fn main() {
    let cli = cli::Cli::parse();
    if let Err(err) = cmd::run(cli) {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}
