//! Gradient and second-order gradient checks of every op against central differences (f64,
//! random shapes and values), and closed-form checks of the engine.

use std::rc::Rc;

use ndarray::Array2;
use proptest::prelude::*;

use super::check::{gradcheck, gradgradcheck, tape_fn, TapeFn};
use super::kernels::Activation;
use super::{Indices, Mask, Tape};

const EPS: f64 = 1e-5;
const TOL: f64 = 1e-6;

/// Largest absolute difference is at most `tol` (same shapes).
fn close<F: crate::autodiff::Real>(a: &Array2<F>, b: &Array2<F>, tol: f64) -> bool {
    a.dim() == b.dim()
        && a.iter().zip(b).all(|(x, y)| (x.to_f64_lossless() - y.to_f64_lossless()).abs() <= tol)
}

fn both(f: &dyn TapeFn, inputs: &[Array2<f64>]) -> Result<(), TestCaseError> {
    gradcheck(f, inputs, EPS, TOL).map_err(|m| TestCaseError::fail(format!("gradcheck {m:?}")))?;
    gradgradcheck(f, inputs, EPS, TOL)
        .map_err(|m| TestCaseError::fail(format!("gradgradcheck {m:?}")))
}

fn matrix(rows: usize, cols: usize, lo: f64, hi: f64) -> impl Strategy<Value = Array2<f64>> {
    prop::collection::vec(lo..hi, rows * cols)
        .prop_map(move |v| Array2::from_shape_vec((rows, cols), v).expect("length matches"))
}

fn any_matrix() -> impl Strategy<Value = Array2<f64>> {
    (1..4usize, 1..4usize).prop_flat_map(|(r, c)| matrix(r, c, -2.0, 2.0))
}

/// A mask of `rows × cols` with at least one set entry per row.
fn mask(rows: usize, cols: usize) -> impl Strategy<Value = Array2<bool>> {
    prop::collection::vec(any::<bool>(), rows * cols).prop_map(move |v| {
        let mut m = Array2::from_shape_vec((rows, cols), v).expect("length matches");
        for i in 0..rows {
            m[(i, i % cols)] = true;
        }
        m
    })
}

/// A shape and a second shape that broadcasts against it.
fn broadcast_pair() -> impl Strategy<Value = (Array2<f64>, Array2<f64>)> {
    (1..4usize, 1..4usize, 0..4usize).prop_flat_map(|(r, c, kind)| {
        let (br, bc) = [(r, c), (1, c), (r, 1), (1, 1)][kind];
        (matrix(r, c, -2.0, 2.0), matrix(br, bc, -2.0, 2.0))
    })
}

