//! RL core: linear-softmax policies with masked categorical heads, rollouts of one rollout
//! group into reusable buffers, GAE, joint advantage normalization and the centralized critic.
//!
//! A policy maps an agent's feature row `x` (its observation, optionally followed by its
//! legal mask) to logits `z = θ x` with `θ` of shape `[num_actions, features]`; illegal
//! actions get probability zero. On matrix games `x` is the one-hot of the seat, so the
//! policy is exactly tabular. The derivatives the trainer needs (score, softmax Jacobian)
//! have closed forms here, which is what lets the lookahead be differentiated exactly.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::env::{VecEnv, NUM_AGENTS};

/// The most actions a policy head supports (stack buffers in the hot loops).
pub const MAX_ACTIONS: usize = 64;

/// Shape of every policy of a run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyShape {
    /// Discrete actions.
    pub actions: usize,
    /// Length of the feature row.
    pub features: usize,
}

impl PolicyShape {
    /// Number of parameters `actions · features`.
    pub fn len(&self) -> usize {
        self.actions * self.features
    }

    /// Whether the policy has no parameters.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Masked softmax of `θ x` into `probs` (zero on illegal actions). Returns false when no
/// action is legal (then `probs` is all zero).
pub fn policy_probs(
    theta: &[f32],
    shape: PolicyShape,
    x: &[f32],
    legal: &[bool],
    probs: &mut [f32],
) -> bool {
    let mut max = f32::NEG_INFINITY;
    for k in 0..shape.actions {
        if legal[k] {
            let row = &theta[k * shape.features..(k + 1) * shape.features];
            let z: f32 = row.iter().zip(x).map(|(w, v)| w * v).sum();
            probs[k] = z;
            max = max.max(z);
        }
    }
    if max == f32::NEG_INFINITY {
        probs.fill(0.0);
        return false;
    }
    let mut total = 0.0;
    for k in 0..shape.actions {
        if legal[k] {
            let e = (probs[k] - max).exp();
            probs[k] = e;
            total += e;
        } else {
            probs[k] = 0.0;
        }
    }
    for p in probs.iter_mut() {
        *p /= total;
    }
    true
}

/// Draw an action from `probs` (which sums to one over legal actions).
pub fn sample(probs: &[f32], legal: &[bool], rng: &mut ChaCha8Rng) -> u32 {
    let u: f32 = rng.random_range(0.0..1.0);
    let mut acc = 0.0;
    let mut last = 0;
    for (k, &p) in probs.iter().enumerate() {
        if legal[k] {
            last = k;
            acc += p;
            if u < acc {
                return k as u32;
            }
        }
    }
    last as u32
}

/// Entropy of a categorical distribution.
pub fn entropy(probs: &[f32]) -> f32 {
    -probs.iter().filter(|&&p| p > 0.0).map(|&p| p * p.ln()).sum::<f32>()
}

/// Generalized advantage estimation over `[T, B]` rows (`done[t][b]`: the episode ended with
/// step t). `values` has T+1 rows; the last is the bootstrap value after the rollout.
/// Writes advantages and λ-returns (`adv + value`).
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    steps: usize,
    envs: usize,
    gamma: f32,
    lambda: f32,
    adv: &mut [f32],
    returns: &mut [f32],
) {
    for b in 0..envs {
        let mut last = 0.0;
        for t in (0..steps).rev() {
            let i = t * envs + b;
            let nonterminal = if dones[i] { 0.0 } else { 1.0 };
            let next_value = values[(t + 1) * envs + b];
            let delta = rewards[i] + gamma * next_value * nonterminal - values[i];
            last = delta + gamma * lambda * nonterminal * last;
            adv[i] = last;
            returns[i] = last + values[i];
        }
    }
}

/// Normalize in place to zero mean and unit standard deviation (one value: centred only).
pub fn normalize(values: &mut [f32]) {
    let n = values.len();
    if n == 0 {
        return;
    }
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = values.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    let scale = 1.0 / (var.sqrt() + 1e-8);
    for v in values.iter_mut() {
        *v = ((*v as f64 - mean) * scale) as f32;
    }
}

