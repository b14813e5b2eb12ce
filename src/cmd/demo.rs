//! `enmbench demo`: the whole pipeline on the built-in default. (Being implemented.)

use anyhow::{Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `enmbench demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory (results, report.html).
    #[arg(long, default_value = "enmbench-demo")]
    pub out: PathBuf,
}

pub fn run(_args: DemoArgs) -> Result<()> {
    bail!("demo is not implemented yet")
}
