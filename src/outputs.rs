//! Outputs of every command, so that a run never destroys data:
//!
//! - [`check_files`] / [`prepare_dirs`] run before any work: an output that is the same file
//!   as an input (same device and inode: `./x`, a symbolic link or a hard link count) or as
//!   another output is refused, and each output's directory must exist (output directories
//!   are created), be a directory and be writable. Temporary files that interrupted runs left
//!   in those directories are removed with a warning.
//! - Files are written by the rules of [`logio::fsutil`] (temporary sibling + rename; devices
//!   and FIFOs written directly; symbolic links kept). A command with several outputs writes
//!   them all to temporary files and puts them in place together at the end ([`Batch`]), so a
//!   failure leaves none of them half-written.
//! - [`install_interrupt_cleanup`]: on SIGINT, SIGTERM or SIGHUP the live temporary files are
//!   removed and the program exits with 128 + the signal number (130, 143, 129). A second
//!   signal while that runs exits at once.

use anyhow::{Context, Result, anyhow, bail};
use logio::fsutil::{self, PendingFile};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// True once a termination signal arrived (the handler is exiting the program).
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::SeqCst)
}

/// Installs the SIGINT / SIGTERM / SIGHUP handler (a thread of its own, so the clean-up runs
/// outside signal context). Prints a warning if the signals cannot be caught.
pub fn install_interrupt_cleanup() {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    const SIGNALS: [i32; 3] = [SIGINT, SIGTERM, SIGHUP];
    let handling = Arc::new(AtomicBool::new(false));
    for sig in SIGNALS {
        // A second signal during the clean-up ends the program at once.
        if let Err(e) =
            signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, handling.clone())
        {
            eprintln!(
                "warning: cannot catch signal {sig} ({e}); an interrupted run may leave temporary files"
            );
        }
    }
    let mut signals = match signal_hook::iterator::Signals::new(SIGNALS) {
        Ok(s) => s,
        Err(e) => {
            eprintln!(
                "warning: cannot catch SIGINT/SIGTERM ({e}); an interrupted run may leave \
                 temporary files"
            );
            return;
        }
    };
    let spawned = std::thread::Builder::new()
        .name("interrupt-cleanup".into())
        .spawn(move || {
            if let Some(sig) = signals.forever().next() {
                handling.store(true, Ordering::SeqCst);
                INTERRUPTED.store(true, Ordering::SeqCst);
                let removed = fsutil::abandon_live_temps();
                let name = match sig {
                    SIGINT => "SIGINT",
                    SIGTERM => "SIGTERM",
                    _ => "SIGHUP",
                };
                eprintln!(
                    "\ninterrupted by {name}: removed {} temporary file(s); no output was \
                     replaced by a partial one",
                    removed.len()
                );
                signal_hook::low_level::exit(128 + sig);
            }
        });
    if let Err(e) = spawned {
        eprintln!("warning: cannot start the signal handler thread ({e})");
    }
}

/// Device and inode of an existing path (links followed).
fn file_id(path: &Path) -> Option<(u64, u64)> {
    std::fs::metadata(path).ok().map(|m| (m.dev(), m.ino()))
}

/// Removes the temporary files that interrupted runs left in `dir`, naming each in a warning.
pub fn clean_stale_temps(dir: &Path) {
    for s in fsutil::remove_stale_temps(dir) {
        match s.removed {
            Ok(()) => eprintln!(
                "warning: removed {} ({:.1} MB), a temporary file left by an interrupted run \
                 (process {}, no longer running)",
                s.path.display(),
                s.bytes as f64 / 1e6,
                s.pid
            ),
            Err(e) => eprintln!(
                "warning: {} is a temporary file left by an interrupted run (process {}) and \
                 cannot be removed ({e}); delete it by hand",
                s.path.display(),
                s.pid
            ),
        }
    }
}

/// Checks that `dir`, the directory of the output `out`, exists, is a directory and is
/// writable; then cleans stale temporary files in it.
fn check_dir(out: &Path, dir: &Path) -> Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => bail!(
            "cannot write {}: {} is not a directory; choose another output path",
            out.display(),
            dir.display()
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
            "cannot write {}: the directory {} does not exist; create it (mkdir -p {}) or \
             choose another output path",
            out.display(),
            dir.display(),
            dir.display()
        ),
        Err(e) => bail!(
            "cannot write {}: cannot use the directory {}: {e}",
            out.display(),
            dir.display()
        ),
    }
    fsutil::probe_writable_dir(dir).map_err(|e| {
        anyhow!(
            "cannot write {}: the directory {} is not writable ({e}); check its permissions or \
             choose another output path",
            out.display(),
            dir.display()
        )
    })?;
    clean_stale_temps(dir);
    Ok(())
}

