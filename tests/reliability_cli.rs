//! Small reliability cases of `rpgc eval`, `rpgc env replay`, `rpgc train` and a study's
//! run files: a cross-play's runs are told apart, a CSV that cannot be written names its
//! path, a replay's actions after the episode's end are reported rather than dropped
//! silently and its errors name the script; a damaged `summary.json` or `metrics.jsonl` of a
//! finished study run is named as unreadable (never "cannot write") and repaired or refused;
//! a RON file nested too deeply, an `--out` that is a file or a dangling link, and a game
//! path relative to another folder each get a message that says what to do.

mod common;
use common::{flat, rpgc, rpgc_in, spec, text};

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

/// A one-run self-play study on `matrix:demo` (3 updates), run into `OUT`; returns the study
/// file and `OUT`.
fn finished_study(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let file = dir.join("s.ron");
    let body = format!(
        r#"Study(title: "s", env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: 3, episodes: 8, config: {{"num_envs": 8, "hidden": [8]}})}},
    runs: [Group(name: "sp", spec: "{}", seeds: [0])],
    evaluations: [Population(name: "pop", groups: ["sp"])],
    tables: [Training(title: "t", rows: [("sp", Series(group: "p|p (inner)"))]), Population(title: "pop", eval: "pop")])"#,
        spec("sp")
    );
    std::fs::write(&file, body).unwrap();
    let out = dir.join("out");
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--quiet", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    (file, out)
}

fn study_cmd(cmd: &str, file: &Path, out: &Path) -> std::process::Output {
    let mut args = vec!["study", cmd, file.to_str().unwrap(), "--out", out.to_str().unwrap()];
    if cmd == "run" {
        args.push("--quiet");
    }
    rpgc(&args)
}

/// A finished run whose `summary.json` is gone or cut short is not done: `status` says it
/// resumes, `report` asks for `study run`, and `study run` writes the summary again (a
/// resume of the finished run, no training), after which the report is the one before.
#[test]
fn a_lost_or_cut_summary_is_written_again_by_study_run() {
    let dir = tempfile::tempdir().unwrap();
    let (file, out) = finished_study(dir.path());
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let summary = out.join("runs/sp-s0/summary.json");
    let whole = std::fs::read_to_string(&summary).unwrap();
    for damage in ["remove", "cut"] {
        if damage == "remove" {
            std::fs::remove_file(&summary).unwrap();
        } else {
            std::fs::write(&summary, &whole[..whole.len() / 2]).unwrap();
        }
        let o = rpgc(&["study", "status", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert!(o.status.success(), "{damage}: {}", text(&o));
        assert!(text(&o).contains("partial (will resume)"), "{damage}: {}", text(&o));
        let o = study_cmd("report", &file, &out);
        assert_eq!(o.status.code(), Some(1), "{damage}: {}", text(&o));
        assert!(!text(&o).contains("cannot write"), "{damage}: {}", text(&o));
        assert!(flat(&o).contains("rpgc study run"), "{damage}: {}", text(&o));
        let o = study_cmd("run", &file, &out);
        assert!(o.status.success(), "{damage}: {}", text(&o));
        assert_eq!(std::fs::read_to_string(&summary).unwrap(), whole, "{damage}");
        assert_eq!(std::fs::read_to_string(out.join("report.md")).unwrap(), report, "{damage}");
    }
}

/// Garbage appended to `metrics.jsonl` is a line that cannot be read, named by its number;
/// an emptied file is refused, not reported as a run without curves.
#[test]
fn a_damaged_metrics_file_is_named_by_line_and_an_emptied_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (file, out) = finished_study(dir.path());
    let metrics = out.join("runs/sp-s0/metrics.jsonl");
    let whole = std::fs::read(&metrics).unwrap();
    let mut garbage = whole.clone();
    garbage.extend_from_slice(b"\xff\xfe garbage\n");
    std::fs::write(&metrics, &garbage).unwrap();
    let o = study_cmd("report", &file, &out);
    let t = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("metrics.jsonl") && t.contains("cannot read line 4"), "{t}");
    assert!(!t.contains("cannot write"), "{t}");
    std::fs::write(&metrics, b"").unwrap();
    let o = study_cmd("report", &file, &out);
    let t = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("metrics.jsonl") && t.contains("0 of the run's 3 updates"), "{t}");
    std::fs::write(&metrics, &whole).unwrap();
    let o = study_cmd("report", &file, &out);
    assert!(o.status.success(), "{}", text(&o));
}

