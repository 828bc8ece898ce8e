//! Sparse input rows (compressed sparse rows) and the products of a dense layer on them.
//!
//! An Overcooked observation is 26 binary or small-integer planes over the grid: about one
//! input in twenty is non-zero. A first dense layer on such rows costs `nnz × out`
//! multiply-adds instead of `rows × in × out`, in the rollout forward pass, in the taped
//! forward pass and in the weight gradient `Xᵀ·δ`. The input of the first layer is data, so
//! these rows are constants on the tape.
//!
//! Every kernel here computes each output row (or each partial sum of [`t_matmul`]) in an
//! order fixed by the data alone, not by the thread count or the batch it sits in: the tape
//! and the tape-free rollout pass give bit-identical numbers, run after run.

use std::sync::atomic::{AtomicUsize, Ordering};

use ndarray::{Array2, ArrayView2, ArrayViewMut2};
use rayon::prelude::*;

use super::kernels::Activation;
use super::{pool, Real};

/// Rows at most this dense (non-zeros over entries) take the sparse kernels: the dense
/// matrix product runs several times more multiply-adds per second than the sparse one.
pub const MAX_SPARSE_DENSITY: f64 = 0.125;

/// Rows per task of the parallel kernels (a fixed split, so sums do not depend on threads).
const ROWS_PER_TASK: usize = 2048;

/// Rows per task when a large dense batch is read into sparse rows.
const SCAN_ROWS: usize = 8192;

/// A `rows × cols` matrix stored by rows: the non-zero entries of row `i` are
/// `col[start[i]..start[i + 1]]` (increasing) with values `val[..]` at the same positions.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseRows<F> {
    rows: usize,
    cols: usize,
    start: Vec<usize>,
    col: Vec<u32>,
    val: Vec<F>,
}

impl<F> SparseRows<F> {
    /// An empty `0 × cols` matrix, to be filled by [`SparseRows::push_row`].
    pub fn new(cols: usize) -> Self {
        SparseRows { rows: 0, cols, start: vec![0], col: Vec::new(), val: Vec::new() }
    }
}

impl<F> Default for SparseRows<F> {
    /// A `0 × 0` matrix.
    fn default() -> Self {
        SparseRows::new(0)
    }
}

impl<F: Real> SparseRows<F> {
    /// Drop every row (keeping the buffers) and set the column count.
    pub fn clear(&mut self, cols: usize) {
        self.rows = 0;
        self.cols = cols;
        self.start.clear();
        self.start.push(0);
        self.col.clear();
        self.val.clear();
    }

    /// Append one row given densely (its zeros are skipped).
    pub fn push_row(&mut self, row: &[F]) {
        assert_eq!(
            row.len(),
            self.cols,
            "SparseRows::push_row: row of {} vs {}",
            row.len(),
            self.cols
        );
        self.push_entries(row, 0);
        self.finish_row();
    }

    /// Append the non-zeros of `part` as columns `offset..offset + part.len()` of the row
    /// being built; [`SparseRows::finish_row`] closes it. For rows made of several pieces
    /// (a centralized critic's two seats).
    pub fn push_entries(&mut self, part: &[F], offset: usize) {
        assert!(offset + part.len() <= self.cols, "SparseRows::push_entries: past the last column");
        // Most 16-entry runs of a sparse row are all zero, and where the non-zeros of the
        // others fall is unpredictable: a run becomes a mask with one bit per non-zero entry
        // (a compare per lane, no branch), and only its set bits are visited, so the row
        // costs a branch per non-zero instead of a mispredicted one per entry.
        const RUN: usize = 16;
        let runs = part.chunks_exact(RUN);
        let tail = runs.remainder();
        for (c, run) in runs.enumerate() {
            let run: &[F; RUN] = run.try_into().expect("a whole run");
            let mut bits = F::nonzero_mask(run);
            while bits != 0 {
                let j = bits.trailing_zeros() as usize;
                self.col.push((offset + c * RUN + j) as u32);
                self.val.push(run[j]);
                bits &= bits - 1;
            }
        }
        self.push_nonzeros(tail, offset + part.len() - tail.len());
    }

