//! The whole state of a training run between two updates, as one value: every agent's
//! parameters and optimizer state, every rollout group's critic (mixed-play groups'
//! included), the update counter, every group's envs (games and random streams) and where
//! each group's episodes stand between rollouts (for `continue_episodes`). The
//! trainer's other randomness is derived from the seed and the update counter, so this is
//! all a resume needs to continue bit for bit.
//!
//! [`crate::run::checkpoint`] writes and reads it; [`Trainer::state`] and
//! [`Trainer::set_state`] are the only way in and out of the trainer.

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use super::trainer::{GroupState, Trainer};
use super::TrainError;
use crate::compile::{GroupId, Role};
use crate::nn::{Activation, AdamState, OptState, OptimisticState, Params};
use crate::rl::EpisodeCarry;

/// What an agent is in a run: the spec's role without its links.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentRole {
    /// Learns and is kept.
    Base,
    /// Learns only during training, through its base's learning; not kept by evaluation.
    Manipulator,
    /// Loaded and frozen.
    Fixed,
}

impl AgentRole {
    /// The role of a compiled agent.
    pub fn of(role: &Role) -> Self {
        match role {
            Role::Base => AgentRole::Base,
            Role::Manipulator { .. } => AgentRole::Manipulator,
            Role::Fixed => AgentRole::Fixed,
        }
    }

    /// Whether evaluation and `--load` may use the agent (bases and fixed agents).
    pub fn is_kept(self) -> bool {
        self != AgentRole::Manipulator
    }
}

/// An optimizer's state, named for what it holds.
#[derive(Clone, Debug, PartialEq)]
pub enum OptimizerState {
    /// Plain gradient steps keep nothing.
    Sgd,
    /// Adam's step count and moments, one tensor per parameter.
    Adam {
        /// Steps taken.
        steps: u64,
        /// First moments.
        m: Vec<Array2<f32>>,
        /// Second moments.
        v: Vec<Array2<f32>>,
    },
    /// Optimistic gradient descent's previous gradient, one tensor per parameter.
    Optimistic {
        /// `g_{t−1}`.
        prev_grad: Vec<Array2<f32>>,
    },
}

impl OptimizerState {
    /// Name of the kind, as the checkpoint's manifest writes it.
    pub fn kind(&self) -> &'static str {
        match self {
            OptimizerState::Sgd => "sgd",
            OptimizerState::Adam { .. } => "adam",
            OptimizerState::Optimistic { .. } => "optimistic",
        }
    }

    /// The state's tensors with their names (`adam_m`, `adam_v`, `prev_grad`).
    pub fn slots(&self) -> Vec<(&'static str, &[Array2<f32>])> {
        match self {
            OptimizerState::Sgd => Vec::new(),
            OptimizerState::Adam { m, v, .. } => vec![("adam_m", m.as_slice()), ("adam_v", v)],
            OptimizerState::Optimistic { prev_grad } => vec![("prev_grad", prev_grad.as_slice())],
        }
    }

    fn from_opt(state: &OptState<Array2<f32>>) -> Self {
        match state {
            OptState::Sgd => OptimizerState::Sgd,
            OptState::Adam(a) => {
                OptimizerState::Adam { steps: a.count, m: a.mu.clone(), v: a.nu.clone() }
            }
            OptState::Optimistic(o) => {
                OptimizerState::Optimistic { prev_grad: o.prev_grads.clone() }
            }
        }
    }

    fn into_opt(self) -> OptState<Array2<f32>> {
        match self {
            OptimizerState::Sgd => OptState::Sgd,
            OptimizerState::Adam { steps, m, v } => {
                OptState::Adam(AdamState { count: steps, mu: m, nu: v })
            }
            OptimizerState::Optimistic { prev_grad } => {
                OptState::Optimistic(OptimisticState { prev_grads: prev_grad })
            }
        }
    }
}

/// One network with its optimizer state.
#[derive(Clone, Debug, PartialEq)]
pub struct NetState {
    /// Parameters by name (`layers.{i}.weight|bias`).
    pub params: Params<f32>,
    /// Its optimizer's state.
    pub opt: OptimizerState,
}

/// One agent of the run.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentState {
    /// The spec's name.
    pub name: String,
    /// What it is.
    pub role: AgentRole,
    /// Its policy network.
    pub net: NetState,
}

