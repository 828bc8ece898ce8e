//! Mixed-play rollouts ([`crate::compile::MixedGroup`], the language's `A | B ~> C` seats):
//! a seat's acting policy changes at a switch step drawn per env and per episode, and each
//! group has a critic that knows which part of the episode it values.
//!
//! The switch steps are drawn as CoMeDi's code draws them (`Diverse-Conventions`,
//! `CoMeDi/train/XD/xd_player.py`, `collect_mp_episode`/`next_mp_step`, and
//! `partner_agents.py`, `MixedAgent`): not at random but stratified, env `j` of `T − 1` envs
//! switching at step `T − 1 − j` in one episode and `j + 1` in the next, so that every step
//! `1..T` is a switch step equally often; before the switch each seat's action comes from one
//! of its pre-switch agents drawn uniformly per step and per seat (`rand < 0.5` between the
//! learner and the partner there). With `B` envs, env `b` takes slot `b mod (T − 1)` and the
//! episode's parity alternates with the update. An env whose episodes last one step
//! (`T < 2`, matrix games) has no switch step: its episodes are all "before", as CoMeDi's
//! code, which keeps `T − 1` mixed-play envs, has none.
//!
//! The group's critic sees both seats' features and, per seat, a phase feature (1 from the
//! switch on). Its targets are the return of the part the sample is in: GAE treats the
//! switch as an episode boundary, so a sample before the switch values only the rewards
//! before it and a sample after only the rewards after; the loss terms' Loaded DiCE weights
//! restart there too (the policy rollout's `done` marks the same boundary).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::Trainer;
use crate::compile::{AgentId, GroupKind, MixedGroup, Part};
use crate::env::{VecEnv, NUM_AGENTS};
use crate::nn::{categorical, MlpSpec, NnError, Params, Workspace};
use crate::rl::{critic_values, Features, Rollout};
use crate::train::TrainError;

/// Tag of mixed rollouts in the random stream.
const TAG_MIXED: u64 = 4003;

/// One mixed group's last rollout.
#[derive(Clone, Debug, Default)]
pub struct MixedRollout {
    /// The policies' view: feature rows, legal masks, actions, rewards, advantages; `done`
    /// marks episode ends and switch steps (where Loaded DiCE's weights restart).
    pub policy: Rollout,
    /// The critic's view: rows with the phase feature appended, the same rewards and
    /// boundaries; its values, returns and advantages.
    pub critic: Rollout,
    /// `[T][B][seat]`: the agent that chose the action.
    pub actor: Vec<AgentId>,
    /// `[T][B]`: the sample is at or after its episode's switch step.
    pub after: Vec<bool>,
    /// Episodes that ended in the rollout (at least `B`, for mean returns).
    pub episodes: usize,
}

impl MixedRollout {
    /// Whether sample `i` lies in `part`.
    pub fn in_part(&self, i: usize, part: Part) -> bool {
        self.after[i] == (part == Part::After)
    }

    /// Mean return per episode of `seat` over `part`.
    pub fn mean_part_return(&self, seat: usize, part: Part) -> f32 {
        let n = self.policy.len();
        let total: f32 = (0..n)
            .filter(|&i| self.in_part(i, part))
            .map(|i| self.policy.reward[seat * n + i])
            .sum();
        total / self.episodes.max(1) as f32
    }
}

/// The switch step of env `b` in its episode `episode`, for episodes of `len` steps
/// (`usize::MAX` when an episode is too short to have one).
pub fn switch_step(b: usize, episode: usize, len: usize) -> usize {
    if len < 2 {
        return usize::MAX;
    }
    let j = b % (len - 1);
    if episode.is_multiple_of(2) {
        len - 1 - j
    } else {
        j + 1
    }
}

/// What one mixed rollout reads.
pub struct MixedCollect<'a> {
    /// The policy network of every agent.
    pub spec: &'a MlpSpec,
    /// Every agent's parameters.
    pub params: &'a [Params<f32>],
    /// Who plays each seat.
    pub group: &'a MixedGroup,
    /// Feature rows.
    pub features: Features,
    /// Weight of the shaping reward.
    pub shaped_factor: f32,
    /// Episode length of the env (the switch steps' range).
    pub episode_len: usize,
    /// Episode index of every env's first episode (its parity picks the stratification).
    pub first_episode: usize,
}

