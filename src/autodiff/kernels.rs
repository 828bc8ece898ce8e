//! The numerical kernels behind every op, shared by the tape and by the tape-free paths
//! (rollout forward passes, untaped optimizer steps), so the two give bit-identical numbers.
//!
//! All tensors are 2-D (`Array2`); a scalar is `1 × 1`, a row vector `1 × n`. Shape errors are
//! bugs in the calling code, not user input, and panic with a message naming the op.

use ndarray::{linalg::general_mat_mul, s, Array2, ArrayView2, ArrayViewMut2, Axis, Zip};

use super::{flops, pool, thin, Real};

/// The shape two operands broadcast to (each dimension equal, or 1 on one side).
pub fn broadcast_shape(op: &str, a: (usize, usize), b: (usize, usize)) -> (usize, usize) {
    let dim = |x: usize, y: usize| match (x, y) {
        (x, y) if x == y => x,
        (1, y) => y,
        (x, 1) => x,
        _ => panic!("{op}: shapes {a:?} and {b:?} do not broadcast"),
    };
    (dim(a.0, b.0), dim(a.1, b.1))
}

/// Shape of a 2-D array as a tuple.
pub fn shape<F>(a: &ArrayView2<F>) -> (usize, usize) {
    a.dim()
}

/// `f(a, b)` elementwise with broadcasting.
pub fn binary<F: Real>(
    op: &str,
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    f: impl Fn(F, F) -> F,
) -> Array2<F> {
    let sh = broadcast_shape(op, a.dim(), b.dim());
    let mut out = pool::uninit(sh);
    if a.dim() == sh && b.dim() == sh {
        zip2(&mut out, a, b, f);
        return out;
    }
    let (av, bv) = match (a.broadcast(sh), b.broadcast(sh)) {
        (Some(av), Some(bv)) => (av, bv),
        _ => panic!("{op}: shapes {:?} and {:?} do not broadcast", a.dim(), b.dim()),
    };
    Zip::from(&mut out).and(&av).and(&bv).for_each(|o, &x, &y| *o = f(x, y));
    out
}

/// `f(a)` elementwise.
pub fn unary<F: Real>(a: ArrayView2<F>, f: impl Fn(F) -> F) -> Array2<F> {
    let mut out = pool::uninit(a.dim());
    match (out.as_slice_mut(), a.as_slice()) {
        (Some(o), Some(x)) => slices_best(o, x, x, |x, _| f(x)),
        _ => Zip::from(&mut out).and(&a).for_each(|o, &x| *o = f(x)),
    }
    out
}

/// `out = f(a, b)` elementwise for operands of `out`'s shape: contiguous ones with the
/// widest vectors the CPU has ([`slices_best`]), others through `Zip`.
fn zip2<F: Real>(out: &mut Array2<F>, a: ArrayView2<F>, b: ArrayView2<F>, f: impl Fn(F, F) -> F) {
    match (out.as_slice_mut(), a.as_slice(), b.as_slice()) {
        (Some(o), Some(x), Some(y)) => slices_best(o, x, y, f),
        _ => Zip::from(out).and(&a).and(&b).for_each(|o, &x, &y| *o = f(x, y)),
    }
}

/// `out[i] = f(a[i], b[i])` over equal-length slices.
#[inline(always)]
fn slices<F: Real>(out: &mut [F], a: &[F], b: &[F], f: impl Fn(F, F) -> F) {
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o = f(x, y);
    }
}

/// [`slices`] compiled with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn slices_avx2<F: Real>(out: &mut [F], a: &[F], b: &[F], f: impl Fn(F, F) -> F) {
    slices(out, a, b, f)
}

/// [`slices`] compiled with AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn slices_avx512<F: Real>(out: &mut [F], a: &[F], b: &[F], f: impl Fn(F, F) -> F) {
    slices(out, a, b, f)
}

/// [`slices`] with the widest vector instructions this CPU has. IEEE arithmetic rounds the
/// same at every vector width and Rust fuses no multiply-add on its own, so every width
/// gives the same bits.
fn slices_best<F: Real>(out: &mut [F], a: &[F], b: &[F], f: impl Fn(F, F) -> F) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { slices_avx512(out, a, b, f) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of the call.
        return unsafe { slices_avx2(out, a, b, f) };
    }
    slices(out, a, b, f)
}

/// `op(a) · op(b)` where `op` transposes when its flag is set (no copy: transposed views).
pub fn matmul<F: Real>(a: ArrayView2<F>, b: ArrayView2<F>, ta: bool, tb: bool) -> Array2<F> {
    let a = if ta { a.reversed_axes() } else { a };
    let b = if tb { b.reversed_axes() } else { b };
    assert_eq!(
        a.ncols(),
        b.nrows(),
        "matmul: inner dimensions differ ({:?} · {:?})",
        a.dim(),
        b.dim()
    );
    // β = 0: the product overwrites `out` without reading it.
    let mut out = pool::uninit((a.nrows(), b.ncols()));
    flops::add_matmul(a.nrows(), a.ncols(), b.ncols());
    if !thin_f32(a, b, false, &mut out.view_mut()) {
        general_mat_mul(F::one(), &a, &b, F::zero(), &mut out);
    }
    out
}