    /// Append the non-zeros of `run` as columns `offset..`.
    fn push_nonzeros(&mut self, run: &[F], offset: usize) {
        for (j, &v) in run.iter().enumerate() {
            if v != F::zero() {
                self.col.push((offset + j) as u32);
                self.val.push(v);
            }
        }
    }

    /// Append every row of `other` (same column count) after this matrix's rows.
    pub fn extend(&mut self, other: SparseView<'_, F>) {
        assert_eq!(other.cols, self.cols, "SparseRows::extend: column counts differ");
        let base = other.start[0];
        let (a, b) = (base, other.start[other.start.len() - 1]);
        let shift = self.col.len();
        self.col.extend_from_slice(&other.col[a..b]);
        self.val.extend_from_slice(&other.val[a..b]);
        self.start.extend(other.start[1..].iter().map(|&p| p - base + shift));
        self.rows += other.start.len() - 1;
    }

    /// The whole matrix as a view.
    pub fn view(&self) -> SparseView<'_, F> {
        self.rows_view(0, self.rows)
    }

    /// Rows `from..to` as a view.
    pub fn rows_view(&self, from: usize, to: usize) -> SparseView<'_, F> {
        assert!(
            from <= to && to <= self.rows,
            "SparseRows::rows_view: {from}..{to} of {}",
            self.rows
        );
        SparseView {
            cols: self.cols,
            start: &self.start[from..=to],
            col: &self.col,
            val: &self.val,
        }
    }

    /// Append already-sparse entries (columns shifted by `offset`) to the row being built.
    pub fn push_sparse(&mut self, (cols, vals): (&[u32], &[F]), offset: usize) {
        assert!(
            cols.last().is_none_or(|&c| c as usize + offset < self.cols),
            "SparseRows::push_sparse: past the last column"
        );
        self.col.extend(cols.iter().map(|&c| c + offset as u32));
        self.val.extend_from_slice(vals);
    }

    /// Make room for `rows` more rows holding `nnz` more entries.
    pub fn reserve(&mut self, rows: usize, nnz: usize) {
        self.start.reserve(rows);
        self.col.reserve(nnz);
        self.val.reserve(nnz);
    }

    /// Close the row started by [`SparseRows::push_entries`].
    pub fn finish_row(&mut self) {
        self.start.push(self.col.len());
        self.rows += 1;
    }

    /// The rows of `x`, or `None` when more than `max_density` of its entries are non-zero
    /// (then the dense kernels are faster). Stops reading as soon as the limit is passed.
    pub fn from_dense_if_sparse(x: ArrayView2<F>, max_density: f64) -> Option<Self> {
        let limit = (max_density * x.len() as f64) as usize;
        let blocks = x.nrows().div_ceil(SCAN_ROWS);
        if blocks < 2 {
            let mut out = SparseRows::new(x.ncols());
            return out.fill_if_sparse(x, max_density).then_some(out);
        }
        // A large batch (a whole rollout on the tape) is read in parallel blocks of rows,
        // joined in order; a block that finds the limit passed stops the others.
        let seen = AtomicUsize::new(0);
        let parts: Vec<SparseRows<F>> = (0..blocks)
            .into_par_iter()
            .map(|k| {
                let mut part = SparseRows::new(x.ncols());
                if seen.load(Ordering::Relaxed) > limit {
                    return part;
                }
                let end = ((k + 1) * SCAN_ROWS).min(x.nrows());
                part.fill_if_sparse(x.slice(ndarray::s![k * SCAN_ROWS..end, ..]), 1.0);
                seen.fetch_add(part.nnz(), Ordering::Relaxed);
                part
            })
            .collect();
        if seen.into_inner() > limit {
            return None;
        }
        let mut out = SparseRows::new(x.ncols());
        out.reserve(x.nrows(), parts.iter().map(SparseRows::nnz).sum());
        for part in &parts {
            out.extend(part.view());
        }
        Some(out)
    }

    /// [`SparseRows::from_dense_if_sparse`] into this matrix's buffers; `false` (and an
    /// unspecified content) when `x` is too dense.
    pub fn fill_if_sparse(&mut self, x: ArrayView2<F>, max_density: f64) -> bool {
        let limit = (max_density * x.len() as f64) as usize;
        self.clear(x.ncols());
        self.start.reserve(x.nrows());
        for row in x.rows() {
            match row.as_slice() {
                Some(r) => self.push_entries(r, 0),
                None => {
                    for (j, &v) in row.iter().enumerate() {
                        if v != F::zero() {
                            self.col.push(j as u32);
                            self.val.push(v);
                        }
                    }
                }
            }
            self.finish_row();
            if self.col.len() > limit {
                return false;
            }
        }
        true
    }

    /// Row count.
    pub fn nrows(&self) -> usize {
        self.rows
    }

    /// Column count.
    pub fn ncols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    pub fn dim(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Number of stored (non-zero) entries.
    pub fn nnz(&self) -> usize {
        self.col.len()
    }

    /// The stored entries of row `i`: columns and values.
    pub fn row(&self, i: usize) -> (&[u32], &[F]) {
        let (a, b) = (self.start[i], self.start[i + 1]);
        (&self.col[a..b], &self.val[a..b])
    }

    /// The dense matrix (for tests and for gradients with respect to the input).
    pub fn to_dense(&self) -> Array2<F> {
        let mut out = Array2::zeros(self.dim());
        for i in 0..self.rows {
            let (cols, vals) = self.row(i);
            for (&j, &v) in cols.iter().zip(vals) {
                out[(i, j as usize)] = v;
            }
        }
        out
    }
}

