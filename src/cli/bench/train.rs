//! `rpgc bench train`: updates per second of one of the paper's algorithms on an env.

use std::process::ExitCode;

use super::super::CliResult;
use crate::train::{edges, Config, Trainer};

/// Arguments of `rpgc bench train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Algorithm (`sp`, `at`, `at_rpg`, `paired`, `paired_rpg`, `ad`, `ad_rpg`).
    #[arg(long, default_value = "ad_rpg")]
    pub algorithm: String,
    /// Env name.
    #[arg(long, default_value = "matrix:demo")]
    pub env: String,
    /// Timed updates.
    #[arg(long, default_value_t = 500)]
    pub updates: usize,
    /// Untimed warm-up updates before them.
    #[arg(long, default_value_t = 20)]
    pub warmup: usize,
    /// Lookahead steps.
    #[arg(long, default_value_t = 1)]
    pub lookahead: usize,
}

/// Time `updates` updates of `algorithm` on `env` with the family defaults; seconds per update.
pub fn measure(
    algorithm: &str,
    env: &str,
    updates: usize,
    warmup: usize,
    lookahead: usize,
) -> miette::Result<f64> {
    let schedule = edges::builtin(algorithm, 2, 1.0, 0.0).map_err(|e| miette::miette!("{e}"))?;
    let family = env.split(':').next().unwrap_or("");
    let mut config = Config::defaults(family, 0.0);
    config.lookahead = lookahead;
    config.checkpoint_every = usize::MAX;
    let mut trainer = Trainer::new(schedule, config, env)?;
    for _ in 0..warmup {
        trainer.update()?;
    }
    let start = std::time::Instant::now();
    for _ in 0..updates {
        trainer.update()?;
    }
    Ok(start.elapsed().as_secs_f64() / updates.max(1) as f64)
}

pub fn run(args: Args) -> CliResult {
    if args.updates == 0 {
        miette::bail!("--updates must be positive");
    }
    let per = measure(&args.algorithm, &args.env, args.updates, args.warmup, args.lookahead)?;
    println!(
        "{} on {} (lookahead {}): {:.3} ms/update, {:.0} updates/s",
        args.algorithm,
        args.env,
        args.lookahead,
        per * 1e3,
        1.0 / per
    );
    Ok(ExitCode::SUCCESS)
}