/// Network shapes and feature layout shared by every policy of the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetShape {
    /// Actions of the env (the policy's outputs).
    pub actions: usize,
    /// Feature row length (the networks' inputs).
    pub features: usize,
    /// Observation length of the env.
    pub obs_dim: usize,
    /// Whether the legal mask is appended to observations.
    pub append_legal: bool,
    /// Hidden layer widths of every policy and critic.
    pub hidden: Vec<usize>,
    /// Their nonlinearity.
    pub activation: Activation,
}

/// One rollout group between two updates: what its next rollout and critic step go on from.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupSnapshot {
    /// Its critic.
    pub critic: NetState,
    /// The group has a switch step (mixed play): its critic also reads the switch flag
    /// (`rl::switching_critic_spec`).
    pub has_switch: bool,
    /// Its envs as [`crate::env::VecEnv::snapshot`] bytes.
    pub envs: Vec<u8>,
    /// Its episodes between rollouts (`Rollout::episodes`): what a continued rollout takes
    /// over besides the envs. `None` when read from a checkpoint that did not hold them: the
    /// group then starts new episodes. A checkpoint holds the episodes of no group
    /// (`rpgc-checkpoint/2`), or of the first groups in schedule order, as its format numbers
    /// them.
    pub episodes: Option<EpisodeCarry>,
}

/// The state of a run between two updates.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainState {
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Env registry name.
    pub env: String,
    /// Updates done.
    pub update: usize,
    /// Network shapes.
    pub shape: NetShape,
    /// Agents in schedule order.
    pub agents: Vec<AgentState>,
    /// The rollout groups in schedule order (a checkpoint of `rpgc-checkpoint/2` holds only
    /// those without a switch step, which the schedule numbers first).
    pub groups: Vec<GroupSnapshot>,
}

impl TrainState {
    /// Every tensor (parameters and optimizer state) with a readable name, for checks.
    pub fn tensors(&self) -> Vec<(String, &Array2<f32>)> {
        let mut out = Vec::new();
        let nets = self.agents.iter().map(|a| (format!("agent `{}`", a.name), &a.net));
        let critics =
            self.groups.iter().enumerate().map(|(g, s)| (format!("critic {g}"), &s.critic));
        for (who, net) in nets.chain(critics) {
            for (name, value) in &net.params.entries {
                out.push((format!("{who} {name}"), value));
            }
            for (slot, values) in net.opt.slots() {
                for ((name, _), value) in net.params.entries.iter().zip(values) {
                    out.push((format!("{who} {slot} {name}"), value));
                }
            }
        }
        out
    }

    /// The first tensor holding a NaN or an infinity, by name.
    pub fn first_non_finite(&self) -> Option<String> {
        let tensor = self.tensors().into_iter().find(|(_, v)| v.iter().any(|x| !x.is_finite()));
        let episodes = || {
            let bad = self.groups.iter().position(|s| {
                s.episodes.as_ref().is_some_and(|e| e.returns.iter().any(|x| !x.is_finite()))
            });
            bad.map(|g| format!("episode returns of group {g}"))
        };
        tensor.map(|(name, _)| name).or_else(episodes)
    }

    /// The groups with a switch step, in schedule order.
    pub fn switching(&self) -> Vec<GroupId> {
        (self.groups.iter().enumerate()).filter(|(_, s)| s.has_switch).map(|(g, _)| g).collect()
    }

    /// How many groups hold their episodes (a leading run of the groups, see
    /// [`GroupSnapshot::episodes`]).
    fn groups_with_episodes(&self) -> usize {
        self.groups.iter().filter(|s| s.episodes.is_some()).count()
    }
}

impl Trainer {
    /// The run's state now (envs made first if no update ran yet).
    pub fn state(&mut self) -> Result<TrainState, TrainError> {
        if !self.has_envs() {
            self.remake_envs()?;
        }
        let net = |params: &Params<f32>, opt: &OptState<Array2<f32>>| NetState {
            params: params.clone(),
            opt: OptimizerState::from_opt(opt),
        };
        let group = |(g, state): (usize, &GroupState)| GroupSnapshot {
            critic: net(&state.critic.params, &state.critic.opt),
            has_switch: self.schedule.groups[g].has_switch(),
            envs: state.envs.as_ref().map(|e| e.snapshot()).unwrap_or_default(),
            // A checkpoint does not hold the switch clocks: such groups start new episodes
            // on a resume.
            episodes: Some(EpisodeCarry { clock: None, ..state.rollout.episodes() }),
        };
        Ok(TrainState {
            algorithm: self.schedule.algorithm.clone(),
            env: self.env_name.clone(),
            update: self.update,
            shape: NetShape {
                actions: self.shape.actions,
                features: self.shape.features,
                obs_dim: self.features.obs_dim,
                append_legal: self.features.append_legal,
                hidden: self.shape.hidden.clone(),
                activation: self.shape.activation,
            },
            agents: self
                .schedule
                .agents
                .iter()
                .zip(&self.agents)
                .map(|(a, p)| AgentState {
                    name: a.name.clone(),
                    role: AgentRole::of(&a.role),
                    net: net(&p.params, &p.opt),
                })
                .collect(),
            groups: self.groups.iter().enumerate().map(group).collect(),
        })
    }

