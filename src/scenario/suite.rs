//! Scenarios over seeds: the shipped scenarios, loading by name or path,
//! the maps each observation model needs, parallel runs over seeds, the
//! results directory, summaries, tables, JUnit XML and suite sharding.

use super::cache::{self, MappingJob};
use super::record::{Check, MeanStd, RunRecord, ScenarioSummary, SuiteResult};
use super::runner::{RunOutput, run_one};
use super::spec::{Expectations, MappingSource, Scenario, parse};
use crate::localizer::{LocalizerConfig, MapInputs, ObservationKind};
use crate::maps::{exact_map, grid_from_world};
use crate::progress;
use anyhow::{Context, Result, bail};
use logio::tum::save_tum;
use mcl::enm::Enm;
use rayon::prelude::*;
use std::path::Path;
use std::sync::Arc;

/// The shipped scenarios (embedded, so they load from any directory).
const BUILTIN: &[(&str, &str)] = &[
    (
        "box_room_global",
        include_str!("../../scenarios/box_room_global.toml"),
    ),
    (
        "box_room_kidnap",
        include_str!("../../scenarios/box_room_kidnap.toml"),
    ),
    (
        "box_room_must_fail",
        include_str!("../../scenarios/box_room_must_fail.toml"),
    ),
    (
        "inhouse_seq1",
        include_str!("../../scenarios/inhouse_seq1.toml"),
    ),
    (
        "inhouse_seq2",
        include_str!("../../scenarios/inhouse_seq2.toml"),
    ),
    (
        "inhouse_seq3",
        include_str!("../../scenarios/inhouse_seq3.toml"),
    ),
    (
        "inhouse_seq4",
        include_str!("../../scenarios/inhouse_seq4.toml"),
    ),
    (
        "inhouse_seq5",
        include_str!("../../scenarios/inhouse_seq5.toml"),
    ),
    (
        "similar_offices_global",
        include_str!("../../scenarios/similar_offices_global.toml"),
    ),
    (
        "long_corridor_global",
        include_str!("../../scenarios/long_corridor_global.toml"),
    ),
    (
        "kidnap_similar_offices",
        include_str!("../../scenarios/kidnap_similar_offices.toml"),
    ),
    (
        "dynamic_people",
        include_str!("../../scenarios/dynamic_people.toml"),
    ),
    (
        "wheel_slip",
        include_str!("../../scenarios/wheel_slip.toml"),
    ),
    (
        "lidar_dropout",
        include_str!("../../scenarios/lidar_dropout.toml"),
    ),
];

/// Scenarios that `enmbench test` runs by default (every shipped one except
/// the deliberately failing CI check).
pub fn default_suite() -> Vec<String> {
    let mut v: Vec<String> = BUILTIN
        .iter()
        .map(|(n, _)| n.to_string())
        .filter(|n| n != "box_room_must_fail")
        .collect();
    v.sort();
    v
}

/// Names of every shipped scenario.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

