//! The losses on the tape, read off one shared, read-only [`View`] of the trainer: Loaded
//! DiCE inner losses of bases, manipulators' outer losses, and the joint advantage scaling
//! both use.
//!
//! A term of a group with a switch step (mixed play, [`crate::compile::Part`]) is Loaded
//! DiCE over the samples of the counted part of the episode in which the learner acted in
//! its seat: `s_t` is the learner's log-probability where it chose the action in the counted
//! part and 0 elsewhere (a partner's or an earlier convention's action carries no gradient),
//! and the DiCE weights restart at episode starts and at the switch (the rollout's `done`
//! marks both). So, as in CoMeDi's code (only post-switch samples enter its mixed-play
//! buffer, `diaginsert`/`partinsert` in `xd_player.py`), the gradient of an "after" term
//! reaches the learner through its actions from the switch on, with the switch state's
//! distribution held fixed. The counted samples' advantages are normalized jointly with the
//! learner's other terms (CoMeDi normalizes over active samples); samples outside get
//! advantage 0.

use ndarray::Array2;

use super::{GroupState, PolicyState};
use crate::autodiff::{Tape, Var};
use crate::compile::{AgentId, Learner, LossTerm, Schedule};
use crate::nn::{categorical, MlpSpec};
use crate::rl::{normalize, Rollout};
use crate::train::Config;

/// One base learner's step, computed off the shared state.
pub(super) struct BaseGrad {
    pub(super) grads: Vec<Array2<f32>>,
    pub(super) surrogate: f32,
    pub(super) entropy: f32,
}

/// An inner loss on the tape and what the metrics report about it.
pub(super) struct InnerLoss<'t> {
    pub(super) loss: Var<'t, f32>,
    /// `−mean(log π(a)·Â)` (the DiCE ratio's value is 0, so this is the readable number).
    pub(super) surrogate: f32,
    /// Mean entropy of the learner's policy over its samples.
    pub(super) entropy: f32,
}

/// What the losses of an update read: a shared, read-only view of the trainer (unlike its
/// envs, shareable across threads), or of one chunk of its envs.
#[derive(Clone, Copy)]
pub(super) struct View<'a> {
    pub(super) schedule: &'a Schedule,
    pub(super) config: &'a Config,
    pub(super) policy: &'a MlpSpec,
    /// Every group's state (its critic, and its rollout unless `chunk` is given).
    pub(super) groups: &'a [GroupState],
    /// The rollouts of one chunk of envs, by group, read instead of the groups' own.
    pub(super) chunk: Option<&'a [Rollout]>,
    /// Every agent's policy state.
    pub(super) agents: &'a [PolicyState],
    pub(super) first_order_only: bool,
}

