//! Reports over results directories (the layout of
//! [`crate::scenario::record`]): one self-contained HTML file with inline SVG
//! plots ([`write_report`]), and joining sharded results ([`merge::merge`]).

pub mod merge;
pub mod plot;

use crate::metrics::{
    CONVERGED_HOLD_S, CONVERGED_LOCATION_M, CONVERGED_YAW_RAD, FALSE_CONVERGENCE_M, PAPER_SKIP_S,
    PAPER_SUCCESS_RMSE_M,
};
use crate::scenario::record::{
    Check, MeanStd, RunRecord, ScenarioSummary, StressResult, SuiteResult,
};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Groups with at most this many runs get one trajectory plot per run; larger
/// groups get one trajectory plot with every run.
pub const PER_RUN_TRAJECTORY_MAX: usize = 6;
/// Deepest directory level searched below the results directory.
const MAX_DEPTH: usize = 8;

/// Errors of `enmbench report` and `enmbench report merge`.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(
        "`{0}` does not exist: give a results directory written by `enmbench run` or `enmbench test`"
    )]
    NotFound(PathBuf),
    #[error("`{0}` is not a directory: give a results directory (not a file inside it)")]
    NotADirectory(PathBuf),
    #[error(
        "no results in `{0}`: expected <scenario>/<observation>/summary.json or \
         <scenario>/<observation>/seed-<n>/metrics.json (written by `enmbench run --out` or `enmbench test`)"
    )]
    NoResults(PathBuf),
    /// The message includes the I/O error (kept out of `source` so that an
    /// error chain prints it once).
    #[error("cannot read or write `{path}`: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("`{path}` is not valid: {reason}")]
    BadFile { path: PathBuf, reason: String },
    #[error("cannot merge: {0}")]
    Merge(String),
}

pub(crate) fn io_err(path: &Path, error: std::io::Error) -> ReportError {
    ReportError::Io {
        path: path.to_path_buf(),
        error,
    }
}

/// The warning for a results file left out of the report: its path and why.
fn skipped(e: &ReportError) -> String {
    match e {
        ReportError::BadFile { path, reason } => {
            format!("skipped `{}`: {reason}", path.display())
        }
        ReportError::Io { path, error } => {
            format!("skipped `{}`: cannot read it: {error}", path.display())
        }
        other => format!("skipped a file: {other}"),
    }
}

/// Reads a run record and checks that its values make sense (a file that
/// parses can still be truncated by hand or corrupted).
pub(crate) fn read_run(path: &Path) -> Result<RunRecord, ReportError> {
    let r: RunRecord = read_json(path).map_err(|e| match e {
        ReportError::BadFile { path, reason } => ReportError::BadFile {
            path,
            reason: format!("not a run record (metrics.json): {reason}"),
        },
        other => other,
    })?;
    check_run(&r).map_err(|reason| ReportError::BadFile {
        path: path.to_path_buf(),
        reason: format!("not a usable run record: {reason}"),
    })?;
    Ok(r)
}

