//! The five classic kitchens, as JaxMARL 0.2.0's `layouts.py` defines them.
//!
//! A layout is static: which cell is floor, counter, pot, pile or delivery spot, and where
//! the two cooks start. Every kitchen has at most 64 cells, so sets of cells are `u64`
//! bitmasks and a cell is its row-major index `y * width + x` (JaxMARL's `*_idx`).

use std::sync::LazyLock;

use super::{Item, OBS_CHANNELS};
use crate::env::EnvSpec;

/// Largest kitchen this representation holds (cells are bits of a `u64`).
pub const MAX_CELLS: usize = 64;

/// Largest number of pots in a kitchen (JaxMARL's layouts have one or two).
pub const MAX_POTS: usize = 2;

/// Episode length of JaxMARL's `Overcooked(max_steps=400)`.
pub const EPISODE_LEN: usize = 400;

/// What a cell is, for the whole episode. Everything but `Floor` blocks movement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Cell {
    /// Walkable.
    Floor,
    /// A counter ("wall" in JaxMARL): holds at most one loose item.
    Counter,
    /// A pot: takes three onions, then cooks.
    Pot,
    /// An endless supply of onions.
    OnionPile,
    /// An endless supply of plates.
    PlatePile,
    /// The delivery spot ("goal").
    Goal,
}

/// One kitchen, with its registry spec and the precomputed tables stepping needs.
#[derive(Debug)]
pub struct Layout {
    /// The spec registered for this kitchen.
    pub spec: EnvSpec,
    /// JaxMARL's layout name.
    pub name: &'static str,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Kind of each cell (the first `width * height` entries are used).
    pub cells: [Cell; MAX_CELLS],
    /// Cells that block movement (everything but floor).
    pub blocked: u64,
    /// Counter cells.
    pub counters: u64,
    /// Pot cells, in JaxMARL's `pot_idx` order.
    pub pots: Vec<usize>,
    /// For a pot cell, its index into `pots`.
    pub pot_slot: [u8; MAX_CELLS],
    /// Start cells of agent 0 and agent 1 (JaxMARL's `agent_idx`).
    pub starts: [usize; 2],
    /// `neighbor[cell][dir]`: the cell one step in direction `dir` (up, down, right, left),
    /// clamped to the grid as JaxMARL clamps positions.
    pub neighbor: [[u8; 4]; MAX_CELLS],
    /// The observation channels that never change (pots, piles, goal) plus every counter
    /// marked empty: the starting point of each observation.
    pub static_obs: Vec<f32>,
}

/// Movement vectors of directions 0..4 (JaxMARL's `DIR_TO_VEC`: up, down, right, left).
pub const DIR_TO_VEC: [(i32, i32); 4] = [(0, -1), (0, 1), (1, 0), (-1, 0)];

