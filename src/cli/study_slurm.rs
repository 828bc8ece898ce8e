//! `rpgc study slurm | run-one`: a study as SLURM job arrays, and the one-run command each
//! array task runs. Flattened into `rpgc study`'s subcommands.

use std::path::PathBuf;

use miette::IntoDiagnostic as _;

use super::study::StudyTarget;
use super::CliResult;
use crate::cli::Exit;
use crate::study::slurm::{self, RunOne, Scripts, SlurmOptions};

/// The SLURM subcommands of `rpgc study`.
#[derive(Debug, clap::Subcommand)]
pub enum SlurmCommand {
    /// Write sbatch job-array scripts and a manifest for a study: one array task per run, a
    /// wave after the one it loads from (afterok), then the report. `--submit` submits them.
    #[command(after_help = "Examples:
  rpgc study slurm studies/matrix.ron --budget smoke --out runs/cluster
  rpgc study slurm studies/storm_diversity.ron --budget small --cpus-per-task 8 --time 4:00:00 --mem 8G")]
    Slurm(SlurmArgs),
    /// Run exactly one run of a study (resuming it if it has a checkpoint) and mark it done:
    /// what each SLURM array task runs.
    #[command(after_help = "Examples:
  rpgc study run-one studies/matrix.ron --budget smoke --out runs/cluster --run ad_rpg_demo-s0")]
    RunOne(RunOneArgs),
}

/// `rpgc study slurm`.
#[derive(Debug, clap::Args)]
pub struct SlurmArgs {
    #[command(flatten)]
    pub target: StudyTarget,
    /// Where the scripts and manifest go (default `OUT/slurm`).
    #[arg(long)]
    pub dir: Option<PathBuf>,
    /// CPUs per array task; each run's thread pool gets as many.
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..))]
    pub cpus_per_task: u32,
    /// SLURM partition.
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit of each task (`--time`, e.g. `4:00:00`).
    #[arg(long)]
    pub time: Option<String>,
    /// Memory of each task (`--mem`, e.g. `8G`).
    #[arg(long)]
    pub mem: Option<String>,
    /// At most this many tasks of a wave at once (each array is `%N`; the arrays of a wave
    /// split by --max-array run one after another).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_running: Option<u32>,
    /// The cluster's MaxArraySize: a wave of more runs is split into several arrays (default:
    /// read from `scontrol show config`, else SLURM's default 1001).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_array: Option<u32>,
    /// Another `#SBATCH` option for every job, e.g. `--sbatch=--qos=long` (repeatable).
    #[arg(long, allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// The rpgc executable the nodes run (default: this one).
    #[arg(long)]
    pub rpgc: Option<PathBuf>,
    /// Submit at once (run `submit.sh`) and print the job ids.
    #[arg(long)]
    pub submit: bool,
}

/// `rpgc study run-one`.
#[derive(Debug, clap::Args)]
pub struct RunOneArgs {
    #[command(flatten)]
    pub target: StudyTarget,
    /// The run's id (`rpgc study status` lists them).
    #[arg(long)]
    pub run: String,
}

/// Run a SLURM subcommand.
pub fn run(cmd: SlurmCommand) -> CliResult {
    match cmd {
        SlurmCommand::Slurm(a) => write(a)?,
        SlurmCommand::RunOne(a) => {
            let plan = a.target.plan()?;
            match slurm::run_one(&plan, &a.run)? {
                RunOne::AlreadyDone => println!("run {} was done already", a.run),
                RunOne::Finished => println!("run {} done", a.run),
            }
        }
    }
    Ok(Exit::SUCCESS)
}

fn write(a: SlurmArgs) -> miette::Result<()> {
    let plan = a.target.plan()?;
    let workdir = std::env::current_dir().into_diagnostic()?;
    let rpgc = match a.rpgc {
        Some(p) => p,
        None => std::env::current_exe().into_diagnostic()?,
    };
    let opts = SlurmOptions {
        cpus_per_task: a.cpus_per_task as usize,
        partition: a.partition,
        time: a.time,
        mem: a.mem,
        max_running: a.max_running.map(|m| m as usize),
        max_array_size: match a.max_array {
            Some(m) => m as usize,
            None => slurm::cluster_max_array_size().unwrap_or(slurm::DEFAULT_MAX_ARRAY_SIZE),
        },
        sbatch: a.sbatch,
        rpgc: std::path::absolute(rpgc).into_diagnostic()?,
        workdir,
    };
    let dir = a.dir.unwrap_or_else(|| slurm::default_dir(&plan));
    let files = Scripts::new(&plan, &opts, &dir)?.write()?;
    println!(
        "study {} at {}: {} runs in {} waves -> {}",
        plan.name,
        plan.budget_name,
        plan.runs.len(),
        plan.waves.len(),
        files.dir.display()
    );
    if a.submit {
        print!("{}", slurm::submit(&files)?);
    } else {
        println!("submit with: bash {}", files.submit.display());
    }
    Ok(())
}