/// Borrowed rows of a [`SparseRows`] (all of them or a range): what the kernels read.
#[derive(Debug, Clone, Copy)]
pub struct SparseView<'a, F> {
    cols: usize,
    /// `rows + 1` positions into `col` / `val`.
    start: &'a [usize],
    col: &'a [u32],
    val: &'a [F],
}

impl<'a, F> SparseView<'a, F> {
    /// Row count.
    pub fn nrows(&self) -> usize {
        self.start.len() - 1
    }

    /// Column count.
    pub fn ncols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    pub fn dim(&self) -> (usize, usize) {
        (self.nrows(), self.cols)
    }

    /// Stored entries.
    pub fn nnz(&self) -> usize {
        self.start[self.start.len() - 1] - self.start[0]
    }

    /// The stored entries of row `i`: columns and values.
    pub fn row(&self, i: usize) -> (&'a [u32], &'a [F]) {
        let (a, b) = (self.start[i], self.start[i + 1]);
        (&self.col[a..b], &self.val[a..b])
    }
}

/// Output columns per register block of [`row_product`]: a 64-wide layer's whole row at
/// once (eight AVX2 or four AVX-512 registers), so each entry's column index and value are
/// read once per row; narrower blocks for what is left.
const WIDE: usize = 64;

/// The narrow register block of [`row_product`].
const BLOCK: usize = 16;

/// Columns `j0 .. j0 + B` of [`row_product`]: accumulated in a fixed-size local array (kept
/// in registers) across all entries, so each weight row is read once per block and `out`
/// is written once; every element sees the same sum in the same order as a plain loop.
#[inline(always)]
fn row_block<F: Real, const B: usize>(
    cols: &[u32],
    vals: &[F],
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    j0: usize,
    out: &mut [F],
) {
    let mut acc = [F::zero(); B];
    if let Some(b) = bias {
        acc.copy_from_slice(&b[j0..j0 + B]);
    }
    for (&k, &v) in cols.iter().zip(vals) {
        let start = k as usize * width + j0;
        let wr: &[F; B] = w[start..start + B].try_into().expect("one block");
        for (a, &wv) in acc.iter_mut().zip(wr) {
            *a += v * wv;
        }
    }
    out[j0..j0 + B].copy_from_slice(&acc);
}

/// `out_row = bias + Σ_k v_k · w[k, :]` over the stored entries of one row, in column order
/// (per output element: the same sum whatever the block width).
#[inline(always)]
fn row_product<F: Real>(
    cols: &[u32],
    vals: &[F],
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    out: &mut [F],
) {
    let mut j0 = 0;
    while j0 + WIDE <= width {
        row_block::<F, WIDE>(cols, vals, w, width, bias, j0, out);
        j0 += WIDE;
    }
    while j0 + BLOCK <= width {
        row_block::<F, BLOCK>(cols, vals, w, width, bias, j0, out);
        j0 += BLOCK;
    }
    if j0 < width {
        let tail = &mut out[j0..width];
        match bias {
            Some(b) => tail.copy_from_slice(&b[j0..width]),
            None => tail.fill(F::zero()),
        }
        for (&k, &v) in cols.iter().zip(vals) {
            let start = k as usize * width;
            for (o, &wv) in tail.iter_mut().zip(&w[start + j0..start + width]) {
                *o += v * wv;
            }
        }
    }
}