/// [`thin::gemm`] when `F` is `f32` (`false` otherwise, or when the shapes are not thin):
/// the same bits as `general_mat_mul`, faster for a 64-wide network's products.
fn thin_f32<F: Real>(
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    accumulate: bool,
    out: &mut ArrayViewMut2<F>,
) -> bool {
    if std::any::TypeId::of::<F>() != std::any::TypeId::of::<f32>() {
        return false;
    }
    // SAFETY: `F` is `f32` (checked just above), so the casts change no layout; each view
    // keeps the borrow of the array it came from for this call.
    let (a, b, mut c) = unsafe {
        (
            a.raw_view().cast::<f32>().deref_into_view(),
            b.raw_view().cast::<f32>().deref_into_view(),
            out.raw_view_mut().cast::<f32>().deref_into_view_mut(),
        )
    };
    thin::gemm(a, b, accumulate, &mut c)
}

/// `out = x · w + b` with `b` a `1 × out` row, reusing `out`'s buffer when its shape fits.
pub fn linear_into<F: Real>(
    x: ArrayView2<F>,
    w: ArrayView2<F>,
    b: ArrayView2<F>,
    out: &mut Array2<F>,
) {
    let sh = (x.nrows(), w.ncols());
    if out.dim() != sh {
        *out = pool::uninit(sh);
    }
    linear_view_into(x, w, b, out.view_mut());
}

/// [`linear_into`] into a view of the right shape (rows of a larger array, say).
pub fn linear_view_into<F: Real>(
    x: ArrayView2<F>,
    w: ArrayView2<F>,
    b: ArrayView2<F>,
    mut out: ArrayViewMut2<F>,
) {
    assert_eq!(x.ncols(), w.nrows(), "linear: input {:?} vs weight {:?}", x.dim(), w.dim());
    assert_eq!(b.dim(), (1, w.ncols()), "linear: bias {:?} vs weight {:?}", b.dim(), w.dim());
    assert_eq!(out.dim(), (x.nrows(), w.ncols()), "linear: output {:?}", out.dim());
    let bias = b.row(0);
    match (out.as_slice_mut(), bias.as_slice()) {
        // A plain copy per row: one ndarray `assign` per row cost more than the copy itself
        // on a 20480-row batch.
        (Some(data), Some(bias)) if !bias.is_empty() => {
            data.chunks_exact_mut(bias.len()).for_each(|row| row.copy_from_slice(bias))
        }
        _ => {
            for mut row in out.rows_mut() {
                row.assign(&bias);
            }
        }
    }
    flops::add_matmul(x.nrows(), x.ncols(), w.ncols());
    if !thin_f32(x, w, true, &mut out) {
        general_mat_mul(F::one(), &x, &w, F::one(), &mut out);
    }
}

/// The nonlinearity fused into a dense layer ([`dense_into`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// `tanh` (the paper's STORM, Overcooked and matrix-game networks).
    Tanh,
    /// `max(x, 0)` (the Hanabi network).
    Relu,
}

impl Activation {
    /// Apply in place.
    pub fn apply_inplace<F: Real>(self, a: &mut Array2<F>) {
        self.apply_view(a.view_mut());
    }

    /// Apply in place to a view.
    pub fn apply_view<F: Real>(self, mut a: ArrayViewMut2<F>) {
        match (self, a.as_slice_mut()) {
            (Activation::Tanh, Some(values)) => tanh_slice_best(values),
            (Activation::Tanh, None) => a.mapv_inplace(F::tanh_kernel),
            (Activation::Relu, _) => a.mapv_inplace(|v| if v > F::zero() { v } else { F::zero() }),
        }
    }
}

/// [`Real::tanh_kernel`] over a slice, in place.
#[inline(always)]
fn tanh_slice<F: Real>(values: &mut [F]) {
    values.iter_mut().for_each(|v| *v = v.tanh_kernel());
}

/// [`tanh_slice`] compiled with AVX2 (8 lanes; the same operations, so the same bits).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tanh_slice_avx2<F: Real>(values: &mut [F]) {
    tanh_slice(values)
}

/// [`tanh_slice`] compiled with AVX-512 (16 lanes; the same operations, so the same bits).
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tanh_slice_avx512<F: Real>(values: &mut [F]) {
    tanh_slice(values)
}

/// [`tanh_slice`] with the widest vector instructions this CPU has: the rational tanh of a
/// 64-wide hidden layer costs as much as its matrix product at SSE2's 4 lanes.
fn tanh_slice_best<F: Real>(values: &mut [F]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { tanh_slice_avx512(values) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of `tanh_slice_avx2`.
        return unsafe { tanh_slice_avx2(values) };
    }
    tanh_slice(values)
}

/// `out = act(x · w + b)` (no activation for `None`), reusing `out`'s buffer: the one kernel
/// behind the taped dense layer and the tape-free forward pass.
pub fn dense_into<F: Real>(
    x: ArrayView2<F>,
    w: ArrayView2<F>,
    b: ArrayView2<F>,
    act: Option<Activation>,
    out: &mut Array2<F>,
) {
    linear_into(x, w, b, out);
    if let Some(act) = act {
        act.apply_inplace(out);
    }
}

/// [`dense_into`] into a view of the right shape (rows of a larger array, say): the same
/// operations, so the same bits.
pub fn dense_view_into<F: Real>(
    x: ArrayView2<F>,
    w: ArrayView2<F>,
    b: ArrayView2<F>,
    act: Option<Activation>,
    mut out: ArrayViewMut2<F>,
) {
    linear_view_into(x, w, b, out.view_mut());
    if let Some(act) = act {
        act.apply_view(out);
    }
}

