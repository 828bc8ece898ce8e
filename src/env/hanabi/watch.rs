//! What people see of Hanabi and how a live game pins its draws: the table (both hands in
//! their colours with the hints each slot received, fireworks, tokens, deck, discards, the
//! last move), what a person in a seat sees in the terminal (their own hand only through its
//! hints, as the rules say), the action names and keys, and the [`HanabiPins`] of a replay
//! script (the shuffled deck, the only random draw).

use std::fmt::Write as _;

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::rules::COLOR_LABELS;
use super::{Hanabi, Rules};
use crate::env::watch::canvas::{colour, Canvas};
use crate::env::watch::{Caption, Live, Recorder, Recording, Shown, HEADER, SEAT_COLOURS};
use crate::env::{EnvError, Game};

/// A replay script's `reset` for Hanabi: the deck as `[colour, rank]` pairs (0-based), first
/// dealt first.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(expecting = "an object with `deck`")]
pub struct HanabiPins {
    /// The shuffled deck.
    pub deck: Vec<[i64; 2]>,
}

impl Recorder<Hanabi> for HanabiPins {
    type Pins = HanabiPins;

    // The shuffle at reset is the episode's only draw.
    fn pins(&self) -> HanabiPins {
        self.clone()
    }
}

/// A fresh live game of `hanabi:{variant}`, its deck shuffled from `rng` as [`Game::reset`]
/// shuffles it.
pub(super) fn live(variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
    let mut game = Hanabi::new(Rules::from_variant(variant, &Default::default())?);
    game.reset(rng);
    let pins = HanabiPins { deck: game.deck_pairs() };
    Ok(Recording::boxed(game, pins))
}

impl Shown for Hanabi {
    fn action_names(&self) -> Vec<String> {
        let r = self.rules();
        let mut names: Vec<String> = (1..=r.hand_size).map(|s| format!("discard {s}")).collect();
        names.extend((1..=r.hand_size).map(|s| format!("play {s}")));
        names.extend((0..r.colors).map(|c| {
            let label = r.card_label((c * r.ranks) as u8);
            format!("hint {}", &label[..1])
        }));
        names.extend((1..=r.ranks).map(|n| format!("hint {n}")));
        names.push("no-op".to_string());
        names
    }

    /// `d1` discards slot 1, `p1` plays it, `cr` hints red, `n3` hints threes, `-` passes.
    fn keys(&self) -> Vec<String> {
        let r = self.rules();
        let mut k: Vec<String> = (1..=r.hand_size).map(|s| format!("d{s}")).collect();
        k.extend((1..=r.hand_size).map(|s| format!("p{s}")));
        k.extend(COLOR_LABELS[..r.colors].iter().map(|c| format!("c{}", c.to_ascii_lowercase())));
        k.extend((1..=r.ranks).map(|n| format!("n{n}")));
        k.push("-".to_string());
        k
    }

    fn board(&self, seat: usize) -> String {
        seat_view(self, seat)
    }

    fn picture(&self, _caption: &Caption) -> Canvas {
        draw(self)
    }

    /// Turns slowly enough to read.
    fn frame_delay_cs(&self) -> u16 {
        120
    }
}

