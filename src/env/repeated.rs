//! The `repeated` family: a matrix game played `horizon` times in a row (option `horizon`,
//! default 3), the smallest games with more than one step.
//!
//! They are small enough that every trajectory can be enumerated (a 2×2 game over 3 steps has
//! 64), so the trainer's multi-step machinery (returns-to-go, GAE, Loaded DiCE weights over
//! several steps, episode resets, continuing episodes, critics) can be checked against exact
//! expectations on the same code path as STORM's.
//!
//! `repeated:NAME` plays the matrix family's built-in game `NAME`, `repeated:FILE.ron` a game
//! file in the matrix family's format. Each step pays the stage game's payoffs. Seat `s`
//! observes, with `A` the game's action count and `H` the horizon,
//! `[seat one-hot (2) | step one-hot (H) | its own last action (A) | its partner's last action (A)]`,
//! the last-action blocks zero at the first step; the legal mask is the stage game's.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::family::{replay_undrawn, ReplayResult};
use super::matrix::{self, MatrixGame};
use super::watch::{live_undrawn, Live, Shown};
use super::{
    EnvError, EnvOptions, EnvSpec, Family, Game, MakeRequest, ReplayScript, StepOutcome, VecEnv,
    Vectorized, NUM_AGENTS,
};

/// The horizon without the `horizon` option.
pub const DEFAULT_HORIZON: usize = 3;

/// The longest horizon the option accepts.
pub const MAX_HORIZON: usize = 64;

/// The built-in games registered under this family (every matrix game works by name).
const REGISTERED: [&str; 2] = ["coordination", "bach_stravinsky"];

/// A stage game repeated `horizon` times.
#[derive(Clone, Debug, PartialEq)]
pub struct RepeatedGame {
    spec: EnvSpec,
    stage: MatrixGame,
    horizon: usize,
    state: RepeatedState,
}

/// What changes during play: the step within the episode and the last joint action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RepeatedState {
    /// Steps played in this episode.
    pub step: usize,
    /// The last joint action of this episode (`None` at its first step).
    pub last: Option<[usize; NUM_AGENTS]>,
}

impl RepeatedGame {
    /// `stage` repeated `horizon` times (at least 1) under registry name `name`.
    pub fn new(name: &str, stage: MatrixGame, horizon: usize) -> Self {
        let actions = stage.spec().num_actions;
        let spec = EnvSpec {
            name: name.to_string(),
            obs_dim: NUM_AGENTS + horizon + 2 * actions,
            num_actions: actions,
            episode_len: horizon,
            default_shaped_reward_factor: 0.0,
        };
        RepeatedGame { spec, stage, horizon, state: RepeatedState::default() }
    }

    /// The stage game.
    pub fn stage(&self) -> &MatrixGame {
        &self.stage
    }

    /// Steps per episode.
    pub fn horizon(&self) -> usize {
        self.horizon
    }
}

impl Game for RepeatedGame {
    // A step is a table lookup, as in the matrix family.
    const MIN_ENVS_PER_TASK: usize = 1 << 20;

    type State = RepeatedState;

    fn state(&self) -> Self::State {
        self.state
    }

    fn set_state(&mut self, state: Self::State) -> Result<(), String> {
        if state.step >= self.horizon {
            return Err(format!("step {} is not below the horizon {}", state.step, self.horizon));
        }
        let in_range = |[r, c]: [usize; NUM_AGENTS]| {
            r < self.stage.actions_of(0) && c < self.stage.actions_of(1)
        };
        if state.last.is_some_and(|last| !in_range(last)) {
            return Err("the last joint action is out of range".into());
        }
        if (state.step == 0) != state.last.is_none() {
            return Err("a last joint action is held exactly after the first step".into());
        }
        self.state = state;
        Ok(())
    }

    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, _rng: &mut rand_chacha::ChaCha8Rng) {
        self.state = RepeatedState::default();
    }

    fn step(
        &mut self,
        actions: [usize; NUM_AGENTS],
        _rng: &mut rand_chacha::ChaCha8Rng,
    ) -> StepOutcome {
        self.state = RepeatedState { step: self.state.step + 1, last: Some(actions) };
        StepOutcome {
            reward: self.stage.payoff(actions[0], actions[1]),
            shaped_reward: [0.0; NUM_AGENTS],
            done: self.state.step == self.horizon,
            marked: false,
        }
    }

    fn write_obs(&self, agent: usize, out: &mut [f32]) {
        out.fill(0.0);
        out[agent] = 1.0;
        // A finished episode's state is reset before it is observed; clamp for safety.
        out[NUM_AGENTS + self.state.step.min(self.horizon - 1)] = 1.0;
        if let Some(last) = self.state.last {
            let a = self.spec.num_actions;
            let own = NUM_AGENTS + self.horizon;
            out[own + last[agent]] = 1.0;
            out[own + a + last[1 - agent]] = 1.0;
        }
    }

    fn write_legal(&self, agent: usize, out: &mut [bool]) {
        self.stage.write_legal(agent, out);
    }

    fn render(&self) -> String {
        let last = match self.state.last {
            Some([r, c]) => format!("last ({r}, {c})"),
            None => "first step".to_string(),
        };
        format!("{} step {}/{}, {last}\n", self.spec.name, self.state.step, self.horizon)
    }
}

