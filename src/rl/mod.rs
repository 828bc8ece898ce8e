//! RL core: MLP policies with masked categorical heads, rollouts of one rollout group into
//! reusable buffers (tape-free forward passes), GAE, joint advantage normalization, and the
//! centralized critic (one value MLP per rollout group).
//!
//! A policy is an [`MlpSpec`](crate::nn::MlpSpec) whose input is an agent's feature row (its
//! observation, optionally followed by its legal mask as 0/1, as the paper's Hanabi agents
//! do) and whose outputs are logits; illegal actions get probability zero and are never
//! sampled. The critic of a group reads both seats' feature rows concatenated
//! (`[x_seat0; x_seat1]`, length 2F) and outputs one value per seat (2 outputs), because the
//! two seats' returns differ in adversarial and cross-play groups. Losses on these networks
//! are built on the [`crate::autodiff`] tape by the trainer; this module gives the data they
//! read.
//!
//! One file per concern: `policy` (network shapes, logits on a rollout), `advantage` (GAE,
//! normalization), `buffer` (the rollout buffer and its sparse cache), `layout` (the
//! buffers' offsets), `features` (feature rows), `collect` (stepping the envs), `switch`
//! (groups with a switch step: mixed play) and `critic` (values and the value loss).

pub(crate) mod advantage;
pub(crate) mod buffer;
pub(crate) mod collect;
pub(crate) mod critic;
pub(crate) mod features;
pub(crate) mod layout;
pub(crate) mod policy;
pub(crate) mod switch;

pub(crate) use advantage::normalize;
pub use buffer::{EpisodeCarry, Rollout};
pub(crate) use collect::cut_episodes_warning;
pub use collect::{collect, Players, Start};
pub use critic::{critic_loss, critic_values};
pub use features::Features;
pub use layout::Interleaved;
pub use policy::{seat_logits, PolicyShape};
pub(crate) use switch::switching_critic_spec;
pub use switch::{SwitchClock, SwitchingSeats};

#[cfg(test)]
mod tests;
