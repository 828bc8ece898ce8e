//! Who sits in a seat: a trained policy read from a run dir (`RUN[:AGENT]`), acting greedily
//! or by sampling, or a person (`super::human`). Every player says what it would do with
//! which probability, so an episode file shows both agents' action distributions.

use ndarray::{Array2, ArrayView2};
use rand_chacha::ChaCha8Rng;

use super::live::State;
use super::ViewError;
use crate::nn::categorical;
use crate::run::{AgentSource, TrainedPolicy};

/// How a policy picks its action.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// The most probable legal action (the lowest index on ties).
    Greedy,
    /// A draw from the policy's distribution over legal actions.
    Sample,
}

/// What a player chose, and with which probabilities (`None` for a person).
#[derive(Clone, Debug)]
pub struct Choice {
    /// The action.
    pub action: usize,
    /// The policy's probability of every action (0 for illegal ones).
    pub probs: Option<Vec<f32>>,
}

/// Anything that can take a seat.
pub trait Player {
    /// A short name for pictures and files.
    fn label(&self) -> String;
    /// The action of `seat` in `state`, whose legal mask is `legal`.
    fn act(
        &mut self,
        state: &State,
        seat: usize,
        legal: &[bool],
        rng: &mut ChaCha8Rng,
    ) -> Result<Choice, ViewError>;
}

/// A trained policy network acting by a [`Mode`].
#[derive(Clone, Debug)]
pub struct Policy {
    /// `run/agent`.
    pub label: String,
    /// The env it was trained on.
    pub env: String,
    trained: TrainedPolicy,
    mode: Mode,
}

impl Policy {
    /// Read agent `source` (named, or the run's only kept agent) from its run dir
    /// ([`TrainedPolicy::load`]), to act by `mode`.
    ///
    /// # Errors
    /// An unreadable checkpoint, or no such agent (the error lists the agents there are).
    pub fn load(source: &AgentSource, mode: Mode) -> Result<Policy, ViewError> {
        let trained = TrainedPolicy::load(source)?;
        Ok(Policy { label: trained.label.clone(), env: trained.env.clone(), trained, mode })
    }

    /// The action probabilities in `state` for `seat` (0 on illegal actions).
    ///
    /// # Errors
    /// When the env's observation or action count is not the one the policy was trained on
    /// (a run trained with other env options).
    pub fn probs(&self, state: &State, seat: usize, legal: &[bool]) -> Result<Vec<f32>, ViewError> {
        let obs = state.obs(seat);
        let features = &self.trained.features;
        if obs.len() != features.obs_dim || legal.len() != features.actions {
            return Err(ViewError::Agent(format!(
                "{} was trained on observations of {} values and {} actions; `{}` has {} and {}",
                self.label,
                features.obs_dim,
                features.actions,
                state.spec().name,
                obs.len(),
                legal.len()
            )));
        }
        let obs = ArrayView2::from_shape((1, obs.len()), &obs).expect("one row");
        let legal = ArrayView2::from_shape((1, legal.len()), legal).expect("one row");
        Ok(self.probs_rows(obs, legal)?.row(0).to_vec())
    }

    /// Observation length the policy was trained on.
    pub fn obs_dim(&self) -> usize {
        self.trained.features.obs_dim
    }

    /// Action count the policy was trained on.
    pub fn num_actions(&self) -> usize {
        self.trained.features.actions
    }

    /// The action probabilities of `n` rows (0 on illegal actions): `obs` is `[n, obs_dim]`,
    /// `legal` `[n, actions]` (a row with no legal action gets NaN); [`TrainedPolicy::probs`].
    ///
    /// # Errors
    /// When the shapes are not the policy's.
    pub fn probs_rows(
        &self,
        obs: ArrayView2<'_, f32>,
        legal: ArrayView2<'_, bool>,
    ) -> Result<Array2<f32>, ViewError> {
        Ok(self.trained.probs(obs, legal)?)
    }
}

/// The action `mode` picks from `probs` (a policy's, 0 on illegal actions) among the legal
/// ones: the most probable (lowest index on ties), or a draw from `rng`; `None` when greedy
/// finds no legal action.
///
/// # Errors
/// When the probabilities cannot be sampled (none legal, or a policy gone non-finite).
pub fn choose(
    probs: &[f32],
    legal: &[bool],
    mode: Mode,
    rng: &mut ChaCha8Rng,
) -> Result<Option<usize>, crate::nn::NnError> {
    Ok(match mode {
        Mode::Greedy => greedy(probs, legal),
        Mode::Sample => {
            let lp = Array2::from_shape_fn((1, probs.len()), |(_, a)| probs[a].ln());
            let mut picked = [0usize];
            categorical::sample(lp.view(), rng, &mut picked)?;
            Some(picked[0])
        }
    })
}

impl Player for Policy {
    fn label(&self) -> String {
        self.label.clone()
    }

    fn act(
        &mut self,
        state: &State,
        seat: usize,
        legal: &[bool],
        rng: &mut ChaCha8Rng,
    ) -> Result<Choice, ViewError> {
        let probs = self.probs(state, seat, legal)?;
        let action = choose(&probs, legal, self.mode, rng)?;
        let action = action.ok_or_else(|| {
            ViewError::Agent(format!("seat {seat} has no legal action (a broken env)"))
        })?;
        Ok(Choice { action, probs: Some(probs) })
    }
}

/// The most probable legal action, the lowest index on ties.
fn greedy(probs: &[f32], legal: &[bool]) -> Option<usize> {
    let mut best: Option<usize> = None;
    for (a, (&p, &ok)) in probs.iter().zip(legal).enumerate() {
        if ok && best.is_none_or(|b| p > probs[b]) {
            best = Some(a);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_takes_the_most_probable_legal_action() {
        assert_eq!(greedy(&[0.2, 0.5, 0.3], &[true, true, true]), Some(1));
        assert_eq!(greedy(&[0.2, 0.5, 0.3], &[true, false, true]), Some(2));
        assert_eq!(greedy(&[0.5, 0.5], &[true, true]), Some(0));
        assert_eq!(greedy(&[0.5, 0.5], &[false, false]), None);
    }
}
