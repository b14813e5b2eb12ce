//! Campaigns: global localization over many generated worlds of one
//! family, scored against each world's measured ambiguity.
//!
//! Layout of a campaign directory:
//!
//! ```text
//! <out>/worlds/<family>_<seed>.toml       generated worlds (worldgen)
//! <out>/scenarios/<family>_<seed>.toml    one scenario each (global or kidnap)
//! <out>/runs/<scenario>/<observation>/seed-<n>/metrics.json   run records
//! <out>/campaign.csv, campaign.json, campaign.svg             the aggregate
//! ```
//!
//! A scenario whose run records are all present is not run again, so an
//! interrupted campaign resumes where it stopped, and the shards of a
//! campaign (`--shard K/N`, worlds dealt round-robin) can run on different
//! machines into copies of one directory: a last run over the merged
//! directory only aggregates.

mod html;
pub mod merge;
mod plot;

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use sim::DVec2;

use crate::localizer::ObservationKind;
use crate::scenario::record::RunRecord;
use crate::scenario::suite::{self, RunSettings};

/// Simulated seconds of a campaign scenario (the quick smoke run: 20).
pub const DURATION_S: f64 = 40.0;
/// A global run succeeds when it truly converges within this, a kidnap run
/// when it recovers within this of the kidnap, seconds (the quick run:
/// [`QUICK_WITHIN_S`]).
pub const CONVERGE_WITHIN_S: f64 = 30.0;
/// Simulated seconds of the quick smoke run.
pub const QUICK_DURATION_S: f64 = 12.0;
/// The quick run's [`CONVERGE_WITHIN_S`], seconds.
pub const QUICK_WITHIN_S: f64 = 7.0;
/// The quick run's training iterations (the fewest that still learn a
/// usable ENM of a small office world).
pub const QUICK_ITERATIONS: usize = 1000;
/// When a kidnap campaign carries the robot off, seconds after the start
/// (tracking from the known start until then).
pub const KIDNAP_AT_S: f64 = 5.0;

/// What each campaign scenario tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CampaignKind {
    /// A global start at the world's probe pose, then its mapping route.
    Global,
    /// A known start at the probe pose, then, at [`KIDNAP_AT_S`], a kidnap
    /// to the pose elsewhere that looks most like the robot's (the
    /// scenario's `to = "look-alike"`).
    Kidnap,
}

impl CampaignKind {
    pub fn name(self) -> &'static str {
        match self {
            CampaignKind::Global => "global",
            CampaignKind::Kidnap => "kidnap",
        }
    }
}

/// What a campaign runs.
#[derive(Clone, Debug)]
pub struct Campaign {
    pub family: worldgen::Family,
    /// World seeds `first_seed .. first_seed + worlds`.
    pub first_seed: u64,
    pub worlds: usize,
    /// Seeds per scenario.
    pub seeds: usize,
    pub observations: Vec<ObservationKind>,
    pub kind: CampaignKind,
    /// Override of the global particle count.
    pub particles: Option<usize>,
    /// Shard `k` of `n` (1-based), worlds dealt round-robin.
    pub shard: Option<(usize, usize)>,
    /// Smoke run: short training recipe, 20 s scenarios.
    pub quick: bool,
    pub out: PathBuf,
}

/// What a campaign runs, as `campaign.json` records it (the shards a
/// merge joins must agree on it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Settings {
    pub family: String,
    pub scenario: CampaignKind,
    pub first_seed: u64,
    pub worlds: usize,
    pub seeds: usize,
    pub observations: Vec<ObservationKind>,
    pub particles: Option<usize>,
    pub quick: bool,
}

/// One generated world of a campaign and its scenario.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CampaignWorld {
    pub name: String,
    pub seed: u64,
    pub units: usize,
    pub variation: f64,
    pub landmarks: usize,
    /// Glass panes placed.
    #[serde(default)]
    pub glass: usize,
    /// Look-alike places of the scenario's start (worldgen::ambiguity).
    pub ambiguity: usize,
    pub world_file: PathBuf,
    pub scenario_file: PathBuf,
}

/// One run's result as a campaign scores it.
struct Outcome {
    /// Seconds to true convergence (kidnap: from the kidnap to recovery).
    time_s: Option<f64>,
    false_convergence: bool,
}