/// Whether `x` has more than one row and every row equals the first bit for bit (`-0.0`
/// and `0.0` differ; a NaN equals nothing): a matrix game's batch, where every env sees the
/// same observation.
pub fn rows_all_equal<F: Real>(x: ArrayView2<F>) -> bool {
    let same = |a: &F, b: &F| a == b && a.is_sign_negative() == b.is_sign_negative();
    let first = x.row(0);
    x.nrows() > 1
        && x.rows().into_iter().skip(1).all(|r| r.iter().zip(first.iter()).all(|(a, b)| same(a, b)))
}

/// `x · w + b` into a fresh array.
pub fn linear<F: Real>(x: ArrayView2<F>, w: ArrayView2<F>, b: ArrayView2<F>) -> Array2<F> {
    let mut out = pool::uninit((x.nrows(), w.ncols()));
    linear_into(x, w, b, &mut out);
    out
}

/// Sum `a` down to `target` (the inverse of broadcasting `target` up to `a`'s shape).
pub fn sum_to<F: Real>(a: ArrayView2<F>, target: (usize, usize)) -> Array2<F> {
    let (r, c) = a.dim();
    match target {
        t if t == (r, c) => {
            let mut out = pool::uninit(t);
            out.assign(&a);
            out
        }
        (1, 1) => Array2::from_elem((1, 1), a.iter().copied().sum()),
        // Here `r ≥ 2` and `c ≥ 2` (the arms above take the rest), where ndarray's
        // `sum_axis(Axis(0))` of a contiguous array adds whole rows onto zeros in row order:
        // `column_sums` adds the same numbers in the same order without a call per row.
        (1, tc) if tc == c => match a.as_slice() {
            Some(values) => {
                let mut out = Array2::zeros((1, c));
                let sums = out.as_slice_mut().expect("a fresh array is contiguous");
                column_sums_best(values, sums);
                out
            }
            None => a.sum_axis(Axis(0)).insert_axis(Axis(0)),
        },
        (tr, 1) if tr == r => a.sum_axis(Axis(1)).insert_axis(Axis(1)),
        t => panic!("sum_to: cannot reduce {:?} to {t:?}", (r, c)),
    }
}

/// Columns per register block of [`column_sums`]: a 64-wide layer's bias gradient in eight
/// AVX2 registers, so the sums stay in registers across the rows instead of going through
/// memory once per row.
const SUM_BLOCK: usize = 64;

/// The narrow register block of [`column_sums`].
const SUM_NARROW: usize = 16;

/// `sums[j] += row[j]` over the rows of length `sums.len()` of `values`, in row order: per
/// column the same additions in the same order as adding one row after the other.
#[inline(always)]
fn column_sums<F: Real>(values: &[F], sums: &mut [F]) {
    let c = sums.len();
    if c == 0 {
        return;
    }
    let mut j0 = 0;
    while j0 + SUM_BLOCK <= c {
        sum_block::<F, SUM_BLOCK>(values, c, j0, sums);
        j0 += SUM_BLOCK;
    }
    while j0 + SUM_NARROW <= c {
        sum_block::<F, SUM_NARROW>(values, c, j0, sums);
        j0 += SUM_NARROW;
    }
    for row in values.chunks_exact(c) {
        for (s, &v) in sums[j0..].iter_mut().zip(&row[j0..]) {
            *s += v;
        }
    }
}

/// Columns `j0 .. j0 + B` of [`column_sums`], accumulated in a fixed-size local array.
#[inline(always)]
fn sum_block<F: Real, const B: usize>(values: &[F], c: usize, j0: usize, sums: &mut [F]) {
    let mut acc = [F::zero(); B];
    acc.copy_from_slice(&sums[j0..j0 + B]);
    for row in values.chunks_exact(c) {
        let part: &[F; B] = row[j0..j0 + B].try_into().expect("one block");
        for (s, &v) in acc.iter_mut().zip(part) {
            *s += v;
        }
    }
    sums[j0..j0 + B].copy_from_slice(&acc);
}

/// [`column_sums`] compiled with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn column_sums_avx2<F: Real>(values: &[F], sums: &mut [F]) {
    column_sums(values, sums)
}

/// [`column_sums`] compiled with AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn column_sums_avx512<F: Real>(values: &[F], sums: &mut [F]) {
    column_sums(values, sums)
}

/// [`column_sums`] with the widest vector instructions this CPU has (additions round alike
/// at every width, so every width gives the same bits).
fn column_sums_best<F: Real>(values: &[F], sums: &mut [F]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { column_sums_avx512(values, sums) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of the call.
        return unsafe { column_sums_avx2(values, sums) };
    }
    column_sums(values, sums)
}

/// Broadcast `a` up to `target`, materialized.
pub fn broadcast_to<F: Real>(a: ArrayView2<F>, target: (usize, usize)) -> Array2<F> {
    match a.broadcast(target) {
        Some(v) => {
            let mut out = pool::uninit(target);
            out.assign(&v);
            out
        }
        None => panic!("broadcast_to: cannot broadcast {:?} to {target:?}", a.dim()),
    }
}

