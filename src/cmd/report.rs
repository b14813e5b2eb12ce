//! `enmbench report`: self-contained HTML report of a results directory, and
//! `enmbench report merge` to join sharded results. (Being implemented.)

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use std::path::PathBuf;

/// Arguments of `enmbench report`.
#[derive(Debug, Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ReportArgs {
    #[command(subcommand)]
    pub action: Option<ReportAction>,
    /// Results directory (written by `enmbench run`, `test`, `compare` or `stress`).
    pub results: Option<PathBuf>,
    /// Output HTML file.
    #[arg(long, default_value = "report.html")]
    pub out: PathBuf,
}

/// Subcommands of `enmbench report`.
#[derive(Debug, Subcommand)]
pub enum ReportAction {
    /// Join the results directories of several shards into one.
    Merge(MergeArgs),
}

/// Arguments of `enmbench report merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Results directories of the shards.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Merged results directory.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(_args: ReportArgs) -> Result<()> {
    bail!("report is not implemented yet")
}
