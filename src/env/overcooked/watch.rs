//! What people see of Overcooked and how a live game pins its draws: the kitchen (counters,
//! pots with their onions or soup, piles, the delivery spot, cooks as discs with a facing
//! arrow and what they hold), the action names and keys, and the [`OvercookedPins`] of a
//! replay script (the cooks' initial facings, the only random draw).

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::{resolve, Cell, Item, Overcooked, POT_EMPTY, POT_FULL, POT_READY};
use crate::env::watch::canvas::{colour, Canvas};
use crate::env::watch::{
    arrow, header, Caption, Live, Recorder, Recording, Shown, HEADER, SEAT_COLOURS,
};
use crate::env::{EnvError, Game, NUM_AGENTS};

/// A replay script's `reset` for Overcooked: the cooks' initial facings, 0 up, 1 down,
/// 2 right, 3 left.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(expecting = "an object with `dirs`")]
pub struct OvercookedPins {
    /// Seat 0's and seat 1's facing.
    pub dirs: [i64; NUM_AGENTS],
}

impl Recorder<Overcooked> for OvercookedPins {
    type Pins = OvercookedPins;

    // The facings drawn at reset are the episode's only draw.
    fn pins(&self) -> OvercookedPins {
        *self
    }
}

/// A fresh live episode in kitchen `variant`, its facings drawn from `rng` as
/// [`Game::reset`] draws them.
pub(super) fn live(variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
    let mut game = Overcooked::new(resolve(variant)?, [0; NUM_AGENTS]);
    game.reset(rng);
    let pins = OvercookedPins { dirs: game.facings().map(|d| d as i64) };
    Ok(Recording::boxed(game, pins))
}

impl Shown for Overcooked {
    fn action_names(&self) -> Vec<String> {
        ["up", "down", "right", "left", "stay", "interact"].map(String::from).to_vec()
    }

    /// Up, down, right, left, stay, interact.
    fn keys(&self) -> Vec<String> {
        ["w", "s", "d", "a", "x", "e"].map(String::from).to_vec()
    }

    fn picture(&self, caption: &Caption) -> Canvas {
        draw(self, caption)
    }

    /// 400-step episodes play fast.
    fn frame_delay_cs(&self) -> u16 {
        8
    }
}

/// Side of an Overcooked cell in pixels.
pub(crate) const KITCHEN_CELL: i64 = 48;
/// Screen steps of an Overcooked facing (up, down, right, left: the layout's `DIR_TO_VEC`).
const KITCHEN_DIRS: [(i64, i64); 4] = [(0, -1), (0, 1), (1, 0), (-1, 0)];

fn draw_item(c: &mut Canvas, (cx, cy): (i64, i64), item: Item, scale: i64) {
    match item {
        Item::Nothing => {}
        Item::Onion => c.disc(cx, cy, 7 * scale / 4, colour::ONION),
        Item::Plate | Item::Dish => {
            c.disc(cx, cy, 12 * scale / 4, colour::MUTED);
            c.disc(cx, cy, 11 * scale / 4, colour::PLATE);
            if item == Item::Dish {
                c.disc(cx, cy, 7 * scale / 4, colour::SOUP);
            }
        }
    }
}

fn draw_pot(c: &mut Canvas, (cx, cy): (i64, i64), status: u8) {
    c.disc(cx, cy, 18, colour::POT);
    if status >= POT_FULL {
        let onions = (POT_EMPTY - status) as i64;
        for k in 0..onions {
            c.disc(cx - 9 + 9 * k, cy, 5, colour::ONION);
        }
    } else {
        c.disc(cx, cy, 13, colour::SOUP);
        if status == POT_READY {
            c.rect(cx + 10, cy - 22, 12, 12, colour::GREEN);
        } else {
            c.text_centred(cx, cy, 2, &status.to_string(), colour::PLATE);
        }
    }
}

/// The top-left pixel of kitchen cell `cell`.
pub(crate) fn kitchen_cell_origin(game: &Overcooked, cell: usize) -> (i64, i64) {
    let w = game.layout().width;
    ((cell % w) as i64 * KITCHEN_CELL, HEADER + (cell / w) as i64 * KITCHEN_CELL)
}

