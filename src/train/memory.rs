//! The one memory model of a run: what its networks, its rollouts with their loss tapes, and
//! its extra lookahead steps are estimated to need ([`Footprint`]), and what a cross-play
//! evaluation needs ([`evaluation_gib`]). The planner refuses a run with it before any run
//! dir is made, and the trainer refuses with the same figures before it allocates, so both
//! refuse the same runs for the same reason ([`MemoryError`]).

use std::fmt;

use crate::autodiff::sparse::MAX_SPARSE_DENSITY;
use crate::compile::Schedule;
use crate::env::{self, EnvSpec, NUM_AGENTS};
use crate::train::{Config, TrainError};

const GIB: f64 = (1u64 << 30) as f64;

/// Samples per rollout group (`rollout_len × num_envs`) from which a lookahead-1 schedule
/// streams its losses in chunks instead of holding one tape.
pub(crate) const STREAM_MIN_SAMPLES: usize = 32768;

/// The env's description and the non-zeros of a first observation of both seats, from one
/// env made with the config's seed and env options (rollouts keep sparse rows sparse).
pub(crate) fn probe(env_name: &str, config: &Config) -> Result<(EnvSpec, usize), TrainError> {
    let mut probe = env::make(env_name, 1, config.seed, &config.rollout.env_options)?;
    let spec = probe.spec().clone();
    let nnz = probe.reset().obs.iter().filter(|v| **v != 0.0).count();
    Ok((spec, nnz))
}

/// What a run is estimated to hold at once, in GiB, by part.
#[derive(Clone, Debug, PartialEq)]
pub struct Footprint {
    /// Every policy's parameters, gradients, two optimizer moments and the lookahead's
    /// starting copy, plus per lookahead step the stepped parameters and their gradient on
    /// the tape; every group's critic with its gradients and moments.
    pub networks_gib: f64,
    /// One step's rollouts (each group's feature rows of both seats) with the loss tapes
    /// that copy them.
    pub rollouts_gib: f64,
    /// Each lookahead step past the first rolls every group out again and keeps its tape.
    pub lookahead_gib: f64,
    what: Scaling,
    networks_what: Scaling,
}

impl Footprint {
    /// The footprint of `schedule` trained with `config` on an env described by `spec`,
    /// whose first observation (both seats) has `first_obs_nnz` non-zeros.
    pub fn of(schedule: &Schedule, config: &Config, spec: &EnvSpec, first_obs_nnz: usize) -> Self {
        let features =
            spec.obs_dim + if config.network.append_legal { spec.num_actions } else { 0 };
        let lookahead = config.optimizer.lookahead as f64;
        let policy = mlp_params(features, &config.network.hidden, spec.num_actions);
        let critic = mlp_params(NUM_AGENTS * features, &config.network.hidden, 1);
        let agents = schedule.agents.len() as f64;
        let groups = schedule.groups.len();
        let networks_gib =
            4.0 * (agents * policy * (5.0 + 3.0 * lookahead) + groups as f64 * critic * 5.0) / GIB;

        // Each group stores both seats' feature rows of T·B samples (sparse rows when the
        // observations are mostly zeros), and a group with a switch step holds them densely
        // twice (the policies' and the critic's view): the dominant memory cost of a run.
        // One-tape losses copy them into every loss's tape on top (measured on dense
        // Overcooked rows: 4.4× the rollouts' size); streamed losses (big groups, lookahead
        // 1) hold a few chunks' tapes (measured 2.2×).
        let rollout_len = config.rollout.rollout_len.unwrap_or(spec.episode_len).max(1);
        let num_envs = config.rollout.num_envs;
        let held = groups + schedule.groups.iter().filter(|g| g.has_switch()).count();
        let streamed =
            rollout_len * num_envs >= STREAM_MIN_SAMPLES && config.optimizer.lookahead == 1;
        let copies = if streamed { 2.25 } else { 4.5 };
        let dense_row = 4.0 * features as f64;
        let nnz_row = first_obs_nnz as f64 / NUM_AGENTS as f64;
        let row_bytes = if nnz_row <= MAX_SPARSE_DENSITY * features as f64 {
            // Column index and value per non-zero, with room for denser states later on
            // (measured on Overcooked AD-RPG at 512 envs: 2.8 GB against 3.0 estimated).
            (8.0 * 1.5 * nnz_row + 8.0).min(dense_row)
        } else {
            dense_row
        };
        let samples = (held * rollout_len * num_envs) as f64;
        let rollouts_gib = copies * samples * NUM_AGENTS as f64 * row_bytes / GIB;

        // Per seat and sample of a further lookahead step: at least the activations (values
        // and gradients) and the action distribution.
        let hidden: f64 = config.network.hidden.iter().map(|&h| h as f64).sum();
        let per_sample =
            4.0 * (2.0 * hidden + 3.0 * spec.num_actions as f64) + spec.num_actions as f64;
        let step_samples = (groups * rollout_len * num_envs * NUM_AGENTS) as f64;
        let lookahead_gib = (lookahead - 1.0).max(0.0) * step_samples * per_sample / GIB;

        let env = spec.name.clone();
        let lookahead = config.optimizer.lookahead;
        Footprint {
            networks_gib,
            rollouts_gib,
            lookahead_gib,
            what: Scaling::Rollouts {
                env: env.clone(),
                groups: held,
                num_envs,
                rollout_len,
                lookahead,
            },
            networks_what: Scaling::Networks {
                env,
                policies: schedule.agents.len(),
                critics: groups,
                hidden: config.network.hidden.clone(),
                lookahead,
            },
        }
    }

