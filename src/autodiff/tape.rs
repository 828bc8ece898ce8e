//! The tape: an append-only list of nodes with eager values, and the reverse sweep that turns
//! it into gradients which are themselves on the tape.

use std::cell::{Ref, RefCell};
use std::fmt;
use std::rc::Rc;
use std::sync::Arc;

use ndarray::{Array2, Axis};

use super::kernels::{self, Activation};
use super::pool;
use super::sparse::{self, SparseRows};
use super::Real;

mod ops;

/// A legal-action (or any boolean) mask, shared between the ops that use it.
pub type Mask = Rc<Array2<bool>>;

/// One index per row (for example the action each row took), shared between ops.
pub type Indices = Rc<[usize]>;

/// How a node was computed from its parents (`usize` fields are parent node ids).
#[derive(Clone)]
enum Op<F> {
    Leaf,
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Neg(usize),
    Scale(usize, F),
    AddScalar(usize),
    MatMul {
        a: usize,
        b: usize,
        ta: bool,
        tb: bool,
    },
    Dense {
        x: usize,
        w: usize,
        b: usize,
        act: Option<Activation>,
    },
    /// `act(X·w + b)` for sparse rows `X`; `x` is the dense node holding the same values, when
    /// there is one (a gradient with respect to it is then possible).
    SparseDense {
        x: Option<usize>,
        rows: Arc<SparseRows<F>>,
        w: usize,
        b: usize,
        act: Option<Activation>,
    },
    /// `X·a` for sparse rows `X` (held densely by node `x` when there is one).
    SparseMatMul {
        x: Option<usize>,
        rows: Arc<SparseRows<F>>,
        a: usize,
    },
    /// `Xᵀ·g` for sparse rows `X` (held densely by node `x` when there is one).
    SparseTMatMul {
        x: Option<usize>,
        rows: Arc<SparseRows<F>>,
        g: usize,
    },
    Transpose(usize),
    Reshape(usize),
    BroadcastTo(usize),
    SumTo(usize),
    Exp(usize),
    Log(usize),
    Tanh(usize),
    Relu(usize),
    Sqrt(usize),
    Square(usize),
    Powf(usize, F),
    TanhGrad {
        g: usize,
        y: usize,
    },
    /// `((a ⊙ b) ⊙ c) · scale`, all three the same shape (the tanh VJP's own adjoint).
    Triple {
        a: usize,
        b: usize,
        c: usize,
        scale: F,
    },
    ReluGrad {
        g: usize,
        x: usize,
    },
    Keep {
        a: usize,
        mask: Mask,
        negate: bool,
    },
    LogSoftmax {
        a: usize,
        mask: Option<Mask>,
    },
    LogSoftmaxGrad {
        g: usize,
        y: usize,
        mask: Option<Mask>,
    },
    Gather {
        a: usize,
        idx: Indices,
    },
    Scatter {
        a: usize,
        idx: Indices,
    },
    Slice {
        a: usize,
        axis: usize,
        start: usize,
    },
    Pad {
        a: usize,
        axis: usize,
        start: usize,
    },
    Concat {
        parts: Rc<[usize]>,
        axis: usize,
    },
    Scan {
        a: usize,
        lambda: F,
        resets: Mask,
        reverse: bool,
    },
}

impl<F> Op<F> {
    /// Call `f` on each parent id.
    fn for_each_parent(&self, mut f: impl FnMut(usize)) {
        use Op::*;
        match self {
            Leaf => {}
            Add(a, b) | Sub(a, b) | Mul(a, b) | Div(a, b) => {
                f(*a);
                f(*b)
            }
            MatMul { a, b, .. } => {
                f(*a);
                f(*b)
            }
            Dense { x, w, b, .. } => {
                f(*x);
                f(*w);
                f(*b)
            }
            SparseDense { x, w, b, .. } => {
                if let Some(x) = x {
                    f(*x);
                }
                f(*w);
                f(*b)
            }
            SparseMatMul { x, a: y, .. } | SparseTMatMul { x, g: y, .. } => {
                if let Some(x) = x {
                    f(*x);
                }
                f(*y)
            }
            TanhGrad { g, y } | LogSoftmaxGrad { g, y, .. } => {
                f(*g);
                f(*y)
            }
            ReluGrad { g, x } => {
                f(*g);
                f(*x)
            }
            Triple { a, b, c, .. } => {
                f(*a);
                f(*b);
                f(*c)
            }
            Concat { parts, .. } => parts.iter().for_each(|&p| f(p)),
            Neg(a)
            | Scale(a, _)
            | AddScalar(a)
            | Transpose(a)
            | Reshape(a)
            | BroadcastTo(a)
            | SumTo(a)
            | Exp(a)
            | Log(a)
            | Tanh(a)
            | Relu(a)
            | Sqrt(a)
            | Square(a)
            | Powf(a, _) => f(*a),
            Keep { a, .. }
            | LogSoftmax { a, .. }
            | Gather { a, .. }
            | Scatter { a, .. }
            | Slice { a, .. }
            | Pad { a, .. }
            | Scan { a, .. } => f(*a),
        }
    }
}