/// Loads a shipped scenario by name, or a scenario file by path.
pub fn load(spec: &str) -> Result<Scenario> {
    if let Some((name, text)) = BUILTIN.iter().find(|(n, _)| *n == spec) {
        return Ok(parse(
            text,
            &format!("<built-in scenario {name}>"),
            Path::new("."),
            name,
        )?);
    }
    let path = Path::new(spec);
    if !path.is_file() {
        bail!(
            "unknown scenario `{spec}`: shipped scenarios are {}; or pass the path of a scenario .toml file",
            builtin_names().join(", ")
        );
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scenario");
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok(parse(&text, &path.display().to_string(), &dir, stem)?)
}

/// The maps the localizer needs for `kind`: the (cached) ENM, the exact
/// raster of the static world, or its exact geometry.
pub fn maps_for(sc: &Scenario, kind: ObservationKind) -> Result<MapInputs> {
    let mut maps = MapInputs::default();
    match kind {
        ObservationKind::Enm => {
            let enm = match &sc.mapping {
                MappingSource::Model(p) => {
                    Enm::load(p).with_context(|| format!("loading the model {}", p.display()))?
                }
                MappingSource::Run {
                    route,
                    duration_s,
                    seed,
                    train,
                } => {
                    let job = MappingJob {
                        world: &sc.static_world,
                        route,
                        duration_s: *duration_s,
                        seed: *seed,
                        train,
                    };
                    cache::model_for(&job, &cache::cache_dir())?.0
                }
            };
            maps.enm = Some(Arc::new(enm));
        }
        ObservationKind::LikelihoodField => maps.grid = Some(grid_from_world(&sc.static_world)?),
        ObservationKind::Exact => maps.exact = Some(exact_map(&sc.static_world)),
    }
    Ok(maps)
}

/// How to run a scenario.
#[derive(Clone, Debug)]
pub struct RunSettings {
    /// Override of the observation model.
    pub observation: Option<ObservationKind>,
    /// Override of the number of seeds (first_seed .. first_seed + n).
    pub seeds: Option<usize>,
    /// Override of the global particle count.
    pub particles: Option<usize>,
    /// Override of the random kidnap rate, per metre.
    pub kidnap_rate_per_m: Option<f64>,
    /// Write run.mcap per run.
    pub record: bool,
}

/// A scenario run over its seeds.
pub struct ScenarioRun {
    pub summary: ScenarioSummary,
    pub records: Vec<RunRecord>,
}

/// The localizer configuration and seeds after the overrides.
pub fn effective(sc: &Scenario, s: &RunSettings) -> (Scenario, LocalizerConfig, Vec<u64>) {
    let mut sc = sc.clone();
    let mut cfg = sc.localizer.clone();
    if let Some(o) = s.observation {
        cfg.observation = o;
    }
    // The likelihood-field baseline runs with nav2 AMCL's filter (the
    // `nav2_amcl` preset: recovery off, no tempering, no mode floor) unless
    // the scenario asks otherwise: with augmented MCL on, the w_slow / w_fast
    // averages of its product-of-beams likelihood fire spuriously and the
    // filter diverges while tracking (see the module docs).
    if cfg.observation == ObservationKind::LikelihoodField && !sc.likelihood_field_recovery {
        cfg = cfg.with_nav2_amcl_filter();
    }
    if let Some(p) = s.particles {
        cfg.particles = p;
        cfg.tracking_particles = cfg.tracking_particles.min(p);
    }
    if let Some(r) = s.kidnap_rate_per_m {
        sc.random_kidnap_per_m = r;
    }
    let seeds = match s.seeds {
        Some(n) => {
            let first = sc.seeds.first().copied().unwrap_or(0);
            (0..n as u64).map(|k| first + k).collect()
        }
        None => sc.seeds.clone(),
    };
    (sc, cfg, seeds)
}

/// Runs `sc` over its seeds in parallel and writes the results under
/// `out/<scenario>/<observation>/` (layout in [`super::record`]).
pub fn run_scenario(
    sc: &Scenario,
    settings: &RunSettings,
    out: Option<&Path>,
) -> Result<ScenarioRun> {
    let (sc, cfg, seeds) = effective(sc, settings);
    if seeds.is_empty() {
        bail!("--seeds must be at least 1");
    }
    let maps = maps_for(&sc, cfg.observation)?;
    let wall = std::time::Instant::now();
    let dir = out.map(|o| o.join(&sc.name).join(cfg.observation.name()));
    let total_ms = (sc.duration_s * 1000.0) as u64 * seeds.len() as u64;
    let bar = progress::bar(
        total_ms,
        &format!("{} ({})", sc.name, cfg.observation.name()),
    );
    let outputs: Vec<Result<RunOutput>> = seeds
        .par_iter()
        .map(|&seed| {
            let run_dir = dir.as_ref().map(|d| d.join(format!("seed-{seed}")));
            if let Some(d) = &run_dir {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            let rec = match (&run_dir, settings.record) {
                (Some(d), true) => Some(d.join("run.mcap")),
                _ => None,
            };
            let o = run_one(&sc, &cfg, &maps, seed, rec.as_deref(), Some(&bar))
                .with_context(|| format!("scenario {} seed {seed}", sc.name))?;
            if let Some(d) = &run_dir {
                write_run(d, &o)?;
            }
            Ok(o)
        })
        .collect();
    bar.finish_and_clear();
    let mut records = Vec::new();
    for o in outputs {
        records.push(o?.record);
    }
    let mut summary = summarize(&sc, cfg.observation, &records);
    summary.wall_s = wall.elapsed().as_secs_f64();
    if let Some(d) = &dir {
        write_json(&d.join("summary.json"), &summary)?;
    }
    Ok(ScenarioRun { summary, records })
}

/// Writes `metrics.json`, `est.tum` and `gt.tum` of one run.
pub fn write_run(dir: &Path, o: &RunOutput) -> Result<()> {
    write_json(&dir.join("metrics.json"), &o.record)?;
    save_tum(dir.join("est.tum"), &o.est)?;
    save_tum(dir.join("gt.tum"), &o.gt)?;
    Ok(())
}

/// Writes pretty JSON by the rules of [`logio::fsutil`] (temporary file, then
/// rename; no temporary file is left on failure), creating the directory.
pub fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v)?;
    write_output(path, text.as_bytes())
}

