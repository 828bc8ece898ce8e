//! Finite-difference checks of the engine's gradients (first and second order), in `f64`.
//!
//! Used by the op tests here and by the tests of every stage built on the tape (losses,
//! optimizers, lookahead), so a new differentiable function is one call away from a check.

use ndarray::Array2;

use super::{Tape, Var};

/// A differentiable function of several tensors, recorded on the tape it is given.
pub trait TapeFn: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64> {}
impl<T: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>> TapeFn for T {}

/// Fix a closure's signature to [`TapeFn`]'s (closures do not infer higher-ranked lifetimes
/// from a trait alias on their own).
pub fn tape_fn<C>(c: C) -> C
where
    C: for<'t> Fn(&'t Tape<f64>, &[Var<'t, f64>]) -> Var<'t, f64>,
{
    c
}

/// Where a check failed.
#[derive(Debug, Clone, PartialEq)]
pub struct Mismatch {
    /// Which input.
    pub input: usize,
    /// Flat index of the element within that input.
    pub element: usize,
    /// The engine's derivative.
    pub analytic: f64,
    /// The central finite difference.
    pub numeric: f64,
}

/// `Σ ⟨f(xs), w⟩` with fixed pseudo-random weights `w`, so that a tensor-valued `f` has a
/// scalar to differentiate whose gradient touches every output element differently.
fn weighted_sum<'t>(tape: &'t Tape<f64>, y: Var<'t, f64>) -> Var<'t, f64> {
    if y.shape() == (1, 1) {
        return y;
    }
    let w = Array2::from_shape_fn(y.shape(), |(i, j)| 0.5 + ((i * 31 + j * 17) % 13) as f64 / 13.0);
    (y * tape.leaf(w)).sum()
}

fn evaluate(f: &dyn TapeFn, inputs: &[Array2<f64>]) -> f64 {
    let tape = Tape::new();
    let xs: Vec<_> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let y = f(&tape, &xs);
    weighted_sum(&tape, y).item()
}

/// Compare the engine's gradient of `f` (reduced to a scalar by a fixed weighting when it is
/// not `1 × 1`) with central differences of step `eps`; each element must agree within
/// `tol · (1 + |numeric|)`.
pub fn gradcheck(
    f: &dyn TapeFn,
    inputs: &[Array2<f64>],
    eps: f64,
    tol: f64,
) -> Result<(), Mismatch> {
    let tape = Tape::new();
    let xs: Vec<_> = inputs.iter().map(|x| tape.leaf(x.clone())).collect();
    let y = f(&tape, &xs);
    let y = weighted_sum(&tape, y);
    let grads = tape.grad(y, &xs);
    for (input, grad) in grads.iter().enumerate() {
        let grad = grad.value();
        let mut shifted = inputs.to_vec();
        for element in 0..inputs[input].len() {
            let at = |k: usize| (k / inputs[input].ncols(), k % inputs[input].ncols());
            let x0 = inputs[input][at(element)];
            shifted[input][at(element)] = x0 + eps;
            let up = evaluate(f, &shifted);
            shifted[input][at(element)] = x0 - eps;
            let down = evaluate(f, &shifted);
            shifted[input][at(element)] = x0;
            let numeric = (up - down) / (2.0 * eps);
            let analytic = grad[at(element)];
            let close = (analytic - numeric).abs() <= tol * (1.0 + numeric.abs());
            // NaN on either side fails too.
            if !close {
                return Err(Mismatch { input, element, analytic, numeric });
            }
        }
    }
    Ok(())
}

/// Check second derivatives: [`gradcheck`] of `x ↦ Σ_i ⟨∂f/∂x_i, v_i⟩` for fixed
/// pseudo-random directions `v_i`, where `∂f/∂x_i` comes from the tape (create-graph).
pub fn gradgradcheck(
    f: &dyn TapeFn,
    inputs: &[Array2<f64>],
    eps: f64,
    tol: f64,
) -> Result<(), Mismatch> {
    let directions: Vec<Array2<f64>> = inputs
        .iter()
        .enumerate()
        .map(|(k, x)| {
            Array2::from_shape_fn(x.dim(), |(i, j)| {
                (((i * 7 + j * 3 + k * 5) % 11) as f64 - 5.0) / 5.0
            })
        })
        .collect();
    let second = tape_fn(|tape, xs| {
        let y = f(tape, xs);
        let y = weighted_sum(tape, y);
        let grads = tape.grad(y, xs);
        let mut total = tape.scalar(0.0);
        for (g, v) in grads.iter().zip(&directions) {
            total = total + (*g * tape.leaf(v.clone())).sum();
        }
        total
    });
    gradcheck(&second, inputs, eps, tol)
}
