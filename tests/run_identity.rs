//! Runs and evaluations known by their content: a study never reports a run dir that holds
//! another run than its file asks for (edited budget, params, config, a shared `--out`), an
//! evaluation is recomputed when any of its inputs changes, a resume accepts any path to the
//! same fixed agent and refuses an edited game file, and a finished run resumed keeps its
//! summary. Paths are no part of a run: a moved study folder or a resume from another folder
//! finds the same runs, and a spec edited only in comments or layout is the same spec. A cut
//! or edited evaluation CSV beside its cache key is evaluated again.

mod common;
use common::{rpgc, rpgc_in, spec, text};

use std::path::{Path, PathBuf};
use std::process::Output;

/// A two-wave study (a self-play victim, an AP-RPG attack loading it) with `updates` per
/// run, `episodes` per evaluation and `extra` fields on the attack group.
fn study(dir: &Path, name: &str, updates: usize, episodes: usize, extra: &str) -> PathBuf {
    let file = dir.join(format!("{name}.ron"));
    let text = format!(
        r#"Study(
    title: "two waves",
    env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: {updates}, episodes: {episodes}, config: {{"num_envs": 8, "hidden": [8]}})}},
    runs: [
        Group(name: "sp", spec: "{}", seeds: [0]),
        Group(name: "ap_rpg", spec: "{}", seeds: [0], load: {{"victim": ["sp:p"]}}{extra}),
    ],
    evaluations: [Within(name: "attack", groups: ["ap_rpg"], row: "victim", col: "adversary")],
    tables: [Attack(title: "attack", evals: ["attack"])],
)"#,
        spec("sp"),
        spec("ap_rpg")
    );
    std::fs::write(&file, text).unwrap();
    file
}

fn run(file: &Path, out: &Path, more: &[&str]) -> Output {
    let mut args = vec!["study", "run", file.to_str().unwrap(), "--quiet"];
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(more);
    rpgc(&args)
}

/// `rpgc study CMD DIR/g.ron --out OUT`.
fn study_g(dir: &Path, out: &Path, cmd: &str) -> Output {
    rpgc(&["study", cmd, dir.join("g.ron").to_str().unwrap(), "--out", out.to_str().unwrap()])
}

fn modified(path: &Path) -> std::time::SystemTime {
    path.metadata().unwrap().modified().unwrap()
}

