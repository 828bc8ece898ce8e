//! `rpgc study run | status | report`: plan a study file, run its runs, say where it stands,
//! write its report.

use std::path::PathBuf;
use std::process::ExitCode;

use super::CliResult;
use crate::study::{plan, report, runner};

/// `rpgc study` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum StudyCommand {
    /// Run every run of a study not yet done (resuming interrupted ones), then its report.
    Run(StudyArgs),
    /// Where a study stands: each run done, partial or not started.
    Status(StudyArgs),
    /// Evaluate and write the report of a finished study.
    Report(StudyArgs),
    #[command(flatten)]
    Slurm(super::study_slurm::SlurmCommand),
}

/// Arguments shared by the study subcommands.
#[derive(Debug, clap::Args)]
pub struct StudyArgs {
    /// Study file (`studies/NAME.ron`).
    pub file: PathBuf,
    /// Budget: `smoke`, `small`, `paper` (or any the file names).
    #[arg(long, default_value = "smoke")]
    pub budget: String,
    /// Runs at once (default: one per core; each gets cores / jobs threads).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output folder (default `runs/studies/NAME/BUDGET`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// `run`: retrain runs whose run dirs hold other runs than the study file asks for
    /// (edited spec, config, budget, env or loaded agents), instead of refusing them.
    #[arg(long)]
    pub retrain_stale: bool,
}

/// Run a study subcommand.
pub fn run(cmd: StudyCommand) -> CliResult {
    match cmd {
        StudyCommand::Slurm(c) => return super::study_slurm::run(c),
        StudyCommand::Run(a) => {
            let plan = plan::plan(&a.file, &a.budget, a.out.as_deref())?;
            let jobs = a.jobs.unwrap_or_else(runner::default_jobs);
            if jobs == 0 {
                miette::bail!("--jobs must be positive");
            }
            println!(
                "study {} at {}: {} runs in {} waves, {jobs} at once, into {}",
                plan.name,
                plan.budget_name,
                plan.runs.len(),
                plan.waves.len(),
                plan.out.display()
            );
            runner::run(
                &plan,
                runner::RunnerOptions { jobs, progress: !a.quiet, retrain_stale: a.retrain_stale },
            )?;
            let path = report::report(&plan)?;
            println!("report: {}", path.display());
        }
        StudyCommand::Status(a) => {
            let plan = plan::plan(&a.file, &a.budget, a.out.as_deref())?;
            print!("{}", runner::status(&plan)?);
        }
        StudyCommand::Report(a) => {
            let plan = plan::plan(&a.file, &a.budget, a.out.as_deref())?;
            let path = report::report(&plan)?;
            println!("report: {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
