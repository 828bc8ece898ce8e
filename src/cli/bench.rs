//! `rpgc bench autodiff | env | train`: the hot paths measured on this machine.

mod autodiff;
mod train;

use super::CliResult;
use crate::bench::env::random_play;
use crate::cli::Exit;

/// Benchmarks.
#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// The autodiff engine: first- and second-order steps of MLP policies.
    #[command(after_help = "Examples:
  rpgc bench autodiff --shrink 64 --iters 3")]
    Autodiff(autodiff::Args),
    /// Env steps per second under uniformly random legal actions, on all cores.
    #[command(after_help = "Examples:
  rpgc bench env --env storm --envs 64 --steps 32
  rpgc bench env --env overcooked:cramped_room --envs 64 --steps 32")]
    Env {
        /// Env name.
        #[arg(long)]
        env: String,
        /// Number of parallel envs B.
        #[arg(long, default_value_t = 1024)]
        envs: usize,
        /// Vectorized steps T.
        #[arg(long, default_value_t = 128)]
        steps: usize,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Training updates per second of a spec on an env.
    #[command(after_help = "Examples:
  rpgc bench train --algorithm ad_rpg --env matrix:demo --updates 20 --warmup 2
  rpgc bench train --algorithm comedi --env matrix:demo --updates 20 --warmup 2
  rpgc bench train --algorithm specs/at_rpg.rpg --env matrix:explode --lookahead 2 --updates 10")]
    Train(train::Args),
}

pub fn run(cmd: BenchCommand) -> CliResult {
    match cmd {
        BenchCommand::Autodiff(args) => autodiff::run(args),
        BenchCommand::Train(args) => train::run(args),
        BenchCommand::Env { env, envs, steps, seed } => {
            if envs == 0 || steps == 0 {
                miette::bail!("--envs and --steps must be positive");
            }
            // One untimed warm-up pass, as the JaxMARL script runs once before timing.
            random_play(&env, envs, steps.min(8), seed)?;
            let t = random_play(&env, envs, steps, seed)?;
            println!("{} envs={} steps={} seconds={:.3}", t.env, envs, steps, t.seconds);
            println!("steps/s: {:.0}", t.steps_per_second());
            Ok(Exit::SUCCESS)
        }
    }
}
