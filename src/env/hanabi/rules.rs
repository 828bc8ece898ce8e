//! The parameters of a Hanabi variant (colours, ranks, copies per rank, hand size, tokens) and
//! everything derived from them once: deck size, the action layout and the observation layout,
//! all in JaxMARL 0.2.0's order.

use super::super::{EnvError, EnvOptions, EnvSpec, NUM_AGENTS};

/// Most colours a variant may have (JaxMARL's default labels stop at six).
pub const MAX_COLORS: usize = 6;
/// Most ranks a variant may have (card identities must fit a 64-bit knowledge mask).
pub const MAX_RANKS: usize = 9;
/// Most cards in a hand.
pub const MAX_HAND: usize = 8;
/// Most cards in a deck.
pub const MAX_DECK: usize = 128;
/// Colour labels, as JaxMARL renders them.
pub const COLOR_LABELS: [char; MAX_COLORS] = ['R', 'Y', 'G', 'W', 'B', 'M'];

/// One Hanabi variant: its parameters and the layouts derived from them.
#[derive(Clone, Debug, PartialEq)]
pub struct Rules {
    /// The registry entry.
    pub spec: EnvSpec,
    /// Number of colours `C`.
    pub colors: usize,
    /// Number of ranks `R`.
    pub ranks: usize,
    /// Copies of each card of rank `r` (0-based), per colour.
    pub cards_of_rank: Vec<usize>,
    /// Cards per hand `H`.
    pub hand_size: usize,
    /// Information tokens at the start (and the most one can hold).
    pub max_info_tokens: usize,
    /// Lives at the start.
    pub max_life_tokens: usize,
    /// Total cards in the deck.
    pub deck_size: usize,
    /// Copies of each card identity `colour · R + rank`.
    pub copies: Vec<u8>,
    /// Start of each observation section (see [`ObsLayout`]).
    pub layout: ObsLayout,
}

/// Where each section of JaxMARL's observation starts, and the total length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObsLayout {
    /// The other player's hand, one-hot per slot (`H·C·R`), then one missing-card flag per player.
    pub hands: usize,
    /// Deck thermometer (`deck − 2H` values), fireworks one-hot per colour, info and life thermometers.
    pub board: usize,
    /// Discard thermometers: per colour, per rank, one value per copy.
    pub discards: usize,
    /// Last action: actor, move type, target, colour, rank, revealed slots, slot, card, scored, info.
    pub last_action: usize,
    /// V0 belief: per player (self first), per slot, `C·R` probabilities then the colour and rank hints.
    pub belief: usize,
    /// Total length.
    pub len: usize,
}

impl Rules {
    /// Validate the parameters and derive the layouts; `name` is the registry name.
    pub fn new(
        name: &str,
        colors: usize,
        ranks: usize,
        cards_of_rank: Vec<usize>,
        hand_size: usize,
        max_info_tokens: usize,
        max_life_tokens: usize,
    ) -> Result<Rules, EnvError> {
        let bad = |key: &str, reason: String| EnvError::BadOption {
            env: name.to_string(),
            key: key.to_string(),
            reason,
        };
        if !(1..=MAX_COLORS).contains(&colors) {
            return Err(bad("colors", format!("{colors} is not in 1..={MAX_COLORS}")));
        }
        if !(1..=MAX_RANKS).contains(&ranks) {
            return Err(bad("ranks", format!("{ranks} is not in 1..={MAX_RANKS}")));
        }
        if cards_of_rank.len() != ranks {
            return Err(bad(
                "ranks",
                format!("{} card counts for {ranks} ranks", cards_of_rank.len()),
            ));
        }
        for (r, &n) in cards_of_rank.iter().enumerate() {
            if !(1..=9).contains(&n) {
                return Err(bad(
                    &format!("cards_of_rank_{}", r + 1),
                    format!("{n} is not in 1..=9"),
                ));
            }
        }
        if !(1..=MAX_HAND).contains(&hand_size) {
            return Err(bad("hand_size", format!("{hand_size} is not in 1..={MAX_HAND}")));
        }
        if !(1..=64).contains(&max_info_tokens) {
            return Err(bad("info_tokens", format!("{max_info_tokens} is not in 1..=64")));
        }
        if !(1..=64).contains(&max_life_tokens) {
            return Err(bad("life_tokens", format!("{max_life_tokens} is not in 1..=64")));
        }
        let deck_size = colors * cards_of_rank.iter().sum::<usize>();
        if deck_size > MAX_DECK || deck_size <= NUM_AGENTS * hand_size {
            return Err(bad(
                "cards_of_rank",
                format!(
                    "the deck has {deck_size} cards; it needs more than the {} dealt and at most {MAX_DECK}",
                    NUM_AGENTS * hand_size
                ),
            ));
        }
        let copies = (0..colors * ranks).map(|id| cards_of_rank[id % ranks] as u8).collect();
        let identities = colors * ranks;
        let hands = 0;
        let board = hands + (NUM_AGENTS - 1) * hand_size * identities + NUM_AGENTS;
        let discards = board
            + (deck_size - NUM_AGENTS * hand_size)
            + identities
            + max_info_tokens
            + max_life_tokens;
        let last_action = discards + colors * cards_of_rank.iter().sum::<usize>();
        let belief = last_action
            + NUM_AGENTS
            + 4
            + NUM_AGENTS
            + colors
            + ranks
            + 2 * hand_size
            + identities
            + 2;
        let len = belief + NUM_AGENTS * hand_size * (identities + colors + ranks);
        let layout = ObsLayout { hands, board, discards, last_action, belief, len };
        let num_actions = 2 * hand_size + (NUM_AGENTS - 1) * (colors + ranks) + 1;
        let spec = EnvSpec {
            name: name.to_string(),
            obs_dim: len,
            num_actions,
            episode_len: max_episode_len(deck_size, hand_size, max_info_tokens, colors),
            default_shaped_reward_factor: 0.0,
        };
        Ok(Rules {
            spec,
            colors,
            ranks,
            cards_of_rank,
            hand_size,
            max_info_tokens,
            max_life_tokens,
            deck_size,
            copies,
            layout,
        })
    }

