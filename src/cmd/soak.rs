//! `enmbench soak`: the arguments, the table and the summary of a soak
//! ([`crate::soak`]).

use crate::scenario::suite;
use crate::soak::{
    LOST_TRACK_M, LOST_TRACK_S, Sample, Soak, SoakPlan, SoakReport, fmt_mem, fmt_opt,
};
use anyhow::{Result, bail};
use clap::Args;
use std::path::Path;
use std::path::PathBuf;

/// Longest soak accepted, hours (the simulator's limit is 1e7 s).
const MAX_HOURS: f64 = 2000.0;

/// Arguments of `enmbench soak`.
#[derive(Debug, Args)]
pub struct SoakArgs {
    /// World: a built-in name (see `enmbench world --list`) or a world file path.
    #[arg(long, default_value = "inhouse")]
    pub world: String,
    /// Simulated duration, hours.
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub hours: f64,
    /// Seed of the simulator and the filter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// JSON summary to write.
    #[arg(long, default_value = "soak.json")]
    pub out: PathBuf,
    /// Route: `mapping` (the world's coverage tour), a route of the world, or a route file.
    /// Driven again each time it ends.
    #[arg(long, default_value = "mapping")]
    pub route: String,
    /// Scenario (shipped name or path) whose mapping and localizer settings are used
    /// (default: `<world>_seq1`, else the first shipped scenario on the world).
    #[arg(long)]
    pub scenario: Option<String>,
    /// A trained ENM (safetensors) to use instead of the scenario's cached model.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Sample period (memory, error, particles), simulated seconds.
    #[arg(long, default_value_t = 60.0)]
    pub sample_s: f64,
    /// Table row period, simulated seconds.
    #[arg(long, default_value_t = 600.0)]
    pub table_s: f64,
    /// Warm-up: the peak RSS after this many simulated seconds is the reference of the memory check.
    #[arg(long, default_value_t = 300.0)]
    pub warmup_s: f64,
    /// Allowed growth of the peak RSS after the warm-up, MiB.
    #[arg(long, default_value_t = 4.0)]
    pub rss_tolerance_mib: f64,
    /// Start the filter this far from the true initial pose: dx, dy (metres, map frame), dyaw
    /// (radians). For checking that the soak catches a filter that is off track.
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 1,
        default_value = "0,0,0",
        allow_negative_numbers = true
    )]
    pub initial_offset: Vec<f64>,
}

const TABLE_HEADER: &str = "  sim min    wall s  x real   RSS MiB  peak MiB   err cm  yaw deg  RMSE cm   max cm  particles  lost  reexp";

fn table_row(s: &Sample) -> String {
    let x_real = if s.wall_s > 0.0 {
        s.sim_s / s.wall_s
    } else {
        0.0
    };
    format!(
        "{:>9.1} {:>9.1} {:>7.2} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8.1} {:>10} {:>5} {:>6}",
        s.sim_s / 60.0,
        s.wall_s,
        x_real,
        s.rss_mib.map_or("n/a".into(), |v| format!("{v:.1}")),
        s.peak_rss_mib.map_or("n/a".into(), |v| format!("{v:.1}")),
        fmt_opt(s.error_m.map(|e| e * 100.0), 1),
        fmt_opt(s.yaw_error_deg, 2),
        fmt_opt(s.window_rmse_cm, 1),
        s.window_max_error_m * 100.0,
        s.particles,
        s.lost_updates,
        s.reexpansions,
    )
}

/// The plan of `args`, its numbers checked; an error names the flag, what it
/// takes and the value given.
fn plan(args: &SoakArgs) -> Result<SoakPlan> {
    if !(args.hours.is_finite() && args.hours > 0.0 && args.hours <= MAX_HOURS) {
        bail!(
            "--hours must be a positive number of simulated hours (at most {MAX_HOURS}), got {}",
            args.hours
        );
    }
    for (flag, v) in [("--sample-s", args.sample_s), ("--table-s", args.table_s)] {
        if !(v.is_finite() && v > 0.0) {
            bail!("{flag} must be a positive number of simulated seconds, got {v}");
        }
    }
    if !(args.warmup_s.is_finite() && args.warmup_s >= 0.0) {
        bail!(
            "--warmup-s must be a number of simulated seconds >= 0, got {}",
            args.warmup_s
        );
    }
    if !(args.rss_tolerance_mib.is_finite() && args.rss_tolerance_mib >= 0.0) {
        bail!(
            "--rss-tolerance-mib must be a number of MiB >= 0, got {}",
            args.rss_tolerance_mib
        );
    }
    let initial_offset: [f64; 3] = match args.initial_offset[..] {
        [x, y, yaw] if [x, y, yaw].iter().all(|v| v.is_finite()) => [x, y, yaw],
        _ => bail!(
            "--initial-offset takes three finite numbers dx,dy,dyaw (metres, metres, radians), got {:?}",
            args.initial_offset
        ),
    };
    Ok(SoakPlan {
        world: args.world.clone(),
        route: args.route.clone(),
        scenario: args.scenario.clone(),
        model: args.model.clone(),
        seed: args.seed,
        duration_s: args.hours * 3600.0,
        initial_offset,
        sample_s: args.sample_s,
        table_s: args.table_s,
        warmup_s: args.warmup_s,
        rss_tolerance_mib: args.rss_tolerance_mib,
    })
}

