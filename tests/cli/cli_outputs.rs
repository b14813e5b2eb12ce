//! Writes never destroy data: outputs that are inputs are refused, devices,
//! FIFOs and symbolic links are written through, output directories are
//! checked before the work, several outputs appear together or not at all,
//! and no temporary file outlives a run (errors, SIGINT/SIGTERM, or a kill
//! that the next run cleans up).

use std::os::unix::fs::FileTypeExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common;
use common::{
    assert_refused, enmbench, exact_localize_args, export_tum, s, simulate_box_room,
    simulate_box_room_args, stderr,
};

/// Fails unless the command line itself was refused (exit 2, as for any bad argument) with
/// `needle` in the message.
fn assert_usage_error(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "stderr: {e}");
    assert!(e.contains(needle), "expected '{needle}' in: {e}");
}

/// Simulates `duration` seconds of `box_room` into `dir/name` (see [`simulate_box_room`]).
fn simulate(dir: &Path, name: &str, duration: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    simulate_box_room(&out, duration, extra);
    out
}

/// Files whose name ends in `.tmp` under `dir`.
fn temp_files(dir: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().ends_with(".tmp"))
        .collect()
}

fn mkfifo(path: &Path) {
    let st = Command::new("mkfifo").arg(path).status().expect("mkfifo");
    assert!(st.success());
}

#[test]
fn an_output_that_is_an_input_by_any_name_is_refused_and_the_input_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "ok.mcap", "3", &[]);
    let before = std::fs::read(&bag).unwrap();
    let link = dir.path().join("link.mcap");
    std::os::unix::fs::symlink("ok.mcap", &link).unwrap();
    let hard = dir.path().join("hard.mcap");
    std::fs::hard_link(&bag, &hard).unwrap();
    let dotted = dir.path().join(".").join("ok.mcap");
    for out in [&bag, &dotted, &link, &hard] {
        let o = enmbench(&[
            "train",
            "--input",
            s(&bag),
            "--out",
            s(out),
            "--iterations",
            "50",
        ]);
        assert_refused(&o, "same file as the input");
        let o = export_tum(&bag, out);
        assert_refused(&o, "same file as the input");
        let o = enmbench(&exact_localize_args(&bag, &["--trajectory", s(out)]));
        assert_refused(&o, "same file as the input");
        let o = enmbench(&exact_localize_args(&bag, &["--out", s(out)]));
        assert_refused(&o, "same file as the input");
    }
    assert_eq!(std::fs::read(&bag).unwrap(), before, "the input is intact");
    assert!(temp_files(dir.path()).is_empty());
}

#[test]
fn a_fifo_output_is_written_through_and_stays_a_fifo() {
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "ok.mcap", "2", &[]);
    let fifo = dir.path().join("pipe");
    mkfifo(&fifo);
    for kind in ["tum", "mcap"] {
        let f = fifo.clone();
        let reader = std::thread::spawn(move || std::fs::read(f).unwrap());
        let o = if kind == "tum" {
            export_tum(&bag, &fifo)
        } else {
            enmbench(&simulate_box_room_args(&fifo, "2"))
        };
        assert!(o.status.success(), "{kind}: {}", stderr(&o));
        let ft = std::fs::symlink_metadata(&fifo).unwrap().file_type();
        assert!(
            ft.is_fifo(),
            "{kind}: the FIFO was replaced by another file"
        );
        let got = reader.join().unwrap();
        if kind == "tum" {
            let text = String::from_utf8(got).unwrap();
            assert!(text.lines().count() > 10, "{text}");
        } else {
            // A complete MCAP streamed without seeking: readable from a copy.
            let copy = dir.path().join("copy.mcap");
            std::fs::write(&copy, &got).unwrap();
            let r = logio::BagReader::open(&copy).unwrap();
            assert!(r.topic("/scan").is_some());
        }
    }
    assert!(!dir.path().join("pipe.summary.json").exists());
    assert!(temp_files(dir.path()).is_empty());
}

