//! Small reliability cases of `rpgc eval` and `rpgc env replay`: a cross-play's
//! runs are told apart, a CSV that cannot be written names its path, and a replay's actions
//! after the episode's end are reported rather than dropped silently.

mod common;
use common::{rpgc_in, text};

use std::path::Path;
use std::process::{Command, Stdio};

/// A temp dir with `sp.rpg` and two tiny matrix runs that share their last name: `a/run`,
/// `b/run`.
fn two_runs() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg");
    std::fs::copy(spec, d.join("sp.rpg")).expect("spec");
    std::fs::write(d.join("tiny.ron"), "(num_envs: 4, hidden: [4])").expect("config");
    for (out, seed) in [("a/run", "0"), ("b/run", "1")] {
        let args = ["train", "sp.rpg", "--config", "tiny.ron", "--updates", "1"];
        let out = rpgc_in(d, &[&args[..], &["--seed", seed, "--out", out, "--quiet"]].concat());
        assert!(out.status.success(), "{}", text(&out));
    }
    dir
}

#[test]
fn eval_tells_runs_apart_and_refuses_one_run_twice() {
    let dir = two_runs();
    let d = dir.path();
    let out = rpgc_in(d, &["eval", "a/run", "a/run", "--envs", "4", "--csv", "twice.csv"]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("a/run") && t.contains("given twice"), "{t}");
    assert!(!d.join("twice.csv").exists());
    let out = rpgc_in(d, &["eval", "a/run", "./a/run/", "--envs", "4", "--csv", "twice.csv"]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));

    let out = rpgc_in(d, &["eval", "a/run", "b/run", "--envs", "4", "--csv", "grid.csv"]);
    assert!(out.status.success(), "{}", text(&out));
    let csv = std::fs::read_to_string(d.join("grid.csv")).expect("csv");
    let runs: std::collections::BTreeSet<&str> =
        csv.lines().skip(1).map(|l| l.split(',').nth(1).expect("row_run")).collect();
    assert_eq!(runs.into_iter().collect::<Vec<_>>(), ["a/run", "b/run"], "{csv}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("a/run/p") && stdout.contains("b/run/p"), "{stdout}");
}

#[test]
fn an_unwritable_csv_is_an_error_naming_its_path() {
    let dir = two_runs();
    let d = dir.path();
    let mut paths = vec!["no/such/dir/x.csv"];
    if cfg!(target_os = "linux") {
        paths.push("/proc/x.csv");
    }
    for csv in paths {
        let out = rpgc_in(d, &["eval", "a/run", "--envs", "4", "--csv", csv]);
        let t = text(&out);
        assert_eq!(out.status.code(), Some(1), "{t}");
        assert!(t.contains(&format!("cannot write `{csv}`:")), "{csv}: {t}");
        // Refused before the evaluation: no grid was printed.
        assert!(!String::from_utf8_lossy(&out.stdout).contains("a/run"), "{csv}: {t}");
    }
}

#[test]
fn replay_reports_actions_after_the_done_naming_the_step() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    // A matrix episode is one step; the next two joint actions are never played.
    let script = r#"{"env": "matrix:demo", "actions": [[0, 0], [1, 1], [2, 0]]}"#;
    std::fs::write(d.join("late.json"), script).expect("script");
    let out = rpgc_in(d, &["env", "replay", "late.json"]);
    assert!(out.status.success(), "{}", text(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("warning: late.json"), "{stderr}");
    assert!(stderr.contains("at step 1") && stderr.contains("2 actions after it, from step 2"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 2, "stdout stays the JSON lines of the played steps");

    std::fs::write(d.join("whole.json"), r#"{"env": "matrix:demo", "actions": [[0, 0]]}"#)
        .expect("script");
    let out = rpgc_in(d, &["env", "replay", "whole.json"]);
    assert!(out.status.success() && out.stderr.is_empty(), "{}", text(&out));
}

#[cfg(unix)]
#[test]
fn a_study_file_that_is_a_device_is_refused_by_name() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut child = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .current_dir(dir.path())
        .args(["study", "status", "/dev/zero"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run rpgc");
    // It used to read /dev/zero until memory ran out.
    let start = std::time::Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > std::time::Duration::from_secs(30) {
            let _ = child.kill();
            panic!("`rpgc study status /dev/zero` did not finish in 30 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(t.contains("/dev/zero") && t.contains("not a regular file"), "{t}");
}

/// A stdout that cannot be written (a full disk) is an error naming the cause, exit 1, for a
/// command's output and for `--help` alike: never a panic, never a silent success.
#[test]
fn an_unwritable_stdout_is_an_error_not_a_panic() {
    let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("skipped: no /dev/full here");
        return;
    };
    for args in [&["env", "list"][..], &["--help"], &["check", "--help"]] {
        let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
            .args(args)
            .stdout(Stdio::from(full.try_clone().expect("dup /dev/full")))
            .output()
            .expect("rpgc runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains("cannot write to standard output"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

/// A memory limit that is no finite positive number is a bad command line (exit 2): NaN or
/// infinity would switch the guard off and let `--envs` allocate without bound.
#[test]
fn eval_refuses_a_memory_limit_that_would_disable_its_guard() {
    let dir = two_runs();
    for limit in ["NaN", "inf", "-1", "0"] {
        let limit_flag = format!("--max-memory-gib={limit}");
        let args = ["eval", "a/run", "--envs", "4000000000", &limit_flag];
        let out = rpgc_in(dir.path(), &args);
        let t = text(&out);
        assert_eq!(out.status.code(), Some(2), "{limit}: {t}");
        assert!(t.contains("finite positive"), "{limit}: {t}");
    }
}
