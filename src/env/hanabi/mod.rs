//! The `hanabi` family: two-player Hanabi exactly as JaxMARL 0.2.0 plays it (rules, action
//! order, legal moves, rewards with bomb-0 scoring, and the observation with the V0 belief).
//!
//! Variants `hanabi:3x3`, `hanabi:4x4` and `hanabi:5x5` (the default; any `CxR` also works) use
//! the HLE card counts, 5 cards per hand, 8 info tokens and 3 lives; the options `colors`,
//! `ranks`, `hand_size`, `info_tokens`, `life_tokens` and `cards_of_rank_N` change each parameter.
//! Replay scripts pin the deck: `{"reset": {"deck": [[colour, rank], ...]}}` (0-based, first
//! dealt first, JaxMARL's `reset_from_deck_of_pairs` order).

mod game;
mod rules;
pub mod watch;

pub use game::Hanabi;
pub use rules::{hle_cards_of_rank, ObsLayout, Rules};
pub use watch::HanabiPins;

use rand_chacha::ChaCha8Rng;

use super::family::{replay_undrawn, ReplayResult};
use super::watch::{read_pins, Live};
use super::{EnvError, EnvOptions, EnvSpec, Family, MakeRequest, ReplayScript, VecEnv, Vectorized};

/// The registered variants: the paper's small decks and the full game.
const REGISTERED: [&str; 3] = ["3x3", "4x4", "5x5"];

/// Registered variants of this family.
pub fn variants() -> Vec<EnvSpec> {
    REGISTERED
        .iter()
        .filter_map(|v| Rules::from_variant(v, &EnvOptions::new()).ok())
        .map(|rules| rules.spec)
        .collect()
}

/// The `hanabi` family.
pub struct HanabiFamily;

impl Family for HanabiFamily {
    fn name(&self) -> &'static str {
        "hanabi"
    }

    fn variants(&self) -> Vec<EnvSpec> {
        variants()
    }

    /// `colors`, `ranks`, `hand_size`, `info_tokens`, `life_tokens`, `cards_of_rank_N`.
    fn takes_options(&self) -> bool {
        true
    }

    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError> {
        let rules = Rules::from_variant(req.variant, req.options)?;
        Ok(Box::new(Vectorized::new(Hanabi::new(rules), req.num_envs, req.seed)))
    }

    /// Replays from the pinned deck `reset.deck`.
    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult {
        let rules = Rules::from_variant(variant, &EnvOptions::new())?;
        let HanabiPins { deck } = read_pins(&script.reset)?;
        let mut game = Hanabi::new(rules);
        game.reset_from_deck(&deck)
            .map_err(|reason| EnvError::Replay(format!("`reset.deck` {reason}")))?;
        // Hanabi draws nothing after the deal.
        replay_undrawn(game, &script.actions, render)
    }

    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
        watch::live(variant, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_variants_are_registered_with_jaxmarl_sizes() {
        let specs = HanabiFamily.variants();
        let summary: Vec<(&str, usize, usize)> =
            specs.iter().map(|s| (s.name.as_str(), s.obs_dim, s.num_actions)).collect();
        assert_eq!(
            summary,
            [("hanabi:3x3", 278, 17), ("hanabi:4x4", 447, 19), ("hanabi:5x5", 658, 21)]
        );
        assert!(specs.iter().all(|s| s.episode_len > 0 && s.default_shaped_reward_factor == 0.0));
        assert_eq!(
            HanabiFamily.make_variant("", 2, 0, &EnvOptions::new()).unwrap().spec().name,
            "hanabi:5x5"
        );
    }

    #[test]
    fn unknown_options_are_rejected() {
        let mut options = EnvOptions::new();
        options.insert("colours".into(), 3.0);
        assert!(matches!(
            HanabiFamily.make_variant("3x3", 1, 0, &options),
            Err(EnvError::BadOption { .. })
        ));
    }

    /// Random legal play through the vectorized env: only one seat acts, the other's only move
    /// is the no-op, episodes end and reset, and a seed fixes everything.
    #[test]
    fn vectorized_play_is_legal_and_reproducible() {
        let run = |seed: u64| {
            let mut env = HanabiFamily.make_variant("3x3", 8, seed, &EnvOptions::new()).unwrap();
            let n = env.spec().num_actions;
            env.reset();
            let mut dones = 0;
            let mut returns = 0.0;
            let mut lengths = [0usize; 8];
            let episode_len = env.spec().episode_len;
            for t in 0..200 {
                let legal = env.batch().legal.clone();
                let mut actions = vec![0u32; 16];
                for e in 0..8 {
                    let counts: Vec<usize> =
                        (0..2).map(|s| (0..n).filter(|&a| legal[[e, s, a]]).count()).collect();
                    assert!(counts.contains(&1) && legal[[e, 0, n - 1]] != legal[[e, 1, n - 1]]);
                    for s in 0..2 {
                        let choices: Vec<usize> = (0..n).filter(|&a| legal[[e, s, a]]).collect();
                        actions[2 * e + s] = choices[(t * 7 + e * 3) % choices.len()] as u32;
                    }
                }
                let batch = env.step(&actions);
                for (length, &done) in lengths.iter_mut().zip(&batch.done) {
                    *length += 1;
                    assert!(*length <= episode_len, "episode_len bounds every game");
                    if done {
                        *length = 0;
                    }
                }
                dones += batch.done.iter().filter(|&&d| d).count();
                returns += batch.reward.column(0).sum();
            }
            (dones, returns, env.batch().obs.clone())
        };
        let (dones, _, obs) = run(3);
        assert!(dones > 8, "episodes finish and restart");
        assert_eq!(run(3).2, obs);
        assert_ne!(run(4).2, obs);
    }

    #[test]
    fn replay_errors_name_the_problem() {
        let deck: Vec<[i64; 2]> =
            (0..18).map(|i| [i % 3, [0, 0, 0, 1, 1, 2][(i / 3) as usize]]).collect();
        let reset = serde_json::json!({ "deck": deck });
        let records = HanabiFamily.replay_pins("3x3", &reset, &[[5, 16]], false).unwrap();
        assert_eq!(records.len(), 2);
        assert_eq!(records[1].reward, Some([1.0, 1.0]), "the first card, R1, plays");
        let err =
            HanabiFamily.replay_pins("3x3", &reset, &[[16, 16]], false).unwrap_err().to_string();
        assert!(err.contains("illegal"), "{err}");
        let err =
            HanabiFamily.replay_pins("3x3", &reset, &[[5, 17]], false).unwrap_err().to_string();
        assert!(err.contains("out of range"), "{err}");
        let err = HanabiFamily
            .replay_pins("3x3", &serde_json::json!({}), &[], false)
            .unwrap_err()
            .to_string();
        assert!(err.contains("reset.deck"), "{err}");
        let err = HanabiFamily
            .replay_pins("3x3", &serde_json::json!({ "deck": [[0, 0]] }), &[], false)
            .unwrap_err()
            .to_string();
        assert!(err.contains("reset.deck") && err.contains("18"), "{err}");
        let script = ReplayScript { env: "hanabi:9x9".into(), reset, actions: vec![] };
        assert!(crate::env::replay(&script, false).is_err());
    }
}