/// Checks a run record's values: a positive duration; a non-empty timeline
/// whose times lie in the run and never go back; finite estimates and true
/// poses within the world coordinate limit; finite, non-negative errors,
/// durations, rates and metrics.
pub(crate) fn check_run(r: &RunRecord) -> Result<(), String> {
    use sim::world::{MAX_COORDINATE, compact};
    let nonneg = |v: f64| v.is_finite() && v >= 0.0;
    if !(r.duration_s.is_finite() && r.duration_s > 0.0) {
        return Err(format!(
            "duration_s must be > 0 s, got {}",
            compact(r.duration_s)
        ));
    }
    if r.timeline.is_empty() {
        return Err("the timeline is empty".into());
    }
    let end = r.duration_s + 1.0;
    let mut last = 0.0;
    for (i, p) in r.timeline.iter().enumerate() {
        let at = format!("timeline point {} (t = {} s)", i + 1, compact(p.t));
        if !(p.t.is_finite() && p.t >= last && p.t <= end) {
            return Err(format!(
                "{at}: times must be finite, non-decreasing and within the run's {} s",
                compact(r.duration_s)
            ));
        }
        last = p.t;
        for (what, q) in [("estimate", p.est), ("true pose", p.gt)] {
            let ok = q.iter().all(|v| v.is_finite())
                && q[0].abs() <= MAX_COORDINATE
                && q[1].abs() <= MAX_COORDINATE;
            if !ok {
                return Err(format!(
                    "{at}: the {what} [{}, {}, {}] is not a finite map pose",
                    compact(q[0]),
                    compact(q[1]),
                    compact(q[2])
                ));
            }
        }
        if !(nonneg(p.err_m) && nonneg(p.err_deg) && nonneg(p.filter_s)) {
            return Err(format!(
                "{at}: err_m, err_deg and filter_s must be finite and >= 0"
            ));
        }
    }
    let m = &r.metrics;
    let times = [m.true_convergence_s, m.declared_convergence_s];
    if !times.iter().flatten().all(|v| nonneg(*v)) {
        return Err("convergence times must be finite and >= 0".into());
    }
    for (what, rmse) in [("ate", &m.ate), ("paper", &m.paper)] {
        if let Some(e) = rmse
            && !(nonneg(e.location_cm) && nonneg(e.yaw_deg))
        {
            return Err(format!(
                "metrics.{what} must be finite and >= 0, got {} cm, {} deg",
                compact(e.location_cm),
                compact(e.yaw_deg)
            ));
        }
    }
    if !nonneg(m.max_location_error_m) {
        return Err(format!(
            "metrics.max_location_error_m must be finite and >= 0, got {}",
            compact(m.max_location_error_m)
        ));
    }
    if !r.kidnap_times.iter().all(|t| nonneg(*t) && *t <= end) {
        return Err("kidnap_times must lie within the run".into());
    }
    let rates = [r.global_hz, r.tracking_hz, r.average_hz];
    if !(rates.iter().flatten().all(|v| nonneg(*v)) && nonneg(r.wall_s)) {
        return Err("rates and wall_s must be finite and >= 0".into());
    }
    Ok(())
}

/// Largest JSON file a report reads, bytes (a one-hour run's timeline is
/// about 50 MB).
pub const MAX_JSON_BYTES: u64 = 256 << 20;

/// Reads the JSON file `path` (at most [`MAX_JSON_BYTES`]).
pub(crate) fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ReportError> {
    read_json_within(path, MAX_JSON_BYTES)
}

