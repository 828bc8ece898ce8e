//! What people see of STORM and how a live game pins its draws: the board (coins, agents as
//! squares with a facing arrow, zap beams, inventories, `storm:sabotage`'s cell), the action
//! names and keys, and the [`StormPins`] a replay script's `reset` holds, written as the draws
//! are made and read back by [`super::replay`].

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{game, lookup, Draws, Pos, Storm, Variant, VARIANTS};
use crate::env::watch::canvas::{colour, Canvas};
use crate::env::watch::{
    arrow, header, Caption, Live, Recorder, Recording, Shown, HEADER, SEAT_COLOURS,
};
use crate::env::{EnvError, Game, StepOutcome, NUM_AGENTS};

/// A replay script's `reset` for STORM: the agents' start, then every soft reset's respawn
/// pair and every collision flip (`1`: agent 0 takes the cell), in the order they were drawn.
/// A pinned agent is `[x, y, dir]`; `respawns` and `flips` may be left out when the episode
/// needs none.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, expecting = "an object with `agents`")]
pub struct StormPins {
    /// Where the agents start.
    pub agents: [[i64; 3]; NUM_AGENTS],
    /// The pair each soft reset respawns the agents at.
    #[serde(default)]
    pub respawns: Vec<[[i64; 3]; NUM_AGENTS]>,
    /// Each collision's winner: 1 when agent 0 takes the cell, else 0.
    #[serde(default)]
    pub flips: Vec<i64>,
}

/// A pinned agent.
fn pin(p: Pos) -> [i64; 3] {
    [p.x.into(), p.y.into(), p.dir.into()]
}

/// STORM's draws from a ChaCha stream, written down as they are made.
#[derive(Clone, Debug)]
pub(crate) struct StormRecorder {
    pins: StormPins,
}

/// The draws of one step, from `rng`, pushed onto `pins`.
struct Drawn<'a> {
    rng: &'a mut ChaCha8Rng,
    pins: &'a mut StormPins,
}

impl Draws for Drawn<'_> {
    type Error = std::convert::Infallible;

    fn spawn(&mut self, table: &[[(i8, i8); 2]]) -> Result<[Pos; NUM_AGENTS], Self::Error> {
        let pair = self.rng.spawn(table)?;
        self.pins.respawns.push(pair.map(pin));
        Ok(pair)
    }

    fn flip(&mut self) -> Result<bool, Self::Error> {
        let flip = self.rng.flip()?;
        self.pins.flips.push(i64::from(flip));
        Ok(flip)
    }
}

impl Recorder<Storm> for StormRecorder {
    type Pins = StormPins;

    fn step(
        &mut self,
        game: &mut Storm,
        joint: [usize; NUM_AGENTS],
        rng: &mut ChaCha8Rng,
    ) -> StepOutcome {
        let Ok(outcome) = game.advance(joint, &mut Drawn { rng, pins: &mut self.pins });
        outcome
    }

    fn pins(&self) -> StormPins {
        self.pins.clone()
    }
}

/// A fresh live episode of `storm:{variant}`, its start drawn from `rng` as [`Game::reset`]
/// draws it.
pub(super) fn live(variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
    let v = lookup(variant)?;
    let Ok(start) = rng.spawn(&v.spawns);
    let pins = StormPins { agents: start.map(pin), ..StormPins::default() };
    Ok(Recording::boxed(Storm::with_agents(v, start), StormRecorder { pins }))
}

impl Shown for Storm {
    fn action_names(&self) -> Vec<String> {
        ["turn left", "turn right", "forward", "zap", "stay"].map(String::from).to_vec()
    }

    /// Turn left, turn right, forward, zap, stay.
    fn keys(&self) -> Vec<String> {
        ["a", "d", "w", "e", "s"].map(String::from).to_vec()
    }

    fn picture(&self, caption: &Caption) -> Canvas {
        draw(self, caption)
    }
}

/// Side of a STORM cell in pixels.
pub(crate) const STORM_CELL: i64 = 40;
/// Thickness of STORM's wall.
pub(crate) const STORM_WALL: i64 = 8;

