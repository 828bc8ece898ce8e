//! Environments: the games the trainer plays, behind one vectorized interface.
//!
//! A game implements [`Game`] for a single instance (rules, observation, legal moves);
//! [`Vectorized`] runs B instances in parallel on all cores with one seeded ChaCha stream
//! per instance, auto-resets finished episodes and writes into preallocated buffers, so
//! stepping allocates nothing. The trainer only sees the object-safe [`VecEnv`].
//!
//! Names (`--env`) are `family` or `family:variant`: `matrix:NAME|FILE.ron`, `storm`,
//! `repeated:NAME|FILE.ron`, `storm:unobserved`, `overcooked:LAYOUT`, `hanabi:3x3`, ...;
//! [`make`] resolves them. Each family owns all its game's knowledge behind [`Family`]: its
//! rules, variants, replay pins, and what people see of it ([`watch`]).

pub mod family;
pub mod watch;

// A family is its module here and its line in `FAMILIES`.
pub mod hanabi;
pub mod matrix;
pub mod overcooked;
pub mod repeated;
pub mod storm;

use std::collections::BTreeMap;

use ndarray::{Array1, Array2, Array3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::autodiff::sparse::SparseRows;

pub use family::{resolve, Family, MakeRequest};

/// Every family, in `rpgc env list` order: the registry every env name resolves through.
pub static FAMILIES: &[&dyn Family] = &[
    &matrix::Matrix,
    &repeated::RepeatedFamily,
    &storm::StormFamily,
    &overcooked::OvercookedFamily,
    &hanabi::HanabiFamily,
];

/// Every game here has two seats.
pub const NUM_AGENTS: usize = 2;

/// Static description of one registered environment variant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// Registry name, e.g. `storm:unobserved`.
    pub name: String,
    /// Length of one agent's flat observation row.
    pub obs_dim: usize,
    /// Number of discrete actions (the same for both seats; unavailable ones are masked).
    pub num_actions: usize,
    /// Maximum episode length in steps.
    pub episode_len: usize,
    /// Factor the trainer applies to `shaped_reward` unless the config overrides it.
    pub default_shaped_reward_factor: f32,
}

/// What one step of one game instance returns.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepOutcome {
    /// The game's reward per seat.
    pub reward: [f32; NUM_AGENTS],
    /// Dense shaping reward per seat (Overcooked); zero elsewhere.
    pub shaped_reward: [f32; NUM_AGENTS],
    /// The episode ended with this step.
    pub done: bool,
    /// The step ended in a state the variant marks for evaluation (see [`Game::marks`]).
    pub marked: bool,
}

/// Free-form numeric options of an env family (e.g. Hanabi's `colors`), from the config.
/// Each family rejects keys it does not know.
pub type EnvOptions = BTreeMap<String, f64>;

/// One game instance. All randomness is drawn from the `rng` argument, so a run is a
/// function of the seed alone, whatever the thread count.
pub trait Game: Clone + Send + Sync {
    /// The variant this instance plays.
    fn spec(&self) -> &EnvSpec;
    /// Start a new episode.
    fn reset(&mut self, rng: &mut ChaCha8Rng);
    /// Apply one joint action (both already legal) and advance the state.
    fn step(&mut self, actions: [usize; NUM_AGENTS], rng: &mut ChaCha8Rng) -> StepOutcome;
    /// Write seat `agent`'s observation of the current state (`obs_dim` values).
    fn write_obs(&self, agent: usize, out: &mut [f32]);
    /// Write seat `agent`'s legal-action mask (`num_actions` values).
    fn write_legal(&self, agent: usize, out: &mut [bool]);
    /// Whether [`Game::push_obs_entries`] writes the non-zeros directly (cheaper than a dense
    /// observation scanned for them), so [`Vectorized`] offers [`ObsMode::Sparse`].
    const SPARSE_OBS: bool = false;
    /// Append the non-zero entries of seat `agent`'s observation to the row `rows` is
    /// building: exactly what [`SparseRows::push_entries`] finds in [`Game::write_obs`]'s
    /// values (the same columns in increasing order, the same values). The default writes
    /// the observation densely and scans it.
    fn push_obs_entries(&self, agent: usize, rows: &mut SparseRows<f32>) {
        let mut row = vec![0.0; self.spec().obs_dim];
        self.write_obs(agent, &mut row);
        rows.push_entries(&row, 0);
    }
    /// A small ASCII picture of the current state, for people.
    fn render(&self) -> String;
    /// What changes during play (the static rules and tables excluded), for checkpoints.
    type State: Serialize + serde::de::DeserializeOwned;
    /// The current state.
    fn state(&self) -> Self::State;
    /// Put the game in `state` (one [`Game::state`] gave for the same variant).
    ///
    /// # Errors
    /// When `state` cannot be one of this variant's (wrong sizes, out-of-range values).
    fn set_state(&mut self, state: Self::State) -> Result<(), String>;
    /// What this variant marks in [`StepOutcome::marked`], for people (evaluation reports the
    /// fraction of marked steps); `None`, the default, when it marks nothing.
    fn marks(&self) -> Option<&'static str> {
        None
    }
    /// Envs per parallel task of [`Vectorized`]: a batch of fewer than twice this many steps
    /// on the calling thread, since handing cheap games to rayon's pool costs more than
    /// stepping them.
    const MIN_ENVS_PER_TASK: usize = 32;
}