/// Reads the JSON file `path`, refusing one over `limit` bytes before
/// holding more than that.
fn read_json_within<T: serde::de::DeserializeOwned>(
    path: &Path,
    limit: u64,
) -> Result<T, ReportError> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let mut text = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut text)
        .map_err(|e| io_err(path, e))?;
    if text.len() as u64 > limit {
        return Err(ReportError::BadFile {
            path: path.to_path_buf(),
            reason: format!("larger than {limit} bytes"),
        });
    }
    let text = String::from_utf8(text).map_err(|e| ReportError::BadFile {
        path: path.to_path_buf(),
        reason: format!("not valid UTF-8 text: {e}"),
    })?;
    serde_json::from_str(&text).map_err(|e| ReportError::BadFile {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

/// The runs and summary of one scenario with one observation model.
#[derive(Debug, Clone)]
pub struct Group {
    /// Directory of the group relative to the results directory, `/`
    /// separated (`<scenario>/<observation>`, or e.g.
    /// `p5000-k0/<scenario>/<observation>` inside a stress sweep).
    pub rel_dir: String,
    /// What comes before `<scenario>/<observation>` in `rel_dir` (a stress
    /// setting), empty in a plain results directory.
    pub setting: String,
    pub scenario: String,
    pub observation: String,
    /// From `summary.json`, or computed from the runs when it is missing.
    pub summary: ScenarioSummary,
    /// The summary was computed from the runs (no `summary.json`).
    pub derived: bool,
    /// Runs sorted by seed.
    pub runs: Vec<RunRecord>,
}

/// Everything found in a results directory.
#[derive(Debug, Clone)]
pub struct Results {
    pub root: PathBuf,
    pub suite: Option<SuiteResult>,
    /// Sorted by directory.
    pub groups: Vec<Group>,
    /// Every `stress.json` found, with its directory relative to the root.
    pub stress: Vec<(String, StressResult)>,
    /// Files skipped and other problems that did not stop the report.
    pub warnings: Vec<String>,
}

/// Walks `dir` for `metrics.json`, `summary.json`, `suite.json` and
/// `stress.json`. Unreadable files become warnings; a directory with no
/// results at all is an error.
pub fn load_results(dir: &Path) -> Result<Results, ReportError> {
    if !dir.exists() {
        return Err(ReportError::NotFound(dir.to_path_buf()));
    }
    if !dir.is_dir() {
        return Err(ReportError::NotADirectory(dir.to_path_buf()));
    }
    let mut files = Vec::new();
    walk(dir, 0, &mut files)?;
    files.sort();
    let mut warnings = Vec::new();
    let mut found = read_results_files(dir, &files, &mut warnings);
    let mut keys: Vec<String> = found
        .runs
        .keys()
        .chain(found.summaries.keys())
        .cloned()
        .collect();
    keys.sort();
    keys.dedup();
    if keys.is_empty() && found.stress.is_empty() {
        return Err(ReportError::NoResults(dir.to_path_buf()));
    }
    let mut groups = Vec::new();
    for key in keys {
        let runs = found.runs.remove(&key).unwrap_or_default();
        let summary = found.summaries.remove(&key);
        groups.push(build_group(key, runs, summary, &mut warnings));
    }
    Ok(Results {
        root: dir.to_path_buf(),
        suite: found.suite,
        groups,
        stress: found.stress,
        warnings,
    })
}

/// The results files of a directory, read; runs and summaries are keyed by
/// their group directory relative to the results directory.
#[derive(Default)]
struct FoundFiles {
    /// Run records with the file each came from.
    runs: BTreeMap<String, Vec<(RunRecord, PathBuf)>>,
    summaries: BTreeMap<String, ScenarioSummary>,
    suite: Option<SuiteResult>,
    stress: Vec<(String, StressResult)>,
}

/// Reads `files` (found below `dir`, sorted); files that cannot be read
/// become `warnings`. Scenarios listed only in `suite.json` get a summary
/// from it (a table row).
fn read_results_files(dir: &Path, files: &[PathBuf], warnings: &mut Vec<String>) -> FoundFiles {
    let mut found = FoundFiles::default();
    for f in files {
        let name = f.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let parent = f.parent().unwrap_or(dir);
        match name {
            "metrics.json" => match read_run(f) {
                Ok(r) => {
                    let g = parent.parent().unwrap_or(dir);
                    let key = rel(dir, g);
                    found.runs.entry(key).or_default().push((r, f.clone()));
                }
                Err(e) => warnings.push(skipped(&e)),
            },
            "summary.json" => match read_json::<ScenarioSummary>(f) {
                Ok(s) => {
                    found.summaries.insert(rel(dir, parent), s);
                }
                Err(e) => warnings.push(skipped(&e)),
            },
            "suite.json" if parent == dir => match read_json::<SuiteResult>(f) {
                Ok(s) => found.suite = Some(s),
                Err(e) => warnings.push(skipped(&e)),
            },
            "stress.json" => match read_json::<StressResult>(f) {
                Ok(s) => found.stress.push((rel(dir, parent), s)),
                Err(e) => warnings.push(skipped(&e)),
            },
            _ => {}
        }
    }
    // Scenarios listed only in suite.json still get a table row.
    if let Some(s) = &found.suite {
        for sc in &s.scenarios {
            let key = format!("{}/{}", sc.scenario, sc.observation);
            if !found.summaries.contains_key(&key) && !found.runs.contains_key(&key) {
                warnings.push(format!(
                    "{key}: listed in suite.json but its directory is missing (table row only)"
                ));
                found.summaries.insert(key, sc.clone());
            }
        }
    }
    found
}

/// The group in directory `key` from its run records (with their files) and
/// its summary; without a summary, one is computed from the runs. Problems
/// become `warnings`.
fn build_group(
    key: String,
    runs: Vec<(RunRecord, PathBuf)>,
    summary: Option<ScenarioSummary>,
    warnings: &mut Vec<String>,
) -> Group {
    let kept = consistent_runs(&key, runs, warnings);
    let (summary, derived) = match summary {
        Some(s) => (s, false),
        None => {
            let (sc, ob) = kept
                .first()
                .map(|r| (r.scenario.clone(), r.observation.clone()))
                .unwrap_or_default();
            warnings.push(format!(
                "{key}: no summary.json, summary computed from {} run(s)",
                kept.len()
            ));
            (summarize(&kept, &sc, &ob), true)
        }
    };
    if kept.is_empty() {
        warnings.push(format!("{key}: no per-run metrics.json, plots left out"));
    }
    // `a/b/<scenario>/<observation>`: the setting is `a/b`.
    let parts: Vec<&str> = key.split('/').collect();
    let setting = parts[..parts.len().saturating_sub(2)].join("/");
    Group {
        rel_dir: key.clone(),
        setting,
        scenario: summary.scenario.clone(),
        observation: summary.observation.clone(),
        summary,
        derived,
        runs: kept,
    }
}

/// The runs of group `key` sorted by seed, leaving out (with a warning) runs
/// of another scenario or observation than the first and repeated seeds.
fn consistent_runs(
    key: &str,
    mut runs: Vec<(RunRecord, PathBuf)>,
    warnings: &mut Vec<String>,
) -> Vec<RunRecord> {
    runs.sort_by_key(|(r, _)| r.seed);
    let mut kept: Vec<RunRecord> = Vec::new();
    for (r, path) in runs {
        if let Some(k) = kept.first()
            && (k.scenario != r.scenario || k.observation != r.observation)
        {
            warnings.push(format!(
                "skipped `{}`: it is {} / {} but `{key}` holds {} / {}",
                path.display(),
                r.scenario,
                r.observation,
                k.scenario,
                k.observation
            ));
            continue;
        }
        if kept.last().is_some_and(|k| k.seed == r.seed) {
            warnings.push(format!(
                "skipped `{}`: seed {} appears twice in `{key}`",
                path.display(),
                r.seed
            ));
            continue;
        }
        kept.push(r);
    }
    kept
}

/// `path` relative to `root`, `/` separated (`.` for the root itself).
fn rel(root: &Path, path: &Path) -> String {
    let r = path.strip_prefix(root).unwrap_or(path);
    let parts: Vec<String> = r
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.is_empty() {
        ".".into()
    } else {
        parts.join("/")
    }
}

fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) -> Result<(), ReportError> {
    if depth > MAX_DEPTH {
        return Ok(());
    }
    for e in std::fs::read_dir(dir).map_err(|e| io_err(dir, e))? {
        let e = e.map_err(|e| io_err(dir, e))?;
        let Ok(ft) = e.file_type() else { continue };
        let json = e.path().extension().is_some_and(|x| x == "json");
        if ft.is_dir() && !json {
            walk(&e.path(), depth + 1, out)?;
        } else if json {
            // Directories and other non-files named *.json are read (and
            // reported as unreadable) rather than passed over in silence.
            out.push(e.path());
        }
    }
    Ok(())
}

/// A scenario summary computed from its runs (when `summary.json` is
/// missing): the same figures the runner writes, without scenario-level
/// checks (and with wall and simulated seconds unknown: 0).
pub fn summarize(runs: &[RunRecord], scenario: &str, observation: &str) -> ScenarioSummary {
    crate::scenario::suite::summarize_as(
        scenario,
        observation,
        &crate::scenario::spec::Expectations::default(),
        0.0,
        runs,
    )
}

// ---------------------------------------------------------------------------
// HTML.

/// What [`write_report`] produced.
#[derive(Debug, Clone)]
pub struct ReportOutcome {
    pub groups: usize,
    pub runs: usize,
    /// `<svg>` plots in the file.
    pub plots: usize,
    /// Size of the HTML file, bytes.
    pub bytes: usize,
    pub warnings: Vec<String>,
}

/// Reads the results directory `dir` and writes the HTML report to `out`
/// (parent directories are created).
pub fn write_report(dir: &Path, out: &Path) -> Result<ReportOutcome, ReportError> {
    let results = load_results(dir)?;
    let (html, plots, warnings) = render_html(&results);
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| io_err(parent, e))?;
    }
    logio::fsutil::write_file(out, html.as_bytes())
        .map_err(|e| io_err(out, std::io::Error::other(e)))?;
    Ok(ReportOutcome {
        groups: results.groups.len(),
        runs: results.groups.iter().map(|g| g.runs.len()).sum(),
        plots,
        bytes: html.len(),
        warnings,
    })
}

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

