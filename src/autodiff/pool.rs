//! Recycled tensor buffers: a tape hands its large buffers back here when it is dropped, and
//! the next tape's ops take them again, so a training loop that builds one tape per update
//! stops paying for fresh pages (page faults and kernel zeroing were a quarter of a
//! second-order step's time before this pool).
//!
//! One pool per process and scalar type, shared by all threads: a trainer builds its tapes
//! on whichever rayon worker picks the job up, so per-thread pools stranded buffers on the
//! wrong thread and every update faulted in fresh pages again. Buffers are matched by exact
//! length (the shapes of one update recur in the next). Small buffers are left to the
//! allocator, and the pool holds at most [`MAX_POOLED_BYTES`], so memory stays bounded.

use std::sync::Mutex;

use ndarray::{Array2, ArrayView2, ArrayViewMut2};

use super::Real;

/// Buffers shorter than this many elements are not pooled (the allocator serves them well).
const MIN_POOLED_LEN: usize = 16 * 1024;

/// Upper bound on the bytes the pool keeps for one scalar type (an Overcooked update's tapes
/// hold about this much).
pub const MAX_POOLED_BYTES: usize = 2 << 30;

/// The free buffers of one scalar type.
#[derive(Debug, Default)]
pub struct Pool<F> {
    free: Vec<Vec<F>>,
    bytes: usize,
}

impl<F: Real> Pool<F> {
    fn take(&mut self, len: usize) -> Option<Vec<F>> {
        let k = self.free.iter().rposition(|v| v.len() == len)?;
        let v = self.free.swap_remove(k);
        self.bytes -= v.len() * std::mem::size_of::<F>();
        Some(v)
    }

    fn give(&mut self, v: Vec<F>) {
        let bytes = v.len() * std::mem::size_of::<F>();
        if v.len() >= MIN_POOLED_LEN && self.bytes + bytes <= MAX_POOLED_BYTES {
            self.bytes += bytes;
            self.free.push(v);
        }
    }
}

static POOL_F32: Mutex<Pool<f32>> = Mutex::new(Pool { free: Vec::new(), bytes: 0 });
static POOL_F64: Mutex<Pool<f64>> = Mutex::new(Pool { free: Vec::new(), bytes: 0 });

/// Run `f` on `pool` (a panic elsewhere while holding it leaves a consistent list: every
/// method restores its invariants before returning).
fn with<F, R>(pool: &Mutex<Pool<F>>, f: impl FnOnce(&mut Pool<F>) -> R) -> R {
    let mut guard = pool.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    f(&mut guard)
}

/// Run `f` on the `f32` pool.
pub(super) fn with_f32<R>(f: impl FnOnce(&mut Pool<f32>) -> R) -> R {
    with(&POOL_F32, f)
}

/// Run `f` on the `f64` pool.
pub(super) fn with_f64<R>(f: impl FnOnce(&mut Pool<f64>) -> R) -> R {
    with(&POOL_F64, f)
}

/// An array of `shape` whose contents are arbitrary (old values of a recycled buffer, or
/// zeros): for kernels that overwrite every element.
pub fn uninit<F: Real>(shape: (usize, usize)) -> Array2<F> {
    let len = shape.0 * shape.1;
    let v = if len >= MIN_POOLED_LEN { F::with_pool(|p| p.take(len)) } else { None };
    let v = v.unwrap_or_else(|| vec![F::zero(); len]);
    Array2::from_shape_vec(shape, v).unwrap_or_else(|e| panic!("pool: {e}"))
}

/// `out = a` (same shapes): one copy of memory when both are contiguous.
pub fn copy_into<F: Real>(a: ArrayView2<'_, F>, mut out: ArrayViewMut2<'_, F>) {
    match (a.as_slice(), out.as_slice_mut()) {
        (Some(from), Some(to)) => to.copy_from_slice(from),
        _ => out.assign(&a),
    }
}

/// An array of zeros of `shape`, from a recycled buffer when one fits.
pub fn zeros<F: Real>(shape: (usize, usize)) -> Array2<F> {
    let mut a = uninit(shape);
    a.fill(F::zero());
    a
}

/// Free every buffer the pool holds for `F` (for example after the last update of a run).
pub fn release<F: Real>() {
    F::with_pool(|p| {
        p.free.clear();
        p.bytes = 0;
    });
}

/// Bytes the pool holds for `F`.
pub fn pooled_bytes<F: Real>() -> usize {
    F::with_pool(|p| p.bytes)
}

/// Hand a no-longer-needed array's buffer back for reuse.
pub fn recycle<F: Real>(a: Array2<F>) {
    if a.len() < MIN_POOLED_LEN {
        return;
    }
    let len = a.len();
    let (v, offset) = a.into_raw_vec_and_offset();
    if v.len() == len && offset.unwrap_or(0) == 0 {
        F::with_pool(|p| p.give(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recycled_buffer_is_reused_for_the_same_length() {
        // A length no other test uses: the pool is shared with tests running alongside.
        let a: Array2<f64> = zeros((131, 157));
        let ptr = a.as_ptr();
        recycle(a);
        assert!(pooled_bytes::<f64>() >= 131 * 157 * 8);
        let b: Array2<f64> = uninit((157, 131));
        assert_eq!(b.as_ptr(), ptr);
        let c: Array2<f64> = zeros((157, 131));
        assert_ne!(c.as_ptr(), ptr);
        assert!(c.iter().all(|&v| v == 0.0));
        // Another thread takes what this one gave back.
        recycle(b);
        let d = std::thread::spawn(|| uninit::<f64>((131, 157)).as_ptr() as usize).join();
        assert_eq!(d.ok(), Some(ptr as usize));
    }
}
