//! How the losses of an update are batched and the lookahead block they run in: a
//! [`Batching`] is chosen once per update (one tape per loss, or streamed per chunk of envs
//! for big batches), and the block is written once over the [`LookaheadSteps`] both
//! implement: N lookahead steps, the outer rollouts, the manipulators' gradients through the
//! lookahead, their step.

use ndarray::Array2;

use super::losses::BaseGrad;
use super::stream::StreamedLookahead;
use super::{
    base_optimizer, clipped, global_norm, manipulator_optimizer, value_clip, At, RolloutStream,
    Trainer, UpdateMetrics, View,
};
use crate::autodiff::{Tape, Var};
use crate::compile::{AgentId, LookaheadBlock, ShapingStep};
use crate::nn::OptState;
use crate::rl::critic_loss;
use crate::train::TrainError;

/// How every loss of an update is batched on tapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Batching {
    /// Each loss on one tape over the whole batch.
    OneTape,
    /// Each loss summed over chunks of this many envs (only the chunks' tapes are alive).
    /// The streamed lookahead is a Hessian-vector product through one step, so a lookahead
    /// of more steps runs on one tape while base and critic losses still stream.
    Streamed {
        /// Envs per chunk.
        chunk: usize,
    },
}

/// A manipulator's gradient through the lookahead (before clipping) and its objective
/// estimate.
pub(super) struct ManipulatorGrad {
    /// The manipulator.
    pub(super) agent: AgentId,
    /// Its outer loss's gradient, in its parameters' order.
    pub(super) grads: Vec<Array2<f32>>,
    /// Its weighted objective estimate on the outer rollouts.
    pub(super) objective: f32,
}

/// A manipulator's gradient and its objective estimate.
pub(super) type Shaping = (Vec<Array2<f32>>, f32);

/// The two halves of a lookahead block that depend on how losses are built.
pub(super) trait LookaheadSteps {
    /// The `lookahead` differentiable steps of the block's bases; leaves the looked-ahead
    /// parameters in each base's [`PolicyState::looked_ahead`](super::PolicyState::looked_ahead).
    fn steps(&mut self, t: &mut Trainer, block: &LookaheadBlock) -> Result<(), TrainError>;
    /// Manipulator `step.agent`'s outer-loss gradient on the outer rollouts, differentiated
    /// through its base's steps, and its objective estimate.
    fn manipulator_grad(&self, t: &Trainer, step: &ShapingStep) -> Result<Shaping, TrainError>;
}

impl Batching {
    /// Whether losses are streamed.
    pub(super) fn is_streamed(self) -> bool {
        matches!(self, Batching::Streamed { .. })
    }

    /// Base `b`'s inner-loss gradient at the current parameters, with its readings.
    pub(super) fn base_grad(self, t: &View<'_>, b: AgentId) -> Result<BaseGrad, TrainError> {
        match self {
            Batching::Streamed { chunk } => t.streamed_inner_grad(b, None, chunk),
            Batching::OneTape => {
                let tape = Tape::<f32>::new();
                let th = t.agents[b].params.to_tape(&tape);
                let inner = t.inner_loss(t.learner_of(b), &th, None);
                let grads = tape.grad(inner.loss, &th);
                Ok(BaseGrad {
                    grads: values(&grads),
                    surrogate: inner.surrogate,
                    entropy: inner.entropy,
                })
            }
        }
    }

    /// Critic `g`'s value-loss gradient and loss.
    pub(super) fn critic_grad(
        self,
        t: &View<'_>,
        g: usize,
    ) -> Result<(Vec<Array2<f32>>, f32), TrainError> {
        match self {
            Batching::Streamed { chunk } => t.streamed_critic_grad(g, chunk, value_clip(t.config)),
            Batching::OneTape => {
                let tape = Tape::<f32>::new();
                let critic = &t.groups[g].critic;
                let w = critic.params.to_tape(&tape);
                let loss = critic_loss(
                    &critic.spec,
                    &w,
                    t.rollout(g),
                    t.config.loss.vf_coef,
                    value_clip(t.config),
                );
                Ok((values(&tape.grad(loss, &w)), loss.item()))
            }
        }
    }
}

