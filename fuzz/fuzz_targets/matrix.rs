//! Fuzz target: any bytes as a custom matrix game file (`--env matrix:FILE.ron`), made into an
//! env the way `rpgc train` makes it. A file the reader accepts must give a game whose every
//! joint action ends the one-step episode with the rewards the file's table says, read here
//! independently of the env (plain serde of the two documented forms); a file it refuses
//! must be refused with an error, never a panic.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use serde::Deserialize;

/// The game file's two documented forms.
#[derive(Deserialize)]
struct Table {
    #[serde(default)]
    payoffs: Option<Vec<Vec<(f32, f32)>>>,
    #[serde(default)]
    common: Option<Vec<Vec<f32>>>,
}

/// The temp dir (kept for the process's life) and the game file's path in it.
fn game_path() -> &'static PathBuf {
    static PATH: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &PATH
        .get_or_init(|| {
            let root = tempfile::tempdir().expect("temp dir");
            let path = root.path().join("game.ron");
            (root, path)
        })
        .1
}

/// Joint actions stepped per input at most (the file's cells, capped by `-max_len`).
const MAX_CELLS: usize = 4096;

fuzz_target!(|data: &[u8]| {
    let path = game_path();
    std::fs::write(path, data).expect("write the game file");
    let name = format!("matrix:{}", path.display());
    let Ok(mut env) = rpgc::env::make(&name, 1, 0, &Default::default()) else { return };
    // Accepted: the table read independently, as rows of (seat 0, seat 1) rewards.
    let text = std::str::from_utf8(data).expect("an accepted file is UTF-8");
    let table: Table = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str(text)
        .expect("an accepted file reads as a table");
    let rows: Vec<Vec<[f32; 2]>> = match (table.payoffs, table.common) {
        (Some(p), None) => {
            p.into_iter().map(|r| r.into_iter().map(|(a, b)| [a, b]).collect()).collect()
        }
        (None, Some(c)) => c.into_iter().map(|r| r.into_iter().map(|x| [x, x]).collect()).collect(),
        _ => panic!("accepted a file with neither or both tables"),
    };
    assert!(!rows.is_empty(), "accepted a table without rows");
    let (n_rows, n_cols) = (rows.len(), rows[0].len());
    assert!(n_cols > 0 && rows.iter().all(|r| r.len() == n_cols), "accepted a ragged table");
    assert!(rows.iter().flatten().flatten().all(|v| v.is_finite()));
    let spec = env.spec().clone();
    assert_eq!((spec.num_actions, spec.episode_len), (n_rows.max(n_cols), 1));
    let legal = env.reset().legal.clone();
    for a in 0..spec.num_actions {
        assert_eq!(legal[[0, 0, a]], a < n_rows, "seat 0, action {a}");
        assert_eq!(legal[[0, 1, a]], a < n_cols, "seat 1, action {a}");
    }
    for cell in 0..(n_rows * n_cols).min(MAX_CELLS) {
        let (r, c) = (cell / n_cols, cell % n_cols);
        let batch = env.step(&[r as u32, c as u32]);
        assert!(batch.done[0], "one joint action ends the episode");
        assert_eq!([batch.reward[[0, 0]], batch.reward[[0, 1]]], rows[r][c], "cell [{r}][{c}]");
    }
});
