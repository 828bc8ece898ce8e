//! The `overcooked` family: JaxMARL 0.2.0's Overcooked (v1) on its five classic kitchens.
//!
//! Two cooks share a kitchen: carry three onions into a pot, wait 20 steps for the soup,
//! plate it and deliver it for 20 points each. The rules, layouts, observation (H, W, 26)
//! and rewards (including the dense `shaped_reward`) match JaxMARL's `overcooked.py`, and
//! `tests/overcooked_fidelity.rs` checks that against episodes recorded from it.
//!
//! Names: `overcooked:LAYOUT` with LAYOUT one of `cramped_room` (also plain `overcooked`),
//! `asymm_advantages`, `coord_ring`, `forced_coord`, `counter_circuit`. Replay files pin the
//! only random draw, the agents' initial facings: `"reset": {"dirs": [d0, d1]}` with 0 up,
//! 1 down, 2 right, 3 left.

mod game;
mod layout;
pub mod watch;

pub use game::{
    Overcooked, DELIVERY_REWARD, PLACEMENT_IN_POT_REWARD, PLATE_PICKUP_REWARD, POT_EMPTY, POT_FULL,
    POT_READY, SOUP_PICKUP_REWARD,
};
pub use layout::{by_name, Cell, Layout, EPISODE_LEN, LAYOUTS};
pub use watch::OvercookedPins;

use rand_chacha::ChaCha8Rng;

use super::family::{replay_undrawn, unknown_variant, ReplayResult};
use super::watch::{read_pins, Live};
use super::{EnvError, EnvSpec, Family, MakeRequest, ReplayScript, VecEnv, Vectorized, NUM_AGENTS};

/// Actions: 0 up, 1 down, 2 right, 3 left, 4 stay, 5 interact.
pub const NUM_ACTIONS: usize = 6;
/// The first non-move action; 0..4 move (and turn) in direction `action`.
pub const ACTION_STAY: usize = 4;
/// Use whatever the agent faces.
pub const ACTION_INTERACT: usize = 5;

/// Channels per cell of the observation (JaxMARL's `get_obs`).
pub const OBS_CHANNELS: usize = 26;
/// Channel 0 marks the observing agent's cell, channel 1 the other agent's.
pub const CH_POSITION: usize = 0;
/// Channels 2..6: the observer's facing (one-hot, at its cell); 6..10 the other's.
pub const CH_FACING: usize = 2;
/// Pot cells.
pub const CH_POT: usize = 10;
/// Counters with nothing on them.
pub const CH_COUNTER: usize = 11;
/// Onion piles.
pub const CH_ONION_PILE: usize = 12;
/// Plate piles (channel 13, tomato piles, is always zero).
pub const CH_PLATE_PILE: usize = 14;
/// Delivery spots.
pub const CH_GOAL: usize = 15;
/// Onions in a pot that has not started cooking (0..=3; channel 17, tomatoes, is zero).
pub const CH_ONIONS_IN_POT: usize = 16;
/// Onions in a cooking or cooked soup, in a pot or on a dish (3; channel 19 is zero).
pub const CH_ONIONS_IN_SOUP: usize = 18;
/// Cooking time left (19..=1 while cooking, else 0).
pub const CH_COOK_TIME: usize = 20;
/// Ready soups: cooked pots and dishes, on counters or in hands.
pub const CH_SOUP_READY: usize = 21;
/// Loose or held plates.
pub const CH_PLATE: usize = 22;
/// Loose or held onions (channel 24, tomatoes, is zero).
pub const CH_ONION: usize = 23;
/// All ones in the last 40 steps.
pub const CH_URGENCY: usize = 25;

/// What a cook holds, or what lies on a counter.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Item {
    /// Empty hands, bare counter.
    #[default]
    Nothing,
    /// A raw onion.
    Onion,
    /// An empty plate.
    Plate,
    /// A plated soup ("dish").
    Dish,
}

impl Item {
    /// Lower-case name, for pictures.
    pub fn name(self) -> &'static str {
        match self {
            Item::Nothing => "nothing",
            Item::Onion => "an onion",
            Item::Plate => "a plate",
            Item::Dish => "a soup",
        }
    }
}

fn resolve(variant: &str) -> Result<&'static Layout, EnvError> {
    by_name(variant).ok_or_else(|| {
        let known = LAYOUTS.iter().map(|l| l.spec.name.as_str());
        unknown_variant(format!("overcooked:{variant}"), known)
    })
}

/// The `overcooked` family.
pub struct OvercookedFamily;