/// Writes `bytes` as the output `path` in one piece (a temporary file renamed into place, see
/// `logio::fsutil`), creating its directory and removing temporary files that killed runs left
/// there.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(p) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
        // Run directories are rewritten by later runs: clean what killed ones left.
        crate::outputs::clean_stale_temps(p);
    }
    logio::fsutil::write_file(path, bytes)?;
    Ok(())
}

/// Mean ± std over seeds, success and pass rates, and the scenario-level
/// checks (`success_rate_min`).
pub fn summarize(sc: &Scenario, kind: ObservationKind, records: &[RunRecord]) -> ScenarioSummary {
    summarize_as(&sc.name, kind.name(), &sc.expect, sc.duration_s, records)
}

/// [`summarize`] for runs of scenario `scenario` (of `duration_s` seconds) by
/// the localizer labelled `observation`, checked against `expect`.
pub fn summarize_as(
    scenario: &str,
    observation: &str,
    expect: &Expectations,
    duration_s: f64,
    records: &[RunRecord],
) -> ScenarioSummary {
    let of = |f: &dyn Fn(&RunRecord) -> Option<f64>| {
        MeanStd::of(&records.iter().filter_map(f).collect::<Vec<_>>())
    };
    let n = records.len().max(1) as f64;
    let success_rate = records.iter().filter(|r| r.metrics.paper_success).count() as f64 / n;
    let pass_rate = records.iter().filter(|r| r.passed).count() as f64 / n;
    let mut checks = Vec::new();
    if let Some(l) = expect.success_rate_min {
        checks.push(Check {
            name: "success_rate_min".into(),
            limit: l,
            value: Some(success_rate),
            passed: success_rate >= l,
        });
    }
    let passed =
        !records.is_empty() && records.iter().all(|r| r.passed) && checks.iter().all(|c| c.passed);
    ScenarioSummary {
        scenario: scenario.to_string(),
        observation: observation.to_string(),
        seeds: records.iter().map(|r| r.seed).collect(),
        paper_location_cm: of(&|r| r.metrics.paper.map(|p| p.location_cm)),
        paper_yaw_deg: of(&|r| r.metrics.paper.map(|p| p.yaw_deg)),
        ate_location_cm: of(&|r| r.metrics.ate.map(|p| p.location_cm)),
        ate_yaw_deg: of(&|r| r.metrics.ate.map(|p| p.yaw_deg)),
        convergence_s: of(&|r| r.metrics.true_convergence_s),
        success_rate,
        pass_rate,
        global_hz: of(&|r| r.global_hz),
        tracking_hz: of(&|r| r.tracking_hz),
        checks,
        passed,
        wall_s: 0.0,
        simulated_s: duration_s * records.len() as f64,
    }
}

/// `mean ± std` with `digits` decimals, or `-`.
pub fn fmt_ms(m: &Option<MeanStd>, digits: usize) -> String {
    match m {
        Some(m) => format!("{:.d$} ± {:.d$}", m.mean, m.std, d = digits),
        None => "-".into(),
    }
}

/// One line per scenario: pass/fail and the figures.
pub fn summary_line(s: &ScenarioSummary) -> String {
    let failed: Vec<String> = s
        .checks
        .iter()
        .filter(|c| !c.passed)
        .map(|c| c.name.clone())
        .collect();
    format!(
        "{:<4} {:<24} {:<16} ATE {:>13} cm {:>11} deg | conv {:>11} s | success {:>3.0}% | pass {:>3.0}% | {} / {} Hz | {:.1} s, {:.2}x real time{}",
        if s.passed { "PASS" } else { "FAIL" },
        s.scenario,
        s.observation,
        fmt_ms(&s.ate_location_cm, 2),
        fmt_ms(&s.ate_yaw_deg, 2),
        fmt_ms(&s.convergence_s, 2),
        100.0 * s.success_rate,
        100.0 * s.pass_rate,
        fmt_ms(&s.global_hz, 1),
        fmt_ms(&s.tracking_hz, 0),
        s.wall_s,
        s.x_real_time(),
        if failed.is_empty() {
            String::new()
        } else {
            format!(" (failed: {})", failed.join(", "))
        }
    )
}

