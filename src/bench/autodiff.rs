//! The autodiff workloads of `rpgc bench autodiff` and `benches/autodiff.rs`: a first-order policy
//! gradient step of an MLP, taped and hand-written, and one second-order (lookahead) step.
//!
//! The hand-written step is plain ndarray code with its backward pass derived by hand; it is
//! the yardstick for the engine's overhead, and its gradients are tested equal to the tape's.

use std::sync::Arc;
use std::time::Instant;

use ndarray::{linalg::general_mat_mul, Array2, Axis, Zip};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::autodiff::{kernels, pool, Indices, Real, Tape};
use crate::nn::{categorical, Activation, MlpSpec, Params, Sgd};

/// Entropy coefficient of the benchmark loss (the paper's STORM value).
const ENTROPY_COEF: f32 = 0.01;

/// One benchmark workload: a policy network and a batch to train it on.
#[derive(Debug, Clone)]
pub struct Workload {
    /// Short name for reports.
    pub name: String,
    /// The policy network.
    pub spec: MlpSpec,
    /// Its parameters.
    pub params: Params<f32>,
    /// A second network of the same shape (the manipulator of the second-order step).
    pub other: Params<f32>,
    /// Observations, `rows × input` (shared, as a trainer shares its rollout buffer).
    pub obs: Arc<Array2<f32>>,
    /// The action each row took (base agent).
    pub actions: Indices,
    /// The action each row took (manipulator).
    pub other_actions: Indices,
    /// Advantages, `rows × 1`.
    pub advantages: Array2<f32>,
}

impl Workload {
    /// Random parameters, observations, actions and advantages for `spec` on `rows` rows.
    pub fn new(name: &str, spec: MlpSpec, rows: usize, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let params = spec.init(&mut rng);
        let other = spec.init(&mut rng);
        let obs = Arc::new(Array2::from_shape_simple_fn((rows, spec.input), || {
            rng.random_range(-1.0f32..1.0)
        }));
        let mut pick =
            || -> Indices { (0..rows).map(|_| rng.random_range(0..spec.output)).collect() };
        let (actions, other_actions) = (pick(), pick());
        let advantages = Array2::from_shape_simple_fn((rows, 1), || rng.random_range(-1.0f32..1.0));
        Workload {
            name: name.to_string(),
            spec,
            params,
            other,
            obs,
            actions,
            other_actions,
            advantages,
        }
    }

    /// STORM-sized: 64×64 tanh, 256 envs × 80 steps = 20480 rows of 256 features, 5 actions.
    pub fn storm() -> Self {
        Self::storm_rows(20480)
    }

    /// The STORM network on `rows` rows.
    pub fn storm_rows(rows: usize) -> Self {
        let spec = MlpSpec::policy(256, &[64, 64], 5, Activation::Tanh);
        Self::new("storm 64x64 tanh", spec, rows, 0)
    }

    /// Hanabi-sized: 512×512 relu, 128 × 128 = 16384 rows of 466 features, 21 actions.
    pub fn hanabi() -> Self {
        Self::hanabi_rows(16384)
    }

    /// The Hanabi network on `rows` rows.
    pub fn hanabi_rows(rows: usize) -> Self {
        let spec = MlpSpec::policy(466, &[512, 512], 21, Activation::Relu);
        Self::new("hanabi 512x512 relu", spec, rows, 1)
    }

    /// Floating-point operations of one first-order step's matrix products: the forward
    /// pass, the weight gradients and the input gradients of all but the first layer.
    pub fn first_order_flops(&self) -> f64 {
        let rows = self.obs.nrows() as f64;
        let dims = self.spec.layer_dims();
        let macs: f64 = dims.iter().map(|&(i, o)| (i * o) as f64).sum();
        let first = (dims[0].0 * dims[0].1) as f64;
        2.0 * rows * (3.0 * macs - first)
    }
}

/// The policy-gradient loss `−mean(log π(a)·Â) − c·mean(H(π))`, taped: returns the gradient
/// values of every parameter.
pub fn taped_first_order(w: &Workload) -> Vec<Array2<f32>> {
    let tape = Tape::new();
    let theta = w.params.to_tape(&tape);
    let obs = tape.leaf_shared(w.obs.clone());
    let adv = tape.leaf(w.advantages.clone());
    let logp = categorical::log_probs(w.spec.forward(&theta, obs), None);
    let loss = -(categorical::log_prob(logp, &w.actions) * adv).mean()
        - categorical::entropy(logp, None).mean().scale(ENTROPY_COEF);
    tape.grad(loss, &theta).iter().map(|g| (*g.value()).clone()).collect()
}

