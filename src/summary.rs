//! JSON summaries written next to every output.

use anyhow::Result;
use std::path::{Path, PathBuf};

/// `run.mcap` -> `run.summary.json`, `map.enm.safetensors` -> `map.enm.summary.json`.
pub fn summary_path(out: &Path) -> PathBuf {
    out.with_extension("summary.json")
}

/// The summary written next to the output `out`: [`summary_path`], or `None` when `out` is an
/// existing device or FIFO (`/dev/null`, a pipe), which has no directory of its own to hold one.
pub fn summary_for(out: &Path) -> Option<PathBuf> {
    match std::fs::metadata(out) {
        Ok(m) if !m.is_file() && !m.is_dir() => None,
        _ => Some(summary_path(out)),
    }
}

/// Writes `value` as pretty JSON with a final newline, by the rules of [`logio::fsutil`]
/// (temporary file, then rename; no temporary file is left on failure).
pub fn write_summary(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    logio::fsutil::write_file(path, (text + "\n").as_bytes())?;
    Ok(())
}
