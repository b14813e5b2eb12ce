//! Helpers shared by the command-line tests.

use std::process::Command;

/// True if `python3` can import the independent `rosbags` library. Without it a test
/// is skipped with a printed SKIPPED line, except under CI (the `CI` variable set), where
/// `.ci/run` installs it and its absence is a failure.
pub fn rosbags_ready() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import rosbags"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!("CI is set but `python3 -c 'import rosbags'` fails: pip install rosbags");
        }
        eprintln!("SKIPPED: python3 with rosbags not available");
    }
    ok
}
