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

    /// `tanh` as every op and kernel computes it: for `f32` a branch-free rational
    /// approximation that vectorizes (within a few ulp of the true value; libm's `tanhf`
    /// costs more than the matrix products of a 64-wide MLP), for `f64` the standard library's.
    fn tanh_kernel(self) -> Self;

    /// The bits of `|self|` (zero exactly for `±0`): an integer OR over a run of these tests
    /// a whole run for non-zeros in a few vector instructions.
    fn magnitude_bits(self) -> u64;

    /// Bit `j` set where `run[j]` is non-zero (`±0` clear, a NaN set: the test `v != 0`),
    /// for picking the non-zeros of a sparse row without a branch per entry.
    #[inline(always)]
    fn nonzero_mask(run: &[Self; 16]) -> u32 {
        let mut bits = 0u32;
        for (j, &v) in run.iter().enumerate() {
            bits |= u32::from(v.magnitude_bits() != 0) << j;
        }
        bits
    }

    /// Run `f` on the buffer pool for this scalar type.
    fn with_pool<R>(f: impl FnOnce(&mut super::pool::Pool<Self>) -> R) -> R;
}

impl Real for f32 {
    const MASKED_LOG_PROB: Self = -1e30;
    fn of(x: f64) -> Self {
        x as f32
    }
    fn to_f64_lossless(self) -> f64 {
        f64::from(self)
    }
    #[inline(always)]
    fn tanh_kernel(self) -> Self {
        tanh_f32(self)
    }
    #[inline(always)]
    fn magnitude_bits(self) -> u64 {
        u64::from(self.to_bits() & 0x7fff_ffff)
    }
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn nonzero_mask(run: &[Self; 16]) -> u32 {
        use std::arch::x86_64::{_mm_cmpneq_ps, _mm_loadu_ps, _mm_movemask_ps, _mm_setzero_ps};
        let mut bits = 0u32;
        for (q, four) in run.chunks_exact(4).enumerate() {
            // SAFETY: SSE is part of x86_64; the load reads the four values of `four`.
            // `cmpneq` is the unordered compare: true for a NaN, false for ±0, as `v != 0`.
            let m = unsafe {
                _mm_movemask_ps(_mm_cmpneq_ps(_mm_loadu_ps(four.as_ptr()), _mm_setzero_ps()))
            };
            bits |= (m as u32) << (4 * q);
        }
        bits
    }
    fn with_pool<R>(f: impl FnOnce(&mut super::pool::Pool<Self>) -> R) -> R {
        super::pool::with_f32(f)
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
    fn tanh_kernel(self) -> Self {
        self.tanh()
    }
    #[inline(always)]
    fn magnitude_bits(self) -> u64 {
        self.to_bits() & 0x7fff_ffff_ffff_ffff
    }
    fn with_pool<R>(f: impl FnOnce(&mut super::pool::Pool<Self>) -> R) -> R {
        super::pool::with_f64(f)
    }
}

/// `tanh` for `f32`: the odd/even rational minimax approximation (degree 13 over 6) used by
/// Eigen's `generic_fast_tanh_float`, clamped to ±7.9988 (beyond it `tanh` is within an ulp of ±1 in `f32`), and
/// the identity below 4e-4 where `tanh x = x` to `f32` precision. Plain multiply-adds (not
/// `mul_add`, which without the `fma` target feature is a slow library call).
#[inline(always)]
fn tanh_f32(a: f32) -> f32 {
    const CLAMP: f32 = 7.998_811_7;
    let x = a.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = -2.760_768_5e-16_f32;
    p = p * x2 + 2.000_188e-13;
    p = p * x2 + -8.604_672e-11;
    p = p * x2 + 5.122_297e-8;
    p = p * x2 + 1.485_722_4e-5;
    p = p * x2 + 6.372_619_3e-4;
    p = p * x2 + 4.893_524_6e-3;
    let p = x * p;
    let mut q = 1.198_258_4e-6_f32;
    q = q * x2 + 1.185_347e-4;
    q = q * x2 + 2.268_434_6e-3;
    q = q * x2 + 4.893_525e-3;
    if a.abs() < 4e-4 {
        a
    } else {
        p / q
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f32_tanh_is_within_a_few_ulp_everywhere() {
        let mut worst = 0.0f64;
        let mut x = -12.0f32;
        while x < 12.0 {
            let exact = f64::from(x).tanh();
            let got = f64::from(tanh_f32(x));
            // Error in units of f32 epsilon relative to |tanh x| (absolute near 0 is tighter).
            let err = (got - exact).abs() / (exact.abs().max(1e-30) * f64::from(f32::EPSILON));
            worst = worst.max(err);
            x += 1.3e-4;
        }
        assert!(worst < 4.0, "worst error {worst} ulp");
        assert_eq!(tanh_f32(0.0), 0.0);
        assert!((1.0 - tanh_f32(100.0)).abs() <= f32::EPSILON);
        assert!((1.0 + tanh_f32(-100.0)).abs() <= f32::EPSILON);
        assert_eq!(tanh_f32(-3.0), -tanh_f32(3.0));
    }
}
