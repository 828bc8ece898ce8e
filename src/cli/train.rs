//! `rpgc train`: parse, call the library's planner and runner, print.

use std::path::PathBuf;
use std::process::ExitCode;

use super::args::{parse_load, SetArgs};
use super::CliResult;
use crate::train::PlanRequest;

/// Arguments of `rpgc train`.
#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// Spec file, or the name of a shipped spec (`ad_rpg`, `sp`, `at_rpg`, …) where no file
    /// of that name exists.
    pub spec: PathBuf,
    /// Environment, e.g. `matrix:demo`, `matrix:game.ron`, `storm`.
    #[arg(long, default_value = "matrix:demo")]
    pub env: String,
    /// RON config overriding the env family's defaults (unknown keys are errors): a file, or
    /// the keys inline, `--config '(num_envs: 16, base_lr: 0.001)'`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Lookahead steps N.
    #[arg(long)]
    pub lookahead: Option<usize>,
    /// Number of updates (at most 100000000).
    #[arg(long, value_parser = super::args::parse_updates)]
    pub updates: Option<usize>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run dir (default `runs/<spec>-<env>-<seed>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Load a fixed agent: `NAME=RUN_DIR` (or `NAME=RUN_DIR:AGENT`).
    #[arg(long = "load", value_name = "NAME=RUN_DIR", value_parser = parse_load)]
    pub loads: Vec<(String, String)>,
    #[command(flatten)]
    pub set: SetArgs,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// `rpgc train`: plan, run, print where the results are.
pub fn train(args: TrainArgs) -> CliResult {
    let request = PlanRequest {
        spec: args.spec,
        sets: args.set.sets,
        env: args.env,
        config: args.config,
        lookahead: args.lookahead,
        updates: args.updates,
        seed: args.seed,
        out: args.out,
        loads: args.loads,
        resume: args.resume,
    };
    let plan = crate::train::plan(&request)?;
    if let Some(note) = plan.eps.and_then(|eps| eps.note(&plan.env)) {
        eprintln!("note: {note}");
    }
    let report = plan.run(!args.quiet)?;
    if let Some(asked) = request.updates.filter(|&u| request.resume && report.updates > u) {
        eprintln!(
            "note: {} was already at update {}, past --updates {asked}: nothing was trained",
            report.dir.display(),
            report.updates
        );
    }
    println!(
        "trained {:?} on {} for {} updates in {:.2}s",
        report.algorithm, request.env, report.updates, report.seconds
    );
    for (agent, seats) in &report.policies {
        let seat = |probs: &[f32]| -> String {
            probs.iter().map(|p| format!("{p:.3}")).collect::<Vec<_>>().join(" ")
        };
        println!("  {agent:>12}: seat 0 [{}]  seat 1 [{}]", seat(&seats[0]), seat(&seats[1]));
    }
    let dir = &report.dir;
    let run = crate::train::RunDir::new(dir);
    if let Some(last) = run.metrics()?.last() {
        print_influence(last);
    }
    println!("results: {}", dir.display());
    println!("  summary:     {}", run.summary_path().display());
    println!("  metrics:     {}", run.metrics_path().display());
    println!("  checkpoints: {}", run.checkpoints_dir().display());
    Ok(ExitCode::SUCCESS)
}

/// Each manipulator's gradient and step at the last update (`docs/training.md`, "Manipulator
/// influence"), so a run shows whether its manipulators do anything.
fn print_influence(last: &crate::train::UpdateMetrics) {
    if last.relative_steps.is_empty() {
        return;
    }
    let find = |list: &[(String, f32)], name: &str| {
        list.iter().find(|(n, _)| n == name).map_or(f32::NAN, |(_, v)| *v)
    };
    println!(
        "manipulators at update {} (gradient before / after clipping, relative step, predicted gain):",
        last.update
    );
    for (name, relative) in &last.relative_steps {
        println!(
            "  {name:>12}: {:.3e} / {:.3e}, {relative:.3}, {:.3e}",
            find(&last.grad_norms, name),
            find(&last.clipped_grad_norms, name),
            find(&last.predicted_gains, name),
        );
    }
}
