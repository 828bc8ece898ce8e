//! Tests of the sparse rows and their kernels: against the dense products, and the vector
//! widths and batch splits against each other bit for bit.

use super::*;
use ndarray::Array2;

/// Largest absolute difference is at most `tol` (same shapes).
fn close<F: crate::autodiff::Real>(a: &Array2<F>, b: &Array2<F>, tol: f64) -> bool {
    a.dim() == b.dim()
        && a.iter().zip(b).all(|(x, y)| (x.to_f64_lossless() - y.to_f64_lossless()).abs() <= tol)
}

fn sparse_matrix(rows: usize, cols: usize, seed: usize) -> Array2<f64> {
    Array2::from_shape_fn((rows, cols), |(i, j)| {
        let h = (i * 131 + j * 71 + seed * 17) % 23;
        if h < 3 {
            (h as f64 + 1.0) * 0.5 - (j % 2) as f64
        } else {
            0.0
        }
    })
}

#[test]
fn rows_round_trip_and_density_limit() {
    let x = sparse_matrix(37, 19, 1);
    let s = SparseRows::from_dense_if_sparse(x.view(), 0.5).expect("sparse enough");
    assert_eq!(s.to_dense(), x);
    assert_eq!(s.nnz(), x.iter().filter(|&&v| v != 0.0).count());
    assert!(SparseRows::from_dense_if_sparse(Array2::<f64>::ones((4, 4)).view(), 0.5).is_none());
    // A transposed (non-contiguous) view reads the same entries.
    let t = SparseRows::from_dense_if_sparse(x.t(), 0.5).expect("sparse enough");
    assert_eq!(t.to_dense(), x.t());
}

#[test]
fn products_match_the_dense_ones() {
    // Shapes that cross the parallel block size and the sequential threshold.
    for (rows, cols, width) in [(5, 7, 3), (4500, 40, 64), (2048, 9, 1)] {
        let x = sparse_matrix(rows, cols, rows);
        let s = SparseRows::from_dense_if_sparse(x.view(), 1.0).expect("any density");
        let w = Array2::from_shape_fn((cols, width), |(i, j)| ((i * 3 + j) as f64 * 0.37).sin());
        let b = Array2::from_shape_fn((1, width), |(_, j)| j as f64 * 0.1 - 0.2);
        let mut out = Array2::zeros((0, 0));
        dense_into(s.view(), w.view(), Some(b.view()), Some(Activation::Tanh), &mut out);
        let want = (x.dot(&w) + &b).mapv(f64::tanh);
        assert!(close(&out, &want, 1e-12), "dense_into {rows}x{cols}x{width}");
        assert!(close(&matmul(s.view(), w.view()), &x.dot(&w), 1e-12));
        let g = Array2::from_shape_fn((rows, width), |(i, j)| ((i + 2 * j) as f64 * 0.13).cos());
        let t = t_matmul(s.view(), g.view());
        assert!(close(&t, &x.t().dot(&g), 1e-9), "t_matmul {rows}x{cols}x{width}");
        // Relu: the same row products through max(·, 0).
        dense_into(s.view(), w.view(), Some(b.view()), Some(Activation::Relu), &mut out);
        assert!(close(&out, &(x.dot(&w) + &b).mapv(|v| v.max(0.0)), 1e-12));
    }
}

#[test]
fn large_batches_are_read_in_parallel_blocks_alike() {
    let x = sparse_matrix(3 * SCAN_ROWS + 17, 11, 5);
    let seq = {
        let mut s = SparseRows::new(11);
        assert!(s.fill_if_sparse(x.view(), 1.0));
        s
    };
    let par = SparseRows::from_dense_if_sparse(x.view(), 1.0).expect("any density");
    assert_eq!(par, seq);
    assert_eq!(par.to_dense(), x);
    // The same density rule as the sequential read.
    let density = seq.nnz() as f64 / x.len() as f64;
    assert!(SparseRows::from_dense_if_sparse(x.view(), density * 0.99).is_none());
    assert!(SparseRows::from_dense_if_sparse(x.view(), density * 1.01).is_some());
}