/// Draw an Overcooked state.
pub(crate) fn draw(game: &Overcooked, caption: &Caption) -> Canvas {
    let layout = game.layout();
    let (w, h) = (layout.width as i64, layout.height as i64);
    let mut c =
        Canvas::new((w * KITCHEN_CELL) as usize, (HEADER + h * KITCHEN_CELL + 24) as usize, 0);
    header(
        &mut c,
        &format!(
            "T {}/{} SCORE {}",
            game.steps_taken(),
            game.spec().episode_len,
            caption.returns[0]
        ),
    );
    let k = KITCHEN_CELL;
    for cell in 0..layout.num_cells() {
        let (px, py) = kitchen_cell_origin(game, cell);
        let centre = (px + k / 2, py + k / 2);
        let kind = layout.cells[cell];
        let base = if kind == Cell::Floor { colour::FLOOR } else { colour::COUNTER };
        c.rect(px, py, k, k, colour::GRID);
        c.rect(px + 1, py + 1, k - 2, k - 2, base);
        match kind {
            Cell::Floor => {}
            Cell::Counter => draw_item(&mut c, centre, game.counter_item(cell), 4),
            Cell::Pot => {
                let slot = layout.pot_slot[cell] as usize;
                draw_pot(&mut c, centre, game.pot_statuses()[slot]);
            }
            Cell::OnionPile => {
                for (dx, dy) in [(-8, 6), (8, 6), (0, -7)] {
                    c.disc(centre.0 + dx, centre.1 + dy, 7, colour::ONION);
                }
            }
            Cell::PlatePile => {
                for d in [6, 0, -6] {
                    draw_item(&mut c, (centre.0, centre.1 + d), Item::Plate, 4);
                }
            }
            Cell::Goal => {
                c.rect(px + 4, py + 4, k - 8, k - 8, colour::GREEN);
                c.text_centred(centre.0, centre.1, 2, "OUT", colour::PLATE);
            }
        }
    }
    let hands = game.hands();
    for (seat, (&cell, &dir)) in game.positions().iter().zip(&game.facings()).enumerate() {
        let (px, py) = kitchen_cell_origin(game, cell);
        let centre = (px + k / 2, py + k / 2);
        let d = KITCHEN_DIRS[dir];
        c.disc(centre.0, centre.1, 17, colour::INK);
        c.disc(centre.0, centre.1, 15, SEAT_COLOURS[seat]);
        arrow(&mut c, (centre.0 + d.0 * 4, centre.1 + d.1 * 4), d, 8, colour::PLATE);
        let held = (centre.0 + d.0 * 17, centre.1 + d.1 * 17);
        draw_item(&mut c, held, hands[seat], 3);
    }
    let y = HEADER + h * KITCHEN_CELL + 6;
    for (seat, hand) in hands.iter().enumerate() {
        let x = 6 + seat as i64 * (w * KITCHEN_CELL / 2);
        c.rect(x, y, 12, 12, SEAT_COLOURS[seat]);
        let what = match hand {
            Item::Nothing => "-",
            Item::Onion => "ONION",
            Item::Plate => "PLATE",
            Item::Dish => "SOUP",
        };
        c.text(x + 18, y + 2, 1, what, colour::INK);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::overcooked::by_name;

    #[test]
    fn kitchen_pictures_show_cells_and_cooks() {
        let layout = by_name("cramped_room").unwrap();
        let game = Overcooked::new(layout, [0, 1]);
        let c = draw(&game, &Caption::default());
        assert_eq!((c.width, c.height), (5 * 48, 22 + 4 * 48 + 24));
        // "WWPWW / O0 1O / W   W / WBWXW": the pot at cell 2, cook 0 at cell 6 facing up.
        let (px, py) = kitchen_cell_origin(&game, 2);
        assert_eq!(c.get((px + 24) as usize, (py + 24 - 16) as usize), colour::POT);
        let (px, py) = kitchen_cell_origin(&game, 6);
        assert_eq!(c.get((px + 24 - 10) as usize, (py + 24 + 6) as usize), colour::RED);
        assert_eq!(c.get((px + 24) as usize, (py + 24 - 8) as usize), colour::PLATE, "arrow up");
        let (px, py) = kitchen_cell_origin(&game, 18);
        assert_eq!(c.get((px + 8) as usize, (py + 8) as usize), colour::GREEN, "delivery");
    }
}
