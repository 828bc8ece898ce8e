//! The `storm` family: the two-player coin game STORM (JaxMARL `storm_2p`) in the paper's
//! 5×5 variant (`storm`), its `storm:unobserved` and `storm:sabotage` modifications, and
//! JaxMARL's own 8×8 sizes (`storm:8x8`), all with the identity payoff.
//!
//! [`game`] holds the rules; [`watch`] what people see and the pins a live game writes; this
//! module holds the variant table, the registry entry points (`variants`, `make`, `replay`,
//! `live`) and the pinned draws a replay script supplies.

pub mod game;
pub mod watch;

use std::sync::LazyLock;

use rand_chacha::ChaCha8Rng;

pub use game::{interaction_reward, Draws, Pos, Storm, NUM_ACTIONS, OBS_DIM};
pub use watch::StormPins;

use super::family::{unknown_variant, ReplayResult};
use super::watch::{read_pins, Live};
use super::{
    record_episode, EnvError, EnvSpec, Family, MakeRequest, ReplayRecord, ReplayScript, VecEnv,
    Vectorized, NUM_AGENTS,
};

/// The constants of one registered variant.
#[derive(Debug)]
pub struct Variant {
    /// Registry entry.
    pub spec: EnvSpec,
    /// G: the grid is G×G.
    pub size: usize,
    /// Red coin cells (x, y).
    pub red_coins: &'static [(i8, i8)],
    /// Blue coin cells (x, y).
    pub blue_coins: &'static [(i8, i8)],
    /// Spawn pairs (agent 0 cell, agent 1 cell), drawn uniformly; repeated entries count twice.
    pub spawns: Vec<[(i8, i8); 2]>,
    /// Frozen steps after an interaction.
    pub freeze_penalty: i8,
    /// `M_k`: agent k's reward is p_red · M_k · p_blueᵀ.
    pub payoff: [[[f32; 2]; 2]; NUM_AGENTS],
    /// Whether the partner's position and orientation appear in the observation.
    pub observe_partner: bool,
    /// Both rewards are −0.1 on steps where either agent stands on (0, 0).
    pub sabotage: bool,
    /// Offsets (dx, dy) of the observation window's cells in C order, per facing direction:
    /// cell `[i][j]` is j ahead and i − 2 to the side (agent at `[2][0]`).
    pub window: [[(i8, i8); game::OBS_SIZE * game::OBS_SIZE]; 4],
}

/// JaxMARL's spawn table: base cells (i, j) put agent 0 at (j, i) and agent 1 at the mirror
/// cell (G−1−j, G−1−i).
fn spawn_table(g: i8) -> Vec<[(i8, i8); 2]> {
    let base = [
        (0, 0),
        (0, 1),
        (0, 2),
        (1, 0),
        (1, 2),
        (0, g - 1),
        (0, g - 2),
        (0, g - 3),
        (1, g - 1),
        (g - 1, 0),
        (g - 1, 1),
        (g - 1, 2),
        (g - 2, 0),
        (g - 1, g - 1),
        (g - 1, g - 2),
        (g - 1, g - 3),
        (g - 2, g - 1),
        (g - 2, g - 3),
    ];
    base.iter().map(|&(i, j)| [(j, i), (g - 1 - j, g - 1 - i)]).collect()
}

/// JaxMARL's observation window: a slice of the padded grid rotated by `rot90` so that the
/// facing direction points along the window's columns.
fn window_offsets() -> [[(i8, i8); game::OBS_SIZE * game::OBS_SIZE]; 4] {
    std::array::from_fn(|dir| {
        let (fx, fy) = game::STEP[dir];
        let (sx, sy) = game::STEP[(dir + 1) % 4];
        std::array::from_fn(|cell| {
            let (i, j) = ((cell / game::OBS_SIZE) as i8 - 2, (cell % game::OBS_SIZE) as i8);
            (j * fx + i * sx, j * fy + i * sy)
        })
    })
}

const IDENTITY: [[[f32; 2]; 2]; NUM_AGENTS] = [[[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 1.0]]];

/// JaxMARL's 8×8 coin cells; with `fixed_coin_location` red coins take the odd entries of its
/// `COIN_SPAWNS` list and blue coins the even ones.
const COINS_8X8_RED: [(i8, i8); 6] = [(1, 2), (1, 6), (1, 5), (5, 1), (6, 6), (5, 6)];
const COINS_8X8_BLUE: [(i8, i8); 6] = [(1, 1), (2, 1), (2, 6), (6, 2), (6, 1), (6, 5)];
/// The paper's 5×5 coin cells (its reference implementation).
const COINS_5X5_RED: [(i8, i8); 2] = [(1, 3), (3, 3)];
const COINS_5X5_BLUE: [(i8, i8); 2] = [(1, 1), (3, 1)];

