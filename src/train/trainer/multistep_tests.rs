//! The manipulator's gradient on a game of several steps, against exact expectations.
//!
//! `repeated:bach_stravinsky` plays the paper's 2×3 mixed-motive game three times in a row
//! (216 trajectories), its observation the seat, the step and the last joint action, so
//! policies condition on history and every gradient runs through returns-to-go, GAE, Loaded
//! DiCE weights over three steps, episode resets, seats and legal masks, on the trainer's own
//! path (`Trainer::lookahead_gradients`, what the manipulator step receives before clipping).
//!
//! The exact side is computed here in f64, independently of the trainer: expected returns of
//! a pair of MLP policies by enumerating every trajectory, the base's exact lookahead step,
//! and the exact gradient of the manipulator's objective through that step, all by central
//! finite differences of those expectations. The objective of a learner is the sum of its
//! schedule's terms, `weight × return of the term's seat`, where the learner's parameters sit
//! in its own seat only (a self-play group's other copy is held, as in the reference
//! implementation's flattened edges) and a base's manipulator partner plays `φ`.
//!
//! What the trainer estimates is a known multiple of the exact values: advantages are
//! normalized jointly per learner (a factor `1/σ̂`, `σ̂` the sample's standard deviation, read
//! here from the raw advantages) and losses are means over samples (a factor
//! `episodes / samples`). With the critic off and γ = GAE λ = DiCE λ = 1 the estimator is
//! unbiased, so each replicate's residual (the rescaled sample minus the exact value) has mean
//! zero. The check: over K independent replicates of B envs, the squared norm of the mean
//! residual against its own expected size under that hypothesis, `tr(Ĉ)/K` from the
//! replicates' spread, which shrinks as 1/(K·B). For an unbiased estimator the ratio is about
//! 1, distributed at worst as χ²₁ (when one direction dominates the noise, as where two terms
//! of opposite sign nearly cancel); the test allows 9, the mean residual within three
//! standard errors along the worst direction. A wrong seat or a missing second-order term
//! gives tens.

use super::lookahead::ManipulatorGrad;
use super::tests::{fd, flat};
use super::*;
use crate::compile::{Learner, LossTerm};

/// The stage game, `[row][col] = (row's, column's)` payoff: the matrix family's
/// `bach_stravinsky`. Seat 0 has 2 legal actions of the 3.
const GAME: [[(f64, f64); 3]; 2] =
    [[(3.0, 2.0), (0.0, 0.0), (-1.0, -1.0)], [(1.0, 1.0), (2.0, 3.0), (-1.0, -1.0)]];
const LEGAL: [usize; 2] = [2, 3];
const ACTIONS: usize = 3;
const HORIZON: usize = 3;
const ENV: &str = "repeated:bach_stravinsky";

impl Trainer {
    /// The next update's phases up to its lookahead block, and the block's manipulator
    /// gradients as the manipulator step would receive them; nothing is stepped.
    fn gradients_of_next_update(&mut self) -> Result<Vec<ManipulatorGrad>, TrainError> {
        if !self.has_envs() {
            self.remake_envs()?;
        }
        let batching = self.batching();
        for phase in &self.schedule.phases.clone() {
            match phase {
                Phase::InnerRollouts { groups } => self.inner_rollouts(groups)?,
                Phase::Lookahead(block) => {
                    return self.with_lookahead(block, batching, |t, steps| {
                        t.lookahead_gradients(block, steps)
                    })
                }
                _ => {}
            }
        }
        Ok(Vec::new())
    }
}

/// Expected returns of MLP policies on the repeated game, by enumeration.
struct Exact {
    dims: Vec<(usize, usize)>,
}

impl Exact {
    /// Seat `seat`'s input at `step` after joint action `last` (the env's documented layout).
    fn input(seat: usize, step: usize, last: Option<[usize; 2]>) -> Vec<f64> {
        let mut x = vec![0.0; 2 + HORIZON + 2 * ACTIONS];
        x[seat] = 1.0;
        x[2 + step] = 1.0;
        if let Some(last) = last {
            x[2 + HORIZON + last[seat]] = 1.0;
            x[2 + HORIZON + ACTIONS + last[1 - seat]] = 1.0;
        }
        x
    }

