//! How the losses of an update are batched and the lookahead block they run in: a
//! [`Batching`] is chosen once per update (one tape per loss, or streamed per chunk of envs
//! for big batches), and the block is written once over the [`LookaheadSteps`] both
//! implement: N lookahead steps, the outer rollouts, the manipulators' gradients through the
//! lookahead, their step.

use ndarray::Array2;

use super::losses::BaseGrad;
use super::stream::StreamedLookahead;
use super::{
    base_optimizer, global_norm, value_clip, At, RolloutStream, Trainer, UpdateMetrics, View,
};
use crate::autodiff::{Tape, Var};
use crate::compile::{AgentId, LookaheadBlock, ShapingStep};
use crate::nn::{optim, OptState};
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

/// A manipulator's gradient through the lookahead and its objective estimate.
struct ManipulatorGrad {
    agent: AgentId,
    grads: Vec<Array2<f32>>,
    objective: f32,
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
                    t.config.vf_coef,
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
        match batching {
            Batching::Streamed { chunk } if self.config.lookahead == 1 => {
                self.run_lookahead(block, &mut StreamedLookahead::new(chunk), metrics)
            }
            _ => {
                let tape = Tape::<f32>::new();
                let mut steps = OneTapeLookahead::new(&tape, self, block);
                self.run_lookahead(block, &mut steps, metrics)
            }
        }
    }

    fn run_lookahead(
        &mut self,
        block: &LookaheadBlock,
        lookahead: &mut dyn LookaheadSteps,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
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
                s.manipulator_step(grads, metrics)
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
        let max = self.config.manipulator_max_grad_norm;
        let mut steps = Vec::with_capacity(grads.len());
        for ManipulatorGrad { agent, grads, objective } in grads {
            let name = self.schedule.agents[agent].name.clone();
            self.ensure_finite(&format!("manipulator step of `{name}`"), &grads)?;
            metrics.losses.push((name.clone(), -objective));
            metrics.grad_norms.push((name, global_norm(&grads)));
            let clipped =
                if max > 0.0 { optim::clip_by_global_norm(&grads, max as f64) } else { grads };
            steps.push((agent, clipped));
        }
        let (choice, lr) = (self.config.manipulator_optimizer, self.config.manipulator_lr);
        for (m, grads) in steps {
            self.step_agent(m, choice, lr, &grads)?;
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
        let step = base_optimizer(&t.config, t.config.lookahead_lr);
        for k in 0..t.config.lookahead {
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
