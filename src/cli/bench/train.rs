//! `rpgc bench train` (not built yet: its issue owns this file).

use super::super::CliResult;

/// Arguments of `rpgc bench train`.
#[derive(Debug, clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> CliResult {
    miette::bail!("`bench train` is not built yet")
}
