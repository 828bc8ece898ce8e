//! Playing one episode between two players and keeping it: the replay script (the file
//! `rpgc env replay` reads), one record per step (actions, both players' probabilities,
//! rewards) and every state, for pictures.

use std::path::Path;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::agent::Player;
use super::live::State;
use super::ViewError;
use crate::env::{ReplayScript, NUM_AGENTS};
use crate::io::write_atomic;

/// One step of a played episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step number, 1 for the first step.
    pub t: usize,
    /// The joint action played.
    pub actions: [usize; NUM_AGENTS],
    /// Each seat's action probabilities (`None` for a person).
    pub probs: [Option<Vec<f32>>; NUM_AGENTS],
    /// The game's reward per seat.
    pub reward: [f32; NUM_AGENTS],
    /// The shaping reward per seat (Overcooked; zero elsewhere).
    pub shaped_reward: [f32; NUM_AGENTS],
    /// The step ended the episode.
    pub done: bool,
    /// The step ended in a state the env marks (`storm:sabotage`: an agent on the sabotage
    /// cell); written only when true, so files of envs that mark nothing are unchanged.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub marked: bool,
}

/// What `episode-K.steps.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepsFile {
    /// The env.
    pub env: String,
    /// The players, seat 0 first.
    pub agents: [String; NUM_AGENTS],
    /// The names of the env's actions, by index.
    pub action_names: Vec<String>,
    /// The sum of the game's rewards per seat.
    pub returns: [f32; NUM_AGENTS],
    /// Every step.
    pub steps: Vec<StepRecord>,
}

/// A played episode.
#[derive(Clone, Debug)]
pub struct Episode {
    /// The replay script that plays it again.
    pub script: ReplayScript,
    /// The steps, with the players' probabilities.
    pub steps: StepsFile,
    /// The state after each step, the reset first (`steps + 1` entries).
    pub states: Vec<State>,
}

/// Play one episode of `env` from a reset drawn from `env_rng`; players draw from
/// `action_rng`. `watch` sees every state as it is reached (the reset first).
pub fn play(
    env: &str,
    mut seats: [&mut dyn Player; NUM_AGENTS],
    env_rng: &mut ChaCha8Rng,
    action_rng: &mut ChaCha8Rng,
    mut watch: impl FnMut(&State, Option<&StepRecord>),
) -> Result<Episode, ViewError> {
    let mut live = State::start(env, env_rng)?;
    let spec = live.spec().clone();
    let agents = [seats[0].label(), seats[1].label()];
    let mut states = vec![live.clone()];
    let mut steps = Vec::new();
    let mut returns = [0.0; NUM_AGENTS];
    watch(&live, None);
    for t in 1..=spec.episode_len {
        let mut actions = [0; NUM_AGENTS];
        let mut probs: [Option<Vec<f32>>; NUM_AGENTS] = [None, None];
        for (seat, player) in seats.iter_mut().enumerate() {
            let legal = live.legal(seat);
            let choice = player.act(&live, seat, &legal, action_rng)?;
            if !legal.get(choice.action).copied().unwrap_or(false) {
                return Err(ViewError::Agent(format!(
                    "{} chose action {} in seat {seat}, which is illegal there",
                    player.label(),
                    choice.action
                )));
            }
            actions[seat] = choice.action;
            probs[seat] = choice.probs;
        }
        let out = live.step(actions, env_rng);
        for (r, x) in returns.iter_mut().zip(out.reward) {
            *r += x;
        }
        let record = StepRecord {
            t,
            actions,
            probs,
            reward: out.reward,
            shaped_reward: out.shaped_reward,
            done: out.done,
            marked: out.marked,
        };
        states.push(live.clone());
        watch(&live, Some(&record));
        steps.push(record);
        if out.done {
            break;
        }
    }
    let script = ReplayScript {
        env: spec.name.clone(),
        reset: live.reset_pins(),
        actions: steps.iter().map(|s| s.actions.map(|a| a as i64)).collect(),
    };
    let action_names = live.action_names();
    Ok(Episode {
        script,
        steps: StepsFile { env: spec.name, agents, action_names, returns, steps },
        states,
    })
}

