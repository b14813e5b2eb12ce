//! The supervisor: runs workers over the execution range, restarts them when
//! they die, finds the input that killed one by replaying one execution at a
//! time, and collects the crashes.

use super::corpus::Corpus;
use super::targets::Target;
use super::worker::{EXIT_TIMEOUT, TAG};
use crate::progress;
use anyhow::{Context, Result, bail};
use indicatif::ProgressBar;
use serde::Serialize;
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::io::{BufRead, BufReader, Read};
use std::ops::Range;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// Settings of one fuzzing run.
#[derive(Debug, Clone)]
pub struct Options {
    pub target: Target,
    /// Seed corpus directory, absolute (`None`: built-in seeds / default directory).
    pub corpus: Option<PathBuf>,
    /// Seed of the mutations.
    pub seed: u64,
    /// Number of executions.
    pub runs: u64,
    /// Address-space cap of a worker, MiB (0: none).
    pub mem_mib: u64,
    /// Execution timeout, milliseconds.
    pub timeout_ms: u64,
    /// Output directory (crashes, summary).
    pub out: PathBuf,
    /// Workers running side by side.
    pub jobs: usize,
    /// Executions between two progress reports of a worker; also the replay span.
    pub batch: u64,
}

/// One distinct crash.
#[derive(Debug, Clone, Serialize)]
pub struct CrashGroup {
    /// `panic`, `abort`, `signal`, `out-of-memory`, `stack-overflow`, `timeout`, `exit`,
    /// `harness` or `unreproduced`.
    pub kind: String,
    /// The first message seen.
    pub message: String,
    /// What groups crashes: the kind and the message with its numbers masked (panic
    /// locations kept).
    pub signature: String,
    /// Crashes with this signature.
    pub count: u64,
    /// Execution index of the first one.
    pub first_index: u64,
    /// Saved inputs (the first few).
    pub files: Vec<PathBuf>,
}

/// What a run found.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub target: String,
    pub seed: u64,
    pub runs: u64,
    /// Executions done (equals `runs` when the run completed).
    pub executions: u64,
    /// Executions whose input the reader accepted (the rest were rejected with an error).
    pub accepted: u64,
    /// Crashing executions.
    pub crashes: u64,
    /// Number of distinct crash signatures.
    pub distinct_crashes: usize,
    pub crash_groups: Vec<CrashGroup>,
    /// Executions per second of wall time.
    pub executions_per_s: f64,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// Worker processes started (1 per job plus 2 per worker death).
    pub worker_starts: u64,
    /// The most frequent error messages of rejected inputs (numbers masked), with counts:
    /// how far into each reader the mutated inputs get.
    pub top_rejections: Vec<(String, u64)>,
    pub corpus: String,
    pub corpus_seeds: Vec<String>,
    pub mem_mib: u64,
    pub timeout_ms: u64,
    pub jobs: usize,
}

/// How many inputs of one signature are saved.
const FILES_PER_SIGNATURE: usize = 5;

struct State {
    executions: u64,
    accepted: u64,
    crashes: u64,
    groups: BTreeMap<String, CrashGroup>,
    order: Vec<String>,
    crashed: BTreeSet<u64>,
    worker_starts: u64,
    rejections: BTreeMap<String, u64>,
}

/// Distinct rejection messages kept; the rest are counted together.
const MAX_REJECTION_KINDS: usize = 2000;
/// The key under which the rest are counted.
pub const OTHER_REJECTIONS: &str = "(other messages)";

struct Shared<'a> {
    opts: &'a Options,
    corpus: &'a Corpus,
    exe: PathBuf,
    state: Mutex<State>,
    bar: ProgressBar,
}

