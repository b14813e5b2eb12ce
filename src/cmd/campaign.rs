//! `enmbench campaign`: global localization over many generated worlds of
//! one family, each scored against its measured ambiguity (layout and
//! resumption in [`crate::campaign`]).

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use crate::campaign::{self, Campaign, CampaignKind};
use crate::localizer::ObservationKind;
use crate::scenario::suite;

/// Arguments of `enmbench campaign`.
#[derive(Debug, Args)]
pub struct CampaignArgs {
    /// World family (see `enmbench world generate --help`).
    #[arg(long, value_parser = crate::cli::parse_family)]
    pub family: worldgen::Family,
    /// Number of worlds, 1 to 10,000 (world seeds first-seed, first-seed + 1, ...).
    #[arg(long, default_value_t = 10)]
    pub worlds: usize,
    /// First world seed.
    #[arg(long, default_value_t = 0)]
    pub first_seed: u64,
    /// Seeds per world and observation model, 1 to 10,000.
    #[arg(long, default_value_t = 3, value_parser = crate::cli::seed_count)]
    pub seeds: usize,
    /// What each scenario tests.
    #[arg(long, value_enum, default_value = "global")]
    pub scenario: CampaignKind,
    /// Observation models, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "enm")]
    pub observation: Vec<ObservationKind>,
    /// Global particle count (default: the localizer's, 80,000).
    #[arg(long)]
    pub particles: Option<usize>,
    /// Run shard K of N (1 <= K <= N): the worlds dealt round-robin.
    #[arg(long, value_parser = suite::parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// A smoke run: a 1,000-iteration training recipe and 12 s scenarios.
    #[arg(long)]
    pub quick: bool,
    /// Campaign directory (worlds, scenarios, runs, aggregate).
    #[arg(long, default_value = "campaign")]
    pub out: PathBuf,
}

pub fn run(args: CampaignArgs) -> Result<()> {
    if args.worlds == 0 || args.worlds > 10_000 {
        bail!("--worlds must be 1 to 10000, got {}", args.worlds);
    }
    if args.particles == Some(0) {
        bail!("--particles must be at least 1");
    }
    let mut observations = args.observation.clone();
    observations.dedup();
    let c = Campaign {
        family: args.family,
        first_seed: args.first_seed,
        worlds: args.worlds,
        seeds: args.seeds,
        observations,
        kind: args.scenario,
        particles: args.particles,
        shard: args.shard,
        quick: args.quick,
        out: args.out.clone(),
    };
    let worlds = c.prepare()?;
    println!(
        "{} {} worlds in {} (ambiguity of the starts: {})",
        worlds.len(),
        c.family,
        c.out.display(),
        worlds
            .iter()
            .map(|w| w.ambiguity.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    );
    let rows = c.run(&worlds)?;
    c.write(&worlds, &rows)?;
    for line in c.summary(&rows) {
        println!("{line}");
    }
    println!("worst worlds of each model:");
    for r in campaign::worst(&rows, campaign::WORST_SHOWN) {
        println!(
            "  {} ({}, {} look-alikes): success {:.0}%, false convergence {:.0}%; rerun: {}",
            r.world,
            r.observation,
            r.ambiguity,
            100.0 * r.success_rate,
            100.0 * r.false_convergence_rate,
            r.rerun
        );
    }
    println!(
        "wrote {}, campaign.json, campaign.svg and campaign.html",
        c.out.join("campaign.csv").display()
    );
    Ok(())
}