impl<'a> View<'a> {
    /// Group `g`'s rollout (of this view's chunk of envs, if it is one).
    pub(super) fn rollout(&self, g: usize) -> &'a Rollout {
        match self.chunk {
            Some(rollouts) => &rollouts[g],
            None => &self.groups[g].rollout,
        }
    }

    /// The learner entry of `agent`, which a validated schedule has for every stepped agent.
    pub(super) fn learner_of(&self, agent: AgentId) -> &'a Learner {
        self.schedule.learner(agent).expect("a validated schedule has every stepped agent's terms")
    }

    /// The seat in which `agent` acts for term `t`: the term's seat when it may act there
    /// (it evaluates itself), else the other one (AT's adversary sits in the other seat).
    fn own_seat(&self, t: &LossTerm, agent: AgentId) -> usize {
        if self.schedule.groups[t.group].may_act(t.seat, agent) {
            t.seat
        } else {
            1 - t.seat
        }
    }

    /// Which samples of term `t` count for `agent` acting in `seat`: every sample of a
    /// whole-episode term; for a term of a part, the samples of that part in which `agent`
    /// chose the seat's action.
    fn counted(&self, t: &LossTerm, agent: AgentId, seat: usize) -> Option<Vec<bool>> {
        let part = t.part?;
        let r = self.rollout(t.group);
        Some((0..r.len()).map(|i| r.in_part(i, part) && r.actor(i, seat) == Some(agent)).collect())
    }

    /// Each term's `weight · Â` of its seat over its counted samples (see
    /// [`View::counted`]; `acting` is the agent whose actions carry the gradient), normalized
    /// jointly over all the terms, each term's vector `T·B` long with 0 outside its counted
    /// samples; and the number of counted samples.
    pub(super) fn joint_advantages(
        &self,
        l: &Learner,
        acting: AgentId,
        shift: AdvantageShift,
    ) -> (Vec<Vec<f32>>, usize) {
        let counted: Vec<Option<Vec<bool>>> =
            l.terms.iter().map(|t| self.counted(t, acting, self.own_seat(t, acting))).collect();
        let mut all = Vec::new();
        for (t, c) in l.terms.iter().zip(&counted) {
            let adv = self.rollout(t.group).adv_of(t.seat);
            match c {
                None => all.extend(adv.iter().map(|a| t.weight as f32 * a)),
                Some(c) => all.extend(
                    adv.iter().zip(c).filter(|(_, &c)| c).map(|(a, _)| t.weight as f32 * a),
                ),
            }
        }
        normalize_jointly(&mut all, shift);
        let total = all.len();
        let mut normalized = all.into_iter();
        let per_term = (l.terms.iter().zip(&counted))
            .map(|(t, c)| match c {
                None => normalized.by_ref().take(self.rollout(t.group).len()).collect(),
                Some(c) => c
                    .iter()
                    .map(|&c| if c { normalized.next().unwrap_or(0.0) } else { 0.0 })
                    .collect(),
            })
            .collect();
        (per_term, total)
    }

    /// Log-probabilities of `seat`'s actions in rollout `r` under `params` (`T·B × 1`), and
    /// the full masked log-probability rows with their mask (for the entropy).
    pub(super) fn log_probs<'t>(
        &self,
        params: &[Var<'t, f32>],
        r: &Rollout,
        seat: usize,
    ) -> (Var<'t, f32>, Var<'t, f32>, crate::autodiff::Mask) {
        let mask = r.seat_mask(seat);
        let logits = crate::rl::seat_logits(self.policy, params, r, seat);
        let all = categorical::log_probs(logits, Some(&mask));
        (categorical::log_prob(all, &r.seat_actions(seat)), all, mask)
    }

    /// Loaded DiCE loss of base learner `l` at `theta`; `manip` is its manipulator and the
    /// manipulator's taped parameters, whose log-probabilities enter `s_t` where it partners.
    pub(super) fn inner_loss<'t>(
        &self,
        l: &Learner,
        theta: &[Var<'t, f32>],
        manip: Option<(AgentId, &[Var<'t, f32>])>,
    ) -> InnerLoss<'t> {
        let (advs, inv) = self.inner_advantages(l);
        self.inner_loss_with(l, theta, manip, advs, inv)
    }

    /// A base learner's jointly normalized advantages over the whole batch and its loss's
    /// mean factor.
    pub(super) fn inner_advantages(&self, l: &Learner) -> (Vec<Vec<f32>>, f32) {
        let (advs, total) =
            self.joint_advantages(l, l.agent, AdvantageShift::of_bases(self.config));
        (advs, 1.0 / total.max(1) as f32)
    }

    /// [`View::inner_loss`] with the terms' advantages `advs` given (normalized over the
    /// whole batch, sliced like this view's rollouts) and the mean's factor `inv`.
    ///
    /// Whole-episode terms and terms of a part are summed apart, in term order, and the
    /// second sum subtracted after the first's loss is formed: the order of every sum is the
    /// recorded runs' (a learner without terms of a part has no second sum).
    pub(super) fn inner_loss_with<'t>(
        &self,
        l: &Learner,
        theta: &[Var<'t, f32>],
        manip: Option<(AgentId, &[Var<'t, f32>])>,
        advs: Vec<Vec<f32>>,
        inv: f32,
    ) -> InnerLoss<'t> {
        let tape = theta[0].tape();
        let mut whole = DiceSums::default();
        let mut parts: Option<DiceSums<'t>> = None;
        for (t, adv) in l.terms.iter().zip(advs) {
            let r = self.rollout(t.group);
            let group = &self.schedule.groups[t.group];
            let seat = self.own_seat(t, l.agent);
            let counted = self.counted(t, l.agent, seat);
            let keep = counted.as_ref().map(|c| tape.leaf(indicator(c)));
            let (own, all, mask) = self.log_probs(theta, r, seat);
            let readable = own
                .value()
                .iter()
                .zip(&adv)
                .map(|(lp, a)| f64::from(*lp) * f64::from(*a))
                .sum::<f64>();
            let mut s = keep.map_or(own, |keep| own * keep);
            if let Some((m, phi)) = manip.filter(|(m, _)| group.may_act(1 - seat, *m)) {
                let theirs = self.log_probs(phi, r, 1 - seat).0;
                s = match self.counted(t, m, 1 - seat) {
                    None => s + theirs,
                    // The manipulator's actions in the counted part, where it chose them.
                    Some(c) => s + theirs * tape.leaf(indicator(&c)),
                };
            }
            let s = s.reshape((r.steps(), r.envs()));
            let w = s.scan(self.config.loss.dice_lambda, &r.episode_starts(), false);
            let ratio = (w.magic_box() - (w - s).magic_box()).reshape((r.len(), 1));
            let a = tape
                .leaf(Array2::from_shape_vec((r.len(), 1), adv).expect("one advantage per sample"));
            let term = (ratio * a).sum();
            let entropy = categorical::entropy(all, Some(&mask));
            let (h, sums) = match keep {
                None => (entropy.sum(), &mut whole),
                Some(keep) => {
                    ((entropy * keep).sum(), parts.get_or_insert_with(|| DiceSums::zero(tape)))
                }
            };
            sums.add(term, h, readable);
        }
        let (surrogate, entropy) = whole.vars(tape);
        let c = self.config.loss.ent_coef;
        let mut out = InnerLoss {
            loss: -surrogate.scale(inv) - entropy.scale(c * inv),
            surrogate: -(whole.readable as f32) * inv,
            entropy: entropy.item() * inv,
        };
        if let Some(parts) = parts {
            let (surrogate, entropy) = parts.vars(tape);
            out.loss = out.loss - surrogate.scale(inv) - entropy.scale(c * inv);
            out.surrogate -= parts.readable as f32 * inv;
            out.entropy += entropy.item() * inv;
        }
        out
    }

    /// Manipulator loss `−mean(□(log π_θ'(a))·Â)` over base `base`'s actions in the outer
    /// rollouts of learner `l`'s terms, and the weighted objective estimate.
    pub(super) fn outer_loss<'t>(
        &self,
        l: &Learner,
        base: AgentId,
        theta: &[Var<'t, f32>],
    ) -> (Var<'t, f32>, f32) {
        let (advs, _) = self.joint_advantages(l, base, AdvantageShift::Unshifted);
        let loss = self.outer_loss_with(l, base, theta, advs, 1.0 / self.outer_count(l, base));
        (loss, self.outer_objective(l))
    }

    /// A manipulator's weighted objective estimate from its terms' mean returns (of whole
    /// episodes, or of the counted part).
    pub(super) fn outer_objective(&self, l: &Learner) -> f32 {
        let mean = |t: &LossTerm| {
            let r = self.rollout(t.group);
            match t.part {
                None => r.mean_return(t.seat),
                Some(part) => r.mean_part_return(t.seat, part),
            }
        };
        l.terms.iter().map(|t| t.weight as f32 * mean(t)).sum()
    }

    /// The seat through which term `t` of a manipulator differentiates its base `base`, if
    /// the base plays in the term's group: the evaluated seat when the base is the one
    /// evaluated, else its partner's seat (as in base losses). A self-play term `(b, b)` in
    /// seat 0 thus credits b's seat-0 actions only, and its seat-1 twin the seat-1 actions,
    /// so `(b, b)` weighs as much as a cross-play pair.
    pub(super) fn base_seat(&self, t: &LossTerm, base: AgentId) -> Option<usize> {
        let seat = self.own_seat(t, base);
        self.schedule.groups[t.group].may_act(seat, base).then_some(seat)
    }

    /// The number of samples a manipulator's loss averages over (at least 1): the counted
    /// samples of the terms its base plays in.
    pub(super) fn outer_count(&self, l: &Learner, base: AgentId) -> f32 {
        let n: usize = l
            .terms
            .iter()
            .filter_map(|t| Some((t, self.base_seat(t, base)?)))
            .map(|(t, seat)| match self.counted(t, base, seat) {
                None => self.rollout(t.group).len(),
                Some(c) => c.iter().filter(|&&c| c).count(),
            })
            .sum();
        n.max(1) as f32
    }

    /// [`View::outer_loss`]'s loss with the terms' advantages `advs` given and the mean's
    /// factor `inv` (see [`View::inner_loss_with`]). A term of a part has advantage 0
    /// outside its counted samples, so only the base's actions there carry gradient.
    pub(super) fn outer_loss_with<'t>(
        &self,
        l: &Learner,
        base: AgentId,
        theta: &[Var<'t, f32>],
        advs: Vec<Vec<f32>>,
        inv: f32,
    ) -> Var<'t, f32> {
        let tape = theta[0].tape();
        let mut sum: Option<Var<'t, f32>> = None;
        for (t, adv) in l.terms.iter().zip(advs) {
            let r = self.rollout(t.group);
            let Some(seat) = self.base_seat(t, base) else {
                continue;
            };
            let (own, _, _) = self.log_probs(theta, r, seat);
            let a = tape
                .leaf(Array2::from_shape_vec((r.len(), 1), adv).expect("one advantage per sample"));
            let term = (own.magic_box() * a).sum();
            sum = Some(sum.map_or(term, |acc| acc + term));
        }
        // A validated schedule's base plays in one of its manipulator's groups.
        -sum.unwrap_or_else(|| tape.scalar(0.0)).scale(inv)
    }
}