fn config() -> ProptestConfig {
    ProptestConfig { cases: 24, ..ProptestConfig::default() }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn add_sub_mul_broadcast((a, b) in broadcast_pair(), swap in any::<bool>()) {
        let inputs = if swap { [b, a] } else { [a, b] };
        both(&tape_fn(|_, x| x[0] + x[1]), &inputs)?;
        both(&tape_fn(|_, x| x[0] - x[1]), &inputs)?;
        both(&tape_fn(|_, x| x[0] * x[1]), &inputs)?;
    }

    #[test]
    fn div_broadcast((a, b) in broadcast_pair(), swap in any::<bool>()) {
        // Denominators kept away from zero.
        let b = b.mapv(|v| if v >= 0.0 { v + 0.5 } else { v - 0.5 });
        let inputs = if swap { [b, a.mapv(|v| v.abs() + 0.5)] } else { [a, b] };
        both(&tape_fn(|_, x| x[0] / x[1]), &inputs)?;
    }

    #[test]
    fn unary_smooth(a in any_matrix(), c in -2.0..2.0f64) {
        both(&tape_fn(|_, x| -x[0]), std::slice::from_ref(&a))?;
        both(&tape_fn(move |_, x| x[0].scale(c)), std::slice::from_ref(&a))?;
        both(&tape_fn(move |_, x| x[0].add_scalar(c)), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].exp()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].tanh()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].square()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].sigmoid()), std::slice::from_ref(&a))?;
        let positive = a.mapv(|v| v.abs() + 0.3);
        both(&tape_fn(|_, x| x[0].ln()), std::slice::from_ref(&positive))?;
        both(&tape_fn(|_, x| x[0].sqrt()), std::slice::from_ref(&positive))?;
        both(&tape_fn(move |_, x| x[0].powf(c)), std::slice::from_ref(&positive))?;
    }

    #[test]
    fn fused_tanh_vjp_and_its_adjoint(
        (a, b, c) in (1..4usize, 1..4usize).prop_flat_map(|(r, c)| {
            (matrix(r, c, -2.0, 2.0), matrix(r, c, -0.9, 0.9), matrix(r, c, -2.0, 2.0))
        }),
        k in -2.0..2.0f64,
    ) {
        // The tanh VJP's second derivative runs through `triple`, its third through
        // `triple`'s own VJP.
        both(&tape_fn(|_, x| x[0].tanh_grad(x[1]) * x[0]), &[a.clone(), b.clone()])?;
        both(&tape_fn(move |_, x| x[0].triple(x[1], x[2], k) * x[0]), &[a.clone(), b, c.clone()])?;
        let tape = Tape::<f64>::new();
        let (x, y, z) = (tape.leaf(a.clone()), tape.leaf(a), tape.leaf(c));
        let fused = x.triple(y, z, k).value();
        let separate = (x * y * z).scale(k).value();
        prop_assert!(fused == separate, "fused {fused:?} vs three ops {separate:?}");
    }

    #[test]
    fn relu_away_from_the_kink(a in any_matrix()) {
        let a = a.mapv(|v| if v.abs() < 0.05 { 0.5 } else { v });
        // Multiplied by itself so the second derivative is not identically zero.
        both(&tape_fn(|_, x| x[0].relu() * x[0]), &[a])?;
    }

    #[test]
    fn matmul_with_transposes(
        (m, k, n) in (1..4usize, 1..4usize, 1..4usize),
        ta in any::<bool>(),
        tb in any::<bool>(),
        seed in 0..1000u32,
    ) {
        let fill = |r: usize, c: usize, s: u32| Array2::from_shape_fn((r, c), |(i, j)| {
            ((i * 13 + j * 7 + s as usize) % 17) as f64 / 8.0 - 1.0
        });
        let a = if ta { fill(k, m, seed) } else { fill(m, k, seed) };
        let b = if tb { fill(n, k, seed + 3) } else { fill(k, n, seed + 3) };
        // Squared so the second derivative involves both matmul adjoints.
        both(&tape_fn(move |_, x| x[0].matmul_t(x[1], ta, tb).square()), &[a, b])?;
    }

    #[test]
    fn linear_layer(
        (r, i, o) in (1..4usize, 1..4usize, 1..4usize),
        seed in 0..1000u32,
    ) {
        let fill = |r: usize, c: usize, s: u32| Array2::from_shape_fn((r, c), |(i, j)| {
            ((i * 5 + j * 11 + s as usize) % 19) as f64 / 9.0 - 1.0
        });
        let inputs = [fill(r, i, seed), fill(i, o, seed + 1), fill(1, o, seed + 2)];
        both(&tape_fn(|_, x| x[0].linear(x[1], x[2]).tanh()), &inputs)?;
        both(&tape_fn(|_, x| x[0].dense(x[1], x[2], Some(Activation::Tanh)).square()), &inputs)?;
        // relu: only away from the kink (finite differences straddle it otherwise).
        let z = inputs[0].dot(&inputs[1]) + &inputs[2];
        prop_assume!(z.iter().all(|v| v.abs() > 0.01));
        both(&tape_fn(|_, x| x[0].dense(x[1], x[2], Some(Activation::Relu)).square()), &inputs)?;
    }

    #[test]
    fn sparse_layer(
        (r, i, o) in (1..5usize, 1..6usize, 1..4usize),
        seed in 0..1000u32,
    ) {
        use std::sync::Arc;
        use super::sparse::SparseRows;
        let fill = |r: usize, c: usize, s: u32| Array2::from_shape_fn((r, c), |(i, j)| {
            ((i * 5 + j * 11 + s as usize) % 19) as f64 / 9.0 - 1.0
        });
        // About half the inputs zero, including whole rows sometimes.
        let x = Array2::from_shape_fn((r, i), |(a, b)| {
            let h = (a * 7 + b * 3 + seed as usize) % 5;
            if h < 2 { h as f64 * 0.75 - 1.1 } else { 0.0 }
        });
        let rows = Arc::new(SparseRows::from_dense_if_sparse(x.view(), 1.0).expect("any density"));
        let wb = [fill(i, o, seed + 1), fill(1, o, seed + 2)];
        for act in [None, Some(Activation::Tanh)] {
            let rs = rows.clone();
            both(&tape_fn(move |t, p| t.sparse_dense(&rs, p[0], p[1], act).square()), &wb)?;
        }
        // With the dense node as a parent: the gradient reaches it too (the sparse rows are
        // rebuilt from the perturbed values at each evaluation).
        let with_x = [x.clone(), wb[0].clone(), wb[1].clone()];
        both(&tape_fn(|t, p| {
            let rows = SparseRows::from_dense_if_sparse(p[0].value().view(), 1.0).expect("any");
            t.sparse_dense_of(Some(p[0]), &Arc::new(rows), p[1], p[2], Some(Activation::Tanh))
                .square()
        }), &with_x)?;
        // The products on their own (constant rows, and rows held by a node), and the sparse
        // layer against the dense one.
        let (ra, rb) = (rows.clone(), rows.clone());
        both(&tape_fn(move |t, p| t.sparse_matmul(&ra, p[0]).square()), &[fill(i, o, seed)])?;
        both(&tape_fn(move |t, p| t.sparse_t_matmul(&rb, p[0]).square()), &[fill(r, o, seed)])?;
        let rows_of = |v: &Array2<f64>| Arc::new(SparseRows::from_dense_if_sparse(v.view(), 1.0).expect("any"));
        both(&tape_fn(|t, p| t.sparse_matmul_of(Some(p[0]), &rows_of(&p[0].value()), p[1]).square()),
            &[x.clone(), fill(i, o, seed)])?;
        both(&tape_fn(|t, p| t.sparse_t_matmul_of(Some(p[0]), &rows_of(&p[0].value()), p[1]).square()),
            &[x.clone(), fill(r, o, seed)])?;
        let tape = Tape::new();
        let (w, b) = (tape.leaf(wb[0].clone()), tape.leaf(wb[1].clone()));
        let sparse = tape.sparse_dense(&rows, w, b, Some(Activation::Tanh));
        let dense = tape.leaf(x.clone()).dense(w, b, Some(Activation::Tanh));
        prop_assert!(close(&sparse.value(), &dense.value(), 1e-12));
        let gs = tape.grad(sparse.square().sum(), &[w, b]);
        let gd = tape.grad(dense.square().sum(), &[w, b]);
        for (s, d) in gs.iter().zip(&gd) {
            prop_assert!(close(&s.value(), &d.value(), 1e-12));
        }
    }

    #[test]
    fn shape_ops(a in any_matrix()) {
        let (r, c) = a.dim();
        both(&tape_fn(|_, x| x[0].t().square()), std::slice::from_ref(&a))?;
        both(&tape_fn(move |_, x| x[0].reshape((c, r)).square()), std::slice::from_ref(&a))?;
        both(&tape_fn(move |_, x| x[0].reshape((1, r * c)).exp()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].sum().square()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].sum_axis(0).square()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].sum_axis(1).square()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].mean().square()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].mean_axis(0).tanh()), std::slice::from_ref(&a))?;
        both(&tape_fn(|_, x| x[0].mean_axis(1).tanh()), std::slice::from_ref(&a))?;
        let row = a.row(0).to_owned().insert_axis(ndarray::Axis(0));
        both(&tape_fn(move |_, x| x[0].broadcast_to((3, c)).square()), &[row])?;
    }

    #[test]
    fn slice_pad_concat(a in any_matrix(), b in any_matrix(), axis in 0..2usize) {
        let (r, c) = a.dim();
        let n = if axis == 0 { r } else { c };
        let (start, len) = (n / 2, n - n / 2);
        both(&tape_fn(move |_, x| x[0].slice(axis, start, len).square()), std::slice::from_ref(&a))?;
        both(&tape_fn(move |_, x| x[0].pad(axis, 1, n + 2).exp()), std::slice::from_ref(&a))?;
        // Concatenate `a` with `b` cut to fit along the other axis.
        let b = if axis == 0 {
            Array2::from_shape_fn((b.nrows(), c), |(i, j)| b[(i, j % b.ncols())])
        } else {
            Array2::from_shape_fn((r, b.ncols()), |(i, j)| b[(i % b.nrows(), j)])
        };
        both(&tape_fn(move |t, x| t.concat(&[x[0], x[1], x[0]], axis).square()), &[a, b])?;
    }

    #[test]
    fn keep_and_select(
        (a, b, m) in (1..4usize, 1..4usize).prop_flat_map(|(r, c)| {
            (matrix(r, c, -2.0, 2.0), matrix(r, c, -2.0, 2.0), prop::collection::vec(any::<bool>(), r * c)
                .prop_map(move |v| Array2::from_shape_vec((r, c), v).expect("length matches")))
        }),
        negate in any::<bool>(),
    ) {
        let mask: Mask = Rc::new(m);
        let m1 = mask.clone();
        both(&tape_fn(move |_, x| x[0].keep(&m1, negate).square()), std::slice::from_ref(&a))?;
        both(&tape_fn(move |t, x| t.select(&mask, x[0], x[1]).exp() * x[0]), &[a, b])?;
    }

    #[test]
    fn log_softmax_masked_and_not(
        (a, m) in (1..4usize, 1..5usize).prop_flat_map(|(r, c)| (matrix(r, c, -3.0, 3.0), mask(r, c))),
    ) {
        let mask: Mask = Rc::new(m);
        both(&tape_fn(|_, x| x[0].log_softmax(None)), std::slice::from_ref(&a))?;
        let m1 = mask.clone();
        // Only the legal entries: the illegal ones are the constant MASKED_LOG_PROB.
        both(&tape_fn(move |_, x| x[0].log_softmax(Some(&m1)).keep(&m1, false)), std::slice::from_ref(&a))?;
        let m2 = mask.clone();
        // Entropy-like use: exp(logp) · logp over the legal entries.
        both(&tape_fn(move |_, x| {
            let lp = x[0].log_softmax(Some(&m2));
            (lp.exp() * lp).keep(&m2, false).sum_axis(1)
        }), &[a])?;
    }

    #[test]
    fn gather_and_scatter(
        (a, idx) in (1..4usize, 1..4usize).prop_flat_map(|(r, c)| {
            (matrix(r, c, -2.0, 2.0), prop::collection::vec(0..c, r))
        }),
    ) {
        let idx: Indices = Rc::from(idx);
        let cols = a.ncols();
        let i1 = idx.clone();
        both(&tape_fn(move |_, x| x[0].gather(&i1).square()), std::slice::from_ref(&a))?;
        let col = a.column(0).to_owned().insert_axis(ndarray::Axis(1));
        both(&tape_fn(move |_, x| x[0].scatter(&idx, cols).exp()), &[col])?;
    }

    #[test]
    fn scan_with_resets(
        (a, resets) in (1..6usize, 1..4usize).prop_flat_map(|(t, b)| {
            (matrix(t, b, -2.0, 2.0), prop::collection::vec(any::<bool>(), t * b)
                .prop_map(move |v| Array2::from_shape_vec((t, b), v).expect("length matches")))
        }),
        lambda in 0.0..1.0f64,
        reverse in any::<bool>(),
    ) {
        let resets: Mask = Rc::new(resets);
        both(&tape_fn(move |_, x| x[0].scan(lambda, &resets, reverse).square()), &[a])?;
    }
}

