//! `rpgc env list | show | replay`.

use std::path::PathBuf;

use miette::IntoDiagnostic;

use super::CliResult;
use crate::cli::Exit;
use crate::env;

/// Environment inspection.
#[derive(Debug, clap::Subcommand)]
pub enum EnvCommand {
    /// Every registered env with its observation size, action count and episode length.
    #[command(after_help = "Examples:\n  rpgc env list")]
    List,
    /// Print the initial state of an env as an ASCII picture.
    #[command(after_help = "Examples:
  rpgc env show storm
  rpgc env show overcooked:forced_coord --seed 3")]
    Show {
        /// Env name, e.g. `storm` or `overcooked:cramped_room`.
        name: String,
        /// Seed of the reset.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Replay a scripted episode and print one JSON line per step (it stops at the first
    /// done; actions after it are reported on stderr, naming the step).
    #[command(after_help = "Examples:
  rpgc env replay runs/episodes/episode-0.json
  rpgc env replay runs/episodes/episode-0.json --render")]
    Replay {
        /// `{"env": NAME, "reset": {...}, "actions": [[a0, a1], ...]}`.
        file: PathBuf,
        /// Also print an ASCII frame per step (to stderr, so stdout stays JSON lines).
        #[arg(long)]
        render: bool,
    },
}

pub fn run(cmd: EnvCommand) -> CliResult {
    match cmd {
        EnvCommand::List => {
            println!("{:<32} {:>8} {:>8} {:>8}", "name", "obs", "actions", "steps");
            for spec in env::list() {
                println!(
                    "{:<32} {:>8} {:>8} {:>8}",
                    spec.name, spec.obs_dim, spec.num_actions, spec.episode_len
                );
            }
        }
        EnvCommand::Show { name, seed } => println!("{}", env::show(&name, seed)?),
        EnvCommand::Replay { file, render } => {
            let script = env::read_replay(&file)?;
            let records = env::replay_named(&script, &file, render)?;
            if let Some(warning) = env::unplayed_actions(&script, &records) {
                eprintln!("warning: {}: {warning}", file.display());
            }
            for mut record in records {
                if let Some(frame) = record.frame.take() {
                    eprintln!("t = {}\n{frame}", record.t);
                }
                println!("{}", serde_json::to_string(&record).into_diagnostic()?);
            }
        }
    }
    Ok(Exit::SUCCESS)
}
