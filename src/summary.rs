//! JSON summaries written next to every output.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// `run.mcap` -> `run.summary.json`, `map.enm.safetensors` -> `map.enm.summary.json`.
pub fn summary_path(out: &Path) -> PathBuf {
    out.with_extension("summary.json")
}

/// Writes `value` as pretty JSON (temporary file, then rename).
pub fn write_summary(path: &Path, value: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