/// The values of taped tensors.
pub(super) fn values(vars: &[Var<'_, f32>]) -> Vec<Array2<f32>> {
    vars.iter().map(|v| (*v.value()).clone()).collect()
}

impl Trainer {
    /// The batching of this update's losses: streamed in chunks of
    /// [`Trainer::stream_chunk_envs`] envs when set, else when a group holds at least
    /// `STREAM_MIN_SAMPLES` samples; one tape otherwise.
    pub(super) fn batching(&self) -> Batching {
        self.stream_chunk().map_or(Batching::OneTape, |chunk| Batching::Streamed { chunk })
    }

    /// The lookahead block: N lookahead steps, the outer rollouts at the looked-ahead bases,
    /// the manipulators' gradients through the lookahead, the manipulator step.
    pub(super) fn lookahead_block(
        &mut self,
        block: &LookaheadBlock,
        batching: Batching,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        self.with_lookahead(block, batching, |t, lookahead| {
            let grads = t.lookahead_gradients(block, lookahead)?;
            t.timed(|t| &mut t.manipulator, |s| s.manipulator_step(grads, metrics))
        })
    }

    /// `f` with the [`LookaheadSteps`] of `batching`: one tape for the whole block, or the
    /// streamed Hessian-vector product of a one-step lookahead.
    pub(super) fn with_lookahead<R>(
        &mut self,
        block: &LookaheadBlock,
        batching: Batching,
        f: impl FnOnce(&mut Self, &mut dyn LookaheadSteps) -> Result<R, TrainError>,
    ) -> Result<R, TrainError> {
        match batching {
            Batching::Streamed { chunk } if self.config.optimizer.lookahead == 1 => {
                f(self, &mut StreamedLookahead::new(chunk))
            }
            _ => {
                let tape = Tape::<f32>::new();
                let mut steps = OneTapeLookahead::new(&tape, self, block);
                f(self, &mut steps)
            }
        }
    }

    /// The block up to the manipulator step: the lookahead steps, the outer rollouts at the
    /// looked-ahead bases, and every manipulator's gradient through the lookahead.
    pub(super) fn lookahead_gradients(
        &mut self,
        block: &LookaheadBlock,
        lookahead: &mut dyn LookaheadSteps,
    ) -> Result<Vec<ManipulatorGrad>, TrainError> {
        for agent in &mut self.agents {
            agent.looked_ahead.clone_from(&agent.params);
        }
        let rollouts = self.times.rollouts;
        self.timed(|t| &mut t.lookahead, |s| lookahead.steps(s, block))?;
        // Rollouts inside the steps (lookahead 2 and more) count as rollouts only.
        self.times.lookahead -= self.times.rollouts - rollouts;
        self.start_from_recorded(&block.outer_groups)?;
        self.rollout(&block.outer_groups, At::LookedAhead, RolloutStream::Outer)?;
        self.timed(
            |t| &mut t.manipulator,
            |s| {
                let mut grads = Vec::with_capacity(block.manipulators.len());
                for step in &block.manipulators {
                    let (g, objective) = lookahead.manipulator_grad(s, step)?;
                    grads.push(ManipulatorGrad { agent: step.agent, grads: g, objective });
                }
                Ok(grads)
            },
        )
    }

    /// Every manipulator's gradient checked for NaN, recorded (objective, norm), clipped to
    /// `manipulator_max_grad_norm`, then applied with `manipulator_optimizer` (after all
    /// were computed).
    fn manipulator_step(
        &mut self,
        grads: Vec<ManipulatorGrad>,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        let max = self.config.clipping.manipulator_max_grad_norm;
        let mut steps = Vec::with_capacity(grads.len());
        for ManipulatorGrad { agent, grads, objective } in grads {
            let name = self.schedule.agents[agent].name.clone();
            self.ensure_finite(&format!("manipulator step of `{name}`"), &grads)?;
            metrics.losses.push((name.clone(), -objective));
            metrics.grad_norms.push((name, global_norm(&grads)));
            let clipped = clipped(&grads, max);
            steps.push((agent, grads, clipped));
        }
        let lr = self.config.optimizer.manipulator_lr;
        let step = manipulator_optimizer(&self.config, lr);
        for (m, grads, clipped) in steps {
            let before = self.agents[m].params.arrays();
            let agent = &mut self.agents[m];
            Trainer::apply(step, &mut agent.params, &clipped, &mut agent.opt)?;
            let name = self.schedule.agents[m].name.clone();
            let influence = StepInfluence::of(&before, &self.agents[m].params.arrays(), &grads);
            metrics.clipped_grad_norms.push((name.clone(), global_norm(&clipped)));
            metrics.step_norms.push((name.clone(), influence.step_norm));
            // A learning rate of 0 takes no step: relative to nothing, 0 (never a NaN, which
            // the metrics file could not hold).
            let full = lr * (influence.parameters as f32).sqrt();
            let relative = if full > 0.0 { influence.step_norm / full } else { 0.0 };
            metrics.relative_steps.push((name.clone(), relative));
            metrics.predicted_gains.push((name, influence.predicted_gain));
        }
        Ok(())
    }
}

/// A base's taped parameters and optimizer state.
type TapedBase<'t> = (Vec<Var<'t, f32>>, OptState<Var<'t, f32>>);

/// The lookahead on one tape: the manipulators' gradients flow back through every step.
#[allow(clippy::type_complexity)]
struct OneTapeLookahead<'t> {
    tape: &'t Tape<f32>,
    /// Taped parameters of every manipulator the block names (by agent).
    phi: Vec<Option<Vec<Var<'t, f32>>>>,
    /// Looked-ahead parameters and optimizer state of every base of the block (by agent).
    theta: Vec<Option<TapedBase<'t>>>,
}

