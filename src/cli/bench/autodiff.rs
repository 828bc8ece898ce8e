//! `rpgc bench autodiff`: the engine's first- and second-order steps at the paper's sizes,
//! beside a hand-written ndarray step and a plain matrix product measured in the same run.

use super::super::CliResult;
use crate::bench::autodiff::{
    handwritten_first_order, interleaved_best, matmul_gflops, max_relative_gap, second_order,
    taped_first_order, Workload,
};
use crate::cli::Exit;

/// Arguments of `rpgc bench autodiff`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Timed repetitions of each measurement (the best is reported).
    #[arg(long, default_value_t = 15)]
    iters: usize,
    /// Divide every batch by this factor (1: the paper's sizes; larger for a quick smoke run).
    #[arg(long, default_value_t = 1)]
    shrink: usize,
    /// Lookahead learning rate of the second-order step.
    #[arg(long, default_value_t = 4e-4)]
    lookahead_lr: f64,
}

/// Run the measurements and print them; the last line is `overhead: X second_order: Y`.
pub fn run(args: Args) -> CliResult {
    if args.iters == 0 {
        miette::bail!("--iters must be positive");
    }
    if args.shrink == 0 || args.shrink > 1024 {
        miette::bail!("--shrink must be between 1 and 1024");
    }
    let storm = Workload::storm_rows(20480 / args.shrink);
    let hanabi = Workload::hanabi_rows(16384 / args.shrink);
    let matmul = matmul_gflops(1024, args.iters);
    println!("matmul 1024x1024 f32 (ndarray, best of {}): {matmul:.1} GFLOP/s", args.iters);
    let mut storm_ratio = None;
    for w in [&storm, &hanabi] {
        let gap = max_relative_gap(&taped_first_order(w), &handwritten_first_order(w));
        let (hand, taped) =
            interleaved_best(args.iters, || handwritten_first_order(w), || taped_first_order(w));
        let gflops = w.first_order_flops() / taped / 1e9;
        println!(
            "{} first-order step, {} rows, best of {}: taped {:.2} ms, hand-written {:.2} ms, overhead {:.2}x, \
             {gflops:.1} GFLOP/s ({:.0}% of matmul), gradient gap {gap:.1e}",
            w.name,
            w.obs.nrows(),
            args.iters,
            taped * 1e3,
            hand * 1e3,
            taped / hand,
            100.0 * gflops / matmul,
        );
        if storm_ratio.is_none() {
            storm_ratio = Some(taped / hand);
        }
    }
    // Timed against the first-order step again, interleaved, so both see the same load.
    let w = &storm;
    let (first, second) = interleaved_best(
        args.iters,
        || taped_first_order(w),
        || second_order(w, args.lookahead_lr),
    );
    println!(
        "{} second-order step (SGD lookahead, gradient to a second network), {} rows: {:.2} ms, {:.2}x first-order",
        w.name,
        w.obs.nrows(),
        second * 1e3,
        second / first
    );
    println!(
        "overhead: {:.2} second_order: {:.2}",
        storm_ratio.unwrap_or(f64::NAN),
        second / first
    );
    Ok(Exit::SUCCESS)
}
