//! Writing output files without destroying data, shared by every crate that writes files
//! (`logio` for logs and trajectories, `enm` for model files, the `enmbench` CLI through
//! `logio::fsutil`). The rules:
//!
//! - **Directories** are refused: give a file name.
//! - **A new path or an existing regular file** is written to a temporary sibling
//!   `.NAME.PID.tmp` in the same directory, synced, and renamed over the target only when
//!   complete. Until then an existing target keeps its old content; a read-only target (no
//!   write permission bit) is refused rather than replaced.
//! - **A symbolic link** is followed to its final target (the whole chain); the temporary file
//!   is written next to that target and renamed onto it, so the link survives and shows the
//!   new content. A dangling link creates its target.
//! - **Anything else that exists** (a character device such as `/dev/null`, a FIFO) is written
//!   directly: nothing is renamed, and write errors (e.g. `ENOSPC` from `/dev/full`) are
//!   returned.
//! - **Temporary files are never left behind** by this process: every temporary file is
//!   registered while it is written ([`create_temp`]), a failure removes it, and
//!   [`abandon_live_temps`] (for a SIGINT/SIGTERM handler) removes all that are live. Files of
//!   the same pattern left by processes that no longer run (a `kill -9`, a power cut) are
//!   found and removed by [`remove_stale_temps`].
//!
//! [`destination`] applies the first four rules to a path; [`write_bytes`] writes a whole file
//! by them.

mod destination;
mod names;
mod registry;
mod stale;

pub use destination::{Destination, OutputNaming, destination, write_bytes};
pub use names::{
    TEMP_SUFFIX, entry_names, final_target, parent_dir, sibling, temp_name, temp_name_pid,
};
pub use registry::{
    abandon_live_temps, commit_temp, create_temp, create_temp_dir, discard_temp, live_temps,
    probe_writable_dir, remove_temp, rename_temp, rename_temp_dir,
};
pub use stale::{StaleTemp, remove_stale_temps};
