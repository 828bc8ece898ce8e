//! `rpgc study`: every shipped study runs at `smoke` and reports (report structure, CSV
//! columns, figures); an interrupted study resumes without redoing finished runs and resumes a
//! partial one from its checkpoint; broken study files are refused before anything runs.

mod common;
use common::{rpgc, spec, study_refused, text, tree, BIN, ROOT};

use std::path::{Path, PathBuf};
use std::process::Command;

/// Run `studies/NAME.ron` at smoke into a temp dir and check what the report holds.
fn smoke(name: &str) {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join(name);
    let file = format!("studies/{name}.ron");
    let o = rpgc(&[
        "study",
        "run",
        &file,
        "--budget",
        "smoke",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{name}: {}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let report = out.join("report.md");
    assert_eq!(
        stdout.lines().last(),
        Some(format!("report: {}", report.display()).as_str()),
        "the run ends with the report's path"
    );
    let md = std::fs::read_to_string(&report).expect("report.md");
    assert!(md.starts_with("# "), "{md}");
    // Every smoke report says it is a pipeline check before anything else.
    let banner = md.find("**A pipeline check, not a result.**");
    assert!(banner.is_some_and(|at| at < md.find("## ").unwrap_or(0)), "{name}: no banner");
    assert!(md.contains("## Figures") && md.contains("## Data"), "{md}");
    let study = std::fs::read_to_string(Path::new(ROOT).join(&file)).unwrap();
    // Every table title of the study is a section with a filled table.
    for line in study.lines() {
        let t = line.trim_start();
        let kinds = [
            "Training(title: \"",
            "Attack(title: \"",
            "Population(title: \"",
            "Policies(title: \"",
        ];
        if let Some(rest) = kinds.iter().find_map(|k| t.strip_prefix(k)) {
            let title = &rest[..rest.find('"').unwrap()];
            let at = md
                .find(&format!("## {title}"))
                .unwrap_or_else(|| panic!("{name}: no table {title}"));
            let body = &md[at..];
            // Below five seeds a cell is each seed's value: `s0 0.123`.
            assert!(body.contains("s0 "), "{name}: table {title} has no measured cell:\n{body}");
        }
    }
    if study.contains("claims: [") {
        assert!(md.contains("## Claims") && md.contains("**"), "{name}: no computed verdicts");
    }
    let training = common::training_csv(&out);
    assert!(training.starts_with("group,run,seed,update,series,seat,return\n"));
    assert!(training.lines().count() > 1);
    let evals = out.join("eval");
    for entry in std::fs::read_dir(&evals).into_iter().flatten() {
        let path = entry.unwrap().path();
        // Beside each CSV, its cache key (`NAME.key.json`).
        if path.extension().is_none_or(|e| e != "csv") {
            continue;
        }
        let csv = std::fs::read_to_string(path).unwrap();
        let mut lines = csv.lines();
        assert_eq!(lines.next(), Some(rpgc::eval::CSV_COLUMNS));
        let rows: Vec<&str> = lines.collect();
        assert!(!rows.is_empty());
        for r in rows {
            let f: Vec<&str> = r.split(',').collect();
            assert_eq!(f.len(), 13, "{r}");
            assert!(f[5] == "row_first" || f[5] == "row_second", "{r}");
            assert!(f[11].parse::<usize>().unwrap() > 0, "finished episodes: {r}");
        }
    }
    if name == "storm_diversity" {
        cached_evaluations_are_checked_against_their_content(&file, &out, &md);
    }
    for line in study.lines() {
        for kind in ["Curves(name: \"", "Heatmap(name: \"", "Bars(name: \""] {
            if let Some(rest) = line.trim_start().strip_prefix(kind) {
                let stem = &rest[..rest.find('"').unwrap()];
                for ext in ["svg", "png"] {
                    let f = out.join("figures").join(format!("{stem}.{ext}"));
                    assert!(f.metadata().map(|m| m.len() > 0).unwrap_or(false), "{}", f.display());
                }
                if kind.starts_with("Heatmap") {
                    // Its cells average both seatings, and its axes say so.
                    let svg = out.join("figures").join(format!("{stem}.svg"));
                    let svg = std::fs::read_to_string(svg).unwrap_or_default();
                    assert!(svg.contains("row agent (both seats)"), "{name}: {stem}'s axes");
                }
            }
        }
        if let Some(rest) = line.trim_start().strip_prefix("Episodes(name: \"") {
            let folder = format!("figures/{}/", &rest[..rest.find('"').unwrap()]);
            // Every GIF the report links exists and is a GIF; the folder has at least one.
            let links: Vec<&str> = md
                .split("(")
                .filter_map(|l| l.split(')').next())
                .filter(|l| l.starts_with(&folder))
                .collect();
            assert!(!links.is_empty(), "{name}: no episode GIF linked from {folder}");
            for link in &links {
                let bytes = std::fs::read(out.join(link)).unwrap_or_default();
                assert!(bytes.starts_with(b"GIF89a"), "{name}: {link} is no GIF");
            }
            // Under each GIF, which episode it is and why; each pair from its own seed.
            let seeds: Vec<&str> = md
                .lines()
                .filter(|l| l.contains(&format!("]({folder}")))
                .map(|l| {
                    let at = md.find(l).unwrap() + l.len() + 1;
                    let why = md[at..].lines().next().unwrap_or_default();
                    assert!(why.contains("nearest to the pair's measured means"), "{name}: {why}");
                    let seed = why.split("of evaluation seed ").nth(1).unwrap_or_default();
                    seed.split(':').next().unwrap_or_default()
                })
                .collect();
            let distinct: std::collections::BTreeSet<&&str> = seeds.iter().collect();
            assert_eq!(distinct.len(), links.len(), "{name}: evaluation seeds {seeds:?}");
        }
    }
}

/// An evaluation CSV cut to its header (or edited) beside a matching cache key is evaluated
/// again, not read as the study's result: the report comes out as before.
fn cached_evaluations_are_checked_against_their_content(file: &str, out: &Path, md: &str) {
    let evals = out.join("eval");
    let mut cut = 0;
    for entry in std::fs::read_dir(&evals).expect("eval dir") {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "csv") {
            std::fs::write(&path, format!("{}\n", rpgc::eval::CSV_COLUMNS)).unwrap();
            cut += 1;
        }
    }
    assert!(cut >= 2, "the evaluation and the random pair: {cut}");
    let o = rpgc(&["study", "report", file, "--budget", "smoke", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let again = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert_eq!(again, md, "the report after re-evaluating the cut CSVs");
}

macro_rules! smoke_tests {
    ($($name:ident),*) => { $(#[test] fn $name() { smoke(stringify!($name)); })* };
}

smoke_tests!(
    matrix,
    storm_diversity,
    storm_sabotage,
    storm_attacks,
    storm_levers,
    overcooked_cramped,
    overcooked_attack,
    crossplay_grids
);

/// A two-wave study: a self-play victim, and an AP-RPG attack loading it.
fn two_wave_study(dir: &Path, victim_updates: usize) -> PathBuf {
    let file = dir.join("two_wave.ron");
    let text = format!(
        r#"Study(
    title: "two waves",
    env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: 4, episodes: 16, config: {{"num_envs": 8, "hidden": [8], "checkpoint_every": 1}})}},
    runs: [
        Group(name: "sp", spec: "{}", seeds: [0, 1], updates: {{"smoke": {victim_updates}}}),
        Group(name: "ap_rpg", spec: "{}", seeds: [0, 1], load: {{"victim": ["sp:p"]}}),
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

/// Train the self-play victim of seed 1 into `run` for 2 updates with a two-wave study's
/// config, as a kill after its second checkpoint leaves a run of 4 updates.
fn train_partial_victim(tmp: &Path, run: &Path) {
    let cfg = tmp.join("cfg.ron");
    std::fs::write(&cfg, "(checkpoint_every: 1, hidden: [8], num_envs: 8)").unwrap();
    let p = rpgc(&[
        "train",
        &spec("sp"),
        "--env",
        "matrix:demo",
        "--seed",
        "1",
        "--updates",
        "2",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(p.status.success(), "{}", text(&p));
}

fn first_metrics_line(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    text.lines().next().unwrap_or_default().to_string()
}

#[test]
fn an_interrupted_study_resumes_without_redoing_finished_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let file = two_wave_study(tmp.path(), 4);
    let out = tmp.path().join("out");
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let status = rpgc(&["study", "status", f, "--out", o]);
    assert!(status.status.success(), "{}", text(&status));
    assert!(text(&status).contains("0 done, 0 partial, 4 not started"), "{}", text(&status));
    // A partial run, as a kill after its second checkpoint leaves it: the victim of seed 1
    // trained for 2 of its 4 updates with the study's config.
    let partial = out.join("runs/sp-s1");
    train_partial_victim(tmp.path(), &partial);
    let partial_first = first_metrics_line(&partial);
    let st = text(&rpgc(&["study", "status", f, "--out", o]));
    assert!(st.contains("0 done, 1 partial, 3 not started"), "{st}");
    let run1 = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run1.status.success(), "{}", text(&run1));
    assert_eq!(
        first_metrics_line(&partial),
        partial_first,
        "the partial run was resumed, not redone"
    );
    let lines = std::fs::read_to_string(partial.join("metrics.jsonl")).unwrap().lines().count();
    assert_eq!(lines, 4, "resumed to the budget's updates");
    let st = text(&rpgc(&["study", "status", f, "--out", o]));
    assert!(st.contains("4 done, 0 partial, 0 not started"), "{st}");
    // Rerun: nothing is launched again (markers and run dirs untouched).
    let marker = out.join("runs/sp-s0/study-done.json");
    let before = marker.metadata().unwrap().modified().unwrap();
    let metrics_before =
        std::fs::read_to_string(out.join("runs/ap_rpg-victim-sp-s0/metrics.jsonl")).unwrap();
    let run2 = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run2.status.success(), "{}", text(&run2));
    assert_eq!(marker.metadata().unwrap().modified().unwrap(), before);
    let metrics_after =
        std::fs::read_to_string(out.join("runs/ap_rpg-victim-sp-s0/metrics.jsonl")).unwrap();
    assert_eq!(metrics_before, metrics_after, "a finished run is not redone");
}

#[test]
fn a_killed_study_finishes_on_rerun() {
    let tmp = tempfile::tempdir().unwrap();
    // Long victims so the kill lands while the first wave runs.
    let file = two_wave_study(tmp.path(), 400);
    let out = tmp.path().join("out");
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let mut child = {
        use std::os::unix::process::CommandExt;
        Command::new(BIN)
            .args(["study", "run", f, "--out", o, "--quiet", "--jobs", "1"])
            .current_dir(ROOT)
            .process_group(0)
            .spawn()
            .unwrap()
    };
    // Wait for the first victim's first checkpoint, then kill the study and its runs.
    let manifest = out.join("runs/sp-s0/checkpoints/latest.safetensors");
    for _ in 0..600 {
        if manifest.is_file() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let pgid = format!("-{}", child.id());
    let _ = Command::new("kill").args(["-KILL", "--", &pgid]).status();
    let _ = child.wait();
    let st = text(&rpgc(&["study", "status", f, "--out", o]));
    assert!(!st.contains("4 done"), "killed before the end: {st}");
    let run = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run.status.success(), "{}", text(&run));
    let st = text(&rpgc(&["study", "status", f, "--out", o]));
    assert!(st.contains("4 done, 0 partial, 0 not started"), "{st}");
    assert!(out.join("report.md").is_file());
}

fn study_with(runs: &str) -> String {
    format!(
        r#"Study(title: "t", env: "matrix:demo", budgets: {{"smoke": Budget(updates: 1)}}, runs: [{runs}])"#
    )
}

#[test]
fn an_unknown_spec_is_refused() {
    study_refused(
        &study_with(r#"Group(name: "a", spec: "nope.rpg", seeds: [0])"#),
        "runs[0].spec",
        "no spec file",
    );
}

#[test]
fn an_unknown_key_is_refused() {
    let g = format!(r#"Group(name: "a", spec: "{}", seeds: [0], colour: 3)"#, spec("sp"));
    study_refused(&study_with(&g), "colour", "");
    let g = format!(
        r#"Group(name: "a", spec: "{}", seeds: [0], config: {{"learning_rate": 0.1}})"#,
        spec("sp")
    );
    study_refused(&study_with(&g), "runs[0].config", "learning_rate");
}

#[test]
fn a_load_of_a_missing_run_is_refused() {
    let g = format!(
        r#"Group(name: "a", spec: "{}", seeds: [0], load: {{"victim": ["victims"]}})"#,
        spec("ap")
    );
    study_refused(&study_with(&g), "runs[0].load.victim", "no group `victims`");
    let g = format!(
        r#"Group(name: "v", spec: "{}", seeds: [0]), Group(name: "a", spec: "{}", seeds: [1], load: {{"victim": ["v"]}})"#,
        spec("sp"),
        spec("ap")
    );
    study_refused(&study_with(&g), "runs[1].load.victim", "has no run with");
}

#[test]
fn a_cycle_of_loads_is_refused() {
    let g = format!(
        r#"Group(name: "a", spec: "{0}", seeds: [0], load: {{"victim": ["b:adversary"]}}), Group(name: "b", spec: "{0}", seeds: [0], load: {{"victim": ["a:adversary"]}})"#,
        spec("ap")
    );
    study_refused(&study_with(&g), "load", "cycle through a, b");
}

#[test]
fn a_published_study_re_renders_its_report_from_its_published_runs_alone() {
    let tmp = tempfile::tempdir().unwrap();
    let file = two_wave_study(tmp.path(), 4);
    let (out, published) = (tmp.path().join("out"), tmp.path().join("published"));
    let (f, o, p) = (file.to_str().unwrap(), out.to_str().unwrap(), published.to_str().unwrap());
    let run = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run.status.success(), "{}", text(&run));
    let publish = rpgc(&["study", "publish", f, "--out", o, "--to", p]);
    assert!(publish.status.success(), "{}", text(&publish));
    // A published run is its record, config, spec, summary, marker, returns and policies.
    let victim = published.join("runs/sp-s0");
    let mut kept: Vec<String> = tree(&victim).keys().map(|k| k.display().to_string()).collect();
    kept.sort();
    assert_eq!(
        kept,
        [
            "checkpoints/latest.safetensors",
            "config.ron",
            "metrics.jsonl.gz",
            "run.json",
            "spec.rpg",
            "study-done.json",
            "summary.json"
        ]
    );
    let full = std::fs::metadata(out.join("runs/sp-s0/checkpoints/latest.safetensors")).unwrap();
    let slim = std::fs::metadata(victim.join("checkpoints/latest.safetensors")).unwrap();
    assert!(slim.len() < full.len(), "policies only: {} of {} bytes", slim.len(), full.len());
    // With the study's own folder gone, the published one re-renders the same report from
    // its runs, its evaluations read from the cache their checkpoints still key.
    std::fs::remove_dir_all(&out).unwrap();
    let before = tree(&published);
    let st = text(&rpgc(&["study", "status", f, "--out", p]));
    assert!(st.contains("4 done, 0 partial, 0 not started"), "{st}");
    let report = rpgc(&["study", "report", f, "--out", p]);
    assert!(report.status.success(), "{}", text(&report));
    let after = tree(&published);
    assert_eq!(after.keys().collect::<Vec<_>>(), before.keys().collect::<Vec<_>>());
    for (path, bytes) in &before {
        assert!(after[path] == *bytes, "{} changed when re-rendered", path.display());
    }
    let md = String::from_utf8_lossy(&after[Path::new("report.md")]).into_owned();
    assert!(md.contains("## attack"), "{md}");
    // Its agents are evaluated and loaded like any run's; training it further is refused.
    let grid = tmp.path().join("grid.csv");
    let eval =
        rpgc(&["eval", victim.to_str().unwrap(), "--envs", "8", "--csv", grid.to_str().unwrap()]);
    assert!(eval.status.success(), "{}", text(&eval));
    let cfg = tmp.path().join("cfg.ron");
    std::fs::write(&cfg, "(checkpoint_every: 1, hidden: [8], num_envs: 8)").unwrap();
    let (v, c) = (victim.to_str().unwrap(), cfg.to_str().unwrap());
    let sp = spec("sp");
    let resume = rpgc(&[
        "train",
        &sp,
        "--env",
        "matrix:demo",
        "--seed",
        "0",
        "--updates",
        "6",
        "--config",
        c,
        "--out",
        v,
        "--resume",
        "--quiet",
    ]);
    assert_eq!(resume.status.code(), Some(1), "{}", text(&resume));
    assert!(text(&resume).contains("final policies only"), "{}", text(&resume));
    // A published run the study no longer names goes at the next publication; a folder
    // there holding anything rpgc does not write stops it.
    let old = published.join("runs/dropped-s0");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::copy(victim.join("run.json"), old.join("run.json")).unwrap();
    let again = rpgc(&["study", "publish", f, "--out", p, "--to", p]);
    assert_eq!(again.status.code(), Some(1), "its own folder: {}", text(&again));
    let copy = tmp.path().join("copy");
    let c2 = copy.to_str().unwrap();
    let first = rpgc(&["study", "publish", f, "--out", p, "--to", c2]);
    assert!(first.status.success(), "{}", text(&first));
    std::fs::create_dir_all(copy.join("runs/dropped-s0")).unwrap();
    std::fs::copy(victim.join("run.json"), copy.join("runs/dropped-s0/run.json")).unwrap();
    // So do the figures and evaluations of an earlier report that this one does not write.
    std::fs::create_dir_all(copy.join("figures/episodes_dropped")).unwrap();
    std::fs::write(copy.join("figures/episodes_dropped/a--b.gif"), "GIF89a").unwrap();
    std::fs::write(copy.join("eval/dropped.csv"), "row_run\n").unwrap();
    let second = rpgc(&["study", "publish", f, "--out", p, "--to", c2]);
    assert!(second.status.success(), "{}", text(&second));
    assert!(!copy.join("runs/dropped-s0").exists(), "an earlier publication's run is removed");
    assert!(!copy.join("figures/episodes_dropped").exists(), "and its figures' folder");
    assert!(!copy.join("eval/dropped.csv").exists(), "and its evaluations");
    assert!(copy.join("report.md").is_file() && copy.join("figures").is_dir());
    std::fs::write(copy.join("figures/notes.txt"), "mine").unwrap();
    let kept = rpgc(&["study", "publish", f, "--out", p, "--to", c2]);
    assert_eq!(kept.status.code(), Some(1), "{}", text(&kept));
    assert!(text(&kept).contains("figures/notes.txt"), "{}", text(&kept));
    std::fs::remove_file(copy.join("figures/notes.txt")).unwrap();
    std::fs::create_dir_all(copy.join("runs/mine")).unwrap();
    std::fs::write(copy.join("runs/mine/data.csv"), "x").unwrap();
    let third = rpgc(&["study", "publish", f, "--out", p, "--to", c2]);
    assert_eq!(third.status.code(), Some(1), "{}", text(&third));
    assert!(copy.join("runs/mine/data.csv").is_file());
    // A folder holding anything else is not published into.
    let other = tmp.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let refused = rpgc(&["study", "publish", f, "--out", p, "--to", other.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(1), "{}", text(&refused));
    assert!(text(&refused).contains("notes.txt"), "{}", text(&refused));
    assert_eq!(std::fs::read_to_string(other.join("notes.txt")).unwrap(), "mine");
}

/// A study of two self-play runs, `sp-s0` finished and `sp-s1` stopped after 2 of its 4
/// updates with a record past its checkpoint (as a run still training leaves it).
fn study_with_a_partial_run(dir: &Path) -> (PathBuf, PathBuf) {
    let file = dir.join("so_far.ron");
    let study = format!(
        r#"Study(
    title: "so far",
    env: "matrix:demo",
    budgets: {{"smoke": Budget(updates: 4, episodes: 16, config: {{"num_envs": 8, "hidden": [8], "checkpoint_every": 1}})}},
    runs: [Group(name: "sp", spec: "{}", seeds: [0, 1])],
    evaluations: [Population(name: "pop", groups: ["sp"])],
    tables: [Training(title: "training", rows: [("sp", Series(group: "p|p (inner)"))])],
    claims: [Claim(name: "sp_learns", paper: "self-play learns", holds: Compare(Training(group: "sp", series: Series(group: "p|p (inner)")), Above, Random(metric: Return)))],
)"#,
        spec("sp")
    );
    std::fs::write(&file, study).unwrap();
    let out = dir.join("out");
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let run = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run.status.success(), "{}", text(&run));
    let partial = out.join("runs/sp-s1");
    std::fs::remove_dir_all(&partial).unwrap();
    std::fs::remove_file(out.join("report.md")).unwrap();
    train_partial_victim(dir, &partial);
    // The record of an update the checkpoint does not hold yet, with a return no update had.
    let metrics = partial.join("metrics.jsonl");
    let mut records = std::fs::read_to_string(&metrics).unwrap();
    let last = records.lines().last().unwrap().to_string();
    let ahead = last.replacen("\"update\":1,", "\"update\":2,", 1);
    assert_ne!(ahead, last, "{last}");
    records.push_str(&ahead);
    records.push('\n');
    std::fs::write(&metrics, records).unwrap();
    (file, out)
}

#[test]
fn a_partial_report_reads_unfinished_runs_at_their_checkpoint_and_says_so() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = study_with_a_partial_run(tmp.path());
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let st = text(&rpgc(&["study", "status", f, "--out", o]));
    assert!(st.contains("1 done, 1 partial, 0 not started"), "{st}");
    // The finished report waits, and names the partial one.
    let refused = rpgc(&["study", "report", f, "--out", o]);
    assert_eq!(refused.status.code(), Some(1), "{}", text(&refused));
    assert!(text(&refused).contains("--partial"), "{}", text(&refused));
    assert!(!out.join("report.md").exists());

    let so_far = rpgc(&["study", "report", f, "--out", o, "--partial"]);
    assert!(so_far.status.success(), "{}", text(&so_far));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let banner = "> **A partial report: 1 of its 2 runs are unfinished.** Each is read at its \
                  latest checkpoint: `sp-s1` at update 2 of 4.";
    assert!(md.contains(banner), "{md}");
    assert!(md.find(banner) < md.find("## "), "the banner opens the report");
    let claims: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("claims.json")).unwrap()).unwrap();
    assert_eq!(
        claims["unfinished"],
        serde_json::json!([{"run": "sp-s1", "trained": 2, "updates": 4}]),
        "{claims}"
    );
    // Records past the checkpoint are left out: the partial run's curve ends at update 1.
    let training = common::training_csv(&out);
    let s1_updates: Vec<&str> = (training.lines())
        .filter(|l| l.starts_with("sp,sp-s1,"))
        .map(|l| l.split(',').nth(3).unwrap())
        .collect();
    assert!(!s1_updates.is_empty(), "{training}");
    assert!(s1_updates.iter().all(|u| *u == "0" || *u == "1"), "{training}");
    assert!(training.lines().any(|l| l.starts_with("sp,sp-s0,0,3,")), "{training}");
    // The results table marks the report partial.
    let t = tmp.path().to_str().unwrap();
    let results = rpgc(&["study", "results", t, "--studies", t]);
    assert!(results.status.success(), "{}", text(&results));
    assert!(
        text(&results).contains("`smoke` (partial: 1 of 2 runs unfinished)"),
        "{}",
        text(&results)
    );

    // Once the run finishes, the finished report has no banner and no unfinished runs.
    let run = rpgc(&["study", "run", f, "--out", o, "--quiet"]);
    assert!(run.status.success(), "{}", text(&run));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(!md.contains("partial report"), "{md}");
    let claims = std::fs::read_to_string(out.join("claims.json")).unwrap();
    assert!(!claims.contains("unfinished"), "{claims}");
}

#[test]
fn a_partial_report_needs_every_run_started() {
    let tmp = tempfile::tempdir().unwrap();
    let (file, out) = study_with_a_partial_run(tmp.path());
    std::fs::remove_dir_all(out.join("runs/sp-s1")).unwrap();
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let refused = rpgc(&["study", "report", f, "--out", o, "--partial"]);
    assert_eq!(refused.status.code(), Some(1), "{}", text(&refused));
    assert!(text(&refused).contains("sp-s1"), "{}", text(&refused));
    assert!(!out.join("report.md").exists());
}
