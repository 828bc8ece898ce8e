//! One two-player Hanabi game with JaxMARL 0.2.0's rules, legal moves, rewards and observation.
//!
//! The state is a few hundred bytes of fixed arrays (cards are identities `colour · R + rank`,
//! knowledge is a bit mask over identities, hints are bit masks), so cloning is a copy and a step
//! allocates nothing. Observations are written straight into the caller's slice.

use std::fmt::Write as _;
use std::sync::Arc;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::rules::{Rules, MAX_COLORS, MAX_DECK, MAX_HAND, MAX_RANKS};
use crate::env::{EnvSpec, Game, StepOutcome, NUM_AGENTS};

/// A hand slot without a card (after the deck ran out).
const EMPTY: u8 = u8::MAX;

/// What the last move was, kept for the last-action section of the observation.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LastMove {
    /// Seat that moved.
    actor: u8,
    /// Its action id.
    action: u8,
    /// The card played or discarded, or `EMPTY`.
    card: u8,
    /// The move raised the fireworks.
    scored: bool,
    /// A play that won back an info token (by completing a colour).
    added_info: bool,
    /// Slots of the hinted hand that the hint touched (bit per slot).
    revealed: u8,
}

/// The full state of one game.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct State {
    /// The deck in dealing order.
    deck: [u8; MAX_DECK],
    /// Cards dealt so far (hands included).
    dealt: u8,
    /// Each player's hand, oldest card first; `EMPTY` once the deck is out.
    hands: [[u8; MAX_HAND]; NUM_AGENTS],
    /// Identities each slot may still be, given the hints (bit per identity; 0 for an empty slot).
    knowledge: [[u64; MAX_HAND]; NUM_AGENTS],
    /// Colours hinted for each slot (bit per colour).
    colors_revealed: [[u16; MAX_HAND]; NUM_AGENTS],
    /// Ranks hinted for each slot (bit per rank).
    ranks_revealed: [[u16; MAX_HAND]; NUM_AGENTS],
    /// Cards played per colour.
    fireworks: [u8; MAX_COLORS],
    /// Cards in the discard pile per identity (failed plays included).
    discarded: [u8; 64],
    /// Info tokens left.
    info_tokens: u8,
    /// Lives left.
    life_tokens: u8,
    /// Seat to move.
    current: u8,
    /// Turns taken since (and including the one when) the deck ran out.
    last_round: u8,
    /// Turns played.
    turn: u32,
    /// Sum of rewards so far.
    score: i32,
    /// The move that led here (meaningless while `turn == 0`).
    last: LastMove,
}

/// A two-player Hanabi game of some [`Rules`].
#[derive(Clone, Debug)]
pub struct Hanabi {
    rules: Arc<Rules>,
    /// Mask of every identity: the knowledge of a fresh card.
    all_identities: u64,
    /// Per colour, the identities of that colour.
    color_masks: [u64; MAX_COLORS],
    /// Per rank, the identities of that rank.
    rank_masks: [u64; MAX_RANKS],
    /// The deck before shuffling (every copy of every identity).
    sorted_deck: [u8; MAX_DECK],
    state: State,
}

impl Hanabi {
    /// A game of `rules`, dealt from the unshuffled deck until the first reset.
    pub fn new(rules: Rules) -> Hanabi {
        let identities = rules.identities();
        let all_identities = if identities == 64 { u64::MAX } else { (1u64 << identities) - 1 };
        let mut color_masks = [0u64; MAX_COLORS];
        let mut rank_masks = [0u64; MAX_RANKS];
        for id in 0..identities {
            color_masks[id / rules.ranks] |= 1 << id;
            rank_masks[id % rules.ranks] |= 1 << id;
        }
        let mut sorted_deck = [0u8; MAX_DECK];
        let mut n = 0;
        for (id, &copies) in rules.copies.iter().enumerate() {
            for _ in 0..copies {
                sorted_deck[n] = id as u8;
                n += 1;
            }
        }
        let mut game = Hanabi {
            rules: Arc::new(rules),
            all_identities,
            color_masks,
            rank_masks,
            sorted_deck,
            state: State {
                deck: [0; MAX_DECK],
                dealt: 0,
                hands: [[EMPTY; MAX_HAND]; NUM_AGENTS],
                knowledge: [[0; MAX_HAND]; NUM_AGENTS],
                colors_revealed: [[0; MAX_HAND]; NUM_AGENTS],
                ranks_revealed: [[0; MAX_HAND]; NUM_AGENTS],
                fireworks: [0; MAX_COLORS],
                discarded: [0; 64],
                info_tokens: 0,
                life_tokens: 0,
                current: 0,
                last_round: 0,
                turn: 0,
                score: 0,
                last: LastMove::default(),
            },
        };
        game.deal(&sorted_deck);
        game
    }

