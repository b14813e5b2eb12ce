//! The temporary files (and directories) this process is writing: created and registered
//! here, renamed into place or removed here, and all removed at once by an interrupt handler.

use std::fs::{File, OpenOptions};
use std::io::{self, ErrorKind};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::names::{sibling, temp_name};

/// Temporary files of this process that are being written, and whether new ones are refused.
struct Registry {
    live: Vec<PathBuf>,
    closed: bool,
}

static REGISTRY: Mutex<Registry> = Mutex::new(Registry {
    live: Vec::new(),
    closed: false,
});

fn registry() -> MutexGuard<'static, Registry> {
    REGISTRY.lock().unwrap_or_else(|e| e.into_inner())
}

/// Locks the registry for registering `tmp`, a new temporary `what` ("file" or
/// "directory"): refused once the program is being interrupted, or if this process is
/// already writing `tmp`.
fn admit(tmp: &Path, what: &str) -> io::Result<MutexGuard<'static, Registry>> {
    let reg = registry();
    if reg.closed {
        return Err(io::Error::new(
            ErrorKind::Interrupted,
            "the program is being interrupted; no new output is started",
        ));
    }
    if reg.live.iter().any(|p| p == tmp) {
        return Err(io::Error::new(
            ErrorKind::AlreadyExists,
            format!("this program is already writing that {what}"),
        ));
    }
    Ok(reg)
}

/// Creates `tmp` (exclusively) and registers it as live. A file of the same name that this
/// process does not own was left by an earlier process with the same id: it is replaced.
pub fn create_temp(tmp: &Path) -> io::Result<File> {
    let mut reg = admit(tmp, "file")?;
    let open = || OpenOptions::new().write(true).create_new(true).open(tmp);
    let file = match open() {
        Err(e) if e.kind() == ErrorKind::AlreadyExists => {
            std::fs::remove_file(tmp)?;
            open()?
        }
        other => other?,
    };
    reg.live.push(tmp.to_path_buf());
    Ok(file)
}

/// Removes a temporary file, or a temporary directory with its content.
pub fn remove_temp(tmp: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(tmp) {
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(tmp),
        _ => std::fs::remove_file(tmp),
    }
}

/// Removes a live temporary file (if the interrupt handler has not already done so).
pub fn discard_temp(tmp: &Path) {
    let mut reg = registry();
    if let Some(i) = reg.live.iter().position(|p| p == tmp) {
        reg.live.swap_remove(i);
        let _ = remove_temp(tmp);
    }
}

/// Renames a live temporary file onto `target`; on failure the temporary file is removed.
pub fn rename_temp(tmp: &Path, target: &Path) -> io::Result<()> {
    commit_temp(tmp, target, Ok(()))
}

/// Ends a live temporary file: renames it onto `target` if `written` (the outcome of writing
/// it) is `Ok`, and removes it if `written` or the rename failed. Fails with
/// [`ErrorKind::Interrupted`] if the interrupt handler has already removed it.
pub fn commit_temp(tmp: &Path, target: &Path, written: io::Result<()>) -> io::Result<()> {
    let mut reg = registry();
    let Some(i) = reg.live.iter().position(|p| p == tmp) else {
        return Err(io::Error::new(
            ErrorKind::Interrupted,
            "the temporary file was removed because the program is being interrupted",
        ));
    };
    reg.live.swap_remove(i);
    let result = written.and_then(|()| std::fs::rename(tmp, target));
    if result.is_err() {
        let _ = remove_temp(tmp);
    }
    result
}

/// Puts the live temporary directory `tmp` in place of `target`. An existing `target` (a
/// directory the caller has agreed may be replaced) is first renamed aside to a temporary
/// name, then removed once the new one is in place; if the new one cannot be put in place the
/// old one is renamed back.
pub fn rename_temp_dir(tmp: &Path, target: &Path) -> io::Result<()> {
    if std::fs::symlink_metadata(target).is_err() {
        return rename_temp(tmp, target);
    }
    let name = target
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    let aside = sibling(target, &temp_name(&format!("{name}.old")));
    if std::fs::symlink_metadata(&aside).is_ok() {
        remove_temp(&aside)?;
    }
    std::fs::rename(target, &aside)?;
    match rename_temp(tmp, target) {
        Ok(()) => {
            let _ = std::fs::remove_dir_all(&aside);
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::rename(&aside, target);
            Err(e)
        }
    }
}

/// Creates the directory `tmp` (exclusively) and registers it as live; one of the same name
/// that this process does not own was left by an earlier process with the same id and is
/// replaced.
pub fn create_temp_dir(tmp: &Path) -> io::Result<()> {
    let mut reg = admit(tmp, "directory")?;
    match std::fs::create_dir(tmp) {
        Err(e) if e.kind() == ErrorKind::AlreadyExists => {
            remove_temp(tmp)?;
            std::fs::create_dir(tmp)?;
        }
        other => other?,
    }
    reg.live.push(tmp.to_path_buf());
    Ok(())
}

/// Removes every temporary file this process is writing and refuses new ones from now on;
/// returns the removed paths. For a SIGINT/SIGTERM handler, which then exits: a write that
/// is still running fails at its commit and leaves its target untouched.
pub fn abandon_live_temps() -> Vec<PathBuf> {
    let mut reg = registry();
    reg.closed = true;
    let live = std::mem::take(&mut reg.live);
    for p in &live {
        let _ = remove_temp(p);
    }
    live
}

/// The temporary files this process is writing now.
pub fn live_temps() -> Vec<PathBuf> {
    registry().live.clone()
}

/// Checks that files can be created in `dir` by creating and removing a temporary file there.
pub fn probe_writable_dir(dir: &Path) -> io::Result<()> {
    let probe = dir.join(temp_name("write-check"));
    let file = create_temp(&probe)?;
    drop(file);
    discard_temp(&probe);
    Ok(())
}
