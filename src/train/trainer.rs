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
mod memory;
mod mixed;
mod mixed_loss;
#[cfg(test)]
mod mixed_tests;
mod stream;
#[cfg(test)]
mod tests;

use std::time::Instant;

use ndarray::Array2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{Config, Optimizer as OptimizerChoice};
use super::TrainError;
use crate::compile::{AgentId, Phase, Role, Schedule};
use crate::env::{self, EnvSpec, VecEnv, NUM_AGENTS};
use crate::nn::{self, categorical, MlpSpec, NnError, OptState, Params, Workspace};
use crate::rl::{
    collect, critic_values, cut_episodes_warning, Features, Players, PolicyShape, Rollout, Start,
};
use episodes::UpdateStart;
use lookahead::Losses;
use losses::LossCtx;
use memory::{check_memory, probe_env};
pub use mixed::{mixed_critic_spec, switch_step, MixedRollout};

/// What one update measured (one line of `metrics.jsonl`).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct UpdateMetrics {
    /// Update index (0-based).
    pub update: usize,
    /// Seconds since the run (or the resumed run) started.
    pub wall_s: f64,
    /// Mean episode return of both seats, per rollout group (`"seat0|seat1"`, inner/outer),
    /// from the group's latest rollout.
    pub returns: Vec<(String, [f32; 2])>,
    /// Surrogate loss per learner (`−mean(log π · Â)` for bases, the weighted outer
    /// objective estimate for manipulators) and value loss per critic.
    pub losses: Vec<(String, f32)>,
    /// Gradient norm per learner step (manipulators before clipping).
    pub grad_norms: Vec<(String, f32)>,
    /// Mean policy entropy of each base in its base-step samples.
    pub entropy: Vec<(String, f32)>,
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
    /// The critic network of every rollout group.
    pub critic: MlpSpec,
    /// Policy parameters per agent.
    pub params: Vec<Params<f32>>,
    /// Critic parameters per rollout group.
    pub critics: Vec<Params<f32>>,
    /// Optimizer state per agent.
    pub agent_opt: Vec<OptState<Array2<f32>>>,
    /// Optimizer state per critic.
    pub critic_opt: Vec<OptState<Array2<f32>>>,
    /// Updates done.
    pub update: usize,
    /// Detach the lookahead's inner gradients (no second-order term): an ablation, never a
    /// default.
    pub first_order_only: bool,
    /// Stream every loss in chunks of this many envs (the default streams groups of at
    /// least `STREAM_MIN_SAMPLES` samples by itself); set to compare the two paths.
    pub stream_chunk_envs: Option<usize>,
    /// The critic network of every mixed-play group (rows with a phase feature).
    pub mixed_critic: MlpSpec,
    /// Critic parameters per mixed-play group.
    pub mixed_critics: Vec<Params<f32>>,
    /// Optimizer state per mixed-play critic.
    pub mixed_critic_opt: Vec<OptState<Array2<f32>>>,
    /// Time spent per phase (not part of the run's results).
    pub times: PhaseTimes,
    pub(crate) envs: Vec<Box<dyn VecEnv>>,
    pub(crate) rollouts: Vec<Rollout>,
    pub(crate) mixed_envs: Vec<Box<dyn VecEnv>>,
    /// Where this update's inner groups started, for the outer groups (continued episodes).
    update_starts: Vec<UpdateStart>,
    mixed: Vec<MixedRollout>,
    lookahead_params: Vec<Params<f32>>,
    started: Instant,
}

/// What the losses of an update read: a shared, read-only view of the trainer (unlike its
/// envs, shareable across threads).
struct View<'a> {
    schedule: &'a Schedule,
    config: &'a Config,
    policy: &'a MlpSpec,
    critic: &'a MlpSpec,
    rollouts: &'a [Rollout],
    mixed: &'a [MixedRollout],
    params: &'a [Params<f32>],
    critics: &'a [Params<f32>],
    agent_opt: &'a [OptState<Array2<f32>>],
    lookahead_params: &'a [Params<f32>],
    first_order_only: bool,
}

