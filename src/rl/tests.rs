//! Tests of the rollout buffer's views against the envs' own observations, and of the
//! critic's values and loss against independent computations.

use std::sync::Arc;

use std::rc::Rc;

use rand_chacha::ChaCha8Rng;

use crate::autodiff::sparse::SparseRows;
use crate::autodiff::Tape;
use crate::env::NUM_AGENTS;
use crate::nn::{Activation, Params, Workspace};

use super::advantage::{gae, Discount};
use super::buffer::ResumeError;
use super::*;
use rand::SeedableRng;

/// An env and one-hidden-layer tanh policy and critic networks on it (seeds 1 and 2).
struct TinyNets {
    e: Box<dyn crate::env::VecEnv>,
    features: Features,
    shape: PolicyShape,
    policy: crate::nn::MlpSpec,
    critic: crate::nn::MlpSpec,
    p: Params<f32>,
    c: Params<f32>,
}

fn tiny_nets(env: &str, envs: usize, seed: u64, hidden: usize) -> TinyNets {
    let e = crate::env::make(env, envs, seed, &Default::default()).expect(env);
    let es = e.spec().clone();
    let features = Features { obs_dim: es.obs_dim, append_legal: false, actions: es.num_actions };
    let shape = PolicyShape {
        actions: es.num_actions,
        features: features.len(),
        hidden: vec![hidden],
        activation: Activation::Tanh,
    };
    let (policy, critic) = (shape.policy(), shape.critic());
    let p: Params<f32> = policy.init(&mut ChaCha8Rng::seed_from_u64(1));
    let c: Params<f32> = critic.init(&mut ChaCha8Rng::seed_from_u64(2));
    TinyNets { e, features, shape, policy, critic, p, c }
}

/// A slice of envs holds exactly those envs' samples, seat by seat, with their
/// episode starts.
#[test]
fn env_slice_keeps_the_chosen_envs_trajectories() {
    let (steps, envs, f, a) = (3, 5, 2, 3);
    let mut r = Rollout::new(steps, envs, f, a);
    let n = steps * envs;
    // Mostly zeros, so the rows can also be held sparsely (as `collect` keeps them).
    r.set_features(
        (0..n * NUM_AGENTS * f).map(|i| if i % 7 == 0 { i as f32 } else { 0.0 }).collect(),
    );
    r.legal.iter_mut().enumerate().for_each(|(i, v)| *v = i % 3 != 0);
    r.action.iter_mut().enumerate().for_each(|(i, v)| *v = (i % 3) as u32);
    r.done.iter_mut().enumerate().for_each(|(i, v)| *v = i % 4 == 1);
    for buf in [&mut r.reward, &mut r.adv, &mut r.returns] {
        buf.iter_mut().enumerate().for_each(|(i, v)| *v = 0.5 * i as f32);
    }
    r.values.iter_mut().enumerate().for_each(|(i, v)| *v = -(i as f32));
    r.x_last.iter_mut().enumerate().for_each(|(i, v)| *v = 100.0 + i as f32);
    let mut sparse = r.clone();
    let seats = [0, 1].map(|seat| {
        let mut rows = SparseRows::new(f);
        (0..n).for_each(|i| rows.push_row(&r.x_of(seat, i)));
        Arc::new(rows)
    });
    (sparse.sparse.seats, sparse.x) = (Some(seats), Vec::new());
    for seat in 0..NUM_AGENTS {
        assert_eq!(
            sparse.env_slice(1..4).seat_features(seat),
            r.env_slice(1..4).seat_features(seat)
        );
    }
    let c = r.env_slice(1..4);
    assert_eq!((c.steps, c.envs, c.len()), (steps, 3, 9));
    let starts = (r.episode_starts(), c.episode_starts());
    for t in 0..steps {
        for (k, b) in (1..4).enumerate() {
            let (i, j) = (t * envs + b, t * 3 + k);
            for seat in 0..NUM_AGENTS {
                assert_eq!(c.x_of(seat, j), r.x_of(seat, i));
                assert_eq!(c.legal_of(seat, j), r.legal_of(seat, i));
                assert_eq!(c.action_of(seat, j), r.action_of(seat, i));
                assert_eq!(c.adv_of(seat)[j], r.adv_of(seat)[i]);
                assert_eq!(c.reward[seat * 9 + j], r.reward[seat * n + i]);
                assert_eq!(c.returns[seat * 9 + j], r.returns[seat * n + i]);
                assert_eq!(c.values[seat * 12 + j], r.values[seat * (n + envs) + i]);
            }
            assert_eq!(c.done[j], r.done[i]);
            assert_eq!(starts.1[(t, k)], starts.0[(t, b)]);
        }
    }
    assert_eq!(c.values[12 + 9 + 2], r.values[(n + envs) + n + 3], "bootstrap row");
    assert_eq!(&c.x_last[..NUM_AGENTS * f], &r.x_last[NUM_AGENTS * f..2 * NUM_AGENTS * f]);
}

