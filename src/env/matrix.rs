//! The `matrix` family: one-shot two-player matrix games, the paper's didactic examples.
//!
//! An episode is one joint action. Both seats observe the one-hot of their seat, so a single
//! policy can play either side of a rectangular game; the seat's action count is enforced by
//! the legal mask (`num_actions` is the larger side). Built-in games come from the paper's
//! figures; `matrix:path/game.ron` loads a custom one, written either as
//! `(payoffs: [[(r_row, r_col), ...], ...])` or, for common-payoff games, `(common: [[r, ...], ...])`.

use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use super::family::{replay_undrawn, ReplayResult};
use super::watch::{live_undrawn, Live, Shown};
use super::{
    EnvError, EnvSpec, Family, Game, MakeRequest, ReplayScript, StepOutcome, VecEnv, Vectorized,
    NUM_AGENTS,
};

/// A general-sum matrix game: `payoffs[row][col] = (reward of seat 0, reward of seat 1)`.
#[derive(Clone, Debug, PartialEq)]
pub struct MatrixGame {
    spec: EnvSpec,
    rows: usize,
    cols: usize,
    payoffs: Vec<[f32; NUM_AGENTS]>,
    last: Option<[usize; NUM_AGENTS]>,
}

impl MatrixGame {
    /// A game from its full payoff table (rows = seat 0's actions). The table must be
    /// non-empty, rectangular and finite.
    pub fn new(name: &str, payoffs: &[Vec<[f32; NUM_AGENTS]>]) -> Result<Self, String> {
        let rows = payoffs.len();
        if rows == 0 {
            return Err("the payoff table has no rows".into());
        }
        let cols = payoffs[0].len();
        if cols == 0 {
            return Err("row 0 has no columns".into());
        }
        let mut flat = Vec::with_capacity(rows * cols);
        for (r, row) in payoffs.iter().enumerate() {
            if row.len() != cols {
                return Err(format!("row {r} has {} entries, row 0 has {cols}", row.len()));
            }
            for (c, cell) in row.iter().enumerate() {
                if cell.iter().any(|v| !v.is_finite()) {
                    return Err(format!("entry [{r}][{c}] is not finite"));
                }
                flat.push(*cell);
            }
        }
        let spec = EnvSpec {
            name: name.to_string(),
            obs_dim: NUM_AGENTS,
            num_actions: rows.max(cols),
            episode_len: 1,
            default_shaped_reward_factor: 0.0,
        };
        Ok(MatrixGame { spec, rows, cols, payoffs: flat, last: None })
    }

    /// A common-payoff game: both seats get `table[row][col]`.
    pub fn common(name: &str, table: &[Vec<f32>]) -> Result<Self, String> {
        let full: Vec<Vec<[f32; 2]>> =
            table.iter().map(|row| row.iter().map(|&r| [r, r]).collect()).collect();
        Self::new(name, &full)
    }

    /// Number of actions of `seat` (rows for seat 0, columns for seat 1).
    pub fn actions_of(&self, seat: usize) -> usize {
        if seat == 0 {
            self.rows
        } else {
            self.cols
        }
    }

    /// The payoff pair of a joint action.
    pub fn payoff(&self, row: usize, col: usize) -> [f32; NUM_AGENTS] {
        self.payoffs[row * self.cols + col]
    }

    /// The game as bytes that depend on its table alone, exactly (each payoff's bits): two
    /// game files that differ only in comments, layout or spelling (`common` against the
    /// equal `payoffs`) give the same bytes, so a run on one is the run on the other.
    pub fn canonical_bytes(&self) -> Vec<u8> {
        let mut out = format!("{}x{}:", self.rows, self.cols).into_bytes();
        for cell in &self.payoffs {
            for v in cell {
                out.extend_from_slice(&v.to_bits().to_le_bytes());
            }
        }
        out
    }
}

impl Game for MatrixGame {
    // A step is a table lookup: batches of any realistic size step on the calling thread.
    const MIN_ENVS_PER_TASK: usize = 1 << 20;

    /// The last joint action (for rendering); the table is static.
    type State = Option<[usize; NUM_AGENTS]>;

    fn state(&self) -> Self::State {
        self.last
    }

