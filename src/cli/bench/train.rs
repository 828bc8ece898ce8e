//! `rpgc bench train`: updates per second of one of the shipped specs on an env.

use std::process::ExitCode;

use super::super::CliResult;
use crate::compile::{builtin_names, builtin_source, compile_source};
use crate::train::{Config, Trainer};

/// Arguments of `rpgc bench train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A shipped spec by name (`sp`, `ap`, `at`, `paired`, `ad`, and their `_rpg` versions).
    #[arg(long, default_value = "ad_rpg")]
    pub algorithm: String,
    /// Override a param of the spec, e.g. `--set lambda=1` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    pub sets: Vec<(String, f64)>,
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

fn parse_set(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s.split_once('=').ok_or("expected NAME=VALUE")?;
    let value = value.trim().parse().map_err(|_| format!("`{value}` is not a number"))?;
    Ok((name.trim().to_string(), value))
}

/// Time `updates` updates of shipped spec `algorithm` (with `sets`) on `env` with the family
/// defaults; seconds per update.
pub fn measure(
    algorithm: &str,
    sets: &[(String, f64)],
    env: &str,
    updates: usize,
    warmup: usize,
    lookahead: usize,
) -> miette::Result<f64> {
    let src = builtin_source(algorithm).ok_or_else(|| {
        miette::miette!("no shipped spec is called `{algorithm}` (known: {})", builtin_names())
    })?;
    let schedule = compile_source(algorithm, src, sets)?;
    let family = env.split(':').next().unwrap_or("");
    let mut config = Config::defaults(family, 0.0);
    if schedule.is_self_play() {
        config = config.for_self_play(family);
    }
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
    let per =
        measure(&args.algorithm, &args.sets, &args.env, args.updates, args.warmup, args.lookahead)?;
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
