//! The interpreter of a [`Schedule`]: one call of [`Trainer::update`] executes its phases.
//!
//! The manipulator's gradient goes through the lookahead exactly. Every lookahead step is
//! `θ_{k+1} = θ_k + α g_k(θ_k, φ)` with `g_k` the gradient of the Loaded DiCE surrogate, so
//! the trainer carries, per shaped base, the Jacobian `J_k = dθ_k/dφ` (forward mode over the
//! manipulator's parameters) and updates it with the derivative of `g_k` that autodiff of
//! the DiCE loss would give: the score-function cross terms `∇_θ W_t ⊗ dW_t/dφ` of the magic
//! box (the manipulator's actions, and from the second step on the base's own actions at
//! parameters that depend on φ) plus the softmax curvature `−(∂p/∂θ · J) ⊗ x`. The outer
//! loss is then `−mean(□(log π_θ'(a)) Â)`, whose φ-gradient is `J^T` times its θ'-gradient.
//! Entropy regularization is differentiated through the lookahead too. Setting
//! [`Trainer::first_order_only`] drops the magic-box cross terms (the "second-order term
//! removed" ablation the tests use to show they can fail). The unit test checks the whole
//! construction against the tape engine of [`crate::autodiff`] differentiating the same
//! surrogate through two lookahead steps.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::config::{Config, Optimizer};
use super::TrainError;
use crate::compile::{AgentId, GroupKind, Learner, Phase, Role, Schedule};
use crate::env::{self, EnvSpec, VecEnv, NUM_AGENTS};
use crate::rl::{
    collect, entropy, normalize, policy_probs, Critic, Features, PolicyShape, Rollout, MAX_ACTIONS,
};

/// Adam moments of one parameter vector.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    /// First moment.
    pub m: Vec<f32>,
    /// Second moment.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl AdamState {
    fn new(len: usize) -> Self {
        AdamState { m: vec![0.0; len], v: vec![0.0; len], t: 0 }
    }
}

/// Move `params` along `direction` (an ascent direction) with the configured optimizer.
fn apply(opt: Optimizer, lr: f32, params: &mut [f32], direction: &[f32], state: &mut AdamState) {
    match opt {
        Optimizer::Sgd => {
            for (p, d) in params.iter_mut().zip(direction) {
                *p += lr * d;
            }
        }
        Optimizer::Adam => {
            let (b1, b2, eps) = (0.9f32, 0.999f32, 1e-8f32);
            state.t += 1;
            let c1 = 1.0 - b1.powi(state.t as i32);
            let c2 = 1.0 - b2.powi(state.t as i32);
            for i in 0..params.len() {
                let g = direction[i];
                state.m[i] = b1 * state.m[i] + (1.0 - b1) * g;
                state.v[i] = b2 * state.v[i] + (1.0 - b2) * g * g;
                let mh = state.m[i] / c1;
                let vh = state.v[i] / c2;
                params[i] += lr * mh / (vh.sqrt() + eps);
            }
        }
    }
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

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

/// The trainer: parameters, critics, optimizer states, env instances and rollout buffers.
pub struct Trainer {
    /// The compiled algorithm.
    pub schedule: Schedule,
    /// The resolved configuration.
    pub config: Config,
    /// Env registry name.
    pub env_name: String,
    /// Env description.
    pub env_spec: EnvSpec,
    /// Shape of every policy.
    pub shape: PolicyShape,
    /// How feature rows are made from observations.
    pub features: Features,
    /// Policy parameters per agent.
    pub params: Vec<Vec<f32>>,
    /// Critic per rollout group.
    pub critics: Vec<Critic>,
    /// Adam state per agent.
    pub agent_opt: Vec<AdamState>,
    /// Adam state per critic.
    pub critic_opt: Vec<AdamState>,
    /// Updates done.
    pub update: usize,
    /// Drop the second-order (magic-box) terms of the lookahead: an ablation, never a default.
    pub first_order_only: bool,
    envs: Vec<Box<dyn VecEnv>>,
    rollouts: Vec<Rollout>,
    lookahead_params: Vec<Vec<f32>>,
    jacobians: Vec<Vec<f32>>,
    manipulator_of: Vec<Option<AgentId>>,
    started: Instant,
}

/// One group's rollout work: its envs, buffer, critic and index.
type RolloutJob<'a> = (&'a mut Box<dyn VecEnv>, &'a mut Rollout, &'a Critic, usize);

/// Below this many samples per phase, rayon's wake-ups cost more than the work (matrix games).
const PARALLEL_MIN_SAMPLES: usize = 16384;