    /// Action probabilities of the tanh MLP `flat` (`MlpSpec::param_shapes` order) in `seat`.
    fn probs(&self, flat: &[f64], seat: usize, step: usize, last: Option<[usize; 2]>) -> Vec<f64> {
        let mut h = Self::input(seat, step, last);
        let mut at = 0;
        for (i, &(fan_in, fan_out)) in self.dims.iter().enumerate() {
            let (w, b) = (&flat[at..at + fan_in * fan_out], &flat[at + fan_in * fan_out..]);
            at += fan_in * fan_out + fan_out;
            h = (0..fan_out)
                .map(|o| {
                    let z = b[o] + (0..fan_in).map(|k| h[k] * w[k * fan_out + o]).sum::<f64>();
                    if i + 1 < self.dims.len() {
                        z.tanh()
                    } else {
                        z
                    }
                })
                .collect();
        }
        let legal = LEGAL[seat];
        let max = h[..legal].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = h[..legal].iter().map(|v| (v - max).exp()).collect();
        let z: f64 = e.iter().sum();
        e.iter().map(|v| v / z).collect()
    }

    /// Expected undiscounted return of each seat from `step` on, after `last`.
    fn value(&self, seats: [&[f64]; 2], step: usize, last: Option<[usize; 2]>) -> [f64; 2] {
        if step == HORIZON {
            return [0.0; 2];
        }
        let rows = self.probs(seats[0], 0, step, last);
        let cols = self.probs(seats[1], 1, step, last);
        let mut v = [0.0; 2];
        for (r, pr) in rows.iter().enumerate() {
            for (c, pc) in cols.iter().enumerate() {
                let next = self.value(seats, step + 1, Some([r, c]));
                let (a, b) = GAME[r][c];
                v[0] += pr * pc * (a + next[0]);
                v[1] += pr * pc * (b + next[1]);
            }
        }
        v
    }

    /// Expected returns of an episode with `seats` playing.
    fn returns(&self, seats: [&[f64]; 2]) -> [f64; 2] {
        self.value(seats, 0, None)
    }
}

/// The seat in which `agent` acts for term `t` of group `group` (the term's seat when it may
/// act there, else the other one), as the schedule documents it.
fn own_seat(s: &Schedule, t: &LossTerm, agent: AgentId) -> usize {
    if s.groups[t.group].may_act(t.seat, agent) {
        t.seat
    } else {
        1 - t.seat
    }
}

