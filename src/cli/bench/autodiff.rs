//! `rpgc bench autodiff` (not built yet: its issue owns this file).

use super::super::CliResult;

/// Arguments of `rpgc bench autodiff`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> CliResult {
    miette::bail!("`bench autodiff` is not built yet")
}