impl Family for OvercookedFamily {
    fn name(&self) -> &'static str {
        "overcooked"
    }

    /// One variant per kitchen.
    fn variants(&self) -> Vec<EnvSpec> {
        LAYOUTS.iter().map(|layout| layout.spec.clone()).collect()
    }

    /// `req.variant` is a layout name (`""` is `cramped_room`). Overcooked takes no options:
    /// the shaped-reward factor is the trainer's to apply.
    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError> {
        let layout = resolve(req.variant)?;
        let game = Overcooked::new(layout, [0; NUM_AGENTS]);
        Ok(Box::new(Vectorized::new(game, req.num_envs, req.seed)))
    }

    /// Replays from the pinned facings `reset.dirs`.
    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult {
        let layout = resolve(variant)?;
        let OvercookedPins { dirs } = read_pins(&script.reset)?;
        let mut facing = [0u8; NUM_AGENTS];
        for (seat, &d) in dirs.iter().enumerate() {
            if !(0..4).contains(&d) {
                return Err(EnvError::Replay(format!(
                    "`reset.dirs[{seat}]` is {d}; a facing is 0 (up), 1 (down), 2 (right) or 3 (left)"
                )));
            }
            facing[seat] = d as u8;
        }
        // The facings were the episode's only random draw.
        replay_undrawn(Overcooked::new(layout, facing), &script.actions, render)
    }

    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
        watch::live(variant, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvOptions;
    use serde_json::json;

    #[test]
    fn every_layout_is_registered_and_the_default_is_cramped_room() {
        let names: Vec<String> = OvercookedFamily.variants().into_iter().map(|s| s.name).collect();
        assert_eq!(
            names,
            [
                "overcooked:cramped_room",
                "overcooked:asymm_advantages",
                "overcooked:coord_ring",
                "overcooked:forced_coord",
                "overcooked:counter_circuit"
            ]
        );
        let env = OvercookedFamily.make_variant("", 3, 0, &EnvOptions::new()).unwrap();
        assert_eq!(env.spec().name, "overcooked:cramped_room");
        assert_eq!(env.spec().default_shaped_reward_factor, 1.0);
        assert_eq!((env.spec().num_actions, env.spec().episode_len), (6, 400));
        assert!(OvercookedFamily.make_variant("kitchen", 1, 0, &EnvOptions::new()).is_err());
    }

    #[test]
    fn options_are_rejected_by_name() {
        let mut options = EnvOptions::new();
        options.insert("max_steps".into(), 10.0);
        let err = OvercookedFamily.make_variant("coord_ring", 1, 0, &options).err().unwrap();
        assert!(matches!(err, EnvError::BadOption { ref key, .. } if key == "max_steps"), "{err}");
    }

    #[test]
    fn bad_replay_files_are_clear_errors() {
        let err = |reset: serde_json::Value, actions: &[[i64; 2]]| {
            OvercookedFamily
                .replay_pins("cramped_room", &reset, actions, false)
                .err()
                .unwrap()
                .to_string()
        };
        assert!(err(json!({}), &[]).contains("reset.dirs"));
        assert!(err(json!({"dirs": [0]}), &[]).contains("`reset`: invalid length 1"));
        assert!(err(json!({"dirs": [0, 4]}), &[]).contains("reset.dirs[1]"));
        assert!(err(json!({"dirs": [0, 1]}), &[[0, 6]]).contains("out of range"));
        assert!(err(json!({"dirs": [0, 1]}), &[[4, 4], [-1, 0]]).contains("step 2"));
    }

    #[test]
    fn replay_stops_at_the_first_done() {
        let actions = vec![[4, 4]; 405];
        let records = OvercookedFamily
            .replay_pins("forced_coord", &json!({"dirs": [3, 2]}), &actions, true)
            .unwrap();
        assert_eq!(records.len(), 401);
        assert_eq!(records[400].done, Some(true));
        assert!(records[399].done == Some(false) && records[0].done.is_none());
        assert_eq!(records[1].shaped_reward, Some([0.0, 0.0]));
        assert!(records[0].frame.as_deref().unwrap().starts_with("WWWPW\nO W1P\nO0W W\n"));
    }

    #[test]
    fn a_seed_fixes_the_facings_of_every_env() {
        let first_obs = |seed: u64| {
            let mut env =
                OvercookedFamily.make_variant("coord_ring", 64, seed, &EnvOptions::new()).unwrap();
            env.reset().obs.clone()
        };
        assert_eq!(first_obs(5), first_obs(5));
        assert_ne!(first_obs(5), first_obs(6));
    }

    #[test]
    fn vectorized_runs_reset_between_episodes() {
        let mut env =
            OvercookedFamily.make_variant("counter_circuit", 4, 7, &EnvOptions::new()).unwrap();
        env.reset();
        let actions = vec![4u32; 8];
        for _ in 0..399 {
            assert!(!env.step(&actions).done.iter().any(|&d| d));
        }
        let batch = env.step(&actions);
        assert!(batch.done.iter().all(|&d| d));
        // The first observation of the next episode: no urgency.
        let obs = batch.obs.as_slice().unwrap();
        assert!(obs.chunks(OBS_CHANNELS).all(|cell| cell[CH_URGENCY] == 0.0));
    }
}
