//! The run dir cannot lie: one hashed checkpoint file, a lock,
//! exact resume on every env family at 1 and 2 threads and across kills, refusal of a
//! resume that would change the run, and the NaN guard over everything a checkpoint holds.

mod common;
use common::{outcome, outcome_flat, rpgc_threads};

use std::path::Path;
use std::process::{Command, Stdio};

use rpgc::run::checkpoint::{self, Checkpoint};
use rpgc::run::{Dir, ProgressBar};

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for spec in ["ad_rpg", "sp", "ap", "comedi"] {
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{spec}.rpg"));
        std::fs::copy(from, dir.path().join(format!("{spec}.rpg"))).expect("spec");
    }
    // Tiny runs: a few envs, short rollouts, small networks.
    let tiny = "num_envs: 4, rollout_len: 6, hidden: [8], checkpoint_every: 100";
    std::fs::write(dir.path().join("tiny.ron"), format!("({tiny})")).expect("config");
    std::fs::write(dir.path().join("tiny1.ron"), format!("({tiny}, base_lr: 0.5)")).unwrap();
    dir
}

/// The content hash of run dir `run`'s checkpoint (the file is its content byte for byte).
fn ck_hash(dir: &Path, run: &str) -> String {
    Checkpoint::read(&Dir::new(dir.join(run))).expect("checkpoint").sha256
}

fn ck_bytes(dir: &Path, run: &str) -> Vec<u8> {
    std::fs::read(Dir::new(dir.join(run)).checkpoint_path()).expect("checkpoint")
}

/// `--updates 2` equals `--updates 1` then `--updates 2 --resume`, bit for bit, for every env
/// family and at 1 and 2 threads (STORM and the others rebuilt their envs from a seed of the
/// update counter on resume before).
#[test]
fn resume_is_exact_on_every_family_at_one_and_two_threads() {
    let dir = setup();
    let d = dir.path();
    for env in ["matrix:demo", "storm", "overcooked:cramped_room", "hanabi:3x3"] {
        for threads in [1, 2] {
            let tag = format!("{}-{threads}", env.replace(':', "_"));
            let base = ["train", "sp.rpg", "--env", env, "--config", "tiny.ron", "--seed", "1"];
            let run = |extra: &[&str]| {
                outcome(&rpgc_threads(d, threads, &[&base[..], extra, &["--quiet"]].concat()))
            };
            let (full, part) = (format!("full-{tag}"), format!("part-{tag}"));
            let (ok, text) = run(&["--updates", "2", "--out", &full]);
            assert!(ok, "{env}: {text}");
            let (ok, text) = run(&["--updates", "1", "--out", &part]);
            assert!(ok, "{env}: {text}");
            let (ok, text) = run(&["--updates", "2", "--out", &part, "--resume"]);
            assert!(ok, "{env}: {text}");
            let same = ck_bytes(d, &full) == ck_bytes(d, &part);
            assert!(same, "{env} at {threads} threads: resumed checkpoint differs");
        }
        let (a, b) = (
            format!("full-{}-1", env.replace(':', "_")),
            format!("full-{}-2", env.replace(':', "_")),
        );
        assert_eq!(ck_hash(d, &a), ck_hash(d, &b), "{env}: 1 and 2 threads differ");
    }
}

