//! A new algorithm, written as a spec in this file, checked, compiled and trained on a
//! custom matrix game (`examples/games/stag_hunt.ron`), with no run dir.
//!
//! ```text
//! cargo run --release --example new_algorithm -- [UPDATES]
//! ```
//!
//! The algorithm is self-play made robust by an adversarial partner: a victim plays itself
//! with weight `1 − w` and an adversary with weight `w`. Written naively (`DRAFT`), the
//! adversary minimizes the victim's return directly, and `check_source` refuses it: such an
//! adversary would learn to sabotage the game rather than find the victim's weaknesses. The
//! rationality-preserving version (`SPEC`) lets a manipulator carry the adversarial
//! objective and shape an adversary that best-responds to it, as the paper's RPG does.

use rpgc::compile::{check_source, compile_source};
use rpgc::train::{Config, Trainer};

/// The naive draft: an adversary with a negative weight on the victim's return.
const DRAFT: &str = "\
algorithm robust_sp_draft
param w = 0.5
base victim
base adversary
victim    -> (victim, victim)      : 1 - w
victim    -> (victim@0, adversary) : w
adversary -> (victim@0, adversary) : -1
";

/// The same objective, rationality-preserving: the adversary best-responds to its
/// manipulator (and, with weight `eps`, to the victim), and the manipulator drives the
/// victim's return down.
const SPEC: &str = "\
algorithm robust_sp \"Self-play robust to a rational adversary\"
param w = 0.5
param eps = 0.1
base victim
base adversary
manipulator adversary_m shapes adversary
victim      -> (victim, victim)           : 1 - w
victim      -> (victim@0, adversary)      : w
adversary   -> (adversary@1, adversary_m) : 1 - eps
adversary   -> (adversary@1, victim)      : eps
adversary_m -> (victim@0, adversary)      : -1
";

const GAME: &str = "matrix:examples/games/stag_hunt.ron";

fn main() -> miette::Result<()> {
    let updates: usize = match std::env::args().nth(1) {
        Some(arg) => {
            arg.parse().map_err(|_| miette::miette!("UPDATES must be a count, got `{arg}`"))?
        }
        None => 600,
    };

    // The checker's diagnostics are miette reports: spans into the source, a code, help.
    match check_source("robust_sp_draft.rpg", DRAFT, &[]) {
        Err(refused) => println!("the draft is refused:\n{:?}", miette::Report::new(refused)),
        Ok(_) => return Err(miette::miette!("the irrational draft was accepted")),
    }

    // `--set`-like params override the spec's defaults before it is compiled.
    let schedule = compile_source("robust_sp.rpg", SPEC, &[("w".to_string(), 0.5)])?;
    println!("{} compiles to {} agents", schedule.algorithm, schedule.agents.len());

    let mut config = Config::defaults("matrix", 0.0);
    config.updates = updates;
    config.seed = 0;
    let mut trainer = Trainer::new(schedule, config, GAME).map_err(|e| miette::miette!("{e}"))?;
    for _ in 0..updates {
        trainer.update().map_err(|e| miette::miette!("{e}"))?;
    }

    // Row seat: hunt the stag (action 0) or the hare (action 1).
    for (i, agent) in trainer.schedule.agents.iter().enumerate() {
        let [row, col] = trainer.matrix_policy(i);
        println!("{:<12} seat 0: {:?}  seat 1: {:?}", agent.name, rounded(&row), rounded(&col));
    }
    Ok(())
}

fn rounded(p: &[f32]) -> Vec<f32> {
    p.iter().map(|x| (x * 100.0).round() / 100.0).collect()
}
