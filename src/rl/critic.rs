//! The centralized critic of a rollout group: its values on a rollout (tape-free, with GAE
//! on top) and PPO's clipped value loss on the tape.

use std::rc::Rc;
use std::sync::Arc;

use ndarray::Array2;

use crate::autodiff::sparse::SparseRows;
use crate::autodiff::{Tape, Var};
use crate::env::NUM_AGENTS;
use crate::nn::{MlpSpec, Params};

use super::advantage::{gae, Discount};
use super::Rollout;

/// Fill `rollout.values` with the group critic's values (tape-free) and `rollout.adv` and
/// `rollout.returns` by GAE. A group with a switch step fills its critic's view
/// (`Rollout::critic_view`) so, and takes the advantages from it.
pub fn critic_values(
    spec: &MlpSpec,
    critic: &Params<f32>,
    rollout: &mut Rollout,
    gamma: f32,
    lambda: f32,
) {
    if let Some(switches) = &mut rollout.switches {
        critic_values(spec, critic, &mut switches.critic, gamma, lambda);
        rollout.adv.clone_from(&switches.critic.adv);
        return;
    }
    let (n, envs) = (rollout.len(), rollout.envs);
    let mut scratch = std::mem::take(&mut rollout.scratch);
    if rollout.sparse.joint.is_none() {
        rollout.sparse.joint = rollout.cached_seat_rows().map(|[r0, r1]| {
            // Row i of the critic's input is seat 0's row i then seat 1's, shifted by F.
            let f = rollout.features;
            let mut joint = SparseRows::new(NUM_AGENTS * f);
            joint.reserve(n, r0.nnz() + r1.nnz());
            for i in 0..n {
                joint.push_sparse(r0.row(i), 0);
                joint.push_sparse(r1.row(i), f);
                joint.finish_row();
            }
            Arc::new(joint)
        });
    }
    let values = rollout.value_layout();
    let sparse_pass = rollout.sparse.joint.is_some();
    {
        let v = match &rollout.sparse.joint {
            Some(rows) => spec.forward_plain_sparse(critic, rows.view(), &mut scratch.workspace),
            None => {
                let x = rollout.joint_features();
                spec.forward_plain(critic, x.view(), &mut scratch.workspace)
            }
        };
        for seat in 0..NUM_AGENTS {
            for i in 0..n {
                rollout.values[values.at(seat, i)] = v[(i, seat)];
            }
        }
    }
    // The pass over every sample is what the value loss's taped pass recomputes, at the
    // same parameters until the critic step: keep it for that pass.
    if sparse_pass && rollout.known.keep {
        rollout.known.critic.take(critic, &mut scratch.workspace);
    } else {
        rollout.known.critic.clear();
    }
    {
        let v = spec.forward_plain(critic, rollout.joint_features_last(), &mut scratch.workspace);
        for seat in 0..NUM_AGENTS {
            for b in 0..envs {
                rollout.values[values.at(seat, n + b)] = v[(b, seat)];
            }
        }
    }
    rollout.scratch = scratch;
    let samples = rollout.sample_layout();
    for seat in 0..NUM_AGENTS {
        gae(
            &rollout.reward[samples.seat(seat)],
            &rollout.values[values.seat(seat)],
            &rollout.done,
            envs,
            Discount { gamma, lambda },
            &mut rollout.adv[samples.seat(seat)],
            &mut rollout.returns[samples.seat(seat)],
        );
    }
}

/// PPO's clipped value loss of a group critic on the tape:
/// `vf_coef · mean over samples and seats of ½·max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²)`
/// with `V_old` the values recorded at rollout time, on the rollout's
/// `Rollout::critic_view`.
pub fn critic_loss<'t>(
    spec: &MlpSpec,
    critic: &[Var<'t, f32>],
    rollout: &Rollout,
    vf_coef: f32,
    clip: f32,
) -> Var<'t, f32> {
    let rollout = rollout.critic_view();
    let tape: &'t Tape<f32> = critic[0].tape();
    let n = rollout.len();
    // Sparse rows (Overcooked) need no dense copy of the rollout on the tape.
    let v = match rollout.joint_rows() {
        Some(rows) => spec.forward_sparse_known(critic, &rows, rollout.known_critic()),
        None => spec.forward(critic, tape.leaf(rollout.joint_features().to_owned())),
    };
    let samples = rollout.sample_layout();
    let target = Array2::from_shape_fn((n, NUM_AGENTS), |(i, s)| rollout.returns[samples.at(s, i)]);
    let old = Array2::from_shape_fn((n, NUM_AGENTS), |(i, s)| rollout.value_of(s, i));
    let value = v.value();
    let inside =
        Rc::new(Array2::from_shape_fn((n, NUM_AGENTS), |ix| (value[ix] - old[ix]).abs() <= clip));
    let edge = Array2::from_shape_fn((n, NUM_AGENTS), |ix| {
        old[ix] + clip * (value[ix] - old[ix]).signum()
    });
    let clipped = tape.select(&inside, v, tape.leaf(edge));
    let target = tape.leaf(target);
    let unclipped_sq = (v - target).square();
    let clipped_sq = (clipped - target).square();
    let (u, c) = (unclipped_sq.value(), clipped_sq.value());
    let larger = Rc::new(Array2::from_shape_fn((n, NUM_AGENTS), |ix| u[ix] >= c[ix]));
    tape.select(&larger, unclipped_sq, clipped_sq).mean().scale(0.5 * vf_coef)
}
