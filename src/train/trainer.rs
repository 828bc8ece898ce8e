//! The interpreter of a [`Schedule`]: one call of [`Trainer::update`] executes its phases.
//!
//! Every agent is an MLP policy ([`crate::nn::MlpSpec`], masked categorical head) and every
//! rollout group has a centralized value MLP. Rollouts use the tape-free forward pass; every
//! loss is built on the [`crate::autodiff`] tape:
//! - the base (inner) loss is Loaded DiCE: `s_t = log π_L(a_t) + log π_P(a_t)` where the
//!   partner's term is present (and carries gradient) only when the partner is the learner's
//!   manipulator, `W_t = λ_D·W_{t−1} + s_t` restarted at episode starts,
//!   `ratio_t = □(W_t) − □(W_t − s_t)`, loss `−mean(ratio·Â) − c_ent·mean(H)`, with the
//!   learner's weighted advantages normalized jointly over all its terms;
//! - a lookahead step is a step of the base optimizer on taped parameters,
//!   `θ_{k+1} = step(θ_k, grad(L_inner(θ_k, φ), θ_k))`, starting from the outer optimizer's
//!   state; steps after the first roll out again at the looked-ahead values;
//! - the manipulator loss is `−mean(□(log π_θ'(a))·Â)` over its base's actions in the outer
//!   rollouts (each term through one copy of the base, as base terms), differentiated back
//!   to φ through all lookahead steps, clipped to the global norm `manipulator_max_grad_norm`;
//! - base steps use `base_optimizer`, manipulator steps `manipulator_optimizer` and critic
//!   steps `critic_optimizer`, off the tape.
//!
//! [`Trainer::first_order_only`] detaches the inner gradients of the lookahead, so θ' no
//! longer depends on φ: the ablation the claims tests use to show the second-order term is
//! what makes RPG work.

mod episodes;
mod lookahead;
mod losses;
#[cfg(test)]
mod mixed_tests;
#[cfg(test)]
mod multistep_tests;
mod stream;
#[cfg(test)]
mod tests;

use std::time::Instant;

use ndarray::{Array2, ArrayView2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{Config, MaxGradNorm, Optimizer as OptimizerChoice};
use super::memory::Footprint;
use super::TrainError;
use crate::compile::{AgentId, GroupId, Part, Phase, Role, RolloutGroup, Schedule, SeriesKey};
use crate::env::{self, EnvSpec, VecEnv, NUM_AGENTS};
use crate::nn::{self, MlpSpec, NnError, OptState, Params, Workspace};
use crate::rl::{
    collect, critic_values, cut_episodes_warning, switching_critic_spec, Features, Players,
    PolicyShape, Rollout, Start, SwitchingSeats,
};
use episodes::UpdateStart;
use lookahead::Batching;
use losses::View;

/// What one update measured (one line of the run dir's metrics, [`crate::run::Dir::metrics`]).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct UpdateMetrics {
    /// Update index (0-based).
    pub update: usize,
    /// Seconds since the run (or the resumed run) started.
    // The defaults read a published run's metrics, which keep returns and steps alone.
    #[serde(default)]
    pub wall_s: f64,
    /// Mean episode return of both seats, per rollout group (`"seat0|seat1"`, inner/outer),
    /// from the group's latest rollout.
    pub returns: Vec<(SeriesKey, [f32; 2])>,
    /// Surrogate loss per learner (`−mean(log π · Â)` for bases, the weighted outer
    /// objective estimate for manipulators) and value loss per critic.
    #[serde(default)]
    pub losses: Vec<(String, f32)>,
    /// Gradient norm per learner step (manipulators before clipping).
    #[serde(default)]
    pub grad_norms: Vec<(String, f32)>,
    /// Mean policy entropy of each base in its base-step samples.
    #[serde(default)]
    pub entropy: Vec<(String, f32)>,
    /// Per manipulator: its gradient's norm after clipping (what the optimizer received).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clipped_grad_norms: Vec<(String, f32)>,
    /// Per manipulator: the norm of its step, `‖φ_new − φ_old‖`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub step_norms: Vec<(String, f32)>,
    /// Per manipulator: its step's norm over `manipulator_lr·√(parameters)`, the norm of a
    /// step that moves every parameter by the learning rate (a full Adam step): about 1 when
    /// the manipulator moves at its learning rate, far below when Adam's ε dominates its
    /// gradient's scale.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub relative_steps: Vec<(String, f32)>,
    /// Per manipulator: the first-order change of its objective its step predicts,
    /// `−∇φL·(φ_new − φ_old)` (its loss's gradient through the lookahead, before clipping):
    /// positive when the step serves its objective, 0 for a manipulator that does nothing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub predicted_gains: Vec<(String, f32)>,
    /// With `record_policies`: every agent's action probabilities in both seats at the
    /// env's reset state after this update (on a matrix game, the whole policy).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub policies: Vec<(String, [Vec<f32>; 2])>,
}