/// Tag of a rollout in the random stream (the lookahead step index, or one of these).
const TAG_OUTER: u64 = 4001;
const TAG_BASE: u64 = 4002;

/// Per-learner results of one gradient computation.
struct Grad {
    g: Vec<f32>,
    dg: Vec<f32>,
    loss: f32,
    entropy: f32,
}

impl Trainer {
    /// A fresh trainer: small random policies (see `init_scale`), zero critics.
    pub fn new(schedule: Schedule, config: Config, env_name: &str) -> Result<Self, TrainError> {
        config.validate()?;
        let probe = env::make(env_name, 1, config.seed, &config.env_options)?;
        let env_spec = probe.spec().clone();
        if env_spec.num_actions > MAX_ACTIONS {
            return Err(TrainError::Config(format!(
                "env `{env_name}` has {} actions; at most {MAX_ACTIONS} are supported",
                env_spec.num_actions
            )));
        }
        let features = Features {
            obs_dim: env_spec.obs_dim,
            append_legal: config.append_legal,
            actions: env_spec.num_actions,
        };
        let shape = PolicyShape { actions: env_spec.num_actions, features: features.len() };
        let rollout_len = config.rollout_len.unwrap_or(env_spec.episode_len).max(1);
        let n_agents = schedule.agents.len();
        let mut manipulator_of = vec![None; n_agents];
        for (id, a) in schedule.agents.iter().enumerate() {
            if let Role::Manipulator { shapes } = a.role {
                if shapes >= n_agents {
                    return Err(TrainError::Schedule(format!(
                        "`{}` shapes agent {shapes}",
                        a.name
                    )));
                }
                manipulator_of[shapes] = Some(id);
            }
        }
        for g in &schedule.groups {
            if g.seats.iter().any(|&s| s >= n_agents) {
                return Err(TrainError::Schedule("a rollout group names an unknown agent".into()));
            }
        }
        for l in &schedule.learners {
            if l.agent >= n_agents
                || l.terms.iter().any(|t| t.group >= schedule.groups.len() || t.seat > 1)
            {
                return Err(TrainError::Schedule("a loss term names an unknown group".into()));
            }
        }
        let groups = schedule.groups.len();
        let p = shape.len();
        let params = (0..n_agents)
            .map(|a| {
                let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
                rng.set_stream(u64::MAX - a as u64);
                (0..p).map(|_| rng.random_range(-1.0f32..1.0) * config.init_scale).collect()
            })
            .collect();
        Ok(Trainer {
            params,
            critics: vec![Critic::new(shape.features); groups],
            agent_opt: vec![AdamState::new(p); n_agents],
            critic_opt: vec![AdamState::new(Critic::new(shape.features).weights.len()); groups],
            update: 0,
            first_order_only: false,
            envs: Vec::new(),
            rollouts: vec![
                Rollout::new(rollout_len, config.num_envs, shape.features, shape.actions);
                groups
            ],
            lookahead_params: vec![vec![0.0; p]; n_agents],
            jacobians: vec![vec![0.0; p * p]; n_agents],
            manipulator_of,
            started: Instant::now(),
            schedule,
            config,
            env_name: env_name.to_string(),
            env_spec,
            shape,
            features,
        })
    }

    /// Re-make every group's envs from a seed derived from the update index, so a run resumed
    /// from a checkpoint sees exactly the env randomness of the uninterrupted run.
    fn remake_envs(&mut self) -> Result<(), TrainError> {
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
        Ok(())
    }

    fn rng(&self, tag: u64, group: usize) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed);
        rng.set_stream(((self.update as u64) << 24) | (tag << 12) | group as u64);
        rng
    }

    /// Roll out `groups`, seat agents playing `lookahead` (looked-ahead bases) or current
    /// parameters, in parallel across groups; then compute their advantages.
    fn rollout(&mut self, groups: &[usize], lookahead: bool, tag: u64) {
        let rngs: Vec<ChaCha8Rng> = groups.iter().map(|&g| self.rng(tag, g)).collect();
        let samples =
            groups.len() * self.config.num_envs * self.rollouts.first().map_or(1, |r| r.steps);
        let params = if lookahead { &self.lookahead_params } else { &self.params };
        let schedule = &self.schedule;
        let (shape, features, cfg) = (self.shape, self.features, &self.config);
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
        let work = |((env, rollout, critic, g), mut rng): (&mut RolloutJob<'_>, ChaCha8Rng)| {
            let seats = schedule.groups[*g].seats;
            let theta = [params[seats[0]].as_slice(), params[seats[1]].as_slice()];
            collect(env.as_mut(), theta, shape, features, factor, rollout, &mut rng);
            critic.advantages(rollout, cfg.gamma, cfg.gae_lambda);
        };
        if samples < PARALLEL_MIN_SAMPLES {
            jobs.iter_mut().zip(rngs).for_each(work);
        } else {
            jobs.par_iter_mut().zip(rngs).for_each(work);
        }
    }

    /// Gradient (ascent direction) of learner `l`'s inner objective at parameters `theta`
    /// with partners from `params`; with `track`, also its derivative w.r.t. the manipulator
    /// `track` of this base through `jac = dθ/dφ` (`[|θ|][|φ|]`).
    fn ctx(&self) -> GradCtx<'_> {
        GradCtx {
            schedule: &self.schedule,
            config: &self.config,
            shape: self.shape,
            rollouts: &self.rollouts,
            first_order_only: self.first_order_only,
        }
    }
}

