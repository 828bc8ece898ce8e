//! One Overcooked kitchen: JaxMARL 0.2.0's `Overcooked` (v1) rules and observation.
//!
//! The state is a few bytes (positions, facings, hands, pot timers, three bitmasks of
//! loose items on counters), so cloning and stepping cost next to nothing; the layout's
//! static tables live in [`Layout`].

use std::fmt::Write as _;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::layout::{Cell, Layout, EPISODE_LEN};
use super::*;
use crate::env::{EnvSpec, Game, StepOutcome, NUM_AGENTS};

/// A pot with no onion (JaxMARL's `POT_EMPTY_STATUS`); 22 and 21 hold one and two onions.
pub const POT_EMPTY: u8 = 23;
/// A pot with three onions (`POT_FULL_STATUS`): cooking starts here, and from here the
/// status counts down the cooking time.
pub const POT_FULL: u8 = 20;
/// A cooked soup, ready to plate (`POT_READY_STATUS`).
pub const POT_READY: u8 = 0;
/// Onions a soup takes.
const ONIONS_PER_SOUP: u8 = 3;
/// Reward to both agents for a delivered soup.
pub const DELIVERY_REWARD: f32 = 20.0;
/// Shaped reward for putting an onion into a pot.
pub const PLACEMENT_IN_POT_REWARD: f32 = 3.0;
/// Shaped reward for picking up a useful plate.
pub const PLATE_PICKUP_REWARD: f32 = 3.0;
/// Shaped reward for plating a ready soup.
pub const SOUP_PICKUP_REWARD: f32 = 5.0;
/// With this many steps or fewer left, the urgency channel is all ones.
const URGENCY_CUTOFF: usize = 40;

/// The full state of one kitchen. Fields are private so that every state is one the rules
/// can reach (agents on floor, pot statuses within 0..=23).
#[derive(Clone, Debug)]
pub struct Overcooked {
    layout: &'static Layout,
    /// Cell of each agent.
    pos: [u8; NUM_AGENTS],
    /// Facing of each agent: 0 up, 1 down, 2 right, 3 left.
    dir: [u8; NUM_AGENTS],
    /// What each agent holds.
    hand: [Item; NUM_AGENTS],
    /// Status of each pot (see [`POT_EMPTY`]), in the layout's pot order.
    pot_status: [u8; super::layout::MAX_POTS],
    /// Counters holding an onion, a plate, a soup (bit `cell`).
    onions: u64,
    plates: u64,
    dishes: u64,
    /// Steps taken this episode.
    step: usize,
}

impl Overcooked {
    /// A kitchen of `layout` at the start of an episode, agents facing `dirs`.
    pub fn new(layout: &'static Layout, dirs: [u8; NUM_AGENTS]) -> Self {
        Overcooked {
            layout,
            pos: layout.starts.map(|s| s as u8),
            dir: dirs,
            hand: [Item::Nothing; NUM_AGENTS],
            pot_status: [POT_EMPTY; super::layout::MAX_POTS],
            onions: 0,
            plates: 0,
            dishes: 0,
            step: 0,
        }
    }