#[test]
fn scan_matches_the_loaded_dice_recurrence() {
    // Two sequences of length 4; the second restarts at t = 2.
    let s = Array2::from_shape_vec((4, 2), vec![1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]).unwrap();
    let mut resets = Array2::from_elem((4, 2), false);
    resets[(2, 1)] = true;
    let tape = Tape::<f64>::new();
    let w = tape.leaf(s).scan(0.5, &Rc::new(resets), false).value();
    let expected = [[1.0, 1.0], [2.5, 2.5], [4.25, 3.0], [6.125, 5.5]];
    for t in 0..4 {
        for b in 0..2 {
            assert_eq!(w[(t, b)], expected[t][b], "W[{t},{b}]");
        }
    }
}

#[test]
fn gradient_of_an_unused_input_is_zero_and_detach_stops_gradients() {
    let tape = Tape::<f64>::new();
    let x = tape.leaf(Array2::from_elem((2, 2), 3.0));
    let unused = tape.leaf(Array2::from_elem((1, 3), 1.0));
    let y = (x * x.detach()).sum();
    let g = tape.grad(y, &[x, unused]);
    assert_eq!(*g[0].value(), Array2::from_elem((2, 2), 3.0));
    assert_eq!(*g[1].value(), Array2::<f64>::zeros((1, 3)));
}

