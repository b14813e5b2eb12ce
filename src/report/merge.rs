//! `enmbench report merge`: joins the results directories of shards
//! (`enmbench test --shard K/N`) into one directory.
//!
//! Every `<scenario>/<observation>` directory of every input is copied (hard
//! links where the file system allows, copies otherwise) into the output, and
//! the inputs' `suite.json` files become one [`SuiteResult`]: scenarios
//! concatenated in input order, `passed` when all passed, no shard, wall
//! seconds summed. A scenario/observation found in two inputs means a
//! scenario ran twice: the merge refuses and writes nothing.

use super::{ReportError, io_err, read_json};
use crate::scenario::record::{ScenarioSummary, SuiteResult};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// What a merge did.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeOutcome {
    /// `(scenario dir, observation dir)` names copied, in order.
    pub groups: Vec<(String, String)>,
    /// Files copied or linked.
    pub files: usize,
    /// The merged suite (None when no input had a `suite.json` or summaries).
    pub suite: Option<SuiteResult>,
    /// Problems that did not stop the merge.
    pub warnings: Vec<String>,
}

/// One `<scenario>/<observation>` directory of an input.
struct GroupDir {
    scenario: String,
    observation: String,
    path: PathBuf,
}

/// Result directories of one input: every `<a>/<b>` holding a `summary.json`
/// or a `seed-*/metrics.json`.
fn group_dirs(input: &Path) -> Result<Vec<GroupDir>, ReportError> {
    let mut out = Vec::new();
    for a in sorted_dirs(input)? {
        for b in sorted_dirs(&a)? {
            let has_summary = b.join("summary.json").is_file();
            let has_runs = sorted_dirs(&b)?
                .iter()
                .any(|s| s.join("metrics.json").is_file());
            if has_summary || has_runs {
                out.push(GroupDir {
                    scenario: file_name(&a),
                    observation: file_name(&b),
                    path: b,
                });
            }
        }
    }
    Ok(out)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Subdirectories of `dir` (not following symbolic links), sorted by name.
fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| io_err(dir, e))? {
        let e = e.map_err(|e| io_err(dir, e))?;
        if e.file_type()
            .map_err(|err| io_err(&e.path(), err))?
            .is_dir()
        {
            v.push(e.path());
        }
    }
    v.sort();
    Ok(v)
}

/// Copies the tree `from` into `to` (created), hard-linking files where
/// possible. Returns the number of files.
pub(crate) fn copy_tree(from: &Path, to: &Path) -> Result<usize, ReportError> {
    std::fs::create_dir_all(to).map_err(|e| io_err(to, e))?;
    let mut n = 0;
    let mut entries: Vec<_> = std::fs::read_dir(from)
        .map_err(|e| io_err(from, e))?
        .collect::<Result<_, _>>()
        .map_err(|e| io_err(from, e))?;
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        let src = e.path();
        let dst = to.join(e.file_name());
        let ft = e.file_type().map_err(|err| io_err(&src, err))?;
        if ft.is_dir() {
            n += copy_tree(&src, &dst)?;
        } else if ft.is_file() {
            link_or_copy(&src, &dst)?;
            n += 1;
        }
    }
    Ok(n)
}

/// Hard-links the file `src` as `dst`, or copies it where linking fails.
fn link_or_copy(src: &Path, dst: &Path) -> Result<(), ReportError> {
    if std::fs::hard_link(src, dst).is_err() {
        std::fs::copy(src, dst).map_err(|err| io_err(src, err))?;
    }
    Ok(())
}

/// Merges the results directories `inputs` into `out`, which must not exist
/// or be empty. Nothing is written when an input is missing or two inputs
/// hold the same scenario/observation.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeOutcome, ReportError> {
    check_inputs_and_output(inputs, out)?;
    // Collect and check everything before writing anything.
    let mut warnings = Vec::new();
    let per_input = distinct_groups(inputs)?;
    let suite = merged_suite(inputs, &per_input, &mut warnings)?;

    // Write.
    std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
    let mut files = 0;
    let mut copied = Vec::new();
    for groups in &per_input {
        for g in groups {
            let dst = out.join(&g.scenario).join(&g.observation);
            files += copy_tree(&g.path, &dst)?;
            copied.push((g.scenario.clone(), g.observation.clone()));
        }
    }
    files += copy_top_level_files(inputs, out, &mut warnings)?;
    if let Some(s) = &suite {
        let p = out.join("suite.json");
        let text = serde_json::to_string_pretty(s)
            .map_err(|e| ReportError::Merge(format!("cannot encode the merged suite: {e}")))?;
        logio::fsutil::write_file(&p, text.as_bytes())
            .map_err(|e| io_err(&p, std::io::Error::other(e)))?;
        files += 1;
    }
    Ok(MergeOutcome {
        groups: copied,
        files,
        suite,
        warnings,
    })
}

