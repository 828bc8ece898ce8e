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

pub use game::Hanabi;
pub use rules::{hle_cards_of_rank, ObsLayout, Rules};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{
    check_action, reset_field, EnvError, EnvOptions, EnvSpec, Game, ReplayRecord, VecEnv,
    Vectorized, NUM_AGENTS,
};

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

/// Make `num_envs` instances of `variant` with `options` applied.
pub fn make(
    variant: &str,
    num_envs: usize,
    seed: u64,
    options: &EnvOptions,
) -> Result<Box<dyn VecEnv>, EnvError> {
    let rules = Rules::from_variant(variant, options)?;
    Ok(Box::new(Vectorized::new(Hanabi::new(rules), num_envs, seed)))
}

/// Replay a scripted episode of `variant` from the pinned deck `reset.deck`, stopping at the
/// first done.
pub fn replay(
    variant: &str,
    reset: &serde_json::Value,
    actions: &[[i64; NUM_AGENTS]],
    render: bool,
) -> Result<Vec<ReplayRecord>, EnvError> {
    let rules = Rules::from_variant(variant, &EnvOptions::new())?;
    let deck: Vec<[i64; 2]> = reset_field(reset, "deck")?;
    let mut game = Hanabi::new(rules);
    game.reset_from_deck(&deck)
        .map_err(|reason| EnvError::Replay(format!("`reset.deck` {reason}")))?;
    // Hanabi draws nothing after the deal, so this generator is never consulted.
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut records = vec![ReplayRecord::of(&game, 0, None, render)];
    for (t, &joint) in actions.iter().enumerate() {
        let legal = &records[records.len() - 1].legal;
        let joint = check_action(t, joint, legal)?;
        let outcome = game.step(joint, &mut rng);
        records.push(ReplayRecord::of(&game, t + 1, Some(outcome), render));
        if outcome.done {
            break;
        }
    }
    Ok(records)
}
