//! Studies: an experiment of the paper as one file. A study plans many `rpgc train` runs (one
//! process and one deterministic run dir each, CleanRL style), launches and resumes them in
//! dependency order, evaluates their agents against each other and writes a report.
//!
//! [`file`](mod@file) is the study file, [`plan`] expands and checks it, `identity` knows a run dir
//! holds the run the plan asks for, [`runner`] launches the runs,
//! [`report`] writes `report.md`, the CSVs and the figures, [`publish`] copies a finished
//! study's report with its runs' final policies where a clone can re-render it.

pub mod claims;
pub(crate) mod figures;
pub mod file;
pub(crate) mod identity;
pub mod plan;
pub mod publish;
pub mod report;
pub(crate) mod results;
pub mod runner;
pub(crate) mod slurm;

use std::path::Path;

pub use plan::{Plan, PlannedRun};

/// A study that cannot be planned, run or reported.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum StudyError {
    /// The study file is wrong: the file, the field and what is wrong.
    #[error("{file}: {field}{sep}{reason}", sep = if field.is_empty() { "" } else { ": " })]
    #[diagnostic(code(rpgc::study::file))]
    File {
        /// The study file.
        file: String,
        /// The field, e.g. `runs[2].load.victim`.
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A run failed; its log says why.
    #[error("run {id} failed ({status}); its log: {log}")]
    #[diagnostic(code(rpgc::study::run))]
    Run {
        /// Run id.
        id: String,
        /// Exit status.
        status: String,
        /// Log file.
        log: String,
    },
    /// A file of the study's output could not be read or written.
    #[error("{path}: {reason}")]
    #[diagnostic(code(rpgc::study::io))]
    Io {
        /// The file.
        path: String,
        /// What happened.
        reason: String,
    },
    /// A planned run no longer plans (its spec, env or config changed).
    #[error("{dir}: cannot plan run {run}: {source}")]
    #[diagnostic(code(rpgc::study::io))]
    Unplannable {
        /// The run's dir.
        dir: String,
        /// The run's id.
        run: String,
        /// Why it does not plan.
        source: Box<crate::run::PlanError>,
    },
    /// Training or evaluation code refused.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] crate::train::TrainError),
    /// A run dir could not be read or written.
    #[error(transparent)]
    #[diagnostic(transparent)]
    RunDir(#[from] crate::run::RunError),
    /// An evaluation failed.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Eval(#[from] crate::eval::EvalError),
}

impl From<crate::io::WriteError> for StudyError {
    fn from(e: crate::io::WriteError) -> Self {
        StudyError::Io { path: e.path, reason: e.reason }
    }
}

impl StudyError {
    /// An error of `field` of study file `file`.
    pub fn at(file: &Path, field: &str, reason: impl Into<String>) -> Self {
        StudyError::File {
            file: file.display().to_string(),
            field: field.to_string(),
            reason: reason.into(),
        }
    }

    /// An I/O error on `path`.
    pub fn io(path: &Path, e: impl std::fmt::Display) -> Self {
        StudyError::Io { path: path.display().to_string(), reason: e.to_string() }
    }
}

/// [`crate::io::write_atomic`] into the study's output folders, made when missing.
///
/// # Errors
/// A folder cannot be made or the file cannot be written, naming it.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), StudyError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| StudyError::io(dir, e))?;
    }
    Ok(crate::io::write_atomic(path, bytes)?)
}

/// `path` with its links and `.`/`..` resolved, whether or not it exists yet: its longest
/// existing prefix canonicalized, the rest appended component by component.
///
/// # Errors
/// A prefix that exists but cannot be canonicalized (a dangling link, no permission).
pub fn resolve(path: &Path) -> Result<std::path::PathBuf, StudyError> {
    use std::path::Component;
    let absolute = std::path::absolute(path).map_err(|e| StudyError::io(path, e))?;
    let mut existing = absolute.as_path();
    let mut rest: Vec<Component<'_>> = Vec::new();
    while existing.symlink_metadata().is_err() {
        let Some(parent) = existing.parent() else { break };
        rest.extend(existing.components().next_back());
        existing = parent;
    }
    let mut resolved = std::fs::canonicalize(existing).map_err(|e| StudyError::io(existing, e))?;
    for c in rest.into_iter().rev() {
        match c {
            Component::ParentDir => {
                resolved.pop();
            }
            Component::Normal(name) => resolved.push(name),
            _ => {}
        }
    }
    Ok(resolved)
}

/// Make the child `command` will start die with this process (SIGTERM when its parent
/// exits, on Linux): a killed `study run` must not leave trainers holding their run dirs'
/// locks. Elsewhere the command is unchanged.
pub(crate) fn die_with_parent(command: &mut std::process::Command) -> &mut std::process::Command {
    #[cfg(target_os = "linux")]
    {
        use std::os::unix::process::CommandExt as _;
        let parent = std::process::id();
        // SAFETY: the closure runs in the forked child before exec and calls only the
        // async-signal-safe `prctl` and `getppid`.
        unsafe {
            command.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent may have died between the fork and the prctl. (No allocation
                // here: this runs between fork and exec.)
                if libc::getppid() as u32 != parent {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                Ok(())
            })
        };
    }
    command
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resolve_follows_links_and_dot_dots_of_paths_that_do_not_exist_yet() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().canonicalize().unwrap();
        std::fs::create_dir(root.join("out")).unwrap();
        std::fs::create_dir(root.join("elsewhere")).unwrap();
        std::os::unix::fs::symlink(root.join("elsewhere"), root.join("out/link")).unwrap();
        assert_eq!(resolve(&root.join("out/runs/a")).unwrap(), root.join("out/runs/a"));
        assert_eq!(resolve(&root.join("out/runs/../../x")).unwrap(), root.join("x"));
        assert_eq!(
            resolve(&root.join("out/link/new/file")).unwrap(),
            root.join("elsewhere/new/file")
        );
    }
}