/// Seconds spent in each phase, summed over updates since the trainer was made (or
/// [`PhaseTimes::default`] was put back): what `rpgc bench train` prints. Kept out of
/// [`UpdateMetrics`], so metrics files stay the same bit for bit from run to run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PhaseTimes {
    /// Env rollouts with their critic values and advantages (inner, lookahead, outer, base).
    pub rollouts: f64,
    /// The differentiable lookahead steps (rollouts inside them excluded).
    pub lookahead: f64,
    /// The manipulators' gradients through the lookahead, and their step.
    pub manipulator: f64,
    /// The base step.
    pub base: f64,
    /// The critic step.
    pub critics: f64,
}

/// The trainer: networks, critics, optimizer states, env instances and rollout buffers.
pub struct Trainer {
    /// The compiled algorithm.
    pub schedule: Schedule,
    /// The resolved configuration.
    pub config: Config,
    /// Env registry name.
    pub env_name: String,
    /// Env description.
    pub env_spec: EnvSpec,
    /// Shapes of every network.
    pub shape: PolicyShape,
    /// How feature rows are made from observations.
    pub features: Features,
    /// The policy network of every agent.
    pub policy: MlpSpec,
    /// The critic network of a rollout group without a switch step (a group with one has a
    /// phase feature per seat besides: [`CriticState::spec`]).
    pub critic: MlpSpec,
    /// Updates done.
    pub update: usize,
    /// Detach the lookahead's inner gradients (no second-order term): an ablation, never a
    /// default.
    pub first_order_only: bool,
    /// Stream every loss in chunks of this many envs (the default streams groups of at
    /// least `STREAM_MIN_SAMPLES` samples by itself); set to compare the two paths.
    pub stream_chunk_envs: Option<usize>,
    /// Time spent per phase (not part of the run's results).
    pub times: PhaseTimes,
    /// Every agent's policy state, in the schedule's order of agents.
    pub(crate) agents: Vec<PolicyState>,
    /// Every rollout group's envs, last rollout and critic, in the schedule's order.
    pub(crate) groups: Vec<GroupState>,
    /// Where this update's inner groups started, for the groups that start from them
    /// (continued episodes).
    update_starts: Vec<UpdateStart>,
    started: Instant,
}

/// One agent's policy state: its parameters, its optimizer state, and the parameters the
/// lookahead stepped it to.
#[derive(Clone, Debug)]
pub(crate) struct PolicyState {
    /// Its current parameters.
    pub(crate) params: Params<f32>,
    /// The state of the optimizer of its role's step.
    pub(crate) opt: OptState<Array2<f32>>,
    /// θ' of this update's lookahead for a base the lookahead steps; its current
    /// parameters (copied when the lookahead block starts) for every other agent.
    pub(crate) looked_ahead: Params<f32>,
}

impl PolicyState {
    /// The parameters this agent plays in a rollout `at`.
    fn at(&self, at: At) -> &Params<f32> {
        match at {
            At::Current => &self.params,
            At::LookedAhead => &self.looked_ahead,
        }
    }
}

/// One rollout group's state: its envs (made on the first update, or restored), its last
/// rollout and its critic.
pub(crate) struct GroupState {
    pub(crate) envs: Option<Box<dyn VecEnv>>,
    pub(crate) rollout: Rollout,
    pub(crate) critic: CriticState,
}

/// A rollout group's centralized critic: its network, parameters and optimizer state.
#[derive(Clone, Debug)]
pub struct CriticState {
    /// The network (with a phase feature per seat in a group with a switch step).
    pub spec: MlpSpec,
    /// Its parameters.
    pub params: Params<f32>,
    /// Its `critic_optimizer` state.
    pub opt: OptState<Array2<f32>>,
}

