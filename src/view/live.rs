//! One game played live for watching: the state pictures are drawn from, with the random
//! draws it made kept as the pins a replay script (`rpgc env replay`) needs to play the same
//! episode again. What it knows of each game it asks the game's family
//! ([`crate::env::watch::Live`]).

use rand_chacha::ChaCha8Rng;

use super::canvas::Canvas;
use super::ViewError;
use crate::env::watch::{Caption, Live};
use crate::env::{EnvSpec, StepOutcome};

/// The state of one game being played, as pictures and players see it.
pub struct State(Box<dyn Live>);

impl Clone for State {
    fn clone(&self) -> Self {
        State(self.0.boxed_clone())
    }
}

impl std::fmt::Debug for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_tuple("State").field(&self.0.spec().name).finish()
    }
}

impl State {
    /// A fresh episode of env `name`, its reset drawn from `rng` exactly as training draws
    /// it.
    pub fn start(name: &str, rng: &mut ChaCha8Rng) -> Result<State, ViewError> {
        Ok(State(crate::env::live(name, rng)?))
    }

    /// The variant played.
    pub fn spec(&self) -> &EnvSpec {
        self.0.spec()
    }

    /// Seat `seat`'s observation.
    pub fn obs(&self, seat: usize) -> Vec<f32> {
        let mut out = vec![0.0; self.spec().obs_dim];
        self.0.write_obs(seat, &mut out);
        out
    }

    /// Seat `seat`'s legal-action mask.
    pub fn legal(&self, seat: usize) -> Vec<bool> {
        let mut out = vec![false; self.spec().num_actions];
        self.0.write_legal(seat, &mut out);
        out
    }

    /// The game's own ASCII picture.
    pub fn ascii(&self) -> String {
        self.0.render()
    }

    /// Play one joint action (legal for both seats), drawing from `rng` when the rules do.
    pub fn step(
        &mut self,
        joint: [usize; crate::env::NUM_AGENTS],
        rng: &mut ChaCha8Rng,
    ) -> StepOutcome {
        self.0.step(joint, rng)
    }

    /// The `reset` object of a replay script that plays this episode again.
    pub fn reset_pins(&self) -> serde_json::Value {
        self.0.reset_pins()
    }

    /// The names of the game's actions, by index.
    pub fn action_names(&self) -> Vec<String> {
        self.0.action_names()
    }

    /// The key a person types for each action, by index.
    pub fn keys(&self) -> Vec<String> {
        self.0.keys()
    }

    /// What a person in `seat` sees in the terminal.
    pub fn board(&self, seat: usize) -> String {
        self.0.board(seat)
    }

    /// The picture of the state.
    pub fn picture(&self, caption: &Caption) -> Canvas {
        self.0.picture(caption)
    }

    /// Time per frame of the GIF and the viewer, in hundredths of a second.
    pub fn frame_delay_cs(&self) -> u16 {
        self.0.frame_delay_cs()
    }
}