/// The buffers of a vectorized env, owned by it and overwritten by every call.
#[derive(Clone, Debug)]
pub struct Batch {
    /// `[B, 2, obs_dim]`: observation of each seat of each env (left as it was while the
    /// env is in [`ObsMode::Sparse`]).
    pub obs: Array3<f32>,
    /// `[B, 2, num_actions]`: legal actions of each seat.
    pub legal: Array3<bool>,
    /// `[B, 2]`: reward of the last step.
    pub reward: Array2<f32>,
    /// `[B, 2]`: shaping reward of the last step.
    pub shaped_reward: Array2<f32>,
    /// `[B]`: the last step ended the episode (the env has already been reset, and `obs`
    /// holds the first observation of the next episode).
    pub done: Array1<bool>,
    /// `[B]`: the last step ended in a marked state ([`Game::marks`]). Not in snapshots: only
    /// evaluation reads it, and it is rewritten by every step.
    pub marked: Array1<bool>,
}

impl Batch {
    fn new(spec: &EnvSpec, num_envs: usize) -> Self {
        Batch {
            obs: Array3::zeros((num_envs, NUM_AGENTS, spec.obs_dim)),
            legal: Array3::from_elem((num_envs, NUM_AGENTS, spec.num_actions), false),
            reward: Array2::zeros((num_envs, NUM_AGENTS)),
            shaped_reward: Array2::zeros((num_envs, NUM_AGENTS)),
            done: Array1::from_elem(num_envs, false),
            marked: Array1::from_elem(num_envs, false),
        }
    }
}

/// Whether a vectorized env writes its observations into [`Batch::obs`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObsMode {
    /// Every reset and step writes [`Batch::obs`] (the default).
    Dense,
    /// Resets and steps leave [`Batch::obs`] as it was: the observations are read only
    /// through [`VecEnv::push_obs_rows`], which writes their non-zeros directly.
    Sparse,
}

/// B environments stepped together: what the trainer and the benchmarks use.
pub trait VecEnv: Send + Sync {
    /// The variant.
    fn spec(&self) -> &EnvSpec;
    /// B.
    fn num_envs(&self) -> usize;
    /// Reset every env; rewards and dones are zeroed.
    fn reset(&mut self) -> &Batch;
    /// Step every env with `actions` laid out `[env][seat]` (`2·B` entries).
    ///
    /// # Panics
    /// If an action is out of range or illegal: the trainer samples from the legal mask,
    /// so this is a bug, never user input (replay files are checked before stepping).
    fn step(&mut self, actions: &[u32]) -> &Batch;
    /// The buffers as of the last call.
    fn batch(&self) -> &Batch;
    /// ASCII picture of env `index`.
    fn render(&self, index: usize) -> String;
    /// What the variant marks in [`Batch::marked`] ([`Game::marks`]).
    fn marks(&self) -> Option<&'static str>;
    /// Every instance's state, random stream and last step's rewards and dones as bytes, so
    /// that [`VecEnv::restore`] continues exactly where this env stands.
    fn snapshot(&self) -> Vec<u8>;
    /// Continue from a [`VecEnv::snapshot`] of an env of the same variant and size.
    ///
    /// # Errors
    /// When the bytes are no snapshot of such an env.
    fn restore(&mut self, bytes: &[u8]) -> Result<(), RestoreError>;
    /// Switch how observations are written and return the mode now in effect: an env whose
    /// games have no direct sparse writer stays [`ObsMode::Dense`]. Going back to dense
    /// writes [`Batch::obs`] for the current states.
    fn set_obs_mode(&mut self, mode: ObsMode) -> ObsMode {
        let _ = mode;
        ObsMode::Dense
    }
    /// Append seat `seat`'s observation of every env as of the last call to `rows`, one
    /// finished row per env in env order, holding the non-zeros of [`Batch::obs`]'s row
    /// (what [`SparseRows::push_row`] of it stores), in either [`ObsMode`].
    fn push_obs_rows(&self, seat: usize, rows: &mut SparseRows<f32>) {
        push_batch_obs_rows(self.batch(), seat, rows);
    }
}

