//! A person in a seat, in the terminal: the board is redrawn before each of their moves, the
//! legal moves are listed with their keys (letters, or arrow keys, then Enter), and a key
//! that names no legal move is refused with a note. The board and the keys are the game's
//! ([`crate::env::watch::Shown`]): in Hanabi a person sees their own hand only through the
//! hints it received, as the rules say.

use std::io::{BufRead, Read as _, Write};

use rand_chacha::ChaCha8Rng;

use super::agent::{Choice, Player};
use super::live::State;
use super::ViewError;

/// The action a typed line names: a key of the game's ([`State::keys`]) or an arrow key (up,
/// down, right, left stand for `w`, `s`, `d`, `a`).
pub fn parse(state: &State, line: &str) -> Option<usize> {
    let line = line.trim_matches(|c: char| c == '\n' || c == '\r' || c == ' ');
    let arrow = match line {
        "\x1b[A" | "\x1bOA" => Some("w"),
        "\x1b[B" | "\x1bOB" => Some("s"),
        "\x1b[C" | "\x1bOC" => Some("d"),
        "\x1b[D" | "\x1bOD" => Some("a"),
        _ => None,
    };
    let key: String = arrow.map_or_else(|| line.replace(' ', "").to_lowercase(), String::from);
    state.keys().iter().position(|k| *k == key)
}

/// What a person in `seat` sees of `state`.
pub fn board(state: &State, seat: usize) -> String {
    state.board(seat)
}

/// The longest input line a [`Human`] reads (a key or an action's name is a few bytes).
pub const MAX_INPUT_LINE: usize = 1024;

/// A person at a terminal: reads lines from `input`, draws on `output`.
pub struct Human<R, W> {
    input: R,
    output: W,
    action_names: Vec<String>,
}

impl<R: BufRead, W: Write> Human<R, W> {
    /// A person who types on `input` and reads `output`.
    pub fn new(input: R, output: W, action_names: Vec<String>) -> Self {
        Human { input, output, action_names }
    }

    fn prompt(
        &mut self,
        state: &State,
        seat: usize,
        legal: &[bool],
        note: &str,
    ) -> std::io::Result<()> {
        let out = &mut self.output;
        // Clear the screen and go home, so the board is redrawn in place.
        write!(out, "\x1b[2J\x1b[H{}", board(state, seat))?;
        writeln!(out, "legal moves (type the key, then Enter; q quits):")?;
        for (a, key) in state.keys().iter().enumerate().filter(|(a, _)| legal[*a]) {
            writeln!(out, "  {key:<4} {}", self.action_names[a])?;
        }
        if !note.is_empty() {
            writeln!(out, "{note}")?;
        }
        write!(out, "move> ")?;
        out.flush()
    }
}

impl<R: BufRead, W: Write> Player for Human<R, W> {
    fn label(&self) -> String {
        "human".to_string()
    }