/// Row-wise log-softmax over the legal entries of each row; illegal entries get
/// [`Real::MASKED_LOG_PROB`]. Stable for any finite logits (shifts by the legal row maximum).
pub fn log_softmax_into<F: Real>(
    x: ArrayView2<F>,
    mask: Option<ArrayView2<bool>>,
    out: &mut Array2<F>,
) {
    if let Some(m) = &mask {
        assert_eq!(m.dim(), x.dim(), "log_softmax: mask {:?} vs logits {:?}", m.dim(), x.dim());
    }
    if out.dim() != x.dim() || !out.is_standard_layout() {
        *out = pool::uninit(x.dim());
    }
    let cols = x.ncols();
    if cols == 0 {
        return;
    }
    // Rows as slices (a copy only for a strided input): the rows are a handful of entries,
    // and two-index reads with their bounds checks cost more than the arithmetic.
    let x = x.as_standard_layout();
    let xs = x.as_slice().expect("standard layout");
    let mask = mask.as_ref().map(|m| m.as_standard_layout());
    let ms = mask.as_ref().map(|m| m.as_slice().expect("standard layout"));
    let ys = out.as_slice_mut().expect("standard layout");
    let same = |a: F, b: F| a == b && a.is_sign_negative() == b.is_sign_negative();
    for i in 0..xs.len() / cols {
        let (row, prev) = (i * cols..(i + 1) * cols, i.saturating_sub(1) * cols..i * cols);
        // A row equal bit for bit to the last one, under the same mask (every env of a
        // matrix game), has the last one's output: copy it instead of taking its exps again.
        let repeats = i > 0
            && xs[row.clone()].iter().zip(&xs[prev.clone()]).all(|(&a, &b)| same(a, b))
            && ms.is_none_or(|m| m[row.clone()] == m[prev.clone()]);
        if repeats {
            ys.copy_within(prev, row.start);
            continue;
        }
        let legal = ms.map(|m| &m[row.clone()]);
        log_softmax_row(&xs[row.clone()], legal, &mut ys[row]);
    }
}

/// One row of [`log_softmax_into`]: `yr = xr − logsumexp(legal xr)` on legal entries.
#[inline(always)]
fn log_softmax_row<F: Real>(xr: &[F], legal: Option<&[bool]>, yr: &mut [F]) {
    let legal = |j: usize| legal.is_none_or(|m| m[j]);
    let mut max = F::neg_infinity();
    let mut nan = false;
    for (j, &v) in xr.iter().enumerate() {
        if legal(j) {
            nan |= v.is_nan();
            if v > max {
                max = v;
            }
        }
    }
    if nan {
        // A NaN logit is a bug upstream: let it show instead of masking the row.
        yr.fill(F::nan());
        return;
    }
    if max == F::neg_infinity() {
        yr.fill(F::MASKED_LOG_PROB);
        return;
    }
    let mut total = F::zero();
    for (j, &v) in xr.iter().enumerate() {
        if legal(j) {
            total += (v - max).exp();
        }
    }
    let lse = max + total.ln();
    for (j, (y, &v)) in yr.iter_mut().zip(xr).enumerate() {
        *y = if legal(j) { v - lse } else { F::MASKED_LOG_PROB };
    }
}

/// Vector-Jacobian product of the masked log-softmax: `m ⊙ (g − p · Σ_legal g)` per row,
/// with `p = exp(y)` on legal entries.
pub fn log_softmax_grad<F: Real>(
    g: ArrayView2<F>,
    y: ArrayView2<F>,
    mask: Option<ArrayView2<bool>>,
) -> Array2<F> {
    assert_eq!(g.dim(), y.dim(), "log_softmax_grad: g {:?} vs y {:?}", g.dim(), y.dim());
    if let Some(m) = &mask {
        assert_eq!(m.dim(), g.dim(), "log_softmax_grad: mask {:?} vs g {:?}", m.dim(), g.dim());
    }
    let mut out = pool::uninit(g.dim());
    let cols = g.ncols();
    if cols == 0 {
        return out;
    }
    // Rows as slices, as in `log_softmax_into`.
    let (g, y) = (g.as_standard_layout(), y.as_standard_layout());
    let (gs, ys) = (g.as_slice().expect("standard layout"), y.as_slice().expect("standard"));
    let mask = mask.as_ref().map(|m| m.as_standard_layout());
    let ms = mask.as_ref().map(|m| m.as_slice().expect("standard layout"));
    let os = out.as_slice_mut().expect("standard layout");
    for (i, ((gr, yr), or)) in
        gs.chunks_exact(cols).zip(ys.chunks_exact(cols)).zip(os.chunks_exact_mut(cols)).enumerate()
    {
        let row = ms.map(|m| &m[i * cols..(i + 1) * cols]);
        let legal = |j: usize| row.is_none_or(|m| m[j]);
        let mut s = F::zero();
        for (j, &v) in gr.iter().enumerate() {
            if legal(j) {
                s += v;
            }
        }
        for (j, (o, (&gv, &yv))) in or.iter_mut().zip(gr.iter().zip(yr)).enumerate() {
            *o = if legal(j) { gv - yv.exp() * s } else { F::zero() };
        }
    }
    out
}

/// `g ⊙ (1 − y²)`: the tanh VJP given the tanh output `y`.
pub fn tanh_grad<F: Real>(g: ArrayView2<F>, y: ArrayView2<F>) -> Array2<F> {
    assert_eq!(g.dim(), y.dim(), "tanh_grad: g {:?} vs y {:?}", g.dim(), y.dim());
    let mut out = pool::uninit(g.dim());
    zip2(&mut out, g, y, |g, y| g * (F::one() - y * y));
    out
}