/// Which parameters the seats of a rollout play.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum At {
    /// Every agent's current parameters.
    Current,
    /// The looked-ahead parameters of the lookahead's bases (the others' current ones).
    LookedAhead,
}

/// Which rollout of an update a group's random stream belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum RolloutStream {
    /// The inner rollouts that open the update.
    Inner,
    /// The inner rollouts again before lookahead step `k` (`k ≥ 1`).
    LookaheadStep(usize),
    /// The outer rollouts between the looked-ahead bases.
    Outer,
    /// The inner rollouts again before the base step.
    BaseAgain,
}

/// The largest lookahead step with a stream of its own (later steps share its stream).
const LAST_STREAMED_STEP: usize = 4000;

/// Tag of the inner rollouts of groups with a switch step, which are numbered among
/// themselves under it (a fixed convention of the random streams: seeded runs depend on it).
const TAG_SWITCHING_INNER: u64 = 4003;

impl RolloutStream {
    /// The stream's tag: bits 12 to 23 of the random stream's number.
    fn tag(self) -> u64 {
        match self {
            RolloutStream::Inner => 0,
            RolloutStream::LookaheadStep(k) => k.min(LAST_STREAMED_STEP) as u64,
            RolloutStream::Outer => 4001,
            RolloutStream::BaseAgain => 4002,
        }
    }
}

/// Most memory the rollouts' kept forward passes may take together
/// ([`Rollout::keep_forward_passes`]); past it (wide networks on many samples) the losses
/// compute their forward passes again instead of holding every group's.
const MAX_KEPT_PASS_BYTES: usize = 1 << 30;

/// Below this many samples per phase, rayon's wake-ups cost more than the work (matrix games).
const PARALLEL_MIN_SAMPLES: usize = 16384;

/// PPO's value clipping range.
const VALUE_CLIP: f32 = 0.2;

/// The value clipping range of the critic loss (`value_clip`, else PPO's).
pub(super) fn value_clip(config: &Config) -> f32 {
    config.clipping.value_clip.unwrap_or(VALUE_CLIP)
}

/// Random stream of agent `a`'s initial parameters (critics count down below the agents).
fn init_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(u64::MAX - stream);
    rng
}

/// How every rollout starts: from a reset, or where the group's last rollout left its envs.
fn rollout_start(config: &Config) -> Start {
    if config.rollout.continue_episodes {
        Start::Continue
    } else {
        Start::Reset
    }
}

/// `‖g‖₂` over every tensor.
fn global_norm(grads: &[Array2<f32>]) -> f32 {
    grads.iter().flat_map(|g| g.iter()).map(|v| v * v).sum::<f32>().sqrt()
}

/// `Err` naming `what` when a value is a NaN or an infinity.
fn ensure_finite(update: usize, what: &str, values: &[Array2<f32>]) -> Result<(), TrainError> {
    if values.iter().all(|v| v.iter().all(|x| x.is_finite())) {
        Ok(())
    } else {
        Err(TrainError::NonFinite { update, term: what.to_string() })
    }
}