struct Node<F> {
    /// Shared (`Arc`) so that a value kept outside the tape (a rollout's forward pass) can be
    /// a node's value without a copy.
    value: Arc<Array2<F>>,
    op: Op<F>,
}

/// An append-only record of tensor computations with their values (eager evaluation).
///
/// Node ids grow with every op, so they are already a topological order: [`Tape::grad`] is a
/// single reverse sweep, without recursion, over the nodes between the inputs and the output.
/// Gradients are computed with the same ops, so they are on the tape and can be
/// differentiated again (create-graph is always on). A tape is cheap: make one per update.
pub struct Tape<F: Real> {
    nodes: RefCell<Vec<Node<F>>>,
}

impl<F: Real> Default for Tape<F> {
    fn default() -> Self {
        Self::new()
    }
}

impl<F: Real> Drop for Tape<F> {
    /// Hand the buffers no one else holds back to the pool for the next tape.
    fn drop(&mut self) {
        for node in self.nodes.get_mut().drain(..) {
            if let Ok(value) = Arc::try_unwrap(node.value) {
                pool::recycle(value);
            }
        }
    }
}

impl<F: Real> fmt::Debug for Tape<F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Tape({} nodes)", self.nodes.borrow().len())
    }
}

/// A tensor on a [`Tape`]: a cheap copyable handle (tape reference + node id).
///
/// Arithmetic operators (`+ - * /`, unary `-`) broadcast like NumPy on 2-D shapes; `var * c`
/// with a scalar `c` scales.
#[derive(Clone, Copy)]
pub struct Var<'t, F: Real> {
    tape: &'t Tape<F>,
    id: usize,
}

impl<F: Real> fmt::Debug for Var<'_, F> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Var#{} {:?}", self.id, self.shape())
    }
}

impl<F: Real> Tape<F> {
    /// An empty tape.
    pub fn new() -> Self {
        Tape { nodes: RefCell::new(Vec::new()) }
    }

    /// Number of nodes recorded so far.
    pub fn len(&self) -> usize {
        self.nodes.borrow().len()
    }

