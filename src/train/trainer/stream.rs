//! Streamed losses for big batches (Overcooked's 512 envs × 400 steps per group). Every loss
//! of an update is a sum over envs, so it is built and differentiated one chunk of envs at a
//! time, chunks in parallel, and only the chunks' tapes are ever alive. A manipulator's
//! gradient through a one-step lookahead `θ' = step(θ, g)`, `g = ∇_θ L_inner(θ, φ)`, is then
//! `∇_φ ⟨g(φ), v⟩` with `v = (∂θ'/∂g)ᵀ ∇_θ' L_outer(θ')`: one Hessian-vector product per
//! chunk, never a tape of the whole lookahead. Advantages are normalized over the whole
//! batch first, so the chunks' losses sum to the unchunked ones exactly (up to rounding).

use std::ops::Range;

use ndarray::Array2;
use rayon::prelude::*;

use super::lookahead::{values, LookaheadSteps, Shaping};
use super::losses::{AdvantageShift, BaseGrad, InnerLoss, View};
use super::{base_optimizer, Trainer};
use crate::autodiff::{Tape, Var};
use crate::compile::{AgentId, Learner, LookaheadBlock, ShapingStep};
use crate::rl::{critic_loss, Rollout};
use crate::train::TrainError;

pub(super) use crate::train::memory::STREAM_MIN_SAMPLES;
/// Samples per chunk of a streamed loss.
const CHUNK_SAMPLES: usize = 8192;

/// A chunk's gradient and the loss readings that sum over chunks.
type ChunkSum = (Vec<Array2<f32>>, [f32; 2]);

/// The advantages of every term restricted to envs `range` (each term's `[T][B]` vector).
fn slice_terms(
    advs: &[Vec<f32>],
    steps: usize,
    envs: usize,
    range: &Range<usize>,
) -> Vec<Vec<f32>> {
    advs.iter()
        .map(|a| {
            (0..steps)
                .flat_map(|t| a[t * envs + range.start..t * envs + range.end].to_vec())
                .collect()
        })
        .collect()
}

/// `Σ_k ⟨a_k, b_k⟩` on the tape, for gradient lists `a` (taped) and `b` (constants).
fn dot<'t>(tape: &'t Tape<f32>, a: &[Var<'t, f32>], b: &[Array2<f32>]) -> Var<'t, f32> {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x * tape.leaf(y.clone())).sum())
        .reduce(|acc, x| acc + x)
        .unwrap_or_else(|| tape.scalar(0.0))
}

