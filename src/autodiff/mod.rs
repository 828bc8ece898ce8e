//! Reverse-mode automatic differentiation with higher-order gradients, on 2-D ndarray tensors.
//!
//! RPG's manipulators differentiate through their base agents' learning steps, so gradients
//! must themselves be differentiable. This engine records every op on a [`Tape`] with its
//! value computed eagerly; [`Tape::grad`] sweeps the tape backwards (iteratively, in node-id
//! order, which is already topological) and writes each vector-Jacobian product with the same
//! ops, so the gradients it returns are [`Var`]s on the tape that can be differentiated again.
//!
//! # Model
//! - Every tensor is an `Array2<F>` (`F` = `f32` for training, `f64` for checks, see [`Real`]).
//!   A scalar is `1 × 1`, a row vector `1 × n`; a batch is `rows × features`, a time-major
//!   rollout quantity is `T × B` (row `t·B + b` of a flat `T·B × 1` column reshaped).
//! - [`Var`] is a copyable handle `(&Tape, id)`. Leaves come from [`Tape::leaf`]; there is no
//!   "requires grad" flag: `grad(y, xs)` differentiates with respect to whichever nodes you
//!   name and prunes the sweep to the nodes between them and `y`. [`Var::detach`] makes a new
//!   leaf with the same value (stop-gradient).
//! - Shape errors are bugs in the calling code and panic with the op's name, as ndarray does.
//!
//! # Ops
//! `+ - * /` and unary `-` (broadcasting: each dimension equal or 1), [`Var::scale`],
//! [`Var::add_scalar`], [`Var::matmul`] / [`Var::matmul_t`] (transposed operands without
//! copies), [`Var::dense`] (fused `act(x·W + b)`, activation in place) and [`Var::linear`],
//! [`Var::t`], [`Var::reshape`],
//! [`Var::broadcast_to`], [`Var::sum`], [`Var::sum_axis`], [`Var::sum_to`], [`Var::mean`],
//! [`Var::mean_axis`], [`Var::exp`], [`Var::ln`], [`Var::tanh`], [`Var::relu`],
//! [`Var::sigmoid`], [`Var::sqrt`], [`Var::square`], [`Var::powf`], [`Var::keep`] and
//! [`Tape::select`] (where/select with a boolean [`Mask`]), [`Tape::concat`], [`Var::slice`],
//! [`Var::pad`], [`Var::gather`] (one index per row: the taken action) and [`Var::scatter`],
//! [`Tape::sparse_dense`], [`Tape::sparse_matmul`] and [`Tape::sparse_t_matmul`] (a dense layer
//! and its products on constant [`sparse::SparseRows`] inputs, costing their non-zeros),
//! [`Var::log_softmax`] (stable, with a legal-action mask), [`Var::scan`] (the discounted
//! time scan with resets, Loaded DiCE's `W_t = λ·W_{t−1} + s_t`) and [`Var::magic_box`]
//! (DiCE's `exp(x − stopgrad(x))`). Fused VJP kernels ([`Var::tanh_grad`] and its adjoint [`Var::triple`],
//! [`Var::relu_grad`], [`Var::log_softmax_grad`]) keep backward passes cheap and are
//! themselves differentiable.
//!
//! # Example: a second-order gradient
//! One differentiable SGD step of `θ` on an inner loss that depends on `φ`, then the
//! gradient of an outer loss at the new `θ'` with respect to `φ` — the shape of an RPG
//! manipulator update:
//! ```
//! use ndarray::array;
//! use rpgc::autodiff::Tape;
//!
//! let tape = Tape::<f64>::new();
//! let theta = tape.leaf(array![[1.0, -2.0]]);
//! let phi = tape.leaf(array![[0.5, 3.0]]);
//! // Inner loss L(θ, φ) = Σ (θ − φ)²; its gradient is on the tape.
//! let inner = (theta - phi).square().sum();
//! let g = tape.grad(inner, &[theta])[0];
//! let lr = 0.25;
//! let theta2 = theta - g.scale(lr); // θ' = θ − lr·2(θ − φ) = 0.5·θ + 0.5·φ
//! // Outer loss at θ': Σ θ'², so dOuter/dφ = 2θ' · ∂θ'/∂φ = 2θ' · 0.5 = θ'.
//! let outer = theta2.square().sum();
//! let dphi = tape.grad(outer, &[phi])[0];
//! assert_eq!(*dphi.value(), array![[0.75, 0.5]]);
//! // And the gradient is differentiable again: d²Outer/dφ² = 0.5 on the diagonal.
//! let h = tape.grad(dphi.sum(), &[phi])[0];
//! assert_eq!(*h.value(), array![[0.5, 0.5]]);
//! ```
//!
//! # Checking new code
//! [`check::gradcheck`] and [`check::gradgradcheck`] compare any taped `f64` function with
//! central differences; every op here is tested with them on random shapes (proptest).
//!
//! # Performance notes
//! The tape-free kernels in [`kernels`] are the same code the ops run, so rollout forward
//! passes ([`crate::nn::MlpSpec::forward_plain`]) match taped ones bit for bit. `f32` tanh is a
//! vectorizable rational approximation (within 4 ulp; see [`Real::tanh_kernel`]). Large
//! buffers go back to a process-wide [`pool`] when a tape is dropped and are reused by the next
//! tape, so build one tape per update and drop it; [`pool::release`] frees the pool. The
//! sweep is single-threaded; matrix products use matrixmultiply's threads.

pub mod check;
pub mod flops;
pub mod kernels;
pub mod pool;
mod real;
pub mod sparse;
mod tape;
pub mod thin;

pub use real::Real;
pub use tape::{Indices, Mask, Tape, Var};

#[cfg(test)]
mod tests;