    /// A registered variant (`3x3`, `4x4`, `5x5`, or any `CxR`; `""` is `5x5`) with the HLE
    /// card counts, 5 cards per hand, 8 info tokens and 3 lives, then `options` applied.
    pub fn from_variant(variant: &str, options: &EnvOptions) -> Result<Rules, EnvError> {
        let variant = if variant.is_empty() { "5x5" } else { variant };
        let name = format!("hanabi:{variant}");
        let unknown = || {
            let known: Vec<String> = super::variants().into_iter().map(|s| s.name).collect();
            EnvError::unknown(&name, &known)
        };
        let (c, r) = variant.split_once('x').ok_or_else(unknown)?;
        let mut colors: usize = c.parse().map_err(|_| unknown())?;
        let mut ranks: usize = r.parse().map_err(|_| unknown())?;
        let mut hand_size = 5;
        let mut info = 8;
        let mut lives = 3;
        let whole = |key: &str, value: f64| -> Result<usize, EnvError> {
            if value.fract() == 0.0 && (0.0..=1e6).contains(&value) {
                Ok(value as usize)
            } else {
                Err(EnvError::BadOption {
                    env: name.clone(),
                    key: key.to_string(),
                    reason: format!("{value} is not a whole number"),
                })
            }
        };
        for (key, &value) in options {
            match key.as_str() {
                "colors" => colors = whole(key, value)?,
                "ranks" => ranks = whole(key, value)?,
                "hand_size" => hand_size = whole(key, value)?,
                "info_tokens" => info = whole(key, value)?,
                "life_tokens" => lives = whole(key, value)?,
                _ if key.starts_with("cards_of_rank_") => {}
                _ => {
                    return Err(EnvError::BadOption {
                        env: name.clone(),
                        key: key.clone(),
                        reason:
                            "known options: colors, ranks, hand_size, info_tokens, life_tokens, \
                                 cards_of_rank_N (N = 1..=ranks)"
                                .to_string(),
                    })
                }
            }
        }
        // Checked before the card counts are built from it: a variant such as `1x100000000000`
        // (from a replay script or a study file) would otherwise allocate them.
        if !(1..=MAX_RANKS).contains(&ranks) {
            return Err(EnvError::BadOption {
                env: name.clone(),
                key: "ranks".to_string(),
                reason: format!("{ranks} is not in 1..={MAX_RANKS}"),
            });
        }
        let mut cards = hle_cards_of_rank(ranks);
        for (key, &value) in options {
            if let Some(rank) = key.strip_prefix("cards_of_rank_") {
                let index =
                    rank.parse::<usize>().ok().filter(|&n| (1..=ranks).contains(&n)).ok_or_else(
                        || EnvError::BadOption {
                            env: name.clone(),
                            key: key.clone(),
                            reason: format!("the rank must be in 1..={ranks}"),
                        },
                    )?;
                cards[index - 1] = whole(key, value)?;
            }
        }
        Rules::new(&name, colors, ranks, cards, hand_size, info, lives)
    }

    /// Number of card identities `C·R`.
    pub fn identities(&self) -> usize {
        self.colors * self.ranks
    }

    /// First play action (discards come first).
    pub fn play_start(&self) -> usize {
        self.hand_size
    }

    /// First colour-hint action.
    pub fn color_hint_start(&self) -> usize {
        2 * self.hand_size
    }

