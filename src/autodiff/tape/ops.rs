//! The differentiable operations of [`Var`]: each pushes its forward value and its [`Op`] onto
//! the tape, whose reverse sweep (in the parent module) differentiates it with taped ops.

use super::*;

impl<'t, F: Real> Var<'t, F> {
    /// The tape this tensor lives on.
    pub fn tape(&self) -> &'t Tape<F> {
        self.tape
    }

    /// The node id (its position on the tape).
    pub fn id(&self) -> usize {
        self.id
    }

    /// The value (shared, not copied).
    pub fn value(&self) -> Arc<Array2<F>> {
        self.tape.value(self.id)
    }

    /// Borrow the value without touching its reference count. Do not record ops on the tape
    /// while holding the borrow.
    pub fn borrow_value(&self) -> Ref<'t, Array2<F>> {
        Ref::map(self.tape.nodes.borrow(), |n| &*n[self.id].value)
    }

    /// `(rows, cols)`.
    pub fn shape(&self) -> (usize, usize) {
        self.tape.nodes.borrow()[self.id].value.dim()
    }

    pub(super) fn shape_along(&self, axis: usize) -> usize {
        let (r, c) = self.shape();
        if axis == 0 {
            r
        } else {
            c
        }
    }

    /// The single value of a `1 × 1` tensor.
    pub fn item(&self) -> F {
        let v = self.borrow_value();
        assert_eq!(v.dim(), (1, 1), "item: tensor is {:?}, not 1 × 1", v.dim());
        v[(0, 0)]
    }

    fn unary(self, f: impl Fn(F) -> F, op: Op<F>) -> Self {
        let out = kernels::unary(self.borrow_value().view(), f);
        self.tape.push(out, op)
    }

    fn binary(self, other: Self, name: &str, f: impl Fn(F, F) -> F, op: Op<F>) -> Self {
        let out = {
            let (a, b) = (self.borrow_value(), other.borrow_value());
            kernels::binary(name, a.view(), b.view(), f)
        };
        self.tape.push(out, op)
    }

    /// The same value with no gradient flowing back (stop-gradient): a new leaf.
    pub fn detach(self) -> Self {
        self.tape.leaf_shared(self.value())
    }

    /// `self · c` for a constant `c`.
    pub fn scale(self, c: F) -> Self {
        self.unary(|x| x * c, Op::Scale(self.id, c))
    }

    /// `self + c` for a constant `c`.
    pub fn add_scalar(self, c: F) -> Self {
        self.unary(|x| x + c, Op::AddScalar(self.id))
    }

    /// Matrix product `self · b`.
    pub fn matmul(self, b: Self) -> Self {
        self.matmul_t(b, false, false)
    }

    /// Matrix product with either side transposed (`ta`: use `selfᵀ`, `tb`: use `bᵀ`), with no
    /// transposed copy made.
    pub fn matmul_t(self, b: Self, ta: bool, tb: bool) -> Self {
        let out = {
            let (av, bv) = (self.borrow_value(), b.borrow_value());
            kernels::matmul(av.view(), bv.view(), ta, tb)
        };
        self.tape.push(out, Op::MatMul { a: self.id, b: b.id, ta, tb })
    }

    /// The fused dense layer `self · w + b` (`b` is `1 × out`), the same kernel as the
    /// tape-free forward pass.
    pub fn linear(self, w: Self, b: Self) -> Self {
        self.dense(w, b, None)
    }

    /// The fused dense layer `act(self · w + b)`: one output buffer, activation applied in
    /// place, and a fused backward pass. The same kernel as the tape-free forward pass.
    pub fn dense(self, w: Self, b: Self, act: Option<Activation>) -> Self {
        let mut out;
        {
            let (x, wv, bv) = (self.borrow_value(), w.borrow_value(), b.borrow_value());
            out = pool::uninit((x.nrows(), wv.ncols()));
            kernels::dense_into(x.view(), wv.view(), bv.view(), act, &mut out);
        }
        self.tape.push(out, Op::Dense { x: self.id, w: w.id, b: b.id, act })
    }

    /// [`Var::dense`] whose value is already known: `value` is what the same kernel gave on
    /// bit-equal inputs (a tape-free pass), shared, not copied. The node and its derivatives
    /// are the ones `dense` records; only the product is not computed again.
    pub(crate) fn dense_known(
        self,
        w: Self,
        b: Self,
        act: Option<Activation>,
        value: &Arc<Array2<F>>,
    ) -> Self {
        assert_eq!(value.dim(), (self.shape().0, w.shape().1), "dense_known: value vs x and w");
        self.tape.push_rc(value.clone(), Op::Dense { x: self.id, w: w.id, b: b.id, act })
    }

    /// Transpose.
    pub fn t(self) -> Self {
        let out = {
            let v = self.borrow_value();
            let mut out = pool::uninit((v.ncols(), v.nrows()));
            out.assign(&v.t());
            out
        };
        self.tape.push(out, Op::Transpose(self.id))
    }

    /// Reshape (row-major order) to `shape`, which must hold the same number of elements.
    pub fn reshape(self, shape: (usize, usize)) -> Self {
        let out = {
            let v = self.borrow_value();
            assert_eq!(v.len(), shape.0 * shape.1, "reshape: {:?} to {shape:?}", v.dim());
            let mut out = pool::uninit(shape);
            // Both iterate in logical row-major order.
            out.iter_mut().zip(v.iter()).for_each(|(o, &x)| *o = x);
            out
        };
        self.tape.push(out, Op::Reshape(self.id))
    }

    /// Broadcast (materialized) to `shape`.
    pub fn broadcast_to(self, shape: (usize, usize)) -> Self {
        if self.shape() == shape {
            return self;
        }
        let out = kernels::broadcast_to(self.borrow_value().view(), shape);
        self.tape.push(out, Op::BroadcastTo(self.id))
    }

    /// Sum down to `shape` (`1 × 1`, `1 × cols`, `rows × 1` or the same shape).
    pub fn sum_to(self, shape: (usize, usize)) -> Self {
        if self.shape() == shape {
            return self;
        }
        let out = kernels::sum_to(self.borrow_value().view(), shape);
        self.tape.push(out, Op::SumTo(self.id))
    }

    /// Sum of all elements (`1 × 1`).
    pub fn sum(self) -> Self {
        self.sum_to((1, 1))
    }

    /// Sum over `axis`, keeping it with length 1 (axis 0 → `1 × cols`, axis 1 → `rows × 1`).
    pub fn sum_axis(self, axis: usize) -> Self {
        let (r, c) = self.shape();
        self.sum_to(if axis == 0 { (1, c) } else { (r, 1) })
    }

    /// Mean of all elements (`1 × 1`).
    pub fn mean(self) -> Self {
        let n = self.borrow_value().len();
        self.sum().scale(F::one() / F::of(n as f64))
    }

    /// Mean over `axis`, keeping it with length 1.
    pub fn mean_axis(self, axis: usize) -> Self {
        let n = self.shape_along(axis);
        self.sum_axis(axis).scale(F::one() / F::of(n as f64))
    }

    /// `e^x` elementwise.
    pub fn exp(self) -> Self {
        self.unary(F::exp, Op::Exp(self.id))
    }

    /// Natural logarithm elementwise.
    pub fn ln(self) -> Self {
        self.unary(F::ln, Op::Log(self.id))
    }

    /// `tanh` elementwise.
    pub fn tanh(self) -> Self {
        self.unary(F::tanh_kernel, Op::Tanh(self.id))
    }

    /// `max(x, 0)` elementwise.
    pub fn relu(self) -> Self {
        self.unary(|x| if x > F::zero() { x } else { F::zero() }, Op::Relu(self.id))
    }

    /// Square root elementwise.
    pub fn sqrt(self) -> Self {
        self.unary(F::sqrt, Op::Sqrt(self.id))
    }

    /// `x²` elementwise.
    pub fn square(self) -> Self {
        self.unary(|x| x * x, Op::Square(self.id))
    }

    /// `x^p` elementwise for a constant exponent `p`.
    pub fn powf(self, p: F) -> Self {
        self.unary(|x| x.powf(p), Op::Powf(self.id, p))
    }

    /// The logistic sigmoid `1 / (1 + e^−x)`, written with tape ops.
    pub fn sigmoid(self) -> Self {
        (self.scale(F::of(0.5))).tanh().scale(F::of(0.5)).add_scalar(F::of(0.5))
    }

    /// Fused `self ⊙ (1 − y²)`: the tanh VJP given the tanh output `y`.
    pub fn tanh_grad(self, y: Self) -> Self {
        let out = kernels::tanh_grad(self.borrow_value().view(), y.borrow_value().view());
        self.tape.push(out, Op::TanhGrad { g: self.id, y: y.id })
    }

    /// [`Var::tanh_grad`] and, in the same pass, the sum of its rows (`1 × cols`), to be
    /// recorded by [`Var::sum_to_known`] where `sum_to((1, cols))` would be: the nodes and
    /// values of the two separate ops. `None` for the sum where that op would not reduce rows
    /// this way (then call `sum_to`).
    pub(crate) fn tanh_grad_summed(self, y: Self) -> (Self, Option<Array2<F>>) {
        let fused = {
            let (gv, yv) = (self.borrow_value(), y.borrow_value());
            kernels::tanh_grad_column_sums(gv.view(), yv.view())
        };
        match fused {
            Some((out, sums)) => {
                (self.tape.push(out, Op::TanhGrad { g: self.id, y: y.id }), Some(sums))
            }
            None => (self.tanh_grad(y), None),
        }
    }

    /// `self.sum_to(value.dim())` whose value is already known: `value` has the bits that
    /// `kernels::sum_to` gives on this node's value (the node recorded is `sum_to`'s).
    pub(crate) fn sum_to_known(self, value: Array2<F>) -> Self {
        assert_ne!(self.shape(), value.dim(), "sum_to_known: nothing to reduce");
        self.tape.push(value, Op::SumTo(self.id))
    }

    /// Fused `((self ⊙ b) ⊙ c) · scale` (all three the same shape), rounded as the three
    /// separate ops would round it: the adjoint of [`Var::tanh_grad`] with respect to `y`.
    pub fn triple(self, b: Self, c: Self, scale: F) -> Self {
        let out = {
            let (av, bv, cv) = (self.borrow_value(), b.borrow_value(), c.borrow_value());
            kernels::triple(av.view(), bv.view(), cv.view(), scale)
        };
        self.tape.push(out, Op::Triple { a: self.id, b: b.id, c: c.id, scale })
    }

    /// Fused `self ⊙ [x > 0]`: the relu VJP.
    pub fn relu_grad(self, x: Self) -> Self {
        let out = kernels::relu_grad(self.borrow_value().view(), x.borrow_value().view());
        self.tape.push(out, Op::ReluGrad { g: self.id, x: x.id })
    }

    /// Keep the entries where `mask` is set (with `negate`: where it is not), zero the rest.
    pub fn keep(self, mask: &Mask, negate: bool) -> Self {
        let out = kernels::keep(self.borrow_value().view(), mask.view(), negate);
        self.tape.push(out, Op::Keep { a: self.id, mask: mask.clone(), negate })
    }

    /// Row-wise log-softmax over the legal entries (`mask`, same shape; `None`: all legal).
    /// Illegal entries hold [`Real::MASKED_LOG_PROB`] and receive no gradient.
    pub fn log_softmax(self, mask: Option<&Mask>) -> Self {
        let mut out = pool::uninit(self.shape());
        kernels::log_softmax_into(self.borrow_value().view(), mask.map(|m| m.view()), &mut out);
        self.tape.push(out, Op::LogSoftmax { a: self.id, mask: mask.cloned() })
    }

    /// Fused VJP of [`Var::log_softmax`]: `self` is the upstream gradient, `y` the output.
    pub fn log_softmax_grad(self, y: Self, mask: Option<&Mask>) -> Self {
        let out = kernels::log_softmax_grad(
            self.borrow_value().view(),
            y.borrow_value().view(),
            mask.map(|m| m.view()),
        );
        self.tape.push(out, Op::LogSoftmaxGrad { g: self.id, y: y.id, mask: mask.cloned() })
    }

    /// `self[i, idx[i]]` for each row `i`, as an `n × 1` column (log-prob of the taken action).
    pub fn gather(self, idx: &Indices) -> Self {
        let out = kernels::gather(self.borrow_value().view(), idx);
        self.tape.push(out, Op::Gather { a: self.id, idx: idx.clone() })
    }

    /// The adjoint of `gather`: an `n × cols` tensor, zero except `self[i]` at `(i, idx[i])`.
    pub fn scatter(self, idx: &Indices, cols: usize) -> Self {
        let out = kernels::scatter(self.borrow_value().view(), idx, cols);
        self.tape.push(out, Op::Scatter { a: self.id, idx: idx.clone() })
    }

    /// Entries `start .. start + len` along `axis` (0: rows, 1: columns).
    pub fn slice(self, axis: usize, start: usize, len: usize) -> Self {
        let out = kernels::slice(self.borrow_value().view(), axis, start, len);
        self.tape.push(out, Op::Slice { a: self.id, axis, start })
    }

    /// Place `self` at `start` along `axis` inside zeros of length `total` (adjoint of slice).
    pub fn pad(self, axis: usize, start: usize, total: usize) -> Self {
        let out = kernels::pad(self.borrow_value().view(), axis, start, total);
        self.tape.push(out, Op::Pad { a: self.id, axis, start })
    }

    /// The discounted scan along time (axis 0; columns are independent sequences):
    /// `W_t = s_t + λ·W_{t−1}`, restarting (`W_{t−1} = 0`) where `resets[t]` is set. With
    /// `reverse`, the adjoint scan `G_t = g_t + λ·G_{t+1}` cut where `resets[t+1]` is set.
    /// This is Loaded DiCE's weight `W_t = λ·W_{t−1} + s_t` with resets at episode starts.
    pub fn scan(self, lambda: F, resets: &Mask, reverse: bool) -> Self {
        let out = kernels::scan(self.borrow_value().view(), lambda, resets.view(), reverse);
        self.tape.push(out, Op::Scan { a: self.id, lambda, resets: resets.clone(), reverse })
    }

    /// DiCE's magic box `□(x) = exp(x − stopgrad(x))`: value 1, derivative `□(x)·∂x`.
    pub fn magic_box(self) -> Self {
        (self - self.detach()).exp()
    }
}

macro_rules! binary_operator {
    ($trait:ident, $method:ident, $op:ident, $f:expr) => {
        impl<'t, F: Real> std::ops::$trait for Var<'t, F> {
            type Output = Var<'t, F>;
            fn $method(self, rhs: Self) -> Self {
                self.binary(rhs, stringify!($method), $f, Op::$op(self.id, rhs.id))
            }
        }
    };
}

binary_operator!(Add, add, Add, |a, b| a + b);
binary_operator!(Sub, sub, Sub, |a, b| a - b);
binary_operator!(Mul, mul, Mul, |a, b| a * b);
binary_operator!(Div, div, Div, |a, b| a / b);

impl<'t, F: Real> std::ops::Neg for Var<'t, F> {
    type Output = Var<'t, F>;
    fn neg(self) -> Self {
        self.unary(|x| -x, Op::Neg(self.id))
    }
}

impl<'t, F: Real> std::ops::Mul<F> for Var<'t, F> {
    type Output = Var<'t, F>;
    fn mul(self, c: F) -> Self {
        self.scale(c)
    }
}