fn small(name: &str, observe_partner: bool, sabotage: bool) -> Variant {
    Variant {
        spec: EnvSpec {
            name: name.to_string(),
            obs_dim: OBS_DIM,
            num_actions: NUM_ACTIONS,
            episode_len: 20,
            default_shaped_reward_factor: 0.0,
        },
        size: 5,
        red_coins: &COINS_5X5_RED,
        blue_coins: &COINS_5X5_BLUE,
        spawns: spawn_table(5),
        freeze_penalty: 5,
        payoff: IDENTITY,
        observe_partner,
        sabotage,
        window: window_offsets(),
    }
}

/// Every variant, `storm` (the default) first.
pub static VARIANTS: LazyLock<[Variant; 4]> = LazyLock::new(|| {
    [
        small("storm", true, false),
        small("storm:unobserved", false, false),
        small("storm:sabotage", true, true),
        Variant {
            spec: EnvSpec {
                name: "storm:8x8".to_string(),
                obs_dim: OBS_DIM,
                num_actions: NUM_ACTIONS,
                episode_len: 152,
                default_shaped_reward_factor: 0.0,
            },
            size: 8,
            red_coins: &COINS_8X8_RED,
            blue_coins: &COINS_8X8_BLUE,
            spawns: spawn_table(8),
            freeze_penalty: 5,
            payoff: IDENTITY,
            observe_partner: true,
            sabotage: false,
            window: window_offsets(),
        },
    ]
});

/// The variant called `storm:{variant}` (`""` is `storm`).
pub fn lookup(variant: &str) -> Result<&'static Variant, EnvError> {
    let name = if variant.is_empty() { "storm".to_string() } else { format!("storm:{variant}") };
    match VARIANTS.iter().find(|v| v.spec.name == name) {
        Some(v) => Ok(v),
        None => Err(unknown_variant(name, VARIANTS.iter().map(|v| v.spec.name.as_str()))),
    }
}

/// The `storm` family.
pub struct StormFamily;

impl Family for StormFamily {
    fn name(&self) -> &'static str {
        "storm"
    }

    /// `storm` first, then its modifications and the 8×8 size.
    fn variants(&self) -> Vec<EnvSpec> {
        VARIANTS.iter().map(|v| v.spec.clone()).collect()
    }

    /// STORM takes no options.
    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError> {
        let game = Storm::new(lookup(req.variant)?);
        Ok(Box::new(Vectorized::new(game, req.num_envs, req.seed)))
    }

    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult {
        // An unknown variant is the script's first fault, before its pins are read.
        lookup(variant)?;
        replay(variant, &read_pins(&script.reset)?, &script.actions, render)
    }

    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
        watch::live(variant, rng)
    }
}

/// Draws pinned by a replay script, consumed in order.
#[derive(Clone, Debug)]
pub struct Pinned {
    respawns: Vec<[Pos; NUM_AGENTS]>,
    flips: Vec<bool>,
    next_respawn: usize,
    next_flip: usize,
    /// The step being played (1-based), for error messages.
    step: usize,
}

impl Pinned {
    /// Respawn pairs and collision flips (`true`: agent 0 takes the cell).
    pub fn new(respawns: Vec<[Pos; NUM_AGENTS]>, flips: Vec<bool>) -> Self {
        Pinned { respawns, flips, next_respawn: 0, next_flip: 0, step: 0 }
    }
}

impl Draws for Pinned {
    type Error = EnvError;

    fn spawn(&mut self, _table: &[[(i8, i8); 2]]) -> Result<[Pos; NUM_AGENTS], EnvError> {
        let pair = self.respawns.get(self.next_respawn).copied().ok_or_else(|| {
            EnvError::Replay(format!(
                "step {}: a soft reset needs `reset.respawns[{}]`, but only {} are given",
                self.step,
                self.next_respawn,
                self.respawns.len()
            ))
        })?;
        self.next_respawn += 1;
        Ok(pair)
    }

    fn flip(&mut self) -> Result<bool, EnvError> {
        let flip = self.flips.get(self.next_flip).copied().ok_or_else(|| {
            EnvError::Replay(format!(
                "step {}: both agents moved onto one cell, which needs `reset.flips[{}]`, but \
                 only {} are given",
                self.step,
                self.next_flip,
                self.flips.len()
            ))
        })?;
        self.next_flip += 1;
        Ok(flip)
    }
}