impl MixedCollect<'_> {
    /// Roll out `T = out.policy.steps` steps of `env` from a reset.
    ///
    /// # Errors
    /// When some seat has no legal action (a broken env).
    pub fn run(
        &self,
        env: &mut dyn VecEnv,
        out: &mut MixedRollout,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), NnError> {
        let (steps, envs) = (out.policy.steps, out.policy.envs);
        let n = steps * envs;
        let (od, na, f) = (env.spec().obs_dim, out.policy.actions, out.policy.features);
        let mut x = vec![0.0; n * NUM_AGENTS * f];
        let mut xc = vec![0.0; n * NUM_AGENTS * (f + 1)];
        out.actor = vec![0; n * NUM_AGENTS];
        out.after = vec![false; n];
        out.episodes = 0;
        let mut ep_step = vec![0usize; envs];
        let mut episode = vec![self.first_episode; envs];
        let mut switch: Vec<usize> =
            (0..envs).map(|b| switch_step(b, self.first_episode, self.episode_len)).collect();
        let mut obs = ndarray::Array2::<f32>::zeros((envs, f));
        let mut mask = ndarray::Array2::from_elem((envs, na), false);
        let mut logp = ndarray::Array2::<f32>::zeros((envs, na));
        let mut picked = vec![0usize; envs];
        let mut workspace = Workspace::new();
        let mut actions = vec![0u32; NUM_AGENTS * envs];
        env.reset();
        for t in 0..steps {
            let batch = env.batch();
            let o = batch.obs.as_slice().expect("standard layout");
            let legal = batch.legal.as_slice().expect("standard layout");
            for b in 0..envs {
                out.after[t * envs + b] = ep_step[b] >= switch[b];
            }
            for (seat, who) in self.group.seats.iter().enumerate() {
                for b in 0..envs {
                    let i = t * envs + b;
                    let (src, lsrc) = ((b * NUM_AGENTS + seat) * od, (b * NUM_AGENTS + seat) * na);
                    let (ob, lg) = (&o[src..src + od], &legal[lsrc..lsrc + na]);
                    let xo = (i * NUM_AGENTS + seat) * f;
                    self.features.write(ob, lg, &mut x[xo..xo + f]);
                    let co = (i * NUM_AGENTS + seat) * (f + 1);
                    xc[co..co + f].copy_from_slice(&x[xo..xo + f]);
                    xc[co + f] = if out.after[i] { 1.0 } else { 0.0 };
                    let lo = (i * NUM_AGENTS + seat) * na;
                    out.policy.legal[lo..lo + na].copy_from_slice(lg);
                    out.critic.legal[lo..lo + na].copy_from_slice(lg);
                    obs.row_mut(b).iter_mut().zip(&x[xo..xo + f]).for_each(|(d, s)| *d = *s);
                    mask.row_mut(b).iter_mut().zip(lg).for_each(|(d, s)| *d = *s);
                    out.actor[i * NUM_AGENTS + seat] = if out.after[i] || who.before.is_empty() {
                        who.after
                    } else {
                        who.before[rng.random_range(0..who.before.len())]
                    };
                }
                // Each candidate's policy on the whole batch; an env keeps the action of the
                // agent that acts there.
                let mut candidates = who.before.clone();
                candidates.push(who.after);
                candidates.sort_unstable();
                candidates.dedup();
                for &agent in &candidates {
                    let logits =
                        self.spec.forward_plain(&self.params[agent], obs.view(), &mut workspace);
                    categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut logp);
                    categorical::sample(logp.view(), rng, &mut picked)?;
                    for (b, &a) in picked.iter().enumerate() {
                        if out.actor[(t * envs + b) * NUM_AGENTS + seat] == agent {
                            actions[b * NUM_AGENTS + seat] = a as u32;
                        }
                    }
                }
            }
            let off = t * envs * NUM_AGENTS;
            out.policy.action[off..off + envs * NUM_AGENTS].copy_from_slice(&actions);
            let batch = env.step(&actions);
            let reward = batch.reward.as_slice().expect("standard layout");
            let shaped = batch.shaped_reward.as_slice().expect("standard layout");
            for b in 0..envs {
                let i = t * envs + b;
                for seat in 0..NUM_AGENTS {
                    let j = b * NUM_AGENTS + seat;
                    out.policy.reward[seat * n + i] = reward[j] + self.shaped_factor * shaped[j];
                }
                let done = batch.done[b];
                ep_step[b] = if done { 0 } else { ep_step[b] + 1 };
                if done {
                    out.episodes += 1;
                    episode[b] += 1;
                    switch[b] = switch_step(b, episode[b], self.episode_len);
                }
                // The switch ends the "before" part: a boundary for GAE and for DiCE.
                out.policy.done[i] = done || ep_step[b] == switch[b];
            }
        }
        let after_next: Vec<bool> = (0..envs).map(|b| ep_step[b] >= switch[b]).collect();
        self.finish(env, out, &after_next, x, xc);
        Ok(())
    }

    /// The bootstrap rows after the last step (the critic's with the next step's phase),
    /// and the feature rows and shared buffers of both views.
    fn finish(
        &self,
        env: &dyn VecEnv,
        out: &mut MixedRollout,
        after_next: &[bool],
        x: Vec<f32>,
        xc: Vec<f32>,
    ) {
        let (od, na, f) = (env.spec().obs_dim, out.policy.actions, out.policy.features);
        let envs = out.policy.envs;
        let batch = env.batch();
        let o = batch.obs.as_slice().expect("standard layout");
        let legal = batch.legal.as_slice().expect("standard layout");
        for (b, &after) in after_next.iter().enumerate().take(envs) {
            for seat in 0..NUM_AGENTS {
                let (src, lsrc) = ((b * NUM_AGENTS + seat) * od, (b * NUM_AGENTS + seat) * na);
                let xo = (b * NUM_AGENTS + seat) * f;
                let row = &mut out.policy.x_last[xo..xo + f];
                self.features.write(&o[src..src + od], &legal[lsrc..lsrc + na], row);
                let co = (b * NUM_AGENTS + seat) * (f + 1);
                out.critic.x_last[co..co + f].copy_from_slice(&out.policy.x_last[xo..xo + f]);
                out.critic.x_last[co + f] = if after { 1.0 } else { 0.0 };
            }
        }
        out.episodes = out.episodes.max(envs);
        out.critic.action.clone_from(&out.policy.action);
        out.critic.reward.clone_from(&out.policy.reward);
        out.critic.done.clone_from(&out.policy.done);
        out.policy.set_features(x);
        out.critic.set_features(xc);
    }
}

