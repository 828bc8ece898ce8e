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
//! One file per concern: [`policy`] (network shapes, logits on a rollout), [`advantage`]
//! (GAE, normalization), [`buffer`] (the rollout buffer and its sparse cache), [`layout`]
//! (the buffers' offsets), [`features`] (feature rows), [`collect`](mod@collect) (stepping
//! the envs), [`switch`] (groups with a switch step: mixed play) and [`critic`] (values and
//! the value loss).

pub mod advantage;
pub mod buffer;
pub mod collect;
pub mod critic;
pub mod features;
pub mod layout;
pub mod policy;
pub mod switch;

pub use advantage::{gae, normalize, Discount};
pub use buffer::{EpisodeCarry, ResumeError, Rollout};
pub use collect::{collect, cut_episodes_warning, Players, Start};
pub use critic::{critic_loss, critic_values};
pub use features::Features;
pub use layout::{Interleaved, SeatMajor};
pub use policy::{seat_logits, PolicyShape};
pub use switch::{switch_step, switching_critic_spec, SwitchClock, SwitchingSeats};

#[cfg(test)]
mod tests;
