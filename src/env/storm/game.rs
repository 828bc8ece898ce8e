//! The rules of one STORM game (JaxMARL's `storm_2p`, two agents on a walled G×G grid):
//! movement and collisions, coin pickups, zapping, the interaction reward, freezes and soft
//! resets, and the egocentric observation.
//!
//! The state keeps JaxMARL's item grid cell for cell, because the observation is read off
//! that grid and some of its quirks are visible: at a full reset the coins are written after
//! the agents (an agent spawned on a coin cell is hidden under the coin, and picks it up if it
//! stays), at a soft reset the agents are written after the coins (the coin is lost).
//!
//! Every random draw (spawn pairs, initial directions, collision flips) goes through
//! [`Draws`], so the same code runs on a seeded ChaCha stream in training and on pinned
//! draws in `rpgc env replay`.

use std::convert::Infallible;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::Variant;
use crate::autodiff::sparse::SparseRows;
use crate::env::{EnvSpec, Game, StepOutcome, NUM_AGENTS};

// Actions, with JaxMARL's indices (`Actions`).
/// Turn left: direction + 1 (mod 4).
pub const LEFT: usize = 0;
/// Turn right: direction − 1 (mod 4).
pub const RIGHT: usize = 1;
/// Step one cell in the facing direction (clipped at the walls).
pub const FORWARD: usize = 2;
/// Zap the cells in front.
pub const INTERACT: usize = 3;
/// Do nothing.
pub const STAY: usize = 4;
/// Number of actions.
pub const NUM_ACTIONS: usize = 5;

// Grid items, with JaxMARL's codes (`Items`); walls only exist outside the grid.
pub(crate) const EMPTY: u8 = 0;
pub(crate) const RED_AGENT: u8 = 1;
pub(crate) const BLUE_AGENT: u8 = 2;
pub(crate) const RED_COIN: u8 = 3;
pub(crate) const BLUE_COIN: u8 = 4;
pub(crate) const WALL: u8 = 5;
pub(crate) const MARKER: u8 = 6;

/// Side of the square observation window.
pub const OBS_SIZE: usize = 5;
/// Channels per window cell: self, other, red coin, blue coin, wall, marker, 4 orientations.
pub const CHANNELS: usize = 10;
/// Length of one agent's observation: the window, then 6 inventory features.
pub const OBS_DIM: usize = OBS_SIZE * OBS_SIZE * CHANNELS + 6;
/// The largest grid any variant uses (8×8).
pub const MAX_CELLS: usize = 64;

/// Unit steps of the four directions, (dx, dy).
pub(crate) const STEP: [(i8, i8); 4] = [(0, 1), (1, 0), (0, -1), (-1, 0)];

/// An agent's cell and facing direction (index into `STEP`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Pos {
    /// Row.
    pub x: i8,
    /// Column.
    pub y: i8,
    /// Facing direction 0..4.
    pub dir: u8,
}

impl Pos {
    fn same_cell(self, other: Pos) -> bool {
        self.x == other.x && self.y == other.y
    }
}

/// Where the random draws of a game come from.
pub trait Draws {
    /// Why a draw could not be made (pinned draws can run out).
    type Error;
    /// A spawn pair (agent 0, agent 1) with initial directions: one entry of `table`
    /// uniformly, directions uniformly from {0, 1, 2}.
    fn spawn(&mut self, table: &[[(i8, i8); 2]]) -> Result<[Pos; NUM_AGENTS], Self::Error>;
    /// Who takes a cell both agents moved onto: `true` for agent 0.
    fn flip(&mut self) -> Result<bool, Self::Error>;
}

impl Draws for ChaCha8Rng {
    type Error = Infallible;

    fn spawn(&mut self, table: &[[(i8, i8); 2]]) -> Result<[Pos; NUM_AGENTS], Infallible> {
        let pair = table[self.random_range(0..table.len())];
        // JaxMARL draws directions with randint(0, 3): direction 3 never starts an episode.
        let d0 = self.random_range(0..3u8);
        let d1 = self.random_range(0..3u8);
        Ok([
            Pos { x: pair[0].0, y: pair[0].1, dir: d0 },
            Pos { x: pair[1].0, y: pair[1].1, dir: d1 },
        ])
    }

    fn flip(&mut self) -> Result<bool, Infallible> {
        Ok(self.random_range(0..2u8) == 1)
    }
}