/// How two output paths are told apart: an existing file by device and inode, a new one by
/// its canonical directory and name.
#[derive(PartialEq)]
enum Identity {
    Existing(u64, u64),
    New(PathBuf),
}

/// An existing input: its name, canonical path, whether it is a directory, and the device and
/// inode of it and (for a directory such as a rosbag2 bag) of every file directly in it.
struct Input<'a> {
    path: &'a Path,
    canonical: PathBuf,
    is_dir: bool,
    ids: Vec<(u64, u64)>,
}

fn existing_inputs<'a>(inputs: &[&'a Path]) -> Vec<Input<'a>> {
    let mut out = Vec::new();
    for &p in inputs {
        let (Some(id), Ok(canonical)) = (file_id(p), std::fs::canonicalize(p)) else {
            continue;
        };
        let is_dir = canonical.is_dir();
        let mut ids = vec![id];
        if is_dir && let Ok(entries) = std::fs::read_dir(&canonical) {
            ids.extend(entries.flatten().filter_map(|e| file_id(&e.path())));
        }
        out.push(Input {
            path: p,
            canonical,
            is_dir,
            ids,
        });
    }
    out
}

/// Where an output lands, canonical: the existing target, or its canonical directory joined
/// with its name. `None` if its directory does not exist (check_dir reports that).
fn canonical_location(target: &Path) -> Option<PathBuf> {
    if let Ok(c) = std::fs::canonicalize(target) {
        return Some(c);
    }
    let dir = std::fs::canonicalize(fsutil::parent_dir(target)).ok()?;
    Some(dir.join(target.file_name()?))
}

/// Refuses an output that is an input by any name: the same file (device and inode, a file in
/// an input directory included), inside an input directory, or (for a directory output) a
/// directory that holds an input.
fn check_not_input(out: &Path, target: &Path, dir_output: bool, ins: &[Input]) -> Result<()> {
    let id = file_id(target);
    let location = canonical_location(target);
    for input in ins {
        let same = id.is_some_and(|id| input.ids.contains(&id))
            || location.as_ref() == Some(&input.canonical);
        if same {
            bail!(
                "the output {} is the same file as the input {}; writing it would destroy \
                 the input: choose another output path",
                out.display(),
                input.path.display()
            );
        }
        let Some(loc) = &location else { continue };
        if input.is_dir && loc.starts_with(&input.canonical) {
            bail!(
                "the output {} is inside the input {}; writing it would change the input: \
                 choose an output path outside it",
                out.display(),
                input.path.display()
            );
        }
        if dir_output && input.canonical.starts_with(loc) {
            bail!(
                "the output directory {} holds the input {}; writing it would destroy the \
                 input: choose another output path",
                out.display(),
                input.path.display()
            );
        }
    }
    Ok(())
}

/// Checks one existing output: what kind of thing it is, and that it may be replaced.
/// Returns false for a device or FIFO (written directly, nothing more to check).
fn check_existing(
    out: &Path,
    m: &std::fs::Metadata,
    target: &Path,
    dir_output: bool,
) -> Result<bool> {
    if dir_output {
        if !logio::bag::is_replaceable_bag_dir(target) {
            bail!(
                "the output {} is a directory that is not a rosbag2 bag (only a directory \
                 holding metadata.yaml and .mcap/.db3 files is replaced); choose another path, \
                 or a name ending in .mcap for a single file",
                out.display()
            );
        }
        return Ok(true);
    }
    if m.is_dir() {
        bail!(
            "the output {} is a directory; give a file name",
            out.display()
        );
    }
    if !m.is_file() {
        return Ok(false);
    }
    if m.permissions().readonly() {
        bail!(
            "the output {} exists and is read-only; make it writable (chmod u+w) or \
             choose another output path",
            out.display()
        );
    }
    Ok(true)
}

/// Checks the output files of a command before it does any work (see the module docs).
/// `inputs` that do not exist are skipped (the command reports them itself).
pub fn check_files(inputs: &[&Path], outputs: &[&Path]) -> Result<()> {
    check_outputs(inputs, outputs, &[])
}

