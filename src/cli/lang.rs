//! `rpgc check | graph | compile | rationalize`: the language front end on the command
//! line. Diagnostics go to stderr (miette, plain when stderr is not a terminal), results to
//! stdout. Exit 0 on success, 1 when a spec has errors, 2 for a bad command line.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::args::SetArgs;
use super::CliResult;
use crate::cli::Exit;
use crate::compile::{
    analyze, check_file, rationalize_source, schedule, schedule_text, spec_source, Checked,
    LangError,
};
use crate::graph::render::{to_dot, to_json};

/// Output format of `rpgc check` and `rpgc compile`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum CheckFormat {
    /// For people: rendered diagnostics with source excerpts, the readable schedule.
    Human,
    /// For programs: one JSON document (every diagnostic of every file, or the schedule).
    Json,
}

/// Arguments of `rpgc check`.
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Check spec files and report every problem found: syntax, unknown or duplicate \
names, the rationality (RPO) constraint, manipulator rules, weights. Warnings do not fail the check. \
Exit status: 0 when no file has errors, 1 when any has, 2 for a bad command line.

Examples:
  rpgc check specs/ad_rpg.rpg specs/ap_rpg.rpg
  rpgc check specs/at_rpg.rpg --format json"
)]
pub struct CheckArgs {
    /// Spec files (a bare name with no such file is the shipped spec of that name, `ad_rpg`).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// How to print diagnostics.
    #[arg(long, value_enum, default_value = "human")]
    pub format: CheckFormat,
    #[command(flatten)]
    pub set: SetArgs,
}

/// Output format of `rpgc graph`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum GraphFormat {
    /// Graphviz dot, styled like the paper's figure (`| dot -Tsvg > graph.svg`).
    Dot,
    /// Nodes and edges as JSON.
    Json,
}

/// Arguments of `rpgc graph`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Print the algorithm graph of a spec: agents as nodes styled by role, \
each objective term as an arrow out of its learner labelled with its weight and whose return it takes.

Examples:
  rpgc graph specs/ad_rpg.rpg --format json
  rpgc graph specs/ap_rpg.rpg --set eps=0.2")]
pub struct GraphArgs {
    /// Spec file, or the name of a shipped spec (`ad_rpg`) where no such file exists.
    pub file: PathBuf,
    /// Output format.
    #[arg(long, value_enum, default_value = "dot")]
    pub format: GraphFormat,
    #[command(flatten)]
    pub set: SetArgs,
}

/// Arguments of `rpgc compile`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Print the training schedule a spec compiles to: agents, rollout groups \
(ordered seat pairs), each learner's weighted terms and the phases of one update.

Examples:
  rpgc compile specs/ap_rpg.rpg
  rpgc compile specs/ad_rpg.rpg --set n=3 --format json")]
pub struct CompileArgs {
    /// Spec file, or the name of a shipped spec (`ad_rpg`) where no such file exists.
    pub file: PathBuf,
    /// Output format: the readable listing, or the schedule as JSON (the trainer's input).
    #[arg(long, value_enum, default_value = "human")]
    pub format: CheckFormat,
    /// The same as `--format json` (kept for scripts that use it).
    #[arg(long, hide = true)]
    pub json: bool,
    #[command(flatten)]
    pub set: SetArgs,
}

/// Arguments of `rpgc rationalize`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Apply the RPG transform and print the resulting spec: every base with an \
irrational term gets a manipulator that takes over its objective; the base best-responds to it \
(weight 1 - k·eps) and keeps partner-play terms of weight eps with each agent it was evaluated with.
The output keeps the spec's params, `for` loops, `if` guards and weight expressions, adds \
`param eps`, and takes the `--set` values as its defaults, so it sweeps with `--set` like a \
hand-written RPG spec. Which bases get a manipulator is decided at the params given. Where the \
structure admits no provably equal rewrite (a declaration irrational in some iterations only, a \
partner count that is no expression of the params), the output is unrolled at those params \
instead, and its header says why.

Examples:
  rpgc rationalize specs/at.rpg
  rpgc rationalize specs/ad.rpg --eps 0.05
  rpgc rationalize specs/comedi.rpg --set k=2")]