/// [`VecEnv::push_obs_rows`] read off [`Batch::obs`].
fn push_batch_obs_rows(batch: &Batch, seat: usize, rows: &mut SparseRows<f32>) {
    let od = batch.obs.dim().2;
    let obs = batch.obs.as_slice().expect("standard layout");
    for env in obs.chunks_exact(NUM_AGENTS * od) {
        rows.push_row(&env[seat * od..(seat + 1) * od]);
    }
}

/// Why [`VecEnv::restore`] refused a snapshot.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RestoreError {
    /// The bytes do not read as a snapshot, or hold a state no game can be in.
    #[error("env state: {0}")]
    Malformed(String),
    /// A snapshot of another variant.
    #[error("env state is of `{found}`, not `{expected}`")]
    Variant {
        /// The snapshot's variant.
        found: String,
        /// This env's.
        expected: String,
    },
    /// A snapshot of another number of envs.
    #[error("env state holds {found} envs, this env has {expected}")]
    Size {
        /// Envs in the snapshot.
        found: usize,
        /// Envs here.
        expected: usize,
    },
}

/// What [`Vectorized::snapshot`] writes (as JSON: integers and floats round-trip exactly).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Snapshot<S> {
    variant: String,
    games: Vec<S>,
    rngs: Vec<ChaCha8Rng>,
    reward: Vec<f32>,
    shaped_reward: Vec<f32>,
    done: Vec<bool>,
}

/// [`VecEnv`] over any [`Game`]: parallel across envs with rayon, one ChaCha8 stream each.
pub struct Vectorized<G: Game> {
    games: Vec<G>,
    rngs: Vec<ChaCha8Rng>,
    batch: Batch,
    spec: EnvSpec,
    mode: ObsMode,
}

impl<G: Game> Vectorized<G> {
    /// `num_envs` copies of `game`, env `i` drawing from stream `i` of `seed`.
    pub fn new(game: G, num_envs: usize, seed: u64) -> Self {
        let spec = game.spec().clone();
        let rngs = (0..num_envs)
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64);
                rng
            })
            .collect();
        let batch = Batch::new(&spec, num_envs);
        Vectorized { games: vec![game; num_envs], rngs, batch, spec, mode: ObsMode::Dense }
    }

    /// The game instances, for tests and rendering.
    pub fn games(&self) -> &[G] {
        &self.games
    }
}

fn write_views<G: Game>(game: &G, mode: ObsMode, obs: &mut [f32], legal: &mut [bool]) {
    let od = obs.len() / NUM_AGENTS;
    let la = legal.len() / NUM_AGENTS;
    for agent in 0..NUM_AGENTS {
        if mode == ObsMode::Dense {
            game.write_obs(agent, &mut obs[agent * od..(agent + 1) * od]);
        }
        game.write_legal(agent, &mut legal[agent * la..(agent + 1) * la]);
    }
}

impl<G: Game> VecEnv for Vectorized<G> {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn num_envs(&self) -> usize {
        self.games.len()
    }

