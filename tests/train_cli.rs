//! `rpgc train` / `rpgc eval` end to end: the run dir, bit-for-bit resume, the cross-play
//! CSV, and bad input that is reported clearly and touches nothing on disk.

mod common;
use common::{outcome, rpgc_in};

use std::path::Path;

fn setup() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for spec in ["ad_rpg", "at", "sp", "ap"] {
        let from = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{spec}.rpg"));
        std::fs::copy(from, dir.path().join(format!("{spec}.rpg"))).expect("spec");
    }
    std::fs::write(dir.path().join("cfg.ron"), "(checkpoint_every: 10, num_envs: 32)")
        .expect("config");
    dir
}

#[test]
fn train_writes_the_run_dir_and_resume_is_bit_for_bit() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "ad_rpg.rpg", "--env", "matrix:demo", "--config", "cfg.ron", "--quiet"];
    let (ok, text) =
        outcome(&rpgc_in(d, &[&base[..], &["--updates", "30", "--out", "full"]].concat()));
    assert!(ok, "{text}");
    assert!(text.contains("results: full"), "{text}");
    for f in [
        "config.ron",
        "spec.rpg",
        "metrics.jsonl",
        "summary.json",
        "checkpoints/latest.safetensors",
        "run.json",
        "curves.svg",
        "curves.png",
    ] {
        assert!(d.join("full").join(f).exists(), "missing {f}");
    }
    let metrics = std::fs::read_to_string(d.join("full/metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 30);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("full/summary.json")).unwrap())
            .unwrap();
    let b0 = &summary["policies"]["b[0]"];
    assert_eq!(b0[0].as_array().unwrap().len(), 3, "{summary}");
    assert_eq!(b0[1].as_array().unwrap().len(), 2, "{summary}");

    let (ok, text) =
        outcome(&rpgc_in(d, &[&base[..], &["--updates", "20", "--out", "part"]].concat()));
    assert!(ok, "{text}");
    let (ok, text) = outcome(&rpgc_in(
        d,
        &[&base[..], &["--updates", "30", "--out", "part", "--resume"]].concat(),
    ));
    assert!(ok, "{text}");
    let a = std::fs::read(d.join("full/checkpoints/latest.safetensors")).unwrap();
    let b = std::fs::read(d.join("part/checkpoints/latest.safetensors")).unwrap();
    assert!(a == b, "resumed weights differ from the uninterrupted run");
    let resumed = std::fs::read_to_string(d.join("part/metrics.jsonl")).unwrap();
    assert_eq!(resumed.lines().count(), 30);
    // The dumped config and the record follow the resume to its 30 updates; the record
    // differs only in where and when each run was made.
    let config = |run: &str| std::fs::read_to_string(d.join(run).join("config.ron")).unwrap();
    assert_eq!(config("full"), config("part"), "config.ron after the resume");
    let record = |run: &str| {
        let text = std::fs::read_to_string(d.join(run).join("run.json")).unwrap();
        let mut record: serde_json::Value = serde_json::from_str(&text).unwrap();
        for key in ["command", "started", "ended", "resumes"] {
            record.as_object_mut().unwrap().remove(key);
        }
        record
    };
    assert_eq!(record("full"), record("part"), "run.json after the resume");

    let (ok, text) =
        outcome(&rpgc_in(d, &["eval", "full", "part", "--envs", "64", "--csv", "grid.csv"]));
    assert!(ok, "{text}");
    let csv = std::fs::read_to_string(d.join("grid.csv")).unwrap();
    assert!(d.join("crossplay.svg").exists() && d.join("crossplay.png").exists(), "{text}");
    // Long format: 10 unordered pairs of 4 agents x 2 seatings x 2 metrics.
    assert_eq!(csv.lines().next(), Some(rpgc::eval::CSV_COLUMNS), "{csv}");
    assert_eq!(csv.lines().count(), 1 + 40, "{csv}");
    assert!(csv.contains("matrix:demo,full,b[0],part,b[1],row_first,return_row,"), "{csv}");
}

/// Optimistic gradient descent keeps its previous gradient in the checkpoint, so a resumed
/// run with optimistic bases (and Adam manipulators) is the uninterrupted run bit for bit.
#[test]
fn resume_keeps_optimistic_and_adam_state() {
    let dir = setup();
    let d = dir.path();
    std::fs::write(
        d.join("ogd.ron"),
        "(checkpoint_every: 5, num_envs: 16, base_optimizer: optimistic)",
    )
    .unwrap();
    let base = ["train", "ad_rpg.rpg", "--env", "matrix:demo", "--config", "ogd.ron", "--quiet"];
    let (ok, text) =
        outcome(&rpgc_in(d, &[&base[..], &["--updates", "12", "--out", "full"]].concat()));
    assert!(ok, "{text}");
    let (ok, text) =
        outcome(&rpgc_in(d, &[&base[..], &["--updates", "7", "--out", "part"]].concat()));
    assert!(ok, "{text}");
    let (ok, text) = outcome(&rpgc_in(
        d,
        &[&base[..], &["--updates", "12", "--out", "part", "--resume"]].concat(),
    ));
    assert!(ok, "{text}");
    let a = std::fs::read(d.join("full/checkpoints/latest.safetensors")).unwrap();
    let b = std::fs::read(d.join("part/checkpoints/latest.safetensors")).unwrap();
    assert!(a == b, "resumed weights differ from the uninterrupted run");
}

#[test]
fn bad_input_is_a_clear_error_and_touches_nothing() {
    let dir = setup();
    let d = dir.path();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["train", "ad_rpg.rpg", "--env", "matrix:nope", "--out", "x"], "unknown environment"),
        (vec!["train", "ad_rpg.rpg", "--env", "warp", "--out", "x"], "unknown environment"),
        (
            vec!["train", "at.rpg", "--env", "matrix:explode", "--load", "ghost=run", "--out", "x"],
            "no agent `ghost`",
        ),
        (vec!["train", "ad_rpg.rpg", "--config", "bad.ron", "--out", "x"], "lookahed"),
        (vec!["train", "missing.rpg", "--out", "x"], "missing.rpg"),
    ];
    std::fs::write(d.join("bad.ron"), "(lookahed: 3)").unwrap();
    for (args, needle) in &cases {
        let (ok, text) = outcome(&rpgc_in(d, args));
        assert!(!ok, "{args:?} succeeded");
        assert!(text.contains(needle), "{args:?}: {text}");
        assert!(!d.join("x").exists(), "{args:?} created the run dir");
    }

    // A run dir of another spec cannot be resumed, and a corrupt checkpoint is named.
    let (ok, text) = outcome(&rpgc_in(
        d,
        &[
            "train",
            "at.rpg",
            "--env",
            "matrix:explode",
            "--updates",
            "3",
            "--out",
            "at_run",
            "--quiet",
        ],
    ));
    assert!(ok, "{text}");
    let before = std::fs::read(d.join("at_run/metrics.jsonl")).unwrap();
    let (ok, text) = outcome(&rpgc_in(
        d,
        &["train", "ad_rpg.rpg", "--env", "matrix:explode", "--out", "at_run", "--resume"],
    ));
    assert!(!ok && text.contains("algorithm: the run dir has at, this command ad_rpg"), "{text}");
    assert_eq!(std::fs::read(d.join("at_run/metrics.jsonl")).unwrap(), before);
    let (ok, text) =
        outcome(&rpgc_in(d, &["train", "at.rpg", "--env", "matrix:explode", "--out", "at_run"]));
    assert!(!ok && text.contains("--resume"), "{text}");
    std::fs::write(d.join("at_run/checkpoints/latest.safetensors"), b"garbage").unwrap();
    let (ok, text) = outcome(&rpgc_in(d, &["eval", "at_run"]));
    assert!(!ok && text.contains("corrupt checkpoint"), "{text}");
}

