//! The trainer's gradient tests: the manipulator's gradient through the lookahead, the
//! first-order ablation, and the sampled gradient against an exact second-order one.

use ndarray::Array2;

use super::*;
use crate::autodiff::{Tape, Var};
use crate::compile::{GroupKind, Role};
use crate::nn;

/// Central finite-difference gradient of `f` at `x` (the exact-gradient checks here and in
/// `multistep_tests`).
pub(super) fn fd(x: &[f64], h: f64, f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    (0..x.len())
        .map(|i| {
            let (mut up, mut down) = (x.to_vec(), x.to_vec());
            up[i] += h;
            down[i] -= h;
            (f(&up) - f(&down)) / (2.0 * h)
        })
        .collect()
}

/// Every value of `arrays`, in order, as f64.
pub(super) fn flat(arrays: &[Array2<f32>]) -> Vec<f64> {
    arrays.iter().flat_map(|a| a.iter().map(|&v| f64::from(v)).collect::<Vec<_>>()).collect()
}

/// The manipulator's outer loss at `phi` after one SGD lookahead step of its base, on
/// fixed rollouts, and its taped gradient with respect to `phi`.
fn outer_through_lookahead(
    t: &Trainer,
    base: AgentId,
    manip: AgentId,
    phi_values: &Params<f32>,
) -> (f32, Vec<Array2<f32>>) {
    let tape = Tape::<f32>::new();
    let ctx = t.view();
    let phi = phi_values.to_tape(&tape);
    let theta = t.agents[base].params.to_tape(&tape);
    let inner = ctx.inner_loss(ctx.learner_of(base), &theta, Some((manip, &phi)));
    let grads = tape.grad(inner.loss, &theta);
    let sgd = nn::Sgd { lr: f64::from(t.config.optimizer.lookahead_lr) };
    let theta2 = sgd.step(&theta, &grads);
    let (outer, _) = ctx.outer_loss(ctx.learner_of(manip), base, &theta2);
    let g = tape.grad(outer, &phi).iter().map(|v| (*v.value()).clone()).collect();
    (outer.item(), g)
}

/// The DiCE surrogates have value-independent magic boxes, so finite differences of the
/// sampled losses cannot check the estimator; the ops and second-order sweeps are checked
/// by the engine's gradgradcheck tests. Here: the manipulator does get a gradient through
/// the lookahead, and the first-order ablation removes it exactly.
#[test]
fn manipulator_gradient_flows_through_the_lookahead_and_the_ablation_removes_it() {
    let sets = [("lambda".to_string(), 1.0), ("eps".to_string(), 0.0)];
    let src = crate::compile::builtin_source("ad_rpg").unwrap();
    let schedule = crate::compile::compile_source("ad_rpg", src, &sets).unwrap();
    let mut config = Config::defaults("matrix", 0.0);
    config.rollout.num_envs = 16;
    config.network.hidden = vec![4];
    config.optimizer.lookahead_lr = 20.0;
    let mut t = Trainer::new(schedule, config, "matrix:demo").unwrap();
    t.remake_envs().unwrap();
    let inner: Vec<usize> = (0..t.schedule.groups.len())
        .filter(|&g| t.schedule.groups[g].kind == GroupKind::Inner)
        .collect();
    let outer: Vec<usize> = (0..t.schedule.groups.len())
        .filter(|&g| t.schedule.groups[g].kind == GroupKind::Outer)
        .collect();
    t.rollout(&inner, At::Current, RolloutStream::Inner).unwrap();
    t.rollout(&outer, At::Current, RolloutStream::Outer).unwrap();
    let manip = t.schedule.agents.iter().position(|a| a.role == Role::Manipulator { shapes: 0 });
    let (base, manip) = (0, manip.unwrap());
    let phi = t.agents[manip].params.clone();
    let (_, grad) = outer_through_lookahead(&t, base, manip, &phi);
    let norm = global_norm(&grad);
    assert!(norm > 1e-4 && norm.is_finite(), "the manipulator gradient vanished: {norm}");
    // And the first-order ablation really removes the dependence.
    t.first_order_only = true;
    let tape = Tape::<f32>::new();
    let ctx = t.view();
    let phi_vars = phi.to_tape(&tape);
    let theta = t.agents[base].params.to_tape(&tape);
    let inner_loss = ctx.inner_loss(ctx.learner_of(base), &theta, Some((manip, &phi_vars)));
    let detached: Vec<Var<'_, f32>> =
        tape.grad(inner_loss.loss, &theta).iter().map(|g| g.detach()).collect();
    let theta2 = nn::Sgd { lr: 20.0 }.step(&theta, &detached);
    let (o, _) = ctx.outer_loss(ctx.learner_of(manip), base, &theta2);
    let g0 = tape.grad(o, &phi_vars);
    assert!(g0.iter().all(|g| g.value().iter().all(|v| *v == 0.0)));
}

