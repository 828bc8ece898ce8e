//! The mixed-play loss's gradient against the closed-form gradient of a small two-step game.
//!
//! The game: a state `s ∈ {0, 1}` (the rows' features), two steps, two actions per seat,
//! rewards `r_t(s, a⁰, a¹)` from a fixed table; the switch is at step 1. Before it, each seat
//! is played by the learner `c` or the fixed `x` (the enumeration holds every combination
//! once); from it, `c` plays both seats. `c`'s policy is exactly uniform (zero output
//! layer) and `x` always plays action 0, so the batch that enumerates every (state, actors,
//! actions of c) once is an exact sample of the episode distribution. The term's objective in closed form is then
//! `J(θ) = Σ_seat w · (1/N) Σ_b [counted] r_b · π_θ(a_b | x_b) / π_θ₀(a_b | x_b)`, the
//! return of the counted part differentiated through the learner's own counted actions
//! only; its gradient is taken by central finite differences of the policy's probabilities.
//! The loss normalizes advantages (mean `μ`, deviation `σ` over the counted samples); the
//! `μ` part vanishes on a balanced enumeration, so the taped gradient must equal
//! `−N / (n_counted · σ) · ∇J`.

use ndarray::Array2;

use super::*;
use crate::autodiff::Tape;
use crate::compile::Part;
use crate::nn::categorical;
use crate::rl::switch::switch_step;

const N_ENVS: usize = 32;

/// Env `b`'s (state, actor of seat 0 is c, actor of seat 1 is c, action 0, action 1).
fn combo(b: usize) -> (usize, bool, bool, usize, usize) {
    (b & 1, b & 2 != 0, b & 4 != 0, (b >> 3) & 1, (b >> 4) & 1)
}

/// [`combo`] at step `t`: `x` always plays action 0 (a point mass, unlike c's uniform
/// policy, so that crediting x's actions to c would bias the gradient); from the switch
/// (step 1) on, c plays both seats.
fn combo_at(t: usize, b: usize) -> (usize, bool, bool, usize, usize) {
    let (s, c0, c1, a0, a1) = combo(b);
    let (c0, c1) = (c0 || t == 1, c1 || t == 1);
    (s, c0, c1, if c0 { a0 } else { 0 }, if c1 { a1 } else { 0 })
}

fn reward(t: usize, s: usize, a0: usize, a1: usize) -> f32 {
    let table = [0.3, -1.1, 0.7, 2.0, -0.4, 1.3, 0.2, -0.9];
    table[(t * 4 + s * 2 + a0) % 8] * if a1 == 1 { 1.5 } else { -0.5 } + 0.1 * t as f32
}

/// The features of seat `seat` in state `s` at step `t`.
fn row(t: usize, s: usize, seat: usize) -> [f32; 2] {
    [0.5 + s as f32 - 0.3 * seat as f32, 1.0 - 0.8 * t as f32]
}

/// A trainer of `c -> (c | x ~> c, c | x ~> c) PART : 1` on a matrix game's shapes, its
/// mixed rollout replaced by the enumerated two-step game.
fn trainer(part: &str) -> Trainer {
    let src = format!(
        "algorithm mp\nallow irrational\nbase c\nfixed x\nc -> (c | x ~> c, c | x ~> c) {part} : 1\n"
    );
    let schedule = crate::compile::compile_source("mp", &src, &[]).unwrap();
    let mut config = Config::defaults("matrix", 0.0);
    config.rollout.num_envs = N_ENVS;
    config.network.hidden = vec![3];
    config.loss.ent_coef = 0.0;
    let mut t = Trainer::new(schedule, config, "matrix:ad").unwrap();
    for a in 0..2 {
        let mut values = t.agents[a].params.arrays();
        let last = values.len();
        values[last - 2].fill(0.0);
        values[last - 1].fill(0.0);
        t.agents[a].params = t.agents[a].params.with_values(values).unwrap();
    }
    let (c, x) = (0, 1);
    let (f, na) = (t.shape.features, t.shape.actions);
    assert_eq!(f, 2, "matrix rows: the seat one-hot");
    assert!(t.schedule.groups[0].has_switch(), "the one group is the mixed one");
    let mut r = Rollout::with_switches(2, N_ENVS, f, na);
    let n = 2 * N_ENVS;
    let mut xs = vec![0.0; n * 2 * f];
    let mut actor = vec![0; n * 2];
    let mut after = vec![false; n];
    for tt in 0..2 {
        for b in 0..N_ENVS {
            let (s, c0, c1, a0, a1) = combo_at(tt, b);
            let i = tt * N_ENVS + b;
            after[i] = tt == 1;
            r.set_done(i, true); // the switch, then the episode's end
            for (seat, (is_c, a)) in [(c0, a0), (c1, a1)].into_iter().enumerate() {
                let k = i * 2 + seat;
                xs[k * f..(k + 1) * f].copy_from_slice(&row(tt, s, seat));
                actor[k] = if is_c { c } else { x };
                r.set_action(seat, i, a, &[0, 1]);
                // The return of the part the sample is in: this step's reward.
                r.set_adv(seat, i, reward(tt, s, a0, a1));
            }
        }
    }
    r.set_features(xs);
    let switches = r.switches.as_mut().expect("a rollout with switches");
    (switches.actor, switches.after, switches.episodes) = (actor, after, N_ENVS);
    t.groups[0].rollout = r;
    t
}