/// `Σ_chunks f(chunk's view, chunk's envs)` over chunks of `chunk` of `ctx`'s envs, of
/// which `f` reads rollout groups `groups` only; chunks are built and run in parallel and
/// summed in env order (so the result does not depend on the thread count).
fn sum_chunks<F>(
    ctx: &View<'_>,
    groups: &[usize],
    chunk: usize,
    f: F,
) -> Result<ChunkSum, TrainError>
where
    F: Fn(&View<'_>, &Range<usize>) -> Result<ChunkSum, TrainError> + Sync,
{
    let envs = ctx.config.rollout.num_envs;
    let ranges: Vec<Range<usize>> =
        (0..envs).step_by(chunk).map(|e| e..(e + chunk).min(envs)).collect();
    let one = |range: &Range<usize>| {
        // Only the groups the loss reads are sliced; the others stay empty.
        let rollouts: Vec<Rollout> = (0..ctx.groups.len())
            .map(|g| {
                if groups.contains(&g) {
                    ctx.rollout(g).env_slice(range.clone())
                } else {
                    Rollout::default()
                }
            })
            .collect();
        let chunk_ctx = View { chunk: Some(&rollouts), ..*ctx };
        f(&chunk_ctx, range)
    };
    let parts: Vec<Result<ChunkSum, TrainError>> = ranges.par_iter().map(one).collect();
    let mut total: Option<ChunkSum> = None;
    for part in parts {
        let (grads, readings) = part?;
        total = Some(match total {
            None => (grads, readings),
            Some((mut acc, r)) => {
                acc.iter_mut().zip(&grads).for_each(|(a, g)| *a += g);
                (acc, [r[0] + readings[0], r[1] + readings[1]])
            }
        });
    }
    total.ok_or_else(|| TrainError::Config {
        field: "num_envs".into(),
        why: "must be positive".into(),
    })
}

impl Trainer {
    /// Envs per chunk when this run's losses are streamed: forced by
    /// [`Trainer::stream_chunk_envs`], else when a group holds at least
    /// [`STREAM_MIN_SAMPLES`] samples.
    pub(super) fn stream_chunk(&self) -> Option<usize> {
        let envs = self.config.rollout.num_envs;
        let steps = self.groups.first().map_or(1, |g| g.rollout.steps()).max(1);
        match self.stream_chunk_envs {
            Some(chunk) => Some(chunk.clamp(1, envs)),
            None => {
                (steps * envs >= STREAM_MIN_SAMPLES).then(|| (CHUNK_SAMPLES / steps).clamp(1, envs))
            }
        }
    }
}

impl View<'_> {
    /// Base `b`'s inner-loss gradient at its current parameters (partnering manipulator
    /// `manip` where its terms name it), with the surrogate and entropy readings.
    pub(super) fn streamed_inner_grad(
        &self,
        b: AgentId,
        manip: Option<AgentId>,
        chunk: usize,
    ) -> Result<BaseGrad, TrainError> {
        let ctx = *self;
        let l = ctx.learner_of(b);
        let (advs, inv) = ctx.inner_advantages(l);
        let (steps, envs) = (self.rollout(0).steps(), self.config.rollout.num_envs);
        let agents = self.agents;
        let groups = term_groups(l);
        let (grads, [surrogate, entropy]) = sum_chunks(&ctx, &groups, chunk, |c, range| {
            let tape = Tape::<f32>::new();
            let th = agents[b].params.to_tape(&tape);
            let ph = manip.map(|m| agents[m].params.to_tape(&tape));
            let partner = manip.zip(ph.as_deref());
            let InnerLoss { loss, surrogate, entropy } =
                c.inner_loss_with(l, &th, partner, slice_terms(&advs, steps, envs, range), inv);
            Ok((values(&tape.grad(loss, &th)), [surrogate, entropy]))
        })?;
        Ok(BaseGrad { grads, surrogate, entropy })
    }

    /// Critic `g`'s value-loss gradient and loss (`critic_loss` is a mean: each chunk counts
    /// by its share of the envs).
    pub(super) fn streamed_critic_grad(
        &self,
        g: usize,
        chunk: usize,
        clip: f32,
    ) -> Result<(Vec<Array2<f32>>, f32), TrainError> {
        let ctx = *self;
        let envs = self.config.rollout.num_envs as f32;
        let critic = &self.groups[g].critic;
        let (spec, weights, vf) = (&critic.spec, &critic.params, self.config.loss.vf_coef);
        let (grads, [loss, _]) = sum_chunks(&ctx, &[g], chunk, |c, range| {
            let share = range.len() as f32 / envs;
            let tape = Tape::<f32>::new();
            let w = weights.to_tape(&tape);
            let loss = critic_loss(spec, &w, c.rollout(g), vf, clip).scale(share);
            Ok((values(&tape.grad(loss, &w)), [loss.item(), 0.0]))
        })?;
        Ok((grads, loss))
    }

    /// Manipulator `m`'s loss gradient through base `b`'s one lookahead step taken along
    /// `g` (b's inner gradient), and m's objective estimate.
    pub(super) fn streamed_manipulator_grad(
        &self,
        m: AgentId,
        b: AgentId,
        g: &[Array2<f32>],
        chunk: usize,
    ) -> Result<(Vec<Array2<f32>>, f32), TrainError> {
        let ctx = *self;
        let (lm, lb) = (ctx.learner_of(m), ctx.learner_of(b));
        let (steps, envs) = (self.rollout(0).steps(), self.config.rollout.num_envs);
        let objective = ctx.outer_objective(lm);
        if self.first_order_only {
            // θ' does not depend on φ: the manipulator gets no gradient.
            let zeros = self.agents[m].params.arrays().iter().map(|a| a.mapv(|_| 0.0)).collect();
            return Ok((zeros, objective));
        }
        // u = ∇_θ' L_outer(θ').
        let (advs, _) = ctx.joint_advantages(lm, b, AdvantageShift::Unshifted);
        let inv = 1.0 / ctx.outer_count(lm, b);
        let looked_ahead = &self.agents[b].looked_ahead;
        let (u, _) = sum_chunks(&ctx, &term_groups(lm), chunk, |c, range| {
            let tape = Tape::<f32>::new();
            let th = looked_ahead.to_tape(&tape);
            let loss = c.outer_loss_with(lm, b, &th, slice_terms(&advs, steps, envs, range), inv);
            Ok((values(&tape.grad(loss, &th)), [0.0; 2]))
        })?;
        // v = (∂θ'/∂g)ᵀ u through the optimizer's step.
        let v = {
            let tape = Tape::<f32>::new();
            let th = self.agents[b].params.to_tape(&tape);
            let gv: Vec<Var<'_, f32>> = g.iter().map(|a| tape.leaf(a.clone())).collect();
            let state = self.agents[b].opt.to_tape(&tape);
            let step = base_optimizer(self.config, self.config.optimizer.lookahead_lr);
            let (next, _) = step.step(&th, &gv, &state);
            values(&tape.grad(dot(&tape, &next, &u), &gv))
        };
        // ∇_φ ⟨∇_θ L_inner(θ, φ), v⟩.
        let (advs, inv) = ctx.inner_advantages(lb);
        let (theta, phi) = (&self.agents[b].params, &self.agents[m].params);
        let (grads, _) = sum_chunks(&ctx, &term_groups(lb), chunk, |c, range| {
            let tape = Tape::<f32>::new();
            let th = theta.to_tape(&tape);
            let ph = phi.to_tape(&tape);
            let loss = c
                .inner_loss_with(
                    lb,
                    &th,
                    Some((m, &ph)),
                    slice_terms(&advs, steps, envs, range),
                    inv,
                )
                .loss;
            let hv = dot(&tape, &tape.grad(loss, &th), &v);
            Ok((values(&tape.grad(hv, &ph)), [0.0; 2]))
        })?;
        Ok((grads, objective))
    }
}

