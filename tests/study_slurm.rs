//! `rpgc study slurm` end to end against a real SLURM: a tiny two-wave study (a self-play
//! victim, then an attack loading it) is written as job arrays, submitted with `--submit`,
//! run by slurmd through `rpgc study run-one`, and reported by the final dependent job.
//!
//! Needs `sbatch` on PATH and a running cluster: `.ci/slurm/install.sh` starts a one-node
//! one on localhost (CI runs it, and sets RPGC_REQUIRE_SLURM=1 so a missing `sbatch` fails
//! there instead of skipping). Elsewhere the test says it was skipped.

mod common;

use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_rpgc");
const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// The whole study (two waves and the report) on the 2-core CI machine takes ~10 s; the rest
/// is slack for a loaded machine.
const TIMEOUT: Duration = Duration::from_secs(300);

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn on_path(tool: &str) -> bool {
    std::env::var_os("PATH")
        .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
}

/// A SLURM controller answers: `sinfo` succeeds (it fails when slurmctld is down or
/// unreachable, as on a machine with SLURM's tools installed but no cluster running).
fn controller_answers() -> bool {
    Command::new("sinfo").arg("-h").output().is_ok_and(|o| o.status.success())
}

fn spec(name: &str) -> String {
    Path::new(ROOT).join("specs").join(format!("{name}.rpg")).display().to_string()
}

/// The smallest study with two waves, an evaluation, a table and a figure.
fn write_study(dir: &Path) -> std::path::PathBuf {
    let file = dir.join("slurm_smoke.ron");
    let text = format!(
        r#"(
    title: "slurm smoke",
    env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: 3, episodes: 16, config: {{"num_envs": 8, "hidden": [8]}})}},
    runs: [
        Group(name: "sp", spec: "{}", seeds: [0, 1]),
        Group(name: "ap_rpg", spec: "{}", seeds: [0, 1], load: {{"victim": ["sp:p"]}}),
    ],
    evaluations: [Within(name: "attack", groups: ["ap_rpg"], row: "victim", col: "adversary")],
    tables: [Attack(title: "attack", evals: ["attack"])],
    figures: [Curves(name: "victims", rows: [("sp", Series(group: "p|p (inner)"))])],
)"#,
        spec("sp"),
        spec("ap_rpg")
    );
    std::fs::write(&file, text).expect("write study");
    file
}

/// `squeue` lists none of `jobs` any more.
fn all_left_queue(jobs: &[&str]) -> bool {
    let o = Command::new("squeue")
        .args(["-h", "-o", "%i %T", "-j", &jobs.join(",")])
        .output()
        .expect("squeue runs");
    // squeue exits non-zero for ids it no longer knows; what it prints is what is left.
    String::from_utf8_lossy(&o.stdout).trim().is_empty()
}

fn slurm_logs(dir: &Path) -> String {
    let mut s = String::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let body = std::fs::read_to_string(e.path()).unwrap_or_default();
        s.push_str(&format!("--- {}\n{body}\n", e.path().display()));
    }
    s
}

#[test]
fn smoke_study_through_slurm() {
    if !on_path("sbatch") {
        assert!(
            std::env::var("RPGC_REQUIRE_SLURM").as_deref() != Ok("1"),
            "RPGC_REQUIRE_SLURM=1 but sbatch is not on PATH (.ci/slurm/install.sh installs it)"
        );
        eprintln!(
            "skipped: sbatch is not on PATH (run .ci/slurm/install.sh as root for a local cluster)"
        );
        return;
    }
    if !controller_answers() {
        assert!(
            std::env::var("RPGC_REQUIRE_SLURM").as_deref() != Ok("1"),
            "RPGC_REQUIRE_SLURM=1 but no SLURM controller answers `sinfo`"
        );
        eprintln!("skipped: sbatch is on PATH but no SLURM controller answers `sinfo`");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_study(tmp.path());
    let out = tmp.path().join("out");
    let o = Command::new(BIN)
        .args(["study", "slurm"])
        .arg(&file)
        .args(["--budget", "smoke", "--cpus-per-task", "1", "--submit", "--out"])
        .arg(&out)
        .current_dir(tmp.path())
        .output()
        .expect("rpgc runs");
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    let jobs_line = stdout.lines().find_map(|l| l.strip_prefix("jobs: ")).expect("jobs line");
    let jobs: Vec<&str> = jobs_line.split_whitespace().collect();
    assert_eq!(jobs.len(), 3, "two waves and the report: {stdout}");

    let start = Instant::now();
    while !all_left_queue(&jobs) {
        let logs = slurm_logs(&out.join("slurm").join("logs"));
        assert!(start.elapsed() < TIMEOUT, "jobs {jobs:?} still queued after {TIMEOUT:?}\n{logs}");
        std::thread::sleep(Duration::from_millis(500));
    }
    let logs = slurm_logs(&out.join("slurm").join("logs"));
    let report = out.join("report.md");
    assert!(report.is_file(), "no report after the jobs left the queue:\n{logs}");
    let md = std::fs::read_to_string(&report).expect("report.md");
    // Below five seeds the report prints each seed's value: both seeds of the attack are there.
    // (The row itself is checked: the report's prose shows the form `s0 0.123, s1 0.456` too.)
    // (The table names no training series, so it has no training column.)
    let row = md.lines().find(|l| l.starts_with("| sp | s0 ")).unwrap_or_default();
    assert!(md.contains("## attack") && row.contains(" s0 ") && row.contains(", s1 "), "{md}");
    let training = common::training_csv(&out);
    assert!(training.lines().count() > 1, "{training}");
    let eval = std::fs::read_to_string(out.join("eval").join("attack.csv")).expect("eval csv");
    assert_eq!(eval.lines().next(), Some(rpgc::eval::CSV_COLUMNS));
    for run in ["ap_rpg-victim-sp-s0", "ap_rpg-victim-sp-s1"] {
        assert!(eval.lines().any(|l| l.split(',').nth(1) == Some(run)), "{run} evaluated: {eval}");
    }
    // Every run ran through SLURM's array tasks: the manifest's runs are all done.
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("slurm/manifest.json")).unwrap())
            .unwrap();
    for wave in manifest["waves"].as_array().unwrap() {
        for task in wave["tasks"].as_array().unwrap() {
            let dir = Path::new(task["dir"].as_str().unwrap());
            assert!(dir.join("study-done.json").is_file(), "{} not done\n{logs}", task["run"]);
        }
    }
    assert!(
        logs.contains("run sp-s0 done") && logs.contains("run ap_rpg-victim-sp-s1 done"),
        "{logs}"
    );
}