    /// The rules this game plays.
    pub fn rules(&self) -> &Rules {
        &self.rules
    }

    /// Check that `deck` (first dealt first) is a shuffle of this variant's deck, then deal it:
    /// JaxMARL's `reset_from_deck`. The error says which entry is wrong.
    pub fn reset_from_deck(&mut self, deck: &[[i64; 2]]) -> Result<(), String> {
        let rules = &self.rules;
        if deck.len() != rules.deck_size {
            return Err(format!(
                "has {} cards; this variant's deck has {}",
                deck.len(),
                rules.deck_size
            ));
        }
        let mut ids = [0u8; MAX_DECK];
        let mut seen = [0u8; 64];
        for (i, &[color, rank]) in deck.iter().enumerate() {
            if !(0..rules.colors as i64).contains(&color)
                || !(0..rules.ranks as i64).contains(&rank)
            {
                return Err(format!(
                    "[{i}] = [{color}, {rank}] is not a card (colour in 0..{}, rank in 0..{})",
                    rules.colors, rules.ranks
                ));
            }
            let id = color as usize * rules.ranks + rank as usize;
            seen[id] += 1;
            if seen[id] > rules.copies[id] {
                return Err(format!(
                    "[{i}]: more than {} copies of card [{color}, {rank}]",
                    rules.copies[id]
                ));
            }
            ids[i] = id as u8;
        }
        self.deal(&ids);
        Ok(())
    }

    /// Start a game from `deck` (identities, first dealt first).
    fn deal(&mut self, deck: &[u8; MAX_DECK]) {
        let h = self.rules.hand_size;
        let s = &mut self.state;
        s.deck = *deck;
        for (p, hand) in s.hands.iter_mut().enumerate() {
            *hand = [EMPTY; MAX_HAND];
            hand[..h].copy_from_slice(&deck[p * h..(p + 1) * h]);
        }
        s.dealt = (NUM_AGENTS * h) as u8;
        s.knowledge = [[0; MAX_HAND]; NUM_AGENTS];
        for knowledge in &mut s.knowledge {
            knowledge[..h].fill(self.all_identities);
        }
        s.colors_revealed = [[0; MAX_HAND]; NUM_AGENTS];
        s.ranks_revealed = [[0; MAX_HAND]; NUM_AGENTS];
        s.fireworks = [0; MAX_COLORS];
        s.discarded = [0; 64];
        s.info_tokens = self.rules.max_info_tokens as u8;
        s.life_tokens = self.rules.max_life_tokens as u8;
        s.current = 0;
        s.last_round = 0;
        s.turn = 0;
        s.score = 0;
        s.last = LastMove::default();
    }

    fn color_of(&self, card: u8) -> usize {
        card as usize / self.rules.ranks
    }

    fn rank_of(&self, card: u8) -> usize {
        card as usize % self.rules.ranks
    }

    fn fireworks_total(&self) -> i32 {
        self.state.fireworks.iter().map(|&f| f as i32).sum()
    }