/// Hanabi as seat `seat` may see it: the partner's cards, and its own only through hints.
fn seat_view(game: &Hanabi, seat: usize) -> String {
    let r = game.rules();
    let (current, turn, score) = game.turn();
    let (info, lives) = game.tokens();
    let mut s = format!(
        "{}  turn {turn}  score {score}  info {info}/{}  lives {lives}/{}  deck {}\n",
        r.spec.name,
        r.max_info_tokens,
        r.max_life_tokens,
        game.deck_left()
    );
    let labels = COLOR_LABELS;
    let fw: Vec<String> =
        game.fireworks().iter().enumerate().map(|(c, n)| format!("{}{n}", labels[c])).collect();
    let _ = writeln!(s, "fireworks: {}", fw.join(" "));
    let discards: Vec<String> = (0..r.identities())
        .flat_map(|id| std::iter::repeat_n(r.card_label(id as u8), game.discards()[id] as usize))
        .collect();
    let _ = writeln!(
        s,
        "discards: {}",
        if discards.is_empty() { "none".into() } else { discards.join(" ") }
    );
    if let Some(last) = game.last_move() {
        let _ = writeln!(s, "last move: {last}");
    }
    for player in [seat, 1 - seat] {
        let who = if player == seat { "you    " } else { "partner" };
        let mut line = format!("{who} (seat {player}):");
        for (slot, card) in game.hand(player).iter().enumerate() {
            let (colours, ranks) = game.hints(player, slot);
            let c: String =
                (0..r.colors).filter(|k| colours & (1 << k) != 0).map(|k| labels[k]).collect();
            let n: String = (0..r.ranks)
                .filter(|k| ranks & (1 << k) != 0)
                .map(|k| (k + 1).to_string())
                .collect();
            let hint = format!(
                "{}{}",
                if c.is_empty() { "?" } else { &c },
                if n.is_empty() { "?" } else { &n }
            );
            let face = match card {
                None => "--".to_string(),
                Some(_) if player == seat => "##".to_string(),
                Some(id) => r.card_label(*id),
            };
            let _ = write!(line, " {}:{face}[{hint}]", slot + 1);
        }
        if player == current {
            line.push_str("  <- to move");
        }
        let _ = writeln!(s, "{line}");
    }
    s
}

/// Card colours in Hanabi's colour order (R, Y, G, W, B, M).
pub(crate) const CARD_COLOURS: [u8; 6] =
    [colour::RED, colour::YELLOW, colour::GREEN, colour::PLATE, colour::BLUE, colour::MAGENTA];
/// A card's size in pixels.
pub(crate) const CARD: (i64, i64) = (34, 46);
/// Horizontal distance between cards.
pub(crate) const CARD_STEP: i64 = 40;
/// Left edge of the cards (after the row labels).
pub(crate) const CARDS_LEFT: i64 = 40;
/// Top of player `p`'s hand.
pub(crate) const HAND_TOP: [i64; 2] = [HEADER + 86, HEADER + 160];

fn ink_on(fill: u8) -> u8 {
    match fill {
        colour::YELLOW | colour::PLATE | colour::MUTED | colour::PANEL => colour::INK,
        _ => colour::PLATE,
    }
}

/// A card of colour index `color` showing `label`, top-left at `(x, y)`, `size` pixels.
fn card(c: &mut Canvas, (x, y): (i64, i64), (w, h): (i64, i64), fill: u8, label: &str) {
    c.rect(x, y, w, h, colour::INK);
    c.rect(x + 1, y + 1, w - 2, h - 2, fill);
    let scale = if h >= 30 { 2 } else { 1 };
    c.text_centred(x + w / 2, y + h / 2, scale, label, ink_on(fill));
}

fn tokens(c: &mut Canvas, y: i64, label: &str, left: usize, max: usize, on: u8) {
    c.text(6, y - 3, 1, label, colour::INK);
    for k in 0..max {
        let fill = if k < left { on } else { colour::MUTED };
        c.disc(CARDS_LEFT + 7 + 16 * k as i64, y, 6, fill);
    }
}