/// One row of the aggregate: a world under one observation model.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    pub world: String,
    pub observation: String,
    pub ambiguity: usize,
    pub seeds: usize,
    /// Share of seeds that truly converged (kidnap: recovered) within
    /// [`CONVERGE_WITHIN_S`].
    pub success_rate: f64,
    /// Share of seeds that declared convergence more than 1 m off (kidnap:
    /// still so at the end of the run).
    pub false_convergence_rate: f64,
    /// Mean time to converge (kidnap: to recover) over the seeds that did,
    /// seconds.
    pub convergence_s: Option<f64>,
    /// The command that reruns this world and model.
    pub rerun: String,
}

impl Campaign {
    /// What `campaign.json` records of this campaign.
    pub fn settings(&self) -> Settings {
        Settings {
            family: self.family.name().to_string(),
            scenario: self.kind,
            first_seed: self.first_seed,
            worlds: self.worlds,
            seeds: self.seeds,
            observations: self.observations.clone(),
            particles: self.particles,
            quick: self.quick,
        }
    }

    /// The campaign `settings` describe, unsharded, in `out`.
    pub fn from_settings(settings: &Settings, out: &Path) -> Result<Campaign> {
        Ok(Campaign {
            family: settings.family.parse().map_err(anyhow::Error::msg)?,
            first_seed: settings.first_seed,
            worlds: settings.worlds,
            seeds: settings.seeds,
            observations: settings.observations.clone(),
            kind: settings.scenario,
            particles: settings.particles,
            shard: None,
            quick: settings.quick,
            out: out.to_path_buf(),
        })
    }

    /// Generates (or regenerates: the same bytes) every world of this
    /// shard and writes its world file and scenario.
    pub fn prepare(&self) -> Result<Vec<CampaignWorld>> {
        let (wdir, sdir) = (self.out.join("worlds"), self.out.join("scenarios"));
        crate::outputs::prepare_dirs(&[], &[&self.out, &wdir, &sdir])?;
        let mut worlds = Vec::new();
        for (i, seed) in (self.first_seed..self.first_seed + self.worlds as u64).enumerate() {
            if let Some((k, n)) = self.shard
                && i % n != k - 1
            {
                continue;
            }
            let params = worldgen::Params::sampled(self.family, seed);
            let g = worldgen::generate(self.family, &params)?;
            let name = format!("{}_{seed}", self.family);
            let world_file = wdir.join(format!("{name}.toml"));
            logio::fsutil::write_file(&world_file, g.text.as_bytes())?;
            let scenario_file = sdir.join(format!("{name}.toml"));
            let text = self.scenario_text(&name, &g);
            logio::fsutil::write_file(&scenario_file, text.as_bytes())?;
            worlds.push(CampaignWorld {
                name,
                seed,
                units: g.units.len(),
                variation: params.variation,
                landmarks: g.landmarks,
                glass: g.glass,
                ambiguity: g.ambiguity.places,
                world_file,
                scenario_file,
            });
        }
        Ok(worlds)
    }

    /// The scenario of world `name` (its file in `worlds/`): a global start
    /// at the world's probe pose (whose ambiguity was measured), or a known
    /// start there and a kidnap to the most similar pose; then the world's
    /// mapping route from the segment the probe lies on.
    fn scenario_text(&self, name: &str, g: &worldgen::Generated) -> String {
        let (p, yaw) = g.probe;
        let route = route_from(&g.world.mapping_route, p);
        let pts: Vec<String> = route
            .iter()
            .map(|q| format!("[{:.3}, {:.3}]", q.x, q.y))
            .collect();
        let (duration, within) = self.timing();
        let mut t = String::new();
        let what = match self.kind {
            CampaignKind::Global => "global localization",
            CampaignKind::Kidnap => "a kidnap to the most similar pose",
        };
        let _ = writeln!(
            t,
            "# Campaign scenario: {what} from the probe pose of {name} \
             ({} look-alike places).",
            g.ambiguity.places
        );
        let _ = writeln!(t, "description = \"campaign: {what} in {name}\"");
        let world = toml::Value::String(format!("../worlds/{name}.toml"));
        let _ = writeln!(t, "world = {world}");
        let _ = writeln!(t, "duration_s = {duration:.1}\nseeds = {}", self.seeds);
        let _ = writeln!(
            t,
            "\n[mapping]\nroute = \"mapping\"\nduration_s = 900.0\nseed = 0"
        );
        if self.quick {
            let _ = writeln!(
                t,
                "[mapping.train]\niterations = {QUICK_ITERATIONS}\nframe_step = 10"
            );
        }
        let start = format!("[{:.3}, {:.3}, {:.4}]", p.x, p.y, yaw);
        let _ = writeln!(
            t,
            "\n[robot]\nstart = {start}\nwaypoints = [{}]",
            pts.join(", ")
        );
        // The scenario holds every setting of the run, so that the printed
        // rerun command repeats it exactly.
        let mut localizer = String::new();
        if let Some(n) = self.particles {
            let _ = writeln!(localizer, "particles = {n}");
        }
        if self.kind == CampaignKind::Kidnap {
            let _ = writeln!(localizer, "initial_pose = {start}");
        }
        if !localizer.is_empty() {
            let _ = write!(t, "\n[localizer]\n{localizer}");
        }
        match self.kind {
            CampaignKind::Global => {
                let _ = writeln!(t, "\n[expect]\nconverge_within_s = {within:.1}");
            }
            CampaignKind::Kidnap => {
                let _ = writeln!(
                    t,
                    "\n[[kidnap]]\nat_s = {KIDNAP_AT_S:.1}\nto = \"look-alike\""
                );
                let _ = writeln!(t, "\n[expect]\nrecover_within_s = {within:.1}");
            }
        }
        t
    }

