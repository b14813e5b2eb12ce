//! The worker process: runs a range of executions and reports on stdout.
//!
//! Protocol: one line per event, each starting with [`TAG`]:
//! - `done <next index> <accepted>`: every execution before `next index` has run;
//!   `accepted` of those since the previous report were accepted by the reader;
//! - `crash <index> <kind> <JSON string>`: execution `index` panicked (kind `panic`), or the
//!   harness itself failed on it (kind `harness`); the worker goes on;
//! - `rejected <JSON object>`: error messages (numbers masked) of the inputs the reader
//!   rejected since the previous report, with counts; sent just before a `done`;
//! - `timeout <index> <milliseconds> <accepted>`: execution `index` ran past the timeout
//!   (`accepted` as in `done`, for the executions before it); the worker exits with
//!   [`EXIT_TIMEOUT`] right after this line.
//!
//! Anything else on stdout (a reader printing) is ignored by the supervisor. A worker that
//! dies without a report (abort, signal, out of memory) is handled by the supervisor.

use super::corpus::Corpus;
use super::supervisor::{OTHER_REJECTIONS, mask_numbers};
use super::targets::Target;
use anyhow::{Result, bail};
use std::collections::BTreeMap;
use std::io::Write;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::Mutex;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Prefix of every protocol line.
pub const TAG: &str = "@@enmbench-fuzz";

/// Exit status of a worker whose watchdog ended it.
pub const EXIT_TIMEOUT: i32 = 75;

/// What one worker runs.
#[derive(Debug, Clone)]
pub struct WorkerJob {
    pub target: Target,
    /// Seed corpus directory (`None`: the target's built-in seeds or default directory).
    pub corpus: Option<PathBuf>,
    /// Seed of the mutations.
    pub seed: u64,
    /// First execution index.
    pub from: u64,
    /// One past the last execution index.
    pub to: u64,
    /// Report after at most this many executions (1 when replaying).
    pub report_every: u64,
    /// Scratch directory for the input files.
    pub work_dir: PathBuf,
    /// Address-space cap, MiB (0: none).
    pub mem_mib: u64,
    /// Execution timeout, milliseconds.
    pub timeout_ms: u64,
}

/// Index of the running execution.
static CURRENT: AtomicU64 = AtomicU64::new(0);
/// When the running execution started, milliseconds after [`epoch`] plus one (0: idle).
static STARTED_MS: AtomicU64 = AtomicU64::new(0);
/// Executions accepted since the last report (the watchdog reports them on a timeout).
static ACCEPTED: AtomicU64 = AtomicU64::new(0);
/// The message of the last panic, filled by the silent hook.
static LAST_PANIC: Mutex<Option<String>> = Mutex::new(None);

fn epoch() -> Instant {
    static E: OnceLock<Instant> = OnceLock::new();
    *E.get_or_init(Instant::now)
}

fn now_ms() -> u64 {
    epoch().elapsed().as_millis() as u64
}

fn send(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{TAG} {line}");
    let _ = out.flush();
}

/// Caps this process's address space at `mib` MiB (`RLIMIT_AS`, 0 = no cap) and turns core
/// dumps off (a fuzzing run may abort thousands of times).
pub fn limit_resources(mib: u64) -> Result<()> {
    let set = |resource, bytes: u64, what: &str| -> Result<()> {
        let lim = libc::rlimit {
            rlim_cur: bytes as libc::rlim_t,
            rlim_max: bytes as libc::rlim_t,
        };
        // SAFETY: setrlimit reads the struct passed by reference and changes a limit
        // of this process only; no memory is handed over.
        let rc = unsafe { libc::setrlimit(resource, &lim) };
        if rc != 0 {
            bail!(
                "cannot set {what}: {} (try another --mem-mib, or 0 for no cap)",
                std::io::Error::last_os_error()
            );
        }
        Ok(())
    };
    set(libc::RLIMIT_CORE, 0, "the core-dump size limit")?;
    if mib > 0 {
        set(
            libc::RLIMIT_AS,
            mib.saturating_mul(1 << 20),
            &format!("the memory cap (address space {mib} MiB)"),
        )?;
    }
    Ok(())
}

