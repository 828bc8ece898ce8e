//! `rpgc train | eval` (not built yet: the train issue owns it).

use std::path::PathBuf;

use super::CliResult;

/// Arguments of `rpgc train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Spec file.
    pub spec: PathBuf,
}

/// Arguments of `rpgc eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Run directories.
    pub runs: Vec<PathBuf>,
}

pub fn train(_args: TrainArgs) -> CliResult {
    miette::bail!("`train` is not built yet")
}

pub fn eval(_args: EvalArgs) -> CliResult {
    miette::bail!("`eval` is not built yet")
}