/// The read-only state gradient computations need (shareable across threads, unlike the envs).
struct GradCtx<'a> {
    schedule: &'a Schedule,
    config: &'a Config,
    shape: PolicyShape,
    rollouts: &'a [Rollout],
    first_order_only: bool,
}

impl GradCtx<'_> {
    fn learner_of(&self, agent: AgentId) -> Result<&Learner, TrainError> {
        self.schedule.learner(agent).ok_or_else(|| {
            TrainError::Schedule(format!(
                "`{}` is stepped but has no terms",
                self.schedule.agents[agent].name
            ))
        })
    }

    fn inner_grad(
        &self,
        l: &Learner,
        theta: &[f32],
        params: &[Vec<f32>],
        track: Option<(AgentId, &[f32])>,
    ) -> Grad {
        let (a_n, f) = (self.shape.actions, self.shape.features);
        let p_len = self.shape.len();
        let cfg = &self.config;
        let mut advs = Vec::new();
        for t in &l.terms {
            let r = &self.rollouts[t.group];
            let n = r.steps * r.envs;
            advs.extend(r.adv[t.seat * n..(t.seat + 1) * n].iter().map(|a| t.weight as f32 * a));
        }
        normalize(&mut advs);
        if cfg.base_advantage_shift {
            advs.iter_mut().for_each(|a| *a += 1.0);
        }
        let inv = 1.0 / advs.len().max(1) as f32;
        let mut g = vec![0.0f32; p_len];
        let mut dg = if track.is_some() { vec![0.0f32; p_len * p_len] } else { Vec::new() };
        let (mut loss, mut ent_sum) = (0.0f32, 0.0f32);
        let mut probs = [0.0f32; MAX_ACTIONS];
        let mut q = [0.0f32; MAX_ACTIONS];
        // Scratch for the forward-mode terms.
        let pp = if track.is_some() { p_len } else { 0 };
        let (mut dz, mut ds, mut dp) =
            (vec![0.0f32; a_n * pp], vec![0.0f32; pp], vec![0.0f32; a_n * pp]);
        let mut dent = vec![0.0f32; a_n * pp];
        let (mut h, mut dw) = (vec![0.0f32; p_len], vec![0.0f32; pp]);
        let (mut h_new, mut dw_new) = (vec![0.0f32; p_len], vec![0.0f32; pp]);
        let lam = cfg.dice_lambda;
        let mut offset = 0;
        for t in &l.terms {
            let r = &self.rollouts[t.group];
            let (steps, envs) = (r.steps, r.envs);
            // The learner's own seat: where it sits (its return is the term's seat only when
            // it evaluates itself; AT's adversary sits in the other seat).
            let seats = self.schedule.groups[t.group].seats;
            let seat = if seats[t.seat] == l.agent { t.seat } else { 1 - t.seat };
            let partner = seats[1 - seat];
            let partner_is_mine = track.is_some_and(|(m, _)| m == partner);
            for b in 0..envs {
                let mut fresh = true;
                for step in 0..steps {
                    let i = step * envs + b;
                    let c = advs[offset + i] * inv;
                    let (x, legal, a) =
                        (r.x_of(i, seat), r.legal_of(i, seat), r.action_of(i, seat));
                    let p = &mut probs[..a_n];
                    policy_probs(theta, self.shape, x, legal, p);
                    let hent = entropy(p);
                    ent_sum += hent;
                    loss -= c * p[a].max(1e-30).ln();
                    for k in 0..a_n {
                        if !legal[k] {
                            continue;
                        }
                        let score = if k == a { 1.0 - p[k] } else { -p[k] };
                        let dent = -p[k] * (p[k].max(1e-30).ln() + hent);
                        let coef = c * score + cfg.ent_coef * inv * dent;
                        for d in 0..f {
                            g[k * f + d] += coef * x[d];
                        }
                    }
                    let Some((_, jac)) = track else { continue };
                    if fresh {
                        h.fill(0.0);
                        dw.fill(0.0);
                    }
                    // dz[k] = Σ_d x_d J[k·f + d]: how φ moves the logits through θ.
                    dz.fill(0.0);
                    for k in 0..a_n {
                        for d in 0..f {
                            if x[d] != 0.0 {
                                let row = &jac[(k * f + d) * pp..(k * f + d + 1) * pp];
                                let out = &mut dz[k * pp..(k + 1) * pp];
                                for (o, j) in out.iter_mut().zip(row) {
                                    *o += x[d] * j;
                                }
                            }
                        }
                    }
                    // ds = d log π_θ(a)/dφ (own, through θ) + d log π_φ(a')/dφ (partner).
                    ds.fill(0.0);
                    for k in 0..a_n {
                        if legal[k] {
                            let score = if k == a { 1.0 - p[k] } else { -p[k] };
                            for (o, z) in ds.iter_mut().zip(&dz[k * pp..(k + 1) * pp]) {
                                *o += score * z;
                            }
                        }
                    }
                    if partner_is_mine {
                        let (xp, lp, ap) = (
                            r.x_of(i, 1 - seat),
                            r.legal_of(i, 1 - seat),
                            r.action_of(i, 1 - seat),
                        );
                        let qa = &mut q[..a_n];
                        policy_probs(&params[partner], self.shape, xp, lp, qa);
                        for k in 0..a_n {
                            if lp[k] {
                                let score = if k == ap { 1.0 - qa[k] } else { -qa[k] };
                                for d in 0..f {
                                    ds[k * f + d] += score * xp[d];
                                }
                            }
                        }
                    }
                    // Softmax curvature: dp[k] = p_k (dz[k] − Σ_j p_j dz[j]); and the entropy
                    // gradient e_k = −p_k (ln p_k + H) moves by
                    // de_k = −(ln p_k + H + 1) dp_k − p_k Σ_j e_j dz_j.
                    for j in 0..pp {
                        let mean: f32 = (0..a_n).map(|k| p[k] * dz[k * pp + j]).sum();
                        let mut edz = 0.0;
                        for k in 0..a_n {
                            if legal[k] {
                                edz -= p[k] * (p[k].max(1e-30).ln() + hent) * dz[k * pp + j];
                            }
                        }
                        for k in 0..a_n {
                            let dpk = p[k] * (dz[k * pp + j] - mean);
                            dp[k * pp + j] = dpk;
                            dent[k * pp + j] = if legal[k] {
                                -(p[k].max(1e-30).ln() + hent + 1.0) * dpk - p[k] * edz
                            } else {
                                0.0
                            };
                        }
                    }
                    // H_t = λ H_{t-1} + G_t and dW_t = λ dW_{t-1} + ds_t (Loaded DiCE).
                    for k in 0..a_n {
                        let score = if !legal[k] {
                            0.0
                        } else if k == a {
                            1.0 - p[k]
                        } else {
                            -p[k]
                        };
                        for d in 0..f {
                            h_new[k * f + d] = lam * h[k * f + d] + score * x[d];
                        }
                    }
                    for j in 0..pp {
                        dw_new[j] = lam * dw[j] + ds[j];
                    }
                    for row in 0..p_len {
                        let (k, d) = (row / f, row % f);
                        let out = &mut dg[row * pp..(row + 1) * pp];
                        if !self.first_order_only {
                            let (hn, ho) = (h_new[row], lam * h[row]);
                            for j in 0..pp {
                                out[j] += c * (hn * dw_new[j] - ho * lam * dw[j]);
                            }
                        }
                        if x[d] != 0.0 {
                            let ent = cfg.ent_coef * inv;
                            for j in 0..pp {
                                out[j] += (ent * dent[k * pp + j] - c * dp[k * pp + j]) * x[d];
                            }
                        }
                    }
                    std::mem::swap(&mut h, &mut h_new);
                    std::mem::swap(&mut dw, &mut dw_new);
                    fresh = r.done[i];
                }
            }
            offset += steps * envs;
        }
        Grad { g, dg, loss, entropy: ent_sum * inv }
    }
}

