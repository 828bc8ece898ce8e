//! Train a short self-play run on STORM into a run dir, then read its policy back and query
//! it: action probabilities for fresh observations, and a greedy episode of the policy
//! playing itself, stepped here through the env's library interface.
//!
//! ```text
//! cargo run --release --example query_policy -- [RUN_DIR] [UPDATES]
//! ```
//!
//! `RUN_DIR` (default `runs/query-policy`) is where the run is written; an existing run there
//! is resumed to `UPDATES` (default 40) rather than trained again.

use std::path::PathBuf;

use ndarray::{s, Array2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpgc::env::{self, EnvOptions, NUM_AGENTS};
use rpgc::run::{plan, AgentSource, PlanRequest, ProgressBar};
use rpgc::view::agent::choose;
use rpgc::view::{Mode, Policy};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let out = PathBuf::from(args.next().unwrap_or_else(|| "runs/query-policy".into()));
    let updates: usize = args.next().map_or(Ok(40), |a| a.parse())?;

    // `rpgc train specs/sp.rpg --env storm --updates N --seed 0 --out RUN_DIR`, as a call.
    let request = PlanRequest {
        spec: "specs/sp.rpg".into(),
        env: "storm".into(),
        updates: Some(updates),
        seed: Some(0),
        resume: out.join("checkpoints").exists(),
        out: Some(out.clone()),
        ..Default::default()
    };
    let report = plan(&request)?.run(ProgressBar::Shown)?;
    println!("{} trained for {} updates into {}", report.algorithm, report.updates, out.display());

    // The self-play agent is `p`; `rpgc play` reads policies the same way (`RUN:AGENT`).
    let policy =
        Policy::load(&AgentSource { run: out.clone(), agent: Some("p".into()) }, Mode::Greedy)?;
    let mut games = env::make("storm", 4, 7, &EnvOptions::new())?;
    let first = games.reset().clone();
    for seat in 0..NUM_AGENTS {
        let probs = policy
            .probs_rows(first.obs.slice(s![.., seat, ..]), first.legal.slice(s![.., seat, ..]))?;
        println!("seat {seat}, game 0: action probabilities {:.3}", probs.row(0));
    }

    // One episode per game with `p` in both seats, greedy, until every game has ended once.
    let num_envs = games.num_envs();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut returns = Array2::<f32>::zeros((num_envs, NUM_AGENTS));
    let mut ended = vec![false; num_envs];
    let mut batch = first;
    while !ended.iter().all(|&e| e) {
        // The env takes actions laid out `[game][seat]`.
        let mut actions = vec![0u32; num_envs * NUM_AGENTS];
        for seat in 0..NUM_AGENTS {
            let legal = batch.legal.slice(s![.., seat, ..]);
            let probs = policy.probs_rows(batch.obs.slice(s![.., seat, ..]), legal)?;
            for b in 0..num_envs {
                let mask = legal.row(b).to_vec();
                let action = choose(&probs.row(b).to_vec(), &mask, Mode::Greedy, &mut rng)?
                    .ok_or("a game with no legal action")?;
                actions[b * NUM_AGENTS + seat] = action as u32;
            }
        }
        batch = games.step(&actions).clone();
        for (b, ended) in ended.iter_mut().enumerate().filter(|(_, e)| !**e) {
            for seat in 0..NUM_AGENTS {
                returns[[b, seat]] += batch.reward[[b, seat]];
            }
            *ended = batch.done[b];
        }
    }
    println!("greedy self-play returns per game and seat:\n{returns:.3}");
    Ok(())
}