/// The reward of an interaction, p_red · M_k · p_blueᵀ for each agent k, where p are the
/// inventory proportions (`inventory[agent][colour]`, both non-empty); in f32 with the operation
/// order of JaxMARL's `inv1 @ payoff[k] @ inv2.T` under XLA (verified for the identity).
pub fn interaction_reward(
    payoff: &[[[f32; 2]; 2]; NUM_AGENTS],
    inventory: [[u8; 2]; NUM_AGENTS],
) -> [f32; NUM_AGENTS] {
    // XLA turns `inv / inv.sum()` into a multiplication by the reciprocal, which differs
    // from a true division in the last bit for some inventories (the reward table shows it).
    let share = |inv: [u8; 2]| {
        let scale = 1.0 / (inv[0] as f32 + inv[1] as f32);
        [inv[0] as f32 * scale, inv[1] as f32 * scale]
    };
    let p = share(inventory[0]);
    let q = share(inventory[1]);
    // Inside JaxMARL's jitted step XLA contracts each 2-term dot product into one fused
    // multiply-add, `fma(x1, y1, x0 * y0)` (checked bitwise on every inventory pair).
    let dot = |x: [f32; 2], y: [f32; 2]| x[1].mul_add(y[1], x[0] * y[0]);
    std::array::from_fn(|k| {
        let m = &payoff[k];
        let v = [dot(p, [m[0][0], m[1][0]]), dot(p, [m[0][1], m[1][1]])];
        dot(v, q)
    })
}

/// One STORM game.
#[derive(Clone, Debug)]
pub struct Storm {
    variant: &'static Variant,
    /// Items, row-major `x * size + y`.
    grid: [u8; MAX_CELLS],
    agents: [Pos; NUM_AGENTS],
    /// Coins held: `[agent][colour]`, colour 0 red, 1 blue.
    inventory: [[u8; 2]; NUM_AGENTS],
    /// Frozen steps left after an interaction; −1 when not frozen.
    freeze: i8,
    /// Steps taken in this episode.
    t: u16,
}

impl Storm {
    /// A game of `variant` in the state JaxMARL's reset gives for the first spawn pair with
    /// both agents facing direction 0; [`Game::reset`] draws a real start.
    pub fn new(variant: &'static Variant) -> Self {
        let pair = variant.spawns[0];
        Storm::with_agents(
            variant,
            [
                Pos { x: pair[0].0, y: pair[0].1, dir: 0 },
                Pos { x: pair[1].0, y: pair[1].1, dir: 0 },
            ],
        )
    }

    /// A fresh episode with the agents at `agents` (JaxMARL `_reset_state` with that draw).
    pub fn with_agents(variant: &'static Variant, agents: [Pos; NUM_AGENTS]) -> Self {
        let mut game = Storm {
            variant,
            grid: [EMPTY; MAX_CELLS],
            agents,
            inventory: [[0; 2]; NUM_AGENTS],
            freeze: -1,
            t: 0,
        };
        game.set(agents[0], RED_AGENT);
        game.set(agents[1], BLUE_AGENT);
        game.place_coins();
        game
    }

    /// The agents' positions.
    pub fn agents(&self) -> [Pos; NUM_AGENTS] {
        self.agents
    }

    /// Coins held, `[agent][colour]` (colour 0 red, 1 blue).
    pub fn inventory(&self) -> [[u8; 2]; NUM_AGENTS] {
        self.inventory
    }

    /// Frozen steps left (−1: not frozen).
    pub fn freeze(&self) -> i8 {
        self.freeze
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.t as usize
    }

    /// The item at `(x, y)`; walls outside the grid.
    pub fn item(&self, x: i8, y: i8) -> u8 {
        let g = self.variant.size as i8;
        if x < 0 || y < 0 || x >= g || y >= g {
            WALL
        } else {
            self.grid[x as usize * self.variant.size + y as usize]
        }
    }

    fn index(&self, x: i8, y: i8) -> usize {
        x as usize * self.variant.size + y as usize
    }

    fn set(&mut self, p: Pos, item: u8) {
        let i = self.index(p.x, p.y);
        self.grid[i] = item;
    }

    fn place_coins(&mut self) {
        for &(x, y) in self.variant.red_coins {
            let i = self.index(x, y);
            self.grid[i] = RED_COIN;
        }
        for &(x, y) in self.variant.blue_coins {
            let i = self.index(x, y);
            self.grid[i] = BLUE_COIN;
        }
    }

    /// Coins back, agents respawned (written over the coins), inventories cleared.
    fn soft_reset<D: Draws>(&mut self, draws: &mut D) -> Result<(), D::Error> {
        let agents = draws.spawn(&self.variant.spawns)?;
        self.grid = [EMPTY; MAX_CELLS];
        self.place_coins();
        self.agents = agents;
        self.set(agents[0], RED_AGENT);
        self.set(agents[1], BLUE_AGENT);
        self.inventory = [[0; 2]; NUM_AGENTS];
        self.freeze = -1;
        Ok(())
    }