/// Like [`check_files`], with `bags` as well: bag outputs, which [`logio::BagWriter`] writes as
/// a rosbag2 directory when the name does not end in `.mcap`
/// ([`logio::bag::writes_directory`]). Such a directory may replace an existing rosbag2
/// directory, never any other directory, and never one that holds an input.
pub fn check_outputs(inputs: &[&Path], files: &[&Path], bags: &[&Path]) -> Result<()> {
    let ins = existing_inputs(inputs);
    let mut seen: Vec<(&Path, Identity)> = Vec::new();
    let all = files
        .iter()
        .map(|p| (*p, false))
        .chain(bags.iter().map(|p| (*p, true)));
    for (out, is_bag) in all {
        if out.as_os_str().is_empty() {
            bail!("an output path is empty; give a file name");
        }
        let dir_output = is_bag && logio::bag::writes_directory(out);
        let target = fsutil::final_target(out)
            .with_context(|| format!("cannot write {}: resolving its links", out.display()))?;
        let meta = match std::fs::metadata(&target) {
            Ok(m) => Some(m),
            // Missing, or below a file: check_dir below tells which.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                None
            }
            Err(e) => bail!("cannot write {}: {e}", out.display()),
        };
        check_not_input(out, &target, dir_output, &ins)?;
        if let Some(m) = &meta
            && !check_existing(out, m, &target, dir_output)?
        {
            continue; // a device or FIFO, written directly
        }
        let dir = fsutil::parent_dir(&target);
        check_dir(out, dir)?;
        let id = match &meta {
            Some(m) => Identity::Existing(m.dev(), m.ino()),
            None => {
                let canon = std::fs::canonicalize(dir)
                    .with_context(|| format!("cannot write {}", out.display()))?;
                Identity::New(canon.join(target.file_name().unwrap_or_default()))
            }
        };
        if let Some((other, _)) = seen.iter().find(|(_, i)| *i == id) {
            bail!(
                "the outputs {} and {} are the same file; give each output its own path",
                other.display(),
                out.display()
            );
        }
        seen.push((out, id));
    }
    Ok(())
}

/// Prepares output directories before a command does any work: each is created if missing
/// (with its parents), must be a writable directory and must not be one of `inputs`; stale
/// temporary files in it are cleaned.
pub fn prepare_dirs(inputs: &[&Path], dirs: &[&Path]) -> Result<()> {
    for &dir in dirs {
        if dir.as_os_str().is_empty() {
            bail!("an output directory path is empty");
        }
        if let Some(id) = file_id(dir)
            && let Some(input) = inputs.iter().find(|p| file_id(p) == Some(id))
        {
            bail!(
                "the output directory {} is the input {}; choose another --out",
                dir.display(),
                input.display()
            );
        }
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => bail!(
                "the output directory {} exists and is not a directory; choose another --out",
                dir.display()
            ),
            Err(_) => std::fs::create_dir_all(dir).with_context(|| {
                format!(
                    "cannot create the output directory {}; check the path and its permissions",
                    dir.display()
                )
            })?,
        }
        fsutil::probe_writable_dir(dir).map_err(|e| {
            anyhow!(
                "the output directory {} is not writable ({e}); check its permissions or choose \
                 another --out",
                dir.display()
            )
        })?;
        clean_stale_temps(dir);
    }
    Ok(())
}

/// Existing files among `paths` (for world, route or map arguments that may be names).
pub fn existing_files(paths: &[&str]) -> Vec<PathBuf> {
    paths
        .iter()
        .map(PathBuf::from)
        .filter(|p| p.is_file())
        .collect()
}

/// Outputs of one run written to temporary files, put in place together by
/// [`Batch::commit`]; dropping the batch discards them all.
#[derive(Debug, Default)]
pub struct Batch {
    pending: Vec<PendingFile>,
}

impl Batch {
    /// Adds a complete output (e.g. from [`logio::BagWriter::finish_pending`]).
    pub fn add(&mut self, p: PendingFile) {
        self.pending.push(p);
    }

    /// Writes `bytes` as the output `path`.
    pub fn bytes(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.pending.push(fsutil::write_pending(path, bytes)?);
        Ok(())
    }

    /// Writes `value` as pretty JSON (with a final newline) to `path`.
    pub fn json<T: serde::Serialize + ?Sized>(&mut self, path: &Path, value: &T) -> Result<()> {
        let text = serde_json::to_string_pretty(value)
            .with_context(|| format!("encoding {}", path.display()))?;
        self.bytes(path, (text + "\n").as_bytes())
    }

