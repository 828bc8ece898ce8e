//! Publishing a finished study: its report with a slim copy of every run it rests on, so a
//! clone holds the agents the claims are about and re-renders the report without training.
//!
//! `rpgc study publish FILE --budget B --to DIR` writes the report (evaluating what its
//! cache lacks), copies `report.md`, `claims.json`, `csv/training.csv.gz`, `eval/` and `figures/` into
//! `DIR`, and each run's published form ([`crate::run::Dir::publish`]: record, config,
//! spec, summary, final policies, returns) with its study marker into `DIR/runs/ID`. `DIR`
//! is then a study output folder like any other: `rpgc study report FILE --budget B --out
//! DIR` re-renders the same report there from the published runs (their checkpoints name the
//! checkpoints they came from, so the evaluation caches still hold), `rpgc play` and
//! `rpgc eval` read its runs, and `study run` refuses to train them further.

use std::path::{Path, PathBuf};

use super::plan::Plan;
use super::{write_output, StudyError};
use crate::run::{Dir, Keeper};

/// What a publication copies from the study's report, besides `runs/`: the report's own
/// outputs (the study's folder may hold more, such as a CSV an older version wrote).
const REPORT_ENTRIES: [&str; 5] =
    ["report.md", "claims.json", "csv/training.csv.gz", "eval", "figures"];

/// Publish finished study `plan` into `to`; returns the published report's path.
///
/// # Errors
/// The study is not finished (as `study report`), `to` holds anything a publication does not
/// write or lies inside the study's output folder, or a file cannot be read or written.
pub fn publish(plan: &Plan, to: &Path) -> Result<PathBuf, StudyError> {
    let out = super::resolve(&plan.out)?;
    let target = super::resolve(to)?;
    if target.starts_with(&out) || out.starts_with(&target) {
        return Err(StudyError::io(
            to,
            format!(
                "overlaps the study's output folder {}: publish into a folder of its own",
                plan.out.display()
            ),
        ));
    }
    refuse_foreign(plan, to)?;
    super::report::report(plan, super::report::Scope::Finished)?;
    for entry in REPORT_ENTRIES {
        copy_tree(&plan.out.join(entry), &to.join(entry))?;
    }
    for run in &plan.runs {
        let dest = to.join("runs").join(&run.id);
        std::fs::create_dir_all(&dest).map_err(|e| StudyError::io(&dest, e))?;
        let (from, dest) = (Dir::new(&run.dir), Dir::new(&dest));
        from.publish(&dest)?;
        from.copy_done_marker(&dest)?;
    }
    // The copy must be the study's runs where it lies: every one finished and current.
    let published = super::plan::plan(&plan.path, &plan.budget_name, Some(to))?;
    let survey = super::identity::survey(&published)?;
    if let Some(&i) = survey.unfinished().first() {
        return Err(StudyError::io(
            &published.runs[i].dir,
            "the published run is not found finished where it was written",
        ));
    }
    if !survey.stale.is_empty() {
        return Err(super::identity::refusal(&published, &survey.stale));
    }
    Ok(published.report_path())
}