impl Episode {
    /// Steps that ended in a state the env marks.
    pub fn marked_steps(&self) -> usize {
        self.steps.steps.iter().filter(|s| s.marked).count()
    }

    /// Write `{stem}.json` (the replay script) and `{stem}.steps.json` into `dir`.
    pub fn write_files(&self, dir: &Path, stem: &str) -> Result<(), ViewError> {
        let script = serde_json::to_string_pretty(&self.script)
            .map_err(|e| ViewError::io(dir, e.to_string()))?;
        write_atomic(&dir.join(format!("{stem}.json")), script.as_bytes())?;
        let steps =
            serde_json::to_string(&self.steps).map_err(|e| ViewError::io(dir, e.to_string()))?;
        Ok(write_atomic(&dir.join(format!("{stem}.steps.json")), steps.as_bytes())?)
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng};

    use super::*;
    use crate::view::agent::Choice;

    /// Uniform over the legal actions.
    struct Random;

    impl Player for Random {
        fn label(&self) -> String {
            "random".into()
        }

        fn act(
            &mut self,
            _: &State,
            _: usize,
            legal: &[bool],
            rng: &mut ChaCha8Rng,
        ) -> Result<Choice, ViewError> {
            let options: Vec<usize> = (0..legal.len()).filter(|&a| legal[a]).collect();
            let action = options[rng.random_range(0..options.len())];
            Ok(Choice { action, probs: None })
        }
    }

    /// Every recorded episode replays through `env::replay` to the same rewards and dones,
    /// including STORM episodes with soft-reset respawns and collision flips.
    #[test]
    fn recorded_episodes_replay_to_the_same_rewards() {
        let mut pinned_draws = [false; 2];
        let envs = [
            ("storm", 300),
            ("overcooked:coord_ring", 2),
            ("hanabi:3x3", 5),
            ("repeated:coordination", 3),
        ];
        for (env, episodes) in envs {
            for k in 0..episodes {
                let mut env_rng = ChaCha8Rng::seed_from_u64(k);
                let mut act_rng = ChaCha8Rng::seed_from_u64(1000 + k);
                let (mut a, mut b) = (Random, Random);
                let mut seen = 0;
                let ep = play(env, [&mut a, &mut b], &mut env_rng, &mut act_rng, |_, _| seen += 1)
                    .unwrap();
                assert_eq!(seen, ep.states.len());
                assert_eq!(ep.states.len(), ep.steps.steps.len() + 1);
                let text = serde_json::to_string(&ep.script).unwrap();
                let script: ReplayScript = serde_json::from_str(&text).unwrap();
                let records = crate::env::replay(&script, false).unwrap();
                assert_eq!(records.len(), ep.states.len(), "{env} episode {k}");
                for (rec, step) in records[1..].iter().zip(&ep.steps.steps) {
                    assert_eq!(rec.reward, Some(step.reward), "{env} episode {k} step {}", step.t);
                    assert_eq!(rec.done, Some(step.done));
                    assert_eq!(rec.obs, [ep.states[step.t].obs(0), ep.states[step.t].obs(1)]);
                }
                assert!(ep.steps.steps.last().is_some_and(|s| s.done));
                // STORM's pins: respawn pairs and collision flips, written as they were drawn.
                let reset = &ep.script.reset;
                pinned_draws[0] |=
                    reset.get("respawns").and_then(|r| r.as_array()).is_some_and(|r| !r.is_empty());
                pinned_draws[1] |=
                    reset.get("flips").and_then(|f| f.as_array()).is_some_and(|f| !f.is_empty());
            }
        }
        assert_eq!(pinned_draws, [true, true], "some STORM episode respawned and some flipped");
    }
}