impl Trainer {
    /// Gradient (ascent) of manipulator `m`'s outer objective w.r.t. its parameters, through
    /// the Jacobian of its shaped base's looked-ahead parameters. Returns it and the weighted
    /// objective estimate.
    fn outer_grad(&self, l: &Learner, base: AgentId) -> (Vec<f32>, f32) {
        let (a_n, f) = (self.shape.actions, self.shape.features);
        let pp = self.shape.len();
        let theta = &self.lookahead_params[base];
        let jac = &self.jacobians[base];
        let mut advs = Vec::new();
        let mut objective = 0.0;
        for t in &l.terms {
            let r = &self.rollouts[t.group];
            let n = r.steps * r.envs;
            objective += t.weight as f32 * r.mean_return(t.seat);
            advs.extend(r.adv[t.seat * n..(t.seat + 1) * n].iter().map(|a| t.weight as f32 * a));
        }
        normalize(&mut advs);
        let inv = 1.0 / advs.len().max(1) as f32;
        // θ-gradient of the objective first; then one product with J^T.
        let mut g_theta = vec![0.0f32; pp];
        let mut probs = [0.0f32; MAX_ACTIONS];
        let mut offset = 0;
        for t in &l.terms {
            let r = &self.rollouts[t.group];
            let seats = self.schedule.groups[t.group].seats;
            let n = r.steps * r.envs;
            for i in 0..n {
                let c = advs[offset + i] * inv;
                for (seat, &agent) in seats.iter().enumerate() {
                    if agent != base {
                        continue;
                    }
                    let (x, legal, a) =
                        (r.x_of(i, seat), r.legal_of(i, seat), r.action_of(i, seat));
                    let p = &mut probs[..a_n];
                    policy_probs(theta, self.shape, x, legal, p);
                    for k in 0..a_n {
                        if legal[k] {
                            let score = if k == a { 1.0 - p[k] } else { -p[k] };
                            for d in 0..f {
                                g_theta[k * f + d] += c * score * x[d];
                            }
                        }
                    }
                }
            }
            offset += n;
        }
        let mut g_phi = vec![0.0f32; pp];
        for (row, &gt) in g_theta.iter().enumerate() {
            if gt != 0.0 {
                for (o, j) in g_phi.iter_mut().zip(&jac[row * pp..(row + 1) * pp]) {
                    *o += gt * j;
                }
            }
        }
        (g_phi, objective)
    }

