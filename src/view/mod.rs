//! Watching and playing trained agents: roll out two players (policies from run dirs, or a
//! person) on any env, keep the episode as a replay script plus both players' action
//! probabilities, and show it as pictures drawn by code: PNG frames, an animated GIF and a
//! self-contained HTML viewer.
//!
//! `live` plays the game and keeps its random draws; `agent` and `human` take the seats;
//! `episode` records; `encode` and `html` write files. Everything that knows a game (its
//! pictures, keys, action names and replay pins) is the game family's, asked through
//! [`crate::env::watch`]: nothing here names a game.

pub mod agent;
pub(crate) mod encode;
pub mod episode;
pub(crate) mod html;
pub(crate) mod human;
pub(crate) mod live;

/// The raster pictures are drawn on (kept under this name for the view's callers).
pub use crate::env::watch::canvas;
/// What a picture shows besides the state.
pub use crate::env::watch::Caption;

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
            frames.push(state.picture(&caption));
        }
        same_size(frames)
    }

    /// Write the animated GIF of the episode to `path`.
    pub fn write_gif(&self, path: &Path, frames: &[Canvas]) -> Result<(), ViewError> {
        let delay = self.states.first().map_or(10, State::frame_delay_cs);
        let bytes = encode::gif(frames, delay).map_err(|e| ViewError::io(path, e))?;
        Ok(crate::io::write_atomic(path, &bytes)?)
    }

    /// Write the HTML viewer of the episode to `path`.
    pub fn write_html(&self, path: &Path, title: &str, frames: &[Canvas]) -> Result<(), ViewError> {
        let delay_ms = 10 * u32::from(self.states.first().map_or(10, State::frame_delay_cs));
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

/// `frames` on canvases of one size, the largest, each in the top-left corner: a GIF's frames
/// share one size, and a picture drawn from text (a game without pictures of its own) grows
/// with its longest line.
fn same_size(frames: Vec<Canvas>) -> Vec<Canvas> {
    let width = frames.iter().map(|f| f.width).max().unwrap_or(0);
    let height = frames.iter().map(|f| f.height).max().unwrap_or(0);
    (frames.into_iter())
        .map(|f| {
            if (f.width, f.height) == (width, height) {
                return f;
            }
            let mut c = Canvas::new(width, height, canvas::colour::BACKGROUND);
            for (row, line) in f.pixels.chunks(f.width.max(1)).enumerate() {
                c.pixels[row * width..][..line.len()].copy_from_slice(line);
            }
            c
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_of_other_sizes_are_padded_to_the_largest() {
        let frames = same_size(vec![Canvas::new(3, 2, 5), Canvas::new(2, 3, 6)]);
        assert!(frames.iter().all(|f| (f.width, f.height) == (3, 3)));
        assert_eq!(frames[0].pixels, [5, 5, 5, 5, 5, 5, 0, 0, 0]);
        assert_eq!(frames[1].pixels, [6, 6, 0, 6, 6, 0, 6, 6, 0]);
    }
}
