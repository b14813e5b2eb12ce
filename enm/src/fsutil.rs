//! Writing model files without destroying data: the same rules as `logio::fsutil` (this crate
//! depends on no other crate of the workspace, so it keeps its own small copy, tested alike).
//!
//! - A directory is refused; so is an existing read-only file (no write permission bit).
//! - A new path or a regular file is written to a temporary sibling `.NAME.PID.tmp`, synced,
//!   and renamed over the target only when complete (permissions of a replaced file are kept).
//! - A symbolic link is followed to its final target; the temporary file goes next to that
//!   target and is renamed onto it, so the link survives. A dangling link creates its target.
//! - Any other existing path (a device such as `/dev/null`, a FIFO) is written directly and
//!   its write errors (e.g. `ENOSPC` from `/dev/full`) are returned.
//! - The temporary file is removed on every error, and [`abandon_live_temps`] removes the live
//!   ones for a SIGINT/SIGTERM handler (new writes are refused afterwards).

use std::fs::OpenOptions;
use std::io::{self, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// Longest file-name part kept in a temporary name, bytes.
const MAX_NAME_IN_TEMP: usize = 200;

/// Most symbolic links followed from one output path.
const MAX_LINKS: usize = 40;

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

/// The temporary name `.NAME.PID.tmp` for `name` in this process.
pub fn temp_name(name: &str) -> String {
    let mut end = name.len().min(MAX_NAME_IN_TEMP);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    format!(".{}.{}.tmp", &name[..end], std::process::id())
}

fn final_target(path: &Path) -> io::Result<PathBuf> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match std::fs::symlink_metadata(&p) {
            Ok(m) if m.file_type().is_symlink() => {
                let link = std::fs::read_link(&p)?;
                p = if link.is_absolute() {
                    link
                } else {
                    p.parent().unwrap_or(Path::new("")).join(link)
                };
            }
            Ok(_) => return Ok(p),
            Err(e) if e.kind() == ErrorKind::NotFound => return Ok(p),
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::other(format!(
        "more than {MAX_LINKS} levels of symbolic links"
    )))
}

/// Removes every temporary file this process is writing and refuses new ones; returns them.
pub fn abandon_live_temps() -> Vec<PathBuf> {
    let mut reg = registry();
    reg.closed = true;
    let live = std::mem::take(&mut reg.live);
    for p in &live {
        let _ = std::fs::remove_file(p);
    }
    live
}

/// Writes `bytes` to the temporary file `tmp` (registered while it exists) and renames it onto
/// `target`; removes it on any failure.
fn write_via_temp(
    tmp: &Path,
    target: &Path,
    bytes: &[u8],
    keep: Option<std::fs::Permissions>,
) -> io::Result<()> {
    let mut file = {
        let mut reg = registry();
        if reg.closed {
            return Err(io::Error::new(
                ErrorKind::Interrupted,
                "the program is being interrupted; no new output is started",
            ));
        }
        if reg.live.iter().any(|p| p == tmp) {
            return Err(io::Error::new(
                ErrorKind::AlreadyExists,
                "this program is already writing that file",
            ));
        }
        let open = || OpenOptions::new().write(true).create_new(true).open(tmp);
        let file = match open() {
            // Left by an earlier process that had our process id.
            Err(e) if e.kind() == ErrorKind::AlreadyExists => {
                std::fs::remove_file(tmp)?;
                open()?
            }
            other => other?,
        };
        reg.live.push(tmp.to_path_buf());
        file
    };
    let written = file.write_all(bytes).and_then(|()| {
        file.sync_all()?;
        match keep {
            Some(p) => file.set_permissions(p),
            None => Ok(()),
        }
    });
    drop(file);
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
        let _ = std::fs::remove_file(tmp);
    }
    result
}

/// Writes `bytes` to `path` by the rules of this module.
pub fn write_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
    if path.as_os_str().is_empty() {
        return Err(io::Error::new(
            ErrorKind::InvalidInput,
            "the path is empty; give a file name",
        ));
    }
    let target = final_target(path)?;
    let existing = match std::fs::metadata(&target) {
        Ok(m) => Some(m),
        Err(e) if e.kind() == ErrorKind::NotFound => None,
        Err(e) => return Err(e),
    };
    match existing {
        Some(m) if m.is_dir() => Err(io::Error::other(
            "the path is a directory; give a file name such as map.enm.safetensors",
        )),
        Some(m) if !m.is_file() => {
            let mut f = OpenOptions::new().write(true).open(&target)?;
            f.write_all(bytes)?;
            f.flush()
        }
        Some(m) if m.permissions().readonly() => Err(io::Error::new(
            ErrorKind::PermissionDenied,
            "the file exists and is read-only; make it writable (chmod u+w) or choose another \
             path",
        )),
        _ => {
            let name = target
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_else(|| "model".into());
            let tmp = match target.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.join(temp_name(&name)),
                _ => PathBuf::from(temp_name(&name)),
            };
            write_via_temp(&tmp, &target, bytes, existing.map(|m| m.permissions()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_file_is_replaced_whole_with_its_permissions_and_no_temp_remains() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.safetensors");
        std::fs::write(&p, "old").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
        write_file(&p, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
        assert_eq!(names(dir.path()), vec!["m.safetensors"]);
    }

    #[test]
    fn a_symlink_survives_and_devices_are_written_through() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("real");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link");
        std::os::unix::fs::symlink("real", &link).unwrap();
        write_file(&link, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
        assert_eq!(names(dir.path()), vec!["link", "real"]);
        write_file(Path::new("/dev/null"), b"x").unwrap();
        assert!(
            std::fs::metadata("/dev/null")
                .unwrap()
                .file_type()
                .is_char_device()
        );
        if Path::new("/dev/full").exists() {
            let e = write_file(Path::new("/dev/full"), &[0; 64]).unwrap_err();
            assert_eq!(e.raw_os_error(), Some(28), "{e}");
        }
    }

    #[test]
    fn directories_read_only_files_and_missing_directories_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        assert!(
            write_file(dir.path(), b"x")
                .unwrap_err()
                .to_string()
                .contains("directory")
        );
        let ro = dir.path().join("ro");
        std::fs::write(&ro, "keep").unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o444)).unwrap();
        assert!(
            write_file(&ro, b"x")
                .unwrap_err()
                .to_string()
                .contains("read-only")
        );
        assert_eq!(std::fs::read_to_string(&ro).unwrap(), "keep");
        assert!(write_file(&dir.path().join("no/m"), b"x").is_err());
        assert_eq!(names(dir.path()), vec!["ro"]);
    }
}
