//! `enmbench fuzz`: structured-mutation fuzzing of the file readers (see
//! [`crate::fuzz`] for how it works).

use crate::fuzz::corpus::{Corpus, decode_input};
use crate::fuzz::supervisor::{self, Options, Report, Scratch, mem_flag};
use crate::fuzz::worker::{self, WorkerJob};
use crate::fuzz::{DEFAULT_MEM_MIB, Target};
use anyhow::{Context, Result, bail};
use clap::Args;
use std::path::{Path, PathBuf};

/// Arguments of `enmbench fuzz`.
#[derive(Debug, Args)]
pub struct FuzzArgs {
    /// Reader to fuzz.
    #[arg(value_enum)]
    pub target: Target,
    /// Number of executions (the seeds themselves first, then mutated seeds).
    #[arg(long, required_unless_present = "input")]
    pub runs: Option<u64>,
    /// Seed of the mutations: the same seed and corpus give the same inputs on any machine.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Seed corpus directory [default: fuzz/corpus/<target>].
    #[arg(long)]
    pub corpus: Option<PathBuf>,
    /// Address-space cap of the worker process, MiB (0: none); an allocation past it is a crash.
    #[arg(long, default_value_t = DEFAULT_MEM_MIB)]
    pub mem_mib: u64,
    /// An execution running longer than this, milliseconds, is a crash (hang).
    #[arg(long, default_value_t = 10_000)]
    pub timeout_ms: u64,
    /// Output directory: crashing inputs go to <out>/crashes, the summary to
    /// <out>/<target>-summary.json.
    #[arg(long, default_value = "fuzz-out")]
    pub out: PathBuf,
    /// Worker processes running side by side (each takes a contiguous share of the executions).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Executions between two progress reports of a worker; after a worker dies, up to this
    /// many are replayed one by one to find the input that killed it.
    #[arg(long, default_value_t = 1000)]
    pub batch: u64,
    /// Run one saved input (e.g. a file from <out>/crashes) in this process instead of
    /// fuzzing: a crash shows its panic message and backtrace as usual.
    #[arg(long, conflicts_with = "runs")]
    pub input: Option<PathBuf>,
    /// Internal: run as a worker of a supervising `enmbench fuzz`.
    #[arg(long, hide = true)]
    pub worker: bool,
    /// Internal (worker): first execution index; `--runs` is then one past the last.
    #[arg(long, hide = true, default_value_t = 0)]
    pub from: u64,
    /// Internal (worker): executions between two reports.
    #[arg(long, hide = true, default_value_t = 1000)]
    pub report_every: u64,
    /// Internal (worker): scratch directory.
    #[arg(long, hide = true)]
    pub work_dir: Option<PathBuf>,
}

pub fn run(args: FuzzArgs) -> Result<()> {
    let corpus = match &args.corpus {
        Some(c) if !c.is_dir() => bail!(
            "--corpus {}: no such directory (give a directory of seed files)",
            c.display()
        ),
        Some(c) => {
            Some(std::path::absolute(c).with_context(|| format!("resolving {}", c.display()))?)
        }
        None => None,
    };
    if args.worker {
        let Some(work_dir) = args.work_dir else {
            bail!("--worker needs --work-dir");
        };
        return worker::run(&WorkerJob {
            target: args.target,
            corpus,
            seed: args.seed,
            from: args.from,
            to: args.runs.unwrap_or(args.from),
            report_every: args.report_every.max(1),
            work_dir,
            mem_mib: args.mem_mib,
            timeout_ms: args.timeout_ms.max(1),
        });
    }
    if let Some(input) = &args.input {
        return run_input(args.target, input, corpus.as_deref(), args.mem_mib);
    }
    let runs = args.runs.unwrap_or(0);
    if runs == 0 {
        bail!("--runs must be at least 1");
    }
    if args.timeout_ms == 0 || args.batch == 0 || args.jobs == 0 {
        bail!("--timeout-ms, --batch and --jobs must be at least 1");
    }
    let opts = Options {
        target: args.target,
        corpus,
        seed: args.seed,
        runs,
        mem_mib: args.mem_mib,
        timeout_ms: args.timeout_ms,
        out: args.out.clone(),
        jobs: args.jobs,
        batch: args.batch,
    };
    let report = supervisor::run(&opts)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the output directory {}", args.out.display()))?;
    let json_path = args
        .out
        .join(format!("{}-summary.json", args.target.name()));
    let json = serde_json::to_string_pretty(&report).context("serializing the fuzz summary")?;
    crate::scenario::suite::write_output(&json_path, (json + "\n").as_bytes())?;
    print_report(&report, &json_path);
    if report.crashes > 0 {
        bail!(
            "{} crash(es) ({} distinct) in the {} reader; inputs saved under {}",
            report.crashes,
            report.distinct_crashes,
            report.target,
            args.out.join("crashes").display()
        );
    }
    if report.executions != report.runs {
        bail!(
            "only {} of {} executions ran",
            report.executions,
            report.runs
        );
    }
    Ok(())
}

fn print_report(r: &Report, json_path: &Path) {
    let pct = |n: u64| 100.0 * n as f64 / r.executions.max(1) as f64;
    println!(
        "fuzz {}: {} executions in {:.1} s ({:.0} exec/s), seed {}, {} worker start(s)",
        r.target, r.executions, r.wall_s, r.executions_per_s, r.seed, r.worker_starts
    );
    println!("  corpus: {} ({} seeds)", r.corpus, r.corpus_seeds.len());
    println!(
        "  accepted by the reader: {} ({:.1}%), rejected with an error: {}",
        r.accepted,
        pct(r.accepted),
        r.executions - r.accepted.min(r.executions) - r.crashes.min(r.executions)
    );
    if !r.top_rejections.is_empty() {
        println!("  most frequent rejections:");
        for (msg, n) in r.top_rejections.iter().take(5) {
            let mut m = msg.clone();
            if m.len() > 150 {
                m.truncate(m.floor_char_boundary(150));
                m.push_str("...");
            }
            println!("    {n:>8}  {m}");
        }
    }
    println!("  crashes: {} ({} distinct)", r.crashes, r.distinct_crashes);
    for g in &r.crash_groups {
        println!("    [{}x] {}: {}", g.count, g.kind, g.message);
        match g.files.first() {
            Some(f) => {
                println!(
                    "          first at execution {}: {}",
                    g.first_index,
                    f.display()
                );
                println!(
                    "          reproduce: enmbench fuzz {} --input {}{}",
                    r.target,
                    f.display(),
                    mem_flag(r.mem_mib)
                );
            }
            None => println!("          first at execution {}", g.first_index),
        }
    }
    println!("  summary: {}", json_path.display());
}

/// Runs one saved input in this process, with the same memory cap as a worker.
fn run_input(target: Target, input: &Path, corpus: Option<&Path>, mem_mib: u64) -> Result<()> {
    let bytes = std::fs::read(input).with_context(|| format!("reading {}", input.display()))?;
    let parts = decode_input(target, &bytes, input)?;
    let scratch = Scratch::new()?;
    // support files (a world's map) come with the corpus, when there is one
    if let Ok(c) = Corpus::load(target, corpus, &scratch.0) {
        c.install_support(&scratch.0)?;
    }
    worker::limit_resources(mem_mib)?;
    match target.exec(&parts, &scratch.0) {
        Ok(()) => println!(
            "{}: accepted by the {} reader (no crash)",
            input.display(),
            target.name()
        ),
        Err(e) => println!(
            "{}: rejected by the {} reader with an error (no crash): {e}",
            input.display(),
            target.name()
        ),
    }
    Ok(())
}