    /// The four zap cells of `p` (1 ahead, 2 ahead, ahead-right, ahead-left): ahead cells are
    /// clipped to the grid, a side cell off the grid falls back to the 1-ahead cell.
    fn zap_cells(&self, p: Pos) -> [(i8, i8); 4] {
        let g = self.variant.size as i8;
        let clip = |v: i8| v.clamp(0, g - 1);
        let (fx, fy) = STEP[p.dir as usize];
        let ahead = (clip(p.x + fx), clip(p.y + fy));
        let ahead2 = (clip(p.x + 2 * fx), clip(p.y + 2 * fy));
        let side = |d: usize| {
            let (sx, sy) = STEP[d];
            let (x, y) = (p.x + fx + sx, p.y + fy + sy);
            if x < 0 || y < 0 || x >= g || y >= g {
                ahead
            } else {
                (x, y)
            }
        };
        let right = side((p.dir as usize + 1) % 4);
        let left = side((p.dir as usize + 3) % 4);
        [ahead, ahead2, right, left]
    }

    /// Whether `target` stands in a zap cell of `zapper`, then (if `zaps`) mark the empty ones.
    fn zap(&mut self, zapper: Pos, target: u8, zaps: bool) -> bool {
        let cells = self.zap_cells(zapper);
        let hit = cells.iter().any(|&(x, y)| self.item(x, y) == target);
        if zaps {
            for (x, y) in cells {
                let i = self.index(x, y);
                if self.grid[i] == EMPTY {
                    self.grid[i] = MARKER;
                }
            }
        }
        hit
    }

    /// One step (JaxMARL `_step` up to its end-of-episode reset, which the caller does).
    pub fn advance<D: Draws>(
        &mut self,
        actions: [usize; NUM_AGENTS],
        draws: &mut D,
    ) -> Result<StepOutcome, D::Error> {
        let acts = if self.freeze > 0 { [STAY; NUM_AGENTS] } else { actions };
        let g = self.variant.size as i8;
        let old = self.agents;
        let mut new = old;
        for (p, &a) in new.iter_mut().zip(acts.iter()) {
            match a {
                LEFT => p.dir = (p.dir + 1) % 4,
                RIGHT => p.dir = (p.dir + 3) % 4,
                FORWARD => {
                    let (dx, dy) = STEP[p.dir as usize];
                    p.x = (p.x + dx).clamp(0, g - 1);
                    p.y = (p.y + dy).clamp(0, g - 1);
                }
                _ => {}
            }
        }
        let moved = [!new[0].same_cell(old[0]), !new[1].same_cell(old[1])];
        if new[0].same_cell(new[1]) {
            // Whoever stayed keeps its cell; if both moved a coin flip decides. No swap check.
            match moved {
                [true, false] => new[0] = old[0],
                [false, true] => new[1] = old[1],
                [true, true] => {
                    if draws.flip()? {
                        new[1] = old[1];
                    } else {
                        new[0] = old[0];
                    }
                }
                [false, false] => {}
            }
        }
        for (agent, p) in new.iter().enumerate() {
            match self.item(p.x, p.y) {
                RED_COIN => self.inventory[agent][0] += 1,
                BLUE_COIN => self.inventory[agent][1] += 1,
                _ => {}
            }
        }
        self.set(old[0], EMPTY);
        self.set(old[1], EMPTY);
        self.set(new[0], RED_AGENT);
        self.set(new[1], BLUE_AGENT);
        self.agents = new;

        // Markers last exactly one observation.
        let cells = self.variant.size * self.variant.size;
        for item in &mut self.grid[..cells] {
            if *item == MARKER {
                *item = EMPTY;
            }
        }
        let red_zaps = acts[0] == INTERACT;
        let blue_zaps = acts[1] == INTERACT;
        let red_hits = self.zap(new[0], BLUE_AGENT, red_zaps);
        let blue_hits = self.zap(new[1], RED_AGENT, blue_zaps);
        let holding = |inv: [u8; 2]| inv[0] + inv[1] > 0;
        let interact = ((red_zaps && red_hits) || (blue_zaps && blue_hits))
            && holding(self.inventory[0])
            && holding(self.inventory[1]);
        let mut reward = if interact {
            interaction_reward(&self.variant.payoff, self.inventory)
        } else {
            [0.0; NUM_AGENTS]
        };
        let on_sabotage_cell = self.variant.sabotage && new.iter().any(|p| p.x == 0 && p.y == 0);
        if on_sabotage_cell {
            reward = [-0.1; NUM_AGENTS];
        }

        let penalty = self.variant.freeze_penalty;
        if interact {
            self.freeze = penalty;
        }
        if self.freeze > 0 {
            self.freeze -= 1;
        }
        if self.freeze == 0 {
            self.soft_reset(draws)?;
        }
        if interact {
            self.freeze = penalty;
        }

        self.t += 1;
        let done = self.t as usize >= self.variant.spec.episode_len;
        if done {
            reward = [0.0; NUM_AGENTS];
        }
        Ok(StepOutcome { reward, shaped_reward: [0.0; NUM_AGENTS], done, marked: on_sabotage_cell })
    }
}