/// CoMeDi's second convention (a mixed-play group with its own critic, Adam state and envs)
/// trained 3 updates straight equals 1 update then a resume to 3, bit for bit, at 1 and 2
/// threads: the mixed group's critic, optimizer state and envs are in the checkpoint (a
/// resume restarted them, and then found no mixed envs, before).
#[test]
fn resume_is_exact_with_mixed_play_groups() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "comedi.rpg", "--env", "storm", "--config", "tiny.ron", "--quiet"];
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--set", "k=0", "--updates", "1", "--out", "conv0"]].concat(),
    ));
    assert!(ok, "{text}");
    for threads in [1, 2] {
        let conv1 = [&base[..], &["--set", "k=1", "--load", "x[0]=conv0:c"]].concat();
        let run =
            |extra: &[&str]| outcome(&rpgc_threads(d, threads, &[&conv1[..], extra].concat()));
        let (full, part) = (format!("full-{threads}"), format!("part-{threads}"));
        let (ok, text) = run(&["--updates", "3", "--out", &full]);
        assert!(ok, "{text}");
        let (ok, text) = run(&["--updates", "1", "--out", &part]);
        assert!(ok, "{text}");
        let resume = [&base[..], &["--set", "k=1", "--updates", "3", "--out", &part, "--resume"]];
        let (ok, text) = outcome(&rpgc_threads(d, threads, &resume.concat()));
        assert!(ok, "{text}");
        let ck = Checkpoint::read(&Dir::new(d.join(&full))).unwrap();
        let m = &ck.manifest;
        assert_eq!(m.switching.len(), 1, "{m:?}");
        let g = m.switching[0];
        assert!(ck.tensors.keys().any(|k| k.starts_with(&format!("critic/{g}/adam_m/"))));
        assert_eq!((ck.envs.len(), m.critics.len()), (g + 1, g + 1), "{m:?}");
        assert!(ck_bytes(d, &full) == ck_bytes(d, &part), "{threads} threads: resume differs");
        let metrics = |run: &str| std::fs::read_to_string(d.join(run).join("metrics.jsonl"));
        let strip = |text: String| -> Vec<serde_json::Value> {
            let lines = text.lines().map(serde_json::from_str::<serde_json::Value>);
            let mut v: Vec<serde_json::Value> = lines.map(|l| l.unwrap()).collect();
            v.iter_mut().for_each(|m| m["wall_s"] = 0.into());
            v
        };
        assert_eq!(strip(metrics(&full).unwrap()), strip(metrics(&part).unwrap()));
    }
    assert_eq!(ck_hash(d, "full-1"), ck_hash(d, "full-2"), "1 and 2 threads differ");
}

/// `checkpoint_every` decides only when checkpoints are written, never what is trained.
#[test]
fn checkpoint_every_does_not_change_results() {
    let dir = setup();
    let d = dir.path();
    std::fs::write(
        d.join("every1.ron"),
        "(num_envs: 4, rollout_len: 6, hidden: [8], checkpoint_every: 1)",
    )
    .unwrap();
    let base = ["train", "sp.rpg", "--env", "storm", "--updates", "3", "--quiet"];
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--config", "tiny.ron", "--out", "a"]].concat(),
    ));
    assert!(ok, "{text}");
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--config", "every1.ron", "--out", "b"]].concat(),
    ));
    assert!(ok, "{text}");
    let state = |run: &str| {
        let ck = Checkpoint::read(&Dir::new(d.join(run))).unwrap();
        let (shape, _) = ck.policy();
        ck.state(&shape.policy(), &shape.critic()).unwrap()
    };
    let (a, b) = (state("a"), state("b"));
    assert_eq!(a.agents, b.agents);
    let envs =
        |s: &rpgc::train::TrainState| s.groups.iter().map(|g| g.envs.clone()).collect::<Vec<_>>();
    assert_eq!(envs(&a), envs(&b));
}

/// Kill a training process at `kills` points (after 5 + `jitter_ms` ms at most), resume each
/// time, and reach exactly the checkpoint and metrics of an uninterrupted run of `updates`.
fn kill_and_resume(env: &str, spec: &str, config: &str, updates: u64, kills: u32, jitter_ms: u64) {
    let dir = setup();
    let d = dir.path();
    std::fs::write(d.join("kill.ron"), config).unwrap();
    let updates_text = updates.to_string();
    let args = |out: &str| -> Vec<String> {
        ["train", spec, "--env", env, "--config", "kill.ron", "--updates", &updates_text]
            .iter()
            .map(|s| s.to_string())
            .chain(["--quiet".into(), "--out".into(), out.into()])
            .collect()
    };
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &args("full").iter().map(String::as_str).collect::<Vec<_>>(),
    ));
    assert!(ok, "{text}");
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut killed = 0;
    let mut finished = false;
    while !finished {
        let mut a = args("part");
        if d.join("part").exists() {
            a.push("--resume".into());
        }
        let mut child = Command::new(env!("CARGO_BIN_EXE_rpgc"))
            .current_dir(d)
            .env("RAYON_NUM_THREADS", "1")
            .args(&a)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        if killed < kills {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            std::thread::sleep(std::time::Duration::from_millis(5 + state % jitter_ms));
            let _ = child.kill();
            killed += 1;
        }
        let out = child.wait_with_output().expect("wait");
        finished = out.status.success() && killed >= kills;
        // A killed process leaves no error behind (a `note:` on what it trains is no error).
        let err = String::from_utf8_lossy(&out.stderr);
        let errors: Vec<&str> = err.lines().filter(|l| !l.starts_with("note: ")).collect();
        assert!(out.status.success() || errors.is_empty(), "a resume failed: {err}");
    }
    assert!(ck_bytes(d, "full") == ck_bytes(d, "part"), "{env}: resumed across kills differs");
    let metrics = std::fs::read_to_string(d.join("part/metrics.jsonl")).unwrap();
    let done: Vec<u64> = metrics
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["update"].as_u64().unwrap())
        .collect();
    assert_eq!(
        done,
        (0..updates).collect::<Vec<u64>>(),
        "{env}: metrics lost or duplicated updates"
    );
    assert!(!d.join("part/run.lock").exists());
}