impl Layout {
    /// Build a layout from rows of symbols: `W` counter, `P` pot, `O` onion pile, `B` plate
    /// pile, `X` delivery spot, ` ` floor, and `0`/`1` the floor cells where agent 0 and
    /// agent 1 start.
    ///
    /// # Panics
    /// On a malformed grid: the grids are compile-time constants of this module and a unit
    /// test builds each one.
    fn from_grid(name: &'static str, rows: &[&str]) -> Layout {
        let height = rows.len();
        let width = rows[0].len();
        assert!(width * height <= MAX_CELLS, "{name}: too many cells");
        let mut cells = [Cell::Floor; MAX_CELLS];
        let mut starts = [usize::MAX; 2];
        let mut pots = Vec::new();
        let mut pot_slot = [u8::MAX; MAX_CELLS];
        for (y, row) in rows.iter().enumerate() {
            assert_eq!(row.len(), width, "{name}: ragged grid");
            for (x, symbol) in row.bytes().enumerate() {
                let index = y * width + x;
                cells[index] = match symbol {
                    b'W' => Cell::Counter,
                    b'P' => {
                        pot_slot[index] = pots.len() as u8;
                        pots.push(index);
                        Cell::Pot
                    }
                    b'O' => Cell::OnionPile,
                    b'B' => Cell::PlatePile,
                    b'X' => Cell::Goal,
                    b' ' => Cell::Floor,
                    b'0' | b'1' => {
                        starts[usize::from(symbol - b'0')] = index;
                        Cell::Floor
                    }
                    other => panic!("{name}: unknown symbol {:?}", other as char),
                };
            }
        }
        assert!(starts.iter().all(|&s| s != usize::MAX), "{name}: both agents need a start");
        assert!(pots.len() <= MAX_POTS, "{name}: too many pots");
        let num_cells = width * height;
        let mut blocked = 0u64;
        let mut counters = 0u64;
        for (index, cell) in cells.iter().enumerate().take(num_cells) {
            if *cell != Cell::Floor {
                blocked |= 1 << index;
            }
            if *cell == Cell::Counter {
                counters |= 1 << index;
            }
        }
        let mut neighbor = [[0u8; 4]; MAX_CELLS];
        for (index, row) in neighbor.iter_mut().enumerate().take(num_cells) {
            let (x, y) = ((index % width) as i32, (index / width) as i32);
            for (dir, (dx, dy)) in DIR_TO_VEC.iter().enumerate() {
                let nx = (x + dx).clamp(0, width as i32 - 1);
                let ny = (y + dy).clamp(0, height as i32 - 1);
                row[dir] = (ny as usize * width + nx as usize) as u8;
            }
        }
        let mut static_obs = vec![0.0; num_cells * OBS_CHANNELS];
        for (index, cell) in cells.iter().enumerate().take(num_cells) {
            let channel = match cell {
                Cell::Floor => continue,
                Cell::Pot => super::CH_POT,
                Cell::Counter => super::CH_COUNTER,
                Cell::OnionPile => super::CH_ONION_PILE,
                Cell::PlatePile => super::CH_PLATE_PILE,
                Cell::Goal => super::CH_GOAL,
            };
            static_obs[index * OBS_CHANNELS + channel] = 1.0;
        }
        let spec = EnvSpec {
            name: format!("overcooked:{name}"),
            obs_dim: num_cells * OBS_CHANNELS,
            num_actions: super::NUM_ACTIONS,
            episode_len: EPISODE_LEN,
            default_shaped_reward_factor: 1.0,
        };
        Layout {
            spec,
            name,
            width,
            height,
            cells,
            blocked,
            counters,
            pots,
            pot_slot,
            starts,
            neighbor,
            static_obs,
        }
    }

    /// Number of cells.
    pub fn num_cells(&self) -> usize {
        self.width * self.height
    }

    /// The one-character picture of an empty cell of this kind (JaxMARL's grid symbols).
    pub fn symbol(&self, cell: usize, item: Item) -> char {
        match (self.cells[cell], item) {
            (Cell::Counter, Item::Onion) => 'o',
            (Cell::Counter, Item::Plate) => 'b',
            (Cell::Counter, Item::Dish) => 'd',
            (Cell::Counter, Item::Nothing) => 'W',
            (Cell::Pot, _) => 'P',
            (Cell::OnionPile, _) => 'O',
            (Cell::PlatePile, _) => 'B',
            (Cell::Goal, _) => 'X',
            (Cell::Floor, _) => ' ',
        }
    }
}

/// The registered kitchens, in registry order. Their cells, starts and agent order are
/// JaxMARL's (`forced_coord` starts agent 0 bottom-left and agent 1 top-right, the swap of
/// overcooked_ai's order).
pub static LAYOUTS: LazyLock<[Layout; 5]> = LazyLock::new(|| {
    [
        Layout::from_grid("cramped_room", &["WWPWW", "O0 1O", "W   W", "WBWXW"]),
        Layout::from_grid(
            "asymm_advantages",
            &["WWWWWWWWW", "O WXWOW X", "W   P   W", "W 0 P1  W", "WWWBWBWWW"],
        ),
        Layout::from_grid("coord_ring", &["WWWPW", "W 0 P", "B1W W", "O   W", "WOXWW"]),
        Layout::from_grid("forced_coord", &["WWWPW", "O W1P", "O0W W", "B W W", "WWWXW"]),
        Layout::from_grid(
            "counter_circuit",
            &["WWWPPWWW", "W 0    W", "B WWWW X", "W     1W", "WWWOOWWW"],
        ),
    ]
});