impl Trainer {
    /// A fresh trainer: orthogonally initialized policies and critics, fresh optimizer states.
    pub fn new(schedule: Schedule, config: Config, env_name: &str) -> Result<Self, TrainError> {
        config.validate()?;
        schedule.validate()?;
        let (env_spec, probe_nnz) = crate::train::memory::probe(env_name, &config)?;
        let features = Features {
            obs_dim: env_spec.obs_dim,
            append_legal: config.network.append_legal,
            actions: env_spec.num_actions,
        };
        let shape = PolicyShape {
            actions: env_spec.num_actions,
            features: features.len(),
            hidden: config.network.hidden.clone(),
            activation: config.network.activation,
        };
        let rollout_len = config.rollout.rollout_len.unwrap_or(env_spec.episode_len).max(1);
        if let Some(w) =
            cut_episodes_warning(rollout_len, env_spec.episode_len, rollout_start(&config))
        {
            eprintln!("warning: {w}");
        }
        Footprint::of(&schedule, &config, &env_spec, probe_nnz).check(config.run.max_memory_gib)?;
        let policy = shape.policy();
        let critic = shape.critic();
        let n_agents = schedule.agents.len();
        let agents = (schedule.agents.iter().enumerate())
            .map(|(i, a)| {
                let params = policy.init(&mut init_rng(config.seed, i as u64));
                let step = optimizer(&config, agent_optimizer(&config, &a.role), 1.0);
                let opt = step.init(&params.arrays());
                PolicyState { looked_ahead: params.clone(), params, opt }
            })
            .collect();
        let critic_step = optimizer(&config, config.optimizer.critic_optimizer, 1.0);
        let groups = (schedule.groups.iter().enumerate())
            .map(|(g, group)| {
                let (f, a, b) = (shape.features, shape.actions, config.rollout.num_envs);
                let (spec, rollout) = if group.has_switch() {
                    let spec = switching_critic_spec(f, &shape.hidden, shape.activation);
                    (spec, Rollout::with_switches(rollout_len, b, f, a))
                } else {
                    (critic.clone(), Rollout::new(rollout_len, b, f, a))
                };
                let params = spec.init(&mut init_rng(config.seed, (n_agents + g) as u64));
                let opt = critic_step.init(&params.arrays());
                GroupState { envs: None, rollout, critic: CriticState { spec, params, opt } }
            })
            .collect();
        Ok(Trainer {
            update_starts: Vec::new(),
            agents,
            groups,
            update: 0,
            first_order_only: false,
            stream_chunk_envs: None,
            times: PhaseTimes::default(),
            started: Instant::now(),
            schedule,
            config,
            env_name: env_name.to_string(),
            env_spec,
            shape,
            features,
            policy,
            critic,
        })
    }

    /// Make every group's envs from a seed derived from the seed and the group (and the
    /// update index, 0 when a run starts); a resume restores them from the checkpoint.
    pub(crate) fn remake_envs(&mut self) -> Result<(), TrainError> {
        for g in 0..self.groups.len() {
            let seed = self
                .config
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(((self.update as u64) << 16) | g as u64);
            let (cfg, name) = (&self.config, &self.env_name);
            let envs = env::make(name, cfg.rollout.num_envs, seed, &cfg.rollout.env_options)?;
            let group = &mut self.groups[g];
            group.envs = Some(envs);
            group.rollout.restart_episodes();
        }
        Ok(())
    }

    /// Whether every group's envs are made.
    pub(crate) fn has_envs(&self) -> bool {
        self.groups.iter().all(|g| g.envs.is_some())
    }

    /// The trainer's rollouts of the last update, one per rollout group.
    pub fn rollouts(&self) -> Vec<&Rollout> {
        self.groups.iter().map(|g| &g.rollout).collect()
    }

    /// The critic of rollout group `g`.
    pub fn group_critic(&self, g: GroupId) -> &CriticState {
        &self.groups[g].critic
    }