    /// The groups with a switch step, in schedule order.
    fn switching(&self) -> Vec<GroupId> {
        (0..self.schedule.groups.len()).filter(|&g| self.schedule.groups[g].has_switch()).collect()
    }

    /// The first parameter or optimizer tensor holding a NaN or an infinity, named with the
    /// step that wrote it (an agent's tensors change only in its own role's step).
    pub fn first_non_finite(&self) -> Option<String> {
        let bad = |v: &Array2<f32>| v.iter().any(|x| !x.is_finite());
        fn opt_slots(o: &OptState<Array2<f32>>) -> Vec<(&'static str, &[Array2<f32>])> {
            match o {
                OptState::Sgd => Vec::new(),
                OptState::Adam(a) => vec![("adam_m", a.mu.as_slice()), ("adam_v", &a.nu)],
                OptState::Optimistic(p) => vec![("prev_grad", p.prev_grads.as_slice())],
            }
        }
        let agents = self.schedule.agents.iter().zip(&self.agents).map(|(a, state)| {
            let step = match a.role {
                Role::Base => format!("the base step of `{}`", a.name),
                Role::Manipulator { .. } => format!("the manipulator step of `{}`", a.name),
                Role::Fixed => format!("the loaded agent `{}`", a.name),
            };
            (format!("agent/{}", a.name), step, &state.params, &state.opt)
        });
        let critics = self.groups.iter().enumerate().map(|(g, group)| {
            let c = &group.critic;
            (format!("critic/{g}"), format!("the critic step of group {g}"), &c.params, &c.opt)
        });
        for (prefix, step, params, opt) in agents.chain(critics) {
            for (name, value) in &params.entries {
                if bad(value) {
                    return Some(format!("{step} (tensor `{prefix}/{name}`)"));
                }
            }
            if let Some((slot, _)) = opt_slots(opt).into_iter().find(|(_, v)| v.iter().any(bad)) {
                return Some(format!("{step} (optimizer state `{prefix}/{slot}`)"));
            }
        }
        None
    }

    /// The agent whose policy parameters are largest in magnitude, with that magnitude and
    /// the step that wrote them: the likely cause when sampling finds logits overflowed
    /// although every parameter is finite.
    pub fn largest_policy(&self) -> Option<String> {
        let max_abs = |p: &Params<f32>| {
            p.entries.iter().flat_map(|(_, v)| v.iter()).fold(0.0f32, |m, x| m.max(x.abs()))
        };
        let (i, m) = self
            .agents
            .iter()
            .map(|a| max_abs(&a.params))
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        let a = &self.schedule.agents[i];
        let step = match a.role {
            Role::Base => "base",
            Role::Manipulator { .. } => "manipulator",
            Role::Fixed => return None,
        };
        Some(format!("the {step} step of `{}` (its parameters reach |{m:e}|)", a.name))
    }

    /// Continue from `state`: a state of this run's algorithm, env and networks (checked;
    /// the optimizer kinds must be the ones this run's config chooses).
    pub fn set_state(&mut self, state: TrainState) -> Result<(), TrainError> {
        self.check_state(&state)?;
        // Every group's envs first: a snapshot that does not restore leaves the trainer as
        // it was.
        let mut envs = Vec::with_capacity(state.groups.len());
        for (g, saved) in state.groups.iter().enumerate() {
            let (cfg, name) = (&self.config, &self.env_name);
            let mut env =
                crate::env::make(name, cfg.rollout.num_envs, cfg.seed, &cfg.rollout.env_options)?;
            env.restore(&saved.envs).map_err(|e| mismatch(format!("group {g}: {e}")))?;
            envs.push(env);
        }
        for (agent, a) in self.agents.iter_mut().zip(state.agents) {
            self.policy.check(&a.net.params)?;
            agent.params = a.net.params;
            agent.opt = a.net.opt.into_opt();
        }
        for ((g, group), (saved, envs)) in
            self.groups.iter_mut().enumerate().zip(state.groups.into_iter().zip(envs))
        {
            let critic = &mut group.critic;
            critic.spec.check(&saved.critic.params)?;
            critic.params = saved.critic.params;
            critic.opt = saved.critic.opt.into_opt();
            group.rollout.restart_episodes();
            if let Some(carry) = saved.episodes {
                group
                    .rollout
                    .resume_episodes(carry)
                    .map_err(|e| mismatch(format!("group {g}: {e}")))?;
            }
            group.envs = Some(envs);
        }
        self.update = state.update;
        Ok(())
    }