fn filled_rollout() -> Rollout {
    let mut r = Rollout::new(2, 3, 2, 2);
    r.set_features((0..2 * 3 * 2 * 2).map(|i| ((i * 7) % 5) as f32 * 0.3 - 0.5).collect());
    for (i, x) in r.x_last.iter_mut().enumerate() {
        *x = ((i * 3) % 4) as f32 * 0.2;
    }
    for (i, v) in r.reward.iter_mut().enumerate() {
        *v = (i as f32 * 0.37).sin();
    }
    r
}

#[test]
fn clipped_value_loss_equals_half_squared_error_at_the_rollout_values() {
    let shape =
        PolicyShape { actions: 2, features: 2, hidden: vec![4], activation: Activation::Tanh };
    let spec = shape.critic();
    let critic: Params<f32> = spec.init(&mut ChaCha8Rng::seed_from_u64(3));
    let mut r = filled_rollout();
    critic_values(&spec, &critic, &mut r, 0.9, 0.8);
    let tape = Tape::new();
    let loss = critic_loss(&spec, &critic.to_tape(&tape), &r, 0.5, 0.2).item();
    // Independent computation: the critic's plain outputs against the λ-returns.
    let n = r.len();
    let v = spec.forward_plain(&critic, r.joint_features().view(), &mut Workspace::new()).clone();
    let mut se = 0.0;
    for i in 0..n {
        for s in 0..NUM_AGENTS {
            se += (v[(i, s)] - r.returns[s * n + i]).powi(2);
        }
    }
    let expected = 0.5 * 0.5 * se / (n * NUM_AGENTS) as f32;
    assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
}

/// Collected feature rows, however they are stored (sparse for Overcooked, dense for
/// denser games), read back through every view as the env's own observations.
#[test]
fn collected_rows_read_back_as_the_envs_observations() {
    use crate::env;
    let mut stored_sparse = Vec::new();
    for name in ["overcooked:cramped_room", "storm", "hanabi:3x3"] {
        let envs = 16;
        let TinyNets { mut e, features, shape, policy: spec, p, .. } = tiny_nets(name, envs, 7, 8);
        let mut r = Rollout::new(3, envs, shape.features, shape.actions);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        collect(
            e.as_mut(),
            &Players {
                spec: &spec,
                seats: [&p, &p],
                features,
                shaped_factor: 0.0,
                switching: None,
            },
            Start::Reset,
            &mut r,
            &mut rng,
        )
        .expect("legal actions exist");
        // The first step's rows are the reset observations of the same envs.
        let mut fresh = env::make(name, envs, 7, &Default::default()).expect(name);
        let obs = fresh.reset().obs.clone();
        for b in 0..envs {
            for seat in 0..NUM_AGENTS {
                let want: Vec<f32> = obs.slice(ndarray::s![b, seat, ..]).to_vec();
                assert_eq!(&*r.x_of(seat, b), &want[..], "{name} env {b} seat {seat}");
            }
        }
        // Again: this collect reuses the first one's buffers.
        collect(
            e.as_mut(),
            &Players {
                spec: &spec,
                seats: [&p, &p],
                features,
                shaped_factor: 0.0,
                switching: None,
            },
            Start::Reset,
            &mut r,
            &mut rng,
        )
        .expect("legal actions exist");
        let joint = r.joint_features();
        for seat in 0..NUM_AGENTS {
            let dense = r.seat_features(seat);
            for i in 0..r.len() {
                assert_eq!(dense.row(i).as_slice().unwrap(), &*r.x_of(seat, i), "{name} {i}");
                let f = r.features;
                assert_eq!(joint.row(i).slice(ndarray::s![seat * f..(seat + 1) * f]), dense.row(i));
            }
            if let Some(rows) = r.seat_rows(seat) {
                assert_eq!(rows.to_dense(), dense, "{name} sparse rows");
            }
        }
        if let Some(rows) = r.joint_rows() {
            assert_eq!(rows.to_dense(), joint.to_owned(), "{name} joint rows");
        }
        stored_sparse.push(r.sparse.seats.is_some());
    }
    // Overcooked's planes and STORM's grid are sparse; Hanabi's card knowledge is not:
    // both storage paths were read back.
    assert_eq!(stored_sparse, [true, true, false]);
}

