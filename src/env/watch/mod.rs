//! What watching and playing need of a game, behind one interface the view draws and records
//! through: each family's [`Shown`] (action names, key bindings, what a person in a seat sees,
//! the picture) and the [`Recorder`] that writes a live game's random draws down as its replay
//! pins. Every [`Shown`] method has a default drawn from the game's ASCII render, so a family
//! without pictures of its own can still be watched, played and replayed.
//!
//! [`canvas`] is the raster every picture is drawn on; the helpers here are the parts the
//! families' pictures share (the caption strip, arrows, seat colours).

pub mod canvas;

use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use self::canvas::{colour, Canvas};
use super::{EnvError, EnvSpec, Game, StepOutcome, NUM_AGENTS};

/// What a picture shows besides the state: each seat's return so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Caption {
    /// The sum of the game's rewards per seat up to this state.
    pub returns: [f32; NUM_AGENTS],
}

/// What people see of one game. The defaults serve a game with no pictures of its own: the
/// actions are named and typed by their index, and the picture is the ASCII render.
pub trait Shown: Game + 'static {
    /// The names of the actions, by index.
    fn action_names(&self) -> Vec<String> {
        (0..self.spec().num_actions).map(|a| format!("action {a}")).collect()
    }

    /// The key a person types for each action, by index (lower case, no spaces).
    fn keys(&self) -> Vec<String> {
        (0..self.spec().num_actions).map(|a| a.to_string()).collect()
    }

    /// What a person in `seat` sees of the state in the terminal (in Hanabi, not their own
    /// cards).
    fn board(&self, seat: usize) -> String {
        format!("{}\nyou are agent {seat}\n", self.render())
    }

    /// The picture of the state.
    fn picture(&self, caption: &Caption) -> Canvas {
        text_picture(&self.render(), caption)
    }

    /// Time per frame of the GIF and the viewer, in hundredths of a second.
    fn frame_delay_cs(&self) -> u16 {
        30
    }
}

/// How a live game of a family writes down its random draws as the `reset` pins of a replay
/// script, so that the family's replay plays the same episode again.
pub trait Recorder<G: Game>: Clone + Send + Sync + 'static {
    /// The pins, in the typed form the family's replay reads back.
    type Pins: Serialize;

    /// Play `joint` (legal for both seats) in `game`, drawing from `rng` when the rules do and
    /// writing the draws down. The default is for games whose steps draw nothing to pin.
    fn step(
        &mut self,
        game: &mut G,
        joint: [usize; NUM_AGENTS],
        rng: &mut ChaCha8Rng,
    ) -> StepOutcome {
        game.step(joint, rng)
    }

    /// The pins of the draws made so far.
    fn pins(&self) -> Self::Pins;
}

/// The recorder of a game that draws nothing: its replay scripts pin nothing (`"reset":
/// null`).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoDraws;

impl<G: Game> Recorder<G> for NoDraws {
    type Pins = ();

    fn pins(&self) {}
}

/// One game being played for people, with the draws it made: what the view plays, draws and
/// records through, whatever the family. [`Family::live`](super::Family::live) hands one out.
pub trait Live: Send + Sync {
    /// The variant played.
    fn spec(&self) -> &EnvSpec;
    /// Write seat `seat`'s observation ([`Game::write_obs`]).
    fn write_obs(&self, seat: usize, out: &mut [f32]);
    /// Write seat `seat`'s legal-action mask ([`Game::write_legal`]).
    fn write_legal(&self, seat: usize, out: &mut [bool]);
    /// The game's own ASCII picture ([`Game::render`]).
    fn render(&self) -> String;
    /// Play one joint action (legal for both seats), drawing from `rng` when the rules do.
    fn step(&mut self, joint: [usize; NUM_AGENTS], rng: &mut ChaCha8Rng) -> StepOutcome;
    /// The `reset` object of a replay script that plays this episode again.
    fn reset_pins(&self) -> serde_json::Value;
    /// [`Shown::action_names`].
    fn action_names(&self) -> Vec<String>;
    /// [`Shown::keys`].
    fn keys(&self) -> Vec<String>;
    /// [`Shown::board`].
    fn board(&self, seat: usize) -> String;
    /// [`Shown::picture`].
    fn picture(&self, caption: &Caption) -> Canvas;
    /// [`Shown::frame_delay_cs`].
    fn frame_delay_cs(&self) -> u16;
    /// A copy, as it stands now.
    fn boxed_clone(&self) -> Box<dyn Live>;
}

/// A game with its recorder: the one [`Live`] every family hands out.
#[derive(Clone, Debug)]
pub struct Recording<G, R> {
    game: G,
    recorder: R,
}

impl<G: Shown, R: Recorder<G>> Recording<G, R> {
    /// `game`, already reset (its reset's draws already written into `recorder`), as a
    /// [`Live`].
    pub fn boxed(game: G, recorder: R) -> Box<dyn Live> {
        Box::new(Recording { game, recorder })
    }
}

/// A [`Live`] of `game` whose reset and steps draw nothing that needs pinning.
pub fn live_undrawn<G: Shown>(mut game: G, rng: &mut ChaCha8Rng) -> Box<dyn Live> {
    game.reset(rng);
    Recording::boxed(game, NoDraws)
}

impl<G: Shown, R: Recorder<G>> Live for Recording<G, R> {
    fn spec(&self) -> &EnvSpec {
        self.game.spec()
    }

    fn write_obs(&self, seat: usize, out: &mut [f32]) {
        self.game.write_obs(seat, out);
    }

    fn write_legal(&self, seat: usize, out: &mut [bool]) {
        self.game.write_legal(seat, out);
    }

    fn render(&self) -> String {
        self.game.render()
    }

