//! `enmbench`: simulation-in-the-loop test bench for 2D-LiDAR global
//! localization with an efficient neural map (ENM-MCL).

mod cli;
mod cmd;
mod dataset;
mod evalmap;
mod fuzz;
mod localizer;
mod logs;
mod metrics;
mod outputs;
mod peak;
mod progress;
mod report;
mod ros;
mod scenario;
mod summary;

use clap::Parser;

fn main() {
    let cli = cli::Cli::parse();
    outputs::install_interrupt_cleanup();
    let result = cmd::run(cli);
    if outputs::interrupted() {
        // The signal handler is removing temporary files and exits with 128 + signal.
        loop {
            std::thread::park();
        }
    }
    if let Err(err) = result {
        eprintln!("error: {err:#}");
        std::process::exit(1);
    }
}