#[test]
fn a_full_device_gives_a_clear_error_and_stays_a_device() {
    if !std::fs::metadata("/dev/full").is_ok_and(|m| m.file_type().is_char_device()) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Through a link: a build that renamed over the output would replace the
    // link in the temporary directory, never the machine's /dev/full.
    let full = dir.path().join("full");
    std::os::unix::fs::symlink("/dev/full", &full).unwrap();
    let o = enmbench(&simulate_box_room_args(&full, "2"));
    assert_refused(&o, "No space left on device");
    assert!(stderr(&o).contains(s(&full)), "{}", stderr(&o));
    let ft = std::fs::symlink_metadata(&full).unwrap().file_type();
    assert!(ft.is_symlink(), "the link survives");
    assert!(
        std::fs::metadata("/dev/full")
            .unwrap()
            .file_type()
            .is_char_device()
    );
    assert!(temp_files(dir.path()).is_empty());
}

#[test]
fn a_symlinked_output_keeps_its_link_and_updates_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    std::fs::write(data.join("run.mcap"), "old").unwrap();
    let link = dir.path().join("latest.mcap");
    std::os::unix::fs::symlink("data/run.mcap", &link).unwrap();
    simulate(dir.path(), "latest.mcap", "2", &[]);
    assert!(
        std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink()
    );
    let r = logio::BagReader::open(data.join("run.mcap")).unwrap();
    assert!(r.topic("/scan").is_some(), "the target holds the new bag");
    assert!(temp_files(dir.path()).is_empty() && temp_files(&data).is_empty());
}