/// Table of the runs of a scenario, one row per seed.
pub fn print_runs(records: &[RunRecord]) {
    println!(
        "{:>6} {:>8} {:>9} {:>9} {:>10} {:>10} {:>8} {:>9} {:>9} {:>6}  checks",
        "seed",
        "conv s",
        "ATE cm",
        "ATE deg",
        "paper cm",
        "paper deg",
        "success",
        "glob Hz",
        "track Hz",
        "reexp"
    );
    let o = |v: Option<f64>, d: usize| v.map_or("-".into(), |v| format!("{v:.d$}"));
    for r in records {
        let m = &r.metrics;
        let fails: Vec<String> = r
            .checks
            .iter()
            .map(|c| {
                format!(
                    "{}{}={}",
                    if c.passed { "" } else { "!" },
                    c.name,
                    o(c.value, 2)
                )
            })
            .collect();
        println!(
            "{:>6} {:>8} {:>9} {:>9} {:>10} {:>10} {:>8} {:>9} {:>9} {:>6}  {}",
            r.seed,
            o(m.true_convergence_s, 2),
            o(m.ate.map(|a| a.location_cm), 2),
            o(m.ate.map(|a| a.yaw_deg), 2),
            o(m.paper.map(|a| a.location_cm), 2),
            o(m.paper.map(|a| a.yaw_deg), 2),
            if m.paper_success { "yes" } else { "no" },
            o(r.global_hz, 1),
            o(r.tracking_hz, 0),
            r.reexpansions,
            fails.join(" ")
        );
    }
}

/// Parses `K/N` (1 <= K <= N).
pub fn parse_shard(s: &str) -> Result<(usize, usize), String> {
    let (k, n) = s
        .split_once('/')
        .ok_or_else(|| format!("--shard expects K/N, e.g. 2/4, got `{s}`"))?;
    let k: usize = k
        .trim()
        .parse()
        .map_err(|_| format!("--shard K must be a whole number, got `{k}`"))?;
    let n: usize = n
        .trim()
        .parse()
        .map_err(|_| format!("--shard N must be a whole number, got `{n}`"))?;
    if n == 0 || k == 0 || k > n {
        return Err(format!(
            "--shard K/N needs 1 <= K <= N (shards are numbered from 1), got {k}/{n}"
        ));
    }
    Ok((k, n))
}

/// Shard `k` of `n` (1-based) of the suite: the sorted, de-duplicated names,
/// dealt round-robin.
pub fn shard(names: &[String], k: usize, n: usize) -> Vec<String> {
    let mut v = names.to_vec();
    v.sort();
    v.dedup();
    v.into_iter()
        .enumerate()
        .filter(|(i, _)| i % n == k - 1)
        .map(|(_, s)| s)
        .collect()
}

/// Escapes text for XML 1.0 content and attributes ([`crate::report::escape`]),
/// with the control characters XML cannot carry replaced by `?`.
fn xml_escape(s: &str) -> String {
    let carried: String = s
        .chars()
        .map(|c| {
            if (c as u32) < 0x20 && !matches!(c, '\t' | '\n' | '\r') {
                '?'
            } else {
                c
            }
        })
        .collect();
    crate::report::escape(&carried)
}

