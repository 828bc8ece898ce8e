//! `rpgc study run | status | report | publish | results`: plan a study file, run its runs,
//! say where it stands, write its report, publish it with its runs, gather the verdicts.

use std::path::PathBuf;

use super::CliResult;
use crate::cli::Exit;
use crate::study::{plan, report, runner};

/// `rpgc study` subcommands.
#[derive(Debug, clap::Subcommand)]
pub enum StudyCommand {
    /// Run every run of a study not yet done (resuming interrupted ones), then its report.
    #[command(after_help = "Examples:
  rpgc study run studies/matrix.ron --budget smoke --jobs 2
  rpgc study run studies/storm_diversity.ron --budget smoke --out runs/diversity")]
    Run(StudyArgs),
    /// Where a study stands: each run done, partial or not started.
    #[command(after_help = "Examples:
  rpgc study status studies/matrix.ron --budget smoke
  rpgc study status studies/storm_diversity.ron --budget smoke --out runs/diversity")]
    Status(StudyTarget),
    /// Evaluate and write the report of a finished study (with `--partial`, of the study so
    /// far).
    #[command(after_help = "Examples:
  rpgc study report studies/matrix.ron --budget smoke
  rpgc study report studies/matrix.ron --budget smoke --partial")]
    Report(ReportArgs),
    /// Publish a finished study: its report and every run's final policies, returns and
    /// record, in a folder a clone re-renders the report from (`study report --out DIR`).
    #[command(after_help = "Examples:
  rpgc study publish studies/matrix.ron --budget smoke --to published/matrix-smoke
  rpgc study report studies/matrix.ron --budget smoke --out published/matrix-smoke")]
    Publish(PublishArgs),
    /// The README's results block from the reports' `claims.json` under a results folder.
    #[command(after_help = "Examples:
  rpgc study results results
  rpgc study results results --index")]
    Results(ResultsArgs),
    #[command(flatten)]
    Slurm(super::study_slurm::SlurmCommand),
}

/// Arguments of `rpgc study publish`.
#[derive(Debug, clap::Args)]
pub struct PublishArgs {
    #[command(flatten)]
    pub target: StudyTarget,
    /// The folder to publish into (absent, empty, or an earlier publication of this study).
    #[arg(long)]
    pub to: PathBuf,
}

/// Arguments of `rpgc study report`.
#[derive(Debug, clap::Args)]
pub struct ReportArgs {
    #[command(flatten)]
    pub target: StudyTarget,
    /// Report the study so far: every run started, the unfinished ones read at their latest
    /// checkpoint, and the report says so at its top and in `claims.json`.
    #[arg(long)]
    pub partial: bool,
}

/// Arguments of `rpgc study results`.
#[derive(Debug, clap::Args)]
pub struct ResultsArgs {
    /// The folder whose subfolders hold study reports (`results`).
    pub dir: PathBuf,
    /// Replace the generated block of this file (the README) with the table.
    #[arg(long, conflicts_with = "check")]
    pub write: Option<PathBuf>,
    /// Exit 1 when this file's generated block is not what the reports say.
    #[arg(long)]
    pub check: Option<PathBuf>,
    /// The index of the reports (study file, budget, groups, seeds, updates, runs), for
    /// `results/README.md`, instead of the verdicts' table.
    #[arg(long)]
    pub index: bool,
    /// The folder of the study files the reports name (`NAME.ron`), each report read against
    /// its file as it stands: one whose claims or pairs the file no longer states is `stale`.
    #[arg(long, default_value = "studies")]
    pub studies: PathBuf,
}

/// Which study, at which budget, in which folder: what every study subcommand names.
#[derive(Debug, clap::Args)]
pub struct StudyTarget {
    /// Study file (`studies/NAME.ron`).
    pub file: PathBuf,
    /// Budget: `smoke`, `small`, `paper` (or any the file names).
    #[arg(long, default_value = "smoke")]
    pub budget: String,
    /// The study's output folder (default `runs/studies/NAME/BUDGET`); under SLURM, on a disk
    /// every node sees.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

impl StudyTarget {
    /// The study planned at its budget into its folder.
    ///
    /// # Errors
    /// The study file cannot be read or is invalid, or the budget is not one it names.
    pub fn plan(&self) -> Result<plan::Plan, crate::study::StudyError> {
        plan::plan(&self.file, &self.budget, self.out.as_deref())
    }
}

/// Arguments of `rpgc study run` (status takes the [`StudyTarget`] alone).
#[derive(Debug, clap::Args)]
pub struct StudyArgs {
    #[command(flatten)]
    pub target: StudyTarget,
    /// Runs at once (default: one per core; each gets cores / jobs threads).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Retrain runs whose run dirs hold other runs than the study file asks for
    /// (edited spec, config, budget, env or loaded agents), instead of refusing them.
    #[arg(long)]
    pub retrain_stale: bool,
}

/// Run a study subcommand.
pub fn run(cmd: StudyCommand) -> CliResult {
    match cmd {
        StudyCommand::Slurm(c) => return super::study_slurm::run(c),
        StudyCommand::Results(a) => {
            let (block, begin) = if a.index {
                (
                    crate::study::results::render_index(&a.dir, &a.studies)?,
                    crate::study::results::INDEX_BEGIN,
                )
            } else {
                let table = crate::study::results::render(
                    &a.dir,
                    &a.dir.display().to_string(),
                    &a.studies,
                )?;
                (table, crate::study::results::BEGIN)
            };
            let Some(file) = a.write.as_ref().or(a.check.as_ref()) else {
                print!("{block}");
                return Ok(Exit::SUCCESS);
            };
            let text =
                std::fs::read_to_string(file).map_err(|e| crate::study::StudyError::io(file, e))?;
            let updated = crate::study::results::splice_at(&text, begin, &block, file)?;
            if a.check.is_some() {
                if updated != text {
                    miette::bail!(
                        "{}: its generated block is not what the reports under {} say; run `rpgc study results {}{} --write {}`",
                        file.display(),
                        a.dir.display(),
                        a.dir.display(),
                        if a.index { " --index" } else { "" },
                        file.display()
                    );
                }
            } else {
                crate::io::write_atomic(file, updated.as_bytes())
                    .map_err(crate::study::StudyError::from)?;
            }
        }
        StudyCommand::Run(a) => {
            let plan = a.target.plan()?;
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
            let path = report::report(&plan, report::Scope::Finished)?;
            println!("report: {}", path.display());
        }
        StudyCommand::Status(target) => {
            let plan = target.plan()?;
            print!("{}", runner::status(&plan)?);
        }
        StudyCommand::Publish(a) => {
            let plan = a.target.plan()?;
            let path = crate::study::publish::publish(&plan, &a.to)?;
            println!("published: {}", path.display());
        }
        StudyCommand::Report(a) => {
            let plan = a.target.plan()?;
            let scope = if a.partial { report::Scope::SoFar } else { report::Scope::Finished };
            let path = report::report(&plan, scope)?;
            println!("report: {}", path.display());
        }
    }
    Ok(Exit::SUCCESS)
}
