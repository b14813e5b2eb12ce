//! `enmbench report`: self-contained HTML report of a results directory, and
//! `enmbench report merge` to join sharded results.

use crate::campaign::merge as campaign_merge;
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

/// Joins the shards of a campaign and writes its aggregate over all worlds.
fn merge_campaigns(m: &MergeArgs) -> Result<()> {
    let done = campaign_merge::merge(&m.inputs, &m.out)?;
    for w in &done.missing {
        eprintln!("warning: the runs of {w} are incomplete: left out of the aggregate");
    }
    for line in &done.summary {
        println!("{line}");
    }
    println!(
        "merged {} campaign shard(s) into {}: {} world(s), {} row(s); wrote campaign.csv, \
         campaign.json, campaign.svg and campaign.html",
        m.inputs.len(),
        m.out.display(),
        done.worlds,
        done.rows
    );
    Ok(())
}

/// Arguments of `enmbench report merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Results directories of the shards (of `enmbench test`, or of one
    /// `enmbench campaign`).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Merged results directory.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(args: ReportArgs) -> Result<()> {
    match args.action {
        Some(ReportAction::Merge(m)) => {
            let campaigns = m
                .inputs
                .iter()
                .filter(|i| campaign_merge::is_campaign(i))
                .count();
            if campaigns == m.inputs.len() {
                return merge_campaigns(&m);
            }
            if campaigns > 0 {
                bail!(
                    "some inputs are campaign directories (with campaign.json) and some are not: \
                     merge the shards of one campaign, or of one `enmbench test`"
                );
            }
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
            // The report may go inside the results directory (the demo puts it there); it
            // only reads the directory's JSON files, so those are what it must not replace.
            crate::outputs::check_files(&[], &[&args.out])?;
            refuse_results_file(&dir, &args.out)?;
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

/// Refuses a report path that is the results directory itself or one of the `.json` files
/// the report reads from it.
fn refuse_results_file(dir: &std::path::Path, out: &std::path::Path) -> Result<()> {
    let canon = |p: &std::path::Path| std::fs::canonicalize(p).ok();
    let (Some(d), Some(o)) = (canon(dir), canon(out)) else {
        return Ok(()); // a new file cannot be an input
    };
    let is_json = o
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"));
    if o == d || (is_json && o.starts_with(&d)) {
        bail!(
            "the output {} is {} of the results directory {}; writing the report there would \
             destroy it: choose another output path",
            out.display(),
            if o == d {
                "the directory itself"
            } else {
                "a results file"
            },
            dir.display()
        );
    }
    Ok(())
}