    /// The random stream of group `g`'s rollout `stream` in this update.
    fn rng(&self, stream: RolloutStream, g: GroupId) -> ChaCha8Rng {
        let groups = &self.schedule.groups;
        let (tag, index) = if stream == RolloutStream::Inner && groups[g].has_switch() {
            (TAG_SWITCHING_INNER, groups[..g].iter().filter(|x| x.has_switch()).count())
        } else {
            (stream.tag(), g)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(((self.update as u64) << 24) | (tag << 12) | index as u64);
        rng
    }

    /// Roll out `groups` with their seats playing the parameters `at`, in parallel across
    /// groups, each from its random stream `stream`; then compute their advantages.
    fn rollout(
        &mut self,
        groups: &[GroupId],
        at: At,
        stream: RolloutStream,
    ) -> Result<(), TrainError> {
        self.timed(|t| &mut t.rollouts, |s| s.rollout_untimed(groups, at, stream))
    }

    fn rollout_untimed(
        &mut self,
        groups: &[GroupId],
        at: At,
        stream: RolloutStream,
    ) -> Result<(), TrainError> {
        let rngs: Vec<ChaCha8Rng> = groups.iter().map(|&g| self.rng(stream, g)).collect();
        let steps = self.groups.first().map_or(1, |g| g.rollout.steps());
        let samples = groups.len() * self.config.rollout.num_envs * steps;
        let agents = &self.agents;
        let params = |a: AgentId| agents[a].at(at);
        let schedule = &self.schedule;
        let (policy, features, cfg) = (&self.policy, self.features, &self.config);
        let (episode_len, first_episode) = (self.env_spec.episode_len, self.update);
        let keep_passes = self.keeps_forward_passes();
        let mut jobs: Vec<(GroupId, &mut GroupState)> =
            (self.groups.iter_mut().enumerate()).filter(|(g, _)| groups.contains(g)).collect();
        let work = |((g, state), mut rng): (&mut (GroupId, &mut GroupState), ChaCha8Rng)| {
            let group: &RolloutGroup = &schedule.groups[*g];
            let seats = group.seats.map(params);
            let switching = group.has_switch().then(|| SwitchingSeats {
                before: group
                    .before
                    .clone()
                    .map(|v| v.into_iter().map(|a| (a, params(a))).collect()),
                after: group.seats,
                episode_len,
                first_episode,
            });
            let players = Players {
                spec: policy,
                seats,
                features,
                shaped_factor: cfg.rollout.shaped_reward_factor,
                switching: switching.as_ref(),
            };
            let Some(envs) = state.envs.as_mut() else {
                unreachable!("every update makes the envs before its first rollout")
            };
            state.rollout.keep_forward_passes(keep_passes);
            collect(envs.as_mut(), &players, rollout_start(cfg), &mut state.rollout, &mut rng)?;
            let critic = &state.critic;
            critic_values(
                &critic.spec,
                &critic.params,
                &mut state.rollout,
                cfg.loss.gamma,
                cfg.loss.gae_lambda,
            );
            Ok::<(), NnError>(())
        };
        let results: Vec<Result<(), NnError>> = if samples < PARALLEL_MIN_SAMPLES {
            jobs.iter_mut().zip(rngs).map(work).collect()
        } else {
            jobs.par_iter_mut().zip(rngs).map(work).collect()
        };
        results.into_iter().collect::<Result<(), NnError>>().map_err(TrainError::from)
    }

    /// Whether the rollouts keep their forward passes for the losses: one-tape losses read a
    /// whole rollout at the parameters it was collected at, and so take them, while streamed
    /// ones read chunks of it and would only hold them; and only while every group's passes
    /// fit in [`MAX_KEPT_PASS_BYTES`].
    fn keeps_forward_passes(&self) -> bool {
        let outputs = |spec: &MlpSpec| spec.layer_dims().iter().map(|&(_, out)| out).sum::<usize>();
        let per_sample: usize = (self.groups.iter())
            .map(|g| NUM_AGENTS * outputs(&self.policy) + outputs(&g.critic.spec))
            .sum();
        let samples = self.groups.first().map_or(0, |g| g.rollout.len());
        self.stream_chunk().is_none()
            && per_sample * samples * std::mem::size_of::<f32>() <= MAX_KEPT_PASS_BYTES
    }

    /// What the losses read, shareable across threads.
    fn view(&self) -> View<'_> {
        View {
            schedule: &self.schedule,
            config: &self.config,
            policy: &self.policy,
            groups: &self.groups,
            chunk: None,
            agents: &self.agents,
            first_order_only: self.first_order_only,
        }
    }

    /// `Err` naming `what` when a value is a NaN or an infinity.
    fn ensure_finite(&self, what: &str, values: &[Array2<f32>]) -> Result<(), TrainError> {
        ensure_finite(self.update, what, values)
    }

    /// Group `g`'s label in metrics ([`Schedule::group_label`]).
    fn group_label(&self, g: GroupId) -> String {
        self.schedule.group_label(g)
    }

    /// Step `params` (an agent's or a critic's) along `grads` with optimizer `step`.
    fn apply(
        step: nn::Optimizer,
        params: &mut Params<f32>,
        grads: &[Array2<f32>],
        state: &mut OptState<Array2<f32>>,
    ) -> Result<(), TrainError> {
        let (next, next_state) = step.step(&params.arrays(), grads, state);
        *params = params.with_values(next)?;
        *state = next_state;
        Ok(())
    }

