//! Sweeps of particle budgets and random-kidnap rates over one scenario (a
//! teleport with the given probability per metre travelled, to a random free
//! pose, as in Fox, Burgard & Thrun 1999): success rate, convergence time,
//! recovery and filter rate per setting (`enmbench stress`).

use crate::localizer::ObservationKind;
use crate::scenario::record::{MeanStd, StressPoint, StressResult};
use crate::scenario::spec::Scenario;
use crate::scenario::suite::{self, RunSettings, ScenarioRun};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A sweep: every particle budget with every kidnap rate.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// Particle budgets for global localization.
    pub particles: Vec<usize>,
    /// Random-kidnap rates, per metre travelled.
    pub kidnap_rates: Vec<f64>,
    /// Seeds per setting.
    pub seeds: usize,
    /// Observation model (`None`: the scenario's).
    pub observation: Option<ObservationKind>,
}

/// Runs `sweep` over `sc`, each setting's runs under `out/p<N>-k<rate>/`;
/// `on_point` gets each point as it is done.
pub fn run_sweep(
    sc: &Scenario,
    sweep: &Sweep,
    out: &Path,
    mut on_point: impl FnMut(&StressPoint),
) -> Result<StressResult> {
    let start = Instant::now();
    let mut points = Vec::new();
    let mut observation = String::new();
    for &particles in &sweep.particles {
        for &rate in &sweep.kidnap_rates {
            let settings = RunSettings {
                observation: sweep.observation,
                seeds: Some(sweep.seeds),
                particles: Some(particles),
                kidnap_rate_per_m: Some(rate),
                record: false,
            };
            let dir = out.join(format!("p{particles}-k{rate}"));
            let r = suite::run_scenario(sc, &settings, Some(&dir))
                .with_context(|| format!("{particles} particles, kidnap rate {rate}"))?;
            observation = r.summary.observation.clone();
            let p = stress_point(particles, rate, &r);
            on_point(&p);
            points.push(p);
        }
    }
    Ok(StressResult {
        scenario: sc.name.clone(),
        observation,
        points,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Writes `stress.json`, `stress.csv` and (unless the plot fails, with a
/// warning) `stress.svg` into `out`; returns their paths.
pub fn write_results(result: &StressResult, out: &Path) -> Result<[PathBuf; 3]> {
    let paths = [
        out.join("stress.json"),
        out.join("stress.csv"),
        out.join("stress.svg"),
    ];
    suite::write_json(&paths[0], result)?;
    suite::write_output(&paths[1], csv(result).as_bytes())?;
    match crate::report::plot::stress_plot_svg(result) {
        Ok(s) => suite::write_output(&paths[2], s.as_bytes())?,
        Err(e) => eprintln!("warning: no stress plot: {e}"),
    }
    Ok(paths)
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