    /// Discard (`play == false`) or play the card in `slot` of the current player, then draw.
    fn play_or_discard(&mut self, action: usize, slot: usize, play: bool) {
        let (h, ranks) = (self.rules.hand_size, self.rules.ranks);
        let max_info = self.rules.max_info_tokens as u8;
        let actor = self.state.current as usize;
        let card = self.state.hands[actor][slot];
        if card == EMPTY {
            return; // never legal; a pass rather than a panic
        }
        let (color, rank) = (self.color_of(card), self.rank_of(card));
        let s = &mut self.state;
        if !play && s.info_tokens < max_info {
            s.info_tokens += 1;
        }
        let fits = rank == s.fireworks[color] as usize;
        let mut added_info = false;
        if play && fits {
            s.fireworks[color] += 1;
            if rank + 1 == ranks && s.info_tokens < max_info {
                s.info_tokens += 1;
                added_info = true;
            }
        } else {
            s.discarded[card as usize] += 1;
            if play {
                s.life_tokens = s.life_tokens.saturating_sub(1);
            }
        }
        // The played card leaves its slot; the others slide down and the new card goes last.
        let new_card = if (s.dealt as usize) < self.rules.deck_size {
            s.dealt += 1;
            s.deck[s.dealt as usize - 1]
        } else {
            EMPTY
        };
        s.hands[actor].copy_within(slot + 1..h, slot);
        s.hands[actor][h - 1] = new_card;
        s.knowledge[actor].copy_within(slot + 1..h, slot);
        s.knowledge[actor][h - 1] = if new_card == EMPTY { 0 } else { self.all_identities };
        s.colors_revealed[actor].copy_within(slot + 1..h, slot);
        s.colors_revealed[actor][h - 1] = 0;
        s.ranks_revealed[actor].copy_within(slot + 1..h, slot);
        s.ranks_revealed[actor][h - 1] = 0;
        s.last = LastMove {
            actor: actor as u8,
            action: action as u8,
            card,
            scored: play && fits,
            added_info,
            revealed: 0,
        };
    }

    /// Hint colour or rank `value` to the other player: `mask` holds the identities that match.
    fn hint(&mut self, action: usize, mask: u64, is_color: bool, value: usize) {
        let h = self.rules.hand_size;
        let actor = self.state.current as usize;
        let target = (actor + 1) % NUM_AGENTS;
        let s = &mut self.state;
        let mut revealed = 0u8;
        for slot in 0..h {
            let card = s.hands[target][slot];
            let matches = card != EMPTY && mask & (1 << card) != 0;
            if matches {
                s.knowledge[target][slot] &= mask;
                revealed |= 1 << slot;
                if is_color {
                    s.colors_revealed[target][slot] |= 1 << value;
                } else {
                    s.ranks_revealed[target][slot] |= 1 << value;
                }
            } else {
                s.knowledge[target][slot] &= !mask;
            }
        }
        s.info_tokens = s.info_tokens.saturating_sub(1);
        s.last = LastMove {
            actor: actor as u8,
            action: action as u8,
            card: EMPTY,
            scored: false,
            added_info: false,
            revealed,
        };
    }

    /// Remaining copies of each identity: not discarded and not on the fireworks.
    fn unseen_counts(&self, counts: &mut [u8; 64]) {
        let s = &self.state;
        let ranks = self.rules.ranks;
        for (id, (count, &copies)) in counts.iter_mut().zip(&self.rules.copies).enumerate() {
            let on_board = (s.fireworks[id / ranks] as usize > id % ranks) as u8;
            *count = copies - s.discarded[id] - on_board;
        }
    }

    fn write_last_action(&self, agent: usize, out: &mut [f32]) {
        let rules = &self.rules;
        let h = rules.hand_size;
        let last = self.state.last;
        let action = last.action as usize;
        let relative = |seat: usize| (seat + NUM_AGENTS - agent) % NUM_AGENTS;
        let (actor_out, rest) = out.split_at_mut(NUM_AGENTS);
        let (move_type, rest) = rest.split_at_mut(4);
        let (target_out, rest) = rest.split_at_mut(NUM_AGENTS);
        let (color_out, rest) = rest.split_at_mut(rules.colors);
        let (rank_out, rest) = rest.split_at_mut(rules.ranks);
        let (revealed_out, rest) = rest.split_at_mut(h);
        let (position_out, rest) = rest.split_at_mut(h);
        let (card_out, rest) = rest.split_at_mut(rules.identities());
        actor_out[relative(last.actor as usize)] = 1.0;
        // JaxMARL orders move types play, discard, colour hint, rank hint.
        if action >= rules.color_hint_start() {
            target_out[relative((last.actor as usize + 1) % NUM_AGENTS)] = 1.0;
            if action < rules.rank_hint_start() {
                move_type[2] = 1.0;
                color_out[action - rules.color_hint_start()] = 1.0;
            } else {
                move_type[3] = 1.0;
                rank_out[action - rules.rank_hint_start()] = 1.0;
            }
            for (slot, v) in revealed_out.iter_mut().enumerate() {
                if last.revealed & (1 << slot) != 0 {
                    *v = 1.0;
                }
            }
        } else {
            move_type[if action >= rules.play_start() { 0 } else { 1 }] = 1.0;
            position_out[action % h] = 1.0;
            card_out[last.card as usize] = 1.0;
        }
        rest[0] = last.scored as u8 as f32;
        rest[1] = last.added_info as u8 as f32;
    }