/// DiCE's magic box has value 1 and reproduces the score in every derivative:
/// `∂□(f)/∂x = □(f)·f'` and `∂²□(f)/∂x² = □(f)·(f'² + f'')`. Finite differences cannot see
/// this (they perturb the detached copy too), so it is checked in closed form for `f = x²`.
#[test]
fn magic_box_derivatives() {
    let tape = Tape::<f64>::new();
    let x = tape.scalar(1.5);
    let b = x.square().magic_box();
    let d1 = tape.grad(b, &[x])[0];
    let d2 = tape.grad(d1, &[x])[0];
    assert_eq!(b.item(), 1.0);
    assert_eq!(d1.item(), 3.0);
    assert_eq!(d2.item(), 9.0 + 2.0);
}

#[test]
fn vjp_with_a_tensor_seed_and_nan_logits_show() {
    let tape = Tape::<f64>::new();
    let x = tape.leaf(ndarray::array![[1.0, 2.0], [3.0, 4.0]]);
    let y = x.square();
    let seed = tape.leaf(ndarray::array![[1.0, 0.0], [0.5, -1.0]]);
    let g = tape.vjp(&[y], &[seed], &[x])[0].value();
    assert_eq!(*g, ndarray::array![[2.0, 0.0], [3.0, -8.0]]);
    // A NaN logit must not be hidden as a masked action.
    let bad = tape.leaf(ndarray::array![[0.0, f64::NAN]]).log_softmax(None).value();
    assert!(bad.iter().all(|v| v.is_nan()));
}