#[test]
fn sparse_critic_values_match_the_dense_forward_pass() {
    let TinyNets { mut e, features, shape, policy, critic, p, c } =
        tiny_nets("overcooked:cramped_room", 8, 3, 16);
    let mut r = Rollout::new(5, 8, shape.features, shape.actions);
    collect(
        e.as_mut(),
        &Players { spec: &policy, seats: [&p, &p], features, shaped_factor: 0.0, switching: None },
        Start::Reset,
        &mut r,
        &mut ChaCha8Rng::seed_from_u64(4),
    )
    .expect("legal actions exist");
    critic_values(&critic, &c, &mut r, 0.9, 0.8);
    // Independent: the dense product on the expanded rows, by ndarray's `dot`.
    let x = r.joint_features().to_owned();
    let (w0, b0) = (&c.entries[0].1, &c.entries[1].1);
    let (w1, b1) = (&c.entries[2].1, &c.entries[3].1);
    let h = (x.dot(w0) + b0).mapv(f32::tanh);
    let v = h.dot(w1) + b1;
    let n = r.len();
    for i in 0..n {
        for seat in 0..NUM_AGENTS {
            let got = r.values[seat * (n + r.envs) + i];
            assert!((got - v[(i, seat)]).abs() < 1e-4, "{i} {seat}: {got} vs {}", v[(i, seat)]);
        }
    }
    // And the taped critic loss reads the same values (clip inactive at V = V_old).
    let tape = Tape::new();
    let loss = critic_loss(&critic, &c.to_tape(&tape), &r, 1.0, 0.2).item();
    let mut se = 0.0;
    for i in 0..n {
        for s in 0..NUM_AGENTS {
            se += (r.values[s * (n + r.envs) + i] - r.returns[s * n + i]).powi(2);
        }
    }
    let want = 0.5 * se / (n * NUM_AGENTS) as f32;
    assert!((loss - want).abs() < 1e-5 * want.max(1.0), "{loss} vs {want}");
}

#[test]
fn sampling_never_picks_an_illegal_action() {
    // Hanabi masks actions in most states, so sampling must respect them.
    let TinyNets { mut e, features, shape, policy: spec, p, .. } =
        tiny_nets("hanabi:3x3", 64, 0, 8);
    let steps = e.spec().episode_len.clamp(1, 4);
    let mut r = Rollout::new(steps, 64, shape.features, shape.actions);
    collect(
        e.as_mut(),
        &Players { spec: &spec, seats: [&p, &p], features, shaped_factor: 0.0, switching: None },
        Start::Reset,
        &mut r,
        &mut ChaCha8Rng::seed_from_u64(2),
    )
    .expect("legal actions exist");
    for i in 0..r.len() {
        for s in 0..NUM_AGENTS {
            assert!(r.legal_of(s, i)[r.action_of(s, i)], "sample {i} seat {s}");
        }
    }
}

