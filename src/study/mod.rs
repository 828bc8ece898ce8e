//! Studies: an experiment of the paper as one file. A study plans many `rpgc train` runs (one
//! process and one deterministic run dir each, CleanRL style), launches and resumes them in
//! dependency order, evaluates their agents against each other and writes a report.
//!
//! [`file`] is the study file, [`plan`] expands and checks it, [`identity`] knows a run dir
//! holds the run the plan asks for, [`runner`] launches the runs,
//! [`report`] writes `report.md`, the CSVs and the figures.

pub mod figures;
pub mod file;
pub mod identity;
pub mod plan;
pub mod report;
pub mod runner;
pub mod slurm;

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
    /// Training or evaluation code refused.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] crate::train::TrainError),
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

/// Write `bytes` to `path` through a temp file and a rename, so a kill leaves the old file or
/// the new one, never half of one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), StudyError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| StudyError::io(dir, e))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).map_err(|e| StudyError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| StudyError::io(path, e))
}