#[test]
fn third_derivative_of_a_cube() {
    let tape = Tape::<f64>::new();
    let x = tape.leaf(Array2::from_elem((1, 1), 2.0));
    let y = x * x * x;
    let d1 = tape.grad(y, &[x])[0];
    let d2 = tape.grad(d1, &[x])[0];
    let d3 = tape.grad(d2, &[x])[0];
    assert_eq!((d1.item(), d2.item(), d3.item()), (12.0, 12.0, 6.0));
}

#[test]
fn backward_over_a_deep_chain_does_not_recurse() {
    let tape = Tape::<f32>::new();
    let x = tape.scalar(1.0);
    let mut y = x;
    for _ in 0..200_000 {
        y = y.add_scalar(1.0);
    }
    assert_eq!(tape.grad(y, &[x])[0].item(), 1.0);
}

/// One exact-gradient lookahead step of player 1 in a 2×2 game, then the derivative of
/// player 2's outer objective with respect to player 2's logits, against the closed form
///
/// `dJ2/dφ = Jq Bᵀ p' + α · Jq Aᵀ Jp(θ) Jp(θ') B q`
///
/// where `p = softmax(θ)`, `q = softmax(φ)`, `J1 = pᵀ A q`, `θ' = θ + α ∇θ J1`,
/// `J2 = p(θ')ᵀ B q`, and `Jp = diag(p) − p pᵀ` is the softmax Jacobian (symmetric). It follows
/// from the chain rule: `∂θ'/∂φ = α Jp(θ) A Jq`, `∂J2/∂θ' = Jp(θ') B q`, `∂J2/∂φ = Jq Bᵀ p'`.
#[test]
fn closed_form_second_order_in_a_two_by_two_game() {
    use ndarray::{arr1, arr2, Array1};
    let a = arr2(&[[1.0, -0.5], [0.25, 2.0]]);
    let b = arr2(&[[-1.0, 3.0], [0.5, -2.0]]);
    let (theta, phi, alpha) = (arr1(&[0.3, -0.7]), arr1(&[-0.2, 0.9]), 0.8);

    let softmax = |z: &Array1<f64>| {
        let e = z.mapv(f64::exp);
        &e / e.sum()
    };
    let jac = |p: &Array1<f64>| {
        Array2::from_diag(p)
            - p.clone().insert_axis(ndarray::Axis(1)).dot(&p.clone().insert_axis(ndarray::Axis(0)))
    };
    let (p, q) = (softmax(&theta), softmax(&phi));
    let (jp, jq) = (jac(&p), jac(&q));
    let theta2 = &theta + &(jp.dot(&a.dot(&q)) * alpha);
    let p2 = softmax(&theta2);
    let jp2 = jac(&p2);
    let expected =
        jq.dot(&b.t().dot(&p2)) + jq.dot(&a.t().dot(&jp.dot(&jp2.dot(&b.dot(&q))))) * alpha;

    let tape = Tape::<f64>::new();
    let th = tape.leaf(theta.insert_axis(ndarray::Axis(0)));
    let ph = tape.leaf(phi.insert_axis(ndarray::Axis(0)));
    let (am, bm) = (tape.leaf(a), tape.leaf(b));
    let probs = |z| super::Var::log_softmax(z, None).exp();
    let j1 = probs(th).matmul(am).matmul_t(probs(ph), false, true);
    let g = tape.grad(j1, &[th])[0];
    let th2 = th + g.scale(alpha);
    let j2 = probs(th2).matmul(bm).matmul_t(probs(ph), false, true);
    let d = tape.grad(j2, &[ph])[0].value();
    for k in 0..2 {
        assert!(
            (d[(0, k)] - expected[k]).abs() < 1e-13,
            "dJ2/dφ[{k}] = {} vs {}",
            d[(0, k)],
            expected[k]
        );
    }
}

/// `rows_all_equal` tells a matrix game's batch (every row bit-identical) from any other.
#[test]
fn rows_all_equal_compares_bits() {
    use super::kernels::rows_all_equal;
    let x = Array2::from_shape_fn((4, 3), |(_, j)| j as f32 * 0.5);
    assert!(rows_all_equal(x.view()));
    let mut y = x.clone();
    y[(3, 2)] += 1e-7;
    assert!(!rows_all_equal(y.view()));
    assert!(!rows_all_equal(x.slice(ndarray::s![0..1, ..])), "one row is no batch");
    let mut z = Array2::<f32>::zeros((3, 2));
    z[(2, 1)] = -0.0;
    assert!(!rows_all_equal(z.view()), "-0.0 and 0.0 differ");
}