    /// Writes the output `path` with `body` through a buffer.
    pub fn write_with(
        &mut self,
        path: &Path,
        body: impl FnOnce(&mut std::io::BufWriter<fsutil::OutputFile>) -> Result<()>,
    ) -> Result<()> {
        let mut w = std::io::BufWriter::new(fsutil::OutputFile::create(path)?);
        body(&mut w)?;
        let out = w
            .into_inner()
            .map_err(|e| anyhow!("cannot write {}: {}", path.display(), e.error()))?;
        self.pending.push(out.finish()?);
        Ok(())
    }

    /// Puts every output in place, in the order added. If one fails the rest are discarded
    /// and the error names those already in place.
    pub fn commit(self) -> Result<()> {
        let mut done: Vec<PathBuf> = Vec::new();
        let mut rest = self.pending.into_iter();
        for p in rest.by_ref() {
            let path = p.path().to_path_buf();
            if let Err(e) = p.commit() {
                let written = if done.is_empty() {
                    "no output was written".to_string()
                } else {
                    let names: Vec<String> = done.iter().map(|d| d.display().to_string()).collect();
                    format!("already written: {}", names.join(", "))
                };
                return Err(anyhow!(e).context(format!(
                    "putting {} in place failed; the remaining outputs were discarded ({written})",
                    path.display()
                )));
            }
            done.push(path);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_that_is_an_input_by_any_name_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("in.mcap");
        std::fs::write(&input, "data").unwrap();
        let link = dir.path().join("link.mcap");
        std::os::unix::fs::symlink("in.mcap", &link).unwrap();
        let hard = dir.path().join("hard.mcap");
        std::fs::hard_link(&input, &hard).unwrap();
        let dotted = dir.path().join(".").join("in.mcap");
        for out in [&input, &link, &hard, &dotted] {
            let e = check_files(&[&input], &[out]).unwrap_err().to_string();
            assert!(e.contains("same file as the input"), "{e}");
        }
        assert_eq!(std::fs::read_to_string(&input).unwrap(), "data");
        check_files(&[&input], &[&dir.path().join("out.mcap")]).unwrap();
    }

    #[test]
    fn two_outputs_naming_one_file_are_refused_but_devices_may_repeat() {
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.tum");
        let a2 = dir.path().join(".").join("a.tum");
        let e = check_files(&[], &[&a, &a2]).unwrap_err().to_string();
        assert!(e.contains("same file"), "{e}");
        let null = Path::new("/dev/null");
        check_files(&[], &[null, null]).unwrap();
    }

    #[test]
    fn missing_or_non_directory_parents_are_explained() {
        let dir = tempfile::tempdir().unwrap();
        let e = check_files(&[], &[&dir.path().join("nodir/m.safetensors")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not exist") && e.contains("nodir"), "{e}");
        let file = dir.path().join("f");
        std::fs::write(&file, "").unwrap();
        let e = check_files(&[], &[&file.join("m")])
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a directory"), "{e}");
        let e = check_files(&[], &[dir.path()]).unwrap_err().to_string();
        assert!(e.contains("is a directory"), "{e}");
    }

    #[test]
    fn output_directories_are_created_and_must_not_be_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("a/b/results");
        prepare_dirs(&[], &[&out]).unwrap();
        assert!(out.is_dir());
        let e = prepare_dirs(&[&out], &[&out]).unwrap_err().to_string();
        assert!(e.contains("is the input"), "{e}");
        let file = dir.path().join("f");
        std::fs::write(&file, "").unwrap();
        let e = prepare_dirs(&[], &[&file]).unwrap_err().to_string();
        assert!(e.contains("not a directory"), "{e}");
    }

    #[test]
    fn a_batch_puts_all_outputs_in_place_or_none() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
        let mut batch = Batch::default();
        batch.json(&a, &serde_json::json!({"x": 1})).unwrap();
        batch.bytes(&b, b"b").unwrap();
        assert!(!a.exists() && !b.exists());
        drop(batch);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let mut batch = Batch::default();
        batch.json(&a, &serde_json::json!({"x": 1})).unwrap();
        batch.bytes(&b, b"b").unwrap();
        batch.commit().unwrap();
        assert_eq!(std::fs::read_to_string(&a).unwrap(), "{\n  \"x\": 1\n}\n");
        assert_eq!(std::fs::read_to_string(&b).unwrap(), "b");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }
}