/// The lookahead of one step, streamed: each base's looked-ahead parameters from its
/// chunked inner gradient, and every manipulator's gradient as a chunked Hessian-vector
/// product through that step.
pub(super) struct StreamedLookahead {
    chunk: usize,
    /// Each base's inner gradient (by agent), the direction of its lookahead step.
    inner: Vec<Option<Vec<Array2<f32>>>>,
}

impl StreamedLookahead {
    pub(super) fn new(chunk: usize) -> Self {
        StreamedLookahead { chunk, inner: Vec::new() }
    }
}

impl LookaheadSteps for StreamedLookahead {
    fn steps(&mut self, t: &mut Trainer, block: &LookaheadBlock) -> Result<(), TrainError> {
        self.inner = vec![None; t.schedule.agents.len()];
        let step = base_optimizer(&t.config, t.config.optimizer.lookahead_lr);
        for l in &block.learners {
            let b = l.agent;
            let g = t.view().streamed_inner_grad(b, l.manipulator, self.chunk)?.grads;
            t.ensure_finite(&format!("lookahead 0 of `{}`", t.schedule.agents[b].name), &g)?;
            let (next, _) = step.step(&t.agents[b].params.arrays(), &g, &t.agents[b].opt);
            t.agents[b].looked_ahead = t.agents[b].params.with_values(next)?;
            self.inner[b] = Some(g);
        }
        Ok(())
    }

    fn manipulator_grad(&self, t: &Trainer, step: &ShapingStep) -> Result<Shaping, TrainError> {
        let Some(g) = self.inner[step.base].as_deref() else {
            unreachable!("a validated block looks ahead every shaped base")
        };
        t.view().streamed_manipulator_grad(step.agent, step.base, g, self.chunk)
    }
}