    fn step(&mut self, joint: [usize; NUM_AGENTS], rng: &mut ChaCha8Rng) -> StepOutcome {
        self.recorder.step(&mut self.game, joint, rng)
    }

    fn reset_pins(&self) -> serde_json::Value {
        // Pins are plain structs of numbers and lists, which always serialize.
        serde_json::to_value(self.recorder.pins()).expect("replay pins serialize")
    }

    fn action_names(&self) -> Vec<String> {
        self.game.action_names()
    }

    fn keys(&self) -> Vec<String> {
        self.game.keys()
    }

    fn board(&self, seat: usize) -> String {
        self.game.board(seat)
    }

    fn picture(&self, caption: &Caption) -> Canvas {
        self.game.picture(caption)
    }

    fn frame_delay_cs(&self) -> u16 {
        self.game.frame_delay_cs()
    }

    fn boxed_clone(&self) -> Box<dyn Live> {
        Box::new(self.clone())
    }
}

/// Read a replay script's `reset` into a family's typed pins, the error naming the field
/// (`reset.agents` is missing, `reset.dirs` is no pin of the env).
pub fn read_pins<T: serde::de::DeserializeOwned>(reset: &serde_json::Value) -> Result<T, EnvError> {
    serde_json::from_value(reset.clone()).map_err(|e| {
        let message = e.to_string();
        // serde names a missing or unknown field as the message's first `name`.
        let field = message.split('`').nth(1).unwrap_or_default();
        EnvError::Replay(if message.starts_with("missing field") {
            format!("`reset.{field}` is missing")
        } else if message.starts_with("unknown field") {
            let known = message.split_once("expected ").map_or("", |(_, k)| k);
            format!("`reset.{field}` is not a pin of this env (expected {known})")
        } else {
            format!("`reset`: {message}")
        })
    })
}

/// Height of the caption strip above a picture.
pub(crate) const HEADER: i64 = 22;

/// Seat colours: seat 0 red, seat 1 blue (STORM's own agent colours).
pub(crate) const SEAT_COLOURS: [u8; 2] = [colour::RED, colour::BLUE];

/// A filled arrow head from `(cx, cy)` towards unit direction `(dx, dy)`.
pub(crate) fn arrow(
    c: &mut Canvas,
    (cx, cy): (i64, i64),
    (dx, dy): (i64, i64),
    len: i64,
    fill: u8,
) {
    let tip = (cx + dx * len, cy + dy * len);
    let back = (cx - dx * len / 2, cy - dy * len / 2);
    let (px, py) = (-dy, dx);
    let half = len * 3 / 4;
    c.triangle(
        [tip, (back.0 + px * half, back.1 + py * half), (back.0 - px * half, back.1 - py * half)],
        fill,
    );
}

/// The caption strip: `text` on a panel across the top.
pub(crate) fn header(c: &mut Canvas, text: &str) {
    c.rect(0, 0, c.width as i64, HEADER, colour::PANEL);
    c.text(6, 4, 2, text, colour::INK);
}

/// Pixels per font pixel of [`text_picture`]'s lines.
const TEXT_SCALE: i64 = 2;

/// The fewest characters a [`text_picture`] line has room for, so that the pictures of one
/// game's states (whose lines differ in length) are mostly of one size.
const TEXT_COLUMNS: usize = 48;

/// The picture of a game without one of its own: its ASCII render in the bitmap font under a
/// caption strip with both seats' returns.
pub(crate) fn text_picture(ascii: &str, caption: &Caption) -> Canvas {
    use canvas::{GLYPH_ADVANCE, GLYPH_HEIGHT};
    let [r0, r1] = caption.returns;
    let title = format!("R {r0:+.2} / {r1:+.2}");
    let lines: Vec<&str> = ascii.lines().collect();
    let widest = lines.iter().map(|l| l.chars().count()).chain([TEXT_COLUMNS]).max();
    let advance = GLYPH_ADVANCE as i64 * TEXT_SCALE;
    let line_height = (GLYPH_HEIGHT as i64 + 3) * TEXT_SCALE;
    let width = 12 + widest.unwrap_or(0) as i64 * advance;
    let height = HEADER + 12 + lines.len() as i64 * line_height;
    let mut c = Canvas::new(width as usize, height as usize, colour::BACKGROUND);
    header(&mut c, &title);
    for (row, line) in lines.iter().enumerate() {
        c.text(6, HEADER + 6 + row as i64 * line_height, TEXT_SCALE, line, colour::INK);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pins_errors_name_the_field() {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct Pins {
            dirs: [i64; 2],
        }
        let err = |v: serde_json::Value| read_pins::<Pins>(&v).unwrap_err().to_string();
        assert!(err(serde_json::json!({})).contains("`reset.dirs` is missing"));
        let unknown = err(serde_json::json!({"dirs": [0, 1], "deck": []}));
        assert!(unknown.contains("`reset.deck` is not a pin") && unknown.contains("dirs"));
        assert!(err(serde_json::json!({"dirs": [0]})).contains("`reset`: invalid length 1"));
    }

    #[test]
    fn the_text_picture_holds_every_line_under_the_caption() {
        let c = text_picture("AB\nC", &Caption { returns: [1.0, -0.5] });
        assert_eq!(c.width as i64, 12 + TEXT_COLUMNS as i64 * 12);
        assert_eq!(c.height as i64, HEADER + 12 + 2 * 20);
        assert_eq!(c.get(3, 3), colour::PANEL);
        // 'A' starts at the left of row 0 with its top row's middle pixels.
        let ink = (0..c.width).filter(|&x| c.get(x, (HEADER + 6) as usize) == colour::INK).count();
        assert!(ink > 0, "the first line is drawn");
    }
}
