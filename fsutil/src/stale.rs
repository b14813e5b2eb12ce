//! Temporary files left by processes that no longer run.

use std::io;
use std::path::{Path, PathBuf};

use crate::names::temp_name_pid;
use crate::registry::remove_temp;

/// A temporary file of ours found by [`remove_stale_temps`].
#[derive(Debug)]
pub struct StaleTemp {
    /// Its path.
    pub path: PathBuf,
    /// The process that wrote it (no longer running).
    pub pid: u32,
    /// Size, bytes.
    pub bytes: u64,
    /// Whether removing it worked.
    pub removed: io::Result<()>,
}

/// Whether process `pid` is running; `None` where that cannot be told (no `/proc`).
fn process_running(pid: u32) -> Option<bool> {
    if !Path::new("/proc/self").exists() {
        return None;
    }
    Some(Path::new("/proc").join(pid.to_string()).exists())
}

/// Removes the temporary files in `dir` that follow our naming pattern (`.NAME.PID.tmp`, a
/// regular file, or a directory being written as a whole such as a rosbag2 bag) and whose process no longer runs: what an interrupted run of an earlier
/// process (killed with SIGKILL, a crash, a power cut) left behind. Files of running processes
/// and of this one are kept. Finds nothing where processes cannot be listed (no `/proc`).
pub fn remove_stale_temps(dir: &Path) -> Vec<StaleTemp> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return out;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(temp_name_pid) else {
            continue;
        };
        if pid == std::process::id() || process_running(pid) != Some(false) {
            continue;
        }
        let Ok(meta) = std::fs::symlink_metadata(entry.path()) else {
            continue;
        };
        if !meta.is_file() && !meta.is_dir() {
            continue;
        }
        let path = entry.path();
        let removed = remove_temp(&path);
        out.push(StaleTemp {
            path,
            pid,
            bytes: meta.len(),
            removed,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names::temp_name;

    #[test]
    fn stale_temporary_directories_of_dead_processes_are_removed() {
        if process_running(1).is_none() {
            return; // no /proc: nothing can be told
        }
        let dir = tempfile::tempdir().unwrap();
        let stale = dir.path().join(".run.4194305.tmp");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join("run_0.mcap"), "data").unwrap();
        let found = remove_stale_temps(dir.path());
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(!stale.exists());
    }

    #[test]
    fn stale_temps_of_dead_processes_are_removed_and_others_kept() {
        if process_running(1).is_none() {
            return; // no /proc: nothing can be told
        }
        let dir = tempfile::tempdir().unwrap();
        // A process id that is not running: above the kernel's maximum.
        let dead = 4_194_305u32;
        let mine = dir.path().join(temp_name("x.mcap"));
        let stale = dir.path().join(format!(".x.mcap.{dead}.tmp"));
        let running = dir.path().join(".x.mcap.1.tmp");
        let other = dir.path().join(format!("notes.{dead}.tmp"));
        for p in [&mine, &stale, &running, &other] {
            std::fs::write(p, "data").unwrap();
        }
        let found = remove_stale_temps(dir.path());
        assert_eq!(found.len(), 1, "{found:?}");
        assert_eq!(found[0].path, stale);
        assert_eq!(found[0].pid, dead);
        assert_eq!(found[0].bytes, 4);
        assert!(found[0].removed.is_ok());
        assert!(!stale.exists());
        assert!(mine.exists() && running.exists() && other.exists());
    }
}