/// The same loss and gradients as [`taped_first_order`], forward and backward by hand. Its
/// buffers come from and go back to the same pool as the tape's, so the comparison measures
/// the engine's bookkeeping, not the allocator.
pub fn handwritten_first_order(w: &Workload) -> Vec<Array2<f32>> {
    let layers = w.spec.layer_dims().len();
    let p = &w.params.entries;
    // Forward, keeping each layer's output (the next layer's input).
    let mut outputs: Vec<Array2<f32>> = Vec::with_capacity(layers);
    for l in 0..layers {
        let x = if l == 0 { w.obs.view() } else { outputs[l - 1].view() };
        let mut z = kernels::linear(x, p[2 * l].1.view(), p[2 * l + 1].1.view());
        if l + 1 < layers {
            // The engine's activation kernel (its vectorized tanh), so that only the
            // engine's bookkeeping differs between the two steps.
            w.spec.activation.apply_inplace(&mut z);
        }
        outputs.push(z);
    }
    let mut logp = pool::uninit(outputs[layers - 1].dim());
    kernels::log_softmax_into(outputs[layers - 1].view(), None, &mut logp);
    // d loss / d logits, per row: with dlp_j = −Â/N·[j = a] + c/N·p_j(log p_j + 1),
    // the log-softmax adjoint is dlp − p·Σ dlp.
    let n = logp.nrows() as f32;
    let mut dz = pool::uninit(logp.dim());
    for (i, (lp, mut d)) in logp.rows().into_iter().zip(dz.rows_mut()).enumerate() {
        let mut total = 0.0;
        for (j, (&l, dv)) in lp.iter().zip(d.iter_mut()).enumerate() {
            let mut v = ENTROPY_COEF / n * l.exp() * (l + 1.0);
            if j == w.actions[i] {
                v -= w.advantages[(i, 0)] / n;
            }
            *dv = v;
            total += v;
        }
        for (&l, dv) in lp.iter().zip(d.iter_mut()) {
            *dv -= l.exp() * total;
        }
    }
    // Backward through the layers.
    let mut grads = vec![Array2::zeros((0, 0)); 2 * layers];
    for l in (0..layers).rev() {
        let x = if l == 0 { w.obs.view() } else { outputs[l - 1].view() };
        let wt = &p[2 * l].1;
        let mut dw = pool::uninit(wt.dim());
        general_mat_mul(1.0, &x.t(), &dz, 0.0, &mut dw);
        grads[2 * l + 1] = dz.sum_axis(Axis(0)).insert_axis(Axis(0));
        grads[2 * l] = dw;
        if l > 0 {
            let mut dh = pool::uninit(x.dim());
            general_mat_mul(1.0, &dz, &wt.t(), 0.0, &mut dh);
            // x is the previous layer's activation output.
            match w.spec.activation {
                Activation::Tanh => Zip::from(&mut dh).and(&x).for_each(|d, &y| *d *= 1.0 - y * y),
                Activation::Relu => Zip::from(&mut dh).and(&x).for_each(|d, &y| {
                    if y <= 0.0 {
                        *d = 0.0
                    }
                }),
            }
            pool::recycle(std::mem::replace(&mut dz, dh));
        }
    }
    pool::recycle(dz);
    pool::recycle(logp);
    outputs.into_iter().for_each(pool::recycle);
    grads
}