    fn reset(&mut self) -> &Batch {
        let od = NUM_AGENTS * self.spec.obs_dim;
        let la = NUM_AGENTS * self.spec.num_actions;
        let (b, mode) = (&mut self.batch, self.mode);
        let obs = b.obs.as_slice_mut().expect("standard layout");
        let legal = b.legal.as_slice_mut().expect("standard layout");
        let reset_one = |(((game, rng), obs), legal): (((&mut G, &mut ChaCha8Rng), _), _)| {
            game.reset(rng);
            write_views(game, mode, obs, legal);
        };
        if self.games.len() < 2 * G::MIN_ENVS_PER_TASK {
            self.games
                .iter_mut()
                .zip(self.rngs.iter_mut())
                .zip(obs.chunks_mut(od))
                .zip(legal.chunks_mut(la))
                .for_each(reset_one);
        } else {
            self.games
                .par_iter_mut()
                .zip(self.rngs.par_iter_mut())
                .zip(obs.par_chunks_mut(od))
                .zip(legal.par_chunks_mut(la))
                .with_min_len(G::MIN_ENVS_PER_TASK)
                .for_each(reset_one);
        }
        b.reward.fill(0.0);
        b.shaped_reward.fill(0.0);
        b.done.fill(false);
        b.marked.fill(false);
        &self.batch
    }

    fn step(&mut self, actions: &[u32]) -> &Batch {
        let n = self.games.len();
        assert_eq!(actions.len(), NUM_AGENTS * n, "one action per seat per env");
        let od = NUM_AGENTS * self.spec.obs_dim;
        let la = NUM_AGENTS * self.spec.num_actions;
        let na = self.spec.num_actions;
        let (b, mode) = (&mut self.batch, self.mode);
        let obs = b.obs.as_slice_mut().expect("standard layout");
        let legal = b.legal.as_slice_mut().expect("standard layout");
        let reward = b.reward.as_slice_mut().expect("standard layout");
        let shaped = b.shaped_reward.as_slice_mut().expect("standard layout");
        let done = b.done.as_slice_mut().expect("standard layout");
        let marked = b.marked.as_slice_mut().expect("standard layout");
        // One env's slots in the zipped buffers: (game, rng, obs, legal, reward, shaped,
        // (done, marked)) and its joint action.
        type Slots<'a, G> = (
            (
                (
                    (
                        (((&'a mut G, &'a mut ChaCha8Rng), &'a mut [f32]), &'a mut [bool]),
                        &'a mut [f32],
                    ),
                    &'a mut [f32],
                ),
                (&'a mut bool, &'a mut bool),
            ),
            &'a [u32],
        );
        let step_one =
            |(((((((game, rng), obs), legal), reward), shaped), (done, marked)), act): Slots<
                '_,
                G,
            >| {
                let joint = [act[0] as usize, act[1] as usize];
                for (seat, &a) in joint.iter().enumerate() {
                    assert!(a < na && legal[seat * na + a], "illegal action {a} for seat {seat}");
                }
                let out = game.step(joint, rng);
                if out.done {
                    game.reset(rng);
                }
                reward.copy_from_slice(&out.reward);
                shaped.copy_from_slice(&out.shaped_reward);
                *done = out.done;
                *marked = out.marked;
                write_views(game, mode, obs, legal);
            };
        if n < 2 * G::MIN_ENVS_PER_TASK {
            self.games
                .iter_mut()
                .zip(self.rngs.iter_mut())
                .zip(obs.chunks_mut(od))
                .zip(legal.chunks_mut(la))
                .zip(reward.chunks_mut(NUM_AGENTS))
                .zip(shaped.chunks_mut(NUM_AGENTS))
                .zip(done.iter_mut().zip(marked.iter_mut()))
                .zip(actions.chunks(NUM_AGENTS))
                .for_each(step_one);
        } else {
            self.games
                .par_iter_mut()
                .zip(self.rngs.par_iter_mut())
                .zip(obs.par_chunks_mut(od))
                .zip(legal.par_chunks_mut(la))
                .zip(reward.par_chunks_mut(NUM_AGENTS))
                .zip(shaped.par_chunks_mut(NUM_AGENTS))
                .zip(done.par_iter_mut().zip(marked.par_iter_mut()))
                .zip(actions.par_chunks(NUM_AGENTS))
                .with_min_len(G::MIN_ENVS_PER_TASK)
                .for_each(step_one);
        }
        &self.batch
    }

