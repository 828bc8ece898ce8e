//! The losses of mixed-play terms ([`crate::compile::MixedTerm`]): Loaded DiCE over the
//! samples of the counted part of the episode in which the learner acted in its seat, and
//! the mixed groups' critic step.
//!
//! A mixed term's log-probabilities are credited to the policy that acted: `s_t` is the
//! learner's log-probability where it chose the action in the counted part and 0 elsewhere
//! (a partner's or an earlier convention's action carries no gradient), and the DiCE weights
//! restart at the switch. So, as in CoMeDi's code (only post-switch samples enter its
//! mixed-play buffer, `diaginsert`/`partinsert` in `xd_player.py`), the gradient of an
//! "after" term reaches the learner through its actions from the switch on, with the
//! switch state's distribution held fixed. The counted samples' advantages are normalized
//! jointly with the learner's plain terms (CoMeDi normalizes over active samples); samples
//! outside get advantage 0.

use ndarray::Array2;

use super::losses::{normalize_jointly, InnerLoss, LossCtx};
use super::{Critic, Trainer, UpdateMetrics, VALUE_CLIP};
use crate::autodiff::{Tape, Var};
use crate::compile::{AgentId, Learner, MixedTerm, Part};
use crate::env::NUM_AGENTS;
use crate::nn::categorical;
use crate::rl::critic_loss;
use crate::train::TrainError;

impl<'a> LossCtx<'a> {
    /// The seat in which learner `l` acts for mixed term `t`: the term's seat when it can
    /// act there, else the other one.
    fn mixed_seat(&self, t: &MixedTerm, l: AgentId) -> usize {
        let seat = &self.schedule.mixed_groups[t.group].seats[t.seat];
        if seat.after == l || seat.before.contains(&l) {
            t.seat
        } else {
            1 - t.seat
        }
    }

    /// The samples of term `t` that carry learner `l`'s gradient.
    fn counted(&self, t: &MixedTerm, l: AgentId) -> Vec<bool> {
        let m = &self.mixed[t.group];
        let seat = self.mixed_seat(t, l);
        (0..m.policy.len())
            .map(|i| m.in_part(i, t.part) && m.actor[i * NUM_AGENTS + seat] == l)
            .collect()
    }

    /// [`LossCtx::inner_loss`] of a learner with mixed terms: its plain terms and its mixed
    /// terms, with advantages normalized jointly over both and one mean over all samples.
    pub(super) fn inner_loss_mixed<'t>(
        &self,
        l: &Learner,
        theta: &[Var<'t, f32>],
        manip: Option<(AgentId, &[Var<'t, f32>])>,
    ) -> InnerLoss<'t> {
        let counted: Vec<Vec<bool>> =
            l.mixed_terms.iter().map(|t| self.counted(t, l.agent)).collect();
        let mut all = self.weighted_advantages(l);
        let plain_len = all.len();
        for (t, c) in l.mixed_terms.iter().zip(&counted) {
            let adv = self.mixed[t.group].policy.adv_of(t.seat);
            all.extend(adv.iter().zip(c).filter(|(_, &c)| c).map(|(a, _)| t.weight as f32 * a));
        }
        normalize_jointly(&mut all, self.config.base_advantage_shift);
        let inv = 1.0 / all.len().max(1) as f32;
        let plain_advs = self.split_by_term(l, &all);
        let plain = self.inner_loss_with(l, theta, manip, plain_advs, inv);
        let mut rest = all[plain_len..].iter();
        let tape = theta[0].tape();
        let (mut surrogate, mut entropy) = (tape.scalar(0.0), tape.scalar(0.0));
        let mut readable = 0.0f64;
        for (t, c) in l.mixed_terms.iter().zip(&counted) {
            let r = &self.mixed[t.group].policy;
            let adv: Vec<f32> =
                c.iter().map(|&c| if c { *rest.next().unwrap_or(&0.0) } else { 0.0 }).collect();
            let keep: Vec<f32> = c.iter().map(|&c| if c { 1.0 } else { 0.0 }).collect();
            let keep =
                tape.leaf(Array2::from_shape_vec((r.len(), 1), keep).expect("one per sample"));
            let (own, logp, mask) = self.log_probs(theta, r, self.mixed_seat(t, l.agent));
            readable += own
                .value()
                .iter()
                .zip(&adv)
                .map(|(lp, a)| f64::from(*lp) * f64::from(*a))
                .sum::<f64>();
            let s = (own * keep).reshape((r.steps, r.envs));
            let w = s.scan(self.config.dice_lambda, &r.episode_starts(), false);
            let ratio = (w.magic_box() - (w - s).magic_box()).reshape((r.len(), 1));
            let a = tape.leaf(Array2::from_shape_vec((r.len(), 1), adv).expect("one per sample"));
            surrogate = surrogate + (ratio * a).sum();
            entropy = entropy + (categorical::entropy(logp, Some(&mask)) * keep).sum();
        }
        let loss = plain.loss - surrogate.scale(inv) - entropy.scale(self.config.ent_coef * inv);
        InnerLoss {
            loss,
            surrogate: plain.surrogate - readable as f32 * inv,
            entropy: plain.entropy + entropy.item() * inv,
        }
    }
}

impl Trainer {
    /// The mixed groups' critic step (as the plain groups' one) and their returns per part.
    pub(super) fn mixed_critic_step(
        &mut self,
        metrics: &mut UpdateMetrics,
    ) -> Result<(), TrainError> {
        for g in 0..self.schedule.mixed_groups.len() {
            let tape = Tape::<f32>::new();
            let w = self.mixed_critics[g].to_tape(&tape);
            let m = &self.mixed[g];
            let loss =
                critic_loss(&self.mixed_critic, &w, &m.critic, self.config.vf_coef, VALUE_CLIP);
            let grads: Vec<Array2<f32>> =
                tape.grad(loss, &w).iter().map(|v| (*v.value()).clone()).collect();
            let label = self.mixed_label(g);
            self.step_critic(Critic::Mixed(g), &label, &grads, loss.item(), metrics)?;
        }
        Ok(())
    }

    /// Each mixed group's mean returns before and from the switch (metrics' `returns`).
    pub(super) fn mixed_returns(&self, metrics: &mut UpdateMetrics) {
        for (g, m) in self.mixed.iter().enumerate() {
            for (part, name) in [(Part::Before, "before"), (Part::After, "after")] {
                let r = [0, 1].map(|s| m.mean_part_return(s, part));
                metrics.returns.push((format!("{} ({name})", self.mixed_label(g)), r));
            }
        }
    }

    /// `seat0|seat1 (mixed)` (see [`crate::compile::Schedule::mixed_label`]).
    fn mixed_label(&self, g: usize) -> String {
        self.schedule.mixed_label(g)
    }
}