    /// First rank-hint action.
    pub fn rank_hint_start(&self) -> usize {
        2 * self.hand_size + self.colors
    }

    /// The no-op, the last action.
    pub fn noop(&self) -> usize {
        self.spec.num_actions - 1
    }

    /// Label of a card identity, e.g. `R1`.
    pub fn card_label(&self, id: u8) -> String {
        let id = id as usize;
        format!("{}{}", COLOR_LABELS[id / self.ranks], id % self.ranks + 1)
    }
}

/// The Hanabi Learning Environment's counts: three of the lowest rank, one of the highest, two of
/// the others.
pub fn hle_cards_of_rank(ranks: usize) -> Vec<usize> {
    (0..ranks)
        .map(|r| {
            if r == 0 {
                3
            } else if r + 1 == ranks {
                1
            } else {
                2
            }
        })
        .collect()
}

/// An upper bound on the turns of a game: every draw but the last may be a discard that buys one
/// hint, the starting tokens and one per completed colour buy more, and after the last draw each
/// player has one more turn.
fn max_episode_len(deck_size: usize, hand_size: usize, info: usize, colors: usize) -> usize {
    let draws = deck_size - NUM_AGENTS * hand_size;
    let hints = info + (draws - 1) + colors;
    draws + hints + NUM_AGENTS
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_match_jaxmarl() {
        for (variant, obs, actions, deck) in
            [("3x3", 278, 17, 18), ("4x4", 447, 19, 32), ("5x5", 658, 21, 50)]
        {
            let rules = Rules::from_variant(variant, &EnvOptions::new()).unwrap();
            assert_eq!(rules.spec.obs_dim, obs, "{variant}");
            assert_eq!(rules.spec.num_actions, actions, "{variant}");
            assert_eq!(rules.deck_size, deck, "{variant}");
        }
        assert_eq!(Rules::from_variant("", &EnvOptions::new()).unwrap().spec.obs_dim, 658);
    }

    #[test]
    fn hle_counts() {
        assert_eq!(hle_cards_of_rank(3), vec![3, 2, 1]);
        assert_eq!(hle_cards_of_rank(4), vec![3, 2, 2, 1]);
        assert_eq!(hle_cards_of_rank(5), vec![3, 2, 2, 2, 1]);
    }

    #[test]
    fn a_huge_rank_count_in_the_name_is_an_error_before_allocating() {
        // Seen while writing the `replay` fuzz target: a replay or study naming this aborted
        // on an 800 GB allocation.
        for variant in ["1x100000000000", "2x18446744073709551615", "3x0"] {
            let err = Rules::from_variant(variant, &EnvOptions::new()).unwrap_err().to_string();
            assert!(err.contains("ranks") && err.contains(variant), "{variant}: {err}");
        }
        let mut options = EnvOptions::new();
        options.insert("ranks".into(), 1e6);
        let err = Rules::from_variant("3x3", &options).unwrap_err().to_string();
        assert!(err.contains("ranks"), "{err}");
    }

    #[test]
    fn options_set_each_parameter_and_unknown_keys_are_errors() {
        let mut options = EnvOptions::new();
        options.insert("colors".into(), 2.0);
        options.insert("ranks".into(), 4.0);
        options.insert("hand_size".into(), 4.0);
        options.insert("info_tokens".into(), 5.0);
        options.insert("life_tokens".into(), 1.0);
        options.insert("cards_of_rank_2".into(), 3.0);
        let rules = Rules::from_variant("3x3", &options).unwrap();
        assert_eq!(
            (
                rules.colors,
                rules.ranks,
                rules.hand_size,
                rules.max_info_tokens,
                rules.max_life_tokens
            ),
            (2, 4, 4, 5, 1)
        );
        assert_eq!(rules.cards_of_rank, vec![3, 3, 2, 1]);
        assert_eq!(rules.deck_size, 18);
        options.insert("lives".into(), 2.0);
        assert!(matches!(Rules::from_variant("3x3", &options), Err(EnvError::BadOption { .. })));
        let mut options = EnvOptions::new();
        options.insert("colors".into(), 2.5);
        assert!(Rules::from_variant("3x3", &options).is_err());
        let mut options = EnvOptions::new();
        options.insert("cards_of_rank_4".into(), 2.0);
        assert!(Rules::from_variant("3x3", &options).is_err());
        assert!(matches!(
            Rules::from_variant("big", &EnvOptions::new()),
            Err(EnvError::Unknown { .. })
        ));
        assert!(Rules::from_variant("7x3", &EnvOptions::new()).is_err());
        // 1 colour × 3 ranks is 6 cards: too few to deal two hands of five.
        assert!(Rules::from_variant("1x3", &EnvOptions::new()).is_err());
    }
}