/// [`tanh_grad`] and the column sums of its result in one pass, for a dense layer's VJP that
/// needs both the adjoint `gz` and its bias gradient `sum_to(gz, (1, c))`: the sums are
/// taken of the rounded `gz` values, each column's in row order onto zeros, so both arrays
/// have exactly the bits of the two separate kernels. `None` where `sum_to` would not take
/// `column_sums` (fewer than two rows or columns, or an input that is not contiguous).
pub fn tanh_grad_column_sums<F: Real>(
    g: ArrayView2<F>,
    y: ArrayView2<F>,
) -> Option<(Array2<F>, Array2<F>)> {
    assert_eq!(g.dim(), y.dim(), "tanh_grad: g {:?} vs y {:?}", g.dim(), y.dim());
    let (r, c) = g.dim();
    let (gs, ys) = (g.as_slice()?, y.as_slice()?);
    if r < 2 || c < 2 {
        return None;
    }
    let mut out = pool::uninit((r, c));
    let mut sums = Array2::zeros((1, c));
    let o = out.as_slice_mut().expect("a fresh array is contiguous");
    let sm = sums.as_slice_mut().expect("a fresh array is contiguous");
    tanh_grad_sums_best(o, gs, ys, sm);
    Some((out, sums))
}

/// `out = g ⊙ (1 − y²)` over rows of length `sums.len()`, adding each row of `out` into
/// `sums` as it is written (the order of [`column_sums`]).
#[inline(always)]
fn tanh_grad_sums<F: Real>(out: &mut [F], g: &[F], y: &[F], sums: &mut [F]) {
    let c = sums.len();
    let mut j0 = 0;
    while j0 + SUM_BLOCK <= c {
        tanh_grad_sum_block::<F, SUM_BLOCK>(out, g, y, c, j0, sums);
        j0 += SUM_BLOCK;
    }
    while j0 + SUM_NARROW <= c {
        tanh_grad_sum_block::<F, SUM_NARROW>(out, g, y, c, j0, sums);
        j0 += SUM_NARROW;
    }
    let rows = out.chunks_exact_mut(c).zip(g.chunks_exact(c)).zip(y.chunks_exact(c));
    for ((o, g), y) in rows {
        for (((o, &g), &y), s) in
            o[j0..].iter_mut().zip(&g[j0..]).zip(&y[j0..]).zip(&mut sums[j0..])
        {
            *o = g * (F::one() - y * y);
            *s += *o;
        }
    }
}

/// Columns `j0 .. j0 + B` of [`tanh_grad_sums`], the sums in a fixed-size local array.
#[inline(always)]
fn tanh_grad_sum_block<F: Real, const B: usize>(
    out: &mut [F],
    g: &[F],
    y: &[F],
    c: usize,
    j0: usize,
    sums: &mut [F],
) {
    let mut acc = [F::zero(); B];
    acc.copy_from_slice(&sums[j0..j0 + B]);
    let rows = out.chunks_exact_mut(c).zip(g.chunks_exact(c)).zip(y.chunks_exact(c));
    for ((o, g), y) in rows {
        let o: &mut [F; B] = (&mut o[j0..j0 + B]).try_into().expect("one block");
        let g: &[F; B] = g[j0..j0 + B].try_into().expect("one block");
        let y: &[F; B] = y[j0..j0 + B].try_into().expect("one block");
        for j in 0..B {
            o[j] = g[j] * (F::one() - y[j] * y[j]);
            acc[j] += o[j];
        }
    }
    sums[j0..j0 + B].copy_from_slice(&acc);
}

/// [`tanh_grad_sums`] compiled with AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn tanh_grad_sums_avx2<F: Real>(out: &mut [F], g: &[F], y: &[F], sums: &mut [F]) {
    tanh_grad_sums(out, g, y, sums)
}

/// [`tanh_grad_sums`] compiled with AVX-512.
///
/// # Safety
/// The CPU must support AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn tanh_grad_sums_avx512<F: Real>(out: &mut [F], g: &[F], y: &[F], sums: &mut [F]) {
    tanh_grad_sums(out, g, y, sums)
}

/// [`tanh_grad_sums`] with the widest vector instructions this CPU has (the same operations
/// at every width, so the same bits).
fn tanh_grad_sums_best<F: Real>(out: &mut [F], g: &[F], y: &[F], sums: &mut [F]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx512f") {
        // SAFETY: AVX-512 F was detected just above, the only requirement of the call.
        return unsafe { tanh_grad_sums_avx512(out, g, y, sums) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 was detected just above, the only requirement of the call.
        return unsafe { tanh_grad_sums_avx2(out, g, y, sums) };
    }
    tanh_grad_sums(out, g, y, sums)
}

/// `((a ⊙ b) ⊙ c) · scale` for three arrays of one shape, each product rounded as its own
/// op would round it.
pub fn triple<F: Real>(
    a: ArrayView2<F>,
    b: ArrayView2<F>,
    c: ArrayView2<F>,
    scale: F,
) -> Array2<F> {
    let same = a.dim() == b.dim() && b.dim() == c.dim();
    assert!(same, "triple: shapes {:?}, {:?}, {:?}", a.dim(), b.dim(), c.dim());
    let mut out = pool::uninit(a.dim());
    Zip::from(&mut out)
        .and(&a)
        .and(&b)
        .and(&c)
        .for_each(|o, &x, &y, &z| *o = ((x * y) * z) * scale);
    out
}