#[test]
fn fixed_agents_are_loaded_from_run_dirs() {
    let dir = setup();
    let d = dir.path();
    let (ok, text) = outcome(&rpgc_in(
        d,
        &[
            "train",
            "sp.rpg",
            "--env",
            "matrix:explode",
            "--updates",
            "200",
            "--out",
            "sp",
            "--quiet",
        ],
    ));
    assert!(ok, "{text}");
    let (ok, text) = outcome(&rpgc_in(
        d,
        &["train", "ap.rpg", "--env", "matrix:explode", "--updates", "5", "--out", "ap", "--quiet"],
    ));
    assert!(!ok && text.contains("needs --load victim=RUN_DIR"), "{text}");
    assert!(!d.join("ap").exists());
    let (ok, text) = outcome(&rpgc_in(
        d,
        &["train", "ap.rpg", "--env", "matrix:coordination", "--load", "victim=sp", "--out", "ap"],
    ));
    assert!(!ok && text.contains("trained on `matrix:explode`"), "{text}");
    let args = [
        "train",
        "ap.rpg",
        "--env",
        "matrix:explode",
        "--load",
        "victim=sp",
        "--updates",
        "5",
        "--out",
        "ap",
        "--quiet",
    ];
    let (ok, text) = outcome(&rpgc_in(d, &args));
    assert!(ok, "{text}");
    // The fixed victim is the self-play agent, unchanged by training.
    let sp: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("sp/summary.json")).unwrap()).unwrap();
    let ap: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("ap/summary.json")).unwrap()).unwrap();
    assert_eq!(sp["policies"]["p"], ap["policies"]["victim"]);
}