/// A pinned pair `[[x, y, dir], [x, y, dir]]`, checked against the grid.
fn pinned_pair(
    v: &Variant,
    field: &str,
    raw: [[i64; 3]; NUM_AGENTS],
) -> Result<[Pos; 2], EnvError> {
    let g = v.size as i64;
    let mut pair = [Pos { x: 0, y: 0, dir: 0 }; NUM_AGENTS];
    for (agent, [x, y, dir]) in raw.into_iter().enumerate() {
        if !(0..g).contains(&x) || !(0..g).contains(&y) {
            return Err(EnvError::Replay(format!(
                "`{field}[{agent}]`: cell ({x}, {y}) is off the {g}×{g} grid"
            )));
        }
        if !(0..4).contains(&dir) {
            return Err(EnvError::Replay(format!(
                "`{field}[{agent}]`: direction {dir} is not in 0..4"
            )));
        }
        pair[agent] = Pos { x: x as i8, y: y as i8, dir: dir as u8 };
    }
    if pair[0].x == pair[1].x && pair[0].y == pair[1].y {
        return Err(EnvError::Replay(format!("`{field}`: both agents are on one cell")));
    }
    Ok(pair)
}

/// Replay a scripted episode of `variant` from its pins (every cell and direction checked
/// against the grid); the record of the step that ends the episode shows its terminal state.
pub fn replay(
    variant: &str,
    pins: &StormPins,
    actions: &[[i64; NUM_AGENTS]],
    render: bool,
) -> Result<Vec<ReplayRecord>, EnvError> {
    let v = lookup(variant)?;
    let agents = pinned_pair(v, "reset.agents", pins.agents)?;
    let respawns = (pins.respawns.iter().enumerate())
        .map(|(k, &raw)| pinned_pair(v, &format!("reset.respawns[{k}]"), raw))
        .collect::<Result<Vec<_>, _>>()?;
    let flips = (pins.flips.iter().enumerate())
        .map(|(k, &f)| match f {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(EnvError::Replay(format!("`reset.flips[{k}]` is {f}, not 0 or 1"))),
        })
        .collect::<Result<Vec<_>, _>>()?;

    let mut draws = Pinned::new(respawns, flips);
    let game = Storm::with_agents(v, agents);
    record_episode(game, actions, render, |game, t, joint| {
        draws.step = t + 1;
        game.advance(joint, &mut draws)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spawn_table_of_the_paper_variant_is_the_listed_one() {
        let base = [
            (0, 0),
            (0, 1),
            (0, 2),
            (1, 0),
            (1, 2),
            (0, 4),
            (0, 3),
            (0, 2),
            (1, 4),
            (4, 0),
            (4, 1),
            (4, 2),
            (3, 0),
            (4, 4),
            (4, 3),
            (4, 2),
            (3, 4),
            (3, 2),
        ];
        let table = spawn_table(5);
        assert_eq!(table.len(), 18);
        for (pair, (i, j)) in table.iter().zip(base) {
            assert_eq!(pair[0], (j, i));
            assert_eq!(pair[1], (4 - j, 4 - i));
        }
    }

    #[test]
    fn window_puts_the_agent_at_row_2_column_0_looking_along_the_columns() {
        let w = window_offsets();
        for (offsets, (fx, fy)) in w.iter().zip(game::STEP) {
            assert_eq!(offsets[2 * game::OBS_SIZE], (0, 0));
            // [2][4] is 4 cells straight ahead.
            assert_eq!(offsets[2 * game::OBS_SIZE + 4], (4 * fx, 4 * fy));
        }
        // Facing +y (dir 0) the window is the unrotated slice: row i is x − 2 + i.
        assert_eq!(w[0][0], (-2, 0));
        // Facing +x (dir 1), rot90 once: [0][0] is 2 to the left of the agent (+y side).
        assert_eq!(w[1][0], (0, 2));
    }

    #[test]
    fn names_resolve_and_unknown_ones_list_the_family() {
        assert_eq!(lookup("").map(|v| v.spec.name.as_str()).ok(), Some("storm"));
        assert_eq!(lookup("8x8").map(|v| v.size).ok(), Some(8));
        match lookup("9x9") {
            Err(EnvError::Unknown { known, .. }) => assert!(known.contains("storm:sabotage")),
            other => panic!("{other:?}"),
        }
        assert_eq!(StormFamily.variants().len(), 4);
    }

    #[test]
    fn options_are_rejected() {
        let make = |options: &crate::env::EnvOptions| StormFamily.make_variant("", 2, 0, options);
        let mut options = crate::env::EnvOptions::new();
        options.insert("colors".to_string(), 3.0);
        assert!(matches!(make(&options), Err(EnvError::BadOption { .. })));
        assert!(make(&crate::env::EnvOptions::new()).is_ok());
    }
}