    fn batch(&self) -> &Batch {
        &self.batch
    }

    fn render(&self, index: usize) -> String {
        self.games[index].render()
    }

    fn marks(&self) -> Option<&'static str> {
        self.games.first().and_then(Game::marks)
    }

    fn snapshot(&self) -> Vec<u8> {
        let b = &self.batch;
        let snap = Snapshot {
            variant: self.spec.name.clone(),
            games: self.games.iter().map(G::state).collect(),
            rngs: self.rngs.clone(),
            reward: b.reward.iter().copied().collect(),
            shaped_reward: b.shaped_reward.iter().copied().collect(),
            done: b.done.iter().copied().collect(),
        };
        // Plain data (numbers, arrays, strings) always serializes.
        serde_json::to_vec(&snap).unwrap_or_default()
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), RestoreError> {
        let snap: Snapshot<G::State> =
            serde_json::from_slice(bytes).map_err(|e| RestoreError::Malformed(e.to_string()))?;
        let n = self.games.len();
        if !same_env_name(&snap.variant, &self.spec.name) {
            return Err(RestoreError::Variant {
                found: snap.variant,
                expected: self.spec.name.clone(),
            });
        }
        let sizes = [snap.games.len(), snap.rngs.len(), snap.done.len()];
        let pairs = [snap.reward.len(), snap.shaped_reward.len()];
        if sizes.iter().any(|&s| s != n) || pairs.iter().any(|&s| s != NUM_AGENTS * n) {
            return Err(RestoreError::Size { found: snap.games.len(), expected: n });
        }
        let mut games = self.games.clone();
        for (game, state) in games.iter_mut().zip(snap.games) {
            game.set_state(state).map_err(|e| RestoreError::Malformed(e.to_string()))?;
        }
        let od = NUM_AGENTS * self.spec.obs_dim;
        let la = NUM_AGENTS * self.spec.num_actions;
        let b = &mut self.batch;
        let obs = b.obs.as_slice_mut().expect("standard layout");
        let legal = b.legal.as_slice_mut().expect("standard layout");
        for ((game, obs), legal) in games.iter().zip(obs.chunks_mut(od)).zip(legal.chunks_mut(la)) {
            write_views(game, self.mode, obs, legal);
        }
        b.reward.iter_mut().zip(&snap.reward).for_each(|(d, s)| *d = *s);
        b.shaped_reward.iter_mut().zip(&snap.shaped_reward).for_each(|(d, s)| *d = *s);
        b.done.iter_mut().zip(&snap.done).for_each(|(d, s)| *d = *s);
        self.games = games;
        self.rngs = snap.rngs;
        Ok(())
    }

    fn set_obs_mode(&mut self, mode: ObsMode) -> ObsMode {
        let mode = if G::SPARSE_OBS { mode } else { ObsMode::Dense };
        if mode == ObsMode::Dense && self.mode == ObsMode::Sparse {
            let od = self.spec.obs_dim;
            let obs = self.batch.obs.as_slice_mut().expect("standard layout");
            for (game, env) in self.games.iter().zip(obs.chunks_exact_mut(NUM_AGENTS * od)) {
                for (agent, out) in env.chunks_exact_mut(od).enumerate() {
                    game.write_obs(agent, out);
                }
            }
        }
        self.mode = mode;
        mode
    }

    fn push_obs_rows(&self, seat: usize, rows: &mut SparseRows<f32>) {
        if !G::SPARSE_OBS {
            return push_batch_obs_rows(&self.batch, seat, rows);
        }
        for game in &self.games {
            game.push_obs_entries(seat, rows);
            rows.finish_row();
        }
    }
}