/// A shipped spec trains by its name from a directory without spec files (as after `cargo
/// install`); a file of that name, where one exists, is what trains.
#[test]
fn a_shipped_spec_trains_by_name() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    std::fs::write(d.join("cfg.ron"), "(num_envs: 8, hidden: [4])").expect("config");
    let args = ["train", "sp", "--config", "cfg.ron", "--updates", "2", "--out", "r", "--quiet"];
    let (ok, text) = outcome(&rpgc_in(d, &args));
    assert!(ok, "{text}");
    let spec = std::fs::read_to_string(d.join("r/spec.rpg")).expect("spec copied");
    assert!(spec.contains("algorithm sp"), "{spec}");
    std::fs::write(d.join("sp"), "algorithm mine\nbase p\np -> (p, p) : 1\n").expect("file");
    let args = ["train", "sp", "--config", "cfg.ron", "--updates", "2", "--out", "s", "--quiet"];
    let (ok, text) = outcome(&rpgc_in(d, &args));
    assert!(ok, "{text}");
    assert!(text.contains("\"mine\""), "{text}");
    let (ok, text) = outcome(&rpgc_in(d, &["train", "nosuchspec", "--quiet"]));
    assert!(!ok && text.contains("nosuchspec"), "{text}");
}

/// The last line `train` prints says how many updates this command ran and how many the run
/// has, each series' final return and where the plots are, counting a resume honestly.
#[test]
fn train_ends_with_one_line_of_updates_returns_and_plots() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--config", "cfg.ron", "--out", "r"];
    let last = |args: &[&str]| {
        let o = rpgc_in(d, args);
        let (ok, text) = outcome(&o);
        assert!(ok, "{text}");
        String::from_utf8_lossy(&o.stdout).lines().last().unwrap_or_default().to_string()
    };
    let line = last(&[&base[..], &["--updates", "3", "--quiet"]].concat());
    assert!(line.contains("3 updates this run, 3 in total"), "{line}");
    let returns: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("r/summary.json")).unwrap()).unwrap();
    for label in returns["returns"].as_object().expect("returns").keys() {
        assert!(line.contains(&format!("{label} ")), "{label}: {line}");
    }
    assert!(line.contains("r/curves.png"), "{line}");
    let line = last(&[&base[..], &["--updates", "5", "--resume", "--quiet"]].concat());
    assert!(line.contains("2 updates this run, 5 in total"), "{line}");
    let line = last(&[&base[..], &["--updates", "5", "--resume", "--quiet"]].concat());
    assert!(line.contains("0 updates this run, 5 in total"), "{line}");
}

/// `run.json` records the command line, the version and when the run started and ended,
/// outside its identity: a record written without them (as older runs were) still reads,
/// keeps its identity and resumes.
#[test]
fn the_record_names_its_command_version_and_times_outside_the_identity() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--config", "cfg.ron", "--out", "r", "--quiet"];
    let first = [&base[..], &["--updates", "2"]].concat();
    let (ok, text) = outcome(&rpgc_in(d, &first));
    assert!(ok, "{text}");
    let path = d.join("r/run.json");
    let mut record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let command: Vec<&str> =
        record["command"].as_array().expect("command").iter().filter_map(|w| w.as_str()).collect();
    assert_eq!(command[1..], first[..], "{record}");
    assert_eq!(record["rpgc_version"], env!("CARGO_PKG_VERSION"), "{record}");
    for key in ["started", "ended"] {
        let t = record[key].as_str().unwrap_or_else(|| panic!("{key}: {record}"));
        assert!(t.len() == 20 && t.ends_with('Z') && t.as_bytes()[10] == b'T', "{key}: {t}");
    }
    let (_, identity) = rpgc::run::Dir::new(d.join("r")).record().expect("record");
    let fields = record.as_object_mut().expect("object");
    for key in ["command", "git_commit", "started", "ended", "resumes"] {
        fields.remove(key);
    }
    std::fs::write(&path, serde_json::to_vec_pretty(&record).unwrap()).unwrap();
    let (_, old) = rpgc::run::Dir::new(d.join("r")).record().expect("an older record");
    assert_eq!(old, identity);
    let (ok, text) = outcome(&rpgc_in(d, &[&base[..], &["--updates", "4", "--resume"]].concat()));
    assert!(ok, "{text}");
    let record: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert!(record["ended"].is_string(), "{record}");
    assert_eq!(record["resumes"][0]["from_update"], 2, "{record}");
}

