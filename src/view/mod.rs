//! Watching and playing trained agents: roll out two players (policies from run dirs, or a
//! person) on STORM, Overcooked or Hanabi, keep the episode as a replay script plus both
//! players' action probabilities, and show it as pictures drawn by code: PNG frames, an
//! animated GIF and a self-contained HTML viewer.
//!
//! `live` plays the game and keeps its random draws; `agent` and `human` take the seats;
//! `episode` records; `canvas`, `grid` and `cards` draw; `encode` and `html` write files.

pub mod agent;
pub mod canvas;
pub(crate) mod cards;
pub(crate) mod encode;
pub mod episode;
pub(crate) mod grid;
pub(crate) mod html;
pub(crate) mod human;
pub(crate) mod live;

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use agent::{Mode, Player, Policy};
pub use canvas::Canvas;
pub use episode::{play, Episode, StepRecord, StepsFile};
pub use live::State;

use crate::env::NUM_AGENTS;

impl From<crate::run::RunError> for ViewError {
    /// An agent a run does not have stays an agent error of play's.
    fn from(e: crate::run::RunError) -> Self {
        match e {
            crate::run::RunError::Agent(e) => ViewError::Source(e),
            other => ViewError::Run(other),
        }
    }
}

/// Why an episode could not be played or written.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum ViewError {
    /// A run dir or checkpoint could not be read.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Run(crate::run::RunError),
    /// The interpreter's pieces (a network, a rollout) failed.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] crate::train::TrainError),
    /// The env could not be made.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Env(#[from] crate::env::EnvError),
    /// A policy could not act.
    #[error("policy: {0}")]
    #[diagnostic(code(rpgc::play::policy))]
    Nn(#[from] crate::nn::NnError),
    /// The agents named cannot play together.
    #[error("{0}")]
    #[diagnostic(code(rpgc::play::agent))]
    Agent(String),
    /// An agent argument is not `RUN[:AGENT]` or names no agent of its run.
    #[error(transparent)]
    #[diagnostic(code(rpgc::play::agent))]
    Source(#[from] crate::run::AgentError),
    /// The env has no pictures or no live play here.
    #[error("{0}")]
    #[diagnostic(code(rpgc::play::unsupported))]
    Unsupported(String),
    /// The person at the terminal stopped or the terminal failed.
    #[error("human seat: {0}")]
    #[diagnostic(code(rpgc::play::input))]
    Input(String),
    /// A file could not be written.
    #[error("{path}: {reason}")]
    #[diagnostic(code(rpgc::play::io))]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        reason: String,
    },
}

impl From<crate::io::WriteError> for ViewError {
    fn from(e: crate::io::WriteError) -> Self {
        ViewError::Io { path: e.path, reason: e.reason }
    }
}

impl ViewError {
    /// An I/O error naming `path`.
    pub fn io(path: &Path, reason: impl ToString) -> Self {
        ViewError::Io { path: path.display().to_string(), reason: reason.to_string() }
    }
}

/// What a picture shows besides the state: each seat's return so far.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Caption {
    /// The sum of the game's rewards per seat up to this state.
    pub returns: [f32; NUM_AGENTS],
}

/// The picture of `state`.
pub fn draw(state: &State, caption: &Caption) -> Canvas {
    match state {
        State::Storm(g) => grid::draw_storm(g, caption),
        State::Overcooked(g) => grid::draw_overcooked(g, caption),
        State::Hanabi(g) => cards::draw_hanabi(g),
    }
}

/// The names of the actions of `state`'s game, by index.
pub fn action_names(state: &State) -> Vec<String> {
    match state {
        State::Storm(_) => {
            ["turn left", "turn right", "forward", "zap", "stay"].map(String::from).to_vec()
        }
        State::Overcooked(_) => {
            ["up", "down", "right", "left", "stay", "interact"].map(String::from).to_vec()
        }
        State::Hanabi(game) => {
            let r = game.rules();
            let mut names: Vec<String> =
                (1..=r.hand_size).map(|s| format!("discard {s}")).collect();
            names.extend((1..=r.hand_size).map(|s| format!("play {s}")));
            names.extend((0..r.colors).map(|c| {
                let label = r.card_label((c * r.ranks) as u8);
                format!("hint {}", &label[..1])
            }));
            names.extend((1..=r.ranks).map(|n| format!("hint {n}")));
            names.push("no-op".to_string());
            names
        }
    }
}

