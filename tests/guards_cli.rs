//! Inputs that used to exhaust the machine or block forever get a clean error (exit 1)
//! before anything is allocated or written: huge networks, lookaheads and eval batches (the
//! `max_memory_gib` guard), devices and FIFOs as input files, degenerate configs, `play`
//! episodes past a disk estimate (and zero of them). A closed stdout ends every printing
//! command quietly; a resume already past `--updates` says so.

mod common;
use common::{rpgc_within, status};

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

/// How long a refusal may take: these commands must fail fast, never hang.
const LIMIT: Duration = Duration::from_secs(60);

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for spec in ["ad_rpg", "sp"] {
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{spec}.rpg"));
        std::fs::copy(from, dir.path().join(format!("{spec}.rpg"))).expect("spec");
    }
    dir
}

fn assert_clean_failure(code: i32, text: &str, needles: &[&str], args: &[&str]) {
    assert_eq!(code, 1, "{args:?}: {text}");
    assert!(!text.contains("panicked") && !text.contains("memory allocation"), "{args:?}: {text}");
    for needle in needles {
        assert!(text.contains(needle), "{args:?} should mention `{needle}`: {text}");
    }
}

#[test]
fn sizes_that_scale_with_user_input_are_refused_before_allocating() {
    let dir = setup();
    let d = dir.path();
    std::fs::write(d.join("wide.ron"), "(hidden: [100000, 100000])").unwrap();
    let cases: [(&[&str], &[&str]); 3] = [
        (
            &["train", "ad_rpg.rpg", "--config", "wide.ron", "--out", "x"],
            &["max_memory_gib", "hidden"],
        ),
        (
            &["train", "ad_rpg.rpg", "--lookahead", "1000000", "--out", "x"],
            &["max_memory_gib", "lookahead"],
        ),
        (
            &["train", "sp.rpg", "--env", "hanabi", "--config", "wide.ron", "--out", "x"],
            &["max_memory_gib"],
        ),
    ];
    for (args, needles) in cases {
        let (code, text) = status(&rpgc_within(d, LIMIT, args));
        assert_clean_failure(code, &text, needles, args);
        assert!(!d.join("x").exists(), "{args:?} created the run dir");
    }
}

#[test]
fn eval_refuses_a_batch_that_does_not_fit() {
    let dir = setup();
    let d = dir.path();
    let (code, text) = status(&rpgc_within(
        d,
        LIMIT,
        &["train", "sp.rpg", "--env", "storm", "--updates", "1", "--out", "r", "--quiet"],
    ));
    assert_eq!(code, 0, "{text}");
    let args = ["eval", "r", "--envs", "1000000000"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &args));
    assert_clean_failure(code, &text, &["max_memory_gib", "--envs"], &args);
    assert!(!d.join("r/crossplay.csv").exists());
}

#[cfg(unix)]
#[test]
fn devices_and_fifos_are_refused_by_name_without_blocking() {
    let dir = setup();
    let d = dir.path();
    let mut cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["check", "/dev/zero"], "/dev/zero"),
        (vec!["train", "/dev/urandom", "--out", "x"], "/dev/urandom"),
        (vec!["train", "sp.rpg", "--config", "/dev/zero", "--out", "x"], "/dev/zero"),
        (vec!["env", "replay", "/dev/urandom"], "/dev/urandom"),
    ];
    let fifos = ["pipe", "game.ron"]
        .iter()
        .all(|f| Command::new("mkfifo").arg(d.join(f)).status().is_ok_and(|s| s.success()));
    if fifos {
        cases.push((vec!["check", "pipe"], "pipe"));
        cases.push((vec!["train", "sp.rpg", "--config", "pipe", "--out", "x"], "pipe"));
        cases.push((vec!["train", "sp.rpg", "--env", "matrix:game.ron", "--out", "x"], "game.ron"));
        cases.push((vec!["env", "replay", "pipe"], "pipe"));
    }
    for (args, path) in &cases {
        let (code, text) = status(&rpgc_within(d, LIMIT, args));
        assert_clean_failure(code, &text, &[path, "not a regular file"], args);
        assert!(!d.join("x").exists(), "{args:?} created the run dir");
    }
}

#[test]
fn degenerate_configs_are_refused() {
    let dir = setup();
    let d = dir.path();
    let args = ["train", "ad_rpg.rpg", "--lookahead", "0", "--out", "x"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &args));
    assert_clean_failure(code, &text, &["lookahead 0", "manipulators"], &args);
    let args = ["train", "sp.rpg", "--load", "p=a", "--load", "p=b", "--out", "x"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &args));
    assert_clean_failure(code, &text, &["--load p", "twice"], &args);
    assert!(!d.join("x").exists());
    // One `--set` parser everywhere: a non-finite value is a bad command line.
    for cmd in ["train", "check", "compile"] {
        let (code, text) = status(&rpgc_within(d, LIMIT, &[cmd, "ad_rpg.rpg", "--set", "eps=inf"]));
        assert_eq!(code, 2, "{cmd}: {text}");
        assert!(text.contains("finite"), "{cmd}: {text}");
    }
    let (code, text) = status(&rpgc_within(d, LIMIT, &["bench", "train", "--set", "n=nan"]));
    assert_eq!(code, 2, "{text}");
}

