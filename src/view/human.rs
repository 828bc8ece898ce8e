//! A person in a seat, in the terminal: the board is redrawn before each of their moves, the
//! legal moves are listed with their keys (letters, or arrow keys, then Enter), and a key
//! that names no legal move is refused with a note. In Hanabi they see their own hand only
//! through the hints it received, as the rules say.

use std::fmt::Write as _;
use std::io::{BufRead, Read as _, Write};

use rand_chacha::ChaCha8Rng;

use super::agent::{Choice, Player};
use super::live::State;
use super::ViewError;
use crate::env::hanabi::Hanabi;

/// Hanabi's colour letters, in its colour order (the env's `COLOR_LABELS`).
const COLOR_LABELS: [char; 6] = ['R', 'Y', 'G', 'W', 'B', 'M'];

/// The key of every action of `state`'s game, by action index.
pub fn keys(state: &State) -> Vec<String> {
    match state {
        // turn left, turn right, forward, zap, stay
        State::Storm(_) => ["a", "d", "w", "e", "s"].map(String::from).to_vec(),
        // up, down, right, left, stay, interact
        State::Overcooked(_) => ["w", "s", "d", "a", "x", "e"].map(String::from).to_vec(),
        State::Hanabi(game) => {
            let r = game.rules();
            let mut k: Vec<String> = (1..=r.hand_size).map(|s| format!("d{s}")).collect();
            k.extend((1..=r.hand_size).map(|s| format!("p{s}")));
            k.extend(
                COLOR_LABELS[..r.colors].iter().map(|c| format!("c{}", c.to_ascii_lowercase())),
            );
            k.extend((1..=r.ranks).map(|n| format!("n{n}")));
            k.push("-".to_string());
            k
        }
    }
}

/// The action a typed line names: a key of [`keys`] or an arrow key (up, down, right, left
/// stand for `w`, `s`, `d`, `a`).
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
    keys(state).iter().position(|k| *k == key)
}

/// Hanabi as seat `seat` may see it: the partner's cards, and its own only through hints.
fn hanabi_view(game: &Hanabi, seat: usize) -> String {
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

/// What a person in `seat` sees of `state`.
pub fn board(state: &State, seat: usize) -> String {
    match state {
        State::Hanabi(game) => hanabi_view(game, seat),
        _ => format!("{}\nyou are agent {seat}\n", state.ascii()),
    }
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
        for (a, key) in keys(state).iter().enumerate().filter(|(a, _)| legal[*a]) {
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
    use crate::env::hanabi::Rules;

    #[test]
    fn keys_and_arrows_name_actions_and_hanabi_hides_your_own_cards() {
        let game = Hanabi::new(Rules::from_variant("3x3", &Default::default()).unwrap());
        let state = State::Hanabi(Box::new(game));
        assert_eq!(parse(&state, "p1\n"), Some(5));
        assert_eq!(parse(&state, "C R"), Some(10));
        assert_eq!(parse(&state, "n3"), Some(15));
        assert_eq!(parse(&state, "zz"), None);
        let view = board(&state, 0);
        assert!(view.contains("you     (seat 0): 1:##[??]"), "{view}");
        assert!(view.contains("partner (seat 1): 1:R3[??] 2:Y1[??]"), "{view}");
        let layout = crate::env::overcooked::by_name("").unwrap();
        let kitchen = State::Overcooked(crate::env::overcooked::Overcooked::new(layout, [0, 0]));
        assert_eq!(parse(&kitchen, "\x1b[D\n"), Some(3), "the left arrow moves left");
        assert_eq!(parse(&kitchen, "e"), Some(5));
    }

    #[test]
    fn illegal_and_unknown_keys_are_refused_until_a_legal_one_comes() {
        let game = Hanabi::new(Rules::from_variant("3x3", &Default::default()).unwrap());
        let state = State::Hanabi(Box::new(game));
        let legal = state.legal(0);
        // With all 8 info tokens a discard is illegal.
        assert!(!legal[0] && legal[5]);
        let names = crate::view::action_names(&state);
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
        let game = Hanabi::new(Rules::from_variant("3x3", &Default::default()).unwrap());
        let state = State::Hanabi(Box::new(game));
        let legal = state.legal(0);
        let names = crate::view::action_names(&state);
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
