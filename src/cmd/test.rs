//! `enmbench test`: the regression suite (or one shard of it), one line per
//! scenario, JUnit XML for CI, `suite.json` for `enmbench report`.

use crate::cmd::run::SuiteOptions;
use crate::scenario::record::SuiteResult;
use crate::scenario::suite;
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `enmbench test`.
#[derive(Debug, Args)]
pub struct TestArgs {
    /// Scenarios (shipped names or paths); default: every shipped scenario.
    pub scenarios: Vec<String>,
    /// Write a JUnit XML report here.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Run shard K of N (1 <= K <= N): the sorted scenario names dealt round-robin.
    #[arg(long, value_parser = suite::parse_shard)]
    pub shard: Option<(usize, usize)>,
    #[command(flatten)]
    pub suite: SuiteOptions,
    /// Only print the scenarios this shard would run.
    #[arg(long)]
    pub list: bool,
}

pub fn run(args: TestArgs) -> Result<()> {
    let start = Instant::now();
    let all = if args.scenarios.is_empty() {
        suite::default_suite()
    } else {
        args.scenarios.clone()
    };
    let names = match args.shard {
        Some((k, n)) => suite::shard(&all, k, n),
        None => all,
    };
    if args.list {
        for n in &names {
            println!("{n}");
        }
        return Ok(());
    }
    // Load everything first: a malformed file fails before any run.
    let scenarios = names
        .iter()
        .map(|n| suite::load(n))
        .collect::<Result<Vec<_>>>()?;
    // So do unusable outputs: the results directory (created) and the JUnit file.
    crate::outputs::prepare_dirs(&[], &[&args.suite.out])?;
    if let Some(j) = &args.junit {
        if let Some(p) = j.parent().filter(|p| !p.as_os_str().is_empty()) {
            crate::outputs::prepare_dirs(&[], &[p])?;
        }
        crate::outputs::check_files(&[], &[j])?;
    }
    let settings = args.suite.settings(false);
    let mut summaries = Vec::new();
    let mut records = Vec::new();
    for sc in &scenarios {
        let r = suite::run_scenario(sc, &settings, Some(&args.suite.out))
            .with_context(|| format!("running scenario {}", sc.name))?;
        println!("{}", suite::summary_line(&r.summary));
        summaries.push(r.summary);
        records.push(r.records);
    }
    let passed = summaries.iter().all(|s| s.passed);
    let result = SuiteResult {
        shard: args.shard.map(|(k, n)| format!("{k}/{n}")),
        scenarios: summaries,
        passed,
        wall_s: start.elapsed().as_secs_f64(),
    };
    suite::write_json(&args.suite.out.join("suite.json"), &result)?;
    if let Some(j) = &args.junit {
        suite::write_output(j, suite::junit_xml(&result, &records).as_bytes())?;
    }
    let failed = result.scenarios.iter().filter(|s| !s.passed).count();
    let simulated: f64 = result.scenarios.iter().map(|s| s.simulated_s).sum();
    println!(
        "{} of {} scenarios passed in {:.1} s of wall time ({:.0} simulated s, {:.2}x real time); \
         results in {}",
        result.scenarios.len() - failed,
        result.scenarios.len(),
        result.wall_s,
        simulated,
        simulated / result.wall_s.max(1e-9),
        args.suite.out.display()
    );
    if failed > 0 {
        bail!("{failed} scenario(s) failed");
    }
    Ok(())
}
