//! Writing output files without destroying data.
//!
//! Every file this crate writes (bags, TUM trajectories, ENM-MCL JSON) and every output of
//! the `enmbench` CLI goes through [`OutputFile`], which follows one set of rules:
//!
//! - **Directories** are refused: give a file name.
//! - **A new path or an existing regular file** is written to a temporary sibling
//!   `.NAME.PID.tmp` in the same directory, flushed, synced, and renamed over the target only
//!   when complete ([`PendingFile::commit`]). Until then an existing target keeps its old
//!   content; a read-only target (no write permission bit) is refused rather than replaced.
//! - **A symbolic link** is followed to its final target (the whole chain); the temporary file
//!   is written next to that target and renamed onto it, so the link survives and shows the
//!   new content. A dangling link creates its target.
//! - **Anything else that exists** (a character device such as `/dev/null`, a FIFO) is written
//!   directly: it is opened for writing, nothing is renamed, and write errors (e.g. `ENOSPC`
//!   from `/dev/full`) are returned.
//! - **Temporary files are never left behind** by this process: a failure or a drop before the
//!   commit removes them, and [`abandon_live_temps`] (for a SIGINT/SIGTERM handler) removes all
//!   that are live. Files of the same pattern left by processes that no longer run (a `kill -9`,
//!   a power cut) are found and removed by [`remove_stale_temps`].
//!
//! The mechanics (temporary names, the registry of live temporary files, stale files) are the
//! `fsutil` crate's, shared with `enm`; this module adds the outputs that report [`LogError`]s.

use std::fs::{File, Permissions};
use std::io::{self, ErrorKind, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use ::fsutil::{
    Destination, OutputNaming, create_temp, create_temp_dir, destination, discard_temp,
    rename_temp, rename_temp_dir, sibling,
};
pub use ::fsutil::{
    StaleTemp, TEMP_SUFFIX, abandon_live_temps, entry_names, final_target, live_temps, parent_dir,
    probe_writable_dir, remove_stale_temps, temp_name, temp_name_pid,
};

use crate::error::LogError;

/// An output file being written; see the [module docs](self) for the rules.
///
/// Write to it (it is [`Write`], and [`Seek`] where the target is a regular file), then call
/// [`OutputFile::finish`] and [`PendingFile::commit`] (or [`OutputFile::commit`] for both).
/// Dropping it before that removes the temporary file and leaves the target as it was.
#[derive(Debug)]
pub struct OutputFile {
    /// Path as the caller gave it (used in messages).
    path: PathBuf,
    /// Where the data lands: `path` with symbolic links followed.
    target: PathBuf,
    /// Temporary sibling of `target`; `None` when writing directly (device, FIFO).
    temp: Option<PathBuf>,
    /// Permissions of the file being replaced, given to the new one.
    keep_permissions: Option<Permissions>,
    file: File,
    /// Bytes written so far (the position, for direct writes that cannot seek).
    pos: u64,
}

impl OutputFile {
    /// Starts writing `path`. Fails with [`LogError::Create`] if `path` is a directory, a
    /// read-only file, in a directory that does not exist or is not writable, or a device that
    /// cannot be opened for writing.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, LogError> {
        let path = path.as_ref();
        let create_err = |source| LogError::Create {
            path: path.to_path_buf(),
            source,
        };
        match destination(path, &OutputNaming::ANY_FILE).map_err(create_err)? {
            Destination::Direct { target, file } => Ok(Self {
                path: path.to_path_buf(),
                target,
                temp: None,
                keep_permissions: None,
                file,
                pos: 0,
            }),
            Destination::ViaTemp {
                target,
                temp,
                keep_permissions,
            } => {
                let file = create_temp(&temp).map_err(create_err)?;
                Ok(Self {
                    path: path.to_path_buf(),
                    target,
                    temp: Some(temp),
                    keep_permissions,
                    file,
                    pos: 0,
                })
            }
        }
    }

    /// The path as given to [`OutputFile::create`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the data lands (symbolic links followed).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary file, or `None` when writing directly to a device or FIFO.
    pub fn temp_path(&self) -> Option<&Path> {
        self.temp.as_deref()
    }

    /// True when writing directly (the target is a device or a FIFO): nothing can be undone,
    /// and the output cannot seek.
    pub fn is_direct(&self) -> bool {
        self.temp.is_none()
    }

    /// Syncs the data to disk; the file is complete but not yet in place.
    pub fn finish(mut self) -> Result<PendingFile, LogError> {
        let io_err = |source| LogError::Io {
            path: self.path.clone(),
            source,
        };
        if self.temp.is_some() {
            self.file.sync_all().map_err(io_err)?;
            if let Some(p) = self.keep_permissions.take() {
                self.file.set_permissions(p).map_err(io_err)?;
            }
        }
        Ok(PendingFile {
            path: self.path.clone(),
            target: self.target.clone(),
            temp: self.temp.take(),
            is_dir: false,
        })
    }

    /// [`OutputFile::finish`] and [`PendingFile::commit`].
    pub fn commit(self) -> Result<(), LogError> {
        self.finish()?.commit()
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let n = self.file.write(buf)?;
        self.pos += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.file.flush()
    }
}