/// What changes in a [`Storm`] game during play (the variant is static).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StormState {
    grid: Vec<u8>,
    agents: [Pos; NUM_AGENTS],
    inventory: [[u8; 2]; NUM_AGENTS],
    freeze: i8,
    t: u16,
}

/// The window channels one item sets, in increasing order (at most two: the partner's
/// presence and orientation), the rest of the slots unused.
#[derive(Clone, Copy, Default)]
struct ChannelSet {
    channels: [u32; 2],
    len: usize,
}

impl ChannelSet {
    fn push(&mut self, channel: u32) {
        self.channels[self.len] = channel;
        self.len += 1;
    }
}

/// More than the non-zeros of one observation (at most two per window cell, and the six
/// inventory features), with room for the two slots a window cell always writes.
const OBS_ENTRIES: usize = 2 * OBS_SIZE * OBS_SIZE + 6 + 2;

impl Game for Storm {
    type State = StormState;

    fn state(&self) -> StormState {
        StormState {
            grid: self.grid.to_vec(),
            agents: self.agents,
            inventory: self.inventory,
            freeze: self.freeze,
            t: self.t,
        }
    }

    fn set_state(&mut self, state: StormState) -> Result<(), String> {
        let grid: [u8; MAX_CELLS] = state.grid.try_into().map_err(|g: Vec<u8>| {
            format!("a STORM grid has {MAX_CELLS} cells, the state {}", g.len())
        })?;
        let size = self.variant.size as i8;
        if state
            .agents
            .iter()
            .any(|p| p.x < 0 || p.y < 0 || p.x >= size || p.y >= size || p.dir > 3)
        {
            return Err("a STORM agent is off the grid".into());
        }
        *self = Storm {
            variant: self.variant,
            grid,
            agents: state.agents,
            inventory: state.inventory,
            freeze: state.freeze,
            t: state.t,
        };
        Ok(())
    }

    fn spec(&self) -> &EnvSpec {
        &self.variant.spec
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        let Ok(agents) = rng.spawn(&self.variant.spawns);
        *self = Storm::with_agents(self.variant, agents);
    }

    fn step(&mut self, actions: [usize; NUM_AGENTS], rng: &mut ChaCha8Rng) -> StepOutcome {
        let Ok(outcome) = self.advance(actions, rng);
        outcome
    }

    fn write_obs(&self, agent: usize, out: &mut [f32]) {
        let (window, inv) = out[..OBS_DIM].split_at_mut(OBS_SIZE * OBS_SIZE * CHANNELS);
        let me = self.agents[agent];
        let other = self.agents[1 - agent];
        let (own_item, other_item) =
            if agent == 0 { (RED_AGENT, BLUE_AGENT) } else { (BLUE_AGENT, RED_AGENT) };
        // The channels of each item as this agent sees it (self first, whatever its colour),
        // copied per cell: branch-free, since the items under a window are unpredictable.
        let mut look = [[0.0f32; CHANNELS]; 8];
        look[own_item as usize][0] = 1.0;
        if self.variant.observe_partner {
            look[other_item as usize][1] = 1.0;
            look[other_item as usize][6 + ((other.dir + 4 - me.dir) % 4) as usize] = 1.0;
        }
        for item in [RED_COIN, BLUE_COIN, WALL, MARKER] {
            look[item as usize][item as usize - 1] = 1.0;
        }
        let offsets = &self.variant.window[me.dir as usize];
        for (cell, &(dx, dy)) in window.chunks_exact_mut(CHANNELS).zip(offsets) {
            cell.copy_from_slice(&look[self.item(me.x + dx, me.y + dy) as usize & 7]);
        }
        let mine = self.inventory[agent];
        let theirs = self.inventory[1 - agent];
        inv.fill(0.0);
        inv[0] = mine[0] as f32;
        inv[1] = mine[1] as f32;
        inv[2] = if mine[0] + mine[1] > 0 { 1.0 } else { 0.0 };
        inv[3] = if theirs[0] + theirs[1] > 0 { 1.0 } else { 0.0 };
        // The partner's inventory is shown only while frozen after an interaction.
        if self.freeze >= 0 {
            inv[4] = theirs[0] as f32;
            inv[5] = theirs[1] as f32;
        }
    }

