//! Pictures of the grid games: a STORM board (coins, agents as squares with a facing arrow,
//! zap beams, inventories) and an Overcooked kitchen (counters, pots with their onions or
//! soup, piles, delivery spot, cooks as discs with a facing arrow and what they hold).

use super::canvas::{colour, Canvas};
use super::Caption;
use crate::env::overcooked::{Cell, Item, Overcooked, POT_EMPTY, POT_FULL, POT_READY};
use crate::env::storm::{self, Storm};
use crate::env::Game;

/// Height of the caption strip above a board.
pub const HEADER: i64 = 22;
/// Side of a STORM cell in pixels.
pub const STORM_CELL: i64 = 40;
/// Thickness of STORM's wall.
pub const STORM_WALL: i64 = 8;
/// Side of an Overcooked cell in pixels.
pub const KITCHEN_CELL: i64 = 48;
/// Screen steps of an Overcooked facing (up, down, right, left: the layout's `DIR_TO_VEC`).
const KITCHEN_DIRS: [(i64, i64); 4] = [(0, -1), (0, 1), (1, 0), (-1, 0)];
/// Seat colours: seat 0 red, seat 1 blue (STORM's own agent colours).
pub const SEAT_COLOURS: [u8; 2] = [colour::RED, colour::BLUE];

/// A filled arrow head from `(cx, cy)` towards unit direction `(dx, dy)`.
fn arrow(c: &mut Canvas, (cx, cy): (i64, i64), (dx, dy): (i64, i64), len: i64, fill: u8) {
    let tip = (cx + dx * len, cy + dy * len);
    let back = (cx - dx * len / 2, cy - dy * len / 2);
    let (px, py) = (-dy, dx);
    let half = len * 3 / 4;
    c.triangle(
        [tip, (back.0 + px * half, back.1 + py * half), (back.0 - px * half, back.1 - py * half)],
        fill,
    );
}

fn header(c: &mut Canvas, text: &str) {
    c.rect(0, 0, c.width as i64, HEADER, colour::PANEL);
    c.text(6, 4, 2, text, colour::INK);
}

fn storm_variant(game: &Storm) -> Option<&'static storm::Variant> {
    let name = &game.spec().name;
    storm::VARIANTS.iter().find(|v| v.spec.name == *name)
}

fn storm_size(game: &Storm) -> i64 {
    storm_variant(game).map_or(5, |v| v.size as i64)
}

/// The cell `storm:sabotage` punishes (both lose 0.1 on every step either agent stands on
/// it; see `storm::Variant::sabotage`), as (row x, column y).
pub const SABOTAGE_CELL: (i64, i64) = (0, 0);

/// Thickness of the sabotage cell's magenta frame inside its grid line: wider than the gap
/// an agent's square leaves (3 pixels), so the frame still shows around an agent on the cell.
pub const SABOTAGE_FRAME: i64 = 5;

/// Screen direction of STORM facing `dir` (0 +y right, 1 +x down, 2 left, 3 up).
fn storm_screen_dir(dir: u8) -> (i64, i64) {
    [(1, 0), (0, 1), (-1, 0), (0, -1)][dir as usize % 4]
}

/// The top-left pixel of STORM cell `(x, y)` (row x, column y).
pub fn storm_cell_origin(x: i64, y: i64) -> (i64, i64) {
    (STORM_WALL + y * STORM_CELL, HEADER + STORM_WALL + x * STORM_CELL)
}

/// Draw a STORM state.
pub fn draw_storm(game: &Storm, caption: &Caption) -> Canvas {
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
            let fill = if item == storm::game::MARKER { colour::ZAP } else { colour::FLOOR };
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
                storm::game::RED_COIN => Some((colour::DARK_RED, colour::RED)),
                storm::game::BLUE_COIN => Some((colour::DARK_BLUE, colour::BLUE)),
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
pub fn kitchen_cell_origin(game: &Overcooked, cell: usize) -> (i64, i64) {
    let w = game.layout().width;
    ((cell % w) as i64 * KITCHEN_CELL, HEADER + (cell / w) as i64 * KITCHEN_CELL)
}

/// Draw an Overcooked state.
pub fn draw_overcooked(game: &Overcooked, caption: &Caption) -> Canvas {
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
    use crate::env::storm::{lookup, Pos};

    #[test]
    fn storm_pictures_show_coins_agents_and_facing() {
        let v = lookup("").unwrap();
        let game = Storm::with_agents(v, [Pos { x: 2, y: 0, dir: 0 }, Pos { x: 2, y: 4, dir: 2 }]);
        let c = draw_storm(&game, &Caption::default());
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
            crate::view::draw(&crate::view::State::Storm(game), &Caption::default())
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

    #[test]
    fn kitchen_pictures_show_cells_and_cooks() {
        let layout = crate::env::overcooked::by_name("cramped_room").unwrap();
        let game = Overcooked::new(layout, [0, 1]);
        let c = draw_overcooked(&game, &Caption::default());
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
