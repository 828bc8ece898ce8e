//! `rpgc train`: parse, call the library's planner and runner, print.

use std::path::PathBuf;

use super::args::{parse_cfg, parse_load, SetArgs};
use super::CliResult;
use crate::cli::Exit;
use crate::run::{PlanRequest, ProgressBar};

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
    /// Set one config key, typed as the config file's (repeatable; over `--config`, under
    /// `--lookahead`, `--updates` and `--seed`): `--cfg num_envs=16 --cfg hidden=[32,32]`.
    #[arg(long = "cfg", value_name = "KEY=VALUE", value_parser = parse_cfg)]
    pub cfgs: Vec<(String, String)>,
    /// Print the resolved run (spec params, config, run dir) and exit without training.
    #[arg(long)]
    pub dry_run: bool,
    /// Lookahead steps N.
    #[arg(long)]
    pub lookahead: Option<usize>,
    /// Number of updates (at most 100000000).
    #[arg(long, value_parser = super::args::parse_updates)]
    pub updates: Option<usize>,
    /// Seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run dir (default `runs/<spec>-<env>-<seed>`, or where that holds a run already, a
    /// fresh `runs/<spec>-<env>-<seed>-<UTC stamp>`). A dir that holds something is refused
    /// unless `--resume` or `--force`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Load a fixed agent: `NAME=RUN_DIR` (or `NAME=RUN_DIR:AGENT`).
    #[arg(long = "load", value_name = "NAME=RUN_DIR", value_parser = parse_load)]
    pub loads: Vec<crate::run::FixedLoad>,
    #[command(flatten)]
    pub set: SetArgs,
    /// Continue the run in `--out` from its last checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// Start afresh in an `--out` that holds something, moving it aside to `OUT.old-STAMP`
    /// first (nothing is deleted).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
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
        force: args.force,
        cfgs: args.cfgs,
    };
    let mut plan = match crate::run::plan(&request) {
        Ok(plan) => plan,
        Err(e) => {
            // `--set` reaches spec params only: a config key given there is named with the
            // flag that sets it (the spec's own error follows).
            for (key, value) in &request.sets {
                if crate::train::ConfigFile::from_key_value(key, &value.to_string()).is_ok() {
                    eprintln!("note: `{key}` is a config key, not a param: --cfg {key}={value}");
                }
            }
            return Err(e.into());
        }
    };
    plan.run.command = std::env::args().collect();
    if let Some(note) = plan.eps.and_then(|eps| eps.note(&plan.env)) {
        eprintln!("note: {note}");
    }
    if let Some(note) = lookahead_note(&request, &plan) {
        eprintln!("note: {note}");
    }
    if args.dry_run {
        print!("{}", plan.describe());
        return Ok(Exit::SUCCESS);
    }
    let bar = if args.quiet { ProgressBar::Hidden } else { ProgressBar::Shown };
    let params = plan.schedule.params.clone();
    let report = plan.run(bar)?;
    if let Some(aside) = &report.moved_aside {
        eprintln!("note: moved what {} held aside to {}", report.dir.display(), aside.display());
    }
    if let Some(asked) = request.updates.filter(|&u| request.resume && report.updates > u) {
        eprintln!(
            "note: {} was already at update {}, past --updates {asked}: nothing was trained",
            report.dir.display(),
            report.updates
        );
    }
    for (agent, seats) in &report.policies {
        let seat = |probs: &[f32]| -> String {
            probs.iter().map(|p| format!("{p:.3}")).collect::<Vec<_>>().join(" ")
        };
        println!("  {agent:>12}: seat 0 [{}]  seat 1 [{}]", seat(&seats[0]), seat(&seats[1]));
    }
    let dir = &report.dir;
    let run = crate::run::Dir::new(dir);
    if let Some(last) = run.metrics()?.last() {
        print_influence(last);
    }
    println!("results: {}", dir.display());
    println!("  summary:     {}", run.summary_path().display());
    println!("  metrics:     {}", run.metrics_path().display());
    println!("  checkpoints: {}", run.checkpoints_dir().display());
    let plots = [run.curves_path("png"), run.curves_path("svg")];
    let plots: Vec<String> =
        plots.iter().filter(|p| p.exists()).map(|p| p.display().to_string()).collect();
    println!("{}", summary_line(&report, &request.env, &plots));
    if !args.quiet {
        if let Some(note) = not_learned_note(&report, &params) {
            eprintln!("note: {note}");
        }
    }
    Ok(Exit::SUCCESS)
}