/// One RPG manipulator step: a differentiable SGD lookahead step of the base network on a
/// DiCE inner loss in which the manipulator's log-probabilities carry gradient, then the
/// gradient of the outer loss at the looked-ahead base parameters with respect to the
/// manipulator's parameters (second order). Returns those gradient values.
pub fn second_order(w: &Workload, lookahead_lr: f64) -> Vec<Array2<f32>> {
    let tape = Tape::new();
    let theta = w.params.to_tape(&tape);
    let phi = w.other.to_tape(&tape);
    let obs = tape.leaf_shared(w.obs.clone());
    let adv = tape.leaf(w.advantages.clone());
    let lp_base = categorical::log_probs(w.spec.forward(&theta, obs), None);
    let lp_manip = categorical::log_probs(w.spec.forward(&phi, obs), None);
    let s = categorical::log_prob(lp_base, &w.actions)
        + categorical::log_prob(lp_manip, &w.other_actions);
    let inner = -(s.magic_box() * adv).mean()
        - categorical::entropy(lp_base, None).mean().scale(ENTROPY_COEF);
    let grads = tape.grad(inner, &theta);
    let theta2 = Sgd { lr: lookahead_lr }.step(&theta, &grads);
    let lp_new = categorical::log_prob(
        categorical::log_probs(w.spec.forward(&theta2, obs), None),
        &w.actions,
    );
    let outer = -(lp_new.magic_box() * adv).mean();
    tape.grad(outer, &phi).iter().map(|g| (*g.value()).clone()).collect()
}

/// Best (minimum) wall times of `a` and `b`, run alternately `iters` times each after one
/// untimed warm-up of each. Interference from other processes only ever adds time, so the
/// minimum is the most repeatable estimate of a step's own cost on a shared machine, and
/// alternating the two keeps slow drifts in load from favouring either side.
pub fn interleaved_best<T, U>(
    iters: usize,
    mut a: impl FnMut() -> T,
    mut b: impl FnMut() -> U,
) -> (f64, f64) {
    std::hint::black_box(a());
    std::hint::black_box(b());
    let (mut ta, mut tb) = (f64::INFINITY, f64::INFINITY);
    for _ in 0..iters.max(1) {
        let start = Instant::now();
        std::hint::black_box(a());
        ta = ta.min(start.elapsed().as_secs_f64());
        let start = Instant::now();
        std::hint::black_box(b());
        tb = tb.min(start.elapsed().as_secs_f64());
    }
    (ta, tb)
}

/// GFLOP/s of a plain ndarray `n × n` f32 matrix product (the machine's matmul yardstick):
/// the best of `iters` runs, i.e. what the machine reaches when it is least disturbed.
pub fn matmul_gflops(n: usize, iters: usize) -> f64 {
    let a = Array2::from_shape_fn((n, n), |(i, j)| ((i * 7 + j) % 13) as f32 * 0.1);
    let b = a.t().to_owned();
    std::hint::black_box(a.dot(&b));
    let best = (0..iters.max(1))
        .map(|_| {
            let start = Instant::now();
            std::hint::black_box(a.dot(&b));
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    2.0 * (n as f64).powi(3) / best / 1e9
}

/// A scalar's relative difference, for comparing gradients across summation orders.
fn relative_gap<F: Real>(a: &Array2<F>, b: &Array2<F>) -> f64 {
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.to_f64_lossless().abs())).max(1e-12);
    Zip::from(a)
        .and(b)
        .fold(0.0f64, |m, x, y| m.max((x.to_f64_lossless() - y.to_f64_lossless()).abs()))
        / scale
}

/// The largest relative gap between two gradient lists (0 means identical).
pub fn max_relative_gap<F: Real>(a: &[Array2<F>], b: &[Array2<F>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| relative_gap(x, y)).fold(0.0, f64::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taped_and_handwritten_gradients_agree() {
        for (activation, hidden) in [(Activation::Tanh, [16, 8]), (Activation::Relu, [8, 16])] {
            let w = Workload::new("small", MlpSpec::policy(6, &hidden, 4, activation), 50, 3);
            let taped = taped_first_order(&w);
            let hand = handwritten_first_order(&w);
            assert_eq!(taped.len(), hand.len());
            for (t, h) in taped.iter().zip(&hand) {
                assert_eq!(t.dim(), h.dim());
            }
            let gap = max_relative_gap(&taped, &hand);
            assert!(gap < 1e-5, "{activation:?}: relative gap {gap}");
        }
    }

    #[test]
    fn second_order_step_reaches_the_manipulator() {
        let w = Workload::new("small", MlpSpec::policy(6, &[8, 8], 4, Activation::Tanh), 40, 4);
        let g = second_order(&w, 1.0);
        assert_eq!(g.len(), w.other.entries.len());
        assert!(g.iter().all(|a| a.iter().all(|v| v.is_finite())));
        assert!(g.iter().any(|a| a.iter().any(|v| *v != 0.0)));
    }
}