    const SPARSE_OBS: bool = true;

    fn push_obs_entries(&self, agent: usize, rows: &mut SparseRows<f32>) {
        // `write_obs`'s values, non-zeros only: per item the window channels it sets (in
        // increasing order), then the inventory's non-zero features. Like `write_obs`, no
        // branch on what lies under the window: each cell writes two slots and keeps as
        // many as its item sets.
        let me = self.agents[agent];
        let other = self.agents[1 - agent];
        let (own_item, other_item) =
            if agent == 0 { (RED_AGENT, BLUE_AGENT) } else { (BLUE_AGENT, RED_AGENT) };
        let mut look = [ChannelSet::default(); 8];
        look[own_item as usize].push(0);
        if self.variant.observe_partner {
            look[other_item as usize].push(1);
            look[other_item as usize].push(6 + ((other.dir + 4 - me.dir) % 4) as u32);
        }
        for item in [RED_COIN, BLUE_COIN, WALL, MARKER] {
            look[item as usize].push(item as u32 - 1);
        }
        let mut cols = [0u32; OBS_ENTRIES];
        let mut vals = [1.0f32; OBS_ENTRIES];
        let mut n = 0;
        let offsets = &self.variant.window[me.dir as usize];
        for (cell, &(dx, dy)) in offsets.iter().enumerate() {
            let set = look[self.item(me.x + dx, me.y + dy) as usize & 7];
            let base = (cell * CHANNELS) as u32;
            for (slot, &channel) in cols[n..n + 2].iter_mut().zip(&set.channels) {
                *slot = base + channel;
            }
            n += set.len;
        }
        let mine = self.inventory[agent];
        let theirs = self.inventory[1 - agent];
        let frozen = self.freeze >= 0;
        let inv = [
            mine[0] as f32,
            mine[1] as f32,
            if mine[0] + mine[1] > 0 { 1.0 } else { 0.0 },
            if theirs[0] + theirs[1] > 0 { 1.0 } else { 0.0 },
            if frozen { theirs[0] as f32 } else { 0.0 },
            if frozen { theirs[1] as f32 } else { 0.0 },
        ];
        let base = (OBS_SIZE * OBS_SIZE * CHANNELS) as u32;
        for (j, &v) in inv.iter().enumerate() {
            (cols[n], vals[n]) = (base + j as u32, v);
            n += usize::from(v != 0.0);
        }
        rows.push_sparse((&cols[..n], &vals[..n]), 0);
    }

    fn write_legal(&self, _agent: usize, out: &mut [bool]) {
        // Every action is always allowed; while frozen JaxMARL replaces them by `stay`.
        out[..NUM_ACTIONS].fill(true);
    }

    fn marks(&self) -> Option<&'static str> {
        self.variant.sabotage.then_some("steps with an agent on the sabotage cell (0, 0)")
    }

    fn render(&self) -> String {
        let g = self.variant.size as i8;
        let arrow = |dir: u8| ['>', 'v', '<', '^'][dir as usize];
        let mut s = String::new();
        s.push_str(&format!(
            "{}  step {}/{}  freeze {}\n",
            self.variant.spec.name, self.t, self.variant.spec.episode_len, self.freeze
        ));
        let border: String = std::iter::repeat_n("##", g as usize + 2).collect();
        s.push_str(&border);
        s.push('\n');
        for x in 0..g {
            s.push_str("##");
            for y in 0..g {
                let agent = self.agents.iter().position(|p| p.x == x && p.y == y);
                let cell = match agent {
                    Some(a) => format!("{a}{}", arrow(self.agents[a].dir)),
                    None => match self.item(x, y) {
                        RED_COIN => "r ".to_string(),
                        BLUE_COIN => "b ".to_string(),
                        MARKER => "**".to_string(),
                        _ => ". ".to_string(),
                    },
                };
                s.push_str(&cell);
            }
            s.push_str("##\n");
        }
        s.push_str(&border);
        s.push('\n');
        for (a, inv) in self.inventory.iter().enumerate() {
            s.push_str(&format!("agent {a}: red coins {}, blue coins {}\n", inv[0], inv[1]));
        }
        s.push_str(
            "(rows x, columns y; 0/1 agents facing > +y, v +x, < -y, ^ -x; r/b coins; ** zap)",
        );
        s
    }
}

#[cfg(test)]
mod tests;