impl Seek for OutputFile {
    /// Seeks in the temporary file; a direct output only reports its position.
    fn seek(&mut self, pos: SeekFrom) -> io::Result<u64> {
        if self.temp.is_some() {
            self.pos = self.file.seek(pos)?;
            return Ok(self.pos);
        }
        match pos {
            SeekFrom::Current(0) => Ok(self.pos),
            SeekFrom::Start(n) if n == self.pos => Ok(n),
            _ => Err(io::Error::new(
                ErrorKind::Unsupported,
                "cannot seek in a device or pipe output",
            )),
        }
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(t) = self.temp.take() {
            discard_temp(&t);
        }
    }
}

/// A complete output waiting to be put in place, so that several outputs of one command can
/// appear together (write them all, then commit them all). Dropping it removes the temporary
/// file and leaves the target as it was.
#[derive(Debug)]
pub struct PendingFile {
    path: PathBuf,
    target: PathBuf,
    temp: Option<PathBuf>,
    /// The output is a directory ([`OutputDir`]).
    is_dir: bool,
}

impl PendingFile {
    /// The path as given to [`OutputFile::create`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Renames the temporary file (or directory) onto the target (nothing to do for a direct
    /// output).
    pub fn commit(mut self) -> Result<(), LogError> {
        let err = |source| LogError::Create {
            path: self.path.clone(),
            source,
        };
        match self.temp.take() {
            Some(t) if self.is_dir => rename_temp_dir(&t, &self.target).map_err(err),
            Some(t) => rename_temp(&t, &self.target).map_err(err),
            None => Ok(()),
        }
    }
}

impl Drop for PendingFile {
    fn drop(&mut self) {
        if let Some(t) = self.temp.take() {
            discard_temp(&t);
        }
    }
}

/// An output directory being written as a whole (a rosbag2 bag): its files go into a
/// temporary sibling directory `.NAME.PID.tmp`, which [`PendingFile::commit`] renames onto the
/// target. Until then an existing target is untouched; dropping it removes the temporary
/// directory. Symbolic links are followed as for [`OutputFile`].
#[derive(Debug)]
pub struct OutputDir {
    path: PathBuf,
    target: PathBuf,
    temp: Option<PathBuf>,
}

impl OutputDir {
    /// Starts writing the directory `path`. An existing `path` must be a directory for which
    /// `replaceable` is true (it will be replaced at the commit); anything else that exists is
    /// refused with [`LogError::Create`], as is a parent directory that does not exist or is
    /// not writable.
    pub fn create(
        path: impl AsRef<Path>,
        replaceable: fn(&Path) -> bool,
    ) -> Result<Self, LogError> {
        let path = path.as_ref();
        let create_err = |source| LogError::Create {
            path: path.to_path_buf(),
            source,
        };
        if path.as_os_str().is_empty() {
            return Err(create_err(io::Error::new(
                ErrorKind::InvalidInput,
                "the path is empty; give a directory name",
            )));
        }
        let target = final_target(path).map_err(create_err)?;
        match std::fs::metadata(&target) {
            Ok(m) if m.is_dir() && replaceable(&target) => {}
            Ok(m) if m.is_dir() => {
                return Err(create_err(io::Error::other(
                    "the path is a directory that is not a rosbag2 bag (only a directory holding \
                     metadata.yaml and .mcap/.db3 files is replaced); choose another path, or a \
                     name ending in .mcap for a single file",
                )));
            }
            Ok(_) => {
                return Err(create_err(io::Error::other(
                    "the path exists and is not a directory",
                )));
            }
            Err(e) if e.kind() == ErrorKind::NotFound => {}
            Err(e) => return Err(create_err(e)),
        }
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "out".to_string());
        let temp = sibling(&target, &temp_name(&name));
        create_temp_dir(&temp).map_err(create_err)?;
        Ok(Self {
            path: path.to_path_buf(),
            target,
            temp: Some(temp),
        })
    }

    /// The path as given to [`OutputDir::create`].
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where the directory lands (symbolic links followed).
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// The temporary directory to write the files into.
    pub fn temp_path(&self) -> &Path {
        self.temp
            .as_deref()
            .expect("the temporary directory exists until finish() consumes the OutputDir")
    }

    /// Syncs the temporary directory; it is complete but not yet in place.
    pub fn finish(mut self) -> Result<PendingFile, LogError> {
        // on an error the OutputDir is dropped, which removes the temporary directory
        File::open(self.temp_path())
            .and_then(|d| d.sync_all())
            .map_err(|source| LogError::Io {
                path: self.path.clone(),
                source,
            })?;
        let temp = self.temp.take();
        Ok(PendingFile {
            path: self.path.clone(),
            target: self.target.clone(),
            temp,
            is_dir: true,
        })
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if let Some(t) = self.temp.take() {
            discard_temp(&t);
        }
    }
}

