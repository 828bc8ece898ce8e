//! `rpgc bench train`: seconds per update of one of the shipped specs on an env, at the
//! family defaults or any sizes a `train` config file sets, with where the time goes.

use std::path::PathBuf;

use super::super::args::SetArgs;
use super::super::CliResult;
use crate::bench::autodiff::matmul_gflops;
use crate::bench::train::{TrainReport, TrainWorkload};
use crate::cli::Exit;

/// Arguments of `rpgc bench train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A shipped spec by name (`sp`, `ap`, `at`, `paired`, `ad`, `comedi`, their `_rpg`
    /// versions and `paired_a_rpg`), or the path of a spec file.
    #[arg(long, default_value = "ad_rpg")]
    pub algorithm: String,
    #[command(flatten)]
    pub set: SetArgs,
    /// Env name.
    #[arg(long, default_value = "matrix:demo")]
    pub env: String,
    /// `reference`: the reference implementation's settings of the env's family
    /// (`configs/reference/FAMILY.ron`: 256 × 80 with continuing episodes on STORM), so the
    /// benchmark does exactly the reference's work per update; `--config` goes over it.
    #[arg(long, value_enum)]
    pub preset: Option<Preset>,
    /// A `train` config file over the family defaults, e.g. `(num_envs: 256, rollout_len:
    /// Some(80))`.
    #[arg(long)]
    pub config: Option<PathBuf>,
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

/// A named set of config values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// The reference implementation's settings of the env's family.
    Reference,
}

pub fn run(args: Args) -> CliResult {
    if args.updates == 0 {
        miette::bail!("--updates must be positive");
    }
    let workload = TrainWorkload {
        algorithm: args.algorithm.clone(),
        sets: args.set.sets,
        env: args.env.clone(),
        lookahead: args.lookahead,
        reference: args.preset == Some(Preset::Reference),
        config: args.config,
    };
    let report = workload.measure(args.updates, args.warmup)?;
    // The yardstick in the same process, after the updates (the same threads, warm caches).
    let gflops = matmul_gflops(1024, 5);
    print_report(&args.algorithm, &args.env, args.lookahead, &report, gflops);
    Ok(Exit::SUCCESS)
}

fn print_report(algorithm: &str, env: &str, lookahead: usize, r: &TrainReport, gflops: f64) {
    println!(
        "{algorithm} on {env} (lookahead {lookahead}): {:.3} ms/update, {:.1} updates/s",
        r.seconds * 1e3,
        1.0 / r.seconds
    );
    if let Some(cpu) = r.cpu_seconds {
        let system = r.system_seconds.unwrap_or(0.0);
        println!(
            "cpu time: {cpu:.4} s/update (all threads; user {:.4}, system {system:.4})",
            cpu - system
        );
    }
    let p = r.phases;
    let other = r.seconds - (p.rollouts + p.lookahead + p.manipulator + p.base + p.critics);
    for (name, s) in [
        ("rollouts", p.rollouts),
        ("lookahead", p.lookahead),
        ("manipulator gradient", p.manipulator),
        ("base step", p.base),
        ("critics", p.critics),
        ("other", other),
    ] {
        println!("  {name:<21} {:>10.3} ms  {:>5.1}%", s * 1e3, 100.0 * s / r.seconds);
    }
    match r.peak_rss {
        Some(bytes) => println!("peak memory: {:.2} GB", bytes as f64 / 1e9),
        None => println!("peak memory: unknown on this OS"),
    }
    let achieved = r.flops / r.seconds / 1e9;
    println!(
        "matmul FLOPs: {:.3e} per update, {achieved:.2} GFLOP/s against {gflops:.1} GFLOP/s \
         for a 1024² f32 product here",
        r.flops
    );
    println!("s/update: {} flop_util: {}", significant(r.seconds), significant(achieved / gflops));
}

/// `v` with three significant digits in plain decimals (a matrix game's utilization is a
/// few parts in ten thousand, a Hanabi update tens of seconds).
fn significant(v: f64) -> String {
    if !(v.is_finite() && v > 0.0) {
        return format!("{v}");
    }
    let decimals = (2 - v.log10().floor() as i32).max(0) as usize;
    format!("{v:.decimals$}")
}