    /// Simulated seconds of a scenario, and the seconds a run has to
    /// converge (or recover).
    fn timing(&self) -> (f64, f64) {
        if self.quick {
            (QUICK_DURATION_S, QUICK_WITHIN_S)
        } else {
            (DURATION_S, CONVERGE_WITHIN_S)
        }
    }

    /// Runs every scenario of `worlds` under every observation model,
    /// skipping those whose records are all present; returns the rows.
    pub fn run(&self, worlds: &[CampaignWorld]) -> Result<Vec<Row>> {
        let runs = self.out.join("runs");
        crate::outputs::prepare_dirs(&[], &[&runs])?;
        let mut rows = Vec::new();
        for w in worlds {
            let sc = suite::load(&w.scenario_file.display().to_string())?;
            for &obs in &self.observations {
                let dir = runs.join(&sc.name).join(obs.name());
                let records = match self.finished(&dir) {
                    Some(r) => {
                        println!("{} ({}): done before, kept", sc.name, obs.name());
                        r
                    }
                    None => {
                        let settings = RunSettings {
                            observation: Some(obs),
                            seeds: Some(self.seeds),
                            // In the scenario file.
                            particles: None,
                            kidnap_rate_per_m: None,
                            record: false,
                        };
                        let r = suite::run_scenario(&sc, &settings, Some(&runs))
                            .with_context(|| format!("running {}", sc.name))?;
                        println!("{}", suite::summary_line(&r.summary));
                        r.records
                    }
                };
                rows.push(self.row(w, obs, &records));
            }
        }
        Ok(rows)
    }

    /// The records of a finished scenario (every seed's `metrics.json`, as
    /// `enmbench report` reads and checks them), or `None` when any is
    /// missing or unusable (the scenario then runs again).
    fn finished(&self, dir: &Path) -> Option<Vec<RunRecord>> {
        (0..self.seeds)
            .map(|s| {
                let f = dir.join(format!("seed-{s}")).join("metrics.json");
                crate::report::read_run(&f).ok()
            })
            .collect()
    }

    fn row(&self, w: &CampaignWorld, obs: ObservationKind, records: &[RunRecord]) -> Row {
        let n = records.len().max(1) as f64;
        let within = self.timing().1;
        let outcomes: Vec<Outcome> = records.iter().map(|r| self.outcome(r)).collect();
        let times: Vec<f64> = outcomes
            .iter()
            .filter_map(|o| o.time_s.filter(|t| *t <= within))
            .collect();
        let falsely = outcomes.iter().filter(|o| o.false_convergence).count();
        Row {
            world: w.name.clone(),
            observation: obs.name().to_string(),
            ambiguity: w.ambiguity,
            seeds: records.len(),
            success_rate: times.len() as f64 / n,
            false_convergence_rate: falsely as f64 / n,
            convergence_s: (!times.is_empty())
                .then(|| times.iter().sum::<f64>() / times.len() as f64),
            rerun: format!(
                "enmbench run {} --seeds {} --observation {}",
                w.scenario_file.display(),
                self.seeds,
                obs.name()
            ),
        }
    }