fn mean_std(m: Option<MeanStd>, digits: usize) -> String {
    match m {
        Some(m) if m.n > 1 => format!("{:.*} ± {:.*}", digits, m.mean, digits, m.std),
        Some(m) => format!("{:.*}", digits, m.mean),
        None => "—".into(),
    }
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.filter(|x| x.is_finite())
        .map_or_else(|| "—".into(), |x| format!("{x:.digits$}"))
}

/// `80% (4/5)`: success rate over seeds.
pub fn success_text(rate: f64, seeds: usize) -> String {
    let k = (rate * seeds as f64).round() as usize;
    format!("{:.0}% ({k}/{seeds})", 100.0 * rate)
}

fn check_text(c: &Check) -> String {
    format!(
        "{} (limit {}, got {})",
        c.name,
        fmt_num(c.limit),
        c.value.map_or_else(|| "none".into(), fmt_num)
    )
}

fn fmt_num(v: f64) -> String {
    if v == v.round() && v.abs() < 1e9 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}")
    }
}

pub const CSS: &str = "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:2em auto;\
max-width:1200px;padding:0 1em;color:#222}h1{font-size:1.6em}h2{margin-top:2em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:0.5em 0;font-size:0.9em}th,td{border:1px solid #ccc;padding:3px 8px;\
text-align:left;vertical-align:top}th{background:#f2f2f2}td.num{text-align:right;white-space:nowrap}\
.pass{color:#1a7f37;font-weight:bold}.fail{color:#cf222e;font-weight:bold}.plot{margin:0.8em 0}\
.plots{display:flex;flex-wrap:wrap;gap:1em}.warn{color:#9a6700}.note{color:#666;font-size:0.9em}\
svg{max-width:100%;height:auto}";

