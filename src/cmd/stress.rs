//! `enmbench stress`: sweep particle budgets and random-kidnap rates (a
//! teleport with the given probability per metre travelled, to a random free
//! pose, as in Fox, Burgard & Thrun 1999) and report success rate,
//! convergence time, recovery and filter rate per setting.

use crate::localizer::ObservationKind;
use crate::scenario::record::{MeanStd, StressPoint, StressResult};
use crate::scenario::suite::{self, RunSettings, ScenarioRun, fmt_ms};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `enmbench stress`.
#[derive(Debug, Args)]
pub struct StressArgs {
    /// Scenario (shipped name or path).
    pub scenario: String,
    /// Particle budgets for global localization, comma separated (each 1 to 10 million).
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "5000,20000,80000",
        value_parser = crate::cli::particle_count
    )]
    pub particles: Vec<usize>,
    /// Random kidnap rates per metre travelled, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "0")]
    pub kidnap_rate: Vec<f64>,
    /// Seeds per setting, 1 to 10000.
    #[arg(long, default_value_t = 20, value_parser = crate::cli::seed_count)]
    pub seeds: usize,
    /// Observation model (default: the scenario's).
    #[arg(long, value_enum)]
    pub observation: Option<ObservationKind>,
    /// Results directory (stress.json, stress.csv).
    #[arg(long, default_value = "results/stress")]
    pub out: PathBuf,
}

/// The CSV of a sweep.
pub fn csv(r: &StressResult) -> String {
    let mut s = String::from(
        "particles,kidnap_rate_per_m,success_rate,converged_rate,convergence_s,convergence_std_s,kidnaps,recovered_rate,recovery_s,global_hz,tracking_hz,average_hz,seeds\n",
    );
    let m = |v: &Option<MeanStd>| v.map_or(String::new(), |m| format!("{:.4}", m.mean));
    let sd = |v: &Option<MeanStd>| v.map_or(String::new(), |m| format!("{:.4}", m.std));
    for p in &r.points {
        s.push_str(&format!(
            "{},{},{:.4},{:.4},{},{},{},{},{},{},{},{},{}\n",
            p.particles,
            p.kidnap_rate_per_m,
            p.success_rate,
            p.converged_rate,
            m(&p.convergence_s),
            sd(&p.convergence_s),
            p.kidnaps,
            p.recovered_rate
                .map_or(String::new(), |v| format!("{v:.4}")),
            m(&p.recovery_s),
            m(&p.global_hz),
            m(&p.tracking_hz),
            m(&p.average_hz),
            p.seeds.len()
        ));
    }
    s
}

pub fn run(args: StressArgs) -> Result<()> {
    let start = Instant::now();
    let sc = suite::load(&args.scenario)?;
    if args.particles.is_empty() || args.particles.contains(&0) {
        bail!("--particles needs positive particle counts, e.g. 5000,20000,80000");
    }
    if args
        .kidnap_rate
        .iter()
        .any(|r| !(r.is_finite() && *r >= 0.0))
    {
        bail!("--kidnap-rate takes probabilities per metre >= 0, e.g. 0,0.05");
    }
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    crate::outputs::prepare_dirs(&[], &[&args.out])?;
    let mut points = Vec::new();
    let mut observation = String::new();
    println!(
        "{:>9} {:>8} {:>8} {:>10} {:>15} {:>8} {:>10} {:>12} {:>11}",
        "particles",
        "kidnap/m",
        "success",
        "converged",
        "conv s",
        "kidnaps",
        "recovered",
        "global Hz",
        "track Hz"
    );
    for &particles in &args.particles {
        for &rate in &args.kidnap_rate {
            let settings = RunSettings {
                observation: args.observation,
                seeds: Some(args.seeds),
                particles: Some(particles),
                kidnap_rate_per_m: Some(rate),
                record: false,
            };
            let out = args.out.join(format!("p{particles}-k{rate}"));
            let r = suite::run_scenario(&sc, &settings, Some(&out))
                .with_context(|| format!("{particles} particles, kidnap rate {rate}"))?;
            observation = r.summary.observation.clone();
            let p = stress_point(particles, rate, &r);
            print_point(&p);
            points.push(p);
        }
    }
    let result = StressResult {
        scenario: sc.name.clone(),
        observation,
        points,
        wall_s: start.elapsed().as_secs_f64(),
    };
    suite::write_json(&args.out.join("stress.json"), &result)?;
    suite::write_output(&args.out.join("stress.csv"), csv(&result).as_bytes())?;
    let svg = args.out.join("stress.svg");
    match crate::report::plot::stress_plot_svg(&result) {
        Ok(s) => suite::write_output(&svg, s.as_bytes())?,
        Err(e) => eprintln!("warning: no stress plot: {e}"),
    }
    println!(
        "wrote {}, {} and {}",
        args.out.join("stress.json").display(),
        args.out.join("stress.csv").display(),
        svg.display()
    );
    Ok(())
}

/// The sweep's point for the runs `r` with `particles` and random-kidnap
/// rate `rate` (per metre).
fn stress_point(particles: usize, rate: f64, r: &ScenarioRun) -> StressPoint {
    let n = r.records.len().max(1) as f64;
    let kidnaps: Vec<_> = r
        .records
        .iter()
        .flat_map(|x| x.metrics.kidnaps.iter())
        .collect();
    let rec: Vec<f64> = kidnaps.iter().filter_map(|k| k.recovery_s).collect();
    StressPoint {
        particles,
        kidnap_rate_per_m: rate,
        success_rate: r.summary.success_rate,
        convergence_s: r.summary.convergence_s,
        converged_rate: r
            .records
            .iter()
            .filter(|x| x.metrics.true_convergence_s.is_some())
            .count() as f64
            / n,
        kidnaps: kidnaps.len(),
        recovered_rate: (!kidnaps.is_empty()).then(|| rec.len() as f64 / kidnaps.len() as f64),
        recovery_s: MeanStd::of(&rec),
        global_hz: r.summary.global_hz,
        tracking_hz: r.summary.tracking_hz,
        average_hz: MeanStd::of(
            &r.records
                .iter()
                .filter_map(|x| x.average_hz)
                .collect::<Vec<_>>(),
        ),
        seeds: r.summary.seeds.clone(),
    }
}

/// Prints a point as a row of the table `run` prints.
fn print_point(p: &StressPoint) {
    println!(
        "{:>9} {:>8} {:>7.0}% {:>9.0}% {:>15} {:>8} {:>10} {:>12} {:>11}",
        p.particles,
        p.kidnap_rate_per_m,
        100.0 * p.success_rate,
        100.0 * p.converged_rate,
        fmt_ms(&p.convergence_s, 2),
        p.kidnaps,
        p.recovered_rate
            .map_or("-".into(), |v| format!("{:.0}%", 100.0 * v)),
        fmt_ms(&p.global_hz, 1),
        fmt_ms(&p.tracking_hz, 0),
    );
}