/// Why an environment could not be made, replayed or shown.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum EnvError {
    /// The name matches no registered family or variant.
    #[error("unknown environment `{name}`")]
    #[diagnostic(code(rpgc::env::unknown), help("{hint}known environments: {known}"))]
    Unknown {
        /// What the user asked for.
        name: String,
        /// Comma-separated registered names.
        known: String,
        /// `did you mean `NAME`? ` for a near miss (a typo, another case), else empty.
        hint: String,
    },
    /// An option key or value the family does not accept.
    #[error("environment `{env}`: bad option `{key}`: {reason}")]
    #[diagnostic(code(rpgc::env::option))]
    BadOption {
        /// The env name.
        env: String,
        /// The option key.
        key: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A file the env reads (custom matrix game, replay script) is malformed.
    #[error("{path}: {reason}")]
    #[diagnostic(code(rpgc::env::file))]
    File {
        /// The file.
        path: String,
        /// What is wrong, naming the field.
        reason: String,
    },
    /// A replay script is inconsistent with the game (bad reset pins, illegal actions).
    #[error("replay: {0}")]
    #[diagnostic(code(rpgc::env::replay))]
    Replay(String),
    /// An input file is missing, not a regular file, too large or not text.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Input(Box<crate::io::InputError>),
}

impl EnvError {
    /// The error for env `name`, which is none of `known`, suggesting the nearest where it is
    /// a plausible typo or differs only in case (`stomr`, `Storm` for `storm`).
    pub fn unknown(name: &str, known: &[String]) -> Self {
        let lower: Vec<String> = known.iter().map(|k| k.to_lowercase()).collect();
        let near =
            crate::diag::did_you_mean(&name.to_lowercase(), lower.iter().map(String::as_str))
                .and_then(|n| lower.iter().position(|k| k == n))
                .map(|i| &known[i]);
        EnvError::Unknown {
            name: name.to_string(),
            known: known.join(", "),
            hint: near.map_or(String::new(), |n| format!("did you mean `{n}`? ")),
        }
    }
}

/// Every registered variant, in a stable order.
pub fn list() -> Vec<EnvSpec> {
    FAMILIES.iter().flat_map(|f| f.variants()).collect()
}

/// Make `num_envs` instances of env `name`, seeded from `seed`.
pub fn make(
    name: &str,
    num_envs: usize,
    seed: u64,
    options: &EnvOptions,
) -> Result<Box<dyn VecEnv>, EnvError> {
    let (family, variant) = resolve(name)?;
    family.make_variant(variant, num_envs, seed, options)
}

/// The file a file-backed env reads its game from (`matrix:FILE.ron`, `repeated:FILE.ron`),
/// if `name` is one: such an env is known by that file's content, not its path.
pub fn game_file(name: &str) -> Option<&std::path::Path> {
    let variant = name.strip_prefix("matrix:").or_else(|| name.strip_prefix("repeated:"))?;
    matrix::is_game_file(variant).then(|| std::path::Path::new(variant))
}

/// The game behind a file-backed env `name`, as [`matrix::MatrixGame::canonical_bytes`]:
/// what the file means, not how it is written. `None` for any other env.
///
/// # Errors
/// The file cannot be read or is not a game.
pub fn game_file_content(name: &str) -> Result<Option<Vec<u8>>, EnvError> {
    let Some(file) = game_file(name) else { return Ok(None) };
    let variant = file.to_str().unwrap_or_default();
    Ok(Some(matrix::game(variant)?.canonical_bytes()))
}

/// Whether env names `a` and `b` name one env for a run's saved state: equal, or both a
/// game file of one family. A game file is known by its content, not its path: a resume
/// from another folder names the same file by another path, and the run record's content
/// hash (checked before any state is read) is what tells two games apart.
pub(crate) fn same_env_name(a: &str, b: &str) -> bool {
    let family = |n: &str| n.split(':').next().unwrap_or("").to_string();
    a == b || (game_file(a).is_some() && game_file(b).is_some() && family(a) == family(b))
}

/// A scripted episode: `{"env": NAME, "reset": {...}, "actions": [[a0, a1], ...]}`.
/// `reset` pins every random draw of the episode; its fields are the family's own.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayScript {
    /// Registry name of the env.
    pub env: String,
    /// Family-specific pins for the random draws.
    #[serde(default)]
    pub reset: serde_json::Value,
    /// Joint actions, one per step.
    pub actions: Vec<[i64; NUM_AGENTS]>,
}

/// One line of `rpgc env replay` output.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReplayRecord {
    /// Step index; 0 is the reset.
    pub t: usize,
    /// Both seats' observations.
    pub obs: [Vec<f32>; NUM_AGENTS],
    /// Both seats' legal masks.
    pub legal: [Vec<bool>; NUM_AGENTS],
    /// Reward of the step (absent at reset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward: Option<[f32; NUM_AGENTS]>,
    /// Shaping reward (Overcooked only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shaped_reward: Option<[f32; NUM_AGENTS]>,
    /// Whether the step ended the episode (absent at reset).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub done: Option<bool>,
    /// ASCII frame, with `--render`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<String>,
}

