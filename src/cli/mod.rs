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
    Train(train::TrainArgs),
    /// Cross-play evaluation of trained runs: a CSV (default in the first run's dir) and heatmaps.
    Eval(eval::EvalArgs),
    /// Watch trained agents play (GIF, HTML viewer, replay files) or take a seat yourself.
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
type CliResult = miette::Result<ExitCode>;

/// Parse the command line, run it, map the outcome to an exit code.
pub fn main() -> ExitCode {
    main_with_args(std::env::args_os())
}

/// [`main`] on the command line `args` (the program name first), for a host that is not
/// this binary: the Python package's `rpgc` command and the study runs it launches.
pub fn main_with_args<I, T>(args: I) -> ExitCode
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { ExitCode::from(2) } else { ExitCode::SUCCESS };
        }
    };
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
            ExitCode::from(1)
        }
    }
}
