//! Temporary names and where an output path really lands.

use std::io::{self, ErrorKind};
use std::path::{Path, PathBuf};

/// Suffix of every temporary file.
pub const TEMP_SUFFIX: &str = ".tmp";

/// Longest file-name part kept in a temporary name, bytes (names are limited to 255 bytes).
const MAX_NAME_IN_TEMP: usize = 200;

/// Most symbolic links followed from one output path (as Linux's `MAXSYMLINKS`).
const MAX_LINKS: usize = 40;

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

/// The file `name` in the directory of `target` (a bare `name` if `target` has none).
pub fn sibling(target: &Path, name: &str) -> PathBuf {
    match target.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(name),
        _ => PathBuf::from(name),
    }
}

/// The names of the entries of `dir` (files, directories, links), sorted:
/// what a directory holds, e.g. to check that no temporary file is left.
pub fn entry_names(dir: &Path) -> io::Result<Vec<String>> {
    let mut names = std::fs::read_dir(dir)?
        .map(|e| e.map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect::<io::Result<Vec<String>>>()?;
    names.sort();
    Ok(names)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