/// Writes `bytes` to `path` by the rules above and returns it uncommitted.
pub fn write_pending(path: impl AsRef<Path>, bytes: &[u8]) -> Result<PendingFile, LogError> {
    let mut out = OutputFile::create(path)?;
    out.write_all(bytes).map_err(|source| LogError::Io {
        path: out.path().to_path_buf(),
        source,
    })?;
    out.finish()
}

/// Writes `bytes` to `path` by the rules above.
pub fn write_file(path: impl AsRef<Path>, bytes: &[u8]) -> Result<(), LogError> {
    write_pending(path, bytes)?.commit()
}

/// Runs `body` on a buffered [`OutputFile`] for `path` and commits it only if `body` and the
/// flush succeed; otherwise `path` is left as it was and no temporary file remains.
pub(crate) fn write_atomically(
    path: &Path,
    body: impl FnOnce(&mut io::BufWriter<OutputFile>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    let mut w = io::BufWriter::new(OutputFile::create(path)?);
    body(&mut w)?;
    let out = w.into_inner().map_err(|e| LogError::Io {
        path: path.to_path_buf(),
        source: e.into_error(),
    })?;
    out.commit()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::{FileTypeExt, PermissionsExt};

    fn names(dir: &Path) -> Vec<String> {
        entry_names(dir).unwrap()
    }

    #[test]
    fn a_committed_file_replaces_the_old_one_and_no_temp_remains() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, "old").unwrap();
        std::fs::set_permissions(&p, Permissions::from_mode(0o640)).unwrap();
        let mut out = OutputFile::create(&p).unwrap();
        out.write_all(b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(names(dir.path()).len(), 2, "the temporary sibling exists");
        out.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        assert_eq!(names(dir.path()), vec!["a.txt"]);
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o640, "the replaced file's permissions are kept");
    }

    #[test]
    fn a_dropped_or_uncommitted_output_leaves_the_target_and_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        std::fs::write(&p, "old").unwrap();
        let mut out = OutputFile::create(&p).unwrap();
        out.write_all(b"partial").unwrap();
        drop(out);
        let pending = write_pending(&p, b"complete").unwrap();
        drop(pending);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(names(dir.path()), vec!["a.txt"]);
        assert!(live_temps().iter().all(|t| !t.starts_with(dir.path())));
    }

    #[test]
    fn a_symlink_survives_and_its_target_gets_the_new_content() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("data");
        std::fs::create_dir(&sub).unwrap();
        let real = sub.join("real.txt");
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.txt");
        std::os::unix::fs::symlink("data/real.txt", &link).unwrap();
        let link2 = dir.path().join("link2.txt");
        std::os::unix::fs::symlink(&link, &link2).unwrap();
        let out = OutputFile::create(&link2).unwrap();
        assert!(
            out.temp_path().unwrap().starts_with(&sub),
            "temp next to the target"
        );
        drop(out);
        write_file(&link2, b"new").unwrap();
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert!(
            std::fs::symlink_metadata(&link2)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
        assert_eq!(names(&sub), vec!["real.txt"]);
        // A dangling link creates its target.
        let dangling = dir.path().join("dangling.txt");
        std::os::unix::fs::symlink("data/new.txt", &dangling).unwrap();
        write_file(&dangling, b"fresh").unwrap();
        assert_eq!(
            std::fs::read_to_string(sub.join("new.txt")).unwrap(),
            "fresh"
        );
        assert!(
            std::fs::symlink_metadata(&dangling)
                .unwrap()
                .file_type()
                .is_symlink()
        );
    }

    #[test]
    fn devices_are_written_through_and_their_errors_reported() {
        let null = Path::new("/dev/null");
        write_file(null, b"discarded").unwrap();
        assert!(
            std::fs::metadata(null)
                .unwrap()
                .file_type()
                .is_char_device(),
            "/dev/null is still a device"
        );
        let full = Path::new("/dev/full");
        if full.exists() {
            let e = write_file(full, &[0u8; 4096]).unwrap_err();
            assert!(e.to_string().contains("/dev/full"), "{e}");
            assert_eq!(
                match &e {
                    LogError::Io { source, .. } => source.raw_os_error(),
                    _ => None,
                },
                Some(28),
                "ENOSPC: {e}"
            );
            assert!(
                std::fs::metadata(full)
                    .unwrap()
                    .file_type()
                    .is_char_device()
            );
        }
    }

    #[test]
    fn directories_and_read_only_files_are_refused_untouched() {
        let dir = tempfile::tempdir().unwrap();
        let e = write_file(dir.path(), b"x").unwrap_err();
        assert!(e.to_string().contains("directory"), "{e}");
        let ro = dir.path().join("ro.txt");
        std::fs::write(&ro, "keep").unwrap();
        std::fs::set_permissions(&ro, Permissions::from_mode(0o444)).unwrap();
        let e = write_file(&ro, b"x").unwrap_err();
        assert!(e.to_string().contains("read-only"), "{e}");
        assert_eq!(std::fs::read_to_string(&ro).unwrap(), "keep");
        let e = write_file(dir.path().join("missing/x.txt"), b"x").unwrap_err();
        assert!(e.to_string().contains("missing"), "{e}");
        assert_eq!(names(dir.path()), vec!["ro.txt"]);
    }

    #[test]
    fn an_output_directory_appears_whole_replaces_only_what_it_may_and_leaves_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("bag");
        let never = |_: &Path| false;
        let always = |_: &Path| true;
        // dropped before the commit: nothing appears
        let out = OutputDir::create(&target, never).unwrap();
        std::fs::write(out.temp_path().join("f"), "partial").unwrap();
        drop(out);
        assert!(names(dir.path()).is_empty());
        // committed: the directory appears with its files
        let out = OutputDir::create(&target, never).unwrap();
        std::fs::write(out.temp_path().join("f"), "one").unwrap();
        out.finish().unwrap().commit().unwrap();
        assert_eq!(std::fs::read_to_string(target.join("f")).unwrap(), "one");
        // an existing directory is refused unless the caller may replace it
        assert!(OutputDir::create(&target, never).is_err());
        let out = OutputDir::create(&target, always).unwrap();
        std::fs::write(out.temp_path().join("g"), "two").unwrap();
        let pending = out.finish().unwrap();
        assert_eq!(std::fs::read_to_string(target.join("f")).unwrap(), "one");
        pending.commit().unwrap();
        assert_eq!(names(&target), vec!["g"]);
        assert_eq!(
            names(dir.path()),
            vec!["bag"],
            "no temporary or old copy is left"
        );
    }

    #[test]
    fn abandoning_removes_live_temps_and_refuses_new_ones() {
        // Runs in a child process: abandoning is for good.
        if std::env::var_os("LOGIO_FSUTIL_ABANDON_CHILD").is_none() {
            let me = std::env::current_exe().unwrap();
            let out = std::process::Command::new(me)
                .args([
                    "--exact",
                    "fsutil::tests::abandoning_removes_live_temps_and_refuses_new_ones",
                    "--nocapture",
                ])
                .env("LOGIO_FSUTIL_ABANDON_CHILD", "1")
                .output()
                .unwrap();
            assert!(
                out.status.success(),
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(String::from_utf8_lossy(&out.stdout).contains("1 passed"));
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        let mut out = OutputFile::create(&p).unwrap();
        out.write_all(b"data").unwrap();
        let temp = out.temp_path().unwrap().to_path_buf();
        assert!(temp.exists());
        let removed = abandon_live_temps();
        assert!(removed.contains(&temp));
        assert!(!temp.exists());
        let e = out.commit().unwrap_err();
        assert!(e.to_string().contains("interrupted"), "{e}");
        assert!(!p.exists());
        assert!(OutputFile::create(dir.path().join("b.txt")).is_err());
        assert!(names(dir.path()).is_empty());
    }
}
