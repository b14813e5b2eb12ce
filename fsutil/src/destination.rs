//! Where the bytes for an output path go: straight into a device, or into a temporary
//! sibling that is renamed onto the target.

use std::fs::{File, OpenOptions, Permissions};
use std::io::{self, ErrorKind, Write};
use std::path::{Path, PathBuf};

use crate::names::{final_target, sibling, temp_name};
use crate::registry::{commit_temp, create_temp};

/// How the outputs of one kind are named in a temporary file and in the refusal of a
/// directory.
#[derive(Clone, Copy, Debug)]
pub struct OutputNaming {
    /// File-name part of the temporary name when the target has none (e.g. `out`).
    pub fallback_name: &'static str,
    /// The error message when the path is a directory.
    pub directory_refusal: &'static str,
}

impl OutputNaming {
    /// Any file: `out`, and "the path is a directory; give a file name".
    pub const ANY_FILE: OutputNaming = OutputNaming {
        fallback_name: "out",
        directory_refusal: "the path is a directory; give a file name",
    };
}

/// Where to write the bytes of an output, as decided by [`destination`].
#[derive(Debug)]
pub enum Destination {
    /// An existing device or FIFO, opened for writing: write through it, there is nothing to
    /// rename.
    Direct {
        /// `path` with symbolic links followed.
        target: PathBuf,
        /// The open device.
        file: File,
    },
    /// A new path or a regular file: write the temporary sibling `temp` (not yet created),
    /// then rename it onto `target`.
    ViaTemp {
        /// `path` with symbolic links followed.
        target: PathBuf,
        /// The temporary sibling of `target`, `.NAME.PID.tmp`.
        temp: PathBuf,
        /// Permissions of the file being replaced, to give to the new one.
        keep_permissions: Option<Permissions>,
    },
}

/// Applies the rules of the [crate docs](crate) to `path`: refuses an empty path, a directory
/// (with `naming.directory_refusal`) and a read-only file; opens a device or FIFO; otherwise
/// names the temporary sibling to write.
pub fn destination(path: &Path, naming: &OutputNaming) -> io::Result<Destination> {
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
        Some(m) if m.is_dir() => Err(io::Error::other(naming.directory_refusal)),
        Some(m) if !m.is_file() => {
            let file = OpenOptions::new().write(true).open(&target)?;
            Ok(Destination::Direct { target, file })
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
                .unwrap_or_else(|| naming.fallback_name.to_string());
            let temp = sibling(&target, &temp_name(&name));
            Ok(Destination::ViaTemp {
                target,
                temp,
                keep_permissions: existing.map(|m| m.permissions()),
            })
        }
    }
}

/// Writes `bytes` to `path` by the rules of the [crate docs](crate): through a device, or into
/// a temporary sibling that is synced, given the replaced file's permissions and renamed onto
/// the target (removed on any failure).
pub fn write_bytes(path: &Path, bytes: &[u8], naming: &OutputNaming) -> io::Result<()> {
    match destination(path, naming)? {
        Destination::Direct { mut file, .. } => {
            file.write_all(bytes)?;
            file.flush()
        }
        Destination::ViaTemp {
            target,
            temp,
            keep_permissions,
        } => {
            let mut file = create_temp(&temp)?;
            let written = file.write_all(bytes).and_then(|()| {
                file.sync_all()?;
                match keep_permissions {
                    Some(p) => file.set_permissions(p),
                    None => Ok(()),
                }
            });
            drop(file);
            commit_temp(&temp, &target, written)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};

    fn write_file(path: &Path, bytes: &[u8]) -> io::Result<()> {
        write_bytes(path, bytes, &OutputNaming::ANY_FILE)
    }

    fn names(dir: &Path) -> Vec<String> {
        crate::entry_names(dir).unwrap()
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
        let naming = OutputNaming {
            fallback_name: "model",
            directory_refusal: "the path is a directory; give a file name such as m.bin",
        };
        let e = write_bytes(dir.path(), b"x", &naming).unwrap_err();
        assert_eq!(e.to_string(), naming.directory_refusal);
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
