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

use std::fs::{File, OpenOptions, Permissions};
use std::io::{self, ErrorKind, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

use crate::error::LogError;

/// Suffix of every temporary file.
pub const TEMP_SUFFIX: &str = ".tmp";

/// Longest file-name part kept in a temporary name, bytes (names are limited to 255 bytes).
const MAX_NAME_IN_TEMP: usize = 200;

/// Most symbolic links followed from one output path (as Linux's `MAXSYMLINKS`).
const MAX_LINKS: usize = 40;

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

/// The temporary name `.NAME.PID.tmp` for `name` in this process.
pub fn temp_name(name: &str) -> String {
    let mut end = name.len().min(MAX_NAME_IN_TEMP);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    format!(".{}.{}{TEMP_SUFFIX}", &name[..end], std::process::id())
}

/// The process id in a temporary name written by [`temp_name`], or `None` if `name` does not
/// follow the pattern.
pub fn temp_name_pid(name: &str) -> Option<u32> {
    let inner = name.strip_prefix('.')?.strip_suffix(TEMP_SUFFIX)?;
    let (stem, pid) = inner.rsplit_once('.')?;
    if stem.is_empty() || pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// `path` with every symbolic link of its last component followed (a chain of links included).
/// A path that does not exist (or has a file as a directory component), or a dangling link's
/// missing target, is returned as is: that is where a new file would be created. Links in the directory part are left to the kernel.
pub fn final_target(path: &Path) -> io::Result<PathBuf> {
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
            Err(e) if matches!(e.kind(), ErrorKind::NotFound | ErrorKind::NotADirectory) => {
                return Ok(p);
            }
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::other(format!(
        "more than {MAX_LINKS} levels of symbolic links"
    )))
}

/// The directory a file at `path` lives in (`.` for a bare file name).
pub fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

fn sibling(target: &Path, name: &str) -> PathBuf {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(name),
        _ => PathBuf::from(name),
    }
}

/// Creates `tmp` (exclusively) and registers it as live. A file of the same name that this
/// process does not own was left by an earlier process with the same id: it is replaced.
fn create_temp(tmp: &Path) -> io::Result<File> {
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
fn remove_temp(tmp: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(tmp) {
        Ok(m) if m.is_dir() => std::fs::remove_dir_all(tmp),
        _ => std::fs::remove_file(tmp),
    }
}

/// Removes a live temporary file (if the interrupt handler has not already done so).
fn discard_temp(tmp: &Path) {
    let mut reg = registry();
    if let Some(i) = reg.live.iter().position(|p| p == tmp) {
        reg.live.swap_remove(i);
        let _ = remove_temp(tmp);
    }
}

/// Renames a live temporary file onto `target`; on failure the temporary file is removed.
fn rename_temp(tmp: &Path, target: &Path) -> io::Result<()> {
    let mut reg = registry();
    let Some(i) = reg.live.iter().position(|p| p == tmp) else {
        return Err(io::Error::new(
            ErrorKind::Interrupted,
            "the temporary file was removed because the program is being interrupted",
        ));
    };
    reg.live.swap_remove(i);
    let result = std::fs::rename(tmp, target);
    if result.is_err() {
        let _ = remove_temp(tmp);
    }
    result
}

/// Puts the live temporary directory `tmp` in place of `target`. An existing `target` (a
/// directory the caller has agreed may be replaced) is first renamed aside to a temporary
/// name, then removed once the new one is in place; if the new one cannot be put in place the
/// old one is renamed back.
fn rename_temp_dir(tmp: &Path, target: &Path) -> io::Result<()> {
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
fn create_temp_dir(tmp: &Path) -> io::Result<()> {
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
            "this program is already writing that directory",
        ));
    }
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
        if path.as_os_str().is_empty() {
            return Err(create_err(io::Error::new(
                ErrorKind::InvalidInput,
                "the path is empty; give a file name",
            )));
        }
        let target = final_target(path).map_err(create_err)?;
        let existing = match std::fs::metadata(&target) {
            Ok(m) => Some(m),
            Err(e) if e.kind() == ErrorKind::NotFound => None,
            Err(e) => return Err(create_err(e)),
        };
        match existing {
            Some(m) if m.is_dir() => Err(create_err(io::Error::other(
                "the path is a directory; give a file name",
            ))),
            Some(m) if !m.is_file() => {
                // A device or a FIFO: write through it, there is nothing to rename.
                let file = OpenOptions::new()
                    .write(true)
                    .open(&target)
                    .map_err(create_err)?;
                Ok(Self {
                    path: path.to_path_buf(),
                    target,
                    temp: None,
                    keep_permissions: None,
                    file,
                    pos: 0,
                })
            }
            Some(m) if m.permissions().readonly() => Err(create_err(io::Error::new(
                ErrorKind::PermissionDenied,
                "the file exists and is read-only; make it writable (chmod u+w) or choose \
                 another path",
            ))),
            _ => {
                let name = target
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "out".to_string());
                let temp = sibling(&target, &temp_name(&name));
                let file = create_temp(&temp).map_err(create_err)?;
                Ok(Self {
                    path: path.to_path_buf(),
                    target,
                    temp: Some(temp),
                    keep_permissions: existing.map(|m| m.permissions()),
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
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn temp_names_follow_the_pattern_and_parse_back() {
        let n = temp_name("run.mcap");
        assert_eq!(n, format!(".run.mcap.{}.tmp", std::process::id()));
        assert_eq!(temp_name_pid(&n), Some(std::process::id()));
        assert_eq!(temp_name_pid(".run.mcap.123.tmp"), Some(123));
        for not_ours in [
            "run.mcap",
            ".run.mcap.tmp",
            ".run.mcap.12a.tmp",
            "..123.tmp",
            "x.123.tmp",
        ] {
            assert_eq!(temp_name_pid(not_ours), None, "{not_ours}");
        }
        let long = "é".repeat(300);
        assert!(temp_name(&long).len() < 255);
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