/// An `--out` that holds a run is refused unless the command resumes it or passes `--force`,
/// which moves it aside whole; without `--out` the same command run twice makes two run dirs.
#[test]
fn taken_run_dirs_are_refused_moved_aside_or_given_a_fresh_name() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--config", "cfg.ron", "--updates", "2", "--quiet"];
    let (ok, text) = outcome(&rpgc_in(d, &[&base[..], &["--out", "r"]].concat()));
    assert!(ok, "{text}");
    let first = std::fs::read(d.join("r/run.json")).unwrap();
    let o = rpgc_in(d, &[&base[..], &["--out", "r"]].concat());
    let text = common::flat(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(text.contains("--resume") && text.contains("--force"), "{text}");
    let (ok, text) = outcome(&rpgc_in(d, &[&base[..], &["--out", "r", "--force"]].concat()));
    assert!(ok, "{text}");
    let aside: Vec<_> = std::fs::read_dir(d)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with("r.old-"))
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    assert_eq!(std::fs::read(d.join(&aside[0]).join("run.json")).unwrap(), first);
    assert!(d.join("r/checkpoints/latest.safetensors").exists());
    let o = rpgc_in(d, &[&base[..], &["--out", "r", "--force", "--resume"]].concat());
    assert_eq!(o.status.code(), Some(2), "{}", common::text(&o));

    for _ in 0..2 {
        let (ok, text) = outcome(&rpgc_in(d, &base));
        assert!(ok, "{text}");
    }
    let runs: Vec<_> = std::fs::read_dir(d.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .collect();
    assert_eq!(runs.len(), 2, "{runs:?}");
    assert!(runs.iter().any(|n| n == "sp-matrix-demo-0"), "{runs:?}");
    let (ok, text) = outcome(&rpgc_in(
        d,
        &["train", "sp.rpg", "--config", "cfg.ron", "--updates", "3", "--resume", "--quiet"],
    ));
    assert!(ok && text.contains("runs/sp-matrix-demo-0"), "{text}");
}

/// `--cfg KEY=VALUE` sets one config key over the config file's (typed as the file types
/// it); a wrong key gets the closest one; `--dry-run` prints the resolved run and writes
/// nothing.
#[test]
fn cfg_sets_a_config_key_over_the_file_and_dry_run_trains_nothing() {
    let dir = setup();
    let d = dir.path();
    let base = ["train", "sp.rpg", "--env", "matrix:demo", "--config", "cfg.ron", "--quiet"];
    let args = ["--cfg", "num_envs=16", "--cfg", "hidden=[8, 8]", "--updates", "2"];
    let (ok, text) = outcome(&rpgc_in(d, &[&base[..], &args, &["--out", "r"]].concat()));
    assert!(ok, "{text}");
    let config = std::fs::read_to_string(d.join("r/config.ron")).unwrap();
    // The file says 32 envs and every-10 checkpoints: the flag wins where it speaks only.
    assert!(
        config.contains("num_envs: 16,") && config.contains("checkpoint_every: 10,"),
        "{config}"
    );
    assert!(config.contains("hidden: [\n        8,\n        8,\n    ]"), "{config}");

    let (ok, text) = outcome(&rpgc_in(d, &[&base[..], &["--cfg", "num_env=16"]].concat()));
    assert!(!ok && text.contains("did you mean `num_envs`?"), "{text}");

    let dry = [&base[..], &args, &["--out", "dry", "--dry-run"]].concat();
    let (ok, text) = outcome(&rpgc_in(d, &dry));
    assert!(ok && text.contains("num_envs: 16,") && text.contains("run dir: dry"), "{text}");
    assert!(!d.join("dry").exists(), "a dry run writes nothing");
}

