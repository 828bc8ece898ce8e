//! JaxMARL's own 10,000 reference 5×5 games (decks, move sequences and final scores from the
//! JaxMARL repository's `tests/hanabi/`, gzipped under `tests/fixtures/hanabi/jaxmarl/`), each
//! replayed through `env::replay` — the path of `rpgc env replay` — to its first done; every
//! return must equal JaxMARL's score (losing all lives scores 0).

use std::io::Read;
use std::path::PathBuf;

use rayon::prelude::*;
use rpgc::env::{self, ReplayScript};
use serde::Deserialize;

/// JaxMARL's colour letters, in index order.
const COLORS: &str = "RYGWB";
/// The 5×5 game's no-op, which the player not to move sends.
const NOOP: i64 = 20;

#[derive(Deserialize)]
struct Deck {
    deck: Vec<String>,
}

fn read_gz(name: &str) -> String {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/hanabi/jaxmarl").join(name);
    let file = std::fs::File::open(&path).expect("fixture present");
    let mut text = String::new();
    flate2::read::GzDecoder::new(file).read_to_string(&mut text).expect("valid gzip");
    text
}

fn card(label: &str) -> [i64; 2] {
    let mut chars = label.chars();
    let color = chars.next().and_then(|c| COLORS.find(c)).expect("colour letter") as i64;
    let rank: i64 = chars.as_str().parse().expect("rank digit");
    [color, rank - 1]
}

#[test]
fn all_ten_thousand_reference_games_score_as_in_jaxmarl() {
    let decks: Vec<Deck> = serde_json::from_str(&read_gz("decks.json.gz")).expect("decks parse");
    let moves: Vec<Vec<i64>> =
        serde_json::from_str(&read_gz("actions.json.gz")).expect("actions parse");
    let scores: Vec<(usize, f32)> = read_gz("scores.txt.gz")
        .lines()
        .map(|line| {
            let (index, score) = line.split_once(',').expect("index,score");
            (index.parse().expect("index"), score.parse().expect("score"))
        })
        .collect();
    assert_eq!((decks.len(), moves.len(), scores.len()), (10_000, 10_000, 10_000));
    let episode_len =
        env::list().into_iter().find(|s| s.name == "hanabi:5x5").expect("registered").episode_len;
    let mismatches: Vec<String> = scores
        .par_iter()
        .filter_map(|&(index, want)| {
            let deck: Vec<[i64; 2]> = decks[index].deck.iter().map(|c| card(c)).collect();
            let actions = moves[index]
                .iter()
                .enumerate()
                .map(|(t, &a)| if t % 2 == 0 { [a, NOOP] } else { [NOOP, a] })
                .collect();
            let script = ReplayScript {
                env: "hanabi:5x5".into(),
                reset: serde_json::json!({ "deck": deck }),
                actions,
            };
            let records = match env::replay(&script, false) {
                Ok(records) => records,
                Err(e) => return Some(format!("game {index}: {e}")),
            };
            let last = records.last().expect("at least the reset");
            let got: f32 = records.iter().filter_map(|r| r.reward).map(|r| r[0]).sum();
            let too_long = records.len() - 1 > episode_len;
            (last.done != Some(true) || got != want || too_long).then(|| {
                format!("game {index}: return {got} (done {:?}), JaxMARL {want}", last.done)
            })
        })
        .collect();
    assert!(
        mismatches.is_empty(),
        "{} of 10000 differ: {:?}",
        mismatches.len(),
        &mismatches[..mismatches.len().min(10)]
    );
}