/// `Σ weight × return of the term's seat` over the terms of `l` in which `agent` plays, with
/// `x` in `agent`'s own seat and `other(a)` the parameters of agent `a` in the other one.
fn objective(
    exact: &Exact,
    s: &Schedule,
    l: &Learner,
    agent: AgentId,
    x: &[f64],
    other: &dyn Fn(AgentId) -> Vec<f64>,
) -> f64 {
    let mut sum = 0.0;
    for t in &l.terms {
        let own = own_seat(s, t, agent);
        let group = &s.groups[t.group];
        if !group.may_act(own, agent) {
            continue;
        }
        let partner = other(group.seats[1 - own]);
        let seats = if own == 0 { [x, &partner[..]] } else { [&partner[..], x] };
        sum += t.weight * exact.returns(seats)[t.seat];
    }
    sum
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// A loss's factor on the exact gradient of its learner's objective: episodes per env and
/// rollout over the samples its mean runs over, and `1/σ̂` of the learner's advantages
/// (weighted, joint over all its terms; population deviation, as the normalization takes it).
/// `acting` plays in the counted terms (the base, for a manipulator's loss).
fn loss_scale(t: &Trainer, l: &Learner, acting: AgentId) -> f64 {
    let s = &t.schedule;
    let mut all = Vec::new();
    let mut counted = 0;
    for term in &l.terms {
        let r = &t.groups[term.group].rollout;
        all.extend(r.adv_of(term.seat).iter().map(|&a| term.weight * f64::from(a)));
        if s.groups[term.group].may_act(own_seat(s, term, acting), acting) {
            counted += r.len();
        }
    }
    let mean = all.iter().sum::<f64>() / all.len() as f64;
    let var = all.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / all.len() as f64;
    let r = &t.groups[l.terms[0].group].rollout;
    let episodes = (r.envs() * r.steps() / HORIZON) as f64;
    episodes / (counted as f64 * var.sqrt())
}

/// How a replicate's trainer is set up beyond the test's config.
#[derive(Clone, Copy, PartialEq)]
enum Critic {
    /// Every critic outputs 0 (its last layer zeroed): advantages are returns-to-go.
    Off,
    /// The critics at their initial parameters: a state-dependent baseline.
    On,
}

/// One replicate's residuals (rescaled sample minus exact) of every manipulator's gradient
/// and of its base's own inner gradient, and the exact values, concatenated over learners.
struct Replicate {
    manipulator: (Vec<f64>, Vec<f64>),
    base: (Vec<f64>, Vec<f64>),
}

/// A replicate: a trainer on seed `seed` with every policy at `start`'s parameters, one
/// update's phases up to the manipulator step (after `warmup` whole updates whose parameter
/// changes are undone, so envs continue mid-stream when episodes continue), and the exact
/// values at the same parameters.
fn replicate(
    schedule: &Schedule,
    config: &Config,
    start: &Trainer,
    seed: u64,
    critic: Critic,
    warmup: usize,
) -> Replicate {
    let mut t = Trainer::new(schedule.clone(), Config { seed, ..config.clone() }, ENV).unwrap();
    let reset = |t: &mut Trainer| {
        for a in 0..t.agents.len() {
            t.set_params(a, start.agents[a].params.clone()).unwrap();
        }
        for (g, group) in t.groups.iter_mut().enumerate() {
            let params = &start.groups[g].critic.params;
            let mut values = params.arrays();
            if critic == Critic::Off {
                let last = values.len();
                values[last - 2].fill(0.0);
                values[last - 1].fill(0.0);
            }
            group.critic.params = params.with_values(values).unwrap();
        }
    };
    for _ in 0..warmup {
        reset(&mut t);
        t.update().unwrap();
    }
    reset(&mut t);
    let grads = t.gradients_of_next_update().unwrap();

    let s = &t.schedule;
    let exact = Exact { dims: t.policy.layer_dims() };
    let params: Vec<Vec<f64>> = t.agents.iter().map(|a| flat(&a.params.arrays())).collect();
    let alpha = f64::from(t.config.optimizer.lookahead_lr);
    let manipulator_of = |b: AgentId| {
        (0..s.agents.len()).find(|&m| s.agents[m].role == Role::Manipulator { shapes: b })
    };
    // Every base the lookahead steps (shaped or not, as PAIRED-A-RPG's antagonist).
    let bases: Vec<AgentId> = (s.phases.iter())
        .flat_map(|p| match p {
            Phase::Lookahead(block) => block.learners.iter().map(|l| l.agent).collect(),
            _ => Vec::new(),
        })
        .collect();

    // Each looked-ahead base's inner objective V_b(θ, φ) (φ: its manipulator's parameters,
    // if it has one), its exact lookahead step, and the trainer's own inner gradient
    // against −scale·∇θV.
    let inner = |b: AgentId, theta: &[f64], phi: &[f64]| {
        let m = manipulator_of(b);
        let other = |a: AgentId| if Some(a) == m { phi.to_vec() } else { params[a].clone() };
        objective(&exact, s, s.learner(b).unwrap(), b, theta, &other)
    };
    let mut looked_ahead = params.clone();
    let mut base = (Vec::new(), Vec::new());
    let view = t.view();
    for &b in &bases {
        let phi = manipulator_of(b).map_or(&[][..], |m| &params[m][..]);
        let scale = loss_scale(&t, s.learner(b).unwrap(), b);
        let grad = fd(&params[b], 1e-5, |x| inner(b, x, phi));
        looked_ahead[b] =
            (params[b].iter().zip(&grad)).map(|(p, g)| p + alpha * scale * g).collect();
        let sampled = flat(&Batching::OneTape.base_grad(&view, b).unwrap().grads);
        base.0.extend(sampled.iter().zip(&grad).map(|(s, g)| s / scale + g));
        base.1.extend(grad);
    }

    // Each manipulator's objective J_m(θ'_b) and the exact gradient of its loss through the
    // lookahead: −α·scale_in·scale_out·∇φ[∇θV_b(θ, φ) · ∇J_m(θ'_b)].
    let mut manipulator = (Vec::new(), Vec::new());
    for ManipulatorGrad { agent: m, grads, .. } in &grads {
        let Role::Manipulator { shapes: b } = s.agents[*m].role else { unreachable!() };
        let outer = |x: &[f64]| {
            let other = |a: AgentId| looked_ahead[a].clone();
            objective(&exact, s, s.learner(*m).unwrap(), b, x, &other)
        };
        let g = fd(&looked_ahead[b], 1e-5, outer);
        let h = 1e-4 / norm(&g);
        let along = |phi: &[f64]| {
            let shift = |s: f64| -> Vec<f64> {
                params[b].iter().zip(&g).map(|(p, d)| p + s * h * d).collect()
            };
            (inner(b, &shift(1.0), phi) - inner(b, &shift(-1.0), phi)) / (2.0 * h)
        };
        let mixed = fd(&params[*m], 1e-4, along);
        let scale = alpha
            * loss_scale(&t, s.learner(b).unwrap(), b)
            * loss_scale(&t, s.learner(*m).unwrap(), b);
        let sampled = flat(grads);
        manipulator.0.extend(sampled.iter().zip(&mixed).map(|(s, x)| s / scale + x));
        manipulator.1.extend(mixed.iter().map(|x| -x));
    }
    Replicate { manipulator, base }
}

/// What the replicates say of one gradient: the ratio of the mean residual's squared norm
/// to its expected size if the estimator is unbiased, and the mean residual's norm relative
/// to the exact gradient's.
#[derive(Debug)]
struct Agreement {
    ratio: f64,
    relative_error: f64,
    relative_noise: f64,
}

fn agreement(residuals: &[Vec<f64>], exact: &[Vec<f64>]) -> Agreement {
    let k = residuals.len() as f64;
    let d = residuals[0].len();
    let mean: Vec<f64> = (0..d).map(|i| residuals.iter().map(|r| r[i]).sum::<f64>() / k).collect();
    let spread: f64 = residuals
        .iter()
        .map(|r| r.iter().zip(&mean).map(|(x, m)| (x - m).powi(2)).sum::<f64>())
        .sum::<f64>()
        / (k - 1.0);
    let exact_mean: Vec<f64> =
        (0..d).map(|i| exact.iter().map(|e| e[i]).sum::<f64>() / k).collect();
    let ratio = dot(&mean, &mean) / (spread / k);
    Agreement {
        ratio,
        relative_error: norm(&mean) / norm(&exact_mean),
        relative_noise: (spread / k).sqrt() / norm(&exact_mean),
    }
}

/// `replicates` replicates of `spec` under `config`, and each gradient's [`Agreement`] with
/// the exact one.
fn agreements(
    replicates: u64,
    spec: &str,
    sets: &[(&str, f64)],
    config: &Config,
    critic: Critic,
    warmup: usize,
) -> [(&'static str, Agreement); 2] {
    let sets: Vec<(String, f64)> = sets.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    let src = crate::compile::builtin_source(spec).unwrap();
    let schedule = crate::compile::compile_source(spec, src, &sets).unwrap();
    let mut start = Trainer::new(schedule.clone(), config.clone(), ENV).unwrap();
    // A fixed agent stands for a pretrained victim: its initial network with every
    // parameter times 8, far from uniform, so that it plays unlike a fresh learner.
    for a in 0..start.agents.len() {
        if start.schedule.agents[a].role == Role::Fixed {
            let params = &start.agents[a].params;
            let sharp = params.with_values(params.arrays().iter().map(|x| x * 8.0).collect());
            start.agents[a].params = sharp.unwrap();
        }
    }
    let reps: Vec<Replicate> = (0..replicates)
        .map(|r| replicate(&schedule, config, &start, 100 + r, critic, warmup))
        .collect();
    let of = |part: fn(&Replicate) -> &(Vec<f64>, Vec<f64>)| {
        let residuals: Vec<Vec<f64>> = reps.iter().map(|r| part(r).0.clone()).collect();
        let exact: Vec<Vec<f64>> = reps.iter().map(|r| part(r).1.clone()).collect();
        agreement(&residuals, &exact)
    };
    [("manipulator", of(|r| &r.manipulator)), ("base", of(|r| &r.base))]
}

/// Independent replicates per check.
const REPLICATES: u64 = 8;

/// The unbiased settings' check: both gradients agree with the exact ones within noise, and
/// the noise is small enough to tell a wrong estimator (the exact gradient at least four
/// standard errors of the mean from zero).
fn check_unbiased(
    spec: &str,
    sets: &[(&str, f64)],
    config: &Config,
    critic: Critic,
    warmup: usize,
) {
    check_agreements(agreements(REPLICATES, spec, sets, config, critic, warmup), spec);
}

fn check_agreements(agreements: [(&'static str, Agreement); 2], spec: &str) {
    for (what, a) in agreements {
        eprintln!("{spec} {what}: {a:?}");
        assert!(a.ratio < 9.0, "{spec}: the sampled {what} gradient is biased: {a:?}");
        assert!(
            a.relative_noise < 0.25,
            "{spec}: too few samples to tell the {what} gradient from noise: {a:?}"
        );
    }
}

/// The exact test's settings: critic off, γ = GAE λ = DiCE λ = 1, SGD lookahead at rate 1,
/// 4096 envs per group, a 4-unit hidden layer.
fn config() -> Config {
    let mut c = Config::defaults("repeated", 0.0);
    c.rollout.num_envs = 4096;
    c.network.hidden = vec![4];
    c.optimizer.lookahead_lr = 1.0;
    c.loss.gamma = 1.0;
    c.loss.gae_lambda = 1.0;
    c.loss.dice_lambda = 1.0;
    c
}

#[test]
fn ad_rpg_manipulator_gradient_matches_the_exact_one_over_three_steps() {
    check_unbiased("ad_rpg", &[("lambda", 0.5), ("eps", 0.05)], &config(), Critic::Off, 0);
}

/// The fixed protagonist (the victim), the antagonist and the adversary's manipulator paid
/// for the regret between them: every seat and sign of a three-agent objective.
/// Its objective is a difference of two returns, so its gradient is small against the noise
/// of each: four times the envs and twice the replicates, and a smaller lookahead rate (the
/// lookahead step and its second-order term come from the same samples, a correlation that
/// biases the product by O(rate/B)).
#[test]
fn paired_a_rpg_manipulator_gradient_matches_the_exact_one_over_three_steps() {
    let mut config = config();
    (config.rollout.num_envs, config.optimizer.lookahead_lr) = (16384, 0.25);
    let spec = "paired_a_rpg";
    check_agreements(agreements(16, spec, &[("eps", 0.1)], &config, Critic::Off, 0), spec);
}

/// Rollouts of two whole episodes each, the envs continuing from the last update's rollouts
/// (the reference's 80-step rollouts of 20-step STORM episodes, in small): DiCE weights and
/// returns restart at the episode start inside the rollout, and the outer groups start where
/// their inner groups did.
#[test]
fn gradients_stay_exact_with_episodes_continuing_across_rollouts() {
    let mut config = config();
    let r = &mut config.rollout;
    (r.rollout_len, r.continue_episodes, r.num_envs) = (Some(2 * HORIZON), true, 2048);
    check_unbiased("ad_rpg", &[("lambda", 0.5), ("eps", 0.05)], &config, Critic::Off, 1);
}

/// A critic is a state-dependent baseline: with GAE λ = 1 the advantages are the returns-to-go
/// minus the critic's values, and the estimator stays unbiased.
#[test]
fn a_critic_as_baseline_keeps_the_gradients_exact() {
    check_unbiased("ad_rpg", &[("lambda", 0.5), ("eps", 0.05)], &config(), Critic::On, 0);
}

/// At the paper's matrix column (GAE λ = DiCE λ = γ = 0.95, the critic on) the estimator is
/// biased by design: it trades the discounted returns-to-go, the critic's bootstrap and the
/// decayed DiCE weights for variance. The test allows the mean residual up to 20% of the exact
/// gradient's norm (the undiscounted objective's) for the manipulator and 10% for the base;
/// measured here: 7% and 2% (against 5% and 1% at λ = 1, the noise of the mean).
#[test]
fn the_papers_discounts_bias_the_gradients_within_stated_bounds() {
    let mut config = config();
    let l = &mut config.loss;
    (l.gamma, l.gae_lambda, l.dice_lambda) = (0.95, 0.95, 0.95);
    let [(_, manipulator), (_, base)] =
        agreements(REPLICATES, "ad_rpg", &[("lambda", 0.5), ("eps", 0.05)], &config, Critic::On, 0);
    eprintln!("discounted: manipulator {manipulator:?}, base {base:?}");
    assert!(manipulator.relative_error < 0.2, "{manipulator:?}");
    assert!(base.relative_error < 0.1, "{base:?}");
}