/// Time per frame in the GIF and the viewer, in hundredths of a second: long Overcooked
/// episodes play fast, Hanabi turns slowly enough to read.
pub fn frame_delay_cs(state: &State) -> u16 {
    match state {
        State::Storm(_) => 30,
        State::Overcooked(_) => 8,
        State::Hanabi(_) => 120,
    }
}

impl Episode {
    /// The picture of every state, the reset first, with the returns so far.
    pub fn frames(&self) -> Vec<Canvas> {
        let mut caption = Caption::default();
        let mut frames = Vec::with_capacity(self.states.len());
        for (k, state) in self.states.iter().enumerate() {
            if k > 0 {
                for (r, x) in caption.returns.iter_mut().zip(self.steps.steps[k - 1].reward) {
                    *r += x;
                }
            }
            frames.push(draw(state, &caption));
        }
        frames
    }

    /// Write the animated GIF of the episode to `path`.
    pub fn write_gif(&self, path: &Path, frames: &[Canvas]) -> Result<(), ViewError> {
        let delay = self.states.first().map_or(10, frame_delay_cs);
        let bytes = encode::gif(frames, delay).map_err(|e| ViewError::io(path, e))?;
        Ok(crate::io::write_atomic(path, &bytes)?)
    }

    /// Write the HTML viewer of the episode to `path`.
    pub fn write_html(&self, path: &Path, title: &str, frames: &[Canvas]) -> Result<(), ViewError> {
        let delay_ms = 10 * u32::from(self.states.first().map_or(10, frame_delay_cs));
        let page =
            html::page(title, &self.steps, frames, delay_ms).map_err(|e| ViewError::io(path, e))?;
        Ok(crate::io::write_atomic(path, page.as_bytes())?)
    }

    /// Write every frame as `dir/step-NNNN.png`.
    pub fn write_pngs(&self, dir: &Path, frames: &[Canvas]) -> Result<(), ViewError> {
        std::fs::create_dir_all(dir).map_err(|e| ViewError::io(dir, e))?;
        for (t, frame) in frames.iter().enumerate() {
            let path = dir.join(format!("step-{t:04}.png"));
            let bytes = encode::png(frame).map_err(|e| ViewError::io(&path, e))?;
            crate::io::write_atomic(&path, &bytes)?;
        }
        Ok(())
    }
}

/// Load the two players `RUN[:AGENT]` (seat 0, seat 1), checking they share an env.
pub fn load_pair(
    sources: [&str; NUM_AGENTS],
    mode: Mode,
) -> Result<[Policy; NUM_AGENTS], ViewError> {
    let load = |s: &str| Policy::load(&s.parse()?, mode);
    let pair = [load(sources[0])?, load(sources[1])?];
    if pair[0].env != pair[1].env {
        return Err(ViewError::Agent(format!(
            "{} was trained on `{}`, {} on `{}`",
            pair[0].label, pair[0].env, pair[1].label, pair[1].env
        )));
    }
    Ok(pair)
}

/// The RNG streams of episode `k` under `seed`: the env's draws, then the players'.
pub fn episode_rngs(seed: u64, k: u64) -> (ChaCha8Rng, ChaCha8Rng) {
    let mut env = ChaCha8Rng::seed_from_u64(seed);
    env.set_stream(2 * k);
    let mut act = ChaCha8Rng::seed_from_u64(seed);
    act.set_stream(2 * k + 1);
    (env, act)
}

/// Episode `k` under `seed` (the streams of [`episode_rngs`]) of a loaded pair, seat 0 first:
/// the same `(seed, k)` plays the same episode again.
pub fn play_pair(pair: &mut [Policy; NUM_AGENTS], seed: u64, k: u64) -> Result<Episode, ViewError> {
    let env = pair[0].env.clone();
    let (mut env_rng, mut act_rng) = episode_rngs(seed, k);
    let [a, b] = pair;
    play(&env, [a, b], &mut env_rng, &mut act_rng, |_, _| {})
}

/// One episode of agents `RUN[:AGENT]` (seat 0, seat 1) written as an animated GIF to
/// `path`: episode 0 under `seed`. Returns the episode, whose `steps.returns` a caption can
/// quote.
pub fn episode_gif(
    sources: [&str; NUM_AGENTS],
    seed: u64,
    mode: Mode,
    path: &Path,
) -> Result<Episode, ViewError> {
    let mut pair = load_pair(sources, mode)?;
    let episode = play_pair(&mut pair, seed, 0)?;
    episode.write_gif(path, &episode.frames())?;
    Ok(episode)
}