    /// Run one update: the schedule's phases in order, as Algorithm 1 of the paper: inner
    /// rollouts; the lookahead block (N lookahead steps, outer rollouts, manipulator step);
    /// the base step; the critic step. On a NaN or inf the update is abandoned with an error
    /// naming it and the term; parameters may be partly stepped, so the caller keeps the
    /// last checkpoint.
    pub fn update(&mut self) -> Result<UpdateMetrics, TrainError> {
        if !self.has_envs() {
            self.remake_envs()?;
        }
        let mut metrics = UpdateMetrics { update: self.update, ..Default::default() };
        let batching = self.batching();
        for phase in &self.schedule.phases.clone() {
            match phase {
                Phase::InnerRollouts { groups } => self.inner_rollouts(groups)?,
                Phase::Lookahead(block) => self.lookahead_block(block, batching, &mut metrics)?,
                Phase::BaseStep { learners, rollout_again } => {
                    if !rollout_again.is_empty() && !self.config.rollout.reuse_lookahead_rollouts {
                        self.rollout(rollout_again, At::Current, RolloutStream::BaseAgain)?;
                    }
                    let metrics = &mut metrics;
                    self.timed(|t| &mut t.base, |s| s.base_step(learners, batching, metrics))?;
                }
                Phase::CriticStep { groups } => {
                    let metrics = &mut metrics;
                    self.timed(|t| &mut t.critics, |s| s.critic_step(groups, batching, metrics))?;
                }
            }
        }
        self.record_returns(&mut metrics);
        metrics.wall_s = self.started.elapsed().as_secs_f64();
        self.update += 1;
        Ok(metrics)
    }

    /// The update's opening rollouts of `groups` at the current parameters, after noting where
    /// they start for the groups that start from them (continued episodes).
    fn inner_rollouts(&mut self, groups: &[GroupId]) -> Result<(), TrainError> {
        self.record_update_starts(groups);
        self.rollout(groups, At::Current, RolloutStream::Inner)
    }

    /// Each group's mean returns of its latest rollout (metrics' `returns`): of whole
    /// episodes, or before and from the switch in a group with a switch step.
    fn record_returns(&self, metrics: &mut UpdateMetrics) {
        for (g, group) in self.groups.iter().enumerate() {
            let (r, key) = (&group.rollout, self.schedule.series_key(g));
            if !r.has_switches() {
                metrics.returns.push((key, [r.mean_return(0), r.mean_return(1)]));
                continue;
            }
            for part in [Part::Before, Part::After] {
                let means = [0, 1].map(|s| r.mean_part_return(s, part));
                metrics.returns.push((key.with_part(part), means));
            }
        }
    }

    /// Whether a step's work is too small to be worth rayon's wake-ups (matrix games),
    /// judged by the samples of every group together.
    fn too_small_to_parallelize(&self) -> bool {
        let steps = self.groups.first().map_or(1, |g| g.rollout.steps());
        self.groups.len() * self.config.rollout.num_envs * steps < PARALLEL_MIN_SAMPLES
    }

    /// The base step: each base's inner-loss gradient at the current parameters (computed
    /// before any is applied), checked, recorded and applied with `base_optimizer`.
    fn base_step(
        &mut self,
        learners: &[AgentId],
        batching: Batching,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        let view = self.view();
        let serial = self.too_small_to_parallelize() || batching.is_streamed();
        let grads = map_maybe_parallel(learners, serial, |b| batching.base_grad(&view, b));
        for (&b, grad) in learners.iter().zip(grads) {
            let grad = grad?;
            let name = self.schedule.agents[b].name.clone();
            self.ensure_finite(&format!("base step of `{name}`"), &grad.grads)?;
            if !grad.surrogate.is_finite() {
                return Err(TrainError::NonFinite {
                    update: self.update,
                    term: format!("base loss of `{name}`"),
                });
            }
            metrics.losses.push((name.clone(), grad.surrogate));
            metrics.grad_norms.push((name.clone(), global_norm(&grad.grads)));
            metrics.entropy.push((name, grad.entropy));
            let step = base_optimizer(&self.config, self.config.optimizer.base_lr);
            let grads = clipped(&grad.grads, self.config.clipping.base_max_grad_norm);
            let base = &mut self.agents[b];
            Self::apply(step, &mut base.params, &grads, &mut base.opt)?;
        }
        Ok(())
    }