/// Whether sample `i` of `r` lies in `part`.
fn in_part(r: &Rollout, i: usize, part: Part) -> bool {
    r.after_switch(i) == (part == Part::After)
}

/// `π_θ(a | row)` of agent c.
fn prob(t: &Trainer, theta: &Params<f32>, x: [f32; 2], a: usize) -> f64 {
    let mut ws = Workspace::new();
    let xv = Array2::from_shape_vec((1, 2), x.to_vec()).unwrap();
    let mut mask = Array2::from_elem((1, t.shape.actions), false);
    mask[(0, 0)] = true;
    mask[(0, 1)] = true;
    let logits = t.policy.forward_plain(theta, xv.view(), &mut ws);
    let mut lp = Array2::zeros((0, 0));
    categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut lp);
    f64::from(lp[(0, a)]).exp()
}

/// The closed-form objective `J(θ)` of the counted part (see the module doc).
fn objective(t: &Trainer, theta: &Params<f32>, part: Part) -> f64 {
    let r = &t.groups[0].rollout;
    let n = r.len();
    let mut j = 0.0;
    for term in &t.schedule.learners[0].terms {
        let seat = term.seat;
        for i in 0..n {
            let (tt, b) = (i / N_ENVS, i % N_ENVS);
            if in_part(r, i, part) && r.actor(i, seat) == Some(0) {
                let (s, ..) = combo(b);
                let a = r.action_of(seat, i);
                let x = row(tt, s, seat);
                let ratio = prob(t, theta, x, a) / prob(t, &t.agents[0].params, x, a);
                j += term.weight * f64::from(r.adv_of(seat)[i]) * ratio / N_ENVS as f64;
            }
        }
    }
    j
}

fn check(part_name: &str, part: Part) {
    let t = trainer(part_name);
    let ctx = t.view();
    let learner = ctx.learner_of(0);
    let tape = Tape::<f32>::new();
    let theta = t.agents[0].params.to_tape(&tape);
    let loss = ctx.inner_loss(learner, &theta, None).loss;
    let taped: Vec<Array2<f32>> =
        tape.grad(loss, &theta).iter().map(|v| (*v.value()).clone()).collect();
    // The normalization's scale, over the counted samples' weighted advantages.
    let r = &t.groups[0].rollout;
    let n = r.len();
    let mut counted = Vec::new();
    for term in &learner.terms {
        for i in 0..n {
            if in_part(r, i, part) && r.actor(i, term.seat) == Some(0) {
                counted.push(term.weight * f64::from(r.adv_of(term.seat)[i]));
            }
        }
    }
    let mean = counted.iter().sum::<f64>() / counted.len() as f64;
    let sigma = (counted.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / counted.len() as f64)
        .sqrt()
        + 1e-8;
    let scale = -(N_ENVS as f64) / (counted.len() as f64 * sigma);
    let values = t.agents[0].params.arrays();
    let h = 1e-2f32;
    let mut checked = 0;
    for (k, g) in taped.iter().enumerate() {
        for (ix, &got) in g.indexed_iter() {
            let at = |d: f32| {
                let mut v = values.clone();
                v[k][ix] += d;
                objective(&t, &t.agents[0].params.with_values(v).unwrap(), part)
            };
            let fd = (at(h) - at(-h)) / (2.0 * f64::from(h));
            let want = scale * fd;
            assert!(
                (f64::from(got) - want).abs() <= 1e-4 + 2e-3 * want.abs(),
                "{part_name}: tensor {k} {ix:?}: taped {got}, closed form {want}"
            );
            checked += usize::from(want.abs() > 1e-3);
        }
    }
    assert!(checked >= 4, "{part_name}: too few non-zero gradient entries ({checked})");
}

/// An "after" term: c's actions from the switch on, in both seats.
#[test]
fn mixed_after_term_gradient_matches_the_closed_form() {
    check("after", Part::After);
}

/// A "before" term: only the steps where c (not x) chose the action carry gradient.
#[test]
fn mixed_before_term_gradient_credits_only_the_learners_actions() {
    check("before", Part::Before);
}

/// CoMeDi's stratified switch steps: `T − 1` envs cover every step `1..T` once per episode,
/// and consecutive episodes mirror each other.
#[test]
fn switch_steps_are_stratified_as_in_comedis_code() {
    let len = 5;
    let mut even: Vec<usize> = (0..len - 1).map(|b| switch_step(b, 0, len)).collect();
    even.sort_unstable();
    assert_eq!(even, vec![1, 2, 3, 4]);
    for b in 0..len - 1 {
        assert_eq!(switch_step(b, 0, len) + switch_step(b, 1, len), len);
    }
    assert_eq!(switch_step(3, 0, 1), usize::MAX, "one-step episodes have no switch");
}