    fn write_belief(&self, agent: usize, out: &mut [f32]) {
        let rules = &self.rules;
        let (h, colors, ranks, identities) =
            (rules.hand_size, rules.colors, rules.ranks, rules.identities());
        let mut counts = [0u8; 64];
        self.unseen_counts(&mut counts);
        let counts = &counts[..identities];
        // Most slots know nothing yet: their row is the same normalised count, computed once.
        // XLA turns JaxMARL's division by the row sum into a product with its reciprocal;
        // doing the same keeps the last bit identical.
        let mut fresh = [0.0f32; 64];
        let fresh_reciprocal = 1.0 / counts.iter().map(|&n| n as u32).sum::<u32>() as f32;
        for (value, &n) in fresh.iter_mut().zip(counts) {
            *value = n as f32 * fresh_reciprocal;
        }
        let per_card = identities + colors + ranks;
        for rel in 0..NUM_AGENTS {
            let player = (agent + rel) % NUM_AGENTS;
            for slot in 0..h {
                let row = &mut out[(rel * h + slot) * per_card..(rel * h + slot + 1) * per_card];
                let knowledge = self.state.knowledge[player][slot];
                if knowledge == self.all_identities {
                    row[..identities].copy_from_slice(&fresh[..identities]);
                } else if knowledge != 0 {
                    let total: u32 = bits(knowledge).map(|id| counts[id] as u32).sum();
                    let reciprocal = 1.0 / total as f32;
                    for id in bits(knowledge) {
                        row[id] = counts[id] as f32 * reciprocal;
                    }
                }
                for c in bits(self.state.colors_revealed[player][slot] as u64) {
                    row[identities + c] = 1.0;
                }
                for r in bits(self.state.ranks_revealed[player][slot] as u64) {
                    row[identities + colors + r] = 1.0;
                }
            }
        }
    }

    fn hand_label(&self, player: usize) -> String {
        let s = &self.state;
        let mut line = String::new();
        for slot in 0..self.rules.hand_size {
            let card = s.hands[player][slot];
            let label = if card == EMPTY { "--".to_string() } else { self.rules.card_label(card) };
            let color: String = bits(s.colors_revealed[player][slot] as u64)
                .map(|c| super::rules::COLOR_LABELS[c])
                .collect();
            let rank: String = bits(s.ranks_revealed[player][slot] as u64)
                .map(|r| (b'1' + r as u8) as char)
                .collect();
            let hint = format!(
                "{}{}",
                if color.is_empty() { "?" } else { &color },
                if rank.is_empty() { "?" } else { &rank }
            );
            let _ = write!(line, " {label}[{hint}]");
        }
        line
    }
}

mod view;

/// Indices of the set bits of `mask`, lowest first.
fn bits(mut mask: u64) -> impl Iterator<Item = usize> {
    std::iter::from_fn(move || {
        (mask != 0).then(|| {
            let i = mask.trailing_zeros() as usize;
            mask &= mask - 1;
            i
        })
    })
}

/// What changes in a [`Hanabi`] game during play (the rules are static); fixed arrays longer
/// than serde's 32 are lists.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HanabiState {
    deck: Vec<u8>,
    dealt: u8,
    hands: [[u8; MAX_HAND]; NUM_AGENTS],
    knowledge: [[u64; MAX_HAND]; NUM_AGENTS],
    colors_revealed: [[u16; MAX_HAND]; NUM_AGENTS],
    ranks_revealed: [[u16; MAX_HAND]; NUM_AGENTS],
    fireworks: [u8; MAX_COLORS],
    discarded: Vec<u8>,
    info_tokens: u8,
    life_tokens: u8,
    current: u8,
    last_round: u8,
    turn: u32,
    score: i32,
    last: LastMove,
}