/// A scratch directory (in /dev/shm where it exists, so input files never touch a disk),
/// removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new() -> Result<Self> {
        let shm = Path::new("/dev/shm");
        let base = if shm.is_dir() {
            shm.to_path_buf()
        } else {
            std::env::temp_dir()
        };
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let dir = base.join(format!("enmbench-fuzz-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("creating the scratch directory {}", dir.display()))?;
        Ok(Self(dir))
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the fuzzer; crashes are saved under `opts.out/crashes`.
pub fn run(opts: &Options) -> Result<Report> {
    let started = Instant::now();
    let scratch = Scratch::new()?;
    let corpus = Corpus::load(opts.target, opts.corpus.as_deref(), &scratch.0)?;
    let exe = std::env::current_exe().context("locating the enmbench binary for the workers")?;
    let bar = progress::bar(opts.runs, &format!("fuzz {}", opts.target.name()));
    let shared = Shared {
        opts,
        corpus: &corpus,
        exe,
        state: Mutex::new(State {
            executions: 0,
            accepted: 0,
            crashes: 0,
            groups: BTreeMap::new(),
            order: Vec::new(),
            crashed: BTreeSet::new(),
            worker_starts: 0,
            rejections: BTreeMap::new(),
        }),
        bar,
    };
    let jobs = (opts.jobs.max(1) as u64).min(opts.runs.max(1));
    let lanes: Vec<Range<u64>> = (0..jobs)
        .map(|k| (opts.runs * k / jobs)..(opts.runs * (k + 1) / jobs))
        .collect();
    let results: Vec<Result<()>> = std::thread::scope(|s| {
        let handles: Vec<_> = lanes
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let shared = &shared;
                let dir = scratch.0.join(format!("lane-{k}"));
                let r = r.clone();
                s.spawn(move || run_lane(shared, &dir, r))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a fuzz lane thread panicked")))
            })
            .collect()
    });
    shared.bar.finish_and_clear();
    for r in results {
        r?;
    }
    let st = shared.state.into_inner().unwrap_or_else(|p| p.into_inner());
    let wall_s = started.elapsed().as_secs_f64();
    let crash_groups: Vec<CrashGroup> = st
        .order
        .iter()
        .filter_map(|k| st.groups.get(k).cloned())
        .collect();
    let mut top_rejections: Vec<(String, u64)> = st.rejections.into_iter().collect();
    top_rejections.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    top_rejections.truncate(25);
    Ok(Report {
        target: opts.target.name().to_string(),
        seed: opts.seed,
        runs: opts.runs,
        executions: st.executions,
        accepted: st.accepted,
        crashes: st.crashes,
        distinct_crashes: crash_groups.len(),
        crash_groups,
        executions_per_s: st.executions as f64 / wall_s.max(1e-9),
        wall_s,
        worker_starts: st.worker_starts,
        top_rejections,
        corpus: corpus.origin.clone(),
        corpus_seeds: corpus.names.clone(),
        mem_mib: opts.mem_mib,
        timeout_ms: opts.timeout_ms,
        jobs: jobs as usize,
    })
}

/// How a worker ended.
enum End {
    /// Ran its whole range.
    Finished,
    /// Its watchdog reported execution `.0` as hung.
    TimedOut(u64, u64),
    /// It died: (kind, message).
    Died(String, String),
}

fn run_lane(sh: &Shared, dir: &Path, range: Range<u64>) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut next = range.start;
    while next < range.end {
        let (reached, end) = run_worker(sh, dir, next, range.end, sh.opts.batch)?;
        next = reached;
        match end {
            End::Finished => {}
            End::TimedOut(idx, ms) => {
                timed_out(sh, &mut next, idx, ms);
            }
            End::Died(first_kind, first_message) => {
                // find the input: replay since the last report, one execution at a time
                let span = next..(next + sh.opts.batch).min(range.end);
                let (reached, replay) = run_worker(sh, dir, span.start, span.end, 1)?;
                next = reached;
                match replay {
                    End::Died(kind, message) => {
                        record(sh, next, &kind, &message, true);
                        add_executions(sh, 1);
                        next += 1;
                    }
                    End::TimedOut(idx, ms) => timed_out(sh, &mut next, idx, ms),
                    End::Finished => {
                        let msg = format!(
                            "a worker died ({first_kind}: {first_message}) in executions \
                             {}..{}, but none of them kills a fresh worker on its own (state \
                             building up across executions?)",
                            span.start, span.end
                        );
                        record(sh, span.start, "unreproduced", &msg, false);
                    }
                }
            }
        }
    }
    Ok(())
}