    /// The static layout.
    pub fn layout(&self) -> &'static Layout {
        self.layout
    }

    /// Cell (`y * width + x`) of each agent.
    pub fn positions(&self) -> [usize; NUM_AGENTS] {
        self.pos.map(usize::from)
    }

    /// Facing of each agent: 0 up, 1 down, 2 right, 3 left.
    pub fn facings(&self) -> [usize; NUM_AGENTS] {
        self.dir.map(usize::from)
    }

    /// What each agent holds.
    pub fn hands(&self) -> [Item; NUM_AGENTS] {
        self.hand
    }

    /// Status of each pot, in the layout's pot order: [`POT_EMPTY`] minus the onions in it,
    /// then the cooking time left, [`POT_READY`] when the soup is done.
    pub fn pot_statuses(&self) -> &[u8] {
        &self.pot_status[..self.layout.pots.len()]
    }

    /// Steps taken this episode.
    pub fn steps_taken(&self) -> usize {
        self.step
    }

    /// The loose item on counter `cell`.
    pub fn counter_item(&self, cell: usize) -> Item {
        let bit = 1u64 << cell;
        if self.onions & bit != 0 {
            Item::Onion
        } else if self.plates & bit != 0 {
            Item::Plate
        } else if self.dishes & bit != 0 {
            Item::Dish
        } else {
            Item::Nothing
        }
    }

    fn set_counter_item(&mut self, cell: usize, item: Item) {
        let bit = 1u64 << cell;
        self.onions &= !bit;
        self.plates &= !bit;
        self.dishes &= !bit;
        match item {
            Item::Onion => self.onions |= bit,
            Item::Plate => self.plates |= bit,
            Item::Dish => self.dishes |= bit,
            Item::Nothing => {}
        }
    }

    /// Move both agents: a move turns the agent even when the cell ahead blocks it; both
    /// stay put when they would land on one cell or pass through each other.
    fn move_agents(&mut self, actions: [usize; NUM_AGENTS]) {
        let old = self.pos;
        let mut target = old;
        for agent in 0..NUM_AGENTS {
            let action = actions[agent];
            if action < ACTION_STAY {
                let next = self.layout.neighbor[usize::from(old[agent])][action];
                if self.layout.blocked >> next & 1 == 0 {
                    target[agent] = next;
                }
                self.dir[agent] = action as u8;
            }
        }
        let collide = target[0] == target[1];
        let swap = target[0] == old[1] && target[1] == old[0];
        if !collide && !swap {
            self.pos = target;
        }
    }

    /// Agent `agent` interacts with the cell it faces; returns (reward, shaped reward).
    fn interact(&mut self, agent: usize) -> (f32, f32) {
        let layout = self.layout;
        let cell = usize::from(
            layout.neighbor[usize::from(self.pos[agent])][usize::from(self.dir[agent])],
        );
        let hand = self.hand[agent];
        match layout.cells[cell] {
            Cell::Floor => (0.0, 0.0),
            Cell::Pot => {
                let slot = usize::from(layout.pot_slot[cell]);
                let status = self.pot_status[slot];
                if status > POT_FULL && hand == Item::Onion {
                    self.pot_status[slot] = status - 1;
                    self.hand[agent] = Item::Nothing;
                    (0.0, PLACEMENT_IN_POT_REWARD)
                } else if status == POT_READY && hand == Item::Plate {
                    self.pot_status[slot] = POT_EMPTY;
                    self.hand[agent] = Item::Dish;
                    (0.0, SOUP_PICKUP_REWARD)
                } else {
                    (0.0, 0.0)
                }
            }
            Cell::Goal => {
                if hand == Item::Dish {
                    self.hand[agent] = Item::Nothing;
                    (DELIVERY_REWARD, 0.0)
                } else {
                    (0.0, 0.0)
                }
            }
            Cell::OnionPile | Cell::PlatePile if hand == Item::Nothing => {
                let item =
                    if layout.cells[cell] == Cell::OnionPile { Item::Onion } else { Item::Plate };
                let shaped = self.plate_pickup_shaping(agent, item);
                self.hand[agent] = item;
                (0.0, shaped)
            }
            Cell::OnionPile | Cell::PlatePile => (0.0, 0.0),
            Cell::Counter => {
                let item = self.counter_item(cell);
                match (item, hand) {
                    (Item::Nothing, Item::Nothing) => (0.0, 0.0),
                    (Item::Nothing, held) => {
                        self.set_counter_item(cell, held);
                        self.hand[agent] = Item::Nothing;
                        (0.0, 0.0)
                    }
                    (loose, Item::Nothing) => {
                        let shaped = self.plate_pickup_shaping(agent, loose);
                        self.set_counter_item(cell, Item::Nothing);
                        self.hand[agent] = loose;
                        (0.0, shaped)
                    }
                    _ => (0.0, 0.0),
                }
            }
        }
    }

    /// JaxMARL's plate-pickup shaping, judged on the state before the pickup: a plate earns
    /// it only while no plate lies on a counter and the agents hold fewer plates than there
    /// are non-empty pots.
    fn plate_pickup_shaping(&self, agent: usize, picked: Item) -> f32 {
        if picked != Item::Plate || self.plates != 0 {
            return 0.0;
        }
        let plates_held = self.hand.iter().filter(|&&h| h == Item::Plate).count();
        let busy_pots =
            self.pot_status[..self.layout.pots.len()].iter().filter(|&&s| s != POT_EMPTY).count();
        debug_assert_eq!(self.hand[agent], Item::Nothing);
        if plates_held < busy_pots {
            PLATE_PICKUP_REWARD
        } else {
            0.0
        }
    }
}