/// A `--lookahead` (or `--cfg lookahead=N`) that a spec without manipulators cannot use is
/// named in a note, as train notes every input it does not act on; a spec that has
/// manipulators gets none. A mistyped env gets the nearest name, and CoMeDi's shipped specs
/// train by name from a directory without spec files too.
#[test]
fn inputs_the_run_cannot_use_are_noted_and_names_resolve() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let dry = |args: &[&str]| outcome(&rpgc_in(d, &[&["train"], args, &["--dry-run"]].concat()));
    let (ok, text) = dry(&["sp", "--lookahead", "8"]);
    assert!(ok, "{text}");
    assert!(
        text.contains("note: --lookahead 8 does nothing here: `sp` has no manipulator"),
        "{text}"
    );
    let (ok, text) = dry(&["sp", "--cfg", "lookahead=3"]);
    assert!(ok && text.contains("note: --cfg lookahead=3 does nothing here"), "{text}");
    let (ok, text) = dry(&["ad_rpg", "--lookahead", "2"]);
    assert!(ok && !text.contains("does nothing"), "{text}");
    let (ok, text) = dry(&["sp", "--env", "stomr"]);
    assert!(!ok && text.contains("did you mean `storm`?"), "{text}");
    let (ok, text) = dry(&["comedi_rpg", "--set", "k=1"]);
    assert!(ok && text.contains("algorithm: comedi_rpg"), "{text}");
    let (ok, text) = dry(&["sp", "--set", "base_lr=0.1"]);
    assert!(!ok && text.contains("`base_lr` is a config key, not a param: --cfg base_lr=0.1"));
    let (ok, text) = dry(&["comedy"]);
    assert!(!ok && text.contains("did you mean the shipped spec `comedi`?"), "{text}");
    // Agent names: a `--load` of the spec's and a `RUN:AGENT` of a run's.
    let train = ["train", "sp", "--cfg", "num_envs=8", "--updates", "1", "--out", "r", "--quiet"];
    let (ok, text) = outcome(&rpgc_in(d, &train));
    assert!(ok, "{text}");
    let load = ["train", "ap_rpg", "--load", "victm=r", "--updates", "1", "--out", "a"];
    let (ok, text) = outcome(&rpgc_in(d, &load));
    assert!(!ok && text.contains("no agent `victm`; did you mean `victim`?"), "{text}");
    let (ok, text) = outcome(&rpgc_in(d, &["play", "r:q", "--out", "e"]));
    assert!(!ok && text.contains("has no agent `q`; did you mean `p`?"), "{text}");
}

/// `eval --out DIR` is the output folder as every command's `--out` is: made when missing,
/// the CSV and both heatmaps in it; with `--csv` it is refused.
#[test]
fn eval_out_is_the_folder_of_its_outputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let train = ["train", "sp", "--cfg", "num_envs=8", "--updates", "1", "--out", "r", "--quiet"];
    let (ok, text) = outcome(&rpgc_in(d, &train));
    assert!(ok, "{text}");
    let (ok, text) = outcome(&rpgc_in(d, &["eval", "r", "--envs", "4", "--out", "grids/sp"]));
    assert!(ok, "{text}");
    for file in ["crossplay.csv", "crossplay.svg", "crossplay.png"] {
        assert!(d.join("grids/sp").join(file).is_file(), "no {file}: {text}");
    }
    assert!(!d.join("r/crossplay.csv").exists());
    let both = ["eval", "r", "--envs", "4", "--out", "g", "--csv", "g.csv"];
    let o = rpgc_in(d, &both);
    assert_eq!(o.status.code(), Some(2), "{}", outcome(&o).1);
}

/// The shipped command with no flags (AD-RPG on the demo game at the spec's λ 0.25) ends
/// with every base's self-play at 0, and says so: no kept agent beats a uniform-random pair,
/// at the settings it names. The random pair's return is the demo table's mean, 0.317 (the
/// six cells `[[1, 0], [0.9, -1], [0, 1]]` averaged), within four of its standard errors. At
/// λ 1 the bases learn and nothing is noted.
#[test]
fn a_run_that_learned_nothing_says_so_beside_a_random_pair() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let (ok, text) = outcome(&rpgc_in(d, &["train", "ad_rpg", "--out", "r"]));
    assert!(ok, "{text}");
    let note =
        text.lines().find(|l| l.contains("did not learn")).unwrap_or_else(|| panic!("{text}"));
    assert!(note.contains("lambda = 0.25") && note.contains("781 updates"), "{note}");
    let random = note.split("uniform random ").nth(1).expect("random pair");
    let numbers: Vec<f64> = (random.split(|c: char| !(c.is_ascii_digit() || c == '.')))
        .filter_map(|s| s.parse().ok())
        .collect();
    let [mean, se, ..] = numbers[..] else { panic!("{note}") };
    let exact = (1.0 + 0.0 + 0.9 - 1.0 + 0.0 + 1.0) / 6.0;
    assert!((mean - exact).abs() < 4.0 * se, "{mean} ± {se} against {exact}");
    let args = ["train", "ad_rpg", "--out", "s", "--set", "lambda=1"];
    let (ok, text) = outcome(&rpgc_in(d, &args));
    assert!(ok && !text.contains("did not learn"), "{text}");
}