fn timed_out(sh: &Shared, next: &mut u64, idx: u64, ms: u64) {
    let msg = format!(
        "execution ran {ms} ms, past the {} ms timeout",
        sh.opts.timeout_ms
    );
    record(sh, idx, "timeout", &msg, true);
    add_executions(sh, idx + 1 - *next);
    *next = idx + 1;
}

fn add_executions(sh: &Shared, n: u64) {
    let mut st = sh.state.lock().unwrap_or_else(|p| p.into_inner());
    st.executions += n;
    sh.bar.set_position(st.executions);
}

enum Event {
    Ready,
    Done(u64, u64),
    Crash(u64, String, String),
    Timeout(u64, u64, u64),
    Rejected(BTreeMap<String, u64>),
}

fn parse_event(line: &str) -> Option<Event> {
    let rest = line.strip_prefix(TAG)?.trim_start();
    let mut it = rest.splitn(4, ' ');
    let word = it.next()?;
    let num = |s: Option<&str>| s.and_then(|s| s.trim().parse::<u64>().ok());
    match word {
        "ready" => Some(Event::Ready),
        "done" => Some(Event::Done(num(it.next())?, num(it.next())?)),
        "timeout" => Some(Event::Timeout(
            num(it.next())?,
            num(it.next())?,
            num(it.next())?,
        )),
        "rejected" => {
            let json = rest.strip_prefix("rejected")?.trim_start();
            Some(Event::Rejected(serde_json::from_str(json).ok()?))
        }
        "crash" => {
            let idx = num(it.next())?;
            let kind = it.next()?.to_string();
            let msg: String = serde_json::from_str(it.next()?).ok()?;
            Some(Event::Crash(idx, kind, msg))
        }
        _ => None,
    }
}

/// Runs one worker over `from..to`; returns the first execution not yet accounted for
/// and how the worker ended.
fn run_worker(
    sh: &Shared,
    dir: &Path,
    from: u64,
    to: u64,
    report_every: u64,
) -> Result<(u64, End)> {
    let mut child = worker_command(sh, dir, from, to, report_every)
        .spawn()
        .with_context(|| format!("starting a fuzz worker ({})", sh.exe.display()))?;
    sh.state
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .worker_starts += 1;
    let (tx, rx) = mpsc::channel();
    let stdout = child.stdout.take().expect("stdout is piped");
    let stderr = child.stderr.take().expect("stderr is piped");
    let out_thread = std::thread::spawn(move || {
        each_line(stdout, |line| {
            match parse_event(String::from_utf8_lossy(line).trim_end()) {
                Some(ev) => tx.send(ev).is_ok(),
                None => true,
            }
        })
    });
    let err_thread = std::thread::spawn(move || stderr_tail(stderr));

    let backstop = Duration::from_millis(sh.opts.timeout_ms) + Duration::from_secs(30);
    let seen = follow_worker(sh, &rx, &mut child, from, backstop);
    let status = child.wait().context("waiting for a fuzz worker")?;
    let _ = out_thread.join();
    let tail = err_thread.join().unwrap_or_default();
    if !seen.ready {
        bail!(
            "the fuzz worker failed before its first execution ({}):\n{}",
            describe_status(&status),
            tail.join("\n")
        );
    }
    let next = seen.next;
    if let Some((idx, ms)) = seen.timeout
        && status.code() == Some(EXIT_TIMEOUT)
    {
        return Ok((next, End::TimedOut(idx, ms)));
    }
    if status.success() && next >= to {
        return Ok((next, End::Finished));
    }
    let (kind, message) = if seen.unresponsive {
        (
            "timeout".to_string(),
            format!(
                "the worker sent nothing for {} s and was killed",
                backstop.as_secs()
            ),
        )
    } else {
        classify_death(&status, &tail)
    };
    Ok((next, End::Died(kind, message)))
}