/// JUnit XML of a suite: one testcase per scenario (and observation), with
/// a failure element listing the failed checks per seed.
pub fn junit_xml(suite: &SuiteResult, records: &[Vec<RunRecord>]) -> String {
    let failures = suite.scenarios.iter().filter(|s| !s.passed).count();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let name = match &suite.shard {
        Some(s) => format!("enmbench shard {s}"),
        None => "enmbench".to_string(),
    };
    x.push_str(&format!(
        "<testsuites name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" time=\"{:.3}\">\n",
        xml_escape(&name),
        suite.scenarios.len(),
        suite.wall_s
    ));
    x.push_str(&format!(
        "  <testsuite name=\"{}\" tests=\"{}\" failures=\"{failures}\" errors=\"0\" skipped=\"0\" time=\"{:.3}\">\n",
        xml_escape(&name),
        suite.scenarios.len(),
        suite.wall_s
    ));
    for (i, s) in suite.scenarios.iter().enumerate() {
        let recs = records.get(i).map(Vec::as_slice).unwrap_or(&[]);
        let time = s.wall_s;
        x.push_str(&format!(
            "    <testcase classname=\"enmbench.{}\" name=\"{}\" time=\"{time:.3}\">\n",
            xml_escape(&s.observation),
            xml_escape(&s.scenario)
        ));
        x.push_str(&format!(
            "      <system-out>{}</system-out>\n",
            xml_escape(&summary_line(s))
        ));
        if !s.passed {
            let mut lines = Vec::new();
            for c in s.checks.iter().filter(|c| !c.passed) {
                lines.push(format!(
                    "{}: value {:?}, limit {}",
                    c.name, c.value, c.limit
                ));
            }
            for r in recs {
                for c in r.checks.iter().filter(|c| !c.passed) {
                    lines.push(format!(
                        "seed {}: {}: value {}, limit {}",
                        r.seed,
                        c.name,
                        c.value.map_or("none".into(), |v| format!("{v:.3}")),
                        c.limit
                    ));
                }
            }
            let msg = format!(
                "{} of {} seeds passed",
                (s.pass_rate * recs.len() as f64).round(),
                recs.len()
            );
            x.push_str(&format!(
                "      <failure message=\"{}\" type=\"ExpectationFailed\">{}</failure>\n",
                xml_escape(&msg),
                xml_escape(&lines.join("\n"))
            ));
        }
        x.push_str("    </testcase>\n");
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_scenario_parses() {
        for n in builtin_names() {
            let s = load(n).unwrap_or_else(|e| panic!("{n}: {e:#}"));
            assert_eq!(s.name, n);
        }
    }

    #[test]
    fn the_likelihood_field_runs_with_nav2_defaults_unless_asked() {
        let mut sc = load("box_room_kidnap").unwrap();
        assert!(sc.localizer.recovery);
        let s = RunSettings {
            observation: Some(ObservationKind::LikelihoodField),
            seeds: Some(3),
            particles: Some(500),
            kidnap_rate_per_m: None,
            record: false,
        };
        let (_, cfg, seeds) = effective(&sc, &s);
        assert!(!cfg.recovery);
        assert_eq!(cfg.global_tempering, 1.0);
        assert!(!cfg.mode_floor);
        // Exactly what the former override (recovery, tempering and mode
        // floor reset) gave, on the nav2_amcl preset's filter, whose
        // global search updates at every gate as before.
        assert_eq!(
            cfg,
            LocalizerConfig {
                preset: crate::localizer::Preset::Nav2Amcl,
                observation: ObservationKind::LikelihoodField,
                particles: 500,
                tracking_particles: 300,
                recovery: false,
                global_tempering: 1.0,
                mode_floor: false,
                sparse_search: false,
                ..sc.localizer.clone()
            }
        );
        assert_eq!(cfg.particles, 500);
        assert_eq!(cfg.tracking_particles, 300);
        assert_eq!(seeds, vec![0, 1, 2]);
        sc.likelihood_field_recovery = true;
        assert!(effective(&sc, &s).1.recovery);
        let enm = RunSettings {
            observation: Some(ObservationKind::Enm),
            ..s
        };
        sc.likelihood_field_recovery = false;
        let (_, cfg, _) = effective(&sc, &enm);
        assert!(cfg.recovery);
        assert_eq!(cfg.global_tempering, sc.localizer.global_tempering);
        assert!(cfg.global_tempering < 1.0);
        assert!(cfg.mode_floor);
    }

    #[test]
    fn shards_partition_the_suite() {
        let names: Vec<String> = (0..11).map(|i| format!("s{i:02}")).collect();
        for n in 1..5 {
            let mut all: Vec<String> = (1..=n).flat_map(|k| shard(&names, k, n)).collect();
            all.sort();
            assert_eq!(all, names, "n = {n}");
        }
        assert!(parse_shard("0/3").is_err());
        assert!(parse_shard("4/3").is_err());
        assert_eq!(parse_shard("2/3").unwrap(), (2, 3));
    }

    #[test]
    fn junit_times_and_the_summary_line_carry_each_scenarios_wall_time_and_real_time_factor() {
        let sc = load("box_room_global").unwrap();
        let mut summary = summarize(&sc, ObservationKind::Enm, &[]);
        summary.wall_s = 12.5;
        summary.simulated_s = 50.0;
        assert_eq!(summary.x_real_time(), 4.0);
        let line = summary_line(&summary);
        assert!(line.contains("12.5 s, 4.00x real time"), "{line}");
        let suite = SuiteResult {
            shard: None,
            scenarios: vec![summary],
            passed: false,
            wall_s: 20.0,
        };
        let xml = junit_xml(&suite, &[Vec::new()]);
        assert!(
            xml.contains("name=\"box_room_global\" time=\"12.500\""),
            "{xml}"
        );
        assert!(xml.contains("time=\"20.000\""), "{xml}");
    }

    #[test]
    fn xml_is_escaped() {
        assert_eq!(
            xml_escape("a<b & \"c\" 'd'>"),
            "a&lt;b &amp; &quot;c&quot; &#39;d&#39;&gt;"
        );
        assert_eq!(xml_escape("x\u{1}y"), "x?y");
    }
}