/// The critic of a mixed group: both seats' rows with their phase feature in, one value per
/// seat out.
pub fn mixed_critic_spec(features: usize, hidden: &[usize], act: crate::nn::Activation) -> MlpSpec {
    MlpSpec { output: NUM_AGENTS, ..MlpSpec::value(NUM_AGENTS * (features + 1), hidden, act) }
}

impl Trainer {
    /// Refuses what mixed groups cannot be trained with yet: mixed groups between
    /// looked-ahead bases (a manipulator's mixed terms) and mixed terms of a base that a
    /// manipulator shapes (its lookahead would need mixed rollouts at looked-ahead values).
    pub(super) fn check_mixed(schedule: &crate::compile::Schedule) -> Result<(), TrainError> {
        let unsupported = |what: &str| {
            Err(TrainError::Unsupported(format!(
                "`{}` has {what}, which the trainer cannot roll out yet (mixed-play terms of \
                 bases no manipulator shapes are supported, e.g. specs/comedi.rpg)",
                schedule.algorithm
            )))
        };
        if schedule.mixed_groups.iter().any(|g| g.kind == GroupKind::Outer) {
            return unsupported("mixed-play terms of a manipulator (outer `A | B ~> C` groups)");
        }
        let shaped = |a: AgentId| {
            schedule.agents.iter().any(
                |x| matches!(x.role, crate::compile::Role::Manipulator { shapes } if shapes == a),
            )
        };
        if schedule.learners.iter().any(|l| !l.mixed_terms.is_empty() && shaped(l.agent)) {
            return unsupported("mixed-play terms of a base that a manipulator shapes");
        }
        Ok(())
    }

    /// Re-make every mixed group's envs (seeded after the plain groups').
    pub(super) fn remake_mixed_envs(&mut self) -> Result<(), TrainError> {
        let plain = self.schedule.groups.len();
        let mut envs = Vec::with_capacity(self.schedule.mixed_groups.len());
        for g in 0..self.schedule.mixed_groups.len() {
            let seed = self
                .config
                .seed
                .wrapping_mul(0x9E37_79B9_7F4A_7C15)
                .wrapping_add(((self.update as u64) << 16) | (plain + g) as u64);
            envs.push(crate::env::make(
                &self.env_name,
                self.config.num_envs,
                seed,
                &self.config.env_options,
            )?);
        }
        self.mixed_envs = envs;
        Ok(())
    }

    /// Roll out every mixed group at the current parameters and compute its advantages.
    pub(super) fn mixed_rollouts(&mut self) -> Result<(), TrainError> {
        for g in 0..self.schedule.mixed_groups.len() {
            let mut rng = self.rng(TAG_MIXED, g);
            let collect = MixedCollect {
                spec: &self.policy,
                params: &self.params,
                group: &self.schedule.mixed_groups[g],
                features: self.features,
                shaped_factor: self.config.shaped_reward_factor,
                episode_len: self.env_spec.episode_len,
                first_episode: self.update,
            };
            collect.run(self.mixed_envs[g].as_mut(), &mut self.mixed[g], &mut rng)?;
            let (cfg, m) = (&self.config, &mut self.mixed[g]);
            critic_values(
                &self.mixed_critic,
                &self.mixed_critics[g],
                &mut m.critic,
                cfg.gamma,
                cfg.gae_lambda,
            );
            m.policy.adv.clone_from(&m.critic.adv);
        }
        Ok(())
    }

    /// Empty mixed-rollout buffers and fresh critics for every mixed group.
    pub(super) fn init_mixed(&mut self, rollout_len: usize) {
        let (f, a, b) = (self.shape.features, self.shape.actions, self.config.num_envs);
        let base = (self.schedule.agents.len() + self.schedule.groups.len()) as u64;
        self.mixed = (0..self.schedule.mixed_groups.len())
            .map(|_| MixedRollout {
                policy: Rollout::new(rollout_len, b, f, a),
                critic: Rollout::new(rollout_len, b, f + 1, a),
                ..Default::default()
            })
            .collect();
        self.mixed_critics = (0..self.schedule.mixed_groups.len())
            .map(|g| {
                self.mixed_critic.init(&mut super::init_rng(self.config.seed, base + g as u64))
            })
            .collect();
        let step = super::optimizer(&self.config, self.config.critic_optimizer, 1.0);
        self.mixed_critic_opt = self.mixed_critics.iter().map(|p| step.init(&p.arrays())).collect();
    }
}
