//! `enmbench eval-map`: compare an ENM with the world's exact geometry.
//! (Being implemented.)

use anyhow::{Result, bail};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `enmbench eval-map`.
#[derive(Debug, Args)]
pub struct EvalMapArgs {
    /// Trained model (safetensors).
    #[arg(long)]
    pub model: PathBuf,
    /// World the model was trained in: a built-in name or a path.
    #[arg(long)]
    pub world: String,
    /// Output directory for the images and the JSON summary.
    #[arg(long, default_value = "eval-map")]
    pub out: PathBuf,
}

pub fn run(_args: EvalMapArgs) -> Result<()> {
    bail!("eval-map is not implemented yet")
}