/// Returns count finished episodes only: a cut episode's rewards wait for its end.
#[test]
fn mean_return_averages_the_finished_episodes_only() {
    let mut r = Rollout::new(3, 2, 1, 1);
    // Seat 0 (`[T][B]`): env 0 gets 1, 2 (its episode ends) then 3 (cut); env 1 gets 4, 5, 6
    // and never ends. The old formula divided all 21 by the two envs.
    r.reward[..6].copy_from_slice(&[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    r.reward[6..].fill(-1.0);
    r.done[2] = true;
    assert_eq!((r.mean_return(0), r.mean_return(1)), (3.0, -2.0));
    // Env 1's episode ends with the last step too: (1 + 2) and (4 + 5 + 6).
    r.done[5] = true;
    assert_eq!(r.mean_return(0), 9.0);
    // None finished: the mean per env of the rewards so far.
    r.done.fill(false);
    assert_eq!(r.mean_return(0), 10.5);
}

/// One episode spans two rollouts of one env: steps s0, s1 in the first, s2 (the episode's
/// last) and the next episode's first step in the second. Hand-computed GAE, Loaded DiCE
/// weights and returns.
#[test]
fn gae_dice_and_returns_across_two_continued_rollouts() {
    let d = Discount { gamma: 0.9, lambda: 0.8 };
    let mut r = Rollout::new(2, 1, 1, 1);
    // First rollout: rewards 1, 2, no episode end; V(s0) 0.5, V(s1) 0.25, bootstrap V(s2) 0.75.
    r.reward[..2].copy_from_slice(&[1.0, 2.0]);
    r.values[..3].copy_from_slice(&[0.5, 0.25, 0.75]);
    let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
    gae(&r.reward[..2], &r.values[..3], &r.done, 1, d, &mut adv, &mut ret);
    // The cut episode bootstraps from the critic at s2.
    let a1 = 2.0 + 0.9 * 0.75 - 0.25;
    let a0 = (1.0 + 0.9 * 0.25 - 0.5) + 0.9 * 0.8 * a1;
    assert!((adv[1] - a1).abs() < 1e-6 && (adv[0] - a0).abs() < 1e-6, "{adv:?}");
    assert!((ret[0] - (a0 + 0.5)).abs() < 1e-6);
    assert_eq!(r.mean_return(0), 3.0, "none finished: the return so far");
    let starts = r.episode_starts();
    assert_eq!((starts[(0, 0)], starts[(1, 0)]), (true, false));
    // Second rollout on the same envs: reward 3 ends the episode, 4 starts the next (cut);
    // V(s2) 0.75 (the first rollout's bootstrap), V(s3) 0.1, bootstrap V(s4) 0.2.
    r.carry_episodes(Start::Continue);
    assert_eq!(r.carry[0], 3.0);
    r.reward[..2].copy_from_slice(&[3.0, 4.0]);
    r.done.copy_from_slice(&[true, false]);
    r.values[..3].copy_from_slice(&[0.75, 0.1, 0.2]);
    gae(&r.reward[..2], &r.values[..3], &r.done, 1, d, &mut adv, &mut ret);
    let b1 = 4.0 + 0.9 * 0.2 - 0.1;
    let b0 = 3.0 - 0.75;
    assert!((adv[1] - b1).abs() < 1e-6 && (adv[0] - b0).abs() < 1e-6, "{adv:?}");
    // The finished episode's return counts the first rollout's rewards: 1 + 2 + 3.
    assert_eq!(r.mean_return(0), 6.0);
    // Loaded DiCE restarts at the rollout's first step and at the episode start after it:
    // W_t = s_t + λ·W_{t−1} with the link cut at both.
    let starts = r.episode_starts();
    assert_eq!((starts[(0, 0)], starts[(1, 0)]), (true, true));
    let tape = Tape::<f32>::new();
    let s = tape.leaf(ndarray::arr2(&[[0.3f32], [-0.7]]));
    let w = s.scan(0.5, &starts, false);
    assert_eq!(w.value().column(0).to_vec(), vec![0.3, -0.7]);
    let first = Rc::new(ndarray::arr2(&[[true], [false]]));
    let w = tape.leaf(ndarray::arr2(&[[0.3f32], [-0.7]])).scan(0.5, &first, false);
    assert!((w.value()[(1, 0)] - (-0.7 + 0.5 * 0.3)).abs() < 1e-7);
    // A rollout that resets carries nothing.
    r.carry_episodes(Start::Reset);
    assert_eq!(r.carry, vec![0.0; NUM_AGENTS]);
}

/// A continued collect starts where the last one stopped: its first rows are the last
/// one's `x_last`, and the critic's bootstrap of the first is its value there.
#[test]
fn continued_collects_pick_up_the_envs_where_they_stopped() {
    let TinyNets { mut e, features, shape, policy, critic, p, c } = tiny_nets("storm", 4, 5, 8);
    let players =
        Players { spec: &policy, seats: [&p, &p], features, shaped_factor: 0.0, switching: None };
    let mut r = Rollout::new(3, 4, shape.features, shape.actions);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    collect(e.as_mut(), &players, Start::Continue, &mut r, &mut rng).expect("collect");
    critic_values(&critic, &c, &mut r, 0.9, 0.8);
    let (x_last, n) = (r.x_last.clone(), r.len());
    let bootstrap: Vec<f32> = (0..4).map(|b| r.value_of(0, n + b)).collect();
    let so_far: Vec<f32> = (0..4).map(|b| r.reward_of(0)[b..].iter().step_by(4).sum()).collect();
    collect(e.as_mut(), &players, Start::Continue, &mut r, &mut rng).expect("collect");
    critic_values(&critic, &c, &mut r, 0.9, 0.8);
    let layout = r.row_layout();
    for b in 0..4 {
        for seat in 0..NUM_AGENTS {
            assert_eq!(&*r.x_of(seat, b), &x_last[layout.at(seat, b)], "env {b} seat {seat}");
        }
        assert!((r.value_of(0, b) - bootstrap[b]).abs() < 1e-5, "env {b}");
        assert_eq!(r.carry[b], so_far[b], "env {b}: STORM's first rollout ends no episode");
    }
    // After a restart (the trainer re-made the envs) nothing is carried.
    r.restart_episodes();
    collect(e.as_mut(), &players, Start::Continue, &mut r, &mut rng).expect("collect");
    assert_eq!(r.carry, vec![0.0; NUM_AGENTS * 4]);
}

/// A continued collect into a fresh buffer and fresh envs that took over a saved buffer's
/// [`Rollout::episodes`] and the envs' snapshot is the collect the saved buffer would have
/// made next: the same rows, rewards and dones, and the same returns carried on.
#[test]
fn saved_episodes_and_envs_continue_a_rollout_exactly() {
    let env = "overcooked:cramped_room";
    let TinyNets { mut e, features, shape, policy, p, .. } = tiny_nets(env, 3, 4, 8);
    let players =
        Players { spec: &policy, seats: [&p, &p], features, shaped_factor: 1.0, switching: None };
    let mut a = Rollout::new(7, 3, shape.features, shape.actions);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..3 {
        collect(e.as_mut(), &players, Start::Continue, &mut a, &mut rng).expect("collect");
    }
    // Returns that earlier rollouts paid (random cooks rarely score in 21 steps), so the
    // check sees them carried on.
    a.carry.iter_mut().enumerate().for_each(|(i, c)| *c += 0.25 * (i + 1) as f32);
    let (saved, snapshot) = (a.episodes(), e.snapshot());
    assert!(saved.continues && saved.returns.iter().all(|&r| r != 0.0), "{saved:?}");
    let mut b = Rollout::new(7, 3, shape.features, shape.actions);
    b.resume_episodes(saved.clone()).expect("same size");
    assert_eq!(b.episodes(), saved);
    let mut f = crate::env::make(env, 3, 99, &Default::default()).expect(env);
    f.restore(&snapshot).expect("restore");
    let mut rng_b = rng.clone();
    collect(e.as_mut(), &players, Start::Continue, &mut a, &mut rng).expect("collect");
    collect(f.as_mut(), &players, Start::Continue, &mut b, &mut rng_b).expect("collect");
    assert_eq!(
        (&a.carry, &a.reward, &a.done, &a.action),
        (&b.carry, &b.reward, &b.done, &b.action)
    );
    assert_eq!(a.joint_features(), b.joint_features());
    assert_eq!(a.mean_return(0), b.mean_return(0));
    // A saved state of another size is refused; a restart forgets the saved returns.
    let refused = Rollout::new(7, 4, shape.features, shape.actions).resume_episodes(saved);
    assert_eq!(refused, Err(ResumeError { found: 6, expected: 8 }));
    b.restart_episodes();
    assert!(!b.episodes().continues);
}

#[test]
fn reset_rollouts_shorter_than_an_episode_warn() {
    assert!(cut_episodes_warning(128, 400, Start::Reset).is_some_and(|w| w.contains("128")));
    assert_eq!(cut_episodes_warning(128, 400, Start::Continue), None);
    assert_eq!(cut_episodes_warning(400, 400, Start::Reset), None);
}