    fn set_state(&mut self, last: Self::State) -> Result<(), String> {
        if last.is_some_and(|[r, c]| r >= self.rows || c >= self.cols) {
            return Err("a matrix game's last action is out of range".into());
        }
        self.last = last;
        Ok(())
    }

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _rng: &mut rand_chacha::ChaCha8Rng) {
        self.last = None;
    }

    fn step(
        &mut self,
        actions: [usize; NUM_AGENTS],
        _rng: &mut rand_chacha::ChaCha8Rng,
    ) -> StepOutcome {
        self.last = Some(actions);
        StepOutcome {
            reward: self.payoff(actions[0], actions[1]),
            shaped_reward: [0.0; NUM_AGENTS],
            done: true,
            marked: false,
        }
    }

    fn write_obs(&self, agent: usize, out: &mut [f32]) {
        out.fill(0.0);
        out[agent] = 1.0;
    }

    fn write_legal(&self, agent: usize, out: &mut [bool]) {
        let n = self.actions_of(agent);
        for (a, slot) in out.iter_mut().enumerate() {
            *slot = a < n;
        }
    }

    fn render(&self) -> String {
        let mut s = format!("{} ({}x{})\n", self.spec.name, self.rows, self.cols);
        for r in 0..self.rows {
            let cells: Vec<String> = (0..self.cols)
                .map(|c| {
                    let [a, b] = self.payoff(r, c);
                    let mark = if self.last == Some([r, c]) { "*" } else { " " };
                    format!("{mark}{a:>5},{b:<5}")
                })
                .collect();
            s.push_str(&cells.join("|"));
            s.push('\n');
        }
        s
    }
}

type Builtin = (&'static str, fn() -> Vec<Vec<[f32; 2]>>);

fn common(rows: &[&[f32]]) -> Vec<Vec<[f32; 2]>> {
    rows.iter().map(|row| row.iter().map(|&r| [r, r]).collect()).collect()
}

fn general(rows: &[&[(f32, f32)]]) -> Vec<Vec<[f32; 2]>> {
    rows.iter().map(|row| row.iter().map(|&(a, b)| [a, b]).collect()).collect()
}

/// The paper's games, by registry name (figure in the comment).
const BUILTINS: &[Builtin] = &[
    // 2x2 identity: the plain coordination game (benchmarks, sanity checks).
    ("coordination", || common(&[&[1.0, 0.0], &[0.0, 1.0]])),
    // Fig. "explode_matrix": the adversary can sabotage with column E.
    ("explode", || common(&[&[1.0, 0.0, -1.0], &[0.0, 1.0, -1.0]])),
    // Fig. "sabotage_matrix": column D is strictly dominated by C.
    ("dominated", || common(&[&[1.0, 0.9, 0.0], &[0.0, -1.0, 1.0]])),
    // Fig. "bach_stravinsky": mixed motive with a sabotage column E.
    ("bach_stravinsky", || {
        general(&[&[(3.0, 2.0), (0.0, 0.0), (-1.0, -1.0)], &[(1.0, 1.0), (2.0, 3.0), (-1.0, -1.0)]])
    }),
    // Fig. "bad_ad": column E is the only rational action.
    ("cooperative_e", || common(&[&[0.9, 0.0, 1.0], &[0.0, 0.9, 1.0]])),
    // Fig. "chicken".
    ("chicken", || general(&[&[(0.0, 0.0), (-1.0, 1.0)], &[(1.0, -1.0), (-10.0, -10.0)]])),
    // Fig. "zero-sum": rock-paper-scissors.
    ("rps", || {
        general(&[
            &[(0.0, 0.0), (-1.0, 1.0), (1.0, -1.0)],
            &[(1.0, -1.0), (0.0, 0.0), (-1.0, 1.0)],
            &[(-1.0, 1.0), (1.0, -1.0), (0.0, 0.0)],
        ])
    }),
    // Fig. "ad_matrix": the 2x4 game of the AD comparison appendix.
    ("ad", || common(&[&[1.0, 0.9, -1.0, 0.0], &[0.0, -1.0, 0.9, 1.0]])),
    // The reference implementation's demo game (3x2).
    ("demo", || common(&[&[1.0, 0.0], &[0.9, -1.0], &[0.0, 1.0]])),
];

/// A custom game file: exactly one of the two tables.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GameFile {
    #[serde(default)]
    payoffs: Option<Vec<Vec<(f32, f32)>>>,
    #[serde(default)]
    common: Option<Vec<Vec<f32>>>,
}

/// Whether `variant` names a game file rather than a built-in game.
pub fn is_game_file(variant: &str) -> bool {
    variant.ends_with(".ron") && !BUILTINS.iter().any(|(n, _)| *n == variant)
}

/// Load the game `variant` names: a built-in or a `.ron` file.
pub fn game(variant: &str) -> Result<MatrixGame, EnvError> {
    let name = format!("matrix:{variant}");
    if let Some((_, table)) = BUILTINS.iter().find(|(n, _)| *n == variant) {
        return MatrixGame::new(&name, &table())
            .map_err(|reason| EnvError::File { path: name.clone(), reason });
    }
    if !variant.ends_with(".ron") {
        let mut known: Vec<String> = BUILTINS.iter().map(|(n, _)| format!("matrix:{n}")).collect();
        known.push("matrix:FILE.ron".to_string());
        return Err(EnvError::unknown(&name, &known));
    }
    let file_err = |reason: String| EnvError::File { path: variant.to_string(), reason };
    let text = crate::io::read_text(std::path::Path::new(variant), crate::io::MAX_INPUT_BYTES)
        .map_err(|e| EnvError::Input(Box::new(e)))?;
    let parsed: GameFile = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
        .from_str(&text)
        .map_err(|e| file_err(format!("{e}")))?;
    let table = match (parsed.payoffs, parsed.common) {
        (Some(p), None) => {
            p.into_iter().map(|row| row.into_iter().map(|(a, b)| [a, b]).collect()).collect()
        }
        (None, Some(c)) => common_owned(c),
        (Some(_), Some(_)) => {
            return Err(file_err("give either `payoffs` or `common`, not both".into()))
        }
        (None, None) => return Err(file_err("missing field `payoffs` (or `common`)".into())),
    };
    MatrixGame::new(&name, &table).map_err(|e| file_err(format!("field `payoffs`/`common`: {e}")))
}