/// The activation on one output row, in place.
#[inline(always)]
fn activate<F: Real>(act: Option<Activation>, row: &mut [F]) {
    match act {
        Some(Activation::Tanh) => row.iter_mut().for_each(|v| *v = v.tanh_kernel()),
        Some(Activation::Relu) => {
            row.iter_mut().for_each(|v| *v = if *v > F::zero() { *v } else { F::zero() })
        }
        None => {}
    }
}

/// Rows `t·ROWS_PER_TASK ..` of [`dense_into`], into `chunk`.
#[inline(always)]
fn dense_rows<F: Real>(
    x: SparseView<'_, F>,
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    act: Option<Activation>,
    t: usize,
    chunk: &mut [F],
) {
    for (r, o) in chunk.chunks_mut(width).enumerate() {
        let (cols, vals) = x.row(t * ROWS_PER_TASK + r);
        row_product(cols, vals, w, width, bias, o);
        activate(act, o);
    }
}

/// Rows `t·ROWS_PER_TASK ..` of [`t_matmul`], added into `acc` (`cols × width`).
#[inline(always)]
fn t_block<F: Real>(x: SparseView<'_, F>, g: &[F], width: usize, t: usize, acc: &mut [F]) {
    let end = ((t + 1) * ROWS_PER_TASK).min(x.nrows());
    for i in t * ROWS_PER_TASK..end {
        let (cols, vals) = x.row(i);
        let gr = &g[i * width..(i + 1) * width];
        for (&k, &v) in cols.iter().zip(vals) {
            let k = k as usize;
            for (a, &gv) in acc[k * width..(k + 1) * width].iter_mut().zip(gr) {
                *a += v * gv;
            }
        }
    }
}

// The same loops compiled for AVX2 (8 lanes instead of SSE2's 4) and AVX-512 (16). Rust never contracts
// `a += v * w` into a fused multiply-add, so both versions round every operation alike and
// give bit-identical results: the choice only changes the speed.

/// [`dense_rows`] compiled with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn dense_rows_avx2<F: Real>(
    x: SparseView<'_, F>,
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    act: Option<Activation>,
    t: usize,
    chunk: &mut [F],
) {
    dense_rows(x, w, width, bias, act, t, chunk)
}

/// [`t_block`] compiled with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn t_block_avx2<F: Real>(
    x: SparseView<'_, F>,
    g: &[F],
    width: usize,
    t: usize,
    acc: &mut [F],
) {
    t_block(x, g, width, t, acc)
}

/// [`dense_rows`] compiled with AVX-512 (16 lanes; the same operations, so the same bits).
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn dense_rows_avx512<F: Real>(
    x: SparseView<'_, F>,
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    act: Option<Activation>,
    t: usize,
    chunk: &mut [F],
) {
    dense_rows(x, w, width, bias, act, t, chunk)
}

/// [`t_block`] compiled with AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn t_block_avx512<F: Real>(
    x: SparseView<'_, F>,
    g: &[F],
    width: usize,
    t: usize,
    acc: &mut [F],
) {
    t_block(x, g, width, t, acc)
}

/// [`dense_rows`] with the widest vector instructions this CPU has.
fn dense_rows_best<F: Real>(
    x: SparseView<'_, F>,
    w: &[F],
    width: usize,
    bias: Option<&[F]>,
    act: Option<Activation>,
    t: usize,
    chunk: &mut [F],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { dense_rows_avx512(x, w, width, bias, act, t, chunk) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of `dense_rows_avx2`.
        return unsafe { dense_rows_avx2(x, w, width, bias, act, t, chunk) };
    }
    dense_rows(x, w, width, bias, act, t, chunk)
}

/// [`t_block`] with the widest vector instructions this CPU has.
fn t_block_best<F: Real>(x: SparseView<'_, F>, g: &[F], width: usize, t: usize, acc: &mut [F]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { t_block_avx512(x, g, width, t, acc) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of `t_block_avx2`.
        return unsafe { t_block_avx2(x, g, width, t, acc) };
    }
    t_block(x, g, width, t, acc)
}