impl Game for Hanabi {
    type State = HanabiState;

    fn state(&self) -> HanabiState {
        let s = &self.state;
        HanabiState {
            deck: s.deck.to_vec(),
            dealt: s.dealt,
            hands: s.hands,
            knowledge: s.knowledge,
            colors_revealed: s.colors_revealed,
            ranks_revealed: s.ranks_revealed,
            fireworks: s.fireworks,
            discarded: s.discarded.to_vec(),
            info_tokens: s.info_tokens,
            life_tokens: s.life_tokens,
            current: s.current,
            last_round: s.last_round,
            turn: s.turn,
            score: s.score,
            last: s.last,
        }
    }

    fn set_state(&mut self, s: HanabiState) -> Result<(), String> {
        let (deck_len, discarded_len) = (s.deck.len(), s.discarded.len());
        let (Ok(deck), Ok(discarded)) = (s.deck.try_into(), s.discarded.try_into()) else {
            return Err(format!(
                "a Hanabi state has a deck of {MAX_DECK} and 64 discard counts, not \
                 {deck_len} and {discarded_len}"
            ));
        };
        if s.current as usize >= NUM_AGENTS || s.dealt as usize > self.rules.deck_size {
            return Err("a Hanabi state has an out-of-range seat or deal count".into());
        }
        self.state = State {
            deck,
            dealt: s.dealt,
            hands: s.hands,
            knowledge: s.knowledge,
            colors_revealed: s.colors_revealed,
            ranks_revealed: s.ranks_revealed,
            fireworks: s.fireworks,
            discarded,
            info_tokens: s.info_tokens,
            life_tokens: s.life_tokens,
            current: s.current,
            last_round: s.last_round,
            turn: s.turn,
            score: s.score,
            last: s.last,
        };
        Ok(())
    }

    fn spec(&self) -> &EnvSpec {
        &self.rules.spec
    }

    fn reset(&mut self, rng: &mut ChaCha8Rng) {
        let n = self.rules.deck_size;
        let mut deck = self.sorted_deck;
        for i in (1..n).rev() {
            let j = rng.random_range(0..=i);
            deck.swap(i, j);
        }
        self.deal(&deck);
    }

    /// Only the current player's action matters (the other's is the no-op). `Vectorized` and
    /// replay only send legal actions; an illegal one does no harm (the no-op, an out-of-range
    /// action or an empty slot pass, and tokens never go below zero).
    fn step(&mut self, actions: [usize; NUM_AGENTS], _rng: &mut ChaCha8Rng) -> StepOutcome {
        // Copied out so that the moves below may borrow `self` mutably (no `Arc` traffic).
        let (h, identities, deck_size) =
            (self.rules.hand_size, self.rules.identities(), self.rules.deck_size);
        let (rank_hints, noop) = (self.rules.rank_hint_start(), self.rules.noop());
        let action = actions[self.state.current as usize];
        let before = self.fireworks_total();
        if action < h {
            self.play_or_discard(action, action, false);
        } else if action < 2 * h {
            self.play_or_discard(action, action - h, true);
        } else if action < rank_hints {
            let color = action - 2 * h;
            self.hint(action, self.color_masks[color], true, color);
        } else if action < noop {
            let rank = action - rank_hints;
            self.hint(action, self.rank_masks[rank], false, rank);
        }
        let after = self.fireworks_total();
        let s = &mut self.state;
        let out_of_lives = s.life_tokens == 0;
        let won = after as usize == identities;
        if s.dealt as usize >= deck_size {
            s.last_round += 1;
        }
        let last_round_over = s.last_round as usize == NUM_AGENTS + 1;
        // Losing the last life takes back every point scored (JaxMARL's bomb-0 scoring).
        let reward = if out_of_lives { -after } else { after - before };
        s.score += reward;
        s.current = ((s.current as usize + 1) % NUM_AGENTS) as u8;
        s.turn += 1;
        StepOutcome {
            reward: [reward as f32; NUM_AGENTS],
            shaped_reward: [0.0; NUM_AGENTS],
            done: out_of_lives || won || last_round_over,
            marked: false,
        }
    }

