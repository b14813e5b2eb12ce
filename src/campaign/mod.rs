//! Campaigns: global localization over many generated worlds of one
//! family, scored against each world's measured ambiguity.
//!
//! Layout of a campaign directory:
//!
//! ```text
//! <out>/worlds/<family>_<seed>.toml       generated worlds (worldgen)
//! <out>/scenarios/<family>_<seed>.toml    one global-localization scenario each
//! <out>/runs/<scenario>/<observation>/seed-<n>/metrics.json   run records
//! <out>/campaign.csv, campaign.json, campaign.svg             the aggregate
//! ```
//!
//! A scenario whose run records are all present is not run again, so an
//! interrupted campaign resumes where it stopped, and the shards of a
//! campaign (`--shard K/N`, worlds dealt round-robin) can run on different
//! machines into copies of one directory: a last run over the merged
//! directory only aggregates.

mod plot;

use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde::Serialize;
use sim::DVec2;

use crate::localizer::ObservationKind;
use crate::scenario::record::RunRecord;
use crate::scenario::suite::{self, RunSettings};

/// Simulated seconds of a campaign scenario (the quick smoke run: 20).
pub const DURATION_S: f64 = 40.0;
/// A run succeeds when it truly converges within this, seconds.
pub const CONVERGE_WITHIN_S: f64 = 30.0;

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
    /// Override of the global particle count.
    pub particles: Option<usize>,
    /// Shard `k` of `n` (1-based), worlds dealt round-robin.
    pub shard: Option<(usize, usize)>,
    /// Smoke run: short training recipe, 20 s scenarios.
    pub quick: bool,
    pub out: PathBuf,
}

/// One generated world of a campaign and its scenario.
#[derive(Clone, Debug, Serialize)]
pub struct CampaignWorld {
    pub name: String,
    pub seed: u64,
    pub units: usize,
    pub variation: f64,
    pub landmarks: usize,
    /// Look-alike places of the scenario's start (worldgen::ambiguity).
    pub ambiguity: usize,
    pub world_file: PathBuf,
    pub scenario_file: PathBuf,
}

/// One row of the aggregate: a world under one observation model.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub world: String,
    pub observation: String,
    pub ambiguity: usize,
    pub seeds: usize,
    /// Share of seeds that truly converged within [`CONVERGE_WITHIN_S`].
    pub success_rate: f64,
    /// Share of seeds that declared convergence more than 1 m off.
    pub false_convergence_rate: f64,
    /// Mean true convergence time over the seeds that converged, seconds.
    pub convergence_s: Option<f64>,
    /// The command that reruns this world and model.
    pub rerun: String,
}

impl Campaign {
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
            let text = self.scenario_text(&name, &world_file, &g);
            logio::fsutil::write_file(&scenario_file, text.as_bytes())?;
            worlds.push(CampaignWorld {
                name,
                seed,
                units: params.units,
                variation: params.variation,
                landmarks: g.landmarks,
                ambiguity: g.ambiguity.places,
                world_file,
                scenario_file,
            });
        }
        Ok(worlds)
    }

    /// The scenario of world `name`: a global start at the world's probe
    /// pose (whose ambiguity was measured), then its mapping route from the
    /// segment the probe lies on.
    fn scenario_text(&self, name: &str, world_file: &Path, g: &worldgen::Generated) -> String {
        let (p, yaw) = g.probe;
        let route = route_from(&g.world.mapping_route, p);
        let pts: Vec<String> = route
            .iter()
            .map(|q| format!("[{:.3}, {:.3}]", q.x, q.y))
            .collect();
        let mut t = String::new();
        let _ = writeln!(
            t,
            "# Campaign scenario: global localization from the probe pose of {name} \
             ({} look-alike places).",
            g.ambiguity.places
        );
        let _ = writeln!(
            t,
            "description = \"campaign: global localization in {name}\""
        );
        let world = toml::Value::String(world_file.display().to_string());
        let _ = writeln!(t, "world = {world}");
        let duration = if self.quick { 20.0 } else { DURATION_S };
        let _ = writeln!(t, "duration_s = {duration:.1}\nseeds = {}", self.seeds);
        let _ = writeln!(
            t,
            "\n[mapping]\nroute = \"mapping\"\nduration_s = 900.0\nseed = 0"
        );
        if self.quick {
            let _ = writeln!(t, "[mapping.train]\niterations = 1500\nframe_step = 10");
        }
        let _ = writeln!(
            t,
            "\n[robot]\nstart = [{:.3}, {:.3}, {:.4}]\nwaypoints = [{}]",
            p.x,
            p.y,
            yaw,
            pts.join(", ")
        );
        let _ = writeln!(t, "\n[expect]\nconverge_within_s = {CONVERGE_WITHIN_S:.1}");
        t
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
                            particles: self.particles,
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
        let conv: Vec<f64> = records
            .iter()
            .filter_map(|r| r.metrics.true_convergence_s)
            .filter(|t| *t <= CONVERGE_WITHIN_S)
            .collect();
        let falsely = records
            .iter()
            .filter(|r| r.metrics.false_convergence_frames > 0)
            .count();
        Row {
            world: w.name.clone(),
            observation: obs.name().to_string(),
            ambiguity: w.ambiguity,
            seeds: records.len(),
            success_rate: conv.len() as f64 / n,
            false_convergence_rate: falsely as f64 / n,
            convergence_s: (!conv.is_empty()).then(|| conv.iter().sum::<f64>() / conv.len() as f64),
            rerun: format!(
                "enmbench run {} --seeds {} --observation {}",
                w.scenario_file.display(),
                self.seeds,
                obs.name()
            ),
        }
    }

    /// Writes `campaign.csv`, `campaign.json` and `campaign.svg`.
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
        let mut outs = crate::outputs::Batch::default();
        outs.bytes(&self.out.join("campaign.csv"), csv.as_bytes())?;
        outs.json(
            &self.out.join("campaign.json"),
            &serde_json::json!({ "family": self.family.name(), "worlds": worlds, "rows": rows }),
        )?;
        outs.bytes(
            &self.out.join("campaign.svg"),
            plot::campaign_svg(rows)?.as_bytes(),
        )?;
        outs.commit()
    }
}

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

/// The rows' worst worlds: lowest success rate first (then most false
/// convergence), at most `n`.
pub fn worst(rows: &[Row], n: usize) -> Vec<&Row> {
    let mut v: Vec<&Row> = rows.iter().collect();
    v.sort_by(|a, b| {
        a.success_rate
            .total_cmp(&b.success_rate)
            .then(
                b.false_convergence_rate
                    .total_cmp(&a.false_convergence_rate),
            )
            .then(a.world.cmp(&b.world))
    });
    v.truncate(n);
    v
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
        let w: Vec<&str> = worst(&rows, 2).iter().map(|r| r.world.as_str()).collect();
        assert_eq!(w, ["w1", "w0"]);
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
