//! Differentiable optimizers as pure functions `(params, grads, state) → (params, state)`.
//!
//! Each is written once over [`OptTensor`], which both plain arrays and taped tensors
//! implement with the same kernels, so an ordinary step (on `Array2`) and a lookahead step on
//! the tape (on [`Var`], differentiable) give bit-identical values.

use ndarray::Array2;

use crate::autodiff::{kernels, Real, Tape, Var};

/// The tensor operations an optimizer needs; implemented by `Array2<F>` and `Var<'t, F>`.
pub trait OptTensor: Clone {
    /// The scalar type.
    type Scalar: Real;
    /// Elementwise `self + o`, broadcasting.
    fn add(&self, o: &Self) -> Self;
    /// Elementwise `self − o`, broadcasting.
    fn sub(&self, o: &Self) -> Self;
    /// Elementwise `self ⊙ o`, broadcasting.
    fn mul(&self, o: &Self) -> Self;
    /// Elementwise `self / o`, broadcasting.
    fn div(&self, o: &Self) -> Self;
    /// `self · c`.
    fn scale(&self, c: Self::Scalar) -> Self;
    /// `self + c`.
    fn add_scalar(&self, c: Self::Scalar) -> Self;
    /// Elementwise square root.
    fn sqrt(&self) -> Self;
    /// Elementwise square.
    fn square(&self) -> Self;
    /// Sum of all elements as a `1 × 1` tensor.
    fn sum_all(&self) -> Self;
    /// The value of a `1 × 1` tensor.
    fn item(&self) -> Self::Scalar;
    /// Zeros of the same shape (no gradient path).
    fn zeros_like(&self) -> Self;
}

impl<F: Real> OptTensor for Array2<F> {
    type Scalar = F;
    fn add(&self, o: &Self) -> Self {
        kernels::binary("add", self.view(), o.view(), |a, b| a + b)
    }
    fn sub(&self, o: &Self) -> Self {
        kernels::binary("sub", self.view(), o.view(), |a, b| a - b)
    }
    fn mul(&self, o: &Self) -> Self {
        kernels::binary("mul", self.view(), o.view(), |a, b| a * b)
    }
    fn div(&self, o: &Self) -> Self {
        kernels::binary("div", self.view(), o.view(), |a, b| a / b)
    }
    fn scale(&self, c: F) -> Self {
        self.mapv(|x| x * c)
    }
    fn add_scalar(&self, c: F) -> Self {
        self.mapv(|x| x + c)
    }
    fn sqrt(&self) -> Self {
        self.mapv(F::sqrt)
    }
    fn square(&self) -> Self {
        self.mapv(|x| x * x)
    }
    fn sum_all(&self) -> Self {
        kernels::sum_to(self.view(), (1, 1))
    }
    fn item(&self) -> F {
        assert_eq!(self.dim(), (1, 1), "item of a {:?} array", self.dim());
        self[(0, 0)]
    }
    fn zeros_like(&self) -> Self {
        Array2::zeros(self.dim())
    }
}

impl<'t, F: Real> OptTensor for Var<'t, F> {
    type Scalar = F;
    fn add(&self, o: &Self) -> Self {
        *self + *o
    }
    fn sub(&self, o: &Self) -> Self {
        *self - *o
    }
    fn mul(&self, o: &Self) -> Self {
        *self * *o
    }
    fn div(&self, o: &Self) -> Self {
        *self / *o
    }
    fn scale(&self, c: F) -> Self {
        Var::scale(*self, c)
    }
    fn add_scalar(&self, c: F) -> Self {
        Var::add_scalar(*self, c)
    }
    fn sqrt(&self) -> Self {
        Var::sqrt(*self)
    }
    fn square(&self) -> Self {
        Var::square(*self)
    }
    fn sum_all(&self) -> Self {
        if self.shape() == (1, 1) {
            // A 1 × 1 sum is the identity: the node is reused, as kernels::sum_to copies.
            return *self;
        }
        self.sum()
    }
    fn item(&self) -> F {
        Var::item(self)
    }
    fn zeros_like(&self) -> Self {
        self.tape().zeros(self.shape())
    }
}

/// The global L2 norm `sqrt(Σ_i Σ g_i²)` of a list of tensors, as a `1 × 1` tensor.
pub fn global_norm<T: OptTensor>(grads: &[T]) -> Option<T> {
    let mut iter = grads.iter();
    let first = iter.next()?.square().sum_all();
    Some(iter.fold(first, |acc, g| acc.add(&g.square().sum_all())).sqrt())
}