#[test]
fn kill_and_resume_reaches_the_uninterrupted_run() {
    kill_and_resume(
        "matrix:demo",
        "ad_rpg.rpg",
        "(num_envs: 8, hidden: [8], checkpoint_every: 1)",
        60,
        24,
        60,
    );
}

/// STORM's and Overcooked's envs carry state across updates (episodes continue over
/// rollouts), so a kill between checkpoints must resume them exactly too.
#[test]
fn kill_and_resume_reaches_the_uninterrupted_run_on_storm_and_overcooked() {
    let tiny =
        "(num_envs: 2, rollout_len: 4, hidden: [8], checkpoint_every: 1, continue_episodes: true)";
    for env in ["storm", "overcooked:cramped_room"] {
        kill_and_resume(env, "ad_rpg.rpg", tiny, 12, 8, 400);
    }
}

/// The metrics records of run dir `run` without their wall-clock seconds.
fn metrics_without_times(dir: &Path, run: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join(run).join("metrics.jsonl")).expect("metrics");
    let mut records: Vec<serde_json::Value> =
        text.lines().map(|l| serde_json::from_str(l).expect("record")).collect();
    for r in &mut records {
        r.as_object_mut().expect("object").remove("wall_s");
    }
    records
}

/// A run its observer stops after update 3 (between checkpoints: `checkpoint_every` is 100)
/// holds the checkpoint and metrics of updates 0..3 and no summary, and resumed it is the
/// uninterrupted run bit for bit.
/// The plan of 8 updates of `d/ad_rpg.rpg` on the demo game with config `d/CONFIG` into
/// `d/OUT` (resumed or fresh).
fn ad_rpg_plan(d: &Path, config: &str, out: &str, resume: bool) -> rpgc::run::Plan {
    let request = rpgc::run::PlanRequest {
        spec: d.join("ad_rpg.rpg"),
        env: "matrix:demo".into(),
        config: Some(d.join(config)),
        updates: Some(8),
        out: Some(d.join(out)),
        resume,
        ..Default::default()
    };
    rpgc::run::plan(&request).expect("plan")
}

#[test]
fn a_run_stopped_by_its_observer_resumes_to_the_uninterrupted_run() {
    use rpgc::run::Flow;
    let dir = setup();
    let d = dir.path();
    let plan = |out: &str, resume: bool| ad_rpg_plan(d, "tiny.ron", out, resume);
    let full = plan("full", false).run(ProgressBar::Hidden).expect("full run");
    assert!(!full.stopped && full.updates == 8);
    let mut seen = Vec::new();
    let stopped = plan("part", false)
        .run_observed(&mut |p| {
            seen.push((p.done, p.total, p.metrics.update));
            if p.done == 3 {
                Flow::Stop
            } else {
                Flow::Continue
            }
        })
        .expect("stopped run");
    assert!(stopped.stopped && stopped.updates == 3, "{stopped:?}");
    assert_eq!(seen, [(1, 8, 0), (2, 8, 1), (3, 8, 2)]);
    assert_eq!(Checkpoint::read(&Dir::new(d.join("part"))).expect("checkpoint").manifest.update, 3);
    assert_eq!(metrics_without_times(d, "part"), metrics_without_times(d, "full")[..3]);
    assert!(!d.join("part/summary.json").exists() && !d.join("part/run.lock").exists());
    let resumed = plan("part", true).run(ProgressBar::Hidden).expect("resumed run");
    assert!(!resumed.stopped && resumed.updates == 8);
    assert!(ck_bytes(d, "full") == ck_bytes(d, "part"), "the resumed run differs");
    assert_eq!(metrics_without_times(d, "part"), metrics_without_times(d, "full"));
}

