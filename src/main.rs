//! `enmbench`: simulation-in-the-loop test bench for 2D-LiDAR global
//! localization with an efficient neural map (ENM-MCL).

mod cli;
mod cmd;
mod dataset;
mod evalmap;
mod localizer;
mod logs;
mod metrics;
mod progress;
mod report;
mod ros;
mod scenario;
mod summary;

use clap::Parser;

fn main() {
    let cli = cli::Cli::parse();
    if let Err(err) = cmd::run(cli) {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}