/// `enmbench soak`: sets up, runs the loop, writes the summary (`--out`) and
/// fails when track was lost or the memory grew.
pub fn run(args: SoakArgs) -> Result<()> {
    let soak = Soak::prepare(plan(&args)?)?;
    let setup = soak.setup();
    println!(
        "soak: world {}, route {}, {:.2} h simulated, seed {}, model: {}",
        setup.world,
        soak.route_name(),
        args.hours,
        args.seed,
        setup.model_source
    );
    println!("{TABLE_HEADER}");
    let (report, mem_note) = soak.run(|s| println!("{}", table_row(s)))?;
    suite::write_json(&args.out, &report)?;
    print_summary(&report, mem_note.as_deref());
    println!("summary in {}", args.out.display());
    verdict(&report, &args.out)
}

fn print_summary(r: &SoakReport, mem_note: Option<&str>) {
    println!(
        "simulated {:.1} min in {:.1} s wall ({:.2}x real time; setup {:.1} s), {:.0} m driven, {} route restarts, {} collisions",
        r.simulated_s / 60.0,
        r.wall_s,
        r.real_time_factor,
        r.setup_s,
        r.distance_m,
        r.route_restarts,
        r.collisions
    );
    println!(
        "memory ({}{}): RSS start {} MiB, end {} MiB; peak after warm-up ({:.0} s) {} MiB, at the end {} MiB (tolerance +{:.1} MiB)",
        r.memory_source,
        if r.peak_reset_after_setup {
            ", peak reset after setup"
        } else {
            ""
        },
        fmt_mem(r.rss_start_mib),
        fmt_mem(r.rss_end_mib),
        r.warmup_s,
        fmt_mem(r.peak_rss_after_warmup_mib),
        fmt_mem(r.peak_rss_end_mib),
        r.rss_tolerance_mib
    );
    if let Some(n) = mem_note {
        println!("{n}");
    }
    println!(
        "tracking: ATE {} cm / {} deg over {} frames, max error {:.1} cm / {:.2} deg, longest above 1 m {:.2} s; {} updates at {} Hz; lost {} updates ({} episodes), {} re-expansions",
        fmt_opt(r.ate_cm, 2),
        fmt_opt(r.ate_deg, 3),
        r.frames,
        r.max_error_m * 100.0,
        r.max_yaw_error_deg,
        r.longest_above_1m_s,
        r.updates,
        fmt_opt(r.tracking_hz, 0),
        r.lost_updates,
        r.lost_episodes,
        r.reexpansions
    );
    for c in &r.checks {
        println!(
            "  {} {} = {} (limit {})",
            if c.passed { "PASS" } else { "FAIL" },
            c.name,
            fmt_opt(c.value, 3),
            c.limit
        );
    }
}

fn verdict(r: &SoakReport, out: &Path) -> Result<()> {
    let mut why = Vec::new();
    if let Some(t) = r.lost_track_at_s {
        why.push(format!(
            "lost track: the location error stayed above {LOST_TRACK_M} m for more than {LOST_TRACK_S} s from t = {t:.1} s (run stopped there)"
        ));
    }
    if let Some(c) = r
        .checks
        .iter()
        .find(|c| c.name == "peak_rss_growth_mib" && !c.passed)
    {
        let mut s = format!(
            "memory grew: the peak RSS rose by {} MiB after the warm-up (tolerance {} MiB)",
            fmt_opt(c.value, 1),
            c.limit
        );
        if r.reexpansions_after_warmup > 0 {
            s.push_str(&format!(
                "; the filter re-expanded to {} particles {} time(s) after the warm-up, which needs more memory than tracking",
                r.localizer.particles, r.reexpansions_after_warmup
            ));
        }
        why.push(s);
    }
    if why.is_empty() {
        println!("PASS soak");
        Ok(())
    } else {
        bail!("soak failed ({}): {}", out.display(), why.join("; "))
    }
}