fn storm_variant(game: &Storm) -> Option<&'static Variant> {
    let name = &game.spec().name;
    VARIANTS.iter().find(|v| v.spec.name == *name)
}

fn storm_size(game: &Storm) -> i64 {
    storm_variant(game).map_or(5, |v| v.size as i64)
}

/// The cell `storm:sabotage` punishes (both lose 0.1 on every step either agent stands on
/// it; see `Variant::sabotage`), as (row x, column y).
pub(crate) const SABOTAGE_CELL: (i64, i64) = (0, 0);

/// Thickness of the sabotage cell's magenta frame inside its grid line: wider than the gap
/// an agent's square leaves (3 pixels), so the frame still shows around an agent on the cell.
pub(crate) const SABOTAGE_FRAME: i64 = 5;

/// Screen direction of STORM facing `dir` (0 +y right, 1 +x down, 2 left, 3 up).
fn storm_screen_dir(dir: u8) -> (i64, i64) {
    [(1, 0), (0, 1), (-1, 0), (0, -1)][dir as usize % 4]
}

/// The top-left pixel of STORM cell `(x, y)` (row x, column y).
pub(crate) fn storm_cell_origin(x: i64, y: i64) -> (i64, i64) {
    (STORM_WALL + y * STORM_CELL, HEADER + STORM_WALL + x * STORM_CELL)
}