    /// The whole estimate, in GiB.
    pub fn total_gib(&self) -> f64 {
        self.networks_gib + self.rollouts_gib + self.lookahead_gib
    }

    /// Refuses a footprint over `max_gib`, naming what to lower: the networks when they alone
    /// do not fit, the rollouts and lookahead otherwise.
    pub fn check(&self, max_gib: f32) -> Result<(), MemoryError> {
        let limit = f64::from(max_gib);
        if self.networks_gib > limit {
            let what = self.networks_what.clone();
            return Err(MemoryError { what, need_gib: self.networks_gib, max_gib });
        }
        if self.total_gib() > limit {
            return Err(MemoryError {
                what: self.what.clone(),
                need_gib: self.total_gib(),
                max_gib,
            });
        }
        Ok(())
    }
}

/// GiB that `rpgc eval` needs for `num_envs` parallel episodes of `spec` per pair, each seat's
/// features and action distribution kept for the episode.
pub fn evaluation_gib(spec: &EnvSpec, num_envs: usize) -> f64 {
    let per_env = spec.episode_len.max(1) as f64
        * NUM_AGENTS as f64
        * (4.0 * (spec.obs_dim + 3 * spec.num_actions) as f64 + spec.num_actions as f64);
    num_envs as f64 * per_env / GIB
}

/// Refuses an evaluation of `num_envs` parallel episodes of `spec` that needs more than
/// `max_gib`.
pub fn check_evaluation(spec: &EnvSpec, num_envs: usize, max_gib: f32) -> Result<(), MemoryError> {
    let need_gib = evaluation_gib(spec, num_envs);
    if need_gib > f64::from(max_gib) {
        let what = Scaling::Evaluation { env: spec.name.clone(), num_envs };
        return Err(MemoryError { what, need_gib, max_gib });
    }
    Ok(())
}

/// Parameters of an MLP `input → hidden… → output`.
fn mlp_params(input: usize, hidden: &[usize], output: usize) -> f64 {
    let mut widths = vec![input as f64];
    widths.extend(hidden.iter().map(|&h| h as f64));
    widths.push(output as f64);
    widths.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
}

/// What a refused estimate scales with.
#[derive(Clone, Debug, PartialEq)]
pub enum Scaling {
    /// The networks alone.
    Networks {
        /// The env.
        env: String,
        /// Policies of the schedule.
        policies: usize,
        /// Critics (one per rollout group).
        critics: usize,
        /// Hidden widths.
        hidden: Vec<usize>,
        /// Lookahead steps.
        lookahead: usize,
    },
    /// The rollouts, their loss tapes and the lookahead's further steps.
    Rollouts {
        /// The env.
        env: String,
        /// Rollout groups held (a group with a switch step counts twice).
        groups: usize,
        /// Envs per group.
        num_envs: usize,
        /// Steps per rollout.
        rollout_len: usize,
        /// Lookahead steps.
        lookahead: usize,
    },
    /// A cross-play evaluation's parallel episodes.
    Evaluation {
        /// The env.
        env: String,
        /// Parallel episodes per pair.
        num_envs: usize,
    },
}

impl Scaling {
    /// What to lower.
    fn remedy(&self) -> &'static str {
        match self {
            Scaling::Networks { .. } => "lower `hidden` or `lookahead`",
            Scaling::Rollouts { .. } => "lower `num_envs`, `rollout_len`, `lookahead` or `hidden`",
            Scaling::Evaluation { .. } => "lower --envs",
        }
    }
}

impl fmt::Display for Scaling {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Scaling::Networks { env, policies, critics, hidden, lookahead } => write!(
                f,
                "{policies} policies and {critics} critics of widths {hidden:?} on `{env}` \
                 (lookahead {lookahead})"
            ),
            Scaling::Rollouts { env, groups, num_envs, rollout_len, lookahead } => write!(
                f,
                "`{env}` with {groups} rollout groups of {num_envs} envs × {rollout_len} steps \
                 and lookahead {lookahead}"
            ),
            Scaling::Evaluation { env, num_envs } => {
                write!(f, "cross-play of {num_envs} parallel `{env}` episodes")
            }
        }
    }
}