pub struct RationalizeArgs {
    /// Spec file, or the name of a shipped spec (`ad_rpg`) where no such file exists.
    pub file: PathBuf,
    /// Partner-play weight of the rationalized bases.
    #[arg(long, default_value_t = 0.1)]
    pub eps: f64,
    #[command(flatten)]
    pub set: SetArgs,
}

/// Prints every problem of `err` to stderr.
fn report(err: &LangError) {
    eprint!("{}", err.render(std::io::stderr().is_terminal(), 100));
}

/// Checks one file; warnings are printed, errors printed and returned as `None`.
fn load(path: &Path, sets: &[(String, f64)]) -> Option<Checked> {
    match check_file(path, sets) {
        Ok(c) => {
            report(&c.warnings);
            Some(c)
        }
        Err(e) => {
            report(&e);
            eprintln!("{}", e.summary());
            None
        }
    }
}

/// `rpgc check FILE...`.
pub fn check(args: CheckArgs) -> CliResult {
    let mut any_errors = false;
    let mut json_files = Vec::new();
    for path in &args.files {
        let file = path.display().to_string();
        let (src, problems) = match spec_source(path) {
            Ok(src) => {
                let (_, problems) = analyze(&src, &args.set.sets);
                (src, problems)
            }
            Err(e) => (String::new(), e.problems),
        };
        let err = LangError::new(&file, &src, problems);
        any_errors |= err.has_errors();
        match args.format {
            CheckFormat::Human => {
                report(&err);
                if err.has_errors() {
                    eprintln!("{}", err.summary());
                } else {
                    println!(
                        "{}: ok ({} warning{})",
                        file,
                        err.warning_count(),
                        if err.warning_count() == 1 { "" } else { "s" }
                    );
                }
            }
            CheckFormat::Json => {
                json_files.push(err.to_json());
            }
        }
    }
    if let CheckFormat::Json = args.format {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "files": json_files })).unwrap_or_default()
        );
    }
    Ok(if any_errors { Exit::FAILURE } else { Exit::SUCCESS })
}

/// `rpgc graph FILE --format dot|json`.
pub fn graph(args: GraphArgs) -> CliResult {
    let Some(c) = load(&args.file, &args.set.sets) else { return Ok(Exit::FAILURE) };
    match args.format {
        GraphFormat::Dot => print!("{}", to_dot(&c.algorithm)),
        GraphFormat::Json => {
            println!("{}", serde_json::to_string_pretty(&to_json(&c.algorithm)).unwrap_or_default())
        }
    }
    Ok(Exit::SUCCESS)
}

/// `rpgc compile FILE [--format human|json]`.
pub fn compile(args: CompileArgs) -> CliResult {
    let Some(c) = load(&args.file, &args.set.sets) else { return Ok(Exit::FAILURE) };
    let s = schedule(&c.algorithm);
    if args.json || matches!(args.format, CheckFormat::Json) {
        println!(
            "{}",
            serde_json::to_string_pretty(&s)
                .map_err(|e| miette::miette!("cannot print the schedule: {e}"))?
        );
    } else {
        print!("{}", schedule_text(&s));
    }
    Ok(Exit::SUCCESS)
}

/// `rpgc rationalize FILE [--eps X]`.
pub fn rationalize(args: RationalizeArgs) -> CliResult {
    if !(args.eps.is_finite() && args.eps >= 0.0 && args.eps < 1.0) {
        eprintln!("error: --eps must be a number in [0, 1), got {}", args.eps);
        return Ok(Exit::USAGE);
    }
    let file = args.file.display().to_string();
    let src = match spec_source(&args.file) {
        Ok(s) => s,
        Err(e) => {
            report(&e);
            return Ok(Exit::FAILURE);
        }
    };
    match rationalize_source(&file, &src, &args.set.sets, args.eps) {
        Ok(text) => {
            print!("{text}");
            Ok(Exit::SUCCESS)
        }
        Err(e) => {
            report(&e);
            eprintln!("{}", e.summary());
            Ok(Exit::FAILURE)
        }
    }
}