    /// What one run achieved: the time to (re)converge, and whether it
    /// converged falsely.
    fn outcome(&self, r: &RunRecord) -> Outcome {
        match self.kind {
            CampaignKind::Global => Outcome {
                time_s: r.metrics.true_convergence_s,
                false_convergence: r.metrics.false_convergence_frames > 0,
            },
            // Right after a kidnap the filter is necessarily sure of the
            // old place: false convergence is still being sure of a wrong
            // place when the run ends.
            CampaignKind::Kidnap => Outcome {
                time_s: r.metrics.kidnaps.first().and_then(|k| k.recovery_s),
                false_convergence: r
                    .timeline
                    .last()
                    .is_some_and(|p| p.declared && p.err_m > crate::metrics::FALSE_CONVERGENCE_M),
            },
        }
    }

    /// Writes `campaign.csv`, `campaign.json`, `campaign.svg` and
    /// `campaign.html` (with the pictures of each model's [`WORST_SHOWN`]
    /// worst worlds).
    pub fn write(&self, worlds: &[CampaignWorld], rows: &[Row]) -> Result<()> {
        let mut csv = String::from(
            "world,observation,ambiguity,seeds,success_rate,false_convergence_rate,convergence_s\n",
        );
        for r in rows {
            let _ = writeln!(
                csv,
                "{},{},{},{},{:.3},{:.3},{}",
                r.world,
                r.observation,
                r.ambiguity,
                r.seeds,
                r.success_rate,
                r.false_convergence_rate,
                r.convergence_s.map_or(String::new(), |t| format!("{t:.2}"))
            );
        }
        let curves = plot::campaign_svg(rows)?;
        let worst: Vec<html::WorstWorld> = worst(rows, WORST_SHOWN)
            .into_iter()
            .map(|row| html::WorstWorld {
                row,
                picture: self.picture(worlds, row),
            })
            .collect();
        let page = html::page(self, &self.summary(rows), &curves, &worst);
        let mut outs = crate::outputs::Batch::default();
        outs.bytes(&self.out.join("campaign.csv"), csv.as_bytes())?;
        outs.json(
            &self.out.join("campaign.json"),
            &serde_json::json!({
                "campaign": self.settings(),
                "shard": self.shard,
                "worlds": worlds,
                "rows": rows,
            }),
        )?;
        outs.bytes(&self.out.join("campaign.svg"), curves.as_bytes())?;
        outs.bytes(&self.out.join("campaign.html"), page.as_bytes())?;
        outs.commit()
    }

    /// The trajectories of `row`'s runs over its world, as SVG.
    fn picture(&self, worlds: &[CampaignWorld], row: &Row) -> Result<String, String> {
        let w = worlds
            .iter()
            .find(|w| w.name == row.world)
            .ok_or("world not in this shard")?;
        let world =
            sim::World::load(&w.world_file.display().to_string()).map_err(|e| e.to_string())?;
        let dir = self.out.join("runs").join(&w.name).join(&row.observation);
        let records = self
            .finished(&dir)
            .ok_or_else(|| format!("the run records in {} are incomplete", dir.display()))?;
        let runs: Vec<&RunRecord> = records.iter().collect();
        crate::report::plot::trajectory_svg(&runs, Some(&world)).map_err(|e| e.to_string())
    }

    /// The campaign in a few lines: each model's success and false
    /// convergence, then each pair of models compared on the same worlds.
    pub fn summary(&self, rows: &[Row]) -> Vec<String> {
        let mut lines = Vec::new();
        for obs in &self.observations {
            let mine: Vec<&Row> = rows
                .iter()
                .filter(|r| r.observation == obs.name())
                .collect();
            let mean = |f: fn(&Row) -> f64| {
                mine.iter().map(|r| f(r)).sum::<f64>() / mine.len().max(1) as f64
            };
            lines.push(format!(
                "{}: success {:.0}%, false convergence {:.0}% over {} worlds",
                obs.name(),
                100.0 * mean(|r| r.success_rate),
                100.0 * mean(|r| r.false_convergence_rate),
                mine.len()
            ));
        }
        for (i, a) in self.observations.iter().enumerate() {
            for b in &self.observations[i + 1..] {
                let (better, worse, same) = head_to_head(rows, a.name(), b.name());
                lines.push(format!(
                    "{} against {} on the same worlds and seeds: better success in {better}, \
                     worse in {worse}, the same in {same}",
                    a.name(),
                    b.name()
                ));
            }
        }
        lines
    }
}

/// Worst worlds of each model the summary and the page show.
pub const WORST_SHOWN: usize = 3;