/// `g ⊙ [x > 0]`: the relu VJP.
pub fn relu_grad<F: Real>(g: ArrayView2<F>, x: ArrayView2<F>) -> Array2<F> {
    assert_eq!(g.dim(), x.dim(), "relu_grad: g {:?} vs x {:?}", g.dim(), x.dim());
    let mut out = pool::uninit(g.dim());
    zip2(&mut out, g, x, |g, x| if x > F::zero() { g } else { F::zero() });
    out
}

/// `a` where `mask` (or, with `negate`, where not `mask`), zero elsewhere.
pub fn keep<F: Real>(a: ArrayView2<F>, mask: ArrayView2<bool>, negate: bool) -> Array2<F> {
    assert_eq!(a.dim(), mask.dim(), "keep: tensor {:?} vs mask {:?}", a.dim(), mask.dim());
    let mut out = pool::uninit(a.dim());
    Zip::from(&mut out)
        .and(&a)
        .and(&mask)
        .for_each(|o, &v, &m| *o = if m != negate { v } else { F::zero() });
    out
}

/// `a[i, idx[i]]` as an `n × 1` column.
pub fn gather<F: Real>(a: ArrayView2<F>, idx: &[usize]) -> Array2<F> {
    assert_eq!(a.nrows(), idx.len(), "gather: {} rows vs {} indices", a.nrows(), idx.len());
    Array2::from_shape_fn((idx.len(), 1), |(i, _)| {
        let j = idx[i];
        assert!(j < a.ncols(), "gather: index {j} out of range for {} columns", a.ncols());
        a[(i, j)]
    })
}

/// The adjoint of [`gather`]: an `n × cols` zero array with `g[i]` at `(i, idx[i])`.
pub fn scatter<F: Real>(g: ArrayView2<F>, idx: &[usize], cols: usize) -> Array2<F> {
    assert_eq!(g.dim(), (idx.len(), 1), "scatter: g {:?} vs {} indices", g.dim(), idx.len());
    let mut out = pool::zeros((idx.len(), cols));
    for (i, &j) in idx.iter().enumerate() {
        assert!(j < cols, "scatter: index {j} out of range for {cols} columns");
        out[(i, j)] = g[(i, 0)];
    }
    out
}

/// The discounted scan along axis 0 (time) with resets, independently per column.
///
/// Forward: `W_t = s_t + λ·W_{t−1}`, with `W_{t−1}` taken as 0 where `resets[t]` is set
/// (and at `t = 0`). Reverse (the adjoint): `G_t = g_t + λ·G_{t+1}`, the link cut where
/// `resets[t+1]` is set.
pub fn scan<F: Real>(
    s: ArrayView2<F>,
    lambda: F,
    resets: ArrayView2<bool>,
    reverse: bool,
) -> Array2<F> {
    assert_eq!(s.dim(), resets.dim(), "scan: tensor {:?} vs resets {:?}", s.dim(), resets.dim());
    let (t_len, _) = s.dim();
    let mut out = pool::uninit(s.dim());
    out.assign(&s);
    if reverse {
        for t in (0..t_len.saturating_sub(1)).rev() {
            let (mut head, tail) = out.view_mut().split_at(Axis(0), t + 1);
            Zip::from(head.row_mut(t)).and(tail.row(0)).and(resets.row(t + 1)).for_each(
                |w, &next, &r| {
                    if !r {
                        *w += lambda * next;
                    }
                },
            );
        }
    } else {
        for t in 1..t_len {
            let (head, mut tail) = out.view_mut().split_at(Axis(0), t);
            Zip::from(tail.row_mut(0)).and(head.row(t - 1)).and(resets.row(t)).for_each(
                |w, &prev, &r| {
                    if !r {
                        *w += lambda * prev;
                    }
                },
            );
        }
    }
    out
}

/// Columns (`axis = 1`) or rows (`axis = 0`) `start .. start + len` of `a`.
pub fn slice<F: Real>(a: ArrayView2<F>, axis: usize, start: usize, len: usize) -> Array2<F> {
    let n = a.len_of(Axis(axis));
    assert!(axis < 2 && start + len <= n, "slice: {start}..{} out of 0..{n}", start + len);
    let part = match axis {
        0 => a.slice(s![start..start + len, ..]),
        _ => a.slice(s![.., start..start + len]),
    };
    let mut out = pool::uninit(part.dim());
    out.assign(&part);
    out
}

