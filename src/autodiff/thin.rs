//! An `f32` matrix product for the thin shapes of a 64-wide MLP (`N × 64 · 64 × 64`, the
//! weight gradient `64 × N · N × 64`, a head's `N × 5 · 5 × 64`) that gives exactly the bits
//! of matrixmultiply's AVX2/FMA `sgemm`, without its packing of the tall operand.
//!
//! matrixmultiply (behind ndarray's `general_mat_mul`) packs both operands into panels before
//! its 8 × 8 kernel. When one side is 64 wide the packing costs a good part of the product,
//! and an `N × 5` operand fills an 8-wide kernel to 5/8. Here the small operand is read in
//! place (or copied once when it is strided) and the tall one is read where it lies.
//!
//! Bit-identity, and why it holds: on a CPU with AVX2 and FMA, matrixmultiply computes each
//! output element over `k` in blocks of `KC` = 256 (its `S_KC`); within a block the partial
//! sum starts at `+0` and takes one fused multiply-add per `k` in order; the first block's
//! sum is stored (β = 0) or added to `C` (β = 1), the later blocks' sums are added to `C`.
//! This kernel does the same per element, in the same order, so the results are equal bit
//! for bit whatever the tile shapes, the vector width or the thread split (each element is
//! computed by one thread). A partial sum started at `+0` is never `-0`, so storing it
//! directly equals matrixmultiply's `1·ab + 0`. The tests compare against `general_mat_mul`
//! on many shapes and layouts.

use ndarray::{linalg::general_mat_mul, ArrayView2, ArrayViewMut2};
use rayon::prelude::*;

/// matrixmultiply's `k` block for `f32` (`archparam::S_KC`): where partial sums restart.
const KC: usize = 256;

/// The vector instructions a tile runs with, and its shape: `mr` rows by `nr` columns
/// (two vectors), so that the accumulators and two loads of `b` fill the registers.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Isa {
    /// 16 registers of 8 lanes: 6 × 16 tiles.
    Avx2,
    /// 32 registers of 16 lanes: 8 × 32 tiles.
    Avx512,
}

impl Isa {
    fn mr(self) -> usize {
        match self {
            Isa::Avx2 => 6,
            Isa::Avx512 => 8,
        }
    }

    fn nr(self) -> usize {
        match self {
            Isa::Avx2 => 16,
            Isa::Avx512 => 32,
        }
    }
}

/// The largest small operand (entries, after padding its width to the tile's) that is copied
/// into a contiguous panel; a larger strided one goes to matrixmultiply.
const MAX_PACK: usize = 1 << 17;

/// Products below this many multiply-adds run on the calling thread.
const PARALLEL_WORK: usize = 1 << 21;

/// The widest tile this CPU runs, or `None` without AVX2 and FMA (matrixmultiply's kernel
/// there is not the fused one whose sums this kernel reproduces). matrixmultiply is built
/// without its `avx512` feature, so it runs AVX2/FMA even where AVX-512 is present; the
/// wider tile here gives the same sums.
fn best_isa() -> Option<Isa> {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        match (has!("avx2") && has!("fma"), has!("avx512f")) {
            (true, true) => Some(Isa::Avx512),
            (true, false) => Some(Isa::Avx2),
            _ => None,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        None
    }
}

/// One side of the product as a pointer and element strides.
#[derive(Clone, Copy)]
struct Mat {
    ptr: *const f32,
    rs: isize,
    cs: isize,
}

// SAFETY: a `Mat` only ever points into arrays borrowed for the whole product, read-only.
unsafe impl Send for Mat {}
unsafe impl Sync for Mat {}

/// The output: a pointer and element strides (every element written by one thread).
#[derive(Clone, Copy)]
struct Out {
    ptr: *mut f32,
    rs: isize,
    cs: isize,
}

// SAFETY: threads write disjoint row ranges of the output, which is borrowed mutably for the
// whole product.
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