/// An independent check of the whole manipulator gradient (sampling, Loaded DiCE, joint
/// advantage normalization, seats, legal masks, the lookahead's second-order term) against
/// exact expectations: in a one-step matrix game every objective is a polynomial in the
/// policies' probabilities, computed here in f64 with a separate MLP forward and finite
/// differences.
mod exact_gradient {
    use super::outer_through_lookahead;
    use super::*;

    /// A general-sum 4×3 game, `[row][col] = (row's, column's)` payoff: the row player (the
    /// manipulator's seat) has 4 actions, so its gradient has 3 degrees of freedom, and the
    /// column player 3 legal actions of 4.
    const GAME: [[(f64, f64); 3]; 4] = [
        [(3.0, 2.0), (0.0, 0.0), (-1.0, 1.0)],
        [(1.0, 1.0), (2.0, 3.0), (0.0, -1.0)],
        [(0.5, -1.0), (1.0, 2.0), (2.0, 0.0)],
        [(-1.0, 0.5), (0.0, 1.5), (1.0, 1.0)],
    ];
    const ROWS: usize = 4;
    const COLS: usize = 3;

    fn game_ron() -> String {
        let rows: Vec<String> = GAME
            .iter()
            .map(|r| {
                let cells: Vec<String> = r.iter().map(|(a, b)| format!("({a:?}, {b:?})")).collect();
                format!("[{}]", cells.join(", "))
            })
            .collect();
        format!("(payoffs: [{}])", rows.join(", "))
    }

    /// Action probabilities in `seat` (input: the seat's one-hot; the seat's legal actions
    /// first) of a tanh MLP whose parameters are `flat` in `MlpSpec::param_shapes` order.
    fn probs(dims: &[(usize, usize)], flat: &[f64], seat: usize) -> Vec<f64> {
        let mut h = vec![0.0; 2];
        h[seat] = 1.0;
        let mut at = 0;
        for (i, &(fan_in, fan_out)) in dims.iter().enumerate() {
            let (w, b) = (&flat[at..at + fan_in * fan_out], &flat[at + fan_in * fan_out..]);
            at += fan_in * fan_out + fan_out;
            h = (0..fan_out)
                .map(|o| {
                    let z = b[o] + (0..fan_in).map(|k| h[k] * w[k * fan_out + o]).sum::<f64>();
                    if i + 1 < dims.len() {
                        z.tanh()
                    } else {
                        z
                    }
                })
                .collect();
        }
        let legal = if seat == 0 { ROWS } else { COLS };
        let max = h[..legal].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> =
            (0..h.len()).map(|a| if a < legal { (h[a] - max).exp() } else { 0.0 }).collect();
        let z: f64 = e.iter().sum();
        e.iter().map(|v| v / z).collect()
    }

    /// Expected payoff of `player` (0 row, 1 column) when `row` and `col` are the two seats'
    /// action distributions.
    fn value(row: &[f64], col: &[f64], player: usize) -> f64 {
        let mut v = 0.0;
        for (r, pr) in row.iter().enumerate().take(ROWS) {
            for (c, pc) in col.iter().enumerate().take(COLS) {
                let (a, b) = GAME[r][c];
                v += pr * pc * if player == 0 { a } else { b };
            }
        }
        v
    }

    fn cosine(a: &[f64], b: &[f64]) -> f64 {
        let dot: f64 = a.iter().zip(b).map(|(x, y)| x * y).sum();
        let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
        dot / (norm(a) * norm(b))
    }

