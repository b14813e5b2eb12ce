//! `enmbench report`: self-contained HTML report of a results directory, and
//! `enmbench report merge` to join sharded results.

use crate::report;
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

pub fn run(args: ReportArgs) -> Result<()> {
    match args.action {
        Some(ReportAction::Merge(m)) => {
            let done = report::merge::merge(&m.inputs, &m.out)?;
            for w in &done.warnings {
                eprintln!("warning: {w}");
            }
            println!(
                "merged {} input(s) into {}: {} scenario run(s), {} file(s){}",
                m.inputs.len(),
                m.out.display(),
                done.groups.len(),
                done.files,
                match &done.suite {
                    Some(s) => format!(
                        ", suite.json with {} scenario(s), {}",
                        s.scenarios.len(),
                        if s.passed { "passed" } else { "FAILED" }
                    ),
                    None => String::new(),
                }
            );
            Ok(())
        }
        None => {
            let Some(dir) = args.results else {
                bail!(
                    "give a results directory: `enmbench report <results dir> --out report.html` \
                     (or `enmbench report merge <dirs...> --out <dir>`)"
                );
            };
            // Before any work: the report's directory (created if missing) must be writable.
            if let Some(p) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
                crate::outputs::prepare_dirs(&[], &[p])?;
            }
            crate::outputs::check_files(&[&dir], &[&args.out])?;
            let done = report::write_report(&dir, &args.out)?;
            for w in &done.warnings {
                eprintln!("warning: {w}");
            }
            println!(
                "wrote {} ({} scenario run(s), {} run(s), {} plot(s), {:.1} kB)",
                args.out.display(),
                done.groups,
                done.runs,
                done.plots,
                done.bytes as f64 / 1000.0
            );
            Ok(())
        }
    }
}