/// `metrics.jsonl` grows by one record per update as the run trains, checkpoint or not, and
/// the returns plot is drawn at a checkpoint before the run ends. A run
/// that dies between checkpoints (its observer panics after update 6; the last checkpoint is
/// update 4's) leaves its later records behind, and the resume cuts them back to the
/// checkpoint's update and reaches the uninterrupted run's records and checkpoint.
#[test]
fn metrics_grow_every_update_and_a_resume_cuts_back_what_a_crash_left() {
    use rpgc::run::Flow;
    let dir = setup();
    let d = dir.path();
    std::fs::write(
        d.join("every4.ron"),
        "(num_envs: 4, rollout_len: 6, hidden: [8], checkpoint_every: 4)",
    )
    .unwrap();
    let plan = |out: &str, resume: bool| ad_rpg_plan(d, "every4.ron", out, resume);
    plan("full", false).run(ProgressBar::Hidden).expect("full run");
    let lines = |run: &str| {
        std::fs::read_to_string(d.join(run).join("metrics.jsonl")).expect("metrics").lines().count()
    };
    let mut seen = Vec::new();
    let crashed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        plan("part", false).run_observed(&mut |p| {
            let curves = d.join("part/curves.png").exists();
            seen.push((p.done, lines("part"), curves));
            assert!(p.done < 6, "a crash after update 6");
            Flow::Continue
        })
    }));
    assert!(crashed.is_err());
    // The plot is drawn at the first checkpoint (update 4), before the run ends.
    assert_eq!(seen, (1..=6).map(|k| (k, k, k > 4)).collect::<Vec<_>>());
    assert_eq!(Checkpoint::read(&Dir::new(d.join("part"))).expect("checkpoint").manifest.update, 4);
    plan("part", true).run(ProgressBar::Hidden).expect("resumed run");
    assert_eq!(metrics_without_times(d, "part"), metrics_without_times(d, "full"));
    assert!(ck_bytes(d, "full") == ck_bytes(d, "part"), "the resumed run differs");
}

/// A second process on a run dir is refused, naming the holder; a dead holder's lock is
/// taken over.
#[test]
fn a_run_dir_is_locked_while_training() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--env", "matrix:demo", "--config", "tiny.ron", "--quiet"];
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&base[..], &["--updates", "2", "--out", "r"]].concat()));
    assert!(ok, "{text}");
    // This test process is alive: it holds the lock as far as rpgc can tell.
    std::fs::write(d.join("r/run.lock"), format!("{}\n", std::process::id())).unwrap();
    let before = std::fs::read(d.join("r/metrics.jsonl")).unwrap();
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--updates", "4", "--out", "r", "--resume"]].concat(),
    ));
    assert!(!ok && text.contains(&format!("process {}", std::process::id())), "{text}");
    assert_eq!(std::fs::read(d.join("r/metrics.jsonl")).unwrap(), before);
    std::fs::write(d.join("r/run.lock"), "4294967294\n").unwrap();
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--updates", "4", "--out", "r", "--resume"]].concat(),
    ));
    assert!(ok, "{text}");
    assert!(!d.join("r/run.lock").exists());
}

