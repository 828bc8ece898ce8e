//! One study-file input, checked the way `rpgc study status` handles it: shared by the
//! cargo-fuzz target (`fuzz/fuzz_targets/study.rs`, nightly) and the seeded stable driver
//! (`tests/fuzz_study.rs`, an ignored test), so both exercise the same calls.
//!
//! The file is written into a temp `studies/` folder whose `../specs` is the repository's, so
//! the shipped studies' relative spec paths resolve; its `--out` is a temp folder that exists
//! and is empty, so `status` surveys a real (empty) study folder. Any result or error is
//! fine; a panic, a stack overflow or a hang is a finding.

use std::path::{Path, PathBuf};

use rpgc::study::{file, plan, runner};

/// A temp root kept for the process's life: `specs` (a link to the repository's),
/// `studies/fuzz.ron` (the input) and `out/` (the study's `--out`).
pub struct Root {
    _dir: tempfile::TempDir,
    /// Where each input is written.
    pub study: PathBuf,
    /// The study's `--out`.
    pub out: PathBuf,
}

impl Root {
    /// Make the temp root; `repo` is the repository's root folder.
    pub fn new(repo: &Path) -> Root {
        let dir = tempfile::tempdir().expect("temp dir");
        let specs = repo.join("specs").canonicalize().expect("specs");
        std::os::unix::fs::symlink(specs, dir.path().join("specs")).expect("link specs");
        std::fs::create_dir(dir.path().join("studies")).expect("studies dir");
        let out = dir.path().join("out");
        std::fs::create_dir(&out).expect("out dir");
        let study = dir.path().join("studies/fuzz.ron");
        Root { _dir: dir, study, out }
    }
}

/// How far an input got, for the stable driver's bookkeeping.
#[allow(dead_code)] // the cargo-fuzz target ignores it
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Reached {
    /// Not UTF-8, or the file was refused when read.
    Refused,
    /// Read, but refused when planned.
    Read,
    /// Planned: train arguments made and the status table computed.
    Planned,
}

/// Run one input: read, plan (at `smoke`, else the file's first budget), every run's
/// `rpgc train` arguments, and the status table over the temp `--out`.
pub fn run(root: &Root, data: &[u8]) -> Reached {
    if std::str::from_utf8(data).is_err() {
        return Reached::Refused;
    }
    std::fs::write(&root.study, data).expect("write the study file");
    let Ok(study) = file::read(&root.study) else { return Reached::Refused };
    // `--budget smoke` is the default; a file without it is planned at its first budget.
    let budget = if study.budgets.contains_key("smoke") {
        "smoke".to_string()
    } else {
        match study.budgets.keys().next() {
            Some(b) => b.clone(),
            None => return Reached::Read,
        }
    };
    let Ok(plan) = plan::plan(&root.study, &budget, Some(&root.out)) else { return Reached::Read };
    for i in 0..plan.runs.len() {
        let _ = runner::train_args(&plan, i, runner::TrainFrom::Scratch);
    }
    let _ = runner::status(&plan);
    // `status` is read-only: the temp `--out` must still be empty.
    let left = std::fs::read_dir(&root.out).expect("read out").count();
    assert_eq!(left, 0, "study status wrote into --out");
    Reached::Planned
}