    fn act(
        &mut self,
        state: &State,
        seat: usize,
        legal: &[bool],
        _rng: &mut ChaCha8Rng,
    ) -> Result<Choice, ViewError> {
        let options: Vec<usize> = (0..legal.len()).filter(|&a| legal[a]).collect();
        if let [only] = options[..] {
            // Not this seat's turn (Hanabi's no-op): nothing to ask.
            return Ok(Choice { action: only, probs: None });
        }
        let io = |e: std::io::Error| ViewError::Input(e.to_string());
        let mut note = String::new();
        loop {
            self.prompt(state, seat, legal, &note).map_err(io)?;
            let mut line = String::new();
            let limit = MAX_INPUT_LINE as u64 + 1;
            if (&mut self.input).take(limit).read_line(&mut line).map_err(io)? == 0 {
                return Err(ViewError::Input("the input closed before the episode ended".into()));
            }
            if line.len() > MAX_INPUT_LINE && !line.ends_with('\n') {
                // Drop the rest of the line unread into memory.
                self.input.skip_until(b'\n').map_err(io)?;
                note = format!("that line was longer than {MAX_INPUT_LINE} bytes");
                continue;
            }
            let typed = line.trim();
            if typed == "q" {
                return Err(ViewError::Input("the player quit".into()));
            }
            match parse(state, &line) {
                Some(a) if legal[a] => return Ok(Choice { action: a, probs: None }),
                Some(a) => note = format!("`{typed}` ({}) is not legal now", self.action_names[a]),
                None => note = format!("`{}` is not a key of this game", typed.escape_debug()),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A fresh game of `env` (Hanabi's deck shuffled by seed 0).
    fn start(env: &str) -> State {
        State::start(env, &mut ChaCha8Rng::seed_from_u64(0)).unwrap()
    }

    #[test]
    fn keys_and_arrows_name_actions_and_hanabi_hides_your_own_cards() {
        let state = start("hanabi:3x3");
        assert_eq!(parse(&state, "p1\n"), Some(5));
        assert_eq!(parse(&state, "C R"), Some(10));
        assert_eq!(parse(&state, "n3"), Some(15));
        assert_eq!(parse(&state, "zz"), None);
        let view = board(&state, 0);
        assert!(view.contains("you     (seat 0): 1:##[??]"), "{view}");
        assert!(view.contains("partner (seat 1): 1:"), "{view}");
        let kitchen = start("overcooked");
        assert_eq!(parse(&kitchen, "\x1b[D\n"), Some(3), "the left arrow moves left");
        assert_eq!(parse(&kitchen, "e"), Some(5));
    }

    /// A game without keys of its own is typed by action index, and its board is its ASCII
    /// render: the defaults every family gets.
    #[test]
    fn a_game_without_keys_is_played_by_action_index() {
        let state = start("repeated:coordination");
        assert_eq!(
            (parse(&state, "0"), parse(&state, "1\n"), parse(&state, "2")),
            (Some(0), Some(1), None)
        );
        assert!(board(&state, 1).ends_with("you are agent 1\n"), "{}", board(&state, 1));
        let mut out = Vec::new();
        let mut human = Human::new(&b"1\n"[..], &mut out, state.action_names());
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(human.act(&state, 0, &state.legal(0), &mut rng).unwrap().action, 1);
        assert!(String::from_utf8(out).unwrap().contains("1    action 1"));
    }

    #[test]
    fn illegal_and_unknown_keys_are_refused_until_a_legal_one_comes() {
        let state = start("hanabi:3x3");
        let legal = state.legal(0);
        // With all 8 info tokens a discard is illegal.
        assert!(!legal[0] && legal[5]);
        let names = state.action_names();
        let mut out = Vec::new();
        let mut human = Human::new(&b"xyz\nd1\np1\n"[..], &mut out, names);
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let choice = human.act(&state, 0, &legal, &mut rng).unwrap();
        assert_eq!(choice.action, 5);
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains("`xyz` is not a key"), "{text}");
        assert!(text.contains("`d1` (discard 1) is not legal now"), "{text}");
    }

    /// Reads what it is given and counts the bytes, so a test sees how much was taken.
    struct Counted<'a> {
        inner: &'a [u8],
        read: usize,
    }

    impl std::io::Read for Counted<'_> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.fill_buf()?.len().min(buf.len());
            buf[..n].copy_from_slice(&self.inner[..n]);
            self.consume(n);
            Ok(n)
        }
    }

    impl BufRead for Counted<'_> {
        fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
            Ok(&self.inner[..self.inner.len().min(4096)])
        }
        fn consume(&mut self, n: usize) {
            self.inner = &self.inner[n..];
            self.read += n;
        }
    }

    #[test]
    fn an_overlong_input_line_is_skipped_without_being_kept() {
        let state = start("hanabi:3x3");
        let legal = state.legal(0);
        let names = state.action_names();
        let mut typed = vec![b'p'; 1_000_000];
        typed.extend_from_slice(b"\np1\n");
        let input = Counted { inner: &typed, read: 0 };
        let mut out = Vec::new();
        let mut human = Human::new(input, &mut out, names);
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        assert_eq!(human.act(&state, 0, &legal, &mut rng).unwrap().action, 5);
        assert_eq!(human.input.read, typed.len(), "the long line was read through, then p1");
        let text = String::from_utf8(out).unwrap();
        assert!(text.contains(&format!("longer than {MAX_INPUT_LINE} bytes")), "{text}");
        // The prompt shows only what was kept: no line of a million bytes reached it.
        assert!(text.len() < 100_000, "{} bytes of output", text.len());
    }
}