/// Renders the whole report. Returns the HTML, the number of plots and the
/// warnings (loading plus drawing).
pub fn render_html(results: &Results) -> (String, usize, Vec<String>) {
    let mut page = Page {
        html: String::new(),
        plots: 0,
        warnings: results.warnings.clone(),
    };
    let root = escape(&results.root.display().to_string());
    let _ = write!(
        page.html,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>enmbench report: {root}</title>\n<style>{CSS}</style>\n</head>\n<body>\n\
         <h1>enmbench report</h1>\n<p class=\"note\">Results directory: <code>{root}</code></p>\n",
    );
    suite_section(&mut page.html, results);
    for (rel_dir, st) in &results.stress {
        page.stress_section(rel_dir, st);
    }
    let mut worlds: BTreeMap<String, Option<sim::World>> = BTreeMap::new();
    for g in &results.groups {
        page.group_section(g, &results.root, &mut worlds);
    }
    metrics_section(&mut page.html);
    if !page.warnings.is_empty() {
        let h = &mut page.html;
        h.push_str("<h2 id=\"warnings\">Warnings</h2>\n<ul class=\"warn\">\n");
        for w in &page.warnings {
            let _ = writeln!(h, "<li>{}</li>", escape(w));
        }
        h.push_str("</ul>\n");
    }
    page.html.push_str("</body>\n</html>\n");
    (page.html, page.plots, page.warnings)
}

/// A report being rendered: the HTML so far, the plots in it and the
/// warnings (loading plus drawing).
struct Page {
    html: String,
    plots: usize,
    warnings: Vec<String>,
}

impl Page {
    /// The section of one stress sweep (`stress.json` in `rel_dir`): its
    /// table and plot.
    fn stress_section(&mut self, rel_dir: &str, st: &StressResult) {
        let _ = writeln!(
            self.html,
            "<h2 id=\"{}\">Stress sweep: {} · {}</h2>\n<p class=\"note\">From <code>{}/stress.json</code>: \
             {} setting(s), wall time {:.1} s.</p>",
            anchor("stress", rel_dir),
            escape(&st.scenario),
            escape(&st.observation),
            escape(rel_dir),
            st.points.len(),
            st.wall_s
        );
        stress_table(&mut self.html, st);
        match plot::stress_plot_svg(st) {
            Ok(svg) => {
                self.plots += 1;
                let _ = writeln!(self.html, "<div class=\"plot\">{svg}</div>");
            }
            Err(e) => self.warnings.push(e.to_string()),
        }
    }

