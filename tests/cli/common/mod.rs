//! Helpers shared by the command-line tests. Each test file is its own crate and uses only
//! some of them, hence `allow(dead_code)`.
#![allow(dead_code)]

use serde_json::Value;
use std::path::Path;
use std::process::{Command, Output};

/// Runs the `enmbench` binary with `args` (no extra environment) and waits for it.
pub fn enmbench(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(args)
        .output()
        .expect("run enmbench")
}

/// The command's stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Status, stdout and stderr of a command, for a failed assertion.
pub fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Parses the JSON file at `p`, naming it if it cannot be read.
pub fn read_json(p: &Path) -> Value {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).unwrap()
}

/// Fails unless the command exited with the error code (1), not a panic,
/// and said `needle`.
pub fn assert_refused(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(1), "stderr: {e}");
    assert!(e.contains("error:") && !e.contains("panicked"), "{e}");
    assert!(e.contains(needle), "expected '{needle}' in: {e}");
}

/// The arguments of `simulate` for `duration` seconds (as typed on the command line) in
/// `box_room` into `out`.
pub fn simulate_box_room_args<'a>(out: &'a Path, duration: &'a str) -> Vec<&'a str> {
    vec![
        "simulate",
        "--world",
        "box_room",
        "--duration",
        duration,
        "--out",
        s(out),
    ]
}

/// Simulates `duration` seconds in `box_room` into `out`, with `extra` arguments; fails
/// unless it succeeds.
pub fn simulate_box_room(out: &Path, duration: &str, extra: &[&str]) {
    let mut args = simulate_box_room_args(out, duration);
    args.extend_from_slice(extra);
    let o = enmbench(&args);
    assert!(o.status.success(), "stderr: {}", stderr(&o));
}

/// `export --format tum` of `input` into `out`.
pub fn export_tum(input: &Path, out: &Path) -> Output {
    enmbench(&[
        "export",
        "--input",
        s(input),
        "--format",
        "tum",
        "--out",
        s(out),
    ])
}

/// The arguments of a fast `localize` over `input` with the exact map of `box_room` (no
/// model needed), then `extra`.
pub fn exact_localize_args<'a>(input: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut v = vec![
        "localize",
        "--input",
        s(input),
        "--observation",
        "exact",
        "--world",
        "box_room",
        "--particles",
        "500",
        "--tracking-particles",
        "100",
    ];
    v.extend_from_slice(extra);
    v
}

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

/// Whether `python3` can import `modules` (comma-separated). Without them a
/// test is skipped, except under CI (`CI` set), where `.ci/run` installs
/// them: there a missing module fails the test.
pub fn python_with(modules: &str) -> bool {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !ok {
        if std::env::var_os("CI").is_some() {
            panic!("CI is set but `python3 -c 'import {modules}'` fails");
        }
        eprintln!("SKIPPED: python3 with {modules} not available");
    }
    ok
}

/// Runs the Python `script` with `args` and returns its stdout; a failure
/// fails the test.
pub fn python(script: &str, args: &[&str]) -> String {
    let o = Command::new("python3")
        .arg("-c")
        .arg(script)
        .args(args)
        .output()
        .unwrap();
    assert!(o.status.success(), "python failed:\n{}", text(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}
