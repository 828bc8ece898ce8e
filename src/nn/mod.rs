//! Neural networks on the autodiff tape: MLPs, the masked categorical policy head, and
//! differentiable optimizers.
//!
//! - [`MlpSpec`] describes a network (`input → hidden… → output`, tanh or relu, orthogonal
//!   init with gain √2 and `head_gain` on the last layer: 0.01 for policies, 1 for values).
//!   Parameters are a [`Params`]: a flat, ordered list of `(name, Array2)` pairs
//!   (`layers.{i}.weight` is `fan_in × fan_out`, `layers.{i}.bias` is `1 × fan_out`), which is
//!   what checkpoints save; [`MlpSpec::check`] validates a loaded list with a typed error.
//! - [`MlpSpec::forward`] runs on the tape from any parameter tensors (leaves from
//!   [`Params::to_tape`] or the output of a lookahead step); [`MlpSpec::forward_plain`] is the
//!   tape-free rollout path with reusable buffers and exactly the same numbers. Both take a
//!   sparse first layer when at most 1/8 of the inputs are non-zero (Overcooked, STORM);
//!   [`MlpSpec::forward_sparse`] and [`MlpSpec::forward_plain_sparse`] start from sparse rows.
//! - [`categorical`]: masked log-probabilities, the log-prob of taken actions, entropy,
//!   probabilities, and sampling.
//! - [`optim`]: SGD, optimistic GD, Adam and clip-by-global-norm as pure functions over
//!   [`OptTensor`], implemented by `Array2` (ordinary steps) and [`Var`](crate::autodiff::Var)
//!   (differentiable lookahead steps); both give bit-identical values.
//!
//! # Example: a differentiable Adam lookahead through a policy
//! ```
//! use std::rc::Rc;
//! use ndarray::Array2;
//! use rand::SeedableRng;
//! use rand_chacha::ChaCha8Rng;
//! use rpgc::autodiff::Tape;
//! use rpgc::nn::{categorical, Activation, Adam, MlpSpec, Params};
//!
//! let spec = MlpSpec::policy(4, &[8, 8], 3, Activation::Tanh);
//! let base: Params<f64> = spec.init(&mut ChaCha8Rng::seed_from_u64(0));
//! let tape = Tape::new();
//! let theta = base.to_tape(&tape);
//! let obs = tape.leaf(Array2::from_shape_fn((5, 4), |(i, j)| (i as f64 - j as f64) * 0.3));
//! let legal = Rc::new(Array2::from_shape_fn((5, 3), |(i, j)| i != j)); // rows ≠ columns legal
//! let actions: Rc<[usize]> = Rc::from(vec![1, 0, 0, 1, 2]);
//! // A "manipulator" parameter φ weights the base agent's inner objective.
//! let phi = tape.leaf(Array2::from_elem((5, 1), 0.7));
//!
//! let logp = categorical::log_probs(spec.forward(&theta, obs), Some(&legal));
//! let inner = -(categorical::log_prob(logp, &actions) * phi).mean()
//!     - categorical::entropy(logp, Some(&legal)).mean().scale(0.01);
//! let grads = tape.grad(inner, &theta);
//! let adam = Adam::new(0.1);
//! let (theta2, _state) = adam.step(&theta, &grads, &adam.init(&theta));
//!
//! // The outer objective at the looked-ahead parameters, differentiated back to φ.
//! let logp2 = categorical::log_probs(spec.forward(&theta2, obs), Some(&legal));
//! let outer = categorical::log_prob(logp2, &actions).mean();
//! let dphi = tape.grad(outer, &[phi])[0];
//! assert!(dphi.value().iter().all(|v| v.is_finite() && *v != 0.0));
//! ```

pub mod categorical;
pub mod mlp;
pub mod optim;

pub use mlp::{Activation, KnownForward, MlpSpec, Params, Workspace};
pub use optim::{
    Adam, AdamState, OptState, OptTensor, OptimisticGd, OptimisticState, Optimizer, Sgd,
};

/// Errors from parameter lists and sampling (bad checkpoints, impossible masks).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error, miette::Diagnostic)]
pub enum NnError {
    /// A parameter list has the wrong number of tensors.
    #[error("expected {expected} parameter tensors, found {found}")]
    ParamCount {
        /// Expected count.
        expected: usize,
        /// Found count.
        found: usize,
    },
    /// A parameter is named differently from the network's layout.
    #[error("expected parameter `{expected}`, found `{found}`")]
    ParamName {
        /// Expected name.
        expected: String,
        /// Found name.
        found: String,
    },
    /// A parameter has the wrong shape.
    #[error("parameter `{name}` has shape {found:?}, expected {expected:?}")]
    ParamShape {
        /// Parameter name.
        name: String,
        /// Expected shape.
        expected: (usize, usize),
        /// Found shape.
        found: (usize, usize),
    },
    /// A row of log-probabilities has no action with positive probability.
    #[error("row {row} has no legal action to sample")]
    NoLegalAction {
        /// The row.
        row: usize,
    },
    /// The output buffer length differs from the number of rows.
    #[error("{rows} rows of log-probabilities but {out} output slots")]
    SampleRows {
        /// Rows.
        rows: usize,
        /// Output slots.
        out: usize,
    },
}
