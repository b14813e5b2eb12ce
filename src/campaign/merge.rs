//! `enmbench report merge` over campaign directories: the shards of one
//! campaign (`enmbench campaign --shard K/N`, each run into its own
//! directory) joined into one, with the aggregate written again over all
//! worlds.
//!
//! The shards must record the same campaign (`campaign.json`: family,
//! scenario, world seeds, seeds, models, particles, recipe) and hold
//! distinct worlds. Their `runs/` are joined as `enmbench report merge`
//! joins the shards of `enmbench test`; their `worlds/` and `scenarios/`
//! are copied. Everything is checked before anything is written.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::{Campaign, CampaignWorld, Row, Settings};
use crate::report::merge as suite_merge;

/// What a campaign merge did.
pub struct Merged {
    pub worlds: usize,
    pub rows: usize,
    /// [`Campaign::summary`] of the merged rows.
    pub summary: Vec<String>,
    /// Worlds and models whose runs are incomplete (left out of the
    /// aggregate).
    pub missing: Vec<String>,
}

/// Whether `dir` is a campaign directory (it has a `campaign.json`).
pub fn is_campaign(dir: &Path) -> bool {
    dir.join("campaign.json").is_file()
}

/// The settings and worlds `campaign.json` in `dir` records.
fn read_record(dir: &Path) -> Result<(Settings, Vec<CampaignWorld>)> {
    let p = dir.join("campaign.json");
    let v: serde_json::Value = crate::report::read_json(&p)?;
    let settings: Settings = serde_json::from_value(v["campaign"].clone())
        .with_context(|| format!("{}: no campaign settings", p.display()))?;
    let worlds: Vec<CampaignWorld> = serde_json::from_value(v["worlds"].clone())
        .with_context(|| format!("{}: no world list", p.display()))?;
    Ok((settings, worlds))
}

/// Merges the campaign directories `inputs` into `out` (new or empty).
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<Merged> {
    suite_merge::check_inputs_and_output(inputs, out)?;
    let mut settings: Option<Settings> = None;
    let mut by_name: BTreeMap<String, (CampaignWorld, PathBuf)> = BTreeMap::new();
    for input in inputs {
        let (s, worlds) = read_record(input)?;
        match &settings {
            None => settings = Some(s),
            Some(first) if *first != s => bail!(
                "`{}` records another campaign than `{}`: {s:?} against {first:?}",
                input.display(),
                inputs[0].display()
            ),
            Some(_) => {}
        }
        for w in worlds {
            let name = w.name.clone();
            if let Some((_, other)) = by_name.insert(name.clone(), (w, input.clone())) {
                bail!(
                    "world {name} is in both `{}` and `{}`: merge each shard once",
                    other.display(),
                    input.display()
                );
            }
        }
    }
    let settings = settings.expect("at least one input");
    let runs: Vec<PathBuf> = inputs.iter().map(|i| i.join("runs")).collect();
    suite_merge::merge(&runs, &out.join("runs"))?;
    for input in inputs {
        for sub in ["worlds", "scenarios"] {
            suite_merge::copy_tree(&input.join(sub), &out.join(sub))?;
        }
    }
    let c = Campaign::from_settings(&settings, out)?;
    // The shards' own entries, their files now in `out`, in seed order.
    let mut worlds: Vec<CampaignWorld> = by_name
        .into_values()
        .map(|(w, _)| CampaignWorld {
            world_file: out.join("worlds").join(format!("{}.toml", w.name)),
            scenario_file: out.join("scenarios").join(format!("{}.toml", w.name)),
            ..w
        })
        .collect();
    worlds.sort_by_key(|w| w.seed);
    let (rows, missing) = c.rows_on_disk(&worlds);
    c.write(&worlds, &rows)?;
    Ok(Merged {
        worlds: worlds.len(),
        rows: rows.len(),
        summary: c.summary(&rows),
        missing,
    })
}

impl Campaign {
    /// The rows of every world and model whose runs are all on disk, and
    /// the names of those that are not.
    fn rows_on_disk(&self, worlds: &[CampaignWorld]) -> (Vec<Row>, Vec<String>) {
        let (mut rows, mut missing) = (Vec::new(), Vec::new());
        for w in worlds {
            for &obs in &self.observations {
                let dir = self.out.join("runs").join(&w.name).join(obs.name());
                match self.finished(&dir) {
                    Some(records) => rows.push(self.row(w, obs, &records)),
                    None => missing.push(format!("{} ({})", w.name, obs.name())),
                }
            }
        }
        (rows, missing)
    }
}