/// Every input must be a directory that does not hold `out`; `out` must not
/// exist or be an empty directory.
pub(crate) fn check_inputs_and_output(inputs: &[PathBuf], out: &Path) -> Result<(), ReportError> {
    if inputs.is_empty() {
        return Err(ReportError::Merge(
            "no inputs: give the shards' results directories".into(),
        ));
    }
    let out_abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    for input in inputs {
        if !input.exists() {
            return Err(ReportError::NotFound(input.clone()));
        }
        if !input.is_dir() {
            return Err(ReportError::NotADirectory(input.clone()));
        }
        let in_abs = std::fs::canonicalize(input).map_err(|e| io_err(input, e))?;
        let out_canon = std::fs::canonicalize(out).unwrap_or_else(|_| out_abs.clone());
        if out_canon.starts_with(&in_abs) {
            return Err(ReportError::Merge(format!(
                "the output `{}` is inside the input `{}`: choose another --out",
                out.display(),
                input.display()
            )));
        }
    }
    if out.exists() {
        let non_empty = !out.is_dir()
            || std::fs::read_dir(out)
                .map_err(|e| io_err(out, e))?
                .next()
                .is_some();
        if non_empty {
            return Err(ReportError::Merge(format!(
                "the output `{}` exists and is not an empty directory: choose a new --out",
                out.display()
            )));
        }
    }
    Ok(())
}

/// The group directories of each input; an input without any, or a
/// scenario/observation in two inputs, is an error.
fn distinct_groups(inputs: &[PathBuf]) -> Result<Vec<Vec<GroupDir>>, ReportError> {
    let mut seen: BTreeMap<(String, String), PathBuf> = BTreeMap::new();
    let mut per_input: Vec<Vec<GroupDir>> = Vec::new();
    for input in inputs {
        let groups = group_dirs(input)?;
        if groups.is_empty() {
            return Err(ReportError::NoResults(input.clone()));
        }
        for g in &groups {
            let key = (g.scenario.clone(), g.observation.clone());
            if let Some(prev) = seen.insert(key, input.clone()) {
                return Err(ReportError::Merge(format!(
                    "scenario `{}` with observation `{}` is in both `{}` and `{}`: a scenario ran \
                     twice; merge each shard once (or remove one copy)",
                    g.scenario,
                    g.observation,
                    prev.display(),
                    input.display()
                )));
            }
        }
        per_input.push(groups);
    }
    Ok(per_input)
}

/// The merged suite: from each input's `suite.json` where present, else from
/// the summaries of its `groups`. None when there is neither.
fn merged_suite(
    inputs: &[PathBuf],
    per_input: &[Vec<GroupDir>],
    warnings: &mut Vec<String>,
) -> Result<Option<SuiteResult>, ReportError> {
    let mut any_suite = false;
    let mut scenarios: Vec<ScenarioSummary> = Vec::new();
    let mut passed = true;
    let mut wall_s = 0.0;
    for (input, groups) in inputs.iter().zip(per_input) {
        let suite_path = input.join("suite.json");
        if suite_path.is_file() {
            let s: SuiteResult = read_json(&suite_path)?;
            any_suite = true;
            passed &= s.passed;
            wall_s += s.wall_s;
            scenarios.extend(s.scenarios);
        } else {
            warnings.push(format!(
                "`{}` has no suite.json: its scenarios enter the merged suite from their summary.json",
                input.display()
            ));
            for g in groups {
                let p = g.path.join("summary.json");
                if p.is_file() {
                    let s: ScenarioSummary = read_json(&p)?;
                    passed &= s.passed;
                    scenarios.push(s);
                } else {
                    warnings.push(format!(
                        "`{}` has no summary.json: left out of the merged suite",
                        g.path.display()
                    ));
                }
            }
        }
    }
    let mut listed: BTreeMap<(String, String), ()> = BTreeMap::new();
    for s in &scenarios {
        if listed
            .insert((s.scenario.clone(), s.observation.clone()), ())
            .is_some()
        {
            return Err(ReportError::Merge(format!(
                "scenario `{}` with observation `{}` is listed by two suites: a scenario ran twice",
                s.scenario, s.observation
            )));
        }
    }
    Ok((any_suite || !scenarios.is_empty()).then_some(SuiteResult {
        shard: None,
        scenarios,
        passed,
        wall_s,
    }))
}

/// Copies the other top-level files of the inputs (JUnit XML, stress
/// sweeps, ...; not `suite.json`) into `out` when their names are unique
/// (the first is kept, with a warning). Returns the number of files.
fn copy_top_level_files(
    inputs: &[PathBuf],
    out: &Path,
    warnings: &mut Vec<String>,
) -> Result<usize, ReportError> {
    let mut files = 0;
    let mut top: BTreeMap<String, PathBuf> = BTreeMap::new();
    for input in inputs {
        let mut entries: Vec<_> = std::fs::read_dir(input)
            .map_err(|e| io_err(input, e))?
            .filter_map(Result::ok)
            .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
            .collect();
        entries.sort_by_key(|e| e.file_name());
        for e in entries {
            let name = e.file_name().to_string_lossy().into_owned();
            if name == "suite.json" {
                continue;
            }
            if let Some(prev) = top.get(&name) {
                warnings.push(format!(
                    "`{name}` is in both `{}` and `{}`: kept the first",
                    prev.display(),
                    input.display()
                ));
                continue;
            }
            link_or_copy(&e.path(), &out.join(&name))?;
            files += 1;
            top.insert(name, input.clone());
        }
    }
    Ok(files)
}