    /// The section of one group: its run table, trajectories over the world
    /// (loaded once per world into `worlds`, relative paths also from
    /// `root`), error and particle/rate plots.
    fn group_section(
        &mut self,
        g: &Group,
        root: &Path,
        worlds: &mut BTreeMap<String, Option<sim::World>>,
    ) {
        let _ = writeln!(
            self.html,
            "<h2 id=\"{}\">{} · {}{}</h2>",
            anchor("s", &g.rel_dir),
            escape(&g.scenario),
            escape(&g.observation),
            setting_note(&g.setting)
        );
        if g.runs.is_empty() {
            self.html
                .push_str("<p class=\"note\">No per-run records: no plots.</p>\n");
            return;
        }
        run_table(&mut self.html, &g.runs);
        // Trajectories over the world.
        let world_name = &g.runs[0].world;
        let world = worlds
            .entry(world_name.clone())
            .or_insert_with(|| match load_world(world_name, root) {
                Ok(w) => Some(w),
                Err(e) => {
                    self.warnings.push(format!(
                        "world `{world_name}` could not be loaded ({e}): trajectories drawn without it"
                    ));
                    None
                }
            })
            .as_ref();
        let runs: Vec<&RunRecord> = g.runs.iter().collect();
        self.html.push_str("<div class=\"plots\">\n");
        if runs.len() <= PER_RUN_TRAJECTORY_MAX {
            for r in &runs {
                self.titled_plot(
                    g,
                    &format!("Trajectory, seed {} (world {})", r.seed, r.world),
                    plot::trajectory_svg(&[r], world),
                );
            }
        } else {
            self.titled_plot(
                g,
                &format!("Trajectories, {} seeds (world {world_name})", runs.len()),
                plot::trajectory_svg(&runs, world),
            );
        }
        self.html.push_str("</div>\n");
        self.titled_plot(g, "Location error over time", plot::error_svg(&runs, true));
        self.titled_plot(
            g,
            "Particles and filter rate over time",
            plot::particles_hz_svg(&runs),
        );
    }

    /// Adds a plot of group `g` under `title`, or a warning naming the group
    /// when it could not be drawn.
    fn titled_plot(&mut self, g: &Group, title: &str, svg: Result<String, plot::PlotError>) {
        match svg {
            Ok(svg) => {
                self.plots += 1;
                let _ = writeln!(
                    self.html,
                    "<div class=\"plot\"><h4>{}</h4>{svg}</div>",
                    escape(title)
                );
            }
            Err(e) => self
                .warnings
                .push(format!("{} / {}: {e}", g.scenario, g.observation)),
        }
    }
}

/// The suite section: the suite's result (when there is a `suite.json`)
/// and one table row per group.
fn suite_section(h: &mut String, results: &Results) {
    h.push_str("<h2 id=\"suite\">Suite</h2>\n");
    if let Some(s) = &results.suite {
        let _ = writeln!(
            h,
            "<p>Suite {}: {}{}, wall time {:.1} s.</p>",
            if s.passed {
                "<span class=\"pass\">PASSED</span>"
            } else {
                "<span class=\"fail\">FAILED</span>"
            },
            s.scenarios.len(),
            s.shard.as_ref().map_or_else(
                || " scenario runs".to_string(),
                |k| format!(" scenario runs (shard {})", escape(k))
            ),
            s.wall_s
        );
    }
    h.push_str(
        "<table class=\"suite\">\n<tr><th>scenario</th><th>observation</th><th>seeds</th>\
         <th>success rate</th><th>ATE location (cm)</th><th>ATE yaw (deg)</th>\
         <th>paper RMSE (cm)</th><th>convergence (s)</th><th>Hz global / tracking</th>\
         <th>result</th></tr>\n",
    );
    for g in &results.groups {
        suite_row(h, g);
    }
    h.push_str("</table>\n");
}