    fn check(&self, what: &str, values: &[f32]) -> Result<(), TrainError> {
        if values.iter().all(|v| v.is_finite()) {
            Ok(())
        } else {
            Err(TrainError::NonFinite { update: self.update, term: what.to_string() })
        }
    }

    fn learner_of(&self, agent: AgentId) -> Result<&Learner, TrainError> {
        self.schedule.learner(agent).ok_or_else(|| {
            TrainError::Schedule(format!(
                "`{}` is stepped but has no terms",
                self.schedule.agents[agent].name
            ))
        })
    }

    fn group_label(&self, g: usize) -> String {
        let grp = &self.schedule.groups[g];
        let kind = match grp.kind {
            GroupKind::Inner => "inner",
            GroupKind::Outer => "outer",
        };
        let name = |a: usize| self.schedule.agents[a].name.as_str();
        format!("{}|{} ({kind})", name(grp.seats[0]), name(grp.seats[1]))
    }

    /// Run one update: every phase of the schedule, in order. On a NaN or inf the update is
    /// abandoned with an error naming it and the term; parameters may be partly stepped, so
    /// the caller keeps the last checkpoint.
    pub fn update(&mut self) -> Result<UpdateMetrics, TrainError> {
        if self.envs.is_empty() || self.update % self.config.checkpoint_every == 0 {
            self.remake_envs()?;
        }
        let mut metrics = UpdateMetrics { update: self.update, ..Default::default() };
        let phases = self.schedule.phases.clone();
        let inner_groups: Vec<usize> = (0..self.schedule.groups.len())
            .filter(|&g| self.schedule.groups[g].kind == GroupKind::Inner)
            .collect();
        let mut stale = false;
        let per_learner = self.schedule.groups.len()
            * self.config.num_envs
            * self.rollouts.first().map_or(1, |r| r.steps);
        let small = per_learner < PARALLEL_MIN_SAMPLES;
        for phase in &phases {
            match phase {
                Phase::InnerRollouts { groups } => {
                    self.rollout(groups, false, 0);
                    stale = false;
                }
                Phase::Lookahead { learners } => {
                    for (la, p) in self.lookahead_params.iter_mut().zip(&self.params) {
                        la.copy_from_slice(p);
                    }
                    for j in &mut self.jacobians {
                        j.fill(0.0);
                    }
                    for k in 0..self.config.lookahead {
                        if k > 0 {
                            self.rollout(&inner_groups, true, k.min(4000) as u64);
                        }
                        let ctx = self.ctx();
                        let (la, jac, manip) =
                            (&self.lookahead_params, &self.jacobians, &self.manipulator_of);
                        let one = |&b: &AgentId| {
                            let l = ctx.learner_of(b)?;
                            let track = manip[b].map(|m| (m, jac[b].as_slice()));
                            Ok(ctx.inner_grad(l, &la[b], la, track))
                        };
                        let grads: Vec<Result<Grad, TrainError>> = if small {
                            learners.iter().map(one).collect()
                        } else {
                            learners.par_iter().map(one).collect()
                        };
                        for (&b, grad) in learners.iter().zip(grads) {
                            let grad = grad?;
                            let name =
                                format!("lookahead {k} of `{}`", self.schedule.agents[b].name);
                            self.check(&name, &grad.g)?;
                            self.check(&name, &grad.dg)?;
                            let lr = self.config.lookahead_lr;
                            for (t, g) in self.lookahead_params[b].iter_mut().zip(&grad.g) {
                                *t += lr * g;
                            }
                            if !grad.dg.is_empty() {
                                for (j, d) in self.jacobians[b].iter_mut().zip(&grad.dg) {
                                    *j += lr * d;
                                }
                            }
                        }
                    }
                    stale = true;
                }
                Phase::OuterRollouts { groups } => self.rollout(groups, true, TAG_OUTER),
                Phase::ManipulatorStep { learners } => {
                    let mut steps = Vec::new();
                    for &m in learners {
                        let Role::Manipulator { shapes } = self.schedule.agents[m].role else {
                            return Err(TrainError::Schedule(format!(
                                "`{}` takes a manipulator step but is no manipulator",
                                self.schedule.agents[m].name
                            )));
                        };
                        let (mut g, objective) = self.outer_grad(self.learner_of(m)?, shapes);
                        let name = &self.schedule.agents[m].name;
                        self.check(&format!("manipulator step of `{name}`"), &g)?;
                        let gn = norm(&g);
                        let max = self.config.manipulator_max_grad_norm;
                        if max > 0.0 && gn > max {
                            g.iter_mut().for_each(|v| *v *= max / gn);
                        }
                        metrics.losses.push((name.clone(), -objective));
                        metrics.grad_norms.push((name.clone(), gn));
                        steps.push((m, g));
                    }
                    for (m, g) in steps {
                        let (opt, lr) = (self.config.optimizer, self.config.manipulator_lr);
                        apply(opt, lr, &mut self.params[m], &g, &mut self.agent_opt[m]);
                    }
                    stale = true;
                }
                Phase::BaseStep { learners } => {
                    if stale && !self.config.reuse_lookahead_rollouts {
                        self.rollout(&inner_groups, false, TAG_BASE);
                    }
                    let ctx = self.ctx();
                    let params = &self.params;
                    let one = |&b: &AgentId| {
                        Ok(ctx.inner_grad(ctx.learner_of(b)?, &params[b], params, None))
                    };
                    let grads: Vec<Result<Grad, TrainError>> = if small {
                        learners.iter().map(one).collect()
                    } else {
                        learners.par_iter().map(one).collect()
                    };
                    for (&b, grad) in learners.iter().zip(grads) {
                        let grad = grad?;
                        let name = self.schedule.agents[b].name.clone();
                        self.check(&format!("base step of `{name}`"), &grad.g)?;
                        self.check(&format!("base loss of `{name}`"), &[grad.loss])?;
                        metrics.losses.push((name.clone(), grad.loss));
                        metrics.grad_norms.push((name.clone(), norm(&grad.g)));
                        metrics.entropy.push((name, grad.entropy));
                        let (opt, lr) = (self.config.optimizer, self.config.base_lr);
                        apply(opt, lr, &mut self.params[b], &grad.g, &mut self.agent_opt[b]);
                    }
                }
                Phase::CriticStep { groups } => {
                    for &g in groups {
                        let critic = &self.critics[g];
                        let mut grad = vec![0.0; critic.weights.len()];
                        let loss =
                            critic.loss_grad(&self.rollouts[g], self.config.vf_coef, &mut grad);
                        let label = self.group_label(g);
                        self.check(&format!("critic of {label}"), &[loss])?;
                        grad.iter_mut().for_each(|v| *v = -*v);
                        let (opt, lr) = (self.config.optimizer, self.config.critic_lr);
                        apply(
                            opt,
                            lr,
                            &mut self.critics[g].weights,
                            &grad,
                            &mut self.critic_opt[g],
                        );
                        metrics.losses.push((format!("critic {label}"), loss));
                    }
                }
            }
        }
        for g in 0..self.schedule.groups.len() {
            let r = &self.rollouts[g];
            metrics.returns.push((self.group_label(g), [r.mean_return(0), r.mean_return(1)]));
        }
        metrics.wall_s = self.started.elapsed().as_secs_f64();
        self.update += 1;
        Ok(metrics)
    }