/// What changes in an [`Overcooked`] kitchen during play (the layout is static).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OvercookedState {
    pos: [u8; NUM_AGENTS],
    dir: [u8; NUM_AGENTS],
    hand: [Item; NUM_AGENTS],
    pot_status: [u8; super::layout::MAX_POTS],
    onions: u64,
    plates: u64,
    dishes: u64,
    step: usize,
}

impl Overcooked {
    /// Whether some agent stands next to a plate pile: where the paper's sabotaging agents
    /// stand in cross-play, so that their partner cannot take a plate (a cook also passes
    /// there to take one, so the fraction is read against other algorithms', not against 0).
    fn next_to_plate_pile(&self) -> bool {
        let layout = self.layout;
        self.pos.iter().any(|&p| {
            layout.neighbor[usize::from(p)]
                .iter()
                .any(|&n| layout.cells[usize::from(n)] == Cell::PlatePile)
        })
    }
}

impl Game for Overcooked {
    type State = OvercookedState;

    fn state(&self) -> OvercookedState {
        OvercookedState {
            pos: self.pos,
            dir: self.dir,
            hand: self.hand,
            pot_status: self.pot_status,
            onions: self.onions,
            plates: self.plates,
            dishes: self.dishes,
            step: self.step,
        }
    }

    fn set_state(&mut self, s: OvercookedState) -> Result<(), String> {
        let area = self.layout.width * self.layout.height;
        let on_floor =
            |&p: &u8| (p as usize) < area && self.layout.cells[p as usize] == Cell::Floor;
        if !s.pos.iter().all(on_floor) || s.dir.iter().any(|&d| d > 3) {
            return Err("an Overcooked cook is off the floor".into());
        }
        if s.pot_status.iter().any(|&p| p > POT_EMPTY) {
            return Err("an Overcooked pot status is out of range".into());
        }
        *self = Overcooked {
            layout: self.layout,
            pos: s.pos,
            dir: s.dir,
            hand: s.hand,
            pot_status: s.pot_status,
            onions: s.onions,
            plates: s.plates,
            dishes: s.dishes,
            step: s.step,
        };
        Ok(())
    }

    fn spec(&self) -> &EnvSpec {
        &self.layout.spec
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        let dirs = [rng.random_range(0..4u8), rng.random_range(0..4u8)];
        *self = Overcooked::new(self.layout, dirs);
    }

    fn step(&mut self, actions: [usize; NUM_AGENTS], _rng: &mut ChaCha8Rng) -> StepOutcome {
        // Interactions act from where the agents stand before moving; an interacting agent
        // neither moves nor turns, so its cell and facing are the same before and after.
        self.move_agents(actions);
        let mut reward = 0.0;
        let mut shaped_reward = [0.0; NUM_AGENTS];
        for agent in 0..NUM_AGENTS {
            if actions[agent] == ACTION_INTERACT {
                let (r, s) = self.interact(agent);
                reward += r;
                shaped_reward[agent] = s;
            }
        }
        for status in &mut self.pot_status[..self.layout.pots.len()] {
            if *status <= POT_FULL && *status > POT_READY {
                *status -= 1;
            }
        }
        self.step += 1;
        StepOutcome {
            reward: [reward; NUM_AGENTS],
            shaped_reward,
            done: self.step >= EPISODE_LEN,
            marked: self.next_to_plate_pile(),
        }
    }