fn common_owned(rows: Vec<Vec<f32>>) -> Vec<Vec<[f32; 2]>> {
    rows.into_iter().map(|row| row.into_iter().map(|r| [r, r]).collect()).collect()
}

/// The `matrix` family.
pub struct Matrix;

impl Family for Matrix {
    fn name(&self) -> &'static str {
        "matrix"
    }

    fn variants(&self) -> Vec<EnvSpec> {
        BUILTINS.iter().filter_map(|(n, _)| game(n).ok()).map(|g| g.spec).collect()
    }

    /// Matrix games take no options.
    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError> {
        Ok(Box::new(Vectorized::new(game(req.variant)?, req.num_envs, req.seed)))
    }

    /// One joint action; no reset pins.
    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult {
        replay_undrawn(game(variant)?, &script.actions, render)
    }

    /// Watched through [`Shown`]'s defaults: the ASCII render as the picture.
    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
        Ok(live_undrawn(game(variant)?, rng))
    }
}

/// No pictures of its own: [`Shown`]'s defaults.
impl Shown for MatrixGame {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::EnvOptions;

    #[test]
    fn every_builtin_is_registered_with_its_shape() {
        let names: Vec<String> = Matrix.variants().into_iter().map(|s| s.name).collect();
        assert_eq!(names.len(), BUILTINS.len());
        let ad = game("ad").unwrap();
        assert_eq!((ad.actions_of(0), ad.actions_of(1), ad.spec.num_actions), (2, 4, 4));
        assert_eq!(ad.payoff(1, 2), [0.9, 0.9]);
        let bs = game("bach_stravinsky").unwrap();
        assert_eq!(bs.payoff(1, 1), [2.0, 3.0]);
    }

    #[test]
    fn seats_see_their_one_hot_and_their_own_actions() {
        let mut env = Matrix.make_variant("demo", 3, 0, &EnvOptions::new()).unwrap();
        let b = env.reset();
        assert_eq!(b.obs.slice(ndarray::s![0, 1, ..]).to_vec(), vec![0.0, 1.0]);
        assert_eq!(b.legal.slice(ndarray::s![0, 0, ..]).to_vec(), vec![true, true, true]);
        assert_eq!(b.legal.slice(ndarray::s![0, 1, ..]).to_vec(), vec![true, true, false]);
        let b = env.step(&[1, 1, 0, 0, 2, 1]);
        assert_eq!(b.reward.column(0).to_vec(), vec![-1.0, 1.0, 1.0]);
        assert!(b.done.iter().all(|&d| d));
    }

    #[test]
    fn custom_games_load_and_bad_files_name_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let ok = dir.path().join("g.ron");
        std::fs::write(&ok, "(payoffs: [[(1, 2), (0, 0)], [(0, 0), (2, 1)]])").unwrap();
        let g = game(ok.to_str().unwrap()).unwrap();
        assert_eq!(g.payoff(0, 0), [1.0, 2.0]);
        let ragged = dir.path().join("r.ron");
        std::fs::write(&ragged, "(common: [[1, 0], [0]])").unwrap();
        let err = game(ragged.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("r.ron") && err.contains("row 1"), "{err}");
        let unknown = dir.path().join("u.ron");
        std::fs::write(&unknown, "(common: [[1]], extra: 3)").unwrap();
        let err = game(unknown.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("extra"), "{err}");
        assert!(matches!(game("nope"), Err(EnvError::Unknown { .. })));
        assert!(game("missing.ron").unwrap_err().to_string().contains("cannot read"));
        let not_a_file = dir.path().join("d.ron");
        std::fs::create_dir(&not_a_file).unwrap();
        let err = game(not_a_file.to_str().unwrap()).unwrap_err().to_string();
        assert!(err.contains("d.ron") && err.contains("not a regular file"), "{err}");
    }

    #[test]
    fn replay_scores_one_joint_action() {
        let recs =
            Matrix.replay_pins("explode", &serde_json::Value::Null, &[[0, 2]], false).unwrap();
        assert_eq!(recs[1].reward, Some([-1.0, -1.0]));
        assert!(Matrix.replay_pins("explode", &serde_json::Value::Null, &[[2, 0]], false).is_err());
    }
}