    /// Probabilities of `agent`'s policy in each seat of a matrix game (the observation is
    /// the seat's one-hot; the legal mask is the seat's action count).
    pub fn matrix_policy(&self, agent: AgentId) -> [Vec<f32>; NUM_AGENTS] {
        policy_table(&self.params[agent], self.shape, self.features, &self.env_name)
    }

    /// Restart the wall clock (after a resume).
    pub fn restart_clock(&mut self) {
        self.started = Instant::now();
    }
}

/// Per-seat action probabilities of parameters `theta` on the reset state of `env_name`
/// (for matrix games: the whole policy). Empty rows if the env cannot be made.
pub fn policy_table(
    theta: &[f32],
    shape: PolicyShape,
    features: Features,
    env_name: &str,
) -> [Vec<f32>; NUM_AGENTS] {
    let Ok(mut env) = env::make(env_name, 1, 0, &Default::default()) else {
        return [Vec::new(), Vec::new()];
    };
    let batch = env.reset();
    std::array::from_fn(|seat| {
        let obs = batch.obs.slice(ndarray::s![0, seat, ..]).to_vec();
        let legal = batch.legal.slice(ndarray::s![0, seat, ..]).to_vec();
        let mut x = obs.clone();
        if features.append_legal {
            x.extend(legal.iter().map(|&l| if l { 1.0 } else { 0.0 }));
        }
        let mut p = vec![0.0; shape.actions];
        policy_probs(theta, shape, &x, &legal, &mut p);
        let n = legal.iter().filter(|&&l| l).count();
        p.truncate(legal.iter().rposition(|&l| l).map_or(n, |i| i + 1));
        p
    })
}