impl ReplayRecord {
    /// The record of `game`'s current state after step `t` (`outcome` is `None` at reset).
    pub fn of<G: Game>(game: &G, t: usize, outcome: Option<StepOutcome>, render: bool) -> Self {
        let spec = game.spec();
        let obs = std::array::from_fn(|agent| {
            let mut row = vec![0.0; spec.obs_dim];
            game.write_obs(agent, &mut row);
            row
        });
        let legal = std::array::from_fn(|agent| {
            let mut row = vec![false; spec.num_actions];
            game.write_legal(agent, &mut row);
            row
        });
        ReplayRecord {
            t,
            obs,
            legal,
            reward: outcome.map(|o| o.reward),
            shaped_reward: if spec.default_shaped_reward_factor != 0.0 {
                outcome.map(|o| o.shaped_reward)
            } else {
                None
            },
            done: outcome.map(|o| o.done),
            frame: render.then(|| game.render()),
        }
    }
}

/// Check a scripted joint action against the legal masks of the state it is played in.
pub fn check_action(
    t: usize,
    actions: [i64; NUM_AGENTS],
    legal: &[Vec<bool>; NUM_AGENTS],
) -> Result<[usize; NUM_AGENTS], EnvError> {
    let mut joint = [0usize; NUM_AGENTS];
    for seat in 0..NUM_AGENTS {
        let a = actions[seat];
        let n = legal[seat].len();
        if a < 0 || a as usize >= n {
            return Err(EnvError::Replay(format!(
                "step {}: action {a} of seat {seat} is out of range (0..{n})",
                t + 1
            )));
        }
        if !legal[seat][a as usize] {
            return Err(EnvError::Replay(format!(
                "step {}: action {a} of seat {seat} is illegal in that state",
                t + 1
            )));
        }
        joint[seat] = a as usize;
    }
    Ok(joint)
}

/// Play `actions` from `game`'s current state, recording the reset and every step, and stop
/// at the first done. Each action is checked against the legal masks of the state it is
/// played in; `advance` applies it (with the family's pinned draws, if any).
pub fn record_episode<G: Game>(
    mut game: G,
    actions: &[[i64; NUM_AGENTS]],
    render: bool,
    mut advance: impl FnMut(&mut G, usize, [usize; NUM_AGENTS]) -> Result<StepOutcome, EnvError>,
) -> Result<Vec<ReplayRecord>, EnvError> {
    let mut records = vec![ReplayRecord::of(&game, 0, None, render)];
    for (t, &joint) in actions.iter().enumerate() {
        let joint = check_action(t, joint, &records[t].legal)?;
        let outcome = advance(&mut game, t, joint)?;
        records.push(ReplayRecord::of(&game, t + 1, Some(outcome), render));
        if outcome.done {
            break;
        }
    }
    Ok(records)
}

/// Replay a scripted episode, stopping at the first done.
pub fn replay(script: &ReplayScript, render: bool) -> Result<Vec<ReplayRecord>, EnvError> {
    let (family, variant) = resolve(&script.env)?;
    family.replay(variant, script, render)
}