/// The waypoints of `route` from the segment nearest to `p` on: the rest of
/// the route, then back along it to its start (leading waypoints within
/// 5 cm of `p` left out).
fn route_from(route: &[DVec2], p: DVec2) -> Vec<DVec2> {
    let nearest = (0..route.len().saturating_sub(1))
        .min_by(|&a, &b| {
            let d = |i: usize| sim::geometry::point_segment_distance(p, route[i], route[i + 1]);
            d(a).total_cmp(&d(b))
        })
        .unwrap_or(0);
    let back = route.len().saturating_sub(1);
    route[nearest + 1..]
        .iter()
        .chain(route[..back].iter().rev())
        .copied()
        .skip_while(|q| q.distance(p) <= 0.05)
        .collect()
}

/// Worlds where model `a` had a higher success rate than model `b`, a
/// lower one, and the same (worlds run under both).
pub fn head_to_head(rows: &[Row], a: &str, b: &str) -> (usize, usize, usize) {
    let mut counts = (0, 0, 0);
    for ra in rows.iter().filter(|r| r.observation == a) {
        let Some(rb) = rows
            .iter()
            .find(|r| r.observation == b && r.world == ra.world)
        else {
            continue;
        };
        match ra.success_rate.total_cmp(&rb.success_rate) {
            std::cmp::Ordering::Greater => counts.0 += 1,
            std::cmp::Ordering::Less => counts.1 += 1,
            std::cmp::Ordering::Equal => counts.2 += 1,
        }
    }
    counts
}

/// The worst worlds of each observation model, models in the order they
/// first appear: lowest success rate first (then most false convergence,
/// then by name), at most `n` per model.
pub fn worst(rows: &[Row], n: usize) -> Vec<&Row> {
    let mut models: Vec<&str> = Vec::new();
    for r in rows {
        if !models.contains(&r.observation.as_str()) {
            models.push(&r.observation);
        }
    }
    let mut out = Vec::new();
    for m in models {
        let mut v: Vec<&Row> = rows.iter().filter(|r| r.observation == m).collect();
        v.sort_by(|a, b| {
            a.success_rate
                .total_cmp(&b.success_rate)
                .then(
                    b.false_convergence_rate
                        .total_cmp(&a.false_convergence_rate),
                )
                .then(a.world.cmp(&b.world))
        });
        out.extend(v.into_iter().take(n));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(world: &str, observation: &str, success_rate: f64) -> Row {
        Row {
            world: world.into(),
            observation: observation.into(),
            ambiguity: 1,
            seeds: 2,
            success_rate,
            false_convergence_rate: 0.0,
            convergence_s: None,
            rerun: String::new(),
        }
    }

    #[test]
    fn head_to_head_compares_the_same_worlds_only() {
        let rows = [
            row("w0", "enm", 1.0),
            row("w0", "lf", 0.5),
            row("w1", "enm", 0.0),
            row("w1", "lf", 0.5),
            row("w2", "enm", 1.0),
            row("w2", "lf", 1.0),
            row("w3", "enm", 1.0),
        ];
        assert_eq!(head_to_head(&rows, "enm", "lf"), (1, 1, 1));
        assert_eq!(head_to_head(&rows, "lf", "enm"), (1, 1, 1));
        let w = |n| -> Vec<(&str, &str)> {
            worst(&rows, n)
                .iter()
                .map(|r| (r.world.as_str(), r.observation.as_str()))
                .collect()
        };
        assert_eq!(w(1), [("w1", "enm"), ("w0", "lf")]);
        assert_eq!(
            w(2),
            [("w1", "enm"), ("w0", "enm"), ("w0", "lf"), ("w1", "lf")]
        );
    }

    #[test]
    fn the_route_continues_from_the_segment_under_the_start() {
        let r = [
            DVec2::new(0.0, 0.0),
            DVec2::new(4.0, 0.0),
            DVec2::new(4.0, 3.0),
        ];
        // On the second segment: its end, then back along the route.
        let w = route_from(&r, DVec2::new(4.0, 1.0));
        assert_eq!(w, vec![r[2], r[1], r[0]]);
        // On a waypoint: that waypoint is left out, the way back keeps it.
        let w = route_from(&r, DVec2::new(4.0, 0.0));
        assert_eq!(w, vec![r[2], r[1], r[0]]);
        let w = route_from(&r, DVec2::new(1.0, 0.0));
        assert_eq!(w, vec![r[1], r[2], r[1], r[0]]);
    }
}