/// Scale `grads` by `max_norm / ‖grads‖` when their global norm exceeds `max_norm` (as optax's
/// `clip_by_global_norm`); differentiable through the norm on the tape.
pub fn clip_by_global_norm<T: OptTensor>(grads: &[T], max_norm: f64) -> Vec<T> {
    let Some(norm) = global_norm(grads) else { return Vec::new() };
    let max = T::Scalar::of(max_norm);
    if norm.item() <= max {
        return grads.to_vec();
    }
    // factor = max / norm, a 1 × 1 tensor broadcast over each gradient.
    let factor = norm.zeros_like().add_scalar(max).div(&norm);
    grads.iter().map(|g| g.mul(&factor)).collect()
}

/// Plain gradient descent `p ← p − lr·g`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Sgd {
    /// Learning rate.
    pub lr: f64,
}

impl Sgd {
    /// One step.
    pub fn step<T: OptTensor>(&self, params: &[T], grads: &[T]) -> Vec<T> {
        assert_eq!(params.len(), grads.len(), "Sgd::step: one gradient per parameter");
        let lr = T::Scalar::of(self.lr);
        params.iter().zip(grads).map(|(p, g)| p.sub(&g.scale(lr))).collect()
    }
}

/// Optimistic gradient descent `p ← p − lr·((1 + β)·g_t − β·g_{t−1})` (β = 1 gives
/// `2g_t − g_{t−1}`), with `g_{−1} = 0`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OptimisticGd {
    /// Learning rate.
    pub lr: f64,
    /// Weight of the correction by the previous gradient.
    pub beta: f64,
}

/// The previous gradient of [`OptimisticGd`].
#[derive(Debug, Clone, PartialEq)]
pub struct OptimisticState<T> {
    /// `g_{t−1}` per parameter.
    pub prev_grads: Vec<T>,
}

impl OptimisticGd {
    /// Zero state for `params`.
    pub fn init<T: OptTensor>(&self, params: &[T]) -> OptimisticState<T> {
        OptimisticState { prev_grads: params.iter().map(T::zeros_like).collect() }
    }

    /// One step.
    pub fn step<T: OptTensor>(
        &self,
        params: &[T],
        grads: &[T],
        state: &OptimisticState<T>,
    ) -> (Vec<T>, OptimisticState<T>) {
        assert_eq!(params.len(), grads.len(), "OptimisticGd::step: one gradient per parameter");
        assert_eq!(params.len(), state.prev_grads.len(), "OptimisticGd::step: state size");
        let lr = T::Scalar::of(self.lr);
        let now = T::Scalar::of(1.0 + self.beta);
        let before = T::Scalar::of(self.beta);
        let new = params
            .iter()
            .zip(grads)
            .zip(&state.prev_grads)
            .map(|((p, g), prev)| p.sub(&g.scale(now).sub(&prev.scale(before)).scale(lr)))
            .collect();
        (new, OptimisticState { prev_grads: grads.to_vec() })
    }
}

/// Adam (as optax): `μ ← β1·μ + (1−β1)·g`, `ν ← β2·ν + (1−β2)·g²`,
/// `p ← p − lr·μ̂ / (sqrt(ν̂ + eps_root) + eps)` with bias-corrected `μ̂, ν̂`.
///
/// `eps_root > 0` keeps the derivative of the square root finite where `ν = 0` (a parameter
/// with zero gradient so far), so lookahead steps through Adam differentiate without NaN.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to the denominator.
    pub eps: f64,
    /// Added under the square root (the guard at `ν = 0`).
    pub eps_root: f64,
}

impl Adam {
    /// Adam with β = (0.9, 0.999), eps = 1e-8 and eps_root = 1e-12.
    pub fn new(lr: f64) -> Self {
        Adam { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, eps_root: 1e-12 }
    }

    /// Zero moments for `params`.
    pub fn init<T: OptTensor>(&self, params: &[T]) -> AdamState<T> {
        AdamState {
            count: 0,
            mu: params.iter().map(T::zeros_like).collect(),
            nu: params.iter().map(T::zeros_like).collect(),
        }
    }