impl<'a> View<'a> {
    /// The loss context of every rollout.
    fn ctx(&self) -> LossCtx<'a> {
        LossCtx {
            schedule: self.schedule,
            config: self.config,
            policy: self.policy,
            rollouts: self.rollouts,
            mixed: self.mixed,
        }
    }
}

/// One group's rollout work: its envs, buffer, critic and index.
type RolloutJob<'a> = (&'a mut Box<dyn VecEnv>, &'a mut Rollout, &'a Params<f32>, usize);

/// Which critic a step updates: a rollout group's or a mixed-play group's.
#[derive(Clone, Copy, Debug)]
enum Critic {
    Group(usize),
    Mixed(usize),
}

/// Below this many samples per phase, rayon's wake-ups cost more than the work (matrix games).
const PARALLEL_MIN_SAMPLES: usize = 16384;

/// PPO's value clipping range.
const VALUE_CLIP: f32 = 0.2;

/// Tag of a rollout in the random stream (the lookahead step index, or one of these).
const TAG_OUTER: u64 = 4001;
const TAG_BASE: u64 = 4002;

/// Random stream of agent `a`'s initial parameters (critics count down below the agents).
fn init_rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(u64::MAX - stream);
    rng
}

/// How every rollout starts: from a reset, or where the group's last rollout left its envs.
fn rollout_start(config: &Config) -> Start {
    if config.continue_episodes {
        Start::Continue
    } else {
        Start::Reset
    }
}

/// `‖g‖₂` over every tensor.
fn global_norm(grads: &[Array2<f32>]) -> f32 {
    grads.iter().flat_map(|g| g.iter()).map(|v| v * v).sum::<f32>().sqrt()
}

impl Trainer {
    /// A fresh trainer: orthogonally initialized policies and critics, fresh optimizer states.
    pub fn new(schedule: Schedule, config: Config, env_name: &str) -> Result<Self, TrainError> {
        config.validate()?;
        schedule.validate().map_err(TrainError::Schedule)?;
        Self::check_mixed(&schedule)?;
        let (env_spec, probe_nnz) = probe_env(env_name, &config)?;
        let features = Features {
            obs_dim: env_spec.obs_dim,
            append_legal: config.append_legal,
            actions: env_spec.num_actions,
        };
        let shape = PolicyShape {
            actions: env_spec.num_actions,
            features: features.len(),
            hidden: config.hidden.clone(),
            activation: config.activation,
        };
        let rollout_len = config.rollout_len.unwrap_or(env_spec.episode_len).max(1);
        if let Some(w) =
            cut_episodes_warning(rollout_len, env_spec.episode_len, rollout_start(&config))
        {
            eprintln!("warning: {w}");
        }
        let groups = schedule.groups.len();
        // A mixed group holds its rows densely, twice (the policies' and the critic's view).
        let held = groups + 2 * schedule.mixed_groups.len();
        check_memory(env_name, &config, &shape, held, rollout_len, probe_nnz)?;
        let policy = shape.policy();
        let critic = shape.critic();
        let n_agents = schedule.agents.len();
        let params: Vec<Params<f32>> =
            (0..n_agents).map(|a| policy.init(&mut init_rng(config.seed, a as u64))).collect();
        let critics: Vec<Params<f32>> = (0..groups)
            .map(|g| critic.init(&mut init_rng(config.seed, (n_agents + g) as u64)))
            .collect();
        let agent_opt = params
            .iter()
            .zip(&schedule.agents)
            .map(|(p, a)| {
                optimizer(&config, agent_optimizer(&config, &a.role), 1.0).init(&p.arrays())
            })
            .collect();
        let critic_step = optimizer(&config, config.critic_optimizer, 1.0);
        let critic_opt = critics.iter().map(|p| critic_step.init(&p.arrays())).collect();
        let mixed_critic =
            mixed::mixed_critic_spec(shape.features, &shape.hidden, shape.activation);
        let mut trainer = Trainer {
            mixed_critic,
            mixed_critics: Vec::new(),
            mixed_critic_opt: Vec::new(),
            mixed_envs: Vec::new(),
            update_starts: Vec::new(),
            mixed: Vec::new(),
            lookahead_params: params.clone(),
            params,
            critics,
            agent_opt,
            critic_opt,
            update: 0,
            first_order_only: false,
            stream_chunk_envs: None,
            times: PhaseTimes::default(),
            envs: Vec::new(),
            rollouts: vec![
                Rollout::new(rollout_len, config.num_envs, shape.features, shape.actions);
                groups
            ],
            started: Instant::now(),
            schedule,
            config,
            env_name: env_name.to_string(),
            env_spec,
            shape,
            features,
            policy,
            critic,
        };
        trainer.init_mixed(rollout_len);
        Ok(trainer)
    }