/// A run or evaluation estimated to need more memory than `max_memory_gib` allows.
#[derive(Clone, Debug, PartialEq, thiserror::Error, miette::Diagnostic)]
#[error(
    "{what} needs about {need_gib:.1} GiB (more than `max_memory_gib` = {max_gib}); {}, or \
     raise `max_memory_gib`",
    what.remedy()
)]
#[diagnostic(code(rpgc::train::memory))]
pub struct MemoryError {
    /// What the estimate scales with.
    pub what: Scaling,
    /// The estimate, in GiB.
    pub need_gib: f64,
    /// The limit (`max_memory_gib`).
    pub max_gib: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::{builtin_source, compile_source};

    fn schedule(name: &str) -> Schedule {
        compile_source(name, builtin_source(name).unwrap(), &[]).unwrap()
    }

    fn spec_of(env: &str) -> EnvSpec {
        env::make(env, 1, 0, &Default::default()).unwrap().spec().clone()
    }

    #[test]
    fn mlp_parameter_counts_match_a_hand_count() {
        // 2→3: 6 weights + 3 biases; 3→4: 12 + 4; 4→1: 4 + 1.
        assert_eq!(mlp_params(2, &[3, 4], 1), 30.0);
        assert_eq!(mlp_params(5, &[], 2), 12.0);
    }

    #[test]
    fn a_footprint_adds_up_its_parts_by_hand() {
        // matrix:demo is 3 actions, an observation of `obs_dim` dense values; sp has one
        // agent and one group without a switch step.
        let spec = spec_of("matrix:demo");
        let mut config = Config::defaults("matrix", 0.0);
        config.network.hidden = vec![4];
        config.network.append_legal = false;
        config.rollout.num_envs = 8;
        config.rollout.rollout_len = Some(2);
        config.optimizer.lookahead = 3;
        let sp = schedule("sp");
        let (f, a) = (spec.obs_dim as f64, spec.num_actions as f64);
        let nnz = 2 * spec.obs_dim; // dense
        let fp = Footprint::of(&sp, &config, &spec, nnz);
        let policy = f * 4.0 + 4.0 + 4.0 * a + a;
        let critic = 2.0 * f * 4.0 + 4.0 + 4.0 + 1.0;
        assert_eq!(fp.networks_gib, 4.0 * (policy * (5.0 + 9.0) + critic * 5.0) / GIB);
        // 16 samples × 2 seats × 4 bytes × f, 4.5 copies (one tape at lookahead 3).
        assert_eq!(fp.rollouts_gib, 4.5 * 16.0 * 2.0 * 4.0 * f / GIB);
        // 2 further steps × 32 seat-samples × (4·(2·4 + 3a) + a) bytes.
        assert_eq!(fp.lookahead_gib, 2.0 * 32.0 * (4.0 * (8.0 + 3.0 * a) + a) / GIB);
        assert_eq!(fp.total_gib(), fp.networks_gib + fp.rollouts_gib + fp.lookahead_gib);
    }

    #[test]
    fn the_guard_names_the_networks_when_they_alone_do_not_fit() {
        let (schedule, spec) = (schedule("ad_rpg"), spec_of("matrix:demo"));
        let config = Config::defaults("matrix", 0.0);
        assert!(Footprint::of(&schedule, &config, &spec, 2).check(8.0).is_ok());
        let mut wide = config.clone();
        wide.network.hidden = vec![100_000, 100_000];
        let err = Footprint::of(&schedule, &wide, &spec, 2).check(8.0).unwrap_err();
        assert!(matches!(err.what, Scaling::Networks { .. }), "{err}");
        let text = err.to_string();
        assert!(text.contains("hidden") && text.contains("max_memory_gib"), "{text}");
        let mut deep = config.clone();
        deep.optimizer.lookahead = 1_000_000;
        let err = Footprint::of(&schedule, &deep, &spec, 2).check(8.0).unwrap_err();
        assert!(err.to_string().contains("lookahead"), "{err}");
        let mut paper = config;
        paper.optimizer.lookahead = 8;
        assert!(Footprint::of(&schedule, &paper, &spec, 2).check(8.0).is_ok());
    }

    #[test]
    fn the_guard_names_the_rollouts_when_the_batch_does_not_fit() {
        let (schedule, spec) = (schedule("ad_rpg"), spec_of("storm"));
        let mut config = Config::defaults("storm", 0.0);
        let nnz = 2 * spec.obs_dim / 20;
        assert!(Footprint::of(&schedule, &config, &spec, nnz).check(8.0).is_ok());
        config.rollout.num_envs = 1 << 20;
        let err = Footprint::of(&schedule, &config, &spec, nnz).check(8.0).unwrap_err();
        assert!(matches!(err.what, Scaling::Rollouts { num_envs: 1_048_576, .. }), "{err}");
        assert!(err.to_string().contains("num_envs"), "{err}");
    }

    #[test]
    fn evaluation_memory_scales_with_envs() {
        let storm = spec_of("storm");
        assert!(check_evaluation(&storm, 1024, 8.0).is_ok());
        assert_eq!(evaluation_gib(&storm, 2048), 2.0 * evaluation_gib(&storm, 1024));
        let err = check_evaluation(&storm, 1_000_000_000, 8.0).unwrap_err();
        assert!(err.to_string().contains("--envs"), "{err}");
    }
}