    /// The critic step: each group's value-loss gradient, checked, applied with
    /// `critic_optimizer` and recorded.
    fn critic_step(
        &mut self,
        groups: &[GroupId],
        batching: Batching,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        let view = self.view();
        let serial = self.too_small_to_parallelize() || batching.is_streamed();
        let results = map_maybe_parallel(groups, serial, |g| batching.critic_grad(&view, g));
        for (&g, result) in groups.iter().zip(results) {
            let (grads, loss) = result?;
            let label = self.group_label(g);
            self.ensure_finite(&format!("critic of {label}"), &grads)?;
            if !loss.is_finite() {
                return Err(TrainError::NonFinite {
                    update: self.update,
                    term: format!("critic loss of {label}"),
                });
            }
            let step = optimizer(
                &self.config,
                self.config.optimizer.critic_optimizer,
                self.config.optimizer.critic_lr,
            );
            let grads = clipped(&grads, self.config.clipping.critic_max_grad_norm);
            let critic = &mut self.groups[g].critic;
            Self::apply(step, &mut critic.params, &grads, &mut critic.opt)?;
            metrics.losses.push((format!("critic {label}"), loss));
        }
        Ok(())
    }

    /// The current policy parameters of `agent`.
    pub fn params(&self, agent: AgentId) -> &Params<f32> {
        &self.agents[agent].params
    }

    /// The optimizer state of `agent`'s policy.
    pub fn agent_opt(&self, agent: AgentId) -> &OptState<Array2<f32>> {
        &self.agents[agent].opt
    }

    /// Put `params` in place of `agent`'s policy parameters (its optimizer state stays):
    /// how a run starts an agent from another's policy. Refuses parameters of another
    /// network.
    pub fn set_params(&mut self, agent: AgentId, params: Params<f32>) -> Result<(), TrainError> {
        self.policy.check(&params)?;
        self.agents[agent].params = params;
        Ok(())
    }

    /// The parameters of rollout group `g`'s critic.
    pub fn critic_params(&self, g: GroupId) -> &Params<f32> {
        &self.groups[g].critic.params
    }

    /// Probabilities of `agent`'s policy in each seat of a matrix game (the observation is
    /// the seat's one-hot; the legal mask is the seat's action count).
    pub fn matrix_policy(&self, agent: AgentId) -> [Vec<f32>; NUM_AGENTS] {
        policy_table(&self.policy, &self.agents[agent].params, self.features, &self.env_name)
    }

    /// Restart the wall clock (after a resume).
    pub fn restart_clock(&mut self) {
        self.started = Instant::now();
    }
}

impl Trainer {
    /// `f(self)`, its wall time added to the phase time `slot` picks.
    fn timed<R>(
        &mut self,
        slot: fn(&mut PhaseTimes) -> &mut f64,
        f: impl FnOnce(&mut Self) -> R,
    ) -> R {
        let start = Instant::now();
        let result = f(self);
        *slot(&mut self.times) += start.elapsed().as_secs_f64();
        result
    }
}

/// `f` of every item, in order: serially, or in parallel (the same values either way).
fn map_maybe_parallel<R: Send>(
    items: &[usize],
    serial: bool,
    f: impl Fn(usize) -> R + Sync,
) -> Vec<R> {
    if serial {
        items.iter().map(|&i| f(i)).collect()
    } else {
        items.par_iter().map(|&i| f(i)).collect()
    }
}

/// Optimizer `choice` at learning rate `lr`.
pub fn optimizer(config: &Config, choice: OptimizerChoice, lr: f32) -> nn::Optimizer {
    let lr = lr as f64;
    match choice {
        OptimizerChoice::Sgd => nn::Optimizer::Sgd(nn::Sgd { lr }),
        OptimizerChoice::Optimistic => {
            nn::Optimizer::Optimistic(nn::OptimisticGd { lr, beta: 1.0 })
        }
        OptimizerChoice::Adam => {
            let adam = nn::Adam::new(lr);
            let eps_root = config.optimizer.adam_eps_root.map_or(adam.eps_root, f64::from);
            nn::Optimizer::Adam(nn::Adam {
                eps: config.optimizer.adam_eps as f64,
                eps_root,
                ..adam
            })
        }
    }
}

