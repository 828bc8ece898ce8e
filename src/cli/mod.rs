//! The command line (clap derive). Thin: each subcommand parses its arguments, calls one
//! stage's API and prints. Exit codes: 0 success, 1 invalid input, 2 bad command line.

mod args;
mod bench;
mod env;
mod eval;
mod lang;
mod play;
mod study;
mod study_slurm;
mod train;

use std::io::Write as _;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// rpgc: adversarial multi-agent learning that does not self-sabotage.
///
/// Algorithms are graphs written in `.rpg` spec files (see specs/). rpgc checks them for
/// irrational (self-sabotaging) objectives, compiles them into a training schedule and
/// trains them with Rational Policy Gradient on matrix games, STORM, Overcooked and Hanabi.
#[derive(Debug, Parser)]
#[command(name = "rpgc", version, about, long_about)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Check spec files and report every problem found.
    Check(lang::CheckArgs),
    /// Print the algorithm graph of a spec (dot or json).
    Graph(lang::GraphArgs),
    /// Print the training schedule a spec compiles to.
    Compile(lang::CompileArgs),
    /// Apply the RPG transform to a spec and print the result.
    Rationalize(lang::RationalizeArgs),
    /// Train a spec on an environment.
    #[command(after_help = "Examples:
  rpgc train ad_rpg --env matrix:demo --set lambda=1 --out runs/demo
  rpgc train ad_rpg --env matrix:demo --set lambda=1 --out runs/demo --updates 1000 --resume
  rpgc train specs/sp.rpg --env storm --cfg num_envs=16 --updates 50 --out runs/storm-sp
  rpgc train ap_rpg --env matrix:demo --load 'victim=runs/demo:b[0]' --dry-run")]
    Train(train::TrainArgs),
    /// Cross-play evaluation of trained runs: a CSV (default in the first run's dir) and heatmaps.
    #[command(after_help = "Examples:
  rpgc eval runs/demo
  rpgc eval runs/storm-sp --envs 64 --csv runs/storm-sp/grid.csv
  rpgc eval runs/demo --envs 64 --out runs/grids")]
    Eval(eval::EvalArgs),
    /// Watch trained agents play (GIF, HTML viewer, replay files) or take a seat yourself.
    #[command(after_help = "Examples:
  rpgc play runs/storm-sp --gif
  rpgc play runs/storm-sp:p runs/storm-sp:p --episodes 2 --greedy --html --out runs/storm-episodes")]
    Play(play::PlayArgs),
    /// Inspect environments: list, show, replay.
    #[command(subcommand)]
    Env(env::EnvCommand),
    /// Studies: plan, run, resume and report many runs (studies/*.ron).
    #[command(subcommand)]
    Study(study::StudyCommand),
    /// Measure the hot paths on this machine.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// Outcome of a subcommand that did not fail outright.
type CliResult = miette::Result<Exit>;

/// The exit status of a command line: 0 success, 1 invalid input, 2 bad command line. A
/// number a host can read ([`Exit::code`]), which `std::process::ExitCode` is not.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Exit(u8);

impl Exit {
    /// Success: 0.
    pub const SUCCESS: Exit = Exit(0);
    /// Invalid input (a spec with errors, a bad file, a failed run): 1.
    pub const FAILURE: Exit = Exit(1);
    /// A bad command line: 2.
    pub const USAGE: Exit = Exit(2);

    /// The process exit status.
    pub const fn code(self) -> u8 {
        self.0
    }
}

impl From<Exit> for ExitCode {
    fn from(exit: Exit) -> ExitCode {
        ExitCode::from(exit.0)
    }
}

/// Parse the command line, run it, map the outcome to an exit code.
pub fn main() -> ExitCode {
    main_with_args(std::env::args_os()).into()
}

/// [`main`] on the command line `args` (the program name first), for a host that is not
/// this binary: the Python package's `rpgc` command and the study runs it launches.
pub fn main_with_args<I, T>(args: I) -> Exit
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let printed = e.print().and_then(|()| std::io::stdout().flush());
            return match printed {
                Err(err) if !e.use_stderr() => stdout_failed(&err.to_string()),
                _ if e.use_stderr() => Exit::USAGE,
                _ => Exit::SUCCESS,
            };
        }
    };
    // `println!` panics when stdout cannot be written (a full disk, a closed file; a closed
    // pipe ends the process by SIGPIPE before): that is an error naming the cause, exit 1,
    // never a panic. Any other panic goes on as one.
    static HOOK: std::sync::Once = std::sync::Once::new();
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if stdout_failure(info.payload()).is_none() {
                previous(info);
            }
        }));
    });
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(cli)));
    match outcome {
        Ok(code) => match std::io::stdout().flush() {
            Ok(()) => code,
            Err(err) => stdout_failed(&err.to_string()),
        },
        Err(payload) => match stdout_failure(&*payload) {
            Some(cause) => stdout_failed(&cause),
            None => std::panic::resume_unwind(payload),
        },
    }
}

/// The cause of a panic that was `println!` failing to write stdout, if it was one.
fn stdout_failure(payload: &(dyn std::any::Any + Send)) -> Option<String> {
    let text = (payload.downcast_ref::<String>().map(String::as_str))
        .or_else(|| payload.downcast_ref::<&str>().copied())?;
    text.strip_prefix("failed printing to stdout: ").map(str::to_string)
}

/// Report that stdout could not be written, and exit 1.
fn stdout_failed(cause: &str) -> Exit {
    eprintln!("error: cannot write to standard output: {cause}");
    Exit::FAILURE
}

/// Run a parsed command line.
fn run(cli: Cli) -> Exit {
    let outcome = match cli.command {
        Command::Check(args) => lang::check(args),
        Command::Graph(args) => lang::graph(args),
        Command::Compile(args) => lang::compile(args),
        Command::Rationalize(args) => lang::rationalize(args),
        Command::Train(args) => train::train(args),
        Command::Eval(args) => eval::eval(args),
        Command::Play(args) => play::play(args),
        Command::Env(cmd) => env::run(cmd),
        Command::Study(cmd) => study::run(cmd),
        Command::Bench(cmd) => bench::run(cmd),
    };
    match outcome {
        Ok(code) => code,
        Err(report) => {
            eprintln!("{report:?}");
            Exit::FAILURE
        }
    }
}