impl<'t> OneTapeLookahead<'t> {
    fn new(tape: &'t Tape<f32>, t: &Trainer, block: &LookaheadBlock) -> Self {
        // Manipulators first, in agent order, then each base: the tape's order of leaves.
        let shaping = |a: AgentId| block.learners.iter().any(|l| l.manipulator == Some(a));
        let phi = (0..t.schedule.agents.len())
            .map(|a| shaping(a).then(|| t.agents[a].params.to_tape(tape)))
            .collect();
        let mut theta = vec![None; t.schedule.agents.len()];
        for l in &block.learners {
            theta[l.agent] =
                Some((t.agents[l.agent].params.to_tape(tape), t.agents[l.agent].opt.to_tape(tape)));
        }
        OneTapeLookahead { tape, phi, theta }
    }
}

impl LookaheadSteps for OneTapeLookahead<'_> {
    fn steps(&mut self, t: &mut Trainer, block: &LookaheadBlock) -> Result<(), TrainError> {
        let step = base_optimizer(&t.config, t.config.optimizer.lookahead_lr);
        for k in 0..t.config.optimizer.lookahead {
            if k > 0 {
                let stream = RolloutStream::LookaheadStep(k);
                t.rollout(&block.inner_groups, At::LookedAhead, stream)?;
            }
            let ctx = t.view();
            for l in &block.learners {
                let b = l.agent;
                let Some((th, state)) = self.theta[b].as_ref() else { continue };
                let manip = l.manipulator.and_then(|m| self.phi[m].as_deref().map(|v| (m, v)));
                let inner = ctx.inner_loss(ctx.learner_of(b), th, manip);
                let grads = self.tape.grad(inner.loss, th);
                let grads: Vec<Var<'_, f32>> = if t.first_order_only {
                    grads.iter().map(|g| g.detach()).collect()
                } else {
                    grads
                };
                t.ensure_finite(
                    &format!("lookahead {k} of `{}`", t.schedule.agents[b].name),
                    &values(&grads),
                )?;
                self.theta[b] = Some(step.step(th, &grads, state));
            }
            for l in &block.learners {
                if let Some((th, _)) = &self.theta[l.agent] {
                    t.agents[l.agent].looked_ahead = t.agents[l.agent].params.with_vars(th)?;
                }
            }
        }
        Ok(())
    }

    fn manipulator_grad(&self, t: &Trainer, step: &ShapingStep) -> Result<Shaping, TrainError> {
        let ctx = t.view();
        let (Some((th, _)), Some(phi)) = (&self.theta[step.base], &self.phi[step.agent]) else {
            unreachable!("a validated block looks ahead every shaped base with its manipulator")
        };
        let (loss, objective) = ctx.outer_loss(ctx.learner_of(step.agent), step.base, th);
        Ok((values(&self.tape.grad(loss, phi)), objective))
    }
}

/// What a manipulator's step did, read off its parameters before and after it.
struct StepInfluence {
    /// `‖after − before‖`.
    step_norm: f32,
    /// The number of parameters.
    parameters: usize,
    /// `−grads·(after − before)`: the change of the objective (the loss's negative) the
    /// gradient predicts for the step.
    predicted_gain: f32,
}

impl StepInfluence {
    fn of(before: &[Array2<f32>], after: &[Array2<f32>], grads: &[Array2<f32>]) -> Self {
        let (mut squares, mut gain, mut parameters) = (0.0f64, 0.0f64, 0);
        for ((b, a), g) in before.iter().zip(after).zip(grads) {
            for ((b, a), g) in b.iter().zip(a).zip(g) {
                let d = f64::from(*a) - f64::from(*b);
                squares += d * d;
                gain -= d * f64::from(*g);
                parameters += 1;
            }
        }
        StepInfluence { step_norm: squares.sqrt() as f32, parameters, predicted_gain: gain as f32 }
    }
}