/// `train --resume` refuses a run dir whose files or folders (the checkpoints, the metrics,
/// the record) are links, naming the link, and writes nothing through it.
#[test]
fn resume_refuses_links_inside_the_run_dir() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--env", "matrix:demo", "--config", "tiny.ron", "--quiet"];
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&base[..], &["--updates", "2", "--out", "r"]].concat()));
    assert!(ok, "{text}");
    for name in ["checkpoints", "metrics.jsonl", "run.json", "summary.json"] {
        let outside = d.join(format!("outside-{name}"));
        std::fs::rename(d.join("r").join(name), &outside).unwrap();
        std::os::unix::fs::symlink(&outside, d.join("r").join(name)).unwrap();
        let (ok, text) = outcome_flat(&rpgc_threads(
            d,
            1,
            &[&base[..], &["--updates", "4", "--out", "r", "--resume"]].concat(),
        ));
        assert!(!ok, "{text}");
        assert!(text.contains(&format!("r/{name}")) && text.contains("symbolic link"), "{text}");
        std::fs::remove_file(d.join("r").join(name)).unwrap();
        std::fs::rename(&outside, d.join("r").join(name)).unwrap();
    }
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--updates", "4", "--out", "r", "--resume"]].concat(),
    ));
    assert!(ok, "the run dir itself resumes once its links are gone: {text}");
}

/// The checkpoint is one file: its update counter is inside, and a flipped byte or an
/// edited counter is caught by its hash, naming the file.
#[test]
fn flipped_bytes_and_edited_counters_are_caught() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--env", "matrix:demo", "--config", "tiny.ron", "--quiet"];
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&base[..], &["--updates", "2", "--out", "r"]].concat()));
    assert!(ok, "{text}");
    assert!(!d.join("r/checkpoints/manifest.json").exists());
    let path = Dir::new(d.join("r")).checkpoint_path();
    let good = std::fs::read(&path).unwrap();
    assert_eq!(Checkpoint::read(&Dir::new(d.join("r"))).unwrap().manifest.update, 2);
    let mut flipped = good.clone();
    let last = flipped.len() - 3;
    flipped[last] ^= 0x10;
    std::fs::write(&path, &flipped).unwrap();
    let (ok, text) = outcome_flat(&rpgc_threads(d, 1, &["eval", "r", "--envs", "8"]));
    assert!(!ok && text.contains("content hash mismatch"), "{text}");
    assert!(text.contains("latest.safetensors"), "{text}");
    // The counter sits JSON-escaped in the header: `\"update\":2`.
    let (from, to) = (br#"update\":2"#, br#"update\":1"#);
    let at = good.windows(from.len()).position(|w| w == from).expect("the counter");
    let mut edited = good.clone();
    edited[at..at + to.len()].copy_from_slice(to);
    std::fs::write(&path, &edited).unwrap();
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--updates", "4", "--out", "r", "--resume"]].concat(),
    ));
    assert!(!ok && text.contains("content hash mismatch"), "{text}");
}

/// A resume with another `--set`, seed, config, lookahead, env or an edited spec is refused,
/// listing what differs; the run dir is left as it was.
#[test]
fn resume_refuses_a_different_run() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "ad_rpg.rpg", "--quiet", "--out", "r"];
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&base[..], &["--config", "tiny.ron", "--updates", "2"]].concat(),
    ));
    assert!(ok, "{text}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("r/run.json")).unwrap()).unwrap();
    assert!(record["params"].as_object().is_some_and(|p| !p.is_empty()), "{record}");
    let spec = std::fs::read_to_string(d.join("ad_rpg.rpg")).unwrap();
    std::fs::write(d.join("edited.rpg"), spec.replace(": 1", ": 2")).unwrap();
    let set_key = record["params"].as_object().unwrap().keys().next().unwrap().clone();
    let set = format!("{set_key}=0.25");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--set", &set], "param"),
        (vec!["--seed", "9"], "seed: the run dir has 0, this command 9"),
        (vec!["--lookahead", "3"], "config `lookahead`"),
        (vec!["--config", "tiny1.ron"], "config `base_lr`"),
        (vec!["--env", "matrix:explode"], "env: the run dir has `matrix:demo`"),
    ];
    let before = std::fs::read(d.join("r/metrics.jsonl")).unwrap();
    for (extra, needle) in &cases {
        let (ok, text) = outcome_flat(&rpgc_threads(
            d,
            1,
            &[&base[..], &["--updates", "4", "--resume"], &extra[..]].concat(),
        ));
        assert!(
            !ok && text.contains("holds another run") && text.contains(needle),
            "{extra:?}: {text}"
        );
    }
    let edited = ["train", "edited.rpg", "--quiet", "--out", "r"];
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&edited[..], &["--updates", "4", "--resume"]].concat()));
    assert!(!ok && text.contains("spec text"), "{text}");
    assert_eq!(std::fs::read(d.join("r/metrics.jsonl")).unwrap(), before);
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&base[..], &["--updates", "4", "--resume"]].concat()));
    assert!(ok, "{text}");
}