    /// Make every group's envs from a seed derived from the seed and the group (and the
    /// update index, 0 when a run starts); a resume restores them from the checkpoint.
    pub(crate) fn remake_envs(&mut self) -> Result<(), TrainError> {
        let mut envs = Vec::with_capacity(self.schedule.groups.len());
        for g in 0..self.schedule.groups.len() {
            let seed = self
                .config
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(((self.update as u64) << 16) | g as u64);
            envs.push(env::make(
                &self.env_name,
                self.config.num_envs,
                seed,
                &self.config.env_options,
            )?);
        }
        self.envs = envs;
        for r in &mut self.rollouts {
            r.restart_episodes();
        }
        self.remake_mixed_envs()
    }

    /// The trainer's rollouts of the last update, one per rollout group.
    pub fn rollouts(&self) -> &[Rollout] {
        &self.rollouts
    }

    fn rng(&self, tag: u64, group: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(((self.update as u64) << 24) | (tag << 12) | group as u64);
        rng
    }

    /// Roll out `groups`, seat agents playing `lookahead` (looked-ahead bases) or current
    /// parameters, in parallel across groups; then compute their advantages.
    fn rollout(&mut self, groups: &[usize], lookahead: bool, tag: u64) -> Result<(), TrainError> {
        let start = Instant::now();
        let result = self.rollout_untimed(groups, lookahead, tag);
        self.times.rollouts += start.elapsed().as_secs_f64();
        result
    }

    fn rollout_untimed(
        &mut self,
        groups: &[usize],
        lookahead: bool,
        tag: u64,
    ) -> Result<(), TrainError> {
        let rngs: Vec<ChaCha8Rng> = groups.iter().map(|&g| self.rng(tag, g)).collect();
        let samples =
            groups.len() * self.config.num_envs * self.rollouts.first().map_or(1, |r| r.steps);
        let params = if lookahead { &self.lookahead_params } else { &self.params };
        let schedule = &self.schedule;
        let (policy, critic, features, cfg) =
            (&self.policy, &self.critic, self.features, &self.config);
        let factor = cfg.shaped_reward_factor;
        let mut jobs: Vec<RolloutJob<'_>> = self
            .envs
            .iter_mut()
            .zip(self.rollouts.iter_mut())
            .zip(self.critics.iter())
            .enumerate()
            .filter(|(g, _)| groups.contains(g))
            .map(|(g, ((e, r), c))| (e, r, c, g))
            .collect();
        let work = |((env, rollout, critic_params, g), mut rng): (
            &mut RolloutJob<'_>,
            ChaCha8Rng,
        )|
         -> Result<(), NnError> {
            let seats = schedule.groups[*g].seats;
            let theta = [&params[seats[0]], &params[seats[1]]];
            let players = Players { spec: policy, seats: theta, features, shaped_factor: factor };
            collect(env.as_mut(), &players, rollout_start(cfg), rollout, &mut rng)?;
            critic_values(critic, critic_params, rollout, cfg.gamma, cfg.gae_lambda);
            Ok(())
        };
        let results: Vec<Result<(), NnError>> = if samples < PARALLEL_MIN_SAMPLES {
            jobs.iter_mut().zip(rngs).map(work).collect()
        } else {
            jobs.par_iter_mut().zip(rngs).map(work).collect()
        };
        results.into_iter().collect::<Result<(), NnError>>().map_err(TrainError::from)
    }