    /// AT-RPG: the adversary's inner objective is
    /// `V(θ, φ) = (1−ε)·U_adv(m@0, adv@1) + ε·U_adv(victim@0, adv@1)` and the manipulator's
    /// `J(θ) = −U_victim(victim@0, adv@1)`. With a small lookahead rate the manipulator's
    /// expected loss gradient is a positive multiple (the normalizations' 1/σ) of
    /// `−∂/∂φ [∇_θ V(θ, φ) · ∇_θ J(θ)]`; the estimate from 2^15 sampled envs per group must
    /// point the same way in the manipulator's 3 degrees of freedom (cosine 0.997 here; 0.95
    /// with 2^10 envs: the agreement is statistical, and tightens as the batch grows).
    #[test]
    fn sampled_manipulator_gradient_matches_the_exact_second_order_gradient() {
        let dir = tempfile::tempdir().unwrap();
        let game = dir.path().join("game.ron");
        std::fs::write(&game, game_ron()).unwrap();
        let eps = 0.1;
        let src = crate::compile::builtin_source("at_rpg").unwrap();
        let sets = [("eps".to_string(), eps)];
        let schedule = crate::compile::compile_source("at_rpg", src, &sets).unwrap();
        let names: Vec<&str> = schedule.agents.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["victim", "adversary", "adversary_m"]);
        let mut config = Config::defaults("matrix", 0.0);
        config.rollout.num_envs = 1 << 15;
        config.network.hidden = vec![4];
        config.optimizer.lookahead_lr = 1e-3;
        let env = format!("matrix:{}", game.display());
        let mut t = Trainer::new(schedule, config, &env).unwrap();
        t.remake_envs().unwrap();
        let all: Vec<usize> = (0..t.schedule.groups.len()).collect();
        t.rollout(&all, At::Current, RolloutStream::Inner).unwrap();
        let (victim, adversary, manip) = (0, 1, 2);
        let (_, sampled) = outer_through_lookahead(&t, adversary, manip, &t.agents[manip].params);
        let sampled = flat(&sampled);

        let dims = t.policy.layer_dims();
        let v = flat(&t.agents[victim].params.arrays());
        let theta = flat(&t.agents[adversary].params.arrays());
        let phi = flat(&t.agents[manip].params.arrays());
        let inner = |theta: &[f64], phi: &[f64]| {
            let col = probs(&dims, theta, 1);
            (1.0 - eps) * value(&probs(&dims, phi, 0), &col, 1)
                + eps * value(&probs(&dims, &v, 0), &col, 1)
        };
        let outer = |theta: &[f64]| -value(&probs(&dims, &v, 0), &probs(&dims, theta, 1), 0);
        let g = fd(&theta, 1e-5, outer);
        // ∇_θ V · g as a directional derivative, then its gradient in φ.
        let along = |phi: &[f64]| {
            let h = 1e-4;
            let shift =
                |s: f64| theta.iter().zip(&g).map(|(t, d)| t + s * h * d).collect::<Vec<_>>();
            (inner(&shift(1.0), phi) - inner(&shift(-1.0), phi)) / (2.0 * h)
        };
        let exact: Vec<f64> = fd(&phi, 1e-4, along).iter().map(|d| -d).collect();
        let c = cosine(&sampled, &exact);
        assert!(c > 0.98, "cosine(sampled, exact) = {c}");
        // What the check tells apart: the first-order part alone (the gradient of the inner
        // objective in φ, the direction a seat or sign mix-up would follow) points elsewhere.
        let first_order = fd(&phi, 1e-5, |phi| -inner(&theta, phi));
        let wrong = cosine(&sampled, &first_order).abs();
        assert!(wrong < 0.9, "the check cannot tell: cosine with the first-order term {wrong}");
    }
}

/// Every manipulator step's influence is in the update's metrics and finite: a full Adam
/// step is about 1 at the start (its moments are the first gradient's), and a learning rate
/// of 0 takes no step (0, never a NaN the metrics file could not hold).
#[test]
fn manipulator_influence_is_recorded_and_finite() {
    let src = crate::compile::builtin_source("ad_rpg").unwrap();
    let schedule = crate::compile::compile_source("ad_rpg", src, &[]).unwrap();
    for lr in [1e-2, 0.0] {
        let mut config = Config::defaults("matrix", 0.0);
        config.rollout.num_envs = 16;
        config.network.hidden = vec![4];
        config.optimizer.manipulator_lr = lr;
        let mut t = Trainer::new(schedule.clone(), config, "matrix:demo").unwrap();
        let m = t.update().unwrap();
        let names: Vec<&str> = m.relative_steps.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["m[0]", "m[1]"]);
        for (_, r) in &m.relative_steps {
            assert!(r.is_finite(), "{m:?}");
            if lr > 0.0 {
                assert!(
                    (0.5..=1.01).contains(r),
                    "a first Adam step moves each parameter by lr: {r}"
                );
            } else {
                assert_eq!(*r, 0.0);
            }
        }
        assert_eq!(m.step_norms.len(), 2);
        assert!(m.predicted_gains.iter().all(|(_, g)| g.is_finite() && (lr == 0.0 || *g > 0.0)));
    }
}