/// The buffers of one rollout of one group: `T` vectorized steps of `B` envs.
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// T.
    pub steps: usize,
    /// B.
    pub envs: usize,
    /// Feature length F.
    pub features: usize,
    /// Action count A.
    pub actions: usize,
    /// `[T][B][seat][F]` feature rows the actions were chosen from.
    pub x: Vec<f32>,
    /// `[T][B][seat][A]` legal masks.
    pub legal: Vec<bool>,
    /// `[T][B][seat]` actions taken.
    pub action: Vec<u32>,
    /// `[seat][T][B]` rewards.
    pub reward: Vec<f32>,
    /// `[T][B]` the episode ended with this step.
    pub done: Vec<bool>,
    /// `[B][seat][F]`: the features after the last step (the critic's bootstrap input).
    pub x_last: Vec<f32>,
    /// `[seat][T][B]` advantages (GAE).
    pub adv: Vec<f32>,
    /// `[seat][T][B]` λ-returns, the critic's targets.
    pub returns: Vec<f32>,
    /// `[seat][T+1][B]` critic values (scratch of [`Critic::advantages`]).
    pub values: Vec<f32>,
}

impl Rollout {
    /// Buffers sized for `steps × envs`.
    pub fn new(steps: usize, envs: usize, features: usize, actions: usize) -> Self {
        let n = steps * envs;
        Rollout {
            steps,
            envs,
            features,
            actions,
            x: vec![0.0; n * NUM_AGENTS * features],
            legal: vec![false; n * NUM_AGENTS * actions],
            action: vec![0; n * NUM_AGENTS],
            reward: vec![0.0; NUM_AGENTS * n],
            done: vec![false; n],
            x_last: vec![0.0; envs * NUM_AGENTS * features],
            adv: vec![0.0; NUM_AGENTS * n],
            returns: vec![0.0; NUM_AGENTS * n],
            values: vec![0.0; NUM_AGENTS * (n + envs)],
        }
    }

    /// Feature row of `seat` at sample `i = t·B + b`.
    pub fn x_of(&self, i: usize, seat: usize) -> &[f32] {
        let o = (i * NUM_AGENTS + seat) * self.features;
        &self.x[o..o + self.features]
    }

    /// Legal mask of `seat` at sample `i`.
    pub fn legal_of(&self, i: usize, seat: usize) -> &[bool] {
        let o = (i * NUM_AGENTS + seat) * self.actions;
        &self.legal[o..o + self.actions]
    }

    /// Action of `seat` at sample `i`.
    pub fn action_of(&self, i: usize, seat: usize) -> usize {
        self.action[i * NUM_AGENTS + seat] as usize
    }

    /// Mean reward per episode of `seat` (sum of rewards over finished episodes, or over the
    /// rollout per env when none finished).
    pub fn mean_return(&self, seat: usize) -> f32 {
        let n = self.steps * self.envs;
        let total: f32 = self.reward[seat * n..(seat + 1) * n].iter().sum();
        let episodes = self.done.iter().filter(|&&d| d).count().max(self.envs);
        total / episodes as f32
    }
}

/// Writes an agent's feature row from its observation and legal mask.
#[derive(Clone, Copy, Debug)]
pub struct Features {
    /// Observation length.
    pub obs_dim: usize,
    /// Append the legal mask (as 0/1) after the observation, as the paper's Hanabi agents do.
    pub append_legal: bool,
    /// Action count.
    pub actions: usize,
}

impl Features {
    /// Feature length.
    pub fn len(&self) -> usize {
        self.obs_dim + if self.append_legal { self.actions } else { 0 }
    }

    /// Whether rows are empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn write(&self, obs: &[f32], legal: &[bool], out: &mut [f32]) {
        out[..self.obs_dim].copy_from_slice(obs);
        if self.append_legal {
            for (o, &l) in out[self.obs_dim..].iter_mut().zip(legal) {
                *o = if l { 1.0 } else { 0.0 };
            }
        }
    }
}