    fn ctx(&self) -> LossCtx<'_> {
        self.view().ctx()
    }

    /// What the losses read, shareable across threads.
    fn view(&self) -> View<'_> {
        View {
            schedule: &self.schedule,
            config: &self.config,
            policy: &self.policy,
            critic: &self.critic,
            rollouts: &self.rollouts,
            mixed: &self.mixed,
            params: &self.params,
            critics: &self.critics,
            agent_opt: &self.agent_opt,
            lookahead_params: &self.lookahead_params,
            first_order_only: self.first_order_only,
        }
    }

    fn check(&self, what: &str, values: &[Array2<f32>]) -> Result<(), TrainError> {
        if values.iter().all(|v| v.iter().all(|x| x.is_finite())) {
            Ok(())
        } else {
            Err(TrainError::NonFinite { update: self.update, term: what.to_string() })
        }
    }

    fn group_label(&self, g: usize) -> String {
        self.schedule.group_label(g)
    }

    /// Step agent `a` along `grads` with optimizer `choice` at rate `lr`.
    fn step_agent(
        &mut self,
        a: AgentId,
        choice: OptimizerChoice,
        lr: f32,
        grads: &[Array2<f32>],
    ) -> Result<(), TrainError> {
        Self::apply(&self.config, choice, lr, &mut self.params[a], grads, &mut self.agent_opt[a])
    }

    /// Check one critic's gradient and loss, step it with `critic_optimizer` and log its loss.
    fn step_critic(
        &mut self,
        critic: Critic,
        label: &str,
        grads: &[Array2<f32>],
        loss: f32,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        self.check(&format!("critic of {label}"), grads)?;
        if !loss.is_finite() {
            return Err(TrainError::NonFinite {
                update: self.update,
                term: format!("critic loss of {label}"),
            });
        }
        let (params, state) = match critic {
            Critic::Group(g) => (&mut self.critics[g], &mut self.critic_opt[g]),
            Critic::Mixed(g) => (&mut self.mixed_critics[g], &mut self.mixed_critic_opt[g]),
        };
        let (choice, lr) = (self.config.critic_optimizer, self.config.critic_lr);
        Self::apply(&self.config, choice, lr, params, grads, state)?;
        metrics.losses.push((format!("critic {label}"), loss));
        Ok(())
    }

    /// Step `params` (an agent's or a critic's) along `grads` with the configured optimizer.
    fn apply(
        config: &Config,
        choice: OptimizerChoice,
        lr: f32,
        params: &mut Params<f32>,
        grads: &[Array2<f32>],
        state: &mut OptState<Array2<f32>>,
    ) -> Result<(), TrainError> {
        let (next, next_state) = optimizer(config, choice, lr).step(&params.arrays(), grads, state);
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
        if self.envs.is_empty() {
            self.remake_envs()?;
        }
        let mut metrics = UpdateMetrics { update: self.update, ..Default::default() };
        let losses = self.losses();
        let phases = self.schedule.phases.clone();
        for phase in &phases {
            match phase {
                Phase::InnerRollouts { groups } => {
                    self.record_update_starts(groups);
                    self.rollout(groups, false, 0)?;
                    self.mixed_rollouts()?;
                }
                Phase::Lookahead(block) => self.lookahead_block(block, losses, &mut metrics)?,
                Phase::BaseStep { learners, rollout_again } => {
                    if !rollout_again.is_empty() && !self.config.reuse_lookahead_rollouts {
                        self.rollout(rollout_again, false, TAG_BASE)?;
                    }
                    let start = Instant::now();
                    self.base_step(learners, losses, &mut metrics)?;
                    self.times.base += start.elapsed().as_secs_f64();
                }
                Phase::CriticStep { groups } => {
                    let start = Instant::now();
                    self.critic_step(groups, losses, &mut metrics)?;
                    self.mixed_critic_step(&mut metrics)?;
                    self.times.critics += start.elapsed().as_secs_f64();
                }
            }
        }
        for g in 0..self.schedule.groups.len() {
            let r = &self.rollouts[g];
            metrics.returns.push((self.group_label(g), [r.mean_return(0), r.mean_return(1)]));
        }
        self.mixed_returns(&mut metrics);
        metrics.wall_s = self.started.elapsed().as_secs_f64();
        self.update += 1;
        Ok(metrics)
    }

    /// Whether a step's work is too small to be worth rayon's wake-ups (matrix games),
    /// judged by the samples of every group together.
    fn small(&self) -> bool {
        let steps = self.rollouts.first().map_or(1, |r| r.steps);
        self.schedule.groups.len() * self.config.num_envs * steps < PARALLEL_MIN_SAMPLES
    }

    /// The base step: each base's inner-loss gradient at the current parameters (computed
    /// before any is applied), checked, recorded and applied with `base_optimizer`.
    fn base_step(
        &mut self,
        learners: &[AgentId],
        losses: Losses,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        let view = self.view();
        let serial = self.small() || losses.is_streamed();
        let grads = map_maybe_parallel(learners, serial, |b| losses.base_grad(&view, b));
        for (&b, grad) in learners.iter().zip(grads) {
            let grad = grad?;
            let name = self.schedule.agents[b].name.clone();
            self.check(&format!("base step of `{name}`"), &grad.grads)?;
            if !grad.surrogate.is_finite() {
                return Err(TrainError::NonFinite {
                    update: self.update,
                    term: format!("base loss of `{name}`"),
                });
            }
            metrics.losses.push((name.clone(), grad.surrogate));
            metrics.grad_norms.push((name.clone(), global_norm(&grad.grads)));
            metrics.entropy.push((name, grad.entropy));
            self.step_agent(b, self.config.base_optimizer, self.config.base_lr, &grad.grads)?;
        }
        Ok(())
    }

    /// The critic step: each group's value-loss gradient, checked, applied with
    /// `critic_optimizer` and recorded.
    fn critic_step(
        &mut self,
        groups: &[usize],
        losses: Losses,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        let view = self.view();
        let serial = self.small() || losses.is_streamed();
        let results = map_maybe_parallel(groups, serial, |g| losses.critic_grad(&view, g));
        for (&g, result) in groups.iter().zip(results) {
            let (grads, loss) = result?;
            let label = self.group_label(g);
            self.step_critic(Critic::Group(g), &label, &grads, loss, metrics)?;
        }
        Ok(())
    }

    /// Probabilities of `agent`'s policy in each seat of a matrix game (the observation is
    /// the seat's one-hot; the legal mask is the seat's action count).
    pub fn matrix_policy(&self, agent: AgentId) -> [Vec<f32>; NUM_AGENTS] {
        policy_table(&self.policy, &self.params[agent], self.features, &self.env_name)
    }

    /// Restart the wall clock (after a resume).
    pub fn restart_clock(&mut self) {
        self.started = Instant::now();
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
            nn::Optimizer::Adam(nn::Adam { eps: config.adam_eps as f64, ..nn::Adam::new(lr) })
        }
    }
}

/// The optimizer that steps `agent`'s parameters: manipulators have their own.
fn agent_optimizer(config: &Config, role: &Role) -> OptimizerChoice {
    match role {
        Role::Manipulator { .. } => config.manipulator_optimizer,
        _ => config.base_optimizer,
    }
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
        let obs = batch.obs.slice(ndarray::s![0, seat, ..]).to_vec();
        let legal = batch.legal.slice(ndarray::s![0, seat, ..]).to_vec();
        let mut x = vec![0.0; features.len()];
        features.write(&obs, &legal, &mut x);
        let Ok(x) = Array2::from_shape_vec((1, x.len()), x) else { return Vec::new() };
        let Ok(mask) = Array2::from_shape_vec((1, legal.len()), legal.clone()) else {
            return Vec::new();
        };
        let logits = spec.forward_plain(params, x.view(), &mut workspace);
        let mut logp = Array2::zeros((0, 0));
        categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut logp);
        let mut p: Vec<f32> = logp.iter().map(|v| v.exp()).collect();
        let n = legal.iter().filter(|&&l| l).count();
        p.truncate(legal.iter().rposition(|&l| l).map_or(n, |i| i + 1));
        p
    })
}