/// Without SLURM: the manifest's commands, run in its order (waves, then the report), are the
/// whole study: `run-one` runs one run and marks it done, refuses a run whose source is not
/// done, and skips a done one.
#[test]
fn manifest_commands_run_the_study_without_slurm() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_study(tmp.path());
    let out = tmp.path().join("out");
    let o = Command::new(BIN)
        .args(["study", "slurm"])
        .arg(&file)
        .args(["--rpgc", BIN, "--out"])
        .arg(&out)
        .current_dir(tmp.path())
        .output()
        .expect("rpgc runs");
    assert!(o.status.success(), "{}", text(&o));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("slurm/manifest.json")).unwrap())
            .unwrap();
    let command = |v: &serde_json::Value| -> Command {
        let argv: Vec<&str> = v.as_array().unwrap().iter().map(|a| a.as_str().unwrap()).collect();
        let mut c = Command::new(argv[0]);
        c.args(&argv[1..]).env("RAYON_NUM_THREADS", "1");
        c
    };
    let waves = manifest["waves"].as_array().unwrap();
    assert_eq!(waves.len(), 2);
    let early = command(&waves[1]["tasks"][0]["command"]).output().unwrap();
    assert_eq!(early.status.code(), Some(1), "a wave-1 run before its victim: {}", text(&early));
    assert!(text(&early).contains("is not done"), "{}", text(&early));
    for wave in waves {
        for task in wave["tasks"].as_array().unwrap() {
            let o = command(&task["command"]).output().unwrap();
            assert!(o.status.success(), "{}: {}", task["run"], text(&o));
            assert!(String::from_utf8_lossy(&o.stdout).contains("done"), "{}", text(&o));
        }
    }
    let again = command(&waves[0]["tasks"][0]["command"]).output().unwrap();
    assert!(text(&again).contains("was done already"), "{}", text(&again));
    let o = command(&manifest["report"]["command"]).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(Path::new(manifest["report"]["path"].as_str().unwrap()).is_file());
}

/// `study slurm --submit` when `sbatch` fails (a controller that cannot be reached): exit 1
/// and one line naming the failing sbatch call and what it said, never job ids left empty.
#[test]
fn submit_fails_with_one_line_when_sbatch_fails() {
    use std::os::unix::fs::PermissionsExt as _;
    let tmp = tempfile::tempdir().expect("tempdir");
    let file = write_study(tmp.path());
    let bin = tmp.path().join("bin");
    std::fs::create_dir_all(&bin).unwrap();
    let sbatch = bin.join("sbatch");
    std::fs::write(
        &sbatch,
        "#!/bin/bash\necho 'sbatch: error: Batch job submission failed: Unable to contact slurm controller (connect failure)' >&2\nexit 1\n",
    )
    .unwrap();
    std::fs::set_permissions(&sbatch, std::fs::Permissions::from_mode(0o755)).unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let o = Command::new(BIN)
        .args(["study", "slurm", "--submit", "--max-array", "8"])
        .arg(&file)
        .args(["--rpgc", BIN, "--out"])
        .arg(tmp.path().join("out"))
        .current_dir(tmp.path())
        .env("PATH", &path)
        .env("NO_COLOR", "1")
        .output()
        .expect("rpgc runs");
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(!stdout.contains("jobs:"), "no job ids printed: {stdout}");
    // The message is one line; the terminal renderer only wraps it: join its pieces again.
    let stderr = String::from_utf8_lossy(&o.stderr);
    let message: Vec<&str> =
        stderr.lines().map(|l| l.trim_start_matches([' ', '│', '×']).trim_end()).collect();
    let message = message.join(" ");
    assert!(message.contains("submit.sh failed (exit status: 1)"), "{stderr}");
    assert!(message.contains("sbatch --parsable --job-name=rpgc-slurm_smoke-smoke-w0"), "{stderr}");
    assert!(message.contains("Unable to contact slurm controller"), "{stderr}");
}
