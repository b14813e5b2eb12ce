//! Writing files safely: into a temporary sibling, renamed into place on success.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::error::LogError;

fn tmp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_string());
    let tmp = format!(".{name}.{}.tmp", std::process::id());
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.join(tmp),
        _ => PathBuf::from(tmp),
    }
}

/// Runs `body` on a buffered temporary file next to `path` and renames it to `path` only if
/// `body` and the flush succeed; otherwise the temporary file is removed and `path` is left
/// as it was.
pub(crate) fn write_atomically(
    path: &Path,
    body: impl FnOnce(&mut BufWriter<File>) -> Result<(), LogError>,
) -> Result<(), LogError> {
    if path.is_dir() {
        return Err(LogError::Create {
            path: path.to_path_buf(),
            source: std::io::Error::other("the path is a directory; give a file name"),
        });
    }
    let tmp = tmp_sibling(path);
    let file = File::create(&tmp).map_err(|source| LogError::Create {
        path: path.to_path_buf(),
        source,
    })?;
    let mut w = BufWriter::new(file);
    let result = body(&mut w)
        .and_then(|()| {
            w.flush().map_err(|source| LogError::Io {
                path: path.to_path_buf(),
                source,
            })
        })
        .and_then(|()| {
            std::fs::rename(&tmp, path).map_err(|source| LogError::Create {
                path: path.to_path_buf(),
                source,
            })
        });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
