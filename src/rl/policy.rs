//! The network shapes of a run's agents and critics, and a policy's logits on a rollout's
//! rows (the one taped forward pass the losses share).

use crate::autodiff::Var;
use crate::env::NUM_AGENTS;
use crate::nn::{Activation, MlpSpec};

use super::Rollout;

/// The network shapes of every agent of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyShape {
    /// Discrete actions.
    pub actions: usize,
    /// Length of the feature row.
    pub features: usize,
    /// Hidden layer widths (policies and critics alike).
    pub hidden: Vec<usize>,
    /// Nonlinearity of the hidden layers.
    pub activation: Activation,
}

impl PolicyShape {
    /// The policy network.
    pub fn policy(&self) -> MlpSpec {
        MlpSpec::policy(self.features, &self.hidden, self.actions, self.activation)
    }

    /// The centralized critic: both seats' features in, one value per seat out.
    pub fn critic(&self) -> MlpSpec {
        MlpSpec {
            output: NUM_AGENTS,
            ..MlpSpec::value(NUM_AGENTS * self.features, &self.hidden, self.activation)
        }
    }
}

/// The policy's logits on `seat`'s feature rows of `rollout` (`T·B × A`) on the tape of
/// `params`: from sparse rows when they are sparse enough, with no dense copy of the rollout
/// on the tape, and from the rollout's own pass when it was kept at these parameter values.
/// The same numbers as `spec.forward(params, tape.leaf(r.seat_features(seat)))`.
pub fn seat_logits<'t>(
    spec: &MlpSpec,
    params: &[Var<'t, f32>],
    rollout: &Rollout,
    seat: usize,
) -> Var<'t, f32> {
    match rollout.seat_rows(seat) {
        Some(rows) => spec.forward_sparse_known(params, &rows, rollout.known_policy(seat)),
        None => spec.forward(params, params[0].tape().leaf(rollout.seat_features(seat))),
    }
}
