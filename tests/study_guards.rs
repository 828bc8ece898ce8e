//! `rpgc study` refuses what would escape its output folder, run a shell word, be silently
//! overridden or blow up later: unsafe swept strings (every value, not only the first),
//! links out of `--out`, keys the runner sets itself, zero or huge evaluation episodes,
//! agents, series and seats the runs do not have, sweep points pooled as if they were seeds.
//! Enum config keys read as in `--config`; a killed study takes its trainers with it.

mod common;
use common::{flat, rpgc, spec, study_refused, text, BIN, ROOT};

use std::path::{Path, PathBuf};
use std::process::Command;

/// A one-budget matrix study around `runs`, with `extra` fields after them.
fn study(budget: &str, runs: &str, extra: &str) -> String {
    format!(
        r#"Study(title: "t", env: "matrix:demo", budgets: {{"smoke": Budget({budget})}}, runs: [{runs}], {extra})"#
    )
}

fn sp_group(fields: &str) -> String {
    format!(r#"Group(name: "g", spec: "{}", seeds: [0], {fields})"#, spec("sp"))
}

#[test]
fn a_swept_string_that_would_leave_the_output_folder_is_refused_at_any_position() {
    let body = study(
        "updates: 1",
        &sp_group(r#"sweep: {"config.ent_coef": [0.01, "q/../../../../X"]}"#),
        "",
    );
    let tmp = study_refused(&body, "runs[0].sweep.config.ent_coef[1]", "cannot name a run");
    assert!(!tmp.path().join("X").exists());
    let body = study("updates: 1", &sp_group(r#"sweep: {"config.ent_coef": ["$(id>PWNED)"]}"#), "");
    study_refused(&body, "runs[0].sweep.config.ent_coef[0]", "cannot name a run");
    // A second value of a config sweep is read like the first.
    let body = study("updates: 1", &sp_group(r#"sweep: {"config.num_envs": [8, -3]}"#), "");
    study_refused(&body, "runs[0].sweep.config.num_envs[1]", "");
    // A second value of a param sweep must be a number the spec compiles with.
    let ad = |values: &str| {
        let g = format!(
            r#"Group(name: "g", spec: "{}", seeds: [0], sweep: {{"set.n": {values}}})"#,
            spec("ad")
        );
        study("updates: 1", &g, "")
    };
    study_refused(&ad(r#"[2, "x"]"#), "runs[0].sweep.set.n[1]", "numbers");
    study_refused(&ad("[2, 2.5]"), "runs[0].sweep.set.n[1]", "");
}

#[test]
fn evaluation_and_figure_names_cannot_leave_the_output_folder() {
    let body = study(
        "updates: 1",
        &sp_group(""),
        r#"evaluations: [Population(name: "../../evil", groups: ["g"])]"#,
    );
    study_refused(&body, "evaluations[0].name", "cannot name");
    let body = study(
        "updates: 1",
        &sp_group(""),
        r#"figures: [Curves(name: "/tmp/evil", rows: [("g", Series(group: "p|p (inner)"))])]"#,
    );
    study_refused(&body, "figures[0].name", "cannot name");
}

#[test]
fn keys_the_runner_sets_itself_are_refused() {
    for fields in [
        r#"config: {"updates": 5}"#,
        r#"config: {"seed": 3}"#,
        r#"sweep: {"config.seed": [1, 2]}"#,
        r#"sweep: {"config.updates": [1, 2]}"#,
    ] {
        study_refused(
            &study("updates: 1", &sp_group(fields), ""),
            "runs[0]",
            "set by the study itself",
        );
    }
    study_refused(
        &study(r#"updates: 1, config: {"seed": 2}"#, &sp_group(""), ""),
        "budgets.smoke.config.seed",
        "set by the study itself",
    );
    // The budget's config would override the swept key in every run.
    study_refused(
        &study(
            r#"updates: 1, config: {"ent_coef": 0.1}"#,
            &sp_group(r#"sweep: {"config.ent_coef": [0.01, 0.02]}"#),
            "",
        ),
        "runs[0].sweep.config.ent_coef",
        "the budget's config sets `ent_coef`",
    );
    // A key that is not a key cannot smuggle a second one into the config file.
    study_refused(
        &study("updates: 1", &sp_group(r#"config: {"num_envs: 4, hidden": [8]}"#), ""),
        "runs[0].config",
        "not a config key",
    );
}

#[test]
fn zero_or_huge_evaluation_episodes_are_refused_before_training() {
    study_refused(
        &study("updates: 1, episodes: 0", &sp_group(""), ""),
        "budgets.smoke.episodes",
        "at least 1",
    );
    study_refused(
        &study("updates: 1, episodes: 1000000000000", &sp_group(""), ""),
        "budgets.smoke.episodes",
        "GiB",
    );
}

#[test]
fn agents_series_and_seats_the_runs_do_not_have_are_refused_before_training() {
    let within = |row: &str| {
        format!(r#"evaluations: [Within(name: "w", groups: ["g"], row: "{row}", col: "p")]"#)
    };
    study_refused(
        &study("updates: 1", &sp_group(""), &within("nobody")),
        "evaluations[0].row",
        "no agent `nobody`",
    );
    let curves =
        |series: &str| format!(r#"figures: [Curves(name: "c", rows: [("g", Series({series}))])]"#);
    study_refused(
        &study("updates: 1", &sp_group(""), &curves(r#"group: "q|q (inner)""#)),
        "figures[0].rows[0]",
        "no series `q|q (inner)`",
    );
    study_refused(
        &study("updates: 1", &sp_group(""), &curves(r#"group: "p|p (inner)", seat: 7"#)),
        "figures[0].rows[0]",
        "seat 7",
    );
    let training = r#"tables: [Training(title: "t", rows: [("g", Series(group: "p|q (inner)"))])]"#;
    study_refused(&study("updates: 1", &sp_group(""), training), "tables[0].rows[0]", "no series");
}

/// A study of one tiny self-play run, written into `dir`; returns (file, out).
fn tiny_study(dir: &Path, fields: &str, updates: usize) -> (PathBuf, PathBuf) {
    let file = dir.join("tiny.ron");
    let budget = format!(
        r#"updates: {updates}, episodes: 4, config: {{"num_envs": 4, "hidden": [4], "checkpoint_every": 1}}"#
    );
    std::fs::write(&file, study(&budget, &sp_group(fields), "")).unwrap();
    (file, dir.join("out"))
}

#[test]
fn enum_config_keys_are_written_as_in_a_config_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(
        tmp.path(),
        r#"config: {"activation": Relu, "base_optimizer": adam}, sweep: {"config.critic_optimizer": [sgd, adam]}"#,
        1,
    );
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", flat(&o));
    let run = out.join("runs/g-critic_optimizersgd-s0");
    let config = std::fs::read_to_string(run.join("config.ron")).unwrap();
    assert!(config.contains("activation: Relu"), "{config}");
    assert!(config.contains("base_optimizer: adam"), "{config}");
    assert!(config.contains("critic_optimizer: sgd"), "{config}");
    assert!(out.join("runs/g-critic_optimizeradam-s0").is_dir());
}

#[test]
fn a_run_dir_linked_out_of_the_output_folder_is_neither_written_nor_deleted() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(tmp.path(), "", 1);
    let outside = tmp.path().join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    std::fs::write(outside.join("precious.txt"), "keep").unwrap();
    std::fs::create_dir_all(out.join("runs")).unwrap();
    std::os::unix::fs::symlink(&outside, out.join("runs/g-s0")).unwrap();
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    let msg = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{msg}");
    assert!(msg.contains("outside the study's output folder"), "{msg}");
    assert_eq!(std::fs::read_to_string(outside.join("precious.txt")).unwrap(), "keep");
    assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 1, "nothing written outside");
    assert!(out.join("runs/g-s0").symlink_metadata().unwrap().file_type().is_symlink());
}

fn alive(pid: u32) -> bool {
    // A zombie has exited; only its parent's wait is missing.
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .is_ok_and(|s| !s.rsplit(')').next().unwrap_or("").trim_start().starts_with('Z'))
}

#[test]
fn a_killed_study_takes_its_trainers_with_it() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(tmp.path(), "", 1_000_000);
    let mut parent = Command::new(BIN)
        .args(["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .current_dir(ROOT)
        .spawn()
        .unwrap();
    let lock = out.join("runs/g-s0/run.lock");
    let mut trainer = None;
    for _ in 0..1200 {
        trainer = std::fs::read_to_string(&lock).ok().and_then(|t| {
            t.lines().find_map(|l| l.strip_prefix("pid ")).and_then(|p| p.parse::<u32>().ok())
        });
        if trainer.is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let trainer = trainer.expect("the trainer took its run dir's lock");
    assert!(alive(trainer));
    parent.kill().unwrap();
    parent.wait().unwrap();
    let mut gone = false;
    for _ in 0..200 {
        if !alive(trainer) {
            gone = true;
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    if !gone {
        let _ = Command::new("kill").args(["-KILL", &trainer.to_string()]).status();
    }
    assert!(gone, "the trainer {trainer} outlived its study");
}

/// A budget whose `groups` names none would run nothing and report 0 runs without a word:
/// refused, naming the field.
#[test]
fn a_budget_of_no_groups_is_refused() {
    study_refused(
        &study("updates: 1, groups: []", &sp_group(""), ""),
        "budgets.smoke.groups",
        "names no group",
    );
}

/// A study over two λ × two base rates, two seeds each: four sweep points.
fn swept_study(claim: &str) -> String {
    let group = format!(
        r#"Group(name: "g", spec: "{}", seeds: [0, 1], set: {{"eps": 0.0}}, sweep: {{"set.lambda": [0.5, 1.0], "config.base_lr": [0.01, 0.1]}})"#,
        spec("ad_rpg")
    );
    let extra = format!(
        r#"evaluations: [Population(name: "pop", groups: ["g"])],
        tables: [Training(title: "Training", rows: [("g", Series(group: "b[0]|b[0] (outer)"))]),
                 Population(title: "Population", eval: "pop")],
        figures: [Curves(name: "curves", rows: [("g", Series(group: "b[0]|b[0] (outer)"))]), Bars(name: "bars", eval: "pop")],
        claims: [{claim}]"#
    );
    study(r#"updates: 2, episodes: 4, config: {"num_envs": 4, "hidden": [4]}"#, &group, &extra)
}

#[test]
fn a_sweep_keeps_its_points_apart_in_every_table_and_a_claim_names_its_point() {
    let claim = |group: &str| {
        format!(
            r#"Claim(name: "c", paper: "p", holds: Compare(Population(eval: "pop", group: "{group}", stat: SelfPlay), Above, Value(-10.0)))"#
        )
    };
    // A claim on the swept group as a whole would pool four points as if they were seeds.
    let body = swept_study(&claim("g"));
    study_refused(&body, "claims[0]", "`g[base_lr=0.01, lambda=0.5]`");
    // A point that does not exist is named as such, with the points that do.
    study_refused(
        &swept_study(&claim("g[base_lr=0.3, lambda=0.5]")),
        "claims[0]",
        "selects no run",
    );

    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("swept.ron");
    std::fs::write(&file, swept_study(&claim("g[base_lr=0.1, lambda=1.0]"))).unwrap();
    let out = tmp.path().join("out");
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let section = |title: &str| {
        let at = md.find(&format!("## {title}")).unwrap_or_else(|| panic!("no {title}:\n{md}"));
        let rest = &md[at + 3..];
        rest[..rest.find("\n## ").unwrap_or(rest.len())].to_string()
    };
    for title in ["Training", "Population"] {
        let body = section(title);
        for point in [
            "base_lr=0.01, lambda=0.5",
            "base_lr=0.01, lambda=1.0",
            "base_lr=0.1, lambda=0.5",
            "base_lr=0.1, lambda=1.0",
        ] {
            let row = body
                .lines()
                .find(|l| l.contains(&format!("g[{point}]")))
                .unwrap_or_else(|| panic!("{title}: no row for {point}:\n{body}"));
            // Each point's row holds its own two seeds, never the other points' runs.
            assert!(row.contains("s0 ") && row.contains("s1 ") && !row.contains("s2"), "{row}");
        }
    }
    assert!(md.contains("g[base_lr=0.1, lambda=1.0]"), "the claim names its point:\n{md}");
}

/// An evaluation's CSV or a figure's files shared with another's (or with the random
/// baseline's `eval/random*.csv`, or on a case-insensitive disk) would be overwritten or
/// fail only after training: refused when the study is read, naming the field.
#[test]
fn colliding_evaluation_and_figure_names_are_refused_before_training() {
    let pop = |name: &str| format!(r#"Population(name: "{name}", groups: ["g"])"#);
    let evals = |names: &[&str]| {
        let list: Vec<String> = names.iter().map(|n| pop(n)).collect();
        study("updates: 1", &sp_group(""), &format!("evaluations: [{}]", list.join(", ")))
    };
    study_refused(&evals(&["random"]), "evaluations[0].name", "random baseline");
    study_refused(&evals(&["pop", "random-matrix-demo"]), "evaluations[1].name", "random baseline");
    study_refused(&evals(&["pop", "pop"]), "evaluations[1].name", "evaluations[0]");
    study_refused(&evals(&["pop", "Pop"]), "evaluations[1].name", "case");
    let figures = |figs: &str| {
        study(
            "updates: 1",
            &sp_group(""),
            &format!(r#"evaluations: [{}], figures: [{figs}]"#, pop("pop")),
        )
    };
    study_refused(
        &figures(r#"Heatmap(name: "hm", eval: "pop"), Bars(name: "hm", eval: "pop")"#),
        "figures[1].name",
        "figures[0]",
    );
    study_refused(
        &figures(r#"Heatmap(name: "hm", eval: "pop"), Episodes(name: "hm.svg", eval: "pop")"#),
        "figures[1].name",
        "figures/hm.svg",
    );
    study_refused(
        &figures(r#"Heatmap(name: "HM", eval: "pop"), Bars(name: "hm", eval: "pop")"#),
        "figures[1].name",
        "case",
    );
}

/// A folder or file inside a run dir replaced by a link out of `--out` (here the
/// checkpoints, then the metrics) is never written through: `study run` refuses, naming it.
#[test]
fn a_link_inside_a_run_dir_is_never_written_through() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(tmp.path(), "", 1);
    let args = ["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    let o = rpgc(&args);
    assert!(o.status.success(), "{}", flat(&o));
    let run = out.join("runs/g-s0");
    for name in ["checkpoints", "metrics.jsonl"] {
        let outside = tmp.path().join(format!("outside-{name}"));
        std::fs::rename(run.join(name), &outside).unwrap();
        std::os::unix::fs::symlink(&outside, run.join(name)).unwrap();
        let snapshot = |p: &Path| -> Vec<(PathBuf, Vec<u8>)> {
            if p.is_file() {
                return vec![(p.to_path_buf(), std::fs::read(p).unwrap())];
            }
            let mut all: Vec<_> = std::fs::read_dir(p)
                .unwrap()
                .map(|e| {
                    let e = e.unwrap().path();
                    let bytes = std::fs::read(&e).unwrap();
                    (e, bytes)
                })
                .collect();
            all.sort();
            all
        };
        let before = snapshot(&outside);
        // More updates: the run would be resumed and write its checkpoint and metrics.
        tiny_study(tmp.path(), "", 2);
        let o = rpgc(&args);
        let msg = flat(&o);
        assert_eq!(o.status.code(), Some(1), "{msg}");
        assert!(msg.contains(&run.join(name).display().to_string()), "names the link: {msg}");
        assert!(msg.contains("symbolic link"), "{msg}");
        assert_eq!(snapshot(&outside), before, "nothing written outside");
        std::fs::remove_file(run.join(name)).unwrap();
        std::fs::rename(&outside, run.join(name)).unwrap();
        tiny_study(tmp.path(), "", 1);
    }
}

/// A folder at a run's place that holds files rpgc did not write (and no checkpoint) is not
/// deleted: `study run` refuses, naming it; a folder of rpgc's own files only (a run killed
/// before its first checkpoint) is still replaced.
#[test]
fn a_run_folder_holding_files_rpgc_did_not_write_is_not_deleted() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(tmp.path(), "", 1);
    let args = ["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    let run = out.join("runs/g-s0");
    std::fs::create_dir_all(run.join("sub")).unwrap();
    std::fs::write(run.join("important.csv"), "keep").unwrap();
    std::fs::write(run.join("sub/data.bin"), "keep").unwrap();
    let o = rpgc(&args);
    let msg = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{msg}");
    assert!(msg.contains(&run.display().to_string()), "names the folder: {msg}");
    assert!(msg.contains("important.csv"), "names a file: {msg}");
    assert_eq!(std::fs::read_to_string(run.join("important.csv")).unwrap(), "keep");
    assert_eq!(std::fs::read_to_string(run.join("sub/data.bin")).unwrap(), "keep");
    // Only rpgc's files, no checkpoint: a run killed early; replaced by a fresh one.
    std::fs::remove_dir_all(&run).unwrap();
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(run.join("metrics.jsonl"), "").unwrap();
    std::fs::write(run.join("run.json"), "{}").unwrap();
    let o = rpgc(&args);
    assert!(o.status.success(), "{}", flat(&o));
    assert!(run.join("checkpoints/latest.safetensors").is_file());
}

/// `study status` only reads: it neither makes nor rewrites the runs' config files.
#[test]
fn study_status_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = tiny_study(tmp.path(), "", 1);
    let run = ["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"];
    let o = rpgc(&run);
    assert!(o.status.success(), "{}", flat(&o));
    let config = out.join("configs/g-s0.ron");
    std::fs::write(&config, "// edited by hand\n").unwrap();
    let status = ["study", "status", file.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let o = rpgc(&status);
    assert!(o.status.success(), "{}", flat(&o));
    assert!(flat(&o).contains("1 done"), "{}", flat(&o));
    assert_eq!(std::fs::read_to_string(&config).unwrap(), "// edited by hand\n");
    std::fs::remove_dir_all(out.join("configs")).unwrap();
    let o = rpgc(&status);
    assert!(o.status.success(), "{}", flat(&o));
    assert!(!out.join("configs").exists(), "no config file made");
}

/// A victim and an attack loading it, `updates` each, written into `dir`; returns (file, out).
fn victim_and_attack(dir: &Path, updates: usize) -> (PathBuf, PathBuf) {
    let file = dir.join("pair.ron");
    let budget = format!(
        r#"updates: {updates}, episodes: 4, config: {{"num_envs": 4, "hidden": [4], "checkpoint_every": 1}}"#
    );
    let runs = format!(
        r#"Group(name: "sp", spec: "{}", seeds: [0]), Group(name: "ap", spec: "{}", seeds: [0], load: {{"victim": ["sp:p"]}})"#,
        spec("sp"),
        spec("ap_rpg")
    );
    std::fs::write(&file, study(&budget, &runs, "")).unwrap();
    (file, dir.join("out"))
}

/// The status line of run `id` in `study status`'s wave list.
fn status_line<'a>(status: &'a str, id: &str) -> &'a str {
    let line = status.lines().find(|l| l.trim_start().starts_with(&format!("{id} ")));
    line.unwrap_or_else(|| panic!("no line for {id}: {status}"))
}

/// `study status` and `study report` read one survey of the runs: once the budget's updates
/// are raised, no run is listed as done (the victim resumes; the attack, whose victim's
/// checkpoint will change, is stale), and the report's count of runs not finished is what
/// status does not call done or stale.
#[test]
fn status_and_report_agree_once_the_updates_are_raised() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = victim_and_attack(tmp.path(), 1);
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let done = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(done.status.success(), "{}", flat(&done));
    let st = flat(&rpgc(&["study", "status", f, "--out", o]));
    assert!(st.contains("2 runs: 2 done, 0 partial, 0 not started;"), "{st}");
    victim_and_attack(tmp.path(), 2);
    let st = rpgc(&["study", "status", f, "--out", o]);
    assert!(st.status.success(), "{}", flat(&st));
    let st = text(&st);
    let victim = status_line(&st, "sp-s0");
    assert!(victim.contains("trained 1 of 2 updates"), "{victim}");
    assert!(!victim.contains(" done"), "{victim}");
    let attack = status_line(&st, "ap-victim-sp-s0");
    assert!(attack.contains("stale"), "{attack}");
    assert!(flat(&rpgc(&["study", "status", f, "--out", o]))
        .contains("2 runs: 0 done, 1 partial, 0 not started, 1 stale;"));
    let report = rpgc(&["study", "report", f, "--out", o]);
    let msg = flat(&report);
    assert_eq!(report.status.code(), Some(1), "{msg}");
    assert!(msg.contains("1 runs are not finished (sp-s0"), "{msg}");
}

/// Updates, scales and sweeps that would train or plan without end are refused when the study
/// is read, naming the field: at most `MAX_UPDATES` updates per run, a finite positive scale
/// keeping them so, at most `MAX_RUNS` planned runs.
#[test]
fn updates_scales_and_sweeps_past_their_bounds_are_refused() {
    study_refused(
        &study("updates: 18446744073709551615", &sp_group(""), ""),
        "budgets.smoke.updates",
        "at most 100000000",
    );
    study_refused(
        &study("updates: 2", &sp_group(r#"updates: {"smoke": 100000001}"#), ""),
        "runs[0].updates.smoke",
        "at most 100000000",
    );
    study_refused(&study("updates: 2", &sp_group("scale: 1e300"), ""), "runs[0].scale", "at most");
    study_refused(&study("updates: 2", &sp_group("scale: inf"), ""), "runs[0].scale", "positive");
    let values: Vec<String> = (0..1000).map(|i| format!("{}", i + 1)).collect();
    let sweep = format!(
        r#"sweep: {{"config.num_envs": [{0}], "config.checkpoint_every": [{0}]}}"#,
        values.join(", ")
    );
    let started = std::time::Instant::now();
    study_refused(&study("updates: 2", &sp_group(&sweep), ""), "runs[0].sweep", "100000 runs");
    assert!(started.elapsed().as_secs() < 30, "refused at once: {:?}", started.elapsed());
}

/// A run id too long for a file name (a long sweep value such as `hidden`) is refused when the
/// study is read, naming the group, before any folder is made.
#[test]
fn a_run_id_too_long_for_a_file_name_is_refused_before_anything_is_written() {
    let widths = vec!["8"; 150].join(", ");
    let sweep = format!(r#"sweep: {{"config.hidden": [[{widths}]]}}"#);
    study_refused(&study("updates: 1", &sp_group(&sweep), ""), "runs[0]", "at most 200 characters");
}

/// A group's `label` names it in every table and figure of the report (Training and
/// Population tables, Bars and Curves), as in heatmaps and Attack tables; a swept group's
/// rows keep their points after the label.
#[test]
fn a_group_label_names_the_group_in_every_table_and_figure() {
    let group = format!(
        r#"Group(name: "g", label: "Self|play", spec: "{}", seeds: [0], sweep: {{"config.base_lr": [0.01, 0.1]}})"#,
        spec("sp")
    );
    let extra = r#"evaluations: [Population(name: "pop", groups: ["g"])],
        tables: [Training(title: "Training", rows: [("g", Series(group: "p|p (inner)"))]),
                 Population(title: "Population", eval: "pop")],
        figures: [Curves(name: "curves", rows: [("g", Series(group: "p|p (inner)"))]), Bars(name: "bars", eval: "pop")]"#;
    let body =
        study(r#"updates: 2, episodes: 4, config: {"num_envs": 4, "hidden": [4]}"#, &group, extra);
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("labelled.ron");
    std::fs::write(&file, body).unwrap();
    let out = tmp.path().join("out");
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    for title in ["## Training", "## Population"] {
        let at = md.find(title).unwrap_or_else(|| panic!("no {title}:\n{md}"));
        let section = &md[at..];
        let section = &section[..section[3..].find("\n## ").map_or(section.len(), |e| e + 3)];
        for point in ["base_lr=0.01", "base_lr=0.1"] {
            // The label, its `|` escaped so the table keeps its columns.
            let row = format!("| Self\\|play[{point}] |");
            assert!(section.contains(&row), "{title}: no row {row}:\n{section}");
        }
        assert!(!section.contains("| g["), "{title} names the group, not its label:\n{section}");
    }
    for figure in ["curves.svg", "bars.svg"] {
        let svg = std::fs::read_to_string(out.join("figures").join(figure)).unwrap();
        assert!(svg.contains("Self|play[base_lr=0.01]"), "{figure} shows the label");
    }
}

/// A group name too long for a file name is refused when the study is read, naming the
/// group, before any folder is made (it is part of every run id).
#[test]
fn a_group_name_too_long_for_a_file_name_is_refused_before_anything_is_written() {
    let group =
        format!(r#"Group(name: "{}", spec: "{}", seeds: [0])"#, "g".repeat(240), spec("sp"));
    study_refused(&study("updates: 1", &group, ""), "runs[0]", "at most 200 characters");
}

/// A name a study file looks up and does not find is refused with the nearest one it could
/// mean: groups, evaluations, agents of `Within` and of `load`, series labels, `set` params
/// and the budget.
#[test]
fn mistyped_names_in_a_study_are_refused_with_the_nearest_one() {
    let selfplay = format!(r#"Group(name: "selfplay", spec: "{}", seeds: [0])"#, spec("sp"));
    let pop =
        |groups: &str| format!(r#"evaluations: [Population(name: "pop", groups: [{groups}])]"#);
    study_refused(
        &study("updates: 1", &selfplay, &pop(r#""selfpaly""#)),
        "evaluations[0]",
        "no group `selfpaly` (did you mean `selfplay`?)",
    );
    let table =
        format!(r#"{}, tables: [Population(title: "t", eval: "ppo")]"#, pop(r#""selfplay""#));
    study_refused(
        &study("updates: 1", &selfplay, &table),
        "tables[0]",
        "no evaluation `ppo` (did you mean `pop`?)",
    );
    let within = r#"evaluations: [Within(name: "w", groups: ["selfplay"], row: "q", col: "p")]"#;
    study_refused(
        &study("updates: 1", &selfplay, within),
        "evaluations[0].row",
        "no agent `q` (did you mean `p`?)",
    );
    let curves =
        r#"figures: [Curves(name: "c", rows: [("selfplay", Series(group: "p|p (innr)"))])]"#;
    study_refused(
        &study("updates: 1", &selfplay, curves),
        "figures[0].rows[0]",
        "`p|p (innr)` is not a return series (did you mean `p|p (inner)`?)",
    );
    let attack = |load: &str| {
        format!(
            r#"{selfplay}, Group(name: "attack", spec: "{}", seeds: [0], load: {{{load}}})"#,
            spec("ap_rpg")
        )
    };
    study_refused(
        &study("updates: 1", &attack(r#""victim": ["selfpaly"]"#), ""),
        "runs[1].load.victim",
        "no group `selfpaly` in this study to load from (did you mean `selfplay`?)",
    );
    study_refused(
        &study("updates: 1", &attack(r#""victm": ["selfplay"]"#), ""),
        "runs[1].load.victm",
        "has no fixed agent `victm` (did you mean `victim`?)",
    );
    let ad =
        format!(r#"Group(name: "g", spec: "{}", seeds: [0], set: {{"lamda": 0.5}})"#, spec("ad"));
    study_refused(&study("updates: 1", &ad, ""), "runs[0].set", "did you mean `lambda`?");
    // The budget a command line names.
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("s.ron");
    std::fs::write(&file, study("updates: 1", &selfplay, "")).unwrap();
    let o = rpgc(&["study", "status", file.to_str().unwrap(), "--budget", "smok"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(flat(&o).contains("no budget `smok` (did you mean `smoke`?)"), "{}", flat(&o));
}

#[test]
fn a_training_return_counted_with_reward_shaping_is_not_compared_with_an_evaluation() {
    // Overcooked trains with its dense shaping rewards (factor 1 by default), which training
    // returns count and evaluations do not.
    let claim = |side: &str| {
        format!(
            r#"Study(title: "t", env: "overcooked:cramped_room", budgets: {{"smoke": Budget(updates: 1)}},
            runs: [{}], evaluations: [Population(name: "pop", groups: ["g"])],
            claims: [Claim(name: "c", paper: "p", holds: Compare(Training(group: "g", series: Series(group: "p|p (inner)")), Above, {side}))])"#,
            sp_group("")
        )
    };
    study_refused(&claim("Random(metric: Return)"), "claims[0]", "reward shaping");
    study_refused(
        &claim("Population(eval: \"pop\", group: \"g\", stat: SelfPlay, metric: Return)"),
        "claims[0]",
        "counts the game's reward alone",
    );
    // Without shaping the same comparison stands: it reaches the run, which then fails for a
    // reason of its own (or trains), not this check.
    let unshaped = claim("Random(metric: Return)").replace(
        "Budget(updates: 1)",
        r#"Budget(updates: 1, config: {"shaped_reward_factor": 0.0})"#,
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("s.ron");
    std::fs::write(&file, unshaped).unwrap();
    let out = Command::new(BIN)
        .args(["study", "status"])
        .arg(&file)
        .args(["--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
}

#[test]
fn a_learning_budget_must_be_one_of_the_study_budgets() {
    let body = study("updates: 1", &sp_group(""), r#"learning_budget: "smal""#);
    study_refused(&body, "learning_budget", "no budget `smal`");
}