/// Runs rpgc in `dir` with stdout a pipe whose reading end is already closed (`| head -0`):
/// its first print meets a broken pipe. Returns how it ended and its stderr.
fn rpgc_into_closed_pipe(dir: &Path, args: &[&str]) -> (std::process::ExitStatus, String) {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .current_dir(dir)
        .args(args)
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run rpgc");
    (out.status, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// A closed stdout ends rpgc as it ends other Unix tools (killed by SIGPIPE, or exit 0), with
/// no panic and no "failed printing to stdout".
#[test]
fn a_closed_pipe_ends_every_printing_command_quietly() {
    use std::os::unix::process::ExitStatusExt as _;
    let dir = setup();
    let d = dir.path();
    std::fs::write(d.join("tiny.ron"), "(num_envs: 4, hidden: [4])").unwrap();
    let train = ["train", "sp.rpg", "--config", "tiny.ron", "--updates", "1", "--quiet"];
    for run in ["a", "b"] {
        let (code, text) = status(&rpgc_within(d, LIMIT, &[&train[..], &["--out", run]].concat()));
        assert_eq!(code, 0, "{text}");
    }
    let sp = d.join("sp.rpg");
    std::fs::write(
        d.join("s.ron"),
        format!(
            r#"Study(title: "t", env: "matrix:demo", budgets: {{"smoke": Budget(updates: 1, episodes: 4, config: {{"num_envs": 4, "hidden": [4]}})}}, runs: [Group(name: "g", spec: "{}", seeds: [0])])"#,
            sp.display()
        ),
    )
    .unwrap();
    let commands: [&[&str]; 5] = [
        &["env", "list"],
        &["env", "show", "storm"],
        &["eval", "a", "b", "--envs", "4", "--csv", "x.csv"],
        &[&train[..], &["--out", "c"]].concat(),
        &["study", "run", "s.ron", "--out", "st", "--quiet"],
    ];
    for args in commands {
        let (status, stderr) = rpgc_into_closed_pipe(d, args);
        let quiet = status.success() || status.signal() == Some(13);
        assert!(quiet, "{args:?}: {status:?}: {stderr}");
        assert!(
            !stderr.contains("panicked") && !stderr.contains("failed printing"),
            "{args:?}: {stderr}"
        );
    }
}

#[test]
fn play_episodes_are_bounded_by_a_disk_estimate_and_zero_is_refused() {
    let dir = setup();
    let d = dir.path();
    std::fs::write(d.join("tiny.ron"), "(num_envs: 2, rollout_len: 4, hidden: [4])").unwrap();
    let (code, text) = status(&rpgc_within(
        d,
        LIMIT,
        &[
            "train",
            "sp.rpg",
            "--env",
            "storm",
            "--config",
            "tiny.ron",
            "--updates",
            "1",
            "--out",
            "r",
            "--quiet",
        ],
    ));
    assert_eq!(code, 0, "{text}");
    let (code, text) =
        status(&rpgc_within(d, LIMIT, &["play", "r", "--episodes", "0", "--out", "e"]));
    assert_eq!(code, 2, "a bad command line: {text}");
    assert!(!d.join("e").exists());
    let args = ["play", "r", "--episodes", "100000000", "--gif", "--out", "e"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &args));
    assert_clean_failure(code, &text, &["--max-disk-gib", "GiB"], &args);
    assert!(!d.join("e").exists(), "the first episode's files are removed with the folder");
    let (code, text) =
        status(&rpgc_within(d, LIMIT, &["play", "r", "--episodes", "2", "--out", "e"]));
    assert_eq!(code, 0, "{text}");
    assert!(d.join("e/episode-1.steps.json").is_file());
}

#[test]
fn a_resume_past_the_asked_updates_says_nothing_was_trained() {
    let dir = setup();
    let d = dir.path();
    std::fs::write(d.join("tiny.ron"), "(num_envs: 4, hidden: [4])").unwrap();
    let base = ["train", "sp.rpg", "--config", "tiny.ron", "--out", "r", "--quiet"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &[&base[..], &["--updates", "4"]].concat()));
    assert_eq!(code, 0, "{text}");
    let (code, text) =
        status(&rpgc_within(d, LIMIT, &[&base[..], &["--updates", "2", "--resume"]].concat()));
    assert_eq!(code, 0, "{text}");
    assert!(text.contains("already at update 4, past --updates 2"), "{text}");
}

/// Updates past the documented bound (`rpgc::train::config::MAX_UPDATES`) would train without
/// end: `--updates` is a bad command line (exit 2), a config file's `updates` bad input (exit 1).
#[test]
fn updates_past_the_bound_are_refused() {
    let dir = setup();
    let d = dir.path();
    for updates in ["4294967296", "100000001", "18446744073709551615"] {
        let args = ["train", "sp.rpg", "--updates", updates, "--out", "x"];
        let (code, text) = status(&rpgc_within(d, LIMIT, &args));
        assert_eq!(code, 2, "{args:?}: {text}");
        assert!(text.contains("--updates") && text.contains("at most 100000000"), "{text}");
    }
    std::fs::write(d.join("long.ron"), "(updates: 200000000)").unwrap();
    let args = ["train", "sp.rpg", "--config", "long.ron", "--out", "x"];
    let (code, text) = status(&rpgc_within(d, LIMIT, &args));
    assert_clean_failure(code, &text, &["updates", "at most 100000000"], &args);
    assert!(!d.join("x").exists());
}