/// A group's row of the suite table, with its failed checks (scenario and
/// per seed).
fn suite_row(h: &mut String, g: &Group) {
    let s = &g.summary;
    let mut failed: Vec<String> = s
        .checks
        .iter()
        .filter(|c| !c.passed)
        .map(check_text)
        .collect();
    for r in &g.runs {
        for c in r.checks.iter().filter(|c| !c.passed) {
            failed.push(format!("seed {}: {}", r.seed, check_text(c)));
        }
    }
    let result = if s.passed {
        "<span class=\"pass\">PASS</span>".to_string()
    } else {
        "<span class=\"fail\">FAIL</span>".to_string()
    };
    let failed = if failed.is_empty() {
        String::new()
    } else {
        format!("<br>{}", escape(&failed.join("; ")))
    };
    let _ = writeln!(
        h,
        "<tr><td><a href=\"#{}\">{}</a>{}</td><td>{}</td><td class=\"num\">{}</td>\
         <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
         <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} / {}</td>\
         <td>{result}{failed}</td></tr>",
        anchor("s", &g.rel_dir),
        escape(&g.scenario),
        if g.derived {
            " <span class=\"note\">(no summary.json)</span>"
        } else {
            ""
        },
        escape(&g.observation),
        s.seeds.len(),
        success_text(s.success_rate, s.seeds.len()),
        mean_std(s.ate_location_cm, 2),
        mean_std(s.ate_yaw_deg, 2),
        mean_std(s.paper_location_cm, 2),
        mean_std(s.convergence_s, 1),
        mean_std(s.global_hz, 1),
        mean_std(s.tracking_hz, 1),
    );
}

fn setting_note(setting: &str) -> String {
    if setting.is_empty() {
        String::new()
    } else {
        format!(" <span class=\"note\">[{}]</span>", escape(setting))
    }
}

fn stress_table(h: &mut String, st: &StressResult) {
    h.push_str(
        "<table>\n<tr><th>particles</th><th>kidnap rate (/m)</th><th>seeds</th><th>success rate</th>\
         <th>converged</th><th>convergence (s)</th><th>kidnaps recovered</th><th>recovery (s)</th>\
         <th>Hz global / tracking</th></tr>\n",
    );
    for p in &st.points {
        let _ = writeln!(
            h,
            "<tr><td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{:.0}%</td><td class=\"num\">{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{} / {}</td></tr>",
            p.particles,
            p.kidnap_rate_per_m,
            p.seeds.len(),
            success_text(p.success_rate, p.seeds.len()),
            100.0 * p.converged_rate,
            mean_std(p.convergence_s, 1),
            p.recovered_rate.map_or_else(
                || "—".into(),
                |r| format!("{:.0}% of {}", 100.0 * r, p.kidnaps)
            ),
            mean_std(p.recovery_s, 1),
            mean_std(p.global_hz, 1),
            mean_std(p.tracking_hz, 1),
        );
    }
    h.push_str("</table>\n");
}

/// A world by built-in name or path; a relative path that does not resolve
/// from the working directory is tried relative to the results directory.
fn load_world(name: &str, root: &Path) -> Result<sim::World, sim::WorldError> {
    match sim::World::load(name) {
        Ok(w) => Ok(w),
        Err(e) => {
            let alt = root.join(name);
            if Path::new(name).is_relative() && alt.is_file() {
                sim::World::load(&alt.to_string_lossy())
            } else {
                Err(e)
            }
        }
    }
}