    /// One step.
    pub fn step<T: OptTensor>(
        &self,
        params: &[T],
        grads: &[T],
        state: &AdamState<T>,
    ) -> (Vec<T>, AdamState<T>) {
        assert_eq!(params.len(), grads.len(), "Adam::step: one gradient per parameter");
        assert_eq!(params.len(), state.mu.len(), "Adam::step: state size");
        let f = T::Scalar::of;
        let count = state.count + 1;
        let correct1 = f(1.0 / (1.0 - self.beta1.powf(count as f64)));
        let correct2 = f(1.0 / (1.0 - self.beta2.powf(count as f64)));
        let (b1, b2) = (f(self.beta1), f(self.beta2));
        let (c1, c2) = (f(1.0 - self.beta1), f(1.0 - self.beta2));
        let (lr, eps, eps_root) = (f(self.lr), f(self.eps), f(self.eps_root));
        let mut new = Vec::with_capacity(params.len());
        let mut mu = Vec::with_capacity(params.len());
        let mut nu = Vec::with_capacity(params.len());
        for (((p, g), m), v) in params.iter().zip(grads).zip(&state.mu).zip(&state.nu) {
            let m = m.scale(b1).add(&g.scale(c1));
            let v = v.scale(b2).add(&g.square().scale(c2));
            let denom = v.scale(correct2).add_scalar(eps_root).sqrt().add_scalar(eps);
            new.push(p.sub(&m.scale(correct1).scale(lr).div(&denom)));
            mu.push(m);
            nu.push(v);
        }
        (new, AdamState { count, mu, nu })
    }
}

/// Adam's moments and step count.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState<T> {
    /// Steps taken so far.
    pub count: u64,
    /// First moments.
    pub mu: Vec<T>,
    /// Second moments.
    pub nu: Vec<T>,
}

/// Any of the optimizers, chosen by configuration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Optimizer {
    /// Plain gradient descent.
    Sgd(Sgd),
    /// Optimistic gradient descent.
    Optimistic(OptimisticGd),
    /// Adam.
    Adam(Adam),
}

/// The state of an [`Optimizer`].
#[derive(Debug, Clone, PartialEq)]
pub enum OptState<T> {
    /// SGD keeps none.
    Sgd,
    /// Previous gradients.
    Optimistic(OptimisticState<T>),
    /// Moments.
    Adam(AdamState<T>),
}

impl<T> OptState<T> {
    /// Apply `f` to every tensor (for example to move a state onto a tape or off it).
    pub fn map<U>(&self, mut f: impl FnMut(&T) -> U) -> OptState<U> {
        match self {
            OptState::Sgd => OptState::Sgd,
            OptState::Optimistic(s) => OptState::Optimistic(OptimisticState {
                prev_grads: s.prev_grads.iter().map(&mut f).collect(),
            }),
            OptState::Adam(s) => OptState::Adam(AdamState {
                count: s.count,
                mu: s.mu.iter().map(&mut f).collect(),
                nu: s.nu.iter().map(&mut f).collect(),
            }),
        }
    }
}

impl<F: Real> OptState<Array2<F>> {
    /// The same state as leaves on `tape` (a lookahead starting from the outer optimizer's state).
    pub fn to_tape<'t>(&self, tape: &'t Tape<F>) -> OptState<Var<'t, F>> {
        self.map(|a| tape.leaf(a.clone()))
    }
}

impl<'t, F: Real> OptState<Var<'t, F>> {
    /// The state's values, off the tape.
    pub fn values(&self) -> OptState<Array2<F>> {
        self.map(|v| (*v.value()).clone())
    }
}

impl Optimizer {
    /// Fresh state for `params`.
    pub fn init<T: OptTensor>(&self, params: &[T]) -> OptState<T> {
        match self {
            Optimizer::Sgd(_) => OptState::Sgd,
            Optimizer::Optimistic(o) => OptState::Optimistic(o.init(params)),
            Optimizer::Adam(o) => OptState::Adam(o.init(params)),
        }
    }

    /// The learning rate.
    pub fn lr(&self) -> f64 {
        match self {
            Optimizer::Sgd(o) => o.lr,
            Optimizer::Optimistic(o) => o.lr,
            Optimizer::Adam(o) => o.lr,
        }
    }

    /// The same optimizer with another learning rate (for example the lookahead rate).
    pub fn with_lr(&self, lr: f64) -> Self {
        match *self {
            Optimizer::Sgd(_) => Optimizer::Sgd(Sgd { lr }),
            Optimizer::Optimistic(o) => Optimizer::Optimistic(OptimisticGd { lr, ..o }),
            Optimizer::Adam(o) => Optimizer::Adam(Adam { lr, ..o }),
        }
    }

