//! The result files of a score, in the layout of `enmbench run`.

use super::Scored;
use crate::outputs::{self, Batch};
use crate::scenario::record::{RunRecord, ScenarioSummary};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The outputs of a score: `<dir>/seed-<n>/{metrics.json, est.tum, gt.tum,
/// score.json}` and `<dir>/summary.json`.
pub(super) struct ResultFiles {
    pub(super) scenario: String,
    pub(super) dir: PathBuf,
    pub(super) run_dir: PathBuf,
    /// Directories [`ResultFiles::check`] created, deepest first.
    pub(super) created: Vec<PathBuf>,
}

impl ResultFiles {
    pub(super) fn new(out: &Path, scenario: &str, label: &str, seed: u64) -> Self {
        let dir = out.join(scenario).join(label);
        Self {
            scenario: scenario.to_string(),
            run_dir: dir.join(format!("seed-{seed}")),
            dir,
            created: Vec::new(),
        }
    }

    /// Removes the directories [`ResultFiles::check`] created, if still empty.
    pub(super) fn remove_created(&self) {
        for d in &self.created {
            let _ = std::fs::remove_dir(d);
        }
    }

    fn paths(&self) -> [PathBuf; 5] {
        let r = |n: &str| self.run_dir.join(n);
        [
            r("metrics.json"),
            r("est.tum"),
            r("gt.tum"),
            r("score.json"),
            self.dir.join("summary.json"),
        ]
    }

    /// Creates the directories and checks the outputs (writable, none of them an input).
    pub(super) fn check(&mut self, inputs: &[&Path]) -> Result<()> {
        self.created = self
            .run_dir
            .ancestors()
            .take_while(|d| !d.exists())
            .map(Path::to_path_buf)
            .collect();
        std::fs::create_dir_all(&self.run_dir)
            .with_context(|| format!("creating {}", self.run_dir.display()))?;
        let paths = self.paths();
        let outs: Vec<&Path> = paths.iter().map(PathBuf::as_path).collect();
        outputs::check_files(inputs, &outs)
    }

    /// Writes every output; they are put in place together.
    pub(super) fn write(
        &self,
        record: &RunRecord,
        summary: &ScenarioSummary,
        s: &Scored,
        details: &serde_json::Value,
    ) -> Result<()> {
        let [metrics, est, gt, score, summary_path] = self.paths();
        let mut batch = Batch::default();
        batch.json(&metrics, record)?;
        for (path, poses) in [(est, &s.est), (gt, &s.gt)] {
            batch.write_with(&path, |w| {
                logio::tum::write_tum(w, poses)?;
                Ok(())
            })?;
        }
        batch.json(&score, details)?;
        batch.json(&summary_path, summary)?;
        batch.commit()
    }
}