#[test]
fn an_edited_group_is_refused_with_its_differences_and_retrained_on_request() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let first = study(tmp.path(), "s", 3, 8, "");
    let o = run(&first, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let edited = study(tmp.path(), "s", 3, 8, r#", set: {"eps": 0.3}"#);
    for cmd in ["run", "report"] {
        let o = rpgc(&["study", cmd, edited.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{cmd}: {t}");
        assert!(t.contains("ap_rpg-victim-sp-s0") && t.contains("param `eps`"), "{cmd}: {t}");
        assert!(t.contains("--retrain-stale"), "{cmd}: {t}");
        assert!(!t.contains(" sp-s0 ("), "the victim is unchanged: {t}");
    }
    let status =
        rpgc(&["study", "status", edited.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    let st = text(&status);
    assert!(st.contains("1 stale"), "{st}");
    // The stale run is listed as stale, never as done, and not counted among the done.
    let line = st.lines().find(|l| l.contains("ap_rpg-victim-sp-s0")).unwrap_or_default();
    assert!(line.contains("stale") && !line.contains("done"), "{st}");
    assert!(st.contains("1 done, 0 partial, 0 not started, 1 stale"), "{st}");
    let victim_marker = out.join("runs/sp-s0/study-done.json");
    let before = modified(&victim_marker);
    let o = run(&edited, &out, &["--retrain-stale"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(modified(&victim_marker), before, "the unchanged victim is not retrained");
    let record = std::fs::read_to_string(out.join("runs/ap_rpg-victim-sp-s0/run.json")).unwrap();
    assert!(record.contains("\"eps\": 0.3"), "{record}");
}

#[test]
fn more_updates_resume_finished_runs_and_retrain_what_loaded_them() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run(&study(tmp.path(), "s", 3, 8, ""), &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let longer = study(tmp.path(), "s", 5, 8, "");
    let o = run(&longer, &out, &[]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("its source run sp-s0 trains further"), "{t}");
    let o = run(&longer, &out, &["--retrain-stale"]);
    assert!(o.status.success(), "{}", text(&o));
    for id in ["sp-s0", "ap_rpg-victim-sp-s0"] {
        let m = std::fs::read_to_string(out.join("runs").join(id).join("metrics.jsonl")).unwrap();
        assert_eq!(m.lines().count(), 5, "{id} trained to the new budget");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("5 updates each"), "{report}");
    // Fewer updates than a finished run has: another run.
    let shorter = study(tmp.path(), "s", 4, 8, "");
    let t = text(&run(&shorter, &out, &[]));
    assert!(t.contains("updates: the run has 5, the study asks for 4"), "{t}");
}

#[test]
fn two_studies_sharing_an_out_do_not_reuse_each_others_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run(&study(tmp.path(), "a", 3, 8, ""), &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let other = study(tmp.path(), "b", 3, 8, r#", config: {"ent_coef": 0.05}"#);
    let t = text(&run(&other, &out, &[]));
    assert!(t.contains("config `ent_coef`"), "{t}");
}

#[test]
fn an_evaluation_is_recomputed_when_its_inputs_change() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run(&study(tmp.path(), "s", 3, 8, ""), &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let csv = out.join("eval/attack.csv");
    let episodes_column = |path: &Path| -> Vec<String> {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let at = header.iter().position(|h| *h == "episodes").expect("an episodes column");
        lines.map(|l| l.split(',').nth(at).unwrap().to_string()).collect()
    };
    assert!(episodes_column(&csv).iter().all(|e| e == "8"));
    // Same inputs: read back, not evaluated again.
    let before = modified(&csv);
    let o = rpgc(&[
        "study",
        "report",
        tmp.path().join("s.ron").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(modified(&csv), before, "an unchanged evaluation is read from its CSV");
    // More episodes: evaluated again.
    let more = study(tmp.path(), "s", 3, 16, "");
    let o = rpgc(&["study", "report", more.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(episodes_column(&csv).iter().all(|e| e == "16"), "{:?}", episodes_column(&csv));
    // A corrupted checkpoint is noticed although the evaluation is cached.
    let ck = out.join("runs/ap_rpg-victim-sp-s0/checkpoints/latest.safetensors");
    let mut bytes = std::fs::read(&ck).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0x55;
    std::fs::write(&ck, bytes).unwrap();
    let o = rpgc(&["study", "report", more.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("hash"), "{}", text(&o));
}

fn train(dir: &Path, args: &[&str]) -> Output {
    let mut all = vec!["train"];
    all.extend(args);
    all.push("--quiet");
    rpgc_in(dir, &all)
}

#[test]
fn resuming_a_finished_run_keeps_its_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("r");
    let o = out.to_str().unwrap();
    let first =
        train(tmp.path(), &[&spec("sp"), "--env", "matrix:demo", "--updates", "3", "--out", o]);
    assert!(first.status.success(), "{}", text(&first));
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let again = train(
        tmp.path(),
        &[&spec("sp"), "--env", "matrix:demo", "--updates", "3", "--out", o, "--resume"],
    );
    assert!(again.status.success(), "{}", text(&again));
    assert_eq!(std::fs::read_to_string(out.join("summary.json")).unwrap(), summary);
}

#[test]
fn a_fixed_agent_is_known_by_its_checkpoint_not_its_path() {
    let tmp = tempfile::tempdir().unwrap();
    let victim = tmp.path().join("victim");
    let v = train(
        tmp.path(),
        &[&spec("sp"), "--env", "matrix:demo", "--updates", "2", "--out", "victim"],
    );
    assert!(v.status.success(), "{}", text(&v));
    let attack = |load: &str, resume: bool| {
        let mut args =
            vec![spec("ap_rpg"), "--env".into(), "matrix:demo".into(), "--updates".into()];
        args.extend(["4".into(), "--out".into(), "attack".into(), "--load".into(), load.into()]);
        if resume {
            args.push("--resume".into());
        }
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        train(tmp.path(), &refs)
    };
    let o = attack("victim=victim", false);
    assert!(o.status.success(), "{}", text(&o));
    let abs = format!("victim={}", victim.display());
    let o = attack(&abs, true);
    assert!(o.status.success(), "the same victim by another path: {}", text(&o));
}

#[test]
fn a_game_file_is_known_by_its_content() {
    let tmp = tempfile::tempdir().unwrap();
    let game = tmp.path().join("game.ron");
    std::fs::write(&game, "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    let env = "matrix:game.ron";
    let o = train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "2", "--out", "r"]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(&game, "(common: [[0.0, 1.0], [1.0, 0.0]])").unwrap();
    let o =
        train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "4", "--out", "r", "--resume"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("env game file"), "{}", text(&o));
    let o = rpgc_in(tmp.path(), &["eval", "r"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("is not the game"), "{}", text(&o));
}

/// A game file edited only in comments and layout, or with its table spelled another way
/// (`payoffs` for the equal `common`), is the game the run was trained on: `--resume`
/// continues it, `eval` plays it and a study finds its run current. A changed payoff is not.
#[test]
fn a_game_file_edited_in_comments_or_layout_is_the_same_game() {
    let tmp = tempfile::tempdir().unwrap();
    let game = tmp.path().join("game.ron");
    std::fs::write(&game, "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    let env = "matrix:game.ron";
    let o = train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "2", "--out", "r"]);
    assert!(o.status.success(), "{}", text(&o));
    let relaid = "// the coordination game\n(\n    common: [\n        [1.0, 0.0],\n        \
                  [0.0, 1.0],\n    ],\n)\n";
    std::fs::write(&game, relaid).unwrap();
    let o =
        train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "3", "--out", "r", "--resume"]);
    assert!(o.status.success(), "comments and layout: {}", text(&o));
    std::fs::write(&game, "(payoffs: [[(1.0, 1.0), (0.0, 0.0)], [(0.0, 0.0), (1.0, 1.0)]])")
        .unwrap();
    let o =
        train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "4", "--out", "r", "--resume"]);
    assert!(o.status.success(), "the same table as payoffs: {}", text(&o));
    let o = rpgc_in(tmp.path(), &["eval", "r"]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(&game, "(common: [[1.0, 0.0], [0.0, 0.5]])").unwrap();
    let o =
        train(tmp.path(), &[&spec("sp"), "--env", env, "--updates", "5", "--out", "r", "--resume"]);
    assert_eq!(o.status.code(), Some(1), "a changed payoff: {}", text(&o));
    assert!(text(&o).contains("env game file"), "{}", text(&o));
}

#[test]
fn a_study_reads_a_game_file_relative_to_itself() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("studies");
    std::fs::create_dir_all(dir.join("games")).unwrap();
    std::fs::write(dir.join("games/g.ron"), "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    let file = dir.join("g.ron");
    let body = format!(
        r#"Study(title: "g", env: "matrix:games/g.ron",
    budgets: {{"smoke": Budget(updates: 2, episodes: 8, config: {{"num_envs": 8, "hidden": [8]}})}},
    runs: [Group(name: "sp", spec: "{}", seeds: [0])],
    evaluations: [Population(name: "pop", groups: ["sp"])],
    tables: [Population(title: "pop", eval: "pop")])"#,
        spec("sp")
    );
    std::fs::write(&file, body).unwrap();
    // Run from a folder where `games/g.ron` does not exist.
    let out = tmp.path().join("out");
    let o = run(&file, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
}

/// An evaluation CSV cut to its header, with a row deleted or a value edited beside its
/// matching cache key, is evaluated again: the report comes out as before, the CSV too.
#[test]
fn a_cut_or_edited_evaluation_csv_is_evaluated_again() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let file = study(tmp.path(), "s", 3, 8, "");
    let o = run(&file, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    let csvs: Vec<PathBuf> = std::fs::read_dir(out.join("eval"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    assert!(csvs.len() >= 2, "the attack and the random pair: {csvs:?}");
    for csv in &csvs {
        let whole = std::fs::read_to_string(csv).unwrap();
        let header = whole.lines().next().unwrap();
        let first_row = whole.lines().nth(1).unwrap();
        // The row with its `mean` value replaced by 99.0.
        let cols: Vec<&str> = header.split(',').collect();
        let at = cols.iter().position(|c| *c == "mean").expect("a mean column");
        let mut edited: Vec<String> = first_row.split(',').map(String::from).collect();
        edited[at] = "99.0".into();
        let damaged = [
            format!("{header}\n"),
            whole.replacen(&format!("{first_row}\n"), "", 1),
            whole.replacen(first_row, &edited.join(","), 1),
        ];
        for (k, bad) in damaged.iter().enumerate() {
            assert_ne!(bad, &whole, "damage {k} of {}", csv.display());
            std::fs::write(csv, bad).unwrap();
            let o =
                rpgc(&["study", "report", file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
            assert!(o.status.success(), "{}", text(&o));
            assert_eq!(
                std::fs::read_to_string(out.join("report.md")).unwrap(),
                report,
                "damage {k} of {}",
                csv.display()
            );
            assert_eq!(std::fs::read_to_string(csv).unwrap(), whole, "damage {k}: evaluated again");
        }
    }
}

/// Moving the study folder (its game file with it) keeps every run current: the env is
/// known by its game's content, not by the path that names it, and a game file or spec
/// edited only in comments or layout is the same input.
#[test]
fn a_moved_study_folder_finds_its_runs_current() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("first");
    std::fs::create_dir_all(dir.join("games")).unwrap();
    std::fs::write(dir.join("games/g.ron"), "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg"), dir.join("sp.rpg"))
        .unwrap();
    let body = r#"Study(title: "g", env: "matrix:games/g.ron",
    budgets: {"smoke": Budget(updates: 2, episodes: 8, config: {"num_envs": 8, "hidden": [8]})},
    runs: [Group(name: "sp", spec: "sp.rpg", seeds: [0])],
    evaluations: [Population(name: "pop", groups: ["sp"])],
    tables: [Population(title: "pop", eval: "pop")])"#;
    std::fs::write(dir.join("g.ron"), body).unwrap();
    let out = tmp.path().join("out");
    let o = run(&dir.join("g.ron"), &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    let moved = tmp.path().join("moved");
    std::fs::rename(&dir, &moved).unwrap();
    let o = study_g(&moved, &out, "status");
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("1 done") && !text(&o).contains("stale"), "{}", text(&o));
    let o = study_g(&moved, &out, "report");
    assert!(o.status.success(), "{}", text(&o));
    // A game file that gains a comment and a new layout is the same game.
    let game = "// the coordination game\n(common: [\n  [1.0, 0.0],\n  [0.0, 1.0],\n])\n";
    std::fs::write(moved.join("games/g.ron"), game).unwrap();
    let o = study_g(&moved, &out, "status");
    assert!(text(&o).contains("1 done") && !text(&o).contains("stale"), "{}", text(&o));
    // A spec edited in comments and layout only asks for the same run.
    let spec_text = std::fs::read_to_string(moved.join("sp.rpg")).unwrap();
    let relaid = format!("// the same spec, laid out anew\n{}\n\n", spec_text.replace(" ", "   "));
    std::fs::write(moved.join("sp.rpg"), relaid).unwrap();
    let o = study_g(&moved, &out, "status");
    assert!(text(&o).contains("1 done") && !text(&o).contains("stale"), "{}", text(&o));
    // An edit that changes what the spec computes is still another run.
    std::fs::write(moved.join("sp.rpg"), spec_text.replace(": 1", ": 0.5")).unwrap();
    let o = study_g(&moved, &out, "status");
    assert!(text(&o).contains("1 stale"), "{}", text(&o));
}

/// `train --resume` from another folder, naming the same game file and spec by other paths,
/// continues the run; a spec edited only in comments and layout resumes too.
#[test]
fn a_resume_from_another_folder_or_of_a_relaid_spec_continues_the_run() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    std::fs::create_dir_all(a.join("sub")).unwrap();
    std::fs::write(a.join("game.ron"), "(common: [[1.0, 0.0], [0.0, 1.0]])").unwrap();
    std::fs::copy(Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg"), a.join("sp.rpg"))
        .unwrap();
    let o = train(&a, &["sp.rpg", "--env", "matrix:game.ron", "--updates", "2", "--out", "r"]);
    assert!(o.status.success(), "{}", text(&o));
    let o = train(
        &a.join("sub"),
        &[
            "../sp.rpg",
            "--env",
            "matrix:../game.ron",
            "--updates",
            "3",
            "--out",
            "../r",
            "--resume",
        ],
    );
    assert!(o.status.success(), "from another folder: {}", text(&o));
    let spec_text = std::fs::read_to_string(a.join("sp.rpg")).unwrap();
    std::fs::write(a.join("sp.rpg"), format!("// a comment\n\n{spec_text}\n// another\n")).unwrap();
    let o = train(
        &a,
        &["sp.rpg", "--env", "matrix:game.ron", "--updates", "4", "--out", "r", "--resume"],
    );
    assert!(o.status.success(), "a spec edited in comments only: {}", text(&o));
    let m = std::fs::read_to_string(a.join("r/metrics.jsonl")).unwrap();
    assert_eq!(m.lines().count(), 4);
    std::fs::write(a.join("sp.rpg"), spec_text.replace(": 1", ": 0.5")).unwrap();
    let o = train(
        &a,
        &["sp.rpg", "--env", "matrix:game.ron", "--updates", "5", "--out", "r", "--resume"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("spec text"), "{}", text(&o));
}