/// `--resume` of a run with a fixed agent needs no `--load`; the run dir records the source.
#[test]
fn resume_reads_fixed_agents_from_the_run_dir() {
    let dir = setup();
    let d = dir.path();
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[
            "train",
            "sp.rpg",
            "--env",
            "matrix:explode",
            "--config",
            "tiny.ron",
            "--updates",
            "3",
            "--out",
            "sp",
            "--quiet",
        ],
    ));
    assert!(ok, "{text}");
    let ap = [
        "train",
        "ap.rpg",
        "--env",
        "matrix:explode",
        "--config",
        "tiny.ron",
        "--quiet",
        "--out",
        "ap",
    ];
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&ap[..], &["--load", "victim=sp", "--updates", "2"]].concat(),
    ));
    assert!(ok, "{text}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("ap/run.json")).unwrap()).unwrap();
    assert_eq!(record["fixed"][0]["checkpoint_sha256"], ck_hash(d, "sp").as_str(), "{record}");
    assert_eq!(record["fixed"][0]["load"], "sp");
    let (ok, text) =
        outcome_flat(&rpgc_threads(d, 1, &[&ap[..], &["--updates", "4", "--resume"]].concat()));
    assert!(ok, "{text}");
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[&ap[..], &["--updates", "5", "--resume", "--load", "victim=ap"]].concat(),
    ));
    assert!(
        !ok && (text.contains("fixed agent `victim`") || text.contains("--load victim")),
        "{text}"
    );
}

/// A learning rate that overflows stops the run naming the update and the step, and the
/// checkpoint never holds a non-finite value.
#[test]
fn non_finite_steps_stop_the_run_and_never_reach_the_checkpoint() {
    let dir = setup();
    let d = dir.path();
    // Rates that overflow a step, on the default matrix config.
    std::fs::write(d.join("critic.ron"), "(critic_lr: 1e10)").unwrap();
    std::fs::write(d.join("manip.ron"), "(manipulator_lr: 3e38)").unwrap();
    for (cfg, spec, needle) in [
        ("critic.ron", "sp.rpg", "the critic step of group 0"),
        ("manip.ron", "ad_rpg.rpg", "the manipulator step of `m["),
    ] {
        let out = cfg.trim_end_matches(".ron");
        let args = ["train", spec, "--config", cfg, "--updates", "30", "--out", out, "--quiet"];
        let (ok, text) = outcome_flat(&rpgc_threads(d, 1, &args));
        assert!(!ok, "{cfg}: {text}");
        assert!(text.contains("update ") && text.contains(needle), "{cfg}: {text}");
        let ck =
            Checkpoint::read(&Dir::new(d.join(out))).expect("the last good checkpoint is readable");
        assert_eq!(ck.manifest.update, 0, "{cfg}");
    }
    // A non-finite weight in a checkpoint with a valid hash is named with its file.
    let (ok, text) = outcome_flat(&rpgc_threads(
        d,
        1,
        &[
            "train",
            "sp.rpg",
            "--env",
            "matrix:demo",
            "--config",
            "tiny.ron",
            "--updates",
            "1",
            "--out",
            "nan",
            "--quiet",
        ],
    ));
    assert!(ok, "{text}");
    let ck = Checkpoint::read(&Dir::new(d.join("nan"))).unwrap();
    let (shape, _) = ck.policy();
    let mut state = ck.state(&shape.policy(), &shape.critic()).unwrap();
    state.agents[0].net.params.entries[0].1[[0, 0]] = f32::NAN;
    let bytes = checkpoint::encode(&state, &ck.manifest.run).unwrap();
    std::fs::write(Dir::new(d.join("nan")).checkpoint_path(), bytes).unwrap();
    let (ok, text) = outcome_flat(&rpgc_threads(d, 1, &["eval", "nan", "--envs", "8"]));
    assert!(!ok && text.contains("latest.safetensors") && text.contains("NaN"), "{text}");
}