/// Draw a STORM state.
pub(crate) fn draw(game: &Storm, caption: &Caption) -> Canvas {
    let g = storm_size(game);
    let side = g * STORM_CELL + 2 * STORM_WALL;
    let mut c = Canvas::new(side as usize, (HEADER + side + 44) as usize, colour::BACKGROUND);
    let frozen =
        if game.freeze() >= 0 { format!(" FROZEN {}", game.freeze()) } else { String::new() };
    header(&mut c, &format!("T {}/{}{frozen}", game.steps(), game.spec().episode_len));
    c.rect(0, HEADER, side, side, colour::WALL);
    let sabotage = storm_variant(game).is_some_and(|v| v.sabotage);
    for x in 0..g {
        for y in 0..g {
            let (px, py) = storm_cell_origin(x, y);
            let item = game.item(x as i8, y as i8);
            let fill = if item == game::MARKER { colour::ZAP } else { colour::FLOOR };
            c.rect(px, py, STORM_CELL, STORM_CELL, colour::GRID);
            c.rect(px + 1, py + 1, STORM_CELL - 2, STORM_CELL - 2, fill);
            if sabotage && (x, y) == SABOTAGE_CELL {
                c.outline(
                    px + 1,
                    py + 1,
                    STORM_CELL - 2,
                    STORM_CELL - 2,
                    SABOTAGE_FRAME,
                    colour::MAGENTA,
                );
                c.text_centred(
                    px + STORM_CELL / 2,
                    py + STORM_CELL / 2,
                    1,
                    "-0.1",
                    colour::MAGENTA,
                );
            }
            let centre = (px + STORM_CELL / 2, py + STORM_CELL / 2);
            let coin = match item {
                game::RED_COIN => Some((colour::DARK_RED, colour::RED)),
                game::BLUE_COIN => Some((colour::DARK_BLUE, colour::BLUE)),
                _ => None,
            };
            if let Some((rim, body)) = coin {
                c.disc(centre.0, centre.1, 10, rim);
                c.disc(centre.0, centre.1, 8, body);
            }
        }
    }
    for (seat, p) in game.agents().iter().enumerate() {
        let (px, py) = storm_cell_origin(p.x as i64, p.y as i64);
        let body = if game.freeze() > 0 { colour::MUTED } else { SEAT_COLOURS[seat] };
        c.rect(px + 4, py + 4, STORM_CELL - 8, STORM_CELL - 8, colour::INK);
        c.rect(px + 6, py + 6, STORM_CELL - 12, STORM_CELL - 12, body);
        let centre = (px + STORM_CELL / 2, py + STORM_CELL / 2);
        arrow(&mut c, centre, storm_screen_dir(p.dir), 12, colour::PLATE);
    }
    let inventory = game.inventory();
    for (seat, &[red, blue]) in inventory.iter().enumerate() {
        let y = HEADER + side + 4 + seat as i64 * 20;
        c.rect(6, y, 14, 14, SEAT_COLOURS[seat]);
        c.disc(34, y + 7, 6, colour::RED);
        c.text(44, y, 2, &red.to_string(), colour::INK);
        c.disc(74, y + 7, 6, colour::BLUE);
        c.text(84, y, 2, &blue.to_string(), colour::INK);
        c.text(112, y + 4, 1, &format!("R {:+.2}", caption.returns[seat]), colour::INK);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::storm::lookup;

    #[test]
    fn storm_pictures_show_coins_agents_and_facing() {
        let v = lookup("").unwrap();
        let game = Storm::with_agents(v, [Pos { x: 2, y: 0, dir: 0 }, Pos { x: 2, y: 4, dir: 2 }]);
        let c = draw(&game, &Caption::default());
        // Red coin at (1, 3), blue coin at (1, 1): their centres.
        let (px, py) = storm_cell_origin(1, 3);
        assert_eq!(c.get((px + 20) as usize, (py + 20) as usize), colour::RED);
        let (px, py) = storm_cell_origin(1, 1);
        assert_eq!(c.get((px + 20) as usize, (py + 20) as usize), colour::BLUE);
        // Agent 0 at (2, 0) faces +y (right): the arrow's tip is right of centre, the body
        // left of centre is red.
        let (px, py) = storm_cell_origin(2, 0);
        assert_eq!(c.get((px + 30) as usize, (py + 20) as usize), colour::PLATE);
        assert_eq!(c.get((px + 10) as usize, (py + 10) as usize), colour::RED);
        let (px, py) = storm_cell_origin(2, 4);
        assert_eq!(c.get((px + 10) as usize, (py + 20) as usize), colour::PLATE, "faces left");
        assert_eq!(c.get((px + 30) as usize, (py + 30) as usize), colour::BLUE);
    }

    /// `storm:sabotage`'s cell (0, 0) is framed in magenta, also under an agent standing on
    /// it; plain STORM's (0, 0) is floor.
    #[test]
    fn the_sabotage_cell_is_drawn_marked() {
        let away = [Pos { x: 2, y: 0, dir: 0 }, Pos { x: 2, y: 4, dir: 2 }];
        let on_cell = [Pos { x: 0, y: 0, dir: 0 }, Pos { x: 2, y: 4, dir: 2 }];
        let frame = |variant: &str, agents| {
            let game = Storm::with_agents(lookup(variant).unwrap(), agents);
            game.picture(&Caption::default())
        };
        let (px, py) = storm_cell_origin(SABOTAGE_CELL.0, SABOTAGE_CELL.1);
        // The frame's pixels just inside the grid line and in the gap beside an agent's square.
        let ring = [(px + 2, py + 20), (px + 20, py + 2), (px + 37, py + 20), (px + 20, py + 37)];
        for agents in [away, on_cell] {
            let c = frame("sabotage", agents);
            for (x, y) in ring {
                assert_eq!(c.get(x as usize, y as usize), colour::MAGENTA, "({x}, {y})");
            }
        }
        // Away from the cell, the penalty is written in it.
        let c = frame("sabotage", away);
        let inside = (px + 6..px + 34)
            .flat_map(|x| (py + 6..py + 34).map(move |y| (x, y)))
            .filter(|&(x, y)| c.get(x as usize, y as usize) == colour::MAGENTA)
            .count();
        assert!(inside > 0, "the cell holds its -0.1 label");
        // An agent on the cell is drawn over it: its body in the middle, the frame around it.
        let c = frame("sabotage", on_cell);
        assert_eq!(c.get((px + 10) as usize, (py + 10) as usize), colour::RED);
        let c = frame("", away);
        for (x, y) in ring {
            assert_eq!(c.get(x as usize, y as usize), colour::FLOOR, "plain STORM: ({x}, {y})");
        }
        // Only (0, 0) is marked.
        let (qx, qy) = storm_cell_origin(0, 1);
        let c = frame("sabotage", away);
        assert_eq!(c.get((qx + 2) as usize, (qy + 20) as usize), colour::FLOOR);
    }
}