/// The rollout groups learner `l`'s terms read.
fn term_groups(l: &Learner) -> Vec<usize> {
    l.terms.iter().map(|t| t.group).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::{Config, Optimizer};

    /// A small trainer of shipped spec `spec` on `env` with bases stepping by `base`: SGD
    /// manipulators (their step is linear in the gradient being compared) and rates large
    /// enough for one update to move everything.
    fn trainer(spec: &str, env: &str, steps: Option<usize>, base: Optimizer) -> Trainer {
        let mut sets = vec![("eps".to_string(), 0.1)];
        if spec.starts_with("ad") {
            sets.push(("lambda".to_string(), 1.0));
        }
        let src = crate::compile::builtin_source(spec).unwrap();
        let schedule = crate::compile::compile_source(spec, src, &sets).unwrap();
        let mut config = Config::defaults(env.split(':').next().unwrap(), 0.0);
        config.rollout.num_envs = 10;
        config.rollout.rollout_len = steps;
        config.network.hidden = vec![8];
        config.optimizer.manipulator_optimizer = Optimizer::Sgd;
        config.optimizer.base_optimizer = base;
        (
            config.optimizer.manipulator_lr,
            config.optimizer.base_lr,
            config.optimizer.lookahead_lr,
        ) = (10.0, 0.1, 1.0);
        Trainer::new(schedule, config, env).unwrap()
    }

    /// Every parameter (policies, then critics).
    fn flat(t: &Trainer) -> Vec<f32> {
        let policies = t.agents.iter().map(|a| &a.params);
        let all = policies.chain(t.groups.iter().map(|g| &g.critic.params));
        all.flat_map(|p| p.arrays().into_iter().flat_map(|a| a.into_iter())).collect()
    }

    /// Streaming changes only the order of summation: one update equals the one-tape update
    /// up to rounding, on one-step matrix episodes and on STORM's multi-step episodes (the
    /// DiCE weights run along each env's whole trajectory), with uneven chunks (10 envs in
    /// chunks of 3), for AD-RPG and for AT-RPG (whose manipulator shapes the column player),
    /// with SGD lookahead steps and with Adam's (whose Jacobian the gradient passes through).
    #[test]
    fn streamed_update_equals_the_one_tape_update() {
        for (spec, env, steps, base) in [
            ("ad_rpg", "matrix:demo", None, Optimizer::Sgd),
            ("at_rpg", "matrix:bach_stravinsky", None, Optimizer::Sgd),
            ("ad_rpg", "storm", Some(12), Optimizer::Sgd),
            ("ad_rpg", "storm", Some(12), Optimizer::Adam),
        ] {
            let before = flat(&trainer(spec, env, steps, base));
            let mut full = trainer(spec, env, steps, base);
            full.update().unwrap();
            let mut streamed = trainer(spec, env, steps, base);
            streamed.stream_chunk_envs = Some(3);
            streamed.update().unwrap();
            let (full, streamed) = (flat(&full), flat(&streamed));
            let max_abs = |a: &[f32], b: &[f32]| {
                a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
            };
            let moved = max_abs(&full, &before);
            let diff = max_abs(&full, &streamed);
            assert!(moved > 1e-3, "{spec} on {env}: nothing moved ({moved})");
            assert!(diff <= 1e-4 * moved.max(1.0), "{spec} on {env}: {diff} (moved {moved})");
            // The comparison sees the manipulators' second-order step: without it the
            // streamed update is far off.
            let mut ablated = trainer(spec, env, steps, base);
            (ablated.stream_chunk_envs, ablated.first_order_only) = (Some(3), true);
            ablated.update().unwrap();
            let off = max_abs(&full, &flat(&ablated));
            assert!(
                off > 1e-3 && off > 100.0 * diff,
                "{spec} on {env} ({base:?}): the manipulator step is invisible ({off} vs {diff})"
            );
        }
    }
}
