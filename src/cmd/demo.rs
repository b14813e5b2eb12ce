//! `enmbench demo`: the whole pipeline on the built-in default. It maps the
//! `inhouse` and `similar_offices` worlds, trains their ENMs (cached under
//! `$ENMBENCH_CACHE`, default `.enmbench-cache/`), runs `inhouse_seq1` and
//! `kidnap_similar_offices` with ENM-MCL and the likelihood-field baseline,
//! prints the comparison table and writes the HTML report.

use crate::cmd::compare::{self, CompareArgs};
use crate::localizer::ObservationKind;
use crate::report::write_report;
use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Scenarios of the demo.
pub const DEMO_SCENARIOS: [&str; 2] = ["inhouse_seq1", "kidnap_similar_offices"];

/// Arguments of `enmbench demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory (results, compare.md/csv, report.html).
    #[arg(long, default_value = "enmbench-demo")]
    pub out: PathBuf,
    /// Seeds per scenario and method.
    #[arg(long, default_value_t = 1, value_parser = crate::cli::seed_count)]
    pub seeds: usize,
}

pub fn run(args: DemoArgs) -> Result<()> {
    let started = Instant::now();
    eprintln!(
        "demo: {} with ENM-MCL and the likelihood-field baseline ({} seed(s)); \
         mapping and training run once and are cached",
        DEMO_SCENARIOS.join(" and "),
        args.seeds
    );
    compare::run(CompareArgs {
        scenarios: DEMO_SCENARIOS.iter().map(|s| s.to_string()).collect(),
        observation: vec![ObservationKind::Enm, ObservationKind::LikelihoodField],
        seeds: Some(args.seeds),
        out: args.out.clone(),
    })?;
    let html = args.out.join("report.html");
    let outcome = write_report(&args.out, &html)?;
    for w in &outcome.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "wrote {} ({} plots); demo took {:.0} s",
        html.display(),
        outcome.plots,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