/// The adjoint of [`slice()`]: `a` placed at `start` along `axis` in zeros of length `total`.
pub fn pad<F: Real>(a: ArrayView2<F>, axis: usize, start: usize, total: usize) -> Array2<F> {
    let len = a.len_of(Axis(axis));
    assert!(axis < 2 && start + len <= total, "pad: {start}+{len} exceeds {total}");
    let (r, c) = a.dim();
    let mut out = if axis == 0 { pool::zeros((total, c)) } else { pool::zeros((r, total)) };
    match axis {
        0 => out.slice_mut(s![start..start + len, ..]).assign(&a),
        _ => out.slice_mut(s![.., start..start + len]).assign(&a),
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs of repeated rows (a matrix game's batch), rows that differ only in their mask,
    /// in the sign of a zero or by a NaN: every output row is that row's log-softmax alone.
    #[test]
    fn repeated_rows_take_the_log_softmax_of_their_own_row() {
        let base = [0.5f32, -1.25, 3.0, 0.0];
        let rows: Vec<[f32; 4]> = vec![
            base,
            base,
            base,
            [0.5, -1.25, 3.0, -0.0],
            [0.5, -1.25, 3.0, -0.0],
            [f32::NAN, 1.0, 2.0, 0.0],
            [f32::NAN, 1.0, 2.0, 0.0],
            base,
            base,
        ];
        let x = Array2::from_shape_fn((rows.len(), 4), |(i, j)| rows[i][j]);
        let mask = Array2::from_shape_fn(x.dim(), |(i, j)| !(i == 2 && j == 1) && j != 3 || i > 6);
        let mut out = Array2::zeros((0, 0));
        log_softmax_into(x.view(), Some(mask.view()), &mut out);
        for i in 0..x.nrows() {
            let row = x.slice(ndarray::s![i..i + 1, ..]);
            let m = mask.slice(ndarray::s![i..i + 1, ..]);
            let mut alone = Array2::zeros((0, 0));
            log_softmax_into(row, Some(m), &mut alone);
            let bits =
                |v: ndarray::ArrayView1<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(out.row(i)), bits(alone.row(0)), "row {i}");
        }
    }

    /// Both log-softmax kernels against plain loops written from their formulas, with a
    /// mask, a fully masked row, a NaN row and a transposed (strided) input: the same bits.
    #[test]
    fn log_softmax_and_its_vjp_match_plain_loops() {
        let mut x = Array2::from_shape_fn((7, 5), |(i, j)| ((i * 5 + j) as f32 * 0.37).sin() * 4.0);
        x[(3, 2)] = f32::NAN;
        let xt = x.t().to_owned();
        let mask = Array2::from_shape_fn((7, 5), |(i, j)| i != 4 && (i + j) % 3 != 0);
        let g = Array2::from_shape_fn((7, 5), |(i, j)| ((i * 7 + j) as f32 * 0.91).cos());
        for m in [None, Some(mask.view())] {
            let legal = |i: usize, j: usize| m.is_none_or(|m| m[(i, j)]);
            let mut want = Array2::<f32>::zeros((7, 5));
            for i in 0..7 {
                let vals: Vec<f32> = (0..5).filter(|&j| legal(i, j)).map(|j| x[(i, j)]).collect();
                let max = vals.iter().fold(f32::NEG_INFINITY, |a, &v| if v > a { v } else { a });
                let mut total = 0.0f32;
                for &v in &vals {
                    total += (v - max).exp();
                }
                for j in 0..5 {
                    want[(i, j)] = if vals.iter().any(|v| v.is_nan()) {
                        f32::NAN
                    } else if vals.is_empty() || !legal(i, j) {
                        f32::MASKED_LOG_PROB
                    } else {
                        x[(i, j)] - (max + total.ln())
                    };
                }
            }
            let bits = |v: &Array2<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let mut got = Array2::zeros((0, 0));
            log_softmax_into(x.view(), m, &mut got);
            assert_eq!(bits(&got), bits(&want));
            // A strided view of the same numbers, into a reused buffer.
            log_softmax_into(xt.t(), m, &mut got);
            assert_eq!(bits(&got), bits(&want));
            let mut want_g = Array2::<f32>::zeros((7, 5));
            for i in 0..7 {
                let s = (0..5).filter(|&j| legal(i, j)).fold(0.0f32, |a, j| a + g[(i, j)]);
                for j in 0..5 {
                    if legal(i, j) {
                        want_g[(i, j)] = g[(i, j)] - want[(i, j)].exp() * s;
                    }
                }
            }
            let got_g = log_softmax_grad(g.t().to_owned().t(), want.view(), m);
            assert_eq!(bits(&got_g), bits(&want_g));
        }
    }

    #[test]
    fn vector_width_elementwise_ops_give_the_same_bits() {
        let xs: Vec<f32> = (0..1031).map(|i| (i as f32 - 517.0) * 0.0131).collect();
        let ys: Vec<f32> = (0..1031).map(|i| (i as f32 * 0.77).sin() + 1.5).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let fs: [fn(f32, f32) -> f32; 4] =
            [|a, b| a * (1.0 - b * b), |a, b| a / b, |a, b| a - b * 0.3, |a, b| a.max(0.0) + b];
        for f in fs {
            let (mut fast, mut base) = (vec![0.0; 1031], vec![0.0; 1031]);
            slices_best(&mut fast, &xs, &ys, f);
            slices(&mut base, &xs, &ys, f);
            assert_eq!(bits(&fast), bits(&base));
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 was detected just above.
                unsafe { slices_avx2(&mut fast, &xs, &ys, f) };
                assert_eq!(bits(&fast), bits(&base));
            }
        }
        // The array paths: contiguous and transposed operands agree.
        let a = Array2::from_shape_vec((1031, 1), xs).unwrap();
        let b = Array2::from_shape_vec((1, 1031), ys).unwrap();
        let fast = tanh_grad(a.view(), b.view().reversed_axes());
        let b_col = b.view().reversed_axes().to_owned();
        assert_eq!(fast, tanh_grad(a.view(), b_col.view()));
    }

    #[test]
    fn vector_width_tanh_gives_the_same_bits() {
        let xs: Vec<f32> = (0..4099).map(|i| (i as f32 - 2049.0) * 0.0071).collect();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut base = xs.clone();
        tanh_slice(&mut base);
        let mut fast = xs.clone();
        tanh_slice_best(&mut fast);
        assert_eq!(bits(&fast), bits(&base));
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            let mut avx2 = xs;
            // SAFETY: AVX2 was detected just above.
            unsafe { tanh_slice_avx2(&mut avx2) };
            assert_eq!(bits(&avx2), bits(&base));
        }
    }

    /// The bias-gradient reduction `sum_to(a, (1, c))` against ndarray's `sum_axis(Axis(0))`
    /// (a row added after the other onto zeros), bit for bit: widths that take the 64-wide
    /// block, the 16-wide block and the tail, and values that round differently in another
    /// order or sign (`±0`, subnormals, huge magnitudes that overflow, infinities, NaNs).
    #[test]
    fn column_sums_match_ndarray_row_by_row_bit_for_bit() {
        let edge = [
            0.0f32,
            -0.0,
            f32::MIN_POSITIVE * 0.5,
            -f32::MIN_POSITIVE * 0.25,
            3.0e38,
            -3.0e38,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            1.0e-7,
            1.0,
        ];
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        for (r, c) in [(2, 2), (3, 17), (5, 64), (40, 65), (7, 80), (9, 83), (33, 130), (301, 64)] {
            let a = Array2::from_shape_fn((r, c), |_| {
                let h = next();
                if h.is_multiple_of(7) {
                    edge[(h >> 8) as usize % edge.len()]
                } else {
                    ((h >> 11) as f32 / (1u64 << 53) as f32 - 0.5)
                        * 2.0f32.powi((h % 40) as i32 - 20)
                }
            });
            // Every bit but a NaN's sign and payload, which follow the operand order of `+`
            // (commutative on every other value) and differ between builds: a NaN stops a
            // run whatever its bits.
            let canon = |x: f32| if x.is_nan() { f32::NAN.to_bits() } else { x.to_bits() };
            let bits = |v: &Array2<f32>| v.iter().map(|&x| canon(x)).collect::<Vec<_>>();
            let want = a.sum_axis(Axis(0)).insert_axis(Axis(0));
            assert_eq!(bits(&sum_to(a.view(), (1, c))), bits(&want), "{r} x {c}");
            let mut plain = vec![0.0f32; c];
            column_sums(a.as_slice().expect("contiguous"), &mut plain);
            assert_eq!(plain.iter().map(|&x| canon(x)).collect::<Vec<_>>(), bits(&want));
            // A strided input keeps ndarray's own loop.
            let t = a.t().to_owned();
            assert_eq!(bits(&sum_to(t.t(), (1, c))), bits(&want), "{r} x {c} strided");
            let d = a.mapv(f64::from);
            let want64 = d.sum_axis(Axis(0)).insert_axis(Axis(0));
            let got64 = sum_to(d.view(), (1, c));
            let same = |x: &f64, y: &f64| (x.is_nan() && y.is_nan()) || x.to_bits() == y.to_bits();
            assert!(got64.iter().zip(&want64).all(|(x, y)| same(x, y)));
        }
    }

    /// The fused tanh VJP and bias sum against the two kernels it replaces, bit for bit, on
    /// the widths of `column_sums`' blocks and tail and on edge values; and `None` exactly
    /// where `sum_to` would not take `column_sums`.
    #[test]
    fn fused_tanh_grad_and_bias_sum_match_the_separate_kernels() {
        let edge = [0.0f32, -0.0, 1.0, -1.0, 1e-20, f32::MIN_POSITIVE * 0.5, 3e38, f32::NAN];
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let value = |h: u64| {
            if h.is_multiple_of(9) {
                edge[(h >> 8) as usize % edge.len()]
            } else {
                ((h >> 11) as f32 / (1u64 << 53) as f32 - 0.5) * 2.0f32.powi((h % 12) as i32 - 6)
            }
        };
        let bits = |v: &Array2<f32>| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (r, c) in [(2, 2), (3, 17), (5, 64), (40, 65), (9, 83), (33, 130), (257, 64)] {
            let g = Array2::from_shape_fn((r, c), |_| value(next()));
            let y = Array2::from_shape_fn((r, c), |_| value(next()).clamp(-1.0, 1.0));
            let gz = tanh_grad(g.view(), y.view());
            let sums = sum_to(gz.view(), (1, c));
            let (fused, fused_sums) =
                tanh_grad_column_sums(g.view(), y.view()).expect("contiguous, 2 × 2 or more");
            assert_eq!(bits(&fused), bits(&gz), "{r} x {c}");
            assert_eq!(bits(&fused_sums), bits(&sums), "{r} x {c} sums");
        }
        let one_row = Array2::<f32>::ones((1, 8));
        assert!(tanh_grad_column_sums(one_row.view(), one_row.view()).is_none());
        let one_col = Array2::<f32>::ones((8, 1));
        assert!(tanh_grad_column_sums(one_col.view(), one_col.view()).is_none());
        let wide = Array2::<f32>::ones((8, 6));
        assert!(tanh_grad_column_sums(wide.t(), wide.t()).is_none());
    }
}