/// The horizon `options` ask for, refusing every other key and values that are no whole
/// number in `1..=MAX_HORIZON`.
fn horizon(env: &str, options: &EnvOptions) -> Result<usize, EnvError> {
    let bad = |key: &str, reason: String| EnvError::BadOption {
        env: env.to_string(),
        key: key.to_string(),
        reason,
    };
    let mut horizon = DEFAULT_HORIZON;
    for (key, &value) in options {
        if key != "horizon" {
            return Err(bad(key, "the only option is `horizon`".to_string()));
        }
        let whole = value.fract() == 0.0 && (1.0..=MAX_HORIZON as f64).contains(&value);
        if !whole {
            return Err(bad(key, format!("must be a whole number from 1 to {MAX_HORIZON}")));
        }
        horizon = value as usize;
    }
    Ok(horizon)
}

/// The game `variant` names (a matrix game's name or file) at the horizon `options` give.
pub fn game(variant: &str, options: &EnvOptions) -> Result<RepeatedGame, EnvError> {
    let name = format!("repeated:{variant}");
    let stage = matrix::game(variant).map_err(|e| match e {
        EnvError::Unknown { .. } => {
            let known: Vec<String> = (matrix::Matrix.variants().into_iter())
                .map(|s| s.name.replacen("matrix:", "repeated:", 1))
                .chain(["repeated:FILE.ron".to_string()])
                .collect();
            EnvError::unknown(&name, &known)
        }
        other => other,
    })?;
    Ok(RepeatedGame::new(&name, stage, horizon(&name, options)?))
}

/// The `repeated` family.
pub struct RepeatedFamily;

impl Family for RepeatedFamily {
    fn name(&self) -> &'static str {
        "repeated"
    }

    fn variants(&self) -> Vec<EnvSpec> {
        let none = EnvOptions::new();
        REGISTERED.iter().filter_map(|v| game(v, &none).ok()).map(|g| g.spec).collect()
    }

    /// `horizon`: steps per episode.
    fn takes_options(&self) -> bool {
        true
    }

    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError> {
        Ok(Box::new(Vectorized::new(game(req.variant, req.options)?, req.num_envs, req.seed)))
    }

    /// No reset pins: the game draws nothing.
    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult {
        replay_undrawn(game(variant, &EnvOptions::new())?, &script.actions, render)
    }

    /// Watched through [`Shown`]'s defaults: the ASCII render as the picture.
    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError> {
        Ok(live_undrawn(game(variant, &EnvOptions::new())?, rng))
    }
}

/// No pictures of its own: [`Shown`]'s defaults.
impl Shown for RepeatedGame {}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(horizon: f64) -> EnvOptions {
        [("horizon".to_string(), horizon)].into_iter().collect()
    }

    #[test]
    fn seats_observe_the_step_and_the_last_joint_action_from_their_side() {
        let mut env = RepeatedFamily.make_variant("demo", 2, 0, &options(2.0)).unwrap();
        assert_eq!(env.spec().obs_dim, 2 + 2 + 2 * 3);
        let b = env.reset();
        let row =
            |b: &crate::env::Batch, e: usize, s: usize| b.obs.slice(ndarray::s![e, s, ..]).to_vec();
        assert_eq!(row(b, 0, 1), [0., 1., 1., 0., 0., 0., 0., 0., 0., 0.]);
        assert_eq!(b.legal.slice(ndarray::s![0, 1, ..]).to_vec(), [true, true, false]);
        // demo is common-payoff [[1, 0], [0.9, -1], [0, 1]].
        let b = env.step(&[1, 0, 2, 1]);
        assert_eq!(b.reward.column(0).to_vec(), [0.9, 1.0]);
        assert!(b.done.iter().all(|&d| !d));
        // Env 0 played (1, 0): seat 0 sees its own 1 then its partner's 0; seat 1 the mirror.
        assert_eq!(row(b, 0, 0), [1., 0., 0., 1., 0., 1., 0., 1., 0., 0.]);
        assert_eq!(row(b, 0, 1), [0., 1., 0., 1., 1., 0., 0., 0., 1., 0.]);
        let b = env.step(&[0, 0, 0, 1]);
        assert_eq!(b.reward.column(1).to_vec(), [1.0, 0.0]);
        assert!(b.done.iter().all(|&d| d));
        // Reset after the done: the first step's observation again.
        assert_eq!(row(b, 1, 0), [1., 0., 1., 0., 0., 0., 0., 0., 0., 0.]);
    }

    #[test]
    fn bad_options_and_states_are_refused_naming_the_cause() {
        for bad in [0.0, 1.5, 65.0, f64::NAN] {
            let err = RepeatedFamily.make_variant("demo", 1, 0, &options(bad)).err().unwrap();
            assert!(err.to_string().contains("horizon"), "{err}");
        }
        let other: EnvOptions = [("colors".to_string(), 3.0)].into_iter().collect();
        assert!(RepeatedFamily.make_variant("demo", 1, 0, &other).is_err());
        assert!(matches!(game("nope", &EnvOptions::new()), Err(EnvError::Unknown { .. })));
        let mut g = game("coordination", &EnvOptions::new()).unwrap();
        assert!(g.set_state(RepeatedState { step: 3, last: Some([0, 0]) }).is_err());
        assert!(g.set_state(RepeatedState { step: 1, last: Some([2, 0]) }).is_err());
        assert!(g.set_state(RepeatedState { step: 1, last: None }).is_err());
        assert!(g.set_state(RepeatedState { step: 2, last: Some([1, 0]) }).is_ok());
    }

    #[test]
    fn replay_plays_the_whole_horizon() {
        let actions = [[0, 0], [1, 1], [0, 1]];
        let recs =
            RepeatedFamily.replay_pins("coordination", &serde_json::Value::Null, &actions, false);
        let recs = recs.unwrap();
        let rewards: Vec<_> = recs.iter().filter_map(|r| r.reward).collect();
        assert_eq!(rewards, [[1.0, 1.0], [1.0, 1.0], [0.0, 0.0]]);
    }
}