    /// Refuses a state of another run, or one that lacks what this run continues from.
    fn check_state(&self, state: &TrainState) -> Result<(), TrainError> {
        let names: Vec<&str> = self.schedule.agents.iter().map(|a| a.name.as_str()).collect();
        let theirs: Vec<&str> = state.agents.iter().map(|a| a.name.as_str()).collect();
        if state.algorithm != self.schedule.algorithm || names != theirs {
            return Err(mismatch(format!(
                "holds `{}` (agents {}), this run is `{}` (agents {})",
                state.algorithm,
                theirs.join(", "),
                self.schedule.algorithm,
                names.join(", ")
            )));
        }
        // A game file by another path is the same env (its content is checked by the
        // run record before a state is read).
        if !crate::env::same_env_name(&state.env, &self.env_name) {
            return Err(mismatch(format!(
                "is of `{}`, this run of `{}`",
                state.env, self.env_name
            )));
        }
        if state.shape.hidden != self.shape.hidden
            || state.shape.activation != self.shape.activation
            || state.shape.features != self.shape.features
        {
            return Err(mismatch(format!(
                "has networks {:?} {:?} over {} features, this run {:?} {:?} over {}",
                state.shape.hidden,
                state.shape.activation,
                state.shape.features,
                self.shape.hidden,
                self.shape.activation,
                self.shape.features
            )));
        }
        self.check_groups(state)?;
        let kind = |o: &OptState<Array2<f32>>| match o {
            OptState::Sgd => "sgd",
            OptState::Adam(_) => "adam",
            OptState::Optimistic(_) => "optimistic",
        };
        let critics = self.groups.iter().map(|g| &g.critic.opt);
        let policies = self.agents.iter().map(|a| &a.opt);
        let ours: Vec<&str> = policies.chain(critics).map(kind).collect();
        let saved: Vec<&str> = (state.agents.iter().map(|a| &a.net))
            .chain(state.groups.iter().map(|s| &s.critic))
            .map(|n| n.opt.kind())
            .collect();
        if ours != saved {
            return Err(mismatch(format!(
                "has optimizers {saved:?} (agents, then critics), this run's config chooses {ours:?}"
            )));
        }
        Ok(())
    }

    /// Refuses a state whose rollout groups, mixed-play groups or episodes do not fit this
    /// run's: a checkpoint written before rpgc saved mixed-play critics and envs, and
    /// episodes between rollouts, cannot continue a run that needs them exactly.
    fn check_groups(&self, state: &TrainState) -> Result<(), TrainError> {
        let (all, switching) = (self.groups.len(), self.switching());
        let groups = all - switching.len();
        let old = "it was written by an rpgc version that did not save them \
                   (`rpgc-checkpoint/2`), and resuming would restart them: train this run \
                   again into a new --out";
        let theirs = state.switching();
        if state.groups.len() != all || theirs != switching {
            // Format 2 holds the groups without a switch step (the schedule numbers them
            // first) and none of the others.
            let plain_only = state.groups.len() == groups && theirs.is_empty();
            if plain_only && !switching.is_empty() {
                return Err(mismatch(format!(
                    "holds no state of this run's {} mixed-play groups (critics, envs): {old}",
                    switching.len()
                )));
            }
            return Err(mismatch(format!(
                "has {} rollout groups (with a switch step: {theirs:?}), this run {all} \
                 rollout groups (with a switch step: {switching:?})",
                state.groups.len(),
            )));
        }
        match state.groups_with_episodes() {
            0 if self.config.rollout.continue_episodes => Err(mismatch(format!(
                "holds no episodes in progress, which `continue_episodes: true` goes on with: \
                 {old}"
            ))),
            // The groups without a switch step (a checkpoint that held no others' episodes:
            // those start new episodes), or every group.
            n if n != 0 && n != groups && n != all => {
                Err(mismatch(format!("has the episodes of {n} rollout groups, this run {all}")))
            }
            _ => Ok(()),
        }
    }
}

/// A checkpoint that does not fit the run, said of the checkpoint.
fn mismatch(what: String) -> TrainError {
    TrainError::StateMismatch(format!("the checkpoint {what}"))
}