/// Roll out `T = rollout.steps` vectorized steps of `env` from a reset, seat `s` playing
/// with parameters `seats[s]`; actions are drawn from `rng`; the reward is the game's plus
/// `shaped_factor` times its shaping reward. Allocates nothing.
///
/// # Panics
/// If the env has more than [`MAX_ACTIONS`] actions (the trainer checks this up front).
#[allow(clippy::too_many_arguments)]
pub fn collect(
    env: &mut dyn VecEnv,
    seats: [&[f32]; NUM_AGENTS],
    shape: PolicyShape,
    features: Features,
    shaped_factor: f32,
    rollout: &mut Rollout,
    rng: &mut ChaCha8Rng,
) {
    let envs = rollout.envs;
    let n = rollout.steps * envs;
    let (od, na, f) = (env.spec().obs_dim, shape.actions, shape.features);
    assert!(na <= MAX_ACTIONS, "too many actions");
    let mut probs = [0.0f32; MAX_ACTIONS];
    let mut actions = std::mem::take(&mut rollout.action);
    env.reset();
    for t in 0..rollout.steps {
        {
            let batch = env.batch();
            let obs = batch.obs.as_slice().expect("standard layout");
            let legal = batch.legal.as_slice().expect("standard layout");
            for b in 0..envs {
                let i = t * envs + b;
                for seat in 0..NUM_AGENTS {
                    let src = (b * NUM_AGENTS + seat) * od;
                    let lsrc = (b * NUM_AGENTS + seat) * na;
                    let xo = (i * NUM_AGENTS + seat) * f;
                    let lo = (i * NUM_AGENTS + seat) * na;
                    rollout.legal[lo..lo + na].copy_from_slice(&legal[lsrc..lsrc + na]);
                    features.write(
                        &obs[src..src + od],
                        &legal[lsrc..lsrc + na],
                        &mut rollout.x[xo..xo + f],
                    );
                    let p = &mut probs[..na];
                    policy_probs(
                        seats[seat],
                        shape,
                        &rollout.x[xo..xo + f],
                        &rollout.legal[lo..lo + na],
                        p,
                    );
                    actions[i * NUM_AGENTS + seat] = sample(p, &rollout.legal[lo..lo + na], rng);
                }
            }
        }
        let off = t * envs * NUM_AGENTS;
        let batch = env.step(&actions[off..off + envs * NUM_AGENTS]);
        let reward = batch.reward.as_slice().expect("standard layout");
        let shaped = batch.shaped_reward.as_slice().expect("standard layout");
        for b in 0..envs {
            let i = t * envs + b;
            for seat in 0..NUM_AGENTS {
                let j = b * NUM_AGENTS + seat;
                rollout.reward[seat * n + i] = reward[j] + shaped_factor * shaped[j];
            }
            rollout.done[i] = batch.done[b];
        }
    }
    let batch = env.batch();
    let obs = batch.obs.as_slice().expect("standard layout");
    let legal = batch.legal.as_slice().expect("standard layout");
    for b in 0..envs {
        for seat in 0..NUM_AGENTS {
            let src = (b * NUM_AGENTS + seat) * od;
            let lsrc = (b * NUM_AGENTS + seat) * na;
            let xo = (b * NUM_AGENTS + seat) * f;
            features.write(
                &obs[src..src + od],
                &legal[lsrc..lsrc + na],
                &mut rollout.x_last[xo..xo + f],
            );
        }
    }
    rollout.action = actions;
}

/// A centralized critic of one rollout group: per seat, a linear value of both seats'
/// features `V_s(x0, x1) = w_s · [x0; x1; 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Critic {
    /// Feature length F of one seat.
    pub features: usize,
    /// `[seat][2F + 1]` weights.
    pub weights: Vec<f32>,
}

impl Critic {
    /// A zero critic.
    pub fn new(features: usize) -> Self {
        Critic { features, weights: vec![0.0; NUM_AGENTS * (2 * features + 1)] }
    }

    fn row(&self) -> usize {
        2 * self.features + 1
    }

    /// Value of `seat` given both seats' feature rows.
    pub fn value(&self, seat: usize, x0: &[f32], x1: &[f32]) -> f32 {
        let w = &self.weights[seat * self.row()..(seat + 1) * self.row()];
        let f = self.features;
        let a: f32 = w[..f].iter().zip(x0).map(|(w, x)| w * x).sum();
        let b: f32 = w[f..2 * f].iter().zip(x1).map(|(w, x)| w * x).sum();
        a + b + w[2 * f]
    }

    /// Fill `rollout.values`, `rollout.adv` and `rollout.returns` by GAE.
    pub fn advantages(&self, rollout: &mut Rollout, gamma: f32, lambda: f32) {
        let (t_max, envs, f) = (rollout.steps, rollout.envs, rollout.features);
        let n = t_max * envs;
        for seat in 0..NUM_AGENTS {
            let base = seat * (n + envs);
            for i in 0..n {
                let v = self.value(seat, rollout.x_of(i, 0), rollout.x_of(i, 1));
                rollout.values[base + i] = v;
            }
            for b in 0..envs {
                let o = b * NUM_AGENTS * f;
                let v =
                    self.value(seat, &rollout.x_last[o..o + f], &rollout.x_last[o + f..o + 2 * f]);
                rollout.values[base + n + b] = v;
            }
            gae(
                &rollout.reward[seat * n..(seat + 1) * n],
                &rollout.values[base..base + n + envs],
                &rollout.done,
                t_max,
                envs,
                gamma,
                lambda,
                &mut rollout.adv[seat * n..(seat + 1) * n],
                &mut rollout.returns[seat * n..(seat + 1) * n],
            );
        }
    }