/// A file nested too deeply says so, without the RON library's advice to programmers.
#[test]
fn deep_nesting_in_a_study_file_is_said_plainly() {
    let dir = tempfile::tempdir().unwrap();
    let deep = format!("{}8{}", "[".repeat(300), "]".repeat(300));
    let body = format!(
        r#"Study(title: "s", env: "matrix:demo", budgets: {{"smoke": Budget(updates: 1, config: {{"hidden": {deep}}})}},
    runs: [Group(name: "sp", spec: "{}", seeds: [0])])"#,
        spec("sp")
    );
    let file = dir.path().join("deep.ron");
    std::fs::write(&file, body).unwrap();
    let o = rpgc(&["study", "status", file.to_str().unwrap()]);
    let t = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("deep.ron") && t.contains("nested too deeply"), "{t}");
    assert!(!t.contains("serde_stacker") && !t.contains("recursion_limit"), "{t}");
    // A --config file too.
    std::fs::write(dir.path().join("deep_config.ron"), format!("(env_options: {{\"x\": {deep}}})"))
        .unwrap();
    let o =
        rpgc_in(dir.path(), &["train", &spec("sp"), "--config", "deep_config.ron", "--dry-run"]);
    let t = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(!t.contains("serde_stacker") && !t.contains("recursion_limit"), "{t}");
}

/// Every error of a replay script names the script.
#[test]
fn replay_errors_name_the_script() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (name, script, says) in [
        (
            "unknown.json",
            r#"{"env": "matrix:nope", "actions": [[0, 0]]}"#,
            "unknown environment `matrix:nope`",
        ),
        (
            "range.json",
            r#"{"env": "matrix:demo", "actions": [[7, 0]]}"#,
            "action 7 of seat 0 is out of range",
        ),
        ("illegal.json", r#"{"env": "matrix:demo", "actions": [[0, 2]]}"#, "illegal"),
    ] {
        std::fs::write(d.join(name), script).unwrap();
        let o = rpgc_in(d, &["env", "replay", name]);
        let t = flat(&o);
        assert_eq!(o.status.code(), Some(1), "{name}: {t}");
        assert!(t.contains(name) && t.contains(says), "{name}: {t}");
    }
}

/// `train --out` that is a file, or a link to nothing, is refused saying so; nothing is
/// moved or made, with `--force` too.
#[cfg(unix)]
#[test]
fn an_out_that_is_a_file_or_a_dangling_link_is_refused_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("file"), "mine").unwrap();
    std::os::unix::fs::symlink(d.join("nowhere"), d.join("dangling")).unwrap();
    for (out, says) in [("file", "is a file, not a run dir"), ("dangling", "which does not exist")]
    {
        for force in [false, true] {
            let mut args = vec![
                "train",
                "sp.rpg",
                "--env",
                "matrix:demo",
                "--updates",
                "1",
                "--out",
                out,
                "--quiet",
            ];
            if force {
                args.push("--force");
            }
            std::fs::copy(
                Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg"),
                d.join("sp.rpg"),
            )
            .unwrap();
            let o = rpgc_in(d, &args);
            let t = flat(&o);
            assert_eq!(o.status.code(), Some(1), "{out} {force}: {t}");
            assert!(t.contains(says) && !t.contains("not empty"), "{out} {force}: {t}");
        }
    }
    assert_eq!(std::fs::read_to_string(d.join("file")).unwrap(), "mine");
    assert!(!d.join("nowhere").exists());
    let left: Vec<_> = std::fs::read_dir(d).unwrap().flatten().map(|e| e.file_name()).collect();
    assert_eq!(left.len(), 3, "nothing moved aside or made: {left:?}");
}

/// A run on a relative game path, evaluated from another folder, is refused saying that the
/// path is relative to the folder it was trained from, not that the game changed.
#[test]
fn eval_from_another_folder_of_a_relative_game_says_where_to_run_it() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    std::fs::create_dir_all(a.join("elsewhere")).unwrap();
    std::fs::write(a.join("game.ron"), "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    let o = rpgc_in(
        &a,
        &[
            "train",
            &spec("sp"),
            "--env",
            "matrix:game.ron",
            "--updates",
            "1",
            "--out",
            "r",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let o = rpgc_in(&a, &["eval", "r"]);
    assert!(o.status.success(), "from its own folder: {}", text(&o));
    // From a folder without the file, and from one whose `game.ron` is another game.
    std::fs::write(a.join("elsewhere/game.ron"), "(common: [[0.0, 1.0], [1.0, 0.0]])").unwrap();
    for (from, run) in [(dir.path().to_path_buf(), "a/r"), (a.join("elsewhere"), "../r")] {
        let o = rpgc_in(&from, &["eval", run]);
        let t = flat(&o);
        assert_eq!(o.status.code(), Some(1), "{t}");
        assert!(
            t.contains("relative to the folder") && t.contains("run this command there"),
            "{t}"
        );
    }
}