/// `out = act(x · w + b)` (`b` a `1 × out` row or `None` for no bias), reusing `out`'s buffer
/// when its shape fits. Rows are computed in parallel; each row's numbers depend on that row
/// alone.
pub fn dense_into<F: Real>(
    x: SparseView<'_, F>,
    w: ArrayView2<F>,
    b: Option<ArrayView2<F>>,
    act: Option<Activation>,
    out: &mut Array2<F>,
) {
    let sh = (x.nrows(), w.ncols());
    if out.dim() != sh || !out.is_standard_layout() {
        *out = pool::uninit(sh);
    }
    dense_view_into(x, w, b, act, out.view_mut());
}

/// [`dense_into`] into a view of the right shape in standard layout (rows of a larger
/// array, say): the same kernels on the same rows, so the same bits.
pub fn dense_view_into<F: Real>(
    x: SparseView<'_, F>,
    w: ArrayView2<F>,
    b: Option<ArrayView2<F>>,
    act: Option<Activation>,
    mut out: ArrayViewMut2<F>,
) {
    assert_eq!(x.ncols(), w.nrows(), "sparse dense: input {:?} vs weight {:?}", x.dim(), w.dim());
    let width = w.ncols();
    if let Some(b) = &b {
        assert_eq!(b.dim(), (1, width), "sparse dense: bias {:?} vs weight {:?}", b.dim(), w.dim());
    }
    let sh = (x.nrows(), width);
    assert_eq!(out.dim(), sh, "sparse dense: output {:?}", out.dim());
    super::flops::add((2 * x.nnz() * width) as u64);
    if sh.0 == 0 || width == 0 {
        return;
    }
    let w = w.as_standard_layout();
    let w = w.as_slice().expect("standard layout");
    let bias = b.as_ref().map(|b| b.as_standard_layout());
    let bias = bias.as_ref().map(|b| b.as_slice().expect("standard layout"));
    let data = out.as_slice_mut().expect("standard layout");
    let task = |(t, chunk): (usize, &mut [F])| dense_rows_best(x, w, width, bias, act, t, chunk);
    if x.nnz() * width < 1 << 18 {
        data.chunks_mut(ROWS_PER_TASK * width).enumerate().for_each(task);
    } else {
        data.par_chunks_mut(ROWS_PER_TASK * width).enumerate().for_each(task);
    }
}

/// `x · a` (no bias, no activation) into a fresh array.
pub fn matmul<F: Real>(x: SparseView<'_, F>, a: ArrayView2<F>) -> Array2<F> {
    let mut out = pool::uninit((x.nrows(), a.ncols()));
    dense_into(x, a, None, None, &mut out);
    out
}

/// `xᵀ · g` (`cols × g.cols`): the weight gradient of a dense layer on sparse rows. Fixed
/// blocks of rows are summed in parallel into partial products, which are then added in
/// block order, so the result does not depend on the thread count.
pub fn t_matmul<F: Real>(x: SparseView<'_, F>, g: ArrayView2<F>) -> Array2<F> {
    assert_eq!(x.nrows(), g.nrows(), "sparse tᵀ·g: input {:?} vs g {:?}", x.dim(), g.dim());
    let width = g.ncols();
    super::flops::add((2 * x.nnz() * width) as u64);
    let g = g.as_standard_layout();
    let gs = g.as_slice().expect("standard layout");
    let block = |t: usize| -> Vec<F> {
        let mut acc = vec![F::zero(); x.ncols() * width];
        t_block_best(x, gs, width, t, &mut acc);
        acc
    };
    let blocks = x.nrows().div_ceil(ROWS_PER_TASK);
    let partials: Vec<Vec<F>> = if x.nnz() * width < 1 << 18 {
        (0..blocks).map(block).collect()
    } else {
        (0..blocks).into_par_iter().map(block).collect()
    };
    let mut out = pool::zeros((x.ncols(), width));
    let os = out.as_slice_mut().expect("standard layout");
    for p in partials {
        for (o, v) in os.iter_mut().zip(p) {
            *o += v;
        }
    }
    out
}

#[cfg(test)]
mod tests;
