//! The run dir as its own stage, between the interpreter ([`crate::train`]) and everything
//! that reads a run back (eval, view, study, the CLI, Python): [`Dir`] knows every file a run
//! dir holds and reads and writes each as a typed value; the run's record ([`record`]), its
//! one checkpoint ([`checkpoint`]) and the lock of the process training in it ([`lock`]) sit
//! on a `Dir`; [`plan()`] turns a request into a typed [`Plan`], the driver ([`driver`]) starts,
//! resumes and observes a run, and [`TrainedPolicy`] is the one way to load a trained policy.

pub mod checkpoint;
pub mod dir;
pub mod driver;
pub mod lock;
pub mod plan;
pub mod record;
pub mod trained;

pub use checkpoint::Checkpoint;
pub use dir::{Dir, Keeper, PolicyPaths, ReturnCurves, Summary, CURVES_PERIOD};
pub use driver::{run, run_observed, Flow, Progress, ProgressBar, RunOptions, RunOutcome};
pub use plan::{
    plan, plan_with_config, EpsChoice, EpsSource, Plan, PlanError, PlanRequest, Report,
};
pub use record::RunRecord;
pub use trained::{AgentError, AgentSource, FixedLoad, RunPolicies, TrainedPolicy};

use std::path::Path;

use crate::train::TrainError;

/// Why a run could not be planned into, started, resumed, read back or finished.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum RunError {
    /// The interpreter failed (the env, a network, a non-finite update, a config).
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] TrainError),
    /// A file of a run dir (record, config, metrics, summary, checkpoint, lock) is
    /// unreadable or malformed.
    #[error("{path}: {reason}")]
    #[diagnostic(code(rpgc::train::file))]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// The run dir asked for does not fit the command: `--out` taken or no folder, `--resume`
    /// of another run, `--load` of an agent the spec has not as a fixed agent, or of a run
    /// trained on another env.
    #[error("{0}")]
    #[diagnostic(code(rpgc::train::run_dir))]
    Refused(String),
    /// `--load AGENT=RUN[:AGENT]` names no agent the source run keeps.
    #[error("--load {agent}: {source}")]
    #[diagnostic(code(rpgc::train::run_dir))]
    Load {
        /// The agent being loaded.
        agent: String,
        /// What is wrong with its source.
        source: AgentError,
    },
    /// `RUN[:AGENT]` names no agent the run keeps.
    #[error(transparent)]
    #[diagnostic(code(rpgc::train::run_dir))]
    Agent(#[from] AgentError),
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

impl From<crate::io::WriteError> for RunError {
    fn from(e: crate::io::WriteError) -> Self {
        RunError::Io { path: e.path, reason: e.reason }
    }
}

impl From<crate::env::EnvError> for RunError {
    fn from(e: crate::env::EnvError) -> Self {
        RunError::Train(TrainError::Env(e))
    }
}

impl From<crate::nn::NnError> for RunError {
    fn from(e: crate::nn::NnError) -> Self {
        RunError::Train(TrainError::Nn(e))
    }
}

impl RunError {
    /// A malformed-file error naming `path`.
    pub fn file(path: &Path, reason: impl Into<String>) -> Self {
        RunError::File { path: path.display().to_string(), reason: reason.into() }
    }

    /// A write error naming `path`.
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        RunError::Io { path: path.display().to_string(), reason: e.to_string() }
    }
}