/// The worker process of `run_worker`: the `fuzz --worker` command over
/// `from..to` in `dir`, reporting every `report_every` executions, with
/// stdout and stderr piped.
fn worker_command(sh: &Shared, dir: &Path, from: u64, to: u64, report_every: u64) -> Command {
    let o = sh.opts;
    let mut cmd = Command::new(&sh.exe);
    cmd.arg("fuzz")
        .arg(o.target.name())
        .arg("--worker")
        .args(["--seed", &o.seed.to_string()])
        .args(["--from", &from.to_string()])
        .args(["--runs", &to.to_string()])
        .args(["--report-every", &report_every.to_string()])
        .args(["--mem-mib", &o.mem_mib.to_string()])
        .args(["--timeout-ms", &o.timeout_ms.to_string()])
        .arg("--work-dir")
        .arg(dir);
    if let Some(c) = &o.corpus {
        cmd.arg("--corpus").arg(c);
    }
    // no backtraces: symbolizing one takes longer than hundreds of executions, and
    // `--input` shows it when reproducing
    cmd.env("RUST_BACKTRACE", "0")
        .env_remove("RUST_LIB_BACKTRACE")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    cmd
}

/// What the events of one worker said.
struct WorkerEvents {
    /// The first execution not yet accounted for.
    next: u64,
    /// The worker started executing.
    ready: bool,
    /// The execution that timed out (index, milliseconds), when one did.
    timeout: Option<(u64, u64)>,
    /// The worker sent nothing for `backstop` and was killed.
    unresponsive: bool,
}

/// Follows the events of `child` (which started at execution `from`) until
/// it closes its output, adding them to the shared state; kills it when it
/// sends nothing for `backstop`.
fn follow_worker(
    sh: &Shared,
    rx: &mpsc::Receiver<Event>,
    child: &mut std::process::Child,
    from: u64,
    backstop: Duration,
) -> WorkerEvents {
    let mut seen = WorkerEvents {
        next: from,
        ready: false,
        timeout: None,
        unresponsive: false,
    };
    loop {
        match rx.recv_timeout(backstop) {
            Ok(Event::Ready) => seen.ready = true,
            Ok(Event::Done(n, acc)) => {
                let mut st = sh.state.lock().unwrap_or_else(|p| p.into_inner());
                st.executions += n.saturating_sub(seen.next);
                st.accepted += acc;
                sh.bar.set_position(st.executions);
                drop(st);
                seen.next = seen.next.max(n);
            }
            Ok(Event::Crash(idx, kind, msg)) => record(sh, idx, &kind, &msg, true),
            Ok(Event::Rejected(counts)) => {
                let mut st = sh.state.lock().unwrap_or_else(|p| p.into_inner());
                for (msg, n) in counts {
                    let key = if st.rejections.len() < MAX_REJECTION_KINDS
                        || st.rejections.contains_key(&msg)
                    {
                        msg
                    } else {
                        OTHER_REJECTIONS.to_string()
                    };
                    *st.rejections.entry(key).or_default() += n;
                }
            }
            Ok(Event::Timeout(idx, ms, acc)) => {
                sh.state.lock().unwrap_or_else(|p| p.into_inner()).accepted += acc;
                seen.timeout = Some((idx, ms));
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                seen.unresponsive = true;
                let _ = child.kill();
                break;
            }
        }
    }
    seen
}