/// `c = a·b` (or `c += a·b` with `accumulate`), with matrixmultiply's bits. Returns `false`,
/// touching nothing, when the shapes are not thin or the CPU lacks AVX2/FMA: the caller then
/// runs `general_mat_mul`.
pub fn gemm(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    accumulate: bool,
    c: &mut ArrayViewMut2<f32>,
) -> bool {
    #[cfg(test)]
    if OFF.with(std::cell::Cell::get) {
        return false;
    }
    match best_isa() {
        Some(isa) => gemm_with(isa, a, b, accumulate, c),
        None => false,
    }
}

#[cfg(test)]
thread_local! {
    /// Tests switch the kernel off on their thread to compare with matrixmultiply's path.
    static OFF: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run `f` with this thread's products on `general_mat_mul` (the path before this kernel).
#[cfg(test)]
pub(crate) fn without<R>(f: impl FnOnce() -> R) -> R {
    OFF.with(|off| off.set(true));
    let out = f();
    OFF.with(|off| off.set(false));
    out
}

/// [`gemm`] with the given tile.
fn gemm_with(
    isa: Isa,
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    accumulate: bool,
    c: &mut ArrayViewMut2<f32>,
) -> bool {
    let ((m, k), (k2, n)) = (a.dim(), b.dim());
    assert_eq!(
        (k, (m, n)),
        (k2, c.dim()),
        "thin gemm: shapes {:?} · {:?} → {:?}",
        a.dim(),
        b.dim(),
        c.dim()
    );
    if m == 0 || n == 0 || k == 0 || m.min(n).min(k) > 64 {
        return false;
    }
    let nr = isa.nr();
    let (sa, sb) = (a.strides(), b.strides());
    let (sc0, sc1) = (c.strides()[0], c.strides()[1]);
    let am = Mat { ptr: a.as_ptr(), rs: sa[0], cs: sa[1] };
    let bm = Mat { ptr: b.as_ptr(), rs: sb[0], cs: sb[1] };
    let out = Out { ptr: c.as_mut_ptr(), rs: sc0, cs: sc1 };
    // The vectors run along the output's columns; computing cᵀ = bᵀ·aᵀ instead changes no
    // element's sum (each product is commutative), so take the side that reads in place.
    let unit_b = sb[1] == 1 && n % nr == 0;
    let unit_a = sa[0] == 1 && m % nr == 0;
    let swap = !unit_b && unit_a;
    let (rows, cols, left, right, out) = if swap {
        let left = Mat { ptr: bm.ptr, rs: bm.cs, cs: bm.rs };
        let right = Mat { ptr: am.ptr, rs: am.cs, cs: am.rs };
        (n, m, left, right, Out { ptr: out.ptr, rs: out.cs, cs: out.rs })
    } else {
        (m, n, am, bm, out)
    };
    // SAFETY: the pointers and strides describe the borrowed views, whose shapes were checked.
    unsafe { run(isa, rows, k, cols, left, right, accumulate, out) }
}

/// The product with its right operand read in place (unit column stride, width a multiple
/// of the tile's) or copied into a padded panel.
///
/// # Safety
/// `a` is `m × k`, `b` is `k × n`, `c` is `m × n`, all valid for their strides.
#[allow(clippy::too_many_arguments)]
unsafe fn run(
    isa: Isa,
    m: usize,
    k: usize,
    n: usize,
    a: Mat,
    b: Mat,
    accumulate: bool,
    c: Out,
) -> bool {
    let (mr, nr) = (isa.mr(), isa.nr());
    let width = n.div_ceil(nr) * nr;
    let panel: Option<Vec<f32>> = if b.cs == 1 && n == width {
        None
    } else if k * width <= MAX_PACK {
        let mut p = vec![0.0f32; k * width];
        for kk in 0..k {
            for j in 0..n {
                p[kk * width + j] = *b.ptr.offset(kk as isize * b.rs + j as isize * b.cs);
            }
        }
        Some(p)
    } else {
        return false;
    };
    let b = match &panel {
        Some(p) => Mat { ptr: p.as_ptr(), rs: width as isize, cs: 1 },
        None => b,
    };
    let tiles = m.div_ceil(mr);
    let work = m * n * k;
    // A long `k` streams `b` once per task: then one task per thread; a short one (a tall
    // `a`) splits finer for balance.
    let split = if k > KC { 1 } else { 4 };
    let tasks =
        if work < PARALLEL_WORK { 1 } else { (rayon::current_num_threads() * split).min(tiles) };
    let per_task = tiles.div_ceil(tasks);
    let block = |t: usize| {
        let (r0, r1) = ((t * per_task * mr).min(m), ((t + 1) * per_task * mr).min(m));
        // SAFETY: rows r0..r1 of `c` belong to this task alone; the rest as for `run`.
        unsafe { rows_range(isa, r0..r1, k, n, a, b, accumulate, c) }
    };
    if tasks == 1 {
        block(0);
    } else {
        (0..tasks).into_par_iter().for_each(block);
    }
    true
}

/// Output rows `rows`, every `k` block (in order) and every column tile.
///
/// # Safety
/// As for [`run`], with `b` of unit column stride and `n` columns readable up to a multiple
/// of the tile's width.
#[allow(clippy::too_many_arguments)]
unsafe fn rows_range(
    isa: Isa,
    rows: std::ops::Range<usize>,
    k: usize,
    n: usize,
    a: Mat,
    b: Mat,
    accumulate: bool,
    c: Out,
) {
    for k0 in (0..k).step_by(KC) {
        let kc = KC.min(k - k0);
        let add = accumulate || k0 > 0;
        let mut i = rows.start;
        while i < rows.end {
            let mr = isa.mr().min(rows.end - i);
            for j in (0..n).step_by(isa.nr()) {
                let ap = a.ptr.offset(i as isize * a.rs + k0 as isize * a.cs);
                let bp = b.ptr.offset(k0 as isize * b.rs + j as isize);
                let cp = c.ptr.offset(i as isize * c.rs + j as isize * c.cs);
                let tile = Tile { kc, a: Mat { ptr: ap, ..a }, b: Mat { ptr: bp, ..b }, mr };
                tile.run(isa, isa.nr().min(n - j), add, Out { ptr: cp, ..c });
            }
            i += mr;
        }
    }
}

/// One register tile: `mr` rows (at most the tile's) by the tile's columns over one `k` block.
struct Tile {
    kc: usize,
    a: Mat,
    b: Mat,
    mr: usize,
}

impl Tile {
    /// Compute the tile and store its `cols` valid columns (`add`: into `c`).
    ///
    /// # Safety
    /// As for [`rows_range`].
    #[inline(always)]
    unsafe fn run(&self, isa: Isa, cols: usize, add: bool, c: Out) {
        #[cfg(target_arch = "x86_64")]
        match (isa, self.mr) {
            (Isa::Avx2, 6) => avx2::tile::<6>(self, cols, add, c),
            (Isa::Avx2, 5) => avx2::tile::<5>(self, cols, add, c),
            (Isa::Avx2, 4) => avx2::tile::<4>(self, cols, add, c),
            (Isa::Avx2, 3) => avx2::tile::<3>(self, cols, add, c),
            (Isa::Avx2, 2) => avx2::tile::<2>(self, cols, add, c),
            (Isa::Avx2, _) => avx2::tile::<1>(self, cols, add, c),
            (Isa::Avx512, 8) => avx512::tile::<8>(self, cols, add, c),
            (Isa::Avx512, 7) => avx512::tile::<7>(self, cols, add, c),
            (Isa::Avx512, 6) => avx512::tile::<6>(self, cols, add, c),
            (Isa::Avx512, 5) => avx512::tile::<5>(self, cols, add, c),
            (Isa::Avx512, 4) => avx512::tile::<4>(self, cols, add, c),
            (Isa::Avx512, 3) => avx512::tile::<3>(self, cols, add, c),
            (Isa::Avx512, 2) => avx512::tile::<2>(self, cols, add, c),
            (Isa::Avx512, _) => avx512::tile::<1>(self, cols, add, c),
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = (isa, cols, add, c);
            unreachable!("thin gemm runs on x86_64 only (`best_isa`)")
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use std::arch::x86_64::*;

    use super::{Out, Tile};

    /// Columns of the tile: two 8-lane vectors.
    const NR: usize = 16;

    /// The `R × 16` tile: `R` rows of `a` broadcast against two 8-lane vectors of `b` per `k`.
    ///
    /// # Safety
    /// AVX2 and FMA are available; the pointers are valid as for [`super::rows_range`].
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn tile<const R: usize>(t: &Tile, cols: usize, add: bool, c: Out) {
        let mut acc = [[_mm256_setzero_ps(); 2]; R];
        let (a, b) = (t.a, t.b);
        for p in 0..t.kc as isize {
            let bp = b.ptr.offset(p * b.rs);
            let (b0, b1) = (_mm256_loadu_ps(bp), _mm256_loadu_ps(bp.add(8)));
            let ap = a.ptr.offset(p * a.cs);
            for (r, acc) in acc.iter_mut().enumerate() {
                let av = _mm256_set1_ps(*ap.offset(r as isize * a.rs));
                acc[0] = _mm256_fmadd_ps(av, b0, acc[0]);
                acc[1] = _mm256_fmadd_ps(av, b1, acc[1]);
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let cp = c.ptr.offset(r as isize * c.rs);
            if c.cs == 1 && cols == NR {
                let (mut v0, mut v1) = (acc[0], acc[1]);
                if add {
                    v0 = _mm256_add_ps(_mm256_loadu_ps(cp), v0);
                    v1 = _mm256_add_ps(_mm256_loadu_ps(cp.add(8)), v1);
                }
                _mm256_storeu_ps(cp, v0);
                _mm256_storeu_ps(cp.add(8), v1);
            } else {
                let mut lanes = [0.0f32; NR];
                _mm256_storeu_ps(lanes.as_mut_ptr(), acc[0]);
                _mm256_storeu_ps(lanes.as_mut_ptr().add(8), acc[1]);
                for (j, &v) in lanes.iter().enumerate().take(cols) {
                    let e = cp.offset(j as isize * c.cs);
                    *e = if add { *e + v } else { v };
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use std::arch::x86_64::*;

    use super::{Out, Tile};

    /// Columns of the tile: two 16-lane vectors.
    const NR: usize = 32;

    /// The `R × 32` tile: the AVX2 tile's loop with 16-lane vectors (the same fused
    /// multiply-adds per element, in the same order).
    ///
    /// # Safety
    /// AVX-512 F is available; the pointers are valid as for [`super::rows_range`].
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn tile<const R: usize>(t: &Tile, cols: usize, add: bool, c: Out) {
        let mut acc = [[_mm512_setzero_ps(); 2]; R];
        let (a, b) = (t.a, t.b);
        for p in 0..t.kc as isize {
            let bp = b.ptr.offset(p * b.rs);
            let (b0, b1) = (_mm512_loadu_ps(bp), _mm512_loadu_ps(bp.add(16)));
            let ap = a.ptr.offset(p * a.cs);
            for (r, acc) in acc.iter_mut().enumerate() {
                let av = _mm512_set1_ps(*ap.offset(r as isize * a.rs));
                acc[0] = _mm512_fmadd_ps(av, b0, acc[0]);
                acc[1] = _mm512_fmadd_ps(av, b1, acc[1]);
            }
        }
        for (r, acc) in acc.iter().enumerate() {
            let cp = c.ptr.offset(r as isize * c.rs);
            if c.cs == 1 && cols == NR {
                let (mut v0, mut v1) = (acc[0], acc[1]);
                if add {
                    v0 = _mm512_add_ps(_mm512_loadu_ps(cp), v0);
                    v1 = _mm512_add_ps(_mm512_loadu_ps(cp.add(16)), v1);
                }
                _mm512_storeu_ps(cp, v0);
                _mm512_storeu_ps(cp.add(16), v1);
            } else {
                let mut lanes = [0.0f32; NR];
                _mm512_storeu_ps(lanes.as_mut_ptr(), acc[0]);
                _mm512_storeu_ps(lanes.as_mut_ptr().add(16), acc[1]);
                for (j, &v) in lanes.iter().enumerate().take(cols) {
                    let e = cp.offset(j as isize * c.cs);
                    *e = if add { *e + v } else { v };
                }
            }
        }
    }
}

/// `c = a·b` (or `c += a·b`) by this kernel when it applies, by `general_mat_mul` otherwise.
pub fn gemm_or_general(
    a: ArrayView2<f32>,
    b: ArrayView2<f32>,
    accumulate: bool,
    c: &mut ArrayViewMut2<f32>,
) {
    if !gemm(a, b, accumulate, c) {
        let beta = if accumulate { 1.0 } else { 0.0 };
        general_mat_mul(1.0, &a, &b, beta, c);
    }
}

#[cfg(test)]
mod tests {
    use ndarray::{Array2, ShapeBuilder};

    use super::*;

    fn fill(r: usize, c: usize, seed: u32) -> Array2<f32> {
        Array2::from_shape_fn((r, c), |(i, j)| {
            let x = (i as u32).wrapping_mul(2654435761) ^ (j as u32).wrapping_mul(40503) ^ seed;
            ((x % 2001) as f32 - 1000.0) * 1.37e-3
        })
    }

    /// The tiles this CPU can run.
    fn isas() -> Vec<Isa> {
        match best_isa() {
            Some(Isa::Avx512) => vec![Isa::Avx2, Isa::Avx512],
            Some(Isa::Avx2) => vec![Isa::Avx2],
            None => Vec::new(),
        }
    }

    fn bits(a: &Array2<f32>) -> Vec<u32> {
        a.iter().map(|v| v.to_bits()).collect()
    }

    /// Every thin shape of a 64-wide MLP's forward and backward passes, in every operand
    /// layout the tape uses (transposed views), with and without accumulation, more than one
    /// `k` block and partial tiles: the same bits as `general_mat_mul`.
    #[test]
    fn thin_products_equal_matrixmultiply_bit_for_bit() {
        let shapes = [
            (2048, 64, 64),
            (777, 64, 5),
            (777, 5, 64),
            (64, 3000, 64),
            (64, 3000, 5),
            (5, 3000, 64),
            (1, 64, 64),
            (1, 2, 64),
            (1, 64, 3),
            (130, 40, 33),
            (13, 600, 7),
            (40000, 64, 64),
            (64, 40000, 64),
            (64, 700, 32),
            (29, 700, 48),
            (30, 600, 40),
        ];
        for (s, &(m, k, n)) in shapes.iter().enumerate() {
            for (ta, tb, acc) in (0..8).map(|f| (f & 1 == 1, f & 2 == 2, f & 4 == 4)) {
                let a = if ta { fill(k, m, s as u32) } else { fill(m, k, s as u32) };
                let b = if tb { fill(n, k, 7 + s as u32) } else { fill(k, n, 7 + s as u32) };
                let (av, bv) = (
                    if ta { a.view().reversed_axes() } else { a.view() },
                    if tb { b.view().reversed_axes() } else { b.view() },
                );
                let start = fill(m, n, 99);
                let mut want = start.clone();
                let beta = if acc { 1.0 } else { 0.0 };
                general_mat_mul(1.0, &av, &bv, beta, &mut want);
                for isa in isas() {
                    let mut got = start.clone();
                    if !gemm_with(isa, av, bv, acc, &mut got.view_mut()) {
                        // Only a long strided right operand is left to matrixmultiply.
                        assert!(k > 2048, "{m}×{k}·{k}×{n} fell back");
                        continue;
                    }
                    let case = format!("{isa:?} {m}×{k}·{k}×{n} ta {ta} tb {tb} acc {acc}");
                    assert_eq!(bits(&got), bits(&want), "{case}");
                }
            }
        }
    }

    /// Each element is the sum this module's docs state, written out as a plain loop: per
    /// `k` block a fused multiply-add chain from `+0`, stored or added to `c` in block order
    /// (several blocks, the last one partial, partial row and column tiles).
    #[test]
    fn products_give_the_documented_sums() {
        let cases = [(64, 1000, 64, false), (64, 1000, 5, true), (29, 700, 48, true)];
        for (m, k, n, acc) in cases {
            let (x, g) = (fill(k, m, 5), fill(k, n, 6));
            let start = fill(m, n, 7);
            let mut want = start.clone();
            for ((i, j), c) in want.indexed_iter_mut() {
                for k0 in (0..k).step_by(KC) {
                    let part =
                        (k0..k.min(k0 + KC)).fold(0.0f32, |s, p| x[(p, i)].mul_add(g[(p, j)], s));
                    *c = if k0 == 0 && !acc { part } else { *c + part };
                }
            }
            for isa in isas() {
                let mut got = start.clone();
                assert!(gemm_with(isa, x.t(), g.view(), acc, &mut got.view_mut()));
                assert_eq!(bits(&got), bits(&want), "{isa:?} {m}×{k}·{k}×{n} acc {acc}");
            }
        }
    }

    /// The products of a 64-wide MLP's forward and backward passes all take this kernel:
    /// `x·W`, `h·w_head`, `gz·Wᵀ`, `g_head·w_headᵀ`, `xᵀ·gz`, `hᵀ·g_head`, one row.
    #[test]
    fn a_networks_products_take_the_kernel() {
        let cases = [
            (2048, 64, 64, false, false),
            (777, 64, 5, false, false),
            (2048, 64, 64, false, true),
            (777, 5, 64, false, true),
            (64, 3000, 64, true, false),
            (64, 3000, 5, true, false),
            (1, 64, 64, false, false),
        ];
        for isa in isas() {
            for &(m, k, n, ta, tb) in &cases {
                let a = if ta { fill(k, m, 1) } else { fill(m, k, 1) };
                let b = if tb { fill(n, k, 2) } else { fill(k, n, 2) };
                let av = if ta { a.view().reversed_axes() } else { a.view() };
                let bv = if tb { b.view().reversed_axes() } else { b.view() };
                let mut c = Array2::zeros((m, n));
                assert!(gemm_with(isa, av, bv, false, &mut c.view_mut()), "{isa:?} {m}×{k}×{n}");
            }
        }
    }

    /// A column-major output and one that is too wide to count as thin.
    #[test]
    fn other_layouts_still_compute_the_product() {
        let (a, b) = (fill(300, 64, 1), fill(64, 64, 2));
        let mut want = Array2::zeros((300, 64));
        general_mat_mul(1.0, &a.view(), &b.view(), 0.0, &mut want);
        let mut f = Array2::zeros((300, 64).f());
        gemm_or_general(a.view(), b.view(), false, &mut f.view_mut());
        assert_eq!(bits(&f.as_standard_layout().to_owned()), bits(&want));
        let (a, b) = (fill(100, 100, 3), fill(100, 100, 4));
        assert!(!gemm(a.view(), b.view(), false, &mut Array2::zeros((100, 100)).view_mut()));
    }
}