/// Refuse a `to` that holds anything but an earlier publication of this study: entries
/// other than the report's and `runs/`, run folders the plan does not name holding
/// anything rpgc does not write (such folders holding only that are removed), or files in
/// the report's folders that this report does not write and no report writes (those a
/// report writes are removed, so a publication holds its own report's files alone).
fn refuse_foreign(plan: &Plan, to: &Path) -> Result<(), StudyError> {
    let names = |dir: &Path| -> Result<Vec<String>, StudyError> {
        match std::fs::read_dir(dir) {
            Ok(entries) => entries
                .map(|e| {
                    let e = e.map_err(|e| StudyError::io(dir, e))?;
                    Ok(e.file_name().to_string_lossy().into_owned())
                })
                .collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
            Err(e) => Err(StudyError::io(dir, e)),
        }
    };
    let mut foreign: Vec<String> = names(to)?
        .into_iter()
        .filter(|n| n != "runs" && !REPORT_ENTRIES.iter().any(|e| e.split('/').next() == Some(n)))
        .collect();
    let ids: Vec<&str> = plan.runs.iter().map(|r| r.id.as_str()).collect();
    // A run folder the plan no longer names (a group renamed or dropped since the last
    // publication) goes when it holds only what rpgc writes into a run; else it is the user's.
    let mut gone = Vec::new();
    for n in names(&to.join("runs"))?.into_iter().filter(|n| !ids.contains(&n.as_str())) {
        let dir = to.join("runs").join(&n);
        let ours = dir.symlink_metadata().is_ok_and(|m| m.is_dir())
            && Dir::new(&dir).foreign_entries(Keeper::Study)?.is_empty();
        if ours {
            gone.push(dir);
        } else {
            foreign.push(format!("runs/{n}"));
        }
    }
    // A figure or evaluation of the earlier publication that this report does not write
    // (a GIF of a pair the study file no longer plays) goes too, when it is of a kind a
    // report writes; anything else there is the user's.
    let mut left = Vec::new();
    for entry in REPORT_ENTRIES.iter().filter(|e| !e.contains('.')) {
        leftovers(&plan.out.join(entry), &to.join(entry), entry, &mut left, &mut foreign)?;
    }
    if foreign.is_empty() {
        for dir in gone {
            std::fs::remove_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
        }
        for file in left {
            std::fs::remove_file(&file).map_err(|e| StudyError::io(&file, e))?;
            // The folders it leaves empty go with it (a non-empty one stays).
            let mut dir = file.parent();
            while let Some(d) = dir.filter(|d| *d != to && std::fs::remove_dir(d).is_ok()) {
                dir = d.parent();
            }
        }
        return Ok(());
    }
    foreign.sort();
    Err(StudyError::io(
        to,
        format!(
            "holds what a publication of {} at `{}` does not write ({}): publish into an \
             empty folder",
            plan.path.display(),
            plan.budget_name,
            foreign.join(", ")
        ),
    ))
}

/// The files under the earlier publication's folder `to` (shown as `shown`) that the report's
/// folder `from` does not hold: into `ours` when their names end as a report's outputs do
/// (figures, GIFs, evaluation CSVs and their keys), into `foreign` otherwise.
fn leftovers(
    from: &Path,
    to: &Path,
    shown: &str,
    ours: &mut Vec<PathBuf>,
    foreign: &mut Vec<String>,
) -> Result<(), StudyError> {
    const OUTPUTS: [&str; 5] = [".png", ".svg", ".gif", ".csv", ".key.json"];
    let entries = match std::fs::read_dir(to) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(StudyError::io(to, e)),
    };
    for entry in entries {
        let entry = entry.map_err(|e| StudyError::io(to, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let (path, shown) = (entry.path(), format!("{shown}/{name}"));
        let kind = entry.file_type().map_err(|e| StudyError::io(&path, e))?;
        if kind.is_dir() {
            leftovers(&from.join(&name), &path, &shown, ours, foreign)?;
        } else if from.join(&name).symlink_metadata().is_err() {
            if kind.is_file() && OUTPUTS.iter().any(|ext| name.ends_with(ext)) {
                ours.push(path);
            } else {
                foreign.push(shown);
            }
        }
    }
    Ok(())
}

/// Copy file or folder `from` to `to`, each file atomically; a missing `from` copies nothing
/// (a report without figures has no `figures/`).
fn copy_tree(from: &Path, to: &Path) -> Result<(), StudyError> {
    let meta = match from.symlink_metadata() {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(StudyError::io(from, e)),
    };
    if meta.is_dir() {
        let mut entries: Vec<_> = std::fs::read_dir(from)
            .map_err(|e| StudyError::io(from, e))?
            .collect::<Result<_, _>>()
            .map_err(|e| StudyError::io(from, e))?;
        entries.sort_by_key(std::fs::DirEntry::file_name);
        for entry in entries {
            copy_tree(&entry.path(), &to.join(entry.file_name()))?;
        }
        return Ok(());
    }
    if !meta.is_file() {
        return Err(StudyError::io(from, "is neither a file nor a folder: not published"));
    }
    let bytes = std::fs::read(from).map_err(|e| StudyError::io(from, e))?;
    write_output(to, &bytes)
}