/// The optimizer of base steps and lookahead steps (`base_optimizer`) at learning rate `lr`:
/// as [`optimizer`], with Adam's `eps_root` from `base_adam_eps_root`.
pub fn base_optimizer(config: &Config, lr: f32) -> nn::Optimizer {
    match optimizer(config, config.optimizer.base_optimizer, lr) {
        nn::Optimizer::Adam(adam) => nn::Optimizer::Adam(nn::Adam {
            eps_root: config
                .optimizer
                .base_adam_eps_root
                .map_or(nn::Adam::new(adam.lr).eps_root, f64::from),
            ..adam
        }),
        other => other,
    }
}

/// The optimizer of manipulator steps (`manipulator_optimizer`) at learning rate `lr`: as
/// [`optimizer`], with Adam's ε from `manipulator_adam_eps` when set.
pub fn manipulator_optimizer(config: &Config, lr: f32) -> nn::Optimizer {
    match optimizer(config, config.optimizer.manipulator_optimizer, lr) {
        nn::Optimizer::Adam(adam) => nn::Optimizer::Adam(nn::Adam {
            eps: config.optimizer.manipulator_adam_eps.map_or(adam.eps, f64::from),
            ..adam
        }),
        other => other,
    }
}

/// `grads` scaled to global norm `max_norm` when above it; unclipped where it sets no limit.
pub(super) fn clipped(grads: &[Array2<f32>], max_norm: MaxGradNorm) -> Vec<Array2<f32>> {
    match max_norm.limit() {
        Some(max) => nn::optim::clip_by_global_norm(grads, f64::from(max)),
        None => grads.to_vec(),
    }
}

/// The optimizer that steps `agent`'s parameters: manipulators have their own.
fn agent_optimizer(config: &Config, role: &Role) -> OptimizerChoice {
    match role {
        Role::Manipulator { .. } => config.optimizer.manipulator_optimizer,
        _ => config.optimizer.base_optimizer,
    }
}

/// The action probabilities of policy `params` (network `spec`, feature layout `features`)
/// for `n` observation rows: `obs` is `[n, obs_dim]`, `legal` `[n, actions]`. Each row is the
/// softmax of the network's logits over its legal actions, 0 on illegal ones (NaN for a row
/// with no legal action). The caller checks the shapes against `features`.
pub fn action_probs(
    spec: &MlpSpec,
    params: &Params<f32>,
    features: Features,
    obs: ArrayView2<'_, f32>,
    legal: ArrayView2<'_, bool>,
    workspace: &mut Workspace<f32>,
) -> Array2<f32> {
    let mut x = Array2::zeros((obs.nrows(), features.len()));
    for ((o, l), mut out) in obs.rows().into_iter().zip(legal.rows()).zip(x.rows_mut()) {
        let (o, l) = (o.to_vec(), l.to_vec());
        features.write(&o, &l, out.as_slice_mut().expect("standard layout"));
    }
    let logits = spec.forward_plain(params, x.view(), workspace);
    let mask = legal.to_owned();
    let mut log_probs = Array2::zeros((0, 0));
    nn::categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut log_probs);
    log_probs.mapv(f32::exp)
}

/// Per-seat action probabilities of policy `params` on the reset state of `env_name` (for
/// matrix games: the whole policy). Empty rows if the env cannot be made.
pub fn policy_table(
    spec: &MlpSpec,
    params: &Params<f32>,
    features: Features,
    env_name: &str,
) -> [Vec<f32>; NUM_AGENTS] {
    let Ok(mut env) = env::make(env_name, 1, 0, &Default::default()) else {
        return [Vec::new(), Vec::new()];
    };
    let batch = env.reset();
    let mut workspace = Workspace::new();
    std::array::from_fn(|seat| {
        // One row per seat, each through the network on its own.
        let obs = batch.obs.slice(ndarray::s![0..1, seat, ..]);
        let legal = batch.legal.slice(ndarray::s![0..1, seat, ..]);
        let probs = action_probs(spec, params, features, obs, legal, &mut workspace);
        let mut p: Vec<f32> = probs.iter().copied().collect();
        let legal = legal.row(0);
        let n = legal.iter().filter(|&&l| l).count();
        p.truncate(legal.iter().rposition(|&l| l).map_or(n, |i| i + 1));
        p
    })
}