    fn write_obs(&self, agent: usize, out: &mut [f32]) {
        let rules = &*self.rules;
        let layout = rules.layout;
        let (h, identities) = (rules.hand_size, rules.identities());
        let s = &self.state;
        out.fill(0.0);
        let other = (agent + 1) % NUM_AGENTS;
        for slot in 0..h {
            let card = s.hands[other][slot];
            if card != EMPTY {
                out[layout.hands + slot * identities + card as usize] = 1.0;
            }
        }
        let missing = layout.hands + h * identities;
        for rel in 0..NUM_AGENTS {
            let player = (agent + rel) % NUM_AGENTS;
            out[missing + rel] = s.hands[player][..h].contains(&EMPTY) as u8 as f32;
        }
        let remaining = rules.deck_size - s.dealt as usize;
        out[layout.board..layout.board + remaining].fill(1.0);
        let fireworks = layout.board + rules.deck_size - NUM_AGENTS * h;
        for color in 0..rules.colors {
            let played = s.fireworks[color] as usize;
            if played > 0 {
                out[fireworks + color * rules.ranks + played - 1] = 1.0;
            }
        }
        let info = fireworks + identities;
        out[info..info + s.info_tokens as usize].fill(1.0);
        let lives = info + rules.max_info_tokens;
        out[lives..lives + s.life_tokens as usize].fill(1.0);
        let mut at = layout.discards;
        for id in 0..identities {
            let copies = rules.copies[id] as usize;
            out[at..at + s.discarded[id] as usize].fill(1.0);
            at += copies;
        }
        if s.turn > 0 {
            self.write_last_action(agent, &mut out[layout.last_action..layout.belief]);
        }
        self.write_belief(agent, &mut out[layout.belief..layout.len]);
    }

    fn write_legal(&self, agent: usize, out: &mut [bool]) {
        let rules = &*self.rules;
        let h = rules.hand_size;
        let s = &self.state;
        out.fill(false);
        if agent != s.current as usize {
            out[rules.noop()] = true;
            return;
        }
        let can_discard = (s.info_tokens as usize) < rules.max_info_tokens;
        for slot in 0..h {
            let holding = s.hands[agent][slot] != EMPTY;
            out[slot] = holding && can_discard;
            out[h + slot] = holding;
        }
        if s.info_tokens > 0 {
            let other = (agent + 1) % NUM_AGENTS;
            for &card in &s.hands[other][..h] {
                if card != EMPTY {
                    out[rules.color_hint_start() + self.color_of(card)] = true;
                    out[rules.rank_hint_start() + self.rank_of(card)] = true;
                }
            }
        }
    }

    fn render(&self) -> String {
        let rules = &self.rules;
        let s = &self.state;
        let mut text = String::new();
        let _ = writeln!(
            text,
            "{}  turn {}  score {}  info {}/{}  lives {}/{}  deck {}",
            rules.spec.name,
            s.turn,
            s.score,
            s.info_tokens,
            rules.max_info_tokens,
            s.life_tokens,
            rules.max_life_tokens,
            rules.deck_size - s.dealt as usize
        );
        let fireworks: Vec<String> = (0..rules.colors)
            .map(|c| format!("{}{}", super::rules::COLOR_LABELS[c], s.fireworks[c]))
            .collect();
        let _ = writeln!(text, "fireworks: {}", fireworks.join(" "));
        let mut discards = String::new();
        for id in 0..rules.identities() {
            for _ in 0..s.discarded[id] {
                let _ = write!(discards, " {}", rules.card_label(id as u8));
            }
        }
        let _ =
            writeln!(text, "discards:{}", if discards.is_empty() { " none" } else { &discards });
        if s.turn > 0 {
            let _ = writeln!(text, "last move: {}", self.describe_last_move());
        }
        for player in 0..NUM_AGENTS {
            let marker = if player == s.current as usize { " <- to move" } else { "" };
            let _ = writeln!(text, "player {player}:{}{marker}", self.hand_label(player));
        }
        text.pop();
        text
    }
}

#[cfg(test)]
mod tests;