    /// One step. A state of another optimizer's kind is replaced by a fresh one first.
    pub fn step<T: OptTensor>(
        &self,
        params: &[T],
        grads: &[T],
        state: &OptState<T>,
    ) -> (Vec<T>, OptState<T>) {
        match (self, state) {
            (Optimizer::Sgd(o), _) => (o.step(params, grads), OptState::Sgd),
            (Optimizer::Optimistic(o), OptState::Optimistic(s)) => {
                let (p, s) = o.step(params, grads, s);
                (p, OptState::Optimistic(s))
            }
            (Optimizer::Adam(o), OptState::Adam(s)) => {
                let (p, s) = o.step(params, grads, s);
                (p, OptState::Adam(s))
            }
            (o, _) => self.step(params, grads, &o.init(params)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autodiff::check::{gradcheck, tape_fn};
    use crate::nn::{categorical, Activation, MlpSpec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::rc::Rc;

    fn arrays(seed: u64) -> (Vec<Array2<f32>>, Vec<Array2<f32>>) {
        let f = |s: u64, r: usize, c: usize| {
            Array2::from_shape_fn((r, c), |(i, j)| {
                (((i * 31 + j * 7) as u64 + s) as f32 * 0.173).sin()
            })
        };
        let params = vec![f(seed, 3, 4), f(seed + 1, 1, 4)];
        let grads = vec![f(seed + 2, 3, 4) * 0.3, f(seed + 3, 1, 4) * 2.0];
        (params, grads)
    }

    /// Values of the taped and untaped runs of `opt` over three steps, compared bit for bit.
    fn taped_equals_untaped(opt: Optimizer) {
        let (mut plain, _) = arrays(0);
        let mut plain_state = opt.init(&plain);
        let tape = Tape::<f32>::new();
        let mut taped: Vec<Var<f32>> = plain.iter().map(|a| tape.leaf(a.clone())).collect();
        let mut taped_state = plain_state.to_tape(&tape);
        for step in 0..3 {
            let (_, grads) = arrays(step * 10);
            let taped_grads: Vec<_> = grads.iter().map(|g| tape.leaf(g.clone())).collect();
            let (p, s) = opt.step(&plain, &grads, &plain_state);
            (plain, plain_state) = (p, s);
            let (p, s) = opt.step(&taped, &taped_grads, &taped_state);
            (taped, taped_state) = (p, s);
        }
        for (a, v) in plain.iter().zip(&taped) {
            assert_eq!(a, &*v.value(), "{opt:?}");
        }
        assert_eq!(plain_state, taped_state.values(), "{opt:?}");
    }

    #[test]
    fn taped_and_untaped_steps_agree_bit_for_bit() {
        taped_equals_untaped(Optimizer::Sgd(Sgd { lr: 0.1 }));
        taped_equals_untaped(Optimizer::Optimistic(OptimisticGd { lr: 0.05, beta: 1.0 }));
        taped_equals_untaped(Optimizer::Adam(Adam::new(0.01)));
        let (_, grads) = arrays(4);
        let tape = Tape::<f32>::new();
        let taped: Vec<_> = grads.iter().map(|g| tape.leaf(g.clone())).collect();
        let clipped_plain = clip_by_global_norm(&grads, 0.5);
        let clipped_taped = clip_by_global_norm(&taped, 0.5);
        for (a, v) in clipped_plain.iter().zip(&clipped_taped) {
            assert_eq!(a, &*v.value());
        }
    }

    #[test]
    fn clip_scales_to_the_max_norm_only_above_it() {
        let g = vec![Array2::from_elem((1, 2), 3.0f64), Array2::from_elem((2, 1), 4.0)];
        // Norm sqrt(9 + 9 + 16 + 16) = sqrt(50).
        let clipped = clip_by_global_norm(&g, 1.0);
        let norm = global_norm(&clipped).unwrap().item();
        assert!((norm - 1.0).abs() < 1e-12);
        assert!((clipped[0][(0, 0)] - 3.0 / 50f64.sqrt()).abs() < 1e-12);
        assert_eq!(clip_by_global_norm(&g, 10.0), g);
    }

    #[test]
    fn optimistic_step_uses_twice_the_gradient_minus_the_last() {
        let o = OptimisticGd { lr: 0.5, beta: 1.0 };
        let p = vec![Array2::from_elem((1, 1), 1.0f64)];
        let s = o.init(&p);
        let (p1, s1) = o.step(&p, &[Array2::from_elem((1, 1), 2.0)], &s);
        assert_eq!(p1[0][(0, 0)], 1.0 - 0.5 * 4.0);
        let (p2, _) = o.step(&p1, &[Array2::from_elem((1, 1), 1.0)], &s1);
        assert_eq!(p2[0][(0, 0)], -1.0 - 0.5 * (2.0 - 2.0));
    }

    #[test]
    fn adam_first_step_moves_each_parameter_by_lr() {
        let adam = Adam { eps_root: 0.0, eps: 0.0, ..Adam::new(0.1) };
        let p = vec![Array2::from_shape_vec((1, 3), vec![1.0f64, 2.0, 3.0]).unwrap()];
        let g = vec![Array2::from_shape_vec((1, 3), vec![0.5, -4.0, 1e-3]).unwrap()];
        let (p1, _) = adam.step(&p, &g, &adam.init(&p));
        let expected = [0.9, 2.1, 2.9];
        for k in 0..3 {
            assert!((p1[0][(0, k)] - expected[k]).abs() < 1e-12, "{k}: {}", p1[0][(0, k)]);
        }
    }

    /// The derivative of a loss after one Adam step, with respect to the parameters before it
    /// (through the gradient, as a lookahead), against central differences. One parameter has
    /// a zero gradient (ν = 0): eps_root keeps its second derivative finite.
    #[test]
    fn adam_step_gradient_matches_finite_differences() {
        let adam = Adam::new(0.05);
        let f = tape_fn(move |tape, x| {
            // Inner loss Σ x0² · x1 + Σ sin-like tanh(x0); column 2 of x0 has zero gradient
            // because x1 masks it out.
            let mask = tape.leaf(Array2::from_shape_vec((1, 3), vec![1.0, 1.0, 0.0]).unwrap());
            let inner = (x[0].square() * x[1] * mask).sum() + (x[0].tanh() * mask).sum();
            let grads = tape.grad(inner, &[x[0]]);
            let state = adam.init(&[x[0]]);
            let (new, _) = adam.step(&[x[0]], &grads, &state);
            (new[0].square() * x[1]).sum()
        });
        let inputs = [
            Array2::from_shape_vec((1, 3), vec![0.4, -0.8, 0.3]).unwrap(),
            Array2::from_shape_vec((1, 3), vec![1.3, 0.6, -0.7]).unwrap(),
        ];
        gradcheck(&f, &inputs, 1e-6, 1e-5).unwrap();
    }

    /// Three nested differentiable lookahead steps (Adam with its state carried through) of a
    /// policy MLP θ on an inner objective weighted by a manipulator's φ, then an outer
    /// objective at θ₃; the gradient with respect to φ and θ against central differences.
    #[test]
    fn three_step_nested_lookahead_matches_finite_differences() {
        let spec = MlpSpec::policy(3, &[4], 3, Activation::Tanh);
        let mut params = spec.init::<f64, _>(&mut ChaCha8Rng::seed_from_u64(9));
        // A larger head gain than the policy default, so the outer objective is not flat.
        params.entries[2].1.mapv_inplace(|v| v * 50.0);
        let obs = Array2::from_shape_fn((4, 3), |(i, j)| ((i * 3 + j) as f64 * 0.7).cos());
        let legal: crate::autodiff::Mask =
            Rc::new(Array2::from_shape_fn((4, 3), |(i, j)| i == 3 || j != 2));
        let actions: crate::autodiff::Indices = Rc::from(vec![0usize, 1, 0, 2]);
        let adam = Adam::new(0.05);
        let spec2 = spec.clone();
        let f = tape_fn(move |tape, x| {
            let (theta, phi) = (x[..4].to_vec(), x[4]);
            let obs = tape.leaf(obs.clone());
            let mut theta = theta;
            let mut state = adam.init(&theta);
            for _ in 0..3 {
                let logp = categorical::log_probs(spec2.forward(&theta, obs), Some(&legal));
                let inner = -(categorical::log_prob(logp, &actions) * phi).mean()
                    - categorical::entropy(logp, Some(&legal)).mean().scale(0.1);
                let grads = tape.grad(inner, &theta);
                (theta, state) = adam.step(&theta, &grads, &state);
            }
            let logp = categorical::log_probs(spec2.forward(&theta, obs), Some(&legal));
            (categorical::log_prob(logp, &actions) * phi.tanh()).mean()
        });
        let mut inputs = params.arrays();
        inputs.push(Array2::from_shape_vec((4, 1), vec![0.9, -1.2, 0.4, 2.0]).unwrap());
        gradcheck(&f, &inputs, 1e-6, 1e-5).unwrap();
    }
}