/// A fresh episode of env `name` to watch or play ([`Family::live`]): its reset drawn from
/// `rng` as training draws it, its draws kept as the pins of a replay script.
pub fn live(name: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn watch::Live>, EnvError> {
    let (family, variant) = resolve(name)?;
    family.live(variant, rng)
}

/// Parse the text of replay script `path` (errors name it).
pub fn parse_replay(text: &str, path: &std::path::Path) -> Result<ReplayScript, EnvError> {
    serde_json::from_str(text)
        .map_err(|e| EnvError::File { path: path.display().to_string(), reason: e.to_string() })
}

/// Read a replay script file through [`crate::io`]'s capped reader.
pub fn read_replay(path: &std::path::Path) -> Result<ReplayScript, EnvError> {
    let text = crate::io::read_text(path, crate::io::MAX_INPUT_BYTES)
        .map_err(|e| EnvError::Input(Box::new(e)))?;
    parse_replay(&text, path)
}

/// Read a replay script file and replay it.
pub fn replay_file(path: &std::path::Path, render: bool) -> Result<Vec<ReplayRecord>, EnvError> {
    replay_named(&read_replay(path)?, path, render)
}

/// [`replay`] of the script read from `path`, its errors naming that file: an unknown env,
/// a bad option, a bad reset pin or an illegal action is a fault of the script, and the
/// user needs to know which file to fix. Errors of other files (a matrix game file the
/// script's env names) keep their own file's name.
pub fn replay_named(
    script: &ReplayScript,
    path: &std::path::Path,
    render: bool,
) -> Result<Vec<ReplayRecord>, EnvError> {
    replay(script, render).map_err(|e| {
        let reason = match e {
            EnvError::File { .. } | EnvError::Input(_) => return e,
            EnvError::Unknown { name, hint, .. } => {
                let hint = hint.trim_end();
                let hint = if hint.is_empty() {
                    " (`rpgc env list` lists them)".to_string()
                } else {
                    format!("; {hint}")
                };
                format!("env: unknown environment `{name}`{hint}")
            }
            EnvError::Replay(reason) => reason,
            other => other.to_string(),
        };
        EnvError::File { path: path.display().to_string(), reason }
    })
}

/// The warning for a script with actions after its episode ended: a replay stops at the
/// first done, so they were never played (`records` is the replay of `script`).
pub fn unplayed_actions(script: &ReplayScript, records: &[ReplayRecord]) -> Option<String> {
    let played = records.len().saturating_sub(1);
    let left = script.actions.len().checked_sub(played).filter(|&n| n > 0)?;
    Some(format!(
        "the episode ended (done) at step {played}; the {left} action{} after it, from step {}, \
         {} not played",
        if left == 1 { "" } else { "s" },
        played + 1,
        if left == 1 { "was" } else { "were" }
    ))
}

/// The initial state of env `name` under `seed`, as an ASCII picture.
pub fn show(name: &str, seed: u64) -> Result<String, EnvError> {
    let mut env = make(name, 1, seed, &EnvOptions::new())?;
    env.reset();
    Ok(env.render(0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_split_at_the_first_colon() {
        assert_eq!(family::split_name("matrix:dir/x:y.ron"), ("matrix", "dir/x:y.ron"));
        assert_eq!(family::split_name("storm"), ("storm", ""));
        assert!(matches!(resolve("chess"), Err(EnvError::Unknown { .. })));
        let names: Vec<&str> = FAMILIES.iter().map(|f| f.name()).collect();
        assert_eq!(names, ["matrix", "repeated", "storm", "overcooked", "hanabi"]);
    }

    #[test]
    fn actions_after_the_done_are_reported_naming_the_step() {
        // A matrix episode is one step: the second and third joint actions are never played.
        let script: ReplayScript = parse_replay(
            r#"{"env": "matrix:demo", "actions": [[0, 0], [1, 1], [2, 0]]}"#,
            "s.json".as_ref(),
        )
        .unwrap();
        let records = replay(&script, false).unwrap();
        assert_eq!(records.len(), 2);
        let warning = unplayed_actions(&script, &records).unwrap();
        assert!(warning.contains("at step 1") && warning.contains("the 2 actions"), "{warning}");
        assert!(warning.contains("from step 2"), "{warning}");
        let whole = ReplayScript { actions: script.actions[..1].to_vec(), ..script.clone() };
        assert_eq!(unplayed_actions(&whole, &replay(&whole, false).unwrap()), None);
        let err = parse_replay("{\"env\": 3}", "bad.json".as_ref()).unwrap_err().to_string();
        assert!(err.starts_with("bad.json: "), "{err}");
    }

    #[test]
    fn out_of_range_and_illegal_replay_actions_are_errors() {
        let legal = [vec![true, false], vec![true, true]];
        assert_eq!(check_action(0, [0, 1], &legal).unwrap(), [0, 1]);
        assert!(check_action(0, [1, 0], &legal).is_err());
        assert!(check_action(0, [0, 2], &legal).is_err());
        assert!(check_action(0, [-1, 0], &legal).is_err());
    }
}
