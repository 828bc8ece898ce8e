//! `rpgc check | graph | compile | rationalize` (not built yet: the language issue owns it).

use std::path::PathBuf;

use super::CliResult;

/// Arguments of `rpgc check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Spec files.
    pub files: Vec<PathBuf>,
}

/// Arguments of `rpgc graph`.
#[derive(Debug, clap::Args)]
pub struct GraphArgs {
    /// Spec file.
    pub file: PathBuf,
}

/// Arguments of `rpgc compile`.
#[derive(Debug, clap::Args)]
pub struct CompileArgs {
    /// Spec file.
    pub file: PathBuf,
}

/// Arguments of `rpgc rationalize`.
#[derive(Debug, clap::Args)]
pub struct RationalizeArgs {
    /// Spec file.
    pub file: PathBuf,
}

pub fn check(_args: CheckArgs) -> CliResult {
    miette::bail!("`check` is not built yet")
}

pub fn graph(_args: GraphArgs) -> CliResult {
    miette::bail!("`graph` is not built yet")
}

pub fn compile(_args: CompileArgs) -> CliResult {
    miette::bail!("`compile` is not built yet")
}

pub fn rationalize(_args: RationalizeArgs) -> CliResult {
    miette::bail!("`rationalize` is not built yet")
}