/// Episodes per pair of the check that a run learned something.
const CHECK_EPISODES: usize = 256;

/// A note when no kept agent's self-play beats a uniform-random pair on the run's env,
/// both evaluated the same way ([`crate::eval::self_play_check`]): a run that learned
/// nothing says so and names the settings it ran at, rather than ending at a return no
/// better than chance without a word. Nothing when the run learned, or cannot be played.
fn not_learned_note(
    report: &crate::run::Report,
    params: &std::collections::BTreeMap<String, f64>,
) -> Option<String> {
    let check = crate::eval::self_play_check(&report.dir, CHECK_EPISODES, 0).ok()?;
    if check.agents.iter().any(|(_, r)| r.clearly_above(&check.random)) {
        return None;
    }
    let show = |r: &crate::eval::MeanReturn| format!("{:.3} ± {:.3}", r.mean, r.stderr);
    let agents: Vec<String> =
        check.agents.iter().map(|(a, r)| format!("{a} {}", show(r))).collect();
    let params: Vec<String> = params.iter().map(|(k, v)| format!("{k} = {v}")).collect();
    let settings =
        if params.is_empty() { String::new() } else { format!("{}, ", params.join(", ")) };
    Some(format!(
        "no kept agent's self-play beats a uniform-random pair on this env ({} episodes each, \
         both seats' mean return ± standard error: {}; uniform random {}): this run did not \
         learn at these settings ({settings}{} updates); `rpgc eval {}` plays it again",
        check.episodes,
        agents.join(", "),
        show(&check.random),
        report.updates,
        report.dir.display()
    ))
}

/// A lookahead asked for on the command line that the spec cannot use: only manipulators
/// differentiate through the lookahead, so without one the run is the same at any count.
fn lookahead_note(request: &PlanRequest, plan: &crate::run::Plan) -> Option<String> {
    if plan.schedule.has_manipulators() {
        return None;
    }
    let asked = match request.lookahead {
        Some(n) => format!("--lookahead {n}"),
        None => {
            let (_, value) = request.cfgs.iter().rev().find(|(key, _)| key == "lookahead")?;
            format!("--cfg lookahead={value}")
        }
    };
    Some(format!(
        "{asked} does nothing here: `{}` has no manipulator, and only manipulators look ahead",
        plan.schedule.algorithm
    ))
}

/// The last line `train` prints: what this command trained (none, for a resume of a finished
/// run) against what the run has, each rollout group's final returns and where the plots are.
fn summary_line(report: &crate::run::Report, env: &str, plots: &[String]) -> String {
    let ran = report.updates.saturating_sub(report.updates_before);
    let seat = |r: Option<f64>| r.map_or("nan".to_string(), |r| format!("{r:.3}"));
    let returns: Vec<String> = (report.returns.iter())
        .map(|(label, r)| format!("{label} {}/{}", seat(r[0]), seat(r[1])))
        .collect();
    let returns = if returns.is_empty() { "none".to_string() } else { returns.join(", ") };
    let plots = if plots.is_empty() { "none".to_string() } else { plots.join(", ") };
    format!(
        "trained {:?} on {env}: {ran} updates this run, {} in total, in {:.2}s; final returns \
         (seat 0/seat 1): {returns}; plots: {plots}",
        report.algorithm, report.updates, report.seconds
    )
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