/// Replaces the panic hook by one that records the message and location and prints nothing.
pub fn install_silent_hook() {
    std::panic::set_hook(Box::new(|info| {
        let payload = info.payload();
        let msg = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "(non-string panic payload)".to_string());
        let loc = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        if let Ok(mut last) = LAST_PANIC.lock() {
            *last = Some(format!("{msg}{loc}"));
        }
    }));
}

fn take_panic_message() -> String {
    LAST_PANIC
        .lock()
        .ok()
        .and_then(|mut l| l.take())
        .unwrap_or_else(|| "panic without a message".to_string())
}

fn start_watchdog(timeout_ms: u64) {
    let tick = Duration::from_millis((timeout_ms / 4).clamp(5, 100));
    std::thread::spawn(move || {
        loop {
            std::thread::sleep(tick);
            let started = STARTED_MS.load(Ordering::SeqCst);
            if started == 0 {
                continue;
            }
            let ran = now_ms().saturating_sub(started - 1);
            if ran > timeout_ms {
                let idx = CURRENT.load(Ordering::SeqCst);
                let accepted = ACCEPTED.load(Ordering::SeqCst);
                send(&format!("timeout {idx} {ran} {accepted}"));
                // SAFETY: _exit ends the process at once without running destructors or
                // atexit handlers, which is what we want while the main thread is stuck.
                unsafe { libc::_exit(EXIT_TIMEOUT) };
            }
        }
    });
}

/// Runs the job; called in the worker process.
pub fn run(job: &WorkerJob) -> Result<()> {
    limit_resources(job.mem_mib)?;
    let corpus = Corpus::load(job.target, job.corpus.as_deref(), &job.work_dir)?;
    corpus.install_support(&job.work_dir)?;
    install_silent_hook();
    epoch();
    start_watchdog(job.timeout_ms);
    send("ready");
    let mut since = 0u64;
    let mut last = Instant::now();
    let dir_text = job.work_dir.to_string_lossy().into_owned();
    let mut rejected: BTreeMap<String, u64> = BTreeMap::new();
    for idx in job.from..job.to {
        let input = match catch_unwind(|| corpus.input(job.seed, idx)) {
            Ok(i) => i,
            Err(_) => {
                let msg = take_panic_message();
                send(&format!(
                    "crash {idx} harness {}",
                    serde_json::Value::String(format!("the mutator panicked: {msg}"))
                ));
                continue;
            }
        };
        CURRENT.store(idx, Ordering::SeqCst);
        STARTED_MS.store(now_ms() + 1, Ordering::SeqCst);
        let result = catch_unwind(AssertUnwindSafe(|| job.target.exec(&input, &job.work_dir)));
        STARTED_MS.store(0, Ordering::SeqCst);
        match result {
            Ok(Ok(())) => {
                ACCEPTED.fetch_add(1, Ordering::SeqCst);
            }
            Ok(Err(e)) => {
                let mut key = mask_numbers(&e.replace(&dir_text, "<dir>"));
                key.truncate(key.floor_char_boundary(200));
                if rejected.len() >= 64 && !rejected.contains_key(&key) {
                    key = OTHER_REJECTIONS.to_string();
                }
                *rejected.entry(key).or_default() += 1;
            }
            Err(_) => {
                let msg = take_panic_message();
                send(&format!(
                    "crash {idx} panic {}",
                    serde_json::Value::String(msg)
                ));
            }
        }
        since += 1;
        if since >= job.report_every
            || last.elapsed() >= Duration::from_millis(250)
            || idx + 1 == job.to
        {
            if !rejected.is_empty() {
                let json = serde_json::to_string(&rejected).unwrap_or_default();
                send(&format!("rejected {json}"));
                rejected.clear();
            }
            let accepted = ACCEPTED.swap(0, Ordering::SeqCst);
            send(&format!("done {} {accepted}", idx + 1));
            since = 0;
            last = Instant::now();
        }
    }
    if job.from == job.to {
        send(&format!("done {} 0", job.to));
    }
    Ok(())
}
