//! The scalar types the engine computes in: `f32` for training, `f64` for gradient checks.

use std::fmt::{Debug, Display};
use std::iter::Sum;
use std::ops::{AddAssign, MulAssign, SubAssign};

/// A floating-point scalar the tape, the kernels and the networks are generic over.
///
/// Implemented for `f32` (training) and `f64` (finite-difference checks). The bounds are what
/// ndarray's matrix product and elementwise arithmetic need, plus `num_traits::Float` for the
/// transcendental functions.
pub trait Real:
    num_traits::Float
    + ndarray::LinalgScalar
    + ndarray::ScalarOperand
    + Debug
    + Display
    + Default
    + Sum
    + AddAssign
    + SubAssign
    + MulAssign
    + Send
    + Sync
    + 'static
{
    /// The log-probability written for an illegal (masked) action: finite, so that
    /// `p · log p = 0 · MASKED_LOG_PROB = 0` and no NaN appears, and so far below any real
    /// log-probability that `exp` of it is exactly zero.
    const MASKED_LOG_PROB: Self;

    /// Convert from `f64` (rounding to nearest for `f32`).
    fn of(x: f64) -> Self;

    /// Convert to `f64` (exact).
    fn to_f64_lossless(self) -> f64;
}

impl Real for f32 {
    const MASKED_LOG_PROB: Self = -1e30;
    fn of(x: f64) -> Self {
        x as f32
    }
    fn to_f64_lossless(self) -> f64 {
        f64::from(self)
    }
}

impl Real for f64 {
    const MASKED_LOG_PROB: Self = -1e30;
    fn of(x: f64) -> Self {
        x
    }
    fn to_f64_lossless(self) -> f64 {
        self
    }
}