/// Calls `line` with each line read from `r` (newline included) until the
/// end, a read error, or `line` returning false.
fn each_line(r: impl Read, mut line: impl FnMut(&[u8]) -> bool) {
    let mut r = BufReader::new(r);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match r.read_until(b'\n', &mut buf) {
            Ok(0) | Err(_) => break,
            Ok(_) => {
                if !line(&buf) {
                    break;
                }
            }
        }
    }
}

/// The last lines of a worker's stderr.
fn stderr_tail(stderr: impl Read) -> Vec<String> {
    const KEEP: usize = 200;
    let mut tail = VecDeque::new();
    each_line(stderr, |buf| {
        let mut line = String::from_utf8_lossy(buf).trim_end().to_string();
        line.truncate(line.floor_char_boundary(500));
        if tail.len() == KEEP {
            tail.pop_front();
        }
        tail.push_back(line);
        true
    });
    tail.into_iter().collect()
}

fn describe_status(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit status {c}"),
        (None, Some(s)) => format!("killed by {}", signal_name(s)),
        _ => "ended".to_string(),
    }
}

fn signal_name(sig: i32) -> String {
    let name = match sig {
        libc::SIGABRT => "SIGABRT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGBUS => "SIGBUS",
        libc::SIGILL => "SIGILL",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGXCPU => "SIGXCPU",
        _ => return format!("signal {sig}"),
    };
    name.to_string()
}

/// Kind and message of a worker's death, from its exit status and the end of its stderr.
fn classify_death(status: &ExitStatus, tail: &[String]) -> (String, String) {
    let how = describe_status(status);
    let find = |needle: &str| tail.iter().rev().find(|l| l.contains(needle)).cloned();
    if let Some(l) = find("memory allocation of") {
        return ("out-of-memory".into(), format!("{how}: {}", l.trim()));
    }
    if let Some(l) = find("has overflowed its stack") {
        return ("stack-overflow".into(), format!("{how}: {}", l.trim()));
    }
    let last: Vec<&str> = tail
        .iter()
        .rev()
        .filter(|l| !l.trim().is_empty() && !l.starts_with("warning:"))
        .take(2)
        .map(|l| l.trim())
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    let detail = if last.is_empty() {
        String::new()
    } else {
        format!(": {}", last.join(" / "))
    };
    let kind = match status.signal() {
        Some(libc::SIGABRT) => "abort",
        Some(_) => "signal",
        None => "exit",
    };
    (kind.into(), format!("{how}{detail}"))
}

/// The signature that groups crashes: kind, and the message with digit runs masked
/// (a trailing ` at file:line` panic location is kept as is).
pub fn signature(kind: &str, message: &str) -> String {
    let (text, loc) = match message.rsplit_once(" at ") {
        Some((t, l)) if l.contains(".rs:") => (t, format!(" at {l}")),
        _ => (message, String::new()),
    };
    format!("{kind}: {}{loc}", mask_numbers(text))
}

/// `text` with every run of digits, and every `0x` hex literal, replaced by `N`.
pub fn mask_numbers(text: &str) -> String {
    let mut masked = String::with_capacity(text.len());
    let mut in_digits = false;
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '0' && !in_digits && chars.peek() == Some(&'x') {
            chars.next();
            while chars.peek().is_some_and(|h| h.is_ascii_hexdigit()) {
                chars.next();
            }
            masked.push('N');
            in_digits = true;
        } else if c.is_ascii_digit() {
            if !in_digits {
                masked.push('N');
            }
            in_digits = true;
        } else {
            in_digits = false;
            masked.push(c);
        }
    }
    masked
}