#[cfg(test)]
mod tests {
    use std::rc::Rc;

    use ndarray::Array2;

    use super::*;
    use crate::autodiff::Tape;
    use crate::autodiff::Var;
    use crate::train::edges;

    fn wave(i: usize, k: f64) -> f64 {
        ((i as f64 + 1.0) * k).sin()
    }

    fn log_probs<'t>(
        tape: &'t Tape<f64>,
        params: Var<'t, f64>,
        r: &Rollout,
        seat: usize,
    ) -> (Var<'t, f64>, Var<'t, f64>, Rc<Array2<bool>>) {
        let (n, f, a_n) = (r.steps * r.envs, r.features, r.actions);
        let x = Array2::from_shape_fn((n, f), |(i, d)| r.x_of(i, seat)[d] as f64);
        let mask = Rc::new(Array2::from_shape_fn((n, a_n), |(i, k)| r.legal_of(i, seat)[k]));
        let idx: Rc<[usize]> = (0..n).map(|i| r.action_of(i, seat)).collect();
        let all = tape.leaf(x).matmul_t(params, false, true).log_softmax(Some(&mask));
        (all.gather(&idx), all, mask)
    }

    /// The Loaded DiCE surrogate of agent 0 against its manipulator (agent 1), plus entropy.
    fn surrogate<'t>(
        tape: &'t Tape<f64>,
        th: Var<'t, f64>,
        phi: Var<'t, f64>,
        tr: &Trainer,
        learner: &Learner,
        advs: &[f32],
    ) -> Var<'t, f64> {
        let inv = 1.0 / advs.len() as f64;
        let mut total = tape.scalar(0.0);
        for (ti, t) in learner.terms.iter().enumerate() {
            let r = &tr.rollouts[t.group];
            let (steps, envs) = (r.steps, r.envs);
            let n = steps * envs;
            let seats = tr.schedule.groups[t.group].seats;
            let own = if seats[t.seat] == 0 { t.seat } else { 1 - t.seat };
            let (own_lp, own_all, own_mask) = log_probs(tape, th, r, own);
            let (partner_lp, _, _) = log_probs(tape, phi, r, 1 - own);
            let s = (own_lp + partner_lp).reshape((steps, envs));
            let resets = Rc::new(Array2::from_shape_fn((steps, envs), |(t, b)| {
                t == 0 || r.done[(t - 1) * envs + b]
            }));
            let w = s.scan(0.9, &resets, false);
            let ratio = w.magic_box() - (w - s).magic_box();
            let c = Array2::from_shape_fn((steps, envs), |(t, b)| {
                advs[ti * n + t * envs + b] as f64 * inv
            });
            let pg = (ratio * tape.leaf(c)).sum();
            let ent = -(own_all.exp() * own_all).keep(&own_mask, false).sum();
            total = total + pg + ent.scale(0.1 * inv);
        }
        total
    }

    /// Two differentiable lookahead steps through a multi-step Loaded DiCE surrogate (with a
    /// mid-rollout episode reset, illegal actions, entropy), computed here in closed form with
    /// forward-mode Jacobians, against the tape engine differentiating the same surrogate.
    #[test]
    fn lookahead_jacobian_matches_reverse_mode_autodiff() {
        let schedule = edges::schedule(
            "check",
            &[("b", None, Role::Base), ("m", Some("b"), Role::Manipulator { shapes: 0 })],
            &[edges::edge("b", "b", "m", 1.0), edges::edge("m", "b", "b", 1.0)],
        )
        .unwrap();
        let mut config = Config::defaults("matrix", 0.0);
        config.num_envs = 2;
        config.rollout_len = Some(3);
        config.ent_coef = 0.1;
        config.dice_lambda = 0.9;
        let mut tr = Trainer::new(schedule, config, "matrix:explode").unwrap();
        let (a_n, f) = (tr.shape.actions, tr.shape.features);
        let (steps, envs) = (3, 2);
        let n = steps * envs;
        for g in 0..2 {
            let r = &mut tr.rollouts[g];
            for (i, x) in r.x.iter_mut().enumerate() {
                *x = wave(i + 17 * g, 0.7) as f32;
            }
            for i in 0..n {
                for seat in 0..2 {
                    let o = (i * 2 + seat) * a_n;
                    let a = (i + seat + g) % a_n;
                    for k in 0..a_n {
                        r.legal[o + k] = k == a || (k + i + seat) % 3 != 0;
                    }
                    r.action[i * 2 + seat] = a as u32;
                }
            }
            for (i, v) in r.adv.iter_mut().enumerate() {
                *v = wave(i + 5 * g, 1.3) as f32;
            }
            r.done.fill(false);
            r.done[0] = true; // env 0's episode ends at t = 0: W restarts at t = 1.
        }
        tr.params[0] = (0..a_n * f).map(|i| wave(i, 0.4) as f32 * 0.5).collect();
        tr.params[1] = (0..a_n * f).map(|i| wave(i, 0.9) as f32 * 0.5).collect();
        let lr = 0.5f32;

        // Closed form / forward mode, as the Lookahead phase runs it.
        let p_len = a_n * f;
        let mut la = tr.params.clone();
        let mut jac = vec![0.0f32; p_len * p_len];
        for _ in 0..2 {
            let ctx = tr.ctx();
            let l = ctx.learner_of(0).unwrap();
            let grad = ctx.inner_grad(l, &la[0], &la, Some((1, &jac)));
            for (t, g) in la[0].iter_mut().zip(&grad.g) {
                *t += lr * g;
            }
            for (j, d) in jac.iter_mut().zip(&grad.dg) {
                *j += lr * d;
            }
        }

        // Reverse mode on the tape, in f64.
        let tape = Tape::<f64>::new();
        let to64 = |v: &[f32]| Array2::from_shape_fn((a_n, f), |(k, d)| v[k * f + d] as f64);
        let theta = tape.leaf(to64(&tr.params[0]));
        let phi = tape.leaf(to64(&tr.params[1]));
        let learner = tr.schedule.learner(0).unwrap().clone();
        let mut advs = Vec::new();
        for t in &learner.terms {
            let r = &tr.rollouts[t.group];
            advs.extend(r.adv[t.seat * n..(t.seat + 1) * n].iter().map(|a| t.weight as f32 * a));
        }
        crate::rl::normalize(&mut advs);
        let mut th = theta;
        for _ in 0..2 {
            let g = tape.grad(surrogate(&tape, th, phi, &tr, &learner, &advs), &[th])[0];
            th = th + g.scale(lr as f64);
        }
        let theta2 = th.value();
        for k in 0..a_n {
            for d in 0..f {
                let (ours, tape_v) = (la[0][k * f + d] as f64, theta2[(k, d)]);
                assert!((ours - tape_v).abs() < 1e-4, "θ'[{k},{d}]: {ours} vs {tape_v}");
            }
        }
        let v = Array2::from_shape_fn((a_n, f), |(k, d)| wave(k * f + d, 2.1));
        let dphi = tape.grad((th * tape.leaf(v.clone())).sum(), &[phi])[0].value();
        let mut max_abs = 0.0f64;
        for j in 0..p_len {
            let ours: f64 =
                (0..p_len).map(|row| v[(row / f, row % f)] * jac[row * p_len + j] as f64).sum();
            let theirs = dphi[(j / f, j % f)];
            max_abs = max_abs.max(theirs.abs());
            assert!((ours - theirs).abs() < 1e-4, "dθ'/dφ·v [{j}]: {ours} vs {theirs}");
        }
        assert!(max_abs > 1e-3, "the check is vacuous: {dphi:?}");
    }
}