    /// Whether nothing has been recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn push(&self, value: Array2<F>, op: Op<F>) -> Var<'_, F> {
        self.push_rc(Arc::new(value), op)
    }

    fn push_rc(&self, value: Arc<Array2<F>>, op: Op<F>) -> Var<'_, F> {
        let mut nodes = self.nodes.borrow_mut();
        nodes.push(Node { value, op });
        Var { tape: self, id: nodes.len() - 1 }
    }

    fn value(&self, id: usize) -> Arc<Array2<F>> {
        self.nodes.borrow()[id].value.clone()
    }

    fn var(&self, id: usize) -> Var<'_, F> {
        Var { tape: self, id }
    }

    /// A new input (parameter, observation, constant): a leaf that gradients can be taken
    /// with respect to.
    pub fn leaf(&self, value: Array2<F>) -> Var<'_, F> {
        self.push(value, Op::Leaf)
    }

    /// A leaf sharing an existing value without copying it.
    pub fn leaf_shared(&self, value: Arc<Array2<F>>) -> Var<'_, F> {
        self.push_rc(value, Op::Leaf)
    }

    /// A `1 × 1` leaf.
    pub fn scalar(&self, value: F) -> Var<'_, F> {
        self.leaf(Array2::from_elem((1, 1), value))
    }

    /// A leaf of zeros.
    pub fn zeros(&self, shape: (usize, usize)) -> Var<'_, F> {
        self.leaf(Array2::zeros(shape))
    }

    /// `a` where `mask`, `b` elsewhere (all three the same shape). Differentiable in `a`, `b`.
    pub fn select<'t>(&'t self, mask: &Mask, a: Var<'t, F>, b: Var<'t, F>) -> Var<'t, F> {
        a.keep(mask, false) + b.keep(mask, true)
    }

    /// Concatenate along `axis` (0: stack rows, 1: side by side).
    pub fn concat<'t>(&'t self, parts: &[Var<'t, F>], axis: usize) -> Var<'t, F> {
        assert!(!parts.is_empty() && axis < 2, "concat: need parts and axis 0 or 1");
        let values: Vec<_> = parts.iter().map(|p| p.value()).collect();
        let views: Vec<_> = values.iter().map(|v| v.view()).collect();
        let out = match ndarray::concatenate(Axis(axis), &views) {
            Ok(out) => out,
            Err(e) => panic!(
                "concat: {e} (shapes {:?})",
                parts.iter().map(|p| p.shape()).collect::<Vec<_>>()
            ),
        };
        let ids: Rc<[usize]> = parts.iter().map(|p| p.id).collect();
        self.push(out, Op::Concat { parts: ids, axis })
    }

    /// The dense layer `act(X·w + b)` on constant sparse rows `X` (the data a first layer
    /// reads): the cost is proportional to `X`'s non-zeros, and no gradient flows to `X`.
    pub fn sparse_dense<'t>(
        &'t self,
        rows: &Arc<SparseRows<F>>,
        w: Var<'t, F>,
        b: Var<'t, F>,
        act: Option<Activation>,
    ) -> Var<'t, F> {
        self.sparse_dense_of(None, rows, w, b, act)
    }

    /// [`Tape::sparse_dense`] where node `x` holds `rows` densely, so that a gradient with
    /// respect to `x` can still be taken.
    pub(crate) fn sparse_dense_of<'t>(
        &'t self,
        x: Option<Var<'t, F>>,
        rows: &Arc<SparseRows<F>>,
        w: Var<'t, F>,
        b: Var<'t, F>,
        act: Option<Activation>,
    ) -> Var<'t, F> {
        if let Some(x) = x {
            assert_eq!(x.shape(), rows.dim(), "sparse_dense: dense input vs its sparse rows");
        }
        let mut out = pool::uninit((0, 0));
        {
            let (wv, bv) = (w.borrow_value(), b.borrow_value());
            sparse::dense_into(rows.view(), wv.view(), Some(bv.view()), act, &mut out);
        }
        let op = Op::SparseDense { x: x.map(|x| x.id), rows: rows.clone(), w: w.id, b: b.id, act };
        self.push(out, op)
    }

    /// [`Tape::sparse_dense`] whose value is already known: `value` is what the same kernel
    /// gave on the same rows at bit-equal values of `w` and `b` (a tape-free pass over them),
    /// shared, not copied. The node, and so every derivative through it, is the one
    /// `sparse_dense` records; only the product is not computed again.
    pub(crate) fn sparse_dense_known<'t>(
        &'t self,
        rows: &Arc<SparseRows<F>>,
        w: Var<'t, F>,
        b: Var<'t, F>,
        act: Option<Activation>,
        value: &Arc<Array2<F>>,
    ) -> Var<'t, F> {
        assert_eq!(
            value.dim(),
            (rows.nrows(), w.shape().1),
            "sparse_dense_known: value vs rows and weight"
        );
        self.push_rc(
            value.clone(),
            Op::SparseDense { x: None, rows: rows.clone(), w: w.id, b: b.id, act },
        )
    }

    /// `X·a` for constant sparse rows `X` (differentiable in `a`).
    pub fn sparse_matmul<'t>(&'t self, rows: &Arc<SparseRows<F>>, a: Var<'t, F>) -> Var<'t, F> {
        self.sparse_matmul_of(None, rows, a)
    }

    /// [`Tape::sparse_matmul`] where node `x` holds `rows` densely (differentiable in both).
    pub(crate) fn sparse_matmul_of<'t>(
        &'t self,
        x: Option<Var<'t, F>>,
        rows: &Arc<SparseRows<F>>,
        a: Var<'t, F>,
    ) -> Var<'t, F> {
        let out = sparse::matmul(rows.view(), a.borrow_value().view());
        self.push(out, Op::SparseMatMul { x: x.map(|x| x.id), rows: rows.clone(), a: a.id })
    }

    /// `Xᵀ·g` for constant sparse rows `X` (differentiable in `g`): the weight gradient of
    /// [`Tape::sparse_dense`].
    pub fn sparse_t_matmul<'t>(&'t self, rows: &Arc<SparseRows<F>>, g: Var<'t, F>) -> Var<'t, F> {
        self.sparse_t_matmul_of(None, rows, g)
    }

    /// [`Tape::sparse_t_matmul`] where node `x` holds `rows` densely (differentiable in both).
    pub(crate) fn sparse_t_matmul_of<'t>(
        &'t self,
        x: Option<Var<'t, F>>,
        rows: &Arc<SparseRows<F>>,
        g: Var<'t, F>,
    ) -> Var<'t, F> {
        let out = sparse::t_matmul(rows.view(), g.borrow_value().view());
        self.push(out, Op::SparseTMatMul { x: x.map(|x| x.id), rows: rows.clone(), g: g.id })
    }

    /// Gradients of the scalar (`1 × 1`) `y` with respect to each of `xs`, as tensors on this
    /// tape (differentiable again). An `x` that `y` does not depend on gets zeros.
    pub fn grad<'t>(&'t self, y: Var<'t, F>, xs: &[Var<'t, F>]) -> Vec<Var<'t, F>> {
        assert_eq!(y.shape(), (1, 1), "grad: output must be 1 × 1 (use vjp otherwise)");
        let seed = self.scalar(F::one());
        self.vjp(&[y], &[seed], xs)
    }

    /// Vector-Jacobian products: `Σ_k seeds_k · ∂ys_k/∂x` for each `x` in `xs`, on the tape.
    pub fn vjp<'t>(
        &'t self,
        ys: &[Var<'t, F>],
        seeds: &[Var<'t, F>],
        xs: &[Var<'t, F>],
    ) -> Vec<Var<'t, F>> {
        assert_eq!(ys.len(), seeds.len(), "vjp: one seed per output");
        for (y, s) in ys.iter().zip(seeds) {
            assert_eq!(y.shape(), s.shape(), "vjp: seed shape differs from output shape");
        }
        let Some(lo) = xs.iter().map(|x| x.id).min() else { return Vec::new() };
        let hi = ys.iter().map(|y| y.id + 1).max().unwrap_or(lo).max(lo);
        let n = hi - lo;
        // Which nodes depend on some x: only their adjoints are ever computed.
        let mut reach = vec![false; n];
        for x in xs {
            if x.id < hi {
                reach[x.id - lo] = true;
            }
        }
        {
            let nodes = self.nodes.borrow();
            for i in lo..hi {
                if reach[i - lo] {
                    continue;
                }
                let mut r = false;
                nodes[i].op.for_each_parent(|p| r |= p >= lo && reach[p - lo]);
                reach[i - lo] = r;
            }
        }
        let mut adj: Vec<Option<Var<'t, F>>> = vec![None; n];
        let accumulate = |adj: &mut Vec<Option<Var<'t, F>>>, id: usize, g: Var<'t, F>| {
            let slot = &mut adj[id - lo];
            *slot = Some(match *slot {
                Some(prev) => prev + g,
                None => g,
            });
        };
        for (y, s) in ys.iter().zip(seeds) {
            if y.id >= lo && reach[y.id - lo] {
                accumulate(&mut adj, y.id, *s);
            }
        }
        for i in (lo..hi).rev() {
            let Some(g) = adj[i - lo] else { continue };
            if !reach[i - lo] {
                continue;
            }
            let op = self.nodes.borrow()[i].op.clone();
            let need = |p: usize| p >= lo && reach[p - lo];
            let mut contributions: Vec<(usize, Var<'t, F>)> = Vec::new();
            self.node_vjp(&op, self.var(i), g, &need, &mut |p, v| contributions.push((p, v)));
            for (p, v) in contributions {
                accumulate(&mut adj, p, v);
            }
        }
        xs.iter()
            .map(|x| match x.id.checked_sub(lo).and_then(|k| adj.get(k).copied().flatten()) {
                Some(g) => g,
                None => self.zeros(x.shape()),
            })
            .collect()
    }

    /// A dense layer's adjoint before its activation, `gz`, from the adjoint `g` of its
    /// output `out`; with a tanh and a bias gradient to take (`bias_needed`), also the
    /// bias gradient's value, summed in the same pass over memory as `gz` is written (the
    /// bits of `sum_to`, which [`bias_gradient`] then records).
    fn pre_activation_adjoint<'t>(
        &'t self,
        g: Var<'t, F>,
        out: Var<'t, F>,
        act: Option<Activation>,
        b: Var<'t, F>,
        bias_needed: bool,
    ) -> (Var<'t, F>, Option<Array2<F>>) {
        match act {
            None => (g, None),
            Some(Activation::Tanh) if bias_needed && b.shape() == (1, g.shape().1) => {
                g.tanh_grad_summed(out)
            }
            Some(Activation::Tanh) => (g.tanh_grad(out), None),
            // out > 0 exactly where the pre-activation is > 0.
            Some(Activation::Relu) => (g.relu_grad(out), None),
        }
    }

    /// The adjoint contributions of one node to its parents, written with tape ops.
    fn node_vjp<'t>(
        &'t self,
        op: &Op<F>,
        out: Var<'t, F>,
        g: Var<'t, F>,
        need: &dyn Fn(usize) -> bool,
        emit: &mut dyn FnMut(usize, Var<'t, F>),
    ) {
        use Op::*;
        let v = |id: usize| self.var(id);
        let mut give = |p: usize, f: &dyn Fn() -> Var<'t, F>| {
            if need(p) {
                emit(p, f());
            }
        };
        match op {
            Leaf => {}
            Add(a, b) => {
                give(*a, &|| g.sum_to(v(*a).shape()));
                give(*b, &|| g.sum_to(v(*b).shape()));
            }
            Sub(a, b) => {
                give(*a, &|| g.sum_to(v(*a).shape()));
                give(*b, &|| (-g).sum_to(v(*b).shape()));
            }
            Mul(a, b) => {
                give(*a, &|| (g * v(*b)).sum_to(v(*a).shape()));
                give(*b, &|| (g * v(*a)).sum_to(v(*b).shape()));
            }
            Div(a, b) => {
                give(*a, &|| (g / v(*b)).sum_to(v(*a).shape()));
                give(*b, &|| (-((g * out) / v(*b))).sum_to(v(*b).shape()));
            }
            Neg(a) => give(*a, &|| -g),
            Scale(a, c) => give(*a, &|| g.scale(*c)),
            AddScalar(a) => give(*a, &|| g),
            MatMul { a, b, ta, tb } => {
                let (av, bv) = (v(*a), v(*b));
                give(*a, &|| match (ta, tb) {
                    (false, false) => g.matmul_t(bv, false, true),
                    (false, true) => g.matmul_t(bv, false, false),
                    (true, false) => bv.matmul_t(g, false, true),
                    (true, true) => bv.matmul_t(g, true, true),
                });
                give(*b, &|| match (ta, tb) {
                    (false, false) => av.matmul_t(g, true, false),
                    (true, false) => av.matmul_t(g, false, false),
                    (false, true) => g.matmul_t(av, true, false),
                    (true, true) => g.matmul_t(av, true, true),
                });
            }
            Dense { x, w, b, act } => {
                if !(need(*x) || need(*w) || need(*b)) {
                    return;
                }
                // The adjoint before the activation, shared by all three parents.
                let (gz, bias_sum) = self.pre_activation_adjoint(g, out, *act, v(*b), need(*b));
                give(*x, &|| gz.matmul_t(v(*w), false, true));
                give(*w, &|| v(*x).matmul_t(gz, true, false));
                give(*b, &|| bias_gradient(gz, v(*b), &bias_sum));
            }
            SparseDense { x, rows, w, b, act } => {
                if !(x.is_some_and(need) || need(*w) || need(*b)) {
                    return;
                }
                let (gz, bias_sum) = self.pre_activation_adjoint(g, out, *act, v(*b), need(*b));
                if let Some(x) = x {
                    give(*x, &|| gz.matmul_t(v(*w), false, true));
                }
                // Xᵀ·gz still depends on x (when x is a node) for later derivatives.
                let xv = x.map(v);
                give(*w, &|| self.sparse_t_matmul_of(xv, rows, gz));
                give(*b, &|| bias_gradient(gz, v(*b), &bias_sum));
            }
            SparseMatMul { x, rows, a } => {
                let xv = x.map(v);
                if let Some(x) = x {
                    give(*x, &|| g.matmul_t(v(*a), false, true));
                }
                give(*a, &|| self.sparse_t_matmul_of(xv, rows, g));
            }
            SparseTMatMul { x, rows, g: gi } => {
                let xv = x.map(v);
                if let Some(x) = x {
                    give(*x, &|| v(*gi).matmul_t(g, false, true));
                }
                give(*gi, &|| self.sparse_matmul_of(xv, rows, g));
            }
            Transpose(a) => give(*a, &|| g.t()),
            Reshape(a) => give(*a, &|| g.reshape(v(*a).shape())),
            BroadcastTo(a) => give(*a, &|| g.sum_to(v(*a).shape())),
            SumTo(a) => give(*a, &|| g.broadcast_to(v(*a).shape())),
            Exp(a) => give(*a, &|| g * out),
            Log(a) => give(*a, &|| g / v(*a)),
            Tanh(a) => give(*a, &|| g.tanh_grad(out)),
            Relu(a) => give(*a, &|| g.relu_grad(v(*a))),
            Sqrt(a) => give(*a, &|| (g / out).scale(F::of(0.5))),
            Square(a) => give(*a, &|| (g * v(*a)).scale(F::of(2.0))),
            Powf(a, p) => give(*a, &|| g * v(*a).powf(*p - F::one()).scale(*p)),
            TanhGrad { g: gi, y } => {
                give(*gi, &|| g.tanh_grad(v(*y)));
                // One fused pass with the rounding of `(g ⊙ gi ⊙ y) · −2` in three ops.
                give(*y, &|| g.triple(v(*gi), v(*y), F::of(-2.0)));
            }
            Triple { a, b, c, scale } => {
                give(*a, &|| g.triple(v(*b), v(*c), *scale));
                give(*b, &|| g.triple(v(*a), v(*c), *scale));
                give(*c, &|| g.triple(v(*a), v(*b), *scale));
            }
            ReluGrad { g: gi, x } => {
                // The relu derivative is piecewise constant: nothing flows to x.
                give(*gi, &|| g.relu_grad(v(*x)));
            }
            Keep { a, mask, negate } => give(*a, &|| g.keep(mask, *negate)),
            LogSoftmax { a, mask } => give(*a, &|| g.log_softmax_grad(out, mask.as_ref())),
            LogSoftmaxGrad { g: gi, y, mask } => {
                let probs = || {
                    let p = v(*y).exp();
                    match mask {
                        Some(m) => p.keep(m, false),
                        None => p,
                    }
                };
                give(*gi, &|| {
                    let p = probs();
                    let rows = (g.shape().0, 1);
                    let d = g - (g * p).sum_to(rows);
                    match mask {
                        Some(m) => d.keep(m, false),
                        None => d,
                    }
                });
                give(*y, &|| {
                    let p = probs();
                    let rows = (g.shape().0, 1);
                    let gm = match mask {
                        Some(m) => v(*gi).keep(m, false),
                        None => v(*gi),
                    };
                    -(g * p * gm.sum_to(rows))
                });
            }
            Gather { a, idx } => give(*a, &|| g.scatter(idx, v(*a).shape().1)),
            Scatter { a, idx } => give(*a, &|| g.gather(idx)),
            Slice { a, axis, start } => {
                give(*a, &|| g.pad(*axis, *start, v(*a).shape_along(*axis)));
            }
            Pad { a, axis, start } => {
                give(*a, &|| g.slice(*axis, *start, v(*a).shape_along(*axis)));
            }
            Concat { parts, axis } => {
                let mut offset = 0;
                for &p in parts.iter() {
                    let len = v(p).shape_along(*axis);
                    give(p, &|| g.slice(*axis, offset, len));
                    offset += len;
                }
            }
            Scan { a, lambda, resets, reverse } => {
                give(*a, &|| g.scan(*lambda, resets, !reverse));
            }
        }
    }
}

/// A dense layer's bias gradient `gz.sum_to(b.shape())`, recorded from `known` where the
/// pass that wrote `gz` already summed it.
fn bias_gradient<'t, F: Real>(
    gz: Var<'t, F>,
    b: Var<'t, F>,
    known: &Option<Array2<F>>,
) -> Var<'t, F> {
    match known {
        Some(sums) if sums.dim() == b.shape() => gz.sum_to_known(sums.clone()),
        _ => gz.sum_to(b.shape()),
    }
}