#[test]
fn the_vector_widths_give_the_same_bits() {
    // The dispatched (AVX-512 or AVX2 where the CPU has them), the AVX2 and the baseline
    // loops, and a plain per-element sum in entry order, on widths that take the 64-wide
    // block, the 16-wide block and the tail.
    let x = sparse_matrix(300, 30, 2).mapv(|v| v as f32 * 0.7);
    let rows = SparseRows::from_dense_if_sparse(x.view(), 1.0).unwrap();
    for width in [20, 64, 83, 128] {
        let w: Vec<f32> = (0..30 * width).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..width).map(|i| i as f32 * 0.05 - 0.4).collect();
        let mut plain = vec![0.0f32; 300 * width];
        for (i, o) in plain.chunks_mut(width).enumerate() {
            let (cols, vals) = rows.row(i);
            for (j, o) in o.iter_mut().enumerate() {
                *o = b[j];
                for (&k, &v) in cols.iter().zip(vals) {
                    *o += v * w[k as usize * width + j];
                }
            }
        }
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (mut fast, mut base) = (vec![0.0f32; 300 * width], vec![0.0f32; 300 * width]);
        dense_rows(rows.view(), &w, width, Some(&b), None, 0, &mut base);
        assert_eq!(bits(&base), bits(&plain), "width {width}");
        for act in [None, Some(Activation::Tanh), Some(Activation::Relu)] {
            dense_rows_best(rows.view(), &w, width, Some(&b), act, 0, &mut fast);
            dense_rows(rows.view(), &w, width, Some(&b), act, 0, &mut base);
            assert_eq!(bits(&fast), bits(&base), "{act:?} width {width}");
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 detected.
                unsafe { dense_rows_avx2(rows.view(), &w, width, Some(&b), act, 0, &mut fast) };
                assert_eq!(bits(&fast), bits(&base), "avx2 {act:?} width {width}");
            }
        }
        let g: Vec<f32> = (0..300 * width).map(|i| (i as f32 * 0.11).cos()).collect();
        let (mut fast, mut base) = (vec![0.0f32; 30 * width], vec![0.0f32; 30 * width]);
        t_block_best(rows.view(), &g, width, 0, &mut fast);
        t_block(rows.view(), &g, width, 0, &mut base);
        assert_eq!(bits(&fast), bits(&base), "t_block width {width}");
        // A plain loop over the rows (300 of them: more than one pass of the column sort),
        // adding each entry's `v · g` into its column's row in row order.
        let mut plain = vec![0.0f32; 30 * width];
        for i in 0..300 {
            let (cols, vals) = rows.row(i);
            for (&k, &v) in cols.iter().zip(vals) {
                for j in 0..width {
                    plain[k as usize * width + j] += v * g[i * width + j];
                }
            }
        }
        assert_eq!(bits(&base), bits(&plain), "t_block against a plain loop, width {width}");
    }
}

#[test]
fn a_row_does_not_depend_on_its_batch() {
    let x = sparse_matrix(3000, 30, 4).mapv(|v| v as f32);
    let w = Array2::from_shape_fn((30, 16), |(i, j)| ((i * 5 + j) as f32 * 0.21).sin());
    let b = Array2::from_shape_fn((1, 16), |(_, j)| j as f32 * 0.01);
    let all = SparseRows::from_dense_if_sparse(x.view(), 1.0).unwrap();
    let mut full = Array2::zeros((0, 0));
    dense_into(all.view(), w.view(), Some(b.view()), Some(Activation::Tanh), &mut full);
    let part = SparseRows::from_dense_if_sparse(x.slice(ndarray::s![2900..2910, ..]), 1.0).unwrap();
    let mut some = Array2::zeros((0, 0));
    dense_into(part.view(), w.view(), Some(b.view()), Some(Activation::Tanh), &mut some);
    assert_eq!(some, full.slice(ndarray::s![2900..2910, ..]));
    // A range view, and rows appended from one, read the same rows.
    dense_into(
        all.rows_view(2900, 2910),
        w.view(),
        Some(b.view()),
        Some(Activation::Tanh),
        &mut some,
    );
    assert_eq!(some, full.slice(ndarray::s![2900..2910, ..]));
    let mut joined = SparseRows::new(30);
    joined.extend(all.rows_view(0, 1000));
    joined.extend(all.rows_view(1000, 3000));
    assert_eq!(joined, all);
}

/// A row keeps exactly its entries `v != 0`, in column order: a NaN and the smallest
/// subnormal are kept, both zeros dropped, in every lane of a run and in the tail.
#[test]
fn pushed_rows_keep_exactly_the_nonzero_entries() {
    let special = [f32::NAN, -0.0, f32::from_bits(1), 0.0, -3.5, f32::INFINITY, 1.0];
    let row: Vec<f32> = (0..53).map(|j| special[(j * 5 + j / 7) % special.len()]).collect();
    let mut rows = SparseRows::new(row.len());
    rows.push_row(&row);
    let (cols, vals) = rows.row(0);
    let want: Vec<usize> = (0..row.len()).filter(|&j| row[j] != 0.0).collect();
    assert_eq!(cols.iter().map(|&c| c as usize).collect::<Vec<_>>(), want);
    for (&c, v) in cols.iter().zip(vals) {
        assert_eq!(v.to_bits(), row[c as usize].to_bits());
    }
    // A row made of two pieces, after the first row: the same entries as the whole row.
    rows.push_entries(&row[..21], 0);
    rows.push_entries(&row[21..], 21);
    rows.finish_row();
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(rows.row(1).0, rows.row(0).0);
    assert_eq!(bits(rows.row(1).1), bits(rows.row(0).1));
    let wide: Vec<f64> = row.iter().map(|&v| f64::from(v)).collect();
    let mut rows64 = SparseRows::new(wide.len());
    rows64.push_row(&wide);
    assert_eq!(rows64.row(0).0, rows.row(0).0);
}
