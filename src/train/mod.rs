//! Training: the interpreter of compiled schedules ([`trainer`]), its configuration
//! ([`config`]) starting from the paper's per-family defaults ([`TrainingDefaults`]) and the
//! run's state between updates ([`state`]), and the one memory model by which a run too big
//! for `max_memory_gib` is refused ([`memory`]). Where a run lives on disk, and how it is started,
//! resumed and read back, is the next stage's, [`crate::run`].

pub mod config;
mod defaults;
pub mod memory;
pub mod state;
pub mod trainer;

use std::path::Path;

pub use config::{Config, ConfigFile, MaxGradNorm, Optimizer};
pub use defaults::TrainingDefaults;
pub use memory::{Footprint, MemoryError};
pub use state::{AgentRole, GroupSnapshot, TrainState};
pub use trainer::{CriticState, PhaseTimes, Trainer, UpdateMetrics};

use crate::env::EnvError;

/// Why training could not start, continue or finish.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum TrainError {
    /// The environment could not be made.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Env(#[from] EnvError),
    /// A network's parameters or a sampling step are inconsistent (a corrupt checkpoint, an
    /// env with no legal action).
    #[error(transparent)]
    #[diagnostic(code(rpgc::train::nn))]
    Nn(#[from] crate::nn::NnError),
    /// A file (config, checkpoint, manifest, spec) is unreadable or malformed.
    #[error("{path}: {reason}")]
    #[diagnostic(code(rpgc::train::file))]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A config value no run can use.
    #[error("config: `{field}` {why}")]
    #[diagnostic(code(rpgc::train::config))]
    Config {
        /// The config key (or, from Python, the argument) that holds it.
        field: String,
        /// What is wrong with its value.
        why: String,
    },
    /// The run would need more memory than `max_memory_gib` allows (the planner's refusal,
    /// with the same figures).
    #[error(transparent)]
    #[diagnostic(transparent)]
    Memory(#[from] MemoryError),
    /// `--reference` for an env family without a reference preset.
    #[error(
        "config: `{family}` has no reference preset (matrix, storm, overcooked and hanabi do)"
    )]
    #[diagnostic(code(rpgc::train::config))]
    NoReferencePreset {
        /// The env family.
        family: String,
    },
    /// The schedule is inconsistent (a bug of whoever built it).
    #[error("schedule: {0}")]
    #[diagnostic(code(rpgc::train::schedule))]
    Schedule(#[from] crate::compile::ScheduleError),
    /// A rollout group that starts where another group started the update could not be put
    /// there (the recorded envs or episodes do not fit it).
    #[error("schedule: group {group} from group {from}: {reason}")]
    #[diagnostic(code(rpgc::train::schedule))]
    GroupStart {
        /// The group that starts from another.
        group: usize,
        /// The group it starts from.
        from: usize,
        /// Why its recorded start does not fit.
        reason: String,
    },
    /// A saved state (a checkpoint's) does not fit this run's schedule and config.
    #[error("{0}")]
    #[diagnostic(code(rpgc::train::run_dir))]
    StateMismatch(String),
    /// A loss, gradient, parameter or optimizer state became NaN or infinite, or sampling
    /// found no action (a policy gone non-finite).
    #[error("update {update}: non-finite value in {term}; the last good checkpoint is kept")]
    #[diagnostic(code(rpgc::train::non_finite))]
    NonFinite {
        /// The update that failed.
        update: usize,
        /// The loss term or step.
        term: String,
    },
    /// Writing the run dir failed.
    #[error("cannot write {path}: {reason}")]
    #[diagnostic(code(rpgc::train::io))]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
}

impl From<crate::io::WriteError> for TrainError {
    fn from(e: crate::io::WriteError) -> Self {
        TrainError::Io { path: e.path, reason: e.reason }
    }
}

impl TrainError {
    /// A malformed-file error naming `path`.
    pub fn file(path: &Path, reason: impl Into<String>) -> Self {
        TrainError::File { path: path.display().to_string(), reason: reason.into() }
    }

    /// A write error naming `path`.
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        TrainError::Io { path: path.display().to_string(), reason: e.to_string() }
    }
}