    /// Gradient of `vf_coef · mean over seats and samples of ½(V − R)²` into `grad`
    /// (same layout as `weights`, accumulated); returns the loss. With one epoch per
    /// update, PPO's clipped value loss has this value and gradient at the old parameters.
    pub fn loss_grad(&self, rollout: &Rollout, vf_coef: f32, grad: &mut [f32]) -> f32 {
        let n = rollout.steps * rollout.envs;
        let f = self.features;
        let row = self.row();
        let scale = vf_coef / (NUM_AGENTS * n) as f32;
        let mut loss = 0.0;
        for seat in 0..NUM_AGENTS {
            let g = &mut grad[seat * row..(seat + 1) * row];
            for i in 0..n {
                let (x0, x1) = (rollout.x_of(i, 0), rollout.x_of(i, 1));
                let err = self.value(seat, x0, x1) - rollout.returns[seat * n + i];
                loss += 0.5 * err * err * scale;
                let c = err * scale;
                for d in 0..f {
                    g[d] += c * x0[d];
                    g[f + d] += c * x1[d];
                }
                g[2 * f] += c;
            }
        }
        loss
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn gae_matches_a_hand_worked_two_step_episode() {
        // One env, rewards 1 then 2, episode ends at t=1; values 0.5, 0.25, bootstrap 9 (ignored).
        let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
        gae(&[1.0, 2.0], &[0.5, 0.25, 9.0], &[false, true], 2, 1, 0.9, 0.8, &mut adv, &mut ret);
        let d1 = 2.0 - 0.25;
        let d0 = 1.0 + 0.9 * 0.25 - 0.5;
        assert!((adv[1] - d1).abs() < 1e-6);
        assert!((adv[0] - (d0 + 0.9 * 0.8 * d1)).abs() < 1e-6);
        assert!((ret[0] - (adv[0] + 0.5)).abs() < 1e-6);
    }

    #[test]
    fn masked_softmax_ignores_illegal_actions() {
        let shape = PolicyShape { actions: 3, features: 1 };
        let mut p = [0.0; 3];
        policy_probs(&[0.0, 100.0, (2.0f32).ln()], shape, &[1.0], &[true, false, true], &mut p);
        assert!((p[0] - 1.0 / 3.0).abs() < 1e-6 && p[1] == 0.0 && (p[2] - 2.0 / 3.0).abs() < 1e-6);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = [0usize; 3];
        for _ in 0..3000 {
            counts[sample(&p, &[true, false, true], &mut rng) as usize] += 1;
        }
        assert_eq!(counts[1], 0);
        assert!((counts[2] as f32 / 3000.0 - 2.0 / 3.0).abs() < 0.03, "{counts:?}");
    }

    #[test]
    fn normalization_gives_zero_mean_unit_std() {
        let mut v = [1.0, 2.0, 3.0, 6.0];
        normalize(&mut v);
        let mean: f32 = v.iter().sum::<f32>() / 4.0;
        let var: f32 = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-4);
    }

    #[test]
    fn critic_gradient_matches_finite_differences() {
        let mut r = Rollout::new(2, 3, 2, 2);
        for (i, x) in r.x.iter_mut().enumerate() {
            *x = ((i * 7) % 5) as f32 * 0.3 - 0.5;
        }
        for (i, v) in r.returns.iter_mut().enumerate() {
            *v = (i as f32 * 0.37).sin();
        }
        let mut c = Critic::new(2);
        for (i, w) in c.weights.iter_mut().enumerate() {
            *w = (i as f32 * 0.11).cos() * 0.2;
        }
        let mut g = vec![0.0; c.weights.len()];
        c.loss_grad(&r, 0.5, &mut g);
        for k in 0..c.weights.len() {
            let h = 1e-2;
            let mut cp = c.clone();
            cp.weights[k] += h;
            let up = cp.loss_grad(&r, 0.5, &mut vec![0.0; g.len()]);
            cp.weights[k] -= 2.0 * h;
            let down = cp.loss_grad(&r, 0.5, &mut vec![0.0; g.len()]);
            assert!(((up - down) / (2.0 * h) - g[k]).abs() < 1e-3, "weight {k}");
        }
    }
}