/// Records a crash of execution `idx` (once per index); saves its input if `save`.
fn record(sh: &Shared, idx: u64, kind: &str, message: &str, save: bool) {
    let sig = signature(kind, message);
    let mut st = sh.state.lock().unwrap_or_else(|p| p.into_inner());
    if !st.crashed.insert(idx) {
        return;
    }
    st.crashes += 1;
    let new = !st.groups.contains_key(&sig);
    if new {
        st.order.push(sig.clone());
        st.groups.insert(
            sig.clone(),
            CrashGroup {
                kind: kind.to_string(),
                message: message.to_string(),
                signature: sig.clone(),
                count: 0,
                first_index: idx,
                files: Vec::new(),
            },
        );
    }
    sh.bar.set_message(format!("{} crash(es)", st.crashes));
    let group = st.groups.get_mut(&sig).expect("inserted above");
    group.count += 1;
    let mut saved = None;
    let mut save_err = None;
    if save && group.files.len() < FILES_PER_SIGNATURE {
        match save_input(sh, idx) {
            Ok(p) => {
                group.files.push(p.clone());
                saved = Some(p);
            }
            Err(e) => save_err = Some(e),
        }
    }
    drop(st);
    if new {
        let t = sh.opts.target.name();
        sh.bar.suspend(|| {
            eprintln!("crash at execution {idx} ({kind}): {message}");
            if let Some(p) = &saved {
                eprintln!("  input saved to {}", p.display());
                eprintln!(
                    "  reproduce: enmbench fuzz {t} --input {}{}",
                    p.display(),
                    mem_flag(sh.opts.mem_mib)
                );
            }
            if let Some(e) = &save_err {
                eprintln!("  could not save the input: {e:#}");
            }
        });
    }
}

/// ` --mem-mib M` when M is not the default.
pub fn mem_flag(mem_mib: u64) -> String {
    if mem_mib == super::DEFAULT_MEM_MIB {
        String::new()
    } else {
        format!(" --mem-mib {mem_mib}")
    }
}

fn save_input(sh: &Shared, idx: u64) -> Result<PathBuf> {
    let dir = sh.opts.out.join("crashes");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let input = sh.corpus.input(sh.opts.seed, idx);
    let path = dir.join(format!("{}-{idx}.bin", sh.opts.target.name()));
    logio::fsutil::write_file(&path, &sh.corpus.encode_input(&input))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn signatures_mask_numbers_but_keep_panic_locations() {
        let a = signature(
            "panic",
            "index out of bounds: the len is 3 but the index is 5 at logio/src/cdr.rs:120",
        );
        let b = signature(
            "panic",
            "index out of bounds: the len is 8 but the index is 90 at logio/src/cdr.rs:120",
        );
        assert_eq!(a, b);
        assert!(a.ends_with("logio/src/cdr.rs:120"), "{a}");
        let c = signature(
            "panic",
            "index out of bounds: the len is 8 but the index is 90 at logio/src/cdr.rs:121",
        );
        assert_ne!(a, c);
        assert_eq!(
            mask_numbers("opcode 0x1f at byte 120, crc 0xbf3a0ce"),
            "opcode N at byte N, crc N"
        );
    }

    #[test]
    fn protocol_lines_parse_and_other_output_is_ignored() {
        assert!(matches!(
            parse_event(&format!("{TAG} done 17 3")),
            Some(Event::Done(17, 3))
        ));
        match parse_event(&format!("{TAG} crash 5 panic \"boom at a.rs:1\"")) {
            Some(Event::Crash(5, k, m)) => {
                assert_eq!(k, "panic");
                assert_eq!(m, "boom at a.rs:1");
            }
            _ => panic!("crash line not parsed"),
        }
        assert!(parse_event("done 17 3").is_none());
        assert!(parse_event(&format!("{TAG} done x")).is_none());
    }

    #[test]
    fn an_out_of_memory_abort_is_told_apart_from_other_aborts() {
        let status = ExitStatus::from_raw(libc::SIGABRT);
        let (kind, msg) = classify_death(
            &status,
            &["memory allocation of 3221225472 bytes failed".to_string()],
        );
        assert_eq!(kind, "out-of-memory");
        assert!(msg.contains("SIGABRT"), "{msg}");
        let (kind, _) = classify_death(&status, &["something else".to_string()]);
        assert_eq!(kind, "abort");
    }
}