    fn marks(&self) -> Option<&'static str> {
        Some("steps with an agent on a cell next to a plate pile")
    }

    fn write_obs(&self, agent: usize, out: &mut [f32]) {
        let layout = self.layout;
        out.copy_from_slice(&layout.static_obs);
        let at = |cell: usize, channel: usize| cell * OBS_CHANNELS + channel;
        for (items, channel) in
            [(self.onions, CH_ONION), (self.plates, CH_PLATE), (self.dishes, CH_SOUP_READY)]
        {
            let mut rest = items;
            while rest != 0 {
                let cell = rest.trailing_zeros() as usize;
                rest &= rest - 1;
                out[at(cell, CH_COUNTER)] = 0.0;
                out[at(cell, channel)] = 1.0;
                if channel == CH_SOUP_READY {
                    out[at(cell, CH_ONIONS_IN_SOUP)] = f32::from(ONIONS_PER_SOUP);
                }
            }
        }
        for (&cell, &status) in layout.pots.iter().zip(&self.pot_status) {
            if status >= POT_FULL {
                out[at(cell, CH_ONIONS_IN_POT)] = f32::from(POT_EMPTY - status);
            } else {
                out[at(cell, CH_ONIONS_IN_SOUP)] = f32::from(ONIONS_PER_SOUP);
                out[at(cell, CH_COOK_TIME)] = f32::from(status);
                if status == POT_READY {
                    out[at(cell, CH_SOUP_READY)] = 1.0;
                }
            }
        }
        for seat in 0..NUM_AGENTS {
            // The observing agent sees its own layers first.
            let rank = usize::from(seat != agent);
            let cell = usize::from(self.pos[seat]);
            out[at(cell, CH_POSITION + rank)] = 1.0;
            out[at(cell, CH_FACING + 4 * rank + usize::from(self.dir[seat]))] = 1.0;
            match self.hand[seat] {
                Item::Nothing => {}
                Item::Onion => out[at(cell, CH_ONION)] = 1.0,
                Item::Plate => out[at(cell, CH_PLATE)] = 1.0,
                Item::Dish => {
                    out[at(cell, CH_SOUP_READY)] = 1.0;
                    out[at(cell, CH_ONIONS_IN_SOUP)] = f32::from(ONIONS_PER_SOUP);
                }
            }
        }
        if EPISODE_LEN - self.step.min(EPISODE_LEN) < URGENCY_CUTOFF {
            for cell in 0..layout.num_cells() {
                out[at(cell, CH_URGENCY)] = 1.0;
            }
        }
    }

    fn write_legal(&self, _agent: usize, out: &mut [bool]) {
        // JaxMARL's Overcooked has no action masking: every action is always available.
        out.fill(true);
    }

    /// JaxMARL's grid symbols (`W` counter, `P` pot, `O` onion pile, `B` plate pile, `X`
    /// delivery spot), `0`/`1` for the agents, `o`/`b`/`d` for an onion, plate or soup on a
    /// counter; then a line per agent and per pot.
    fn render(&self) -> String {
        let layout = self.layout;
        let mut picture = String::new();
        for y in 0..layout.height {
            for x in 0..layout.width {
                let cell = y * layout.width + x;
                let agent = self.pos.iter().position(|&p| usize::from(p) == cell);
                let symbol = match agent {
                    Some(seat) => char::from(b'0' + seat as u8),
                    None => layout.symbol(cell, self.counter_item(cell)),
                };
                picture.push(symbol);
            }
            picture.push('\n');
        }
        let _ = write!(picture, "step {}/{EPISODE_LEN}", self.step);
        for seat in 0..NUM_AGENTS {
            let facing = ["up", "down", "right", "left"][usize::from(self.dir[seat])];
            let _ =
                write!(picture, "\nagent {seat}: faces {facing}, holds {}", self.hand[seat].name());
        }
        for (&cell, &status) in layout.pots.iter().zip(&self.pot_status) {
            let (x, y) = (cell % layout.width, cell / layout.width);
            let what = match status {
                POT_READY => "soup ready".to_string(),
                s if s < POT_FULL => format!("cooking, {s} steps left"),
                s => format!("{} onion(s)", POT_EMPTY - s),
            };
            let _ = write!(picture, "\npot ({x},{y}): {what}");
        }
        picture
    }
}

#[cfg(test)]
mod tests;