/// Runs enmbench, killing it after `limit`; `None` if it had to be killed.
fn run_with_limit(args: &[&str], limit: Duration) -> Option<Output> {
    let mut child = Command::new(env!("CARGO_BIN_EXE_enmbench"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while start.elapsed() < limit {
        if child.try_wait().unwrap().is_some() {
            return Some(child.wait_with_output().unwrap());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

#[test]
fn output_paths_are_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "ok.mcap", "3", &[]);
    let nodir = dir.path().join("nodir");
    // A long training must not start when its output cannot be written.
    let o = run_with_limit(
        &[
            "train",
            "--input",
            s(&bag),
            "--out",
            s(&nodir.join("m.safetensors")),
            "--iterations",
            "100000",
        ],
        Duration::from_secs(20),
    )
    .expect("train ran instead of refusing its output path");
    assert_refused(&o, "does not exist");
    assert!(stderr(&o).contains("nodir"), "{}", stderr(&o));
    // A bad --trajectory fails first and leaves no --out bag behind.
    let out = dir.path().join("loc.mcap");
    let o = enmbench(&exact_localize_args(
        &bag,
        &["--out", s(&out), "--trajectory", s(&nodir.join("t.tum"))],
    ));
    assert_refused(&o, "nodir");
    assert!(!out.exists());
    // A parent that is a file.
    let o = export_tum(&bag, &bag.join("t.tum"));
    assert_refused(&o, "not a directory");
    assert!(temp_files(dir.path()).is_empty());
}

#[test]
fn when_one_output_fails_at_the_end_none_of_the_others_is_left() {
    if !std::fs::metadata("/dev/full").is_ok_and(|m| m.file_type().is_char_device()) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "ok.mcap", "3", &[]);
    let full = dir.path().join("full.tum");
    std::os::unix::fs::symlink("/dev/full", &full).unwrap();
    let out = dir.path().join("loc.mcap");
    let o = enmbench(&exact_localize_args(
        &bag,
        &["--out", s(&out), "--trajectory", s(&full)],
    ));
    assert_refused(&o, "No space left on device");
    assert!(!out.exists(), "the bag of the failed run was left behind");
    assert!(!dir.path().join("loc.summary.json").exists());
    assert!(temp_files(dir.path()).is_empty());
}

/// Waits until `dir` holds a temporary file (the run is writing).
fn wait_for_temp(dir: &Path, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if !temp_files(dir).is_empty() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

#[test]
fn an_interrupted_run_removes_its_temporary_file_and_exits_with_the_signal_code() {
    for (signal, code) in [("INT", 130), ("TERM", 143)] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("long.mcap");
        let child = Command::new(env!("CARGO_BIN_EXE_enmbench"))
            .args([
                "simulate",
                "--world",
                "inhouse",
                "--duration",
                "3000",
                "--out",
                s(&out),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        assert!(
            wait_for_temp(dir.path(), Duration::from_secs(20)),
            "no temporary file appeared"
        );
        let st = Command::new("kill")
            .args([format!("-{signal}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(st.success());
        let o = child.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(code), "SIG{signal}: {}", stderr(&o));
        assert!(stderr(&o).contains("interrupted"), "{}", stderr(&o));
        assert!(temp_files(dir.path()).is_empty(), "SIG{signal}");
        assert!(!out.exists());
    }
}

#[test]
fn stale_temporary_files_of_dead_runs_are_removed_by_the_next_run() {
    let dir = tempfile::tempdir().unwrap();
    // Above Linux's largest possible process id (2^22): never running.
    let stale = dir.path().join(".run.mcap.4194305.tmp");
    std::fs::write(&stale, vec![0u8; 1000]).unwrap();
    let keep = dir.path().join("notes.tmp");
    std::fs::write(&keep, "mine").unwrap();
    let out = dir.path().join("other.mcap");
    let o = enmbench(&simulate_box_room_args(&out, "1"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stale.exists(), "the stale temporary file is still there");
    assert!(
        stderr(&o).contains(".run.mcap.4194305.tmp"),
        "{}",
        stderr(&o)
    );
    assert!(keep.exists(), "files not of our pattern are kept");
}

#[test]
fn localize_rejects_a_beam_count_of_zero_or_above_the_scan() {
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "ok.mcap", "2", &[]);
    let o = enmbench(&exact_localize_args(&bag, &["--beams", "0"]));
    assert_refused(&o, "--beams must be at least 1");
    let o = enmbench(&exact_localize_args(&bag, &["--beams", "5000"]));
    assert_refused(&o, "1081");
}

#[test]
fn localize_fails_when_no_scan_has_a_valid_beam() {
    let dir = tempfile::tempdir().unwrap();
    let bag = simulate(dir.path(), "blind.mcap", "2", &["--dropout", "1.0"]);
    let traj = dir.path().join("t.tum");
    let o = enmbench(&exact_localize_args(&bag, &["--trajectory", s(&traj)]));
    assert_refused(&o, "no observation update ran");
    assert!(stderr(&o).contains("have no valid beam"), "{}", stderr(&o));
    assert!(!traj.exists());
}

#[test]
fn particle_and_seed_counts_are_bounded_on_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("never-read.mcap");
    std::fs::write(&bag, b"").unwrap();
    let localize = |extra: &[&str]| {
        let mut v = vec!["localize", "--input", s(&bag), "--world", "box_room"];
        v.extend_from_slice(extra);
        enmbench(&v)
    };
    for (flag, value) in [
        ("--particles", "0"),
        ("--particles", "100000000000"),
        ("--tracking-particles", "0"),
        ("--max-particles-out", "0"),
    ] {
        assert_usage_error(
            &localize(&[flag, value]),
            "give a particle count from 1 to 10000000",
        );
    }
    let o = localize(&["--particles", "500", "--tracking-particles", "1000"]);
    assert_refused(&o, "--tracking-particles 1000 is more than --particles 500");
    let o = enmbench(&[
        "demo",
        "--seeds",
        "100000",
        "--out",
        s(&dir.path().join("d")),
    ]);
    assert_usage_error(&o, "give a number of seeds from 1 to 10000");
    assert!(!dir.path().join("d").exists());
}