/// The sums of a run of DiCE terms: surrogate and entropy on the tape, and the readable
/// surrogate `Σ log π(a)·Â`.
#[derive(Default)]
struct DiceSums<'t> {
    surrogate: Option<Var<'t, f32>>,
    entropy: Option<Var<'t, f32>>,
    readable: f64,
}

impl<'t> DiceSums<'t> {
    /// Sums that start from taped zeros.
    fn zero(tape: &'t Tape<f32>) -> Self {
        DiceSums {
            surrogate: Some(tape.scalar(0.0)),
            entropy: Some(tape.scalar(0.0)),
            readable: 0.0,
        }
    }

    fn add(&mut self, surrogate: Var<'t, f32>, entropy: Var<'t, f32>, readable: f64) {
        self.surrogate = Some(self.surrogate.map_or(surrogate, |acc| acc + surrogate));
        self.entropy = Some(self.entropy.map_or(entropy, |acc| acc + entropy));
        self.readable += readable;
    }

    /// The surrogate and entropy sums (taped zeros when no term was added).
    fn vars(&self, tape: &'t Tape<f32>) -> (Var<'t, f32>, Var<'t, f32>) {
        match (self.surrogate, self.entropy) {
            (Some(s), Some(e)) => (s, e),
            _ => (tape.scalar(0.0), tape.scalar(0.0)),
        }
    }
}

/// `T·B × 1`: 1 where `counted`, else 0.
fn indicator(counted: &[bool]) -> Array2<f32> {
    let values = counted.iter().map(|&c| if c { 1.0 } else { 0.0 }).collect();
    Array2::from_shape_vec((counted.len(), 1), values).expect("one per sample")
}

/// What is added to a learner's advantages once they are normalized.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum AdvantageShift {
    /// Nothing: manipulators' outer losses, and bases' by default.
    Unshifted,
    /// The reference code's +1 of bases' advantages (`base_advantage_shift`).
    PlusOne,
}

impl AdvantageShift {
    /// The shift of base learners' inner losses that `config` chooses.
    pub(super) fn of_bases(config: &Config) -> Self {
        if config.loss.base_advantage_shift {
            AdvantageShift::PlusOne
        } else {
            AdvantageShift::Unshifted
        }
    }
}

/// Normalize a learner's advantages jointly over all its terms, then add `shift`.
pub(super) fn normalize_jointly(all: &mut [f32], shift: AdvantageShift) {
    normalize(all);
    if shift == AdvantageShift::PlusOne {
        all.iter_mut().for_each(|a| *a += 1.0);
    }
}