/// Draw a Hanabi state.
pub(crate) fn draw(game: &Hanabi) -> Canvas {
    let rules = game.rules();
    let columns = rules.hand_size.max(rules.colors) as i64;
    let width = (CARDS_LEFT + columns * CARD_STEP + 8).max(320);
    let discard_rows = 2;
    let height = HAND_TOP[1] + CARD.1 + 16 + 14 + discard_rows * 24 + 24;
    let mut c = Canvas::new(width as usize, height as usize, colour::BACKGROUND);
    let (current, turn, score) = game.turn();
    let (info, lives) = game.tokens();
    c.rect(0, 0, width, HEADER, colour::PANEL);
    c.text(6, 4, 2, &format!("T {turn} SCORE {score} DECK {}", game.deck_left()), colour::INK);
    tokens(&mut c, HEADER + 12, "INFO", info, rules.max_info_tokens, colour::BLUE);
    tokens(&mut c, HEADER + 28, "LIFE", lives, rules.max_life_tokens, colour::RED);
    let fy = HEADER + 40;
    c.text(6, fy + 20, 1, "FIRE", colour::INK);
    for (color, &played) in game.fireworks().iter().enumerate() {
        let x = CARDS_LEFT + color as i64 * CARD_STEP;
        let fill = if played == 0 { colour::PANEL } else { CARD_COLOURS[color] };
        card(&mut c, (x, fy), (CARD.0, 40), fill, &played.to_string());
    }
    for (player, &top) in HAND_TOP.iter().enumerate() {
        c.rect(4, top + 4, 14, 14, SEAT_COLOURS[player]);
        c.text(6, top + 24, 1, &format!("P{player}"), colour::INK);
        if player == current {
            c.text(6, top + 34, 1, "MOVE", colour::INK);
        }
        for (slot, id) in game.hand(player).iter().enumerate() {
            let x = CARDS_LEFT + slot as i64 * CARD_STEP;
            match id {
                Some(id) => {
                    let label = rules.card_label(*id);
                    let color = *id as usize / rules.ranks;
                    card(&mut c, (x, top), CARD, CARD_COLOURS[color], &label[1..]);
                }
                None => c.outline(x, top, CARD.0, CARD.1, 1, colour::MUTED),
            }
            let (colours, ranks) = game.hints(player, slot);
            let hy = top + CARD.1 + 3;
            let mut hx = x;
            for k in (0..rules.colors).filter(|k| colours & (1 << k) != 0) {
                c.rect(hx, hy, 8, 8, colour::INK);
                c.rect(hx + 1, hy + 1, 6, 6, CARD_COLOURS[k]);
                hx += 10;
            }
            for r in (0..rules.ranks).filter(|r| ranks & (1 << r) != 0) {
                c.text(hx, hy, 1, &(r + 1).to_string(), colour::INK);
                hx += 7;
            }
        }
    }
    let dy = HAND_TOP[1] + CARD.1 + 16;
    c.text(6, dy, 1, "DISCARDS", colour::INK);
    let per_row = ((width - 12) / 18).max(1) as usize;
    let mut n = 0usize;
    for (id, &count) in game.discards().iter().enumerate() {
        for _ in 0..count {
            let (row, col) = (n / per_row, n % per_row);
            if (row as i64) < discard_rows {
                let at = (6 + col as i64 * 18, dy + 12 + row as i64 * 24);
                let label = rules.card_label(id as u8);
                card(&mut c, at, (16, 22), CARD_COLOURS[id / rules.ranks], &label[1..]);
            }
            n += 1;
        }
    }
    if let Some(last) = game.last_move() {
        let max_chars = ((width - 12) / 6) as usize;
        let text: String = last.chars().take(max_chars).collect();
        c.text(6, height - 14, 1, &text, colour::INK);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hands_show_card_colours_and_the_player_to_move() {
        let rules = Rules::from_variant("3x3", &Default::default()).unwrap();
        // The unshuffled 3x3 deck deals R1 R1 R1 R2 R2 to player 0 and R3 Y1 Y1 Y1 Y2 to 1.
        let game = Hanabi::new(rules);
        let c = draw(&game);
        let at = |player: usize, slot: i64| {
            c.get((CARDS_LEFT + slot * CARD_STEP + 2) as usize, (HAND_TOP[player] + 2) as usize)
        };
        assert_eq!((at(0, 0), at(0, 4)), (colour::RED, colour::RED));
        assert_eq!((at(1, 0), at(1, 1), at(1, 4)), (colour::RED, colour::YELLOW, colour::YELLOW));
        // No firework yet: every firework card is the empty panel colour.
        assert_eq!(c.get((CARDS_LEFT + 2) as usize, (HEADER + 42) as usize), colour::PANEL);
    }

    #[test]
    fn a_seat_sees_its_own_cards_only_through_hints() {
        let game = Hanabi::new(Rules::from_variant("3x3", &Default::default()).unwrap());
        let view = game.board(0);
        assert!(view.contains("you     (seat 0): 1:##[??]"), "{view}");
        assert!(view.contains("partner (seat 1): 1:R3[??] 2:Y1[??]"), "{view}");
        assert_eq!(game.keys()[5], "p1");
        assert_eq!(game.keys()[10], "cr");
        assert_eq!(game.keys()[15], "n3");
    }
}
