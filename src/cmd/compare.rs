//! `enmbench compare`: scenarios x observation models in the layout of the
//! paper's Table I (location RMSE cm ± std, yaw RMSE deg ± std, success
//! rate, paper protocol), printed and written as Markdown and CSV.

use crate::localizer::ObservationKind;
use crate::scenario::record::ScenarioSummary;
use crate::scenario::suite::{self, RunSettings, fmt_ms};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `enmbench compare`.
#[derive(Debug, Args)]
pub struct CompareArgs {
    /// Scenarios (shipped names or paths).
    #[arg(required = true)]
    pub scenarios: Vec<String>,
    /// Observation models, comma separated.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "enm,likelihood-field,exact"
    )]
    pub observation: Vec<ObservationKind>,
    /// Number of seeds, 1 to 10000 (default: each scenario's).
    #[arg(long, value_parser = crate::cli::seed_count)]
    pub seeds: Option<usize>,
    /// Results directory (compare.md and compare.csv go here too).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

/// The Table I rows as Markdown.
pub fn markdown(rows: &[ScenarioSummary]) -> String {
    let mut s = String::from(
        "| scenario | method | location RMSE (cm) | yaw RMSE (deg) | success | conv. (s) | global Hz | tracking Hz |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.0}% | {} | {} | {} |\n",
            r.scenario,
            r.observation,
            fmt_ms(&r.paper_location_cm, 2),
            fmt_ms(&r.paper_yaw_deg, 2),
            100.0 * r.success_rate,
            fmt_ms(&r.convergence_s, 2),
            fmt_ms(&r.global_hz, 1),
            fmt_ms(&r.tracking_hz, 0),
        ));
    }
    s
}

/// The Table I rows as CSV (empty cells where a figure does not exist).
pub fn csv(rows: &[ScenarioSummary]) -> String {
    let mut s = String::from(
        "scenario,method,location_rmse_cm,location_std_cm,yaw_rmse_deg,yaw_std_deg,success_rate,convergence_s,global_hz,tracking_hz,seeds\n",
    );
    let m = |v: &Option<crate::scenario::record::MeanStd>| {
        v.map_or((String::new(), String::new()), |m| {
            (format!("{:.4}", m.mean), format!("{:.4}", m.std))
        })
    };
    for r in rows {
        let (l, ls) = m(&r.paper_location_cm);
        let (y, ys) = m(&r.paper_yaw_deg);
        s.push_str(&format!(
            "{},{},{l},{ls},{y},{ys},{:.4},{},{},{},{}\n",
            r.scenario,
            r.observation,
            r.success_rate,
            m(&r.convergence_s).0,
            m(&r.global_hz).0,
            m(&r.tracking_hz).0,
            r.seeds.len()
        ));
    }
    s
}

pub fn run(args: CompareArgs) -> Result<()> {
    let scenarios = args
        .scenarios
        .iter()
        .map(|n| suite::load(n))
        .collect::<Result<Vec<_>>>()?;
    crate::outputs::prepare_dirs(&[], &[&args.out])?;
    let mut rows = Vec::new();
    for sc in &scenarios {
        for &obs in &args.observation {
            let settings = RunSettings {
                observation: Some(obs),
                seeds: args.seeds,
                particles: None,
                kidnap_rate_per_m: None,
                record: false,
            };
            let r = suite::run_scenario(sc, &settings, Some(&args.out))
                .with_context(|| format!("running {} with {}", sc.name, obs.name()))?;
            eprintln!("{}", suite::summary_line(&r.summary));
            rows.push(r.summary);
        }
    }
    let md = markdown(&rows);
    println!("{md}");
    std::fs::create_dir_all(&args.out)?;
    suite::write_output(&args.out.join("compare.md"), md.as_bytes())?;
    suite::write_output(&args.out.join("compare.csv"), csv(&rows).as_bytes())?;
    suite::write_json(&args.out.join("compare.json"), &rows)?;
    println!(
        "wrote {} and {}",
        args.out.join("compare.md").display(),
        args.out.join("compare.csv").display()
    );
    Ok(())
}