/// HTML id of a section: letters, digits, `-` and `_`.
fn anchor(kind: &str, rel_dir: &str) -> String {
    format!("{kind}-{rel_dir}")
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn run_table(h: &mut String, runs: &[RunRecord]) {
    h.push_str(
        "<table>\n<tr><th>seed</th><th>result</th><th>true conv. (s)</th>\
         <th>declared conv. (s)</th><th>false conv. frames</th><th>ATE (cm / deg)</th>\
         <th>paper RMSE (cm / deg)</th><th>kidnap recovery (s)</th>\
         <th>Hz global / tracking / avg</th><th>wall (s)</th></tr>\n",
    );
    for r in runs {
        let m = &r.metrics;
        let rec: Vec<String> = m
            .kidnaps
            .iter()
            .map(|k| format!("{} @ {:.1}", opt(k.recovery_s, 1), k.at_s))
            .collect();
        let _ = writeln!(
            h,
            "<tr><td class=\"num\">{}</td><td>{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
             <td class=\"num\">{}</td><td class=\"num\">{}</td><td class=\"num\">{}</td>\
             <td>{}</td><td class=\"num\">{} / {} / {}</td><td class=\"num\">{:.1}</td></tr>",
            r.seed,
            if r.passed {
                "<span class=\"pass\">PASS</span>"
            } else {
                "<span class=\"fail\">FAIL</span>"
            },
            opt(m.true_convergence_s, 1),
            opt(m.declared_convergence_s, 1),
            m.false_convergence_frames,
            m.ate.map_or_else(
                || "—".into(),
                |a| format!("{:.2} / {:.2}", a.location_cm, a.yaw_deg)
            ),
            m.paper.map_or_else(
                || "—".into(),
                |a| format!("{:.2} / {:.2}", a.location_cm, a.yaw_deg)
            ),
            if rec.is_empty() {
                "—".into()
            } else {
                rec.join(", ")
            },
            opt(r.global_hz, 1),
            opt(r.tracking_hz, 1),
            opt(r.average_hz, 1),
            r.wall_s,
        );
    }
    h.push_str("</table>\n");
}

fn metrics_section(h: &mut String) {
    let yaw_deg = CONVERGED_YAW_RAD.to_degrees();
    let _ = write!(
        h,
        "<h2 id=\"metrics\">What the metrics mean</h2>\n\
         <p><b>Error.</b> At every scan the estimate (map frame) is compared with the exact \
         simulated pose: location error = distance between the two positions (m), yaw error = \
         absolute wrapped heading difference.</p>\n\
         <p><b>True convergence time.</b> The first scan time after which the error stays below \
         {loc} m and {yaw:.0} deg for {hold:.0} s (or until the end of the run). Measured from \
         the start of the run, on the part before the first kidnap.</p>\n\
         <p><b>Declared convergence and false convergence.</b> Declared convergence is the first \
         time the filter itself says it has converged. A scan counts as false convergence when the \
         filter declares convergence while the location error exceeds {fc} m.</p>\n\
         <p><b>ATE.</b> Root mean square location (cm) and yaw (deg) error over the scans from true \
         convergence on (before the first kidnap). Runs that never converge have no ATE.</p>\n\
         <p><b>Paper protocol and success rate.</b> As in the ENM-MCL paper's Table I: RMSE over the \
         scans after the first {skip:.0} s, no alignment; a run succeeds when this location RMSE \
         is at most {succ:.0} cm. A scenario that allows a longer convergence \
         (<code>converge_within_s</code>) counts the scans after that time instead. The success \
         rate is the fraction of seeds that succeed.</p>\n\
         <p><b>Kidnap recovery time.</b> From a teleport of the robot to the next true convergence \
         (same {loc} m / {yaw:.0} deg / {hold:.0} s rule) within the segment up to the next \
         kidnap.</p>\n\
         <p><b>Filter rate.</b> How fast the filter runs, in updates per second of filter wall \
         time (1 / seconds per observation update), reported separately for global search (many \
         particles) and for tracking (few particles). The plots show 1 / (filter time) of the \
         scans with an update, the filter time averaged over {win} updates.</p>\n\
         <p><b>Pass / fail.</b> A run passes when it meets every expectation of its scenario \
         (convergence time, ATE bounds, recovery time, no false convergence); a scenario passes when \
         its runs do and its success rate reaches <code>success_rate_min</code>.</p>\n",
        loc = CONVERGED_LOCATION_M,
        yaw = yaw_deg,
        hold = CONVERGED_HOLD_S,
        fc = FALSE_CONVERGENCE_M,
        skip = PAPER_SKIP_S,
        succ = 100.0 * PAPER_SUCCESS_RMSE_M,
        win = plot::HZ_SMOOTHING_WINDOW,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn success_text_counts_seeds() {
        assert_eq!(success_text(0.8, 5), "80% (4/5)");
        assert_eq!(success_text(1.0, 2), "100% (2/2)");
        assert_eq!(success_text(0.0, 3), "0% (0/3)");
    }

    #[test]
    fn escape_covers_markup() {
        assert_eq!(
            escape("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
    }

    #[test]
    fn a_json_file_over_the_limit_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("big.json");
        std::fs::write(&p, format!("[{}0]", "0, ".repeat(40))).unwrap();
        let v: Vec<u32> = read_json_within(&p, 1000).unwrap();
        assert_eq!(v.len(), 41);
        let e = read_json_within::<Vec<u32>>(&p, 100).unwrap_err();
        assert!(e.to_string().contains("larger than 100 bytes"), "{e}");
    }

    #[test]
    fn anchors_are_plain() {
        assert_eq!(anchor("s", "a b/enm"), "s-a_b_enm");
    }
}