/// The kitchen called `name` (JaxMARL's layout name); `""` is `cramped_room`.
pub fn by_name(name: &str) -> Option<&'static Layout> {
    let name = if name.is_empty() { "cramped_room" } else { name };
    LAYOUTS.iter().find(|layout| layout.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn indices(mask: u64) -> Vec<usize> {
        (0..64).filter(|i| mask >> i & 1 == 1).collect()
    }

    fn of_kind(layout: &Layout, kind: Cell) -> Vec<usize> {
        (0..layout.num_cells()).filter(|&i| layout.cells[i] == kind).collect()
    }

    /// The index lists of JaxMARL's `layouts.py`, copied by hand: the grids above must
    /// reproduce them (`wall_idx` is every non-floor cell).
    #[test]
    fn grids_match_jaxmarl_index_lists() {
        let cramped = by_name("cramped_room").unwrap();
        assert_eq!(indices(cramped.blocked), [0, 1, 2, 3, 4, 5, 9, 10, 14, 15, 16, 17, 18, 19]);
        assert_eq!(cramped.starts, [6, 8]);
        assert_eq!(of_kind(cramped, Cell::Goal), [18]);
        assert_eq!(of_kind(cramped, Cell::PlatePile), [16]);
        assert_eq!(of_kind(cramped, Cell::OnionPile), [5, 9]);
        assert_eq!(cramped.pots, [2]);

        let asymm = by_name("asymm_advantages").unwrap();
        let walls = [
            0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14, 15, 17, 18, 22, 26, 27, 31, 35, 36, 37,
            38, 39, 40, 41, 42, 43, 44,
        ];
        assert_eq!(indices(asymm.blocked), walls);
        assert_eq!(asymm.starts, [29, 32]);
        assert_eq!(of_kind(asymm, Cell::Goal), [12, 17]);
        assert_eq!(of_kind(asymm, Cell::PlatePile), [39, 41]);
        assert_eq!(of_kind(asymm, Cell::OnionPile), [9, 14]);
        assert_eq!(asymm.pots, [22, 31]);

        let ring = by_name("coord_ring").unwrap();
        assert_eq!(
            indices(ring.blocked),
            [0, 1, 2, 3, 4, 5, 9, 10, 12, 14, 15, 19, 20, 21, 22, 23, 24]
        );
        assert_eq!(ring.starts, [7, 11]);
        assert_eq!(of_kind(ring, Cell::Goal), [22]);
        assert_eq!(of_kind(ring, Cell::PlatePile), [10]);
        assert_eq!(of_kind(ring, Cell::OnionPile), [15, 21]);
        assert_eq!(ring.pots, [3, 9]);

        let forced = by_name("forced_coord").unwrap();
        assert_eq!(
            indices(forced.blocked),
            [0, 1, 2, 3, 4, 5, 7, 9, 10, 12, 14, 15, 17, 19, 20, 21, 22, 23, 24]
        );
        assert_eq!(forced.starts, [11, 8]);
        assert_eq!(of_kind(forced, Cell::Goal), [23]);
        assert_eq!(of_kind(forced, Cell::OnionPile), [5, 10]);
        assert_eq!(of_kind(forced, Cell::PlatePile), [15]);
        assert_eq!(forced.pots, [3, 9]);

        let circuit = by_name("counter_circuit").unwrap();
        assert_eq!((circuit.width, circuit.height), (8, 5));
        assert_eq!(
            indices(circuit.blocked),
            [
                0, 1, 2, 3, 4, 5, 6, 7, 8, 15, 16, 18, 19, 20, 21, 23, 24, 31, 32, 33, 34, 35, 36,
                37, 38, 39
            ]
        );
        assert_eq!(circuit.starts, [10, 30]);
        assert_eq!(of_kind(circuit, Cell::Goal), [23]);
        assert_eq!(of_kind(circuit, Cell::PlatePile), [16]);
        assert_eq!(of_kind(circuit, Cell::OnionPile), [35, 36]);
        assert_eq!(circuit.pots, [3, 4]);
    }

    #[test]
    fn observation_sizes_are_h_w_26() {
        let dims: Vec<usize> = LAYOUTS.iter().map(|l| l.spec.obs_dim).collect();
        assert_eq!(dims, [4 * 5 * 26, 5 * 9 * 26, 5 * 5 * 26, 5 * 5 * 26, 5 * 8 * 26]);
        assert_eq!(by_name("").unwrap().name, "cramped_room");
        assert!(by_name("cramped").is_none());
    }

    #[test]
    fn neighbors_clamp_at_the_border() {
        let cramped = by_name("cramped_room").unwrap();
        assert_eq!(cramped.neighbor[0], [0, 5, 1, 0]);
        assert_eq!(cramped.neighbor[7], [2, 12, 8, 6]);
        assert_eq!(cramped.neighbor[19], [14, 19, 19, 18]);
    }
}
