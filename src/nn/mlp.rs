//! Multi-layer perceptrons: the architecture, its named parameters, orthogonal init, and the
//! taped and tape-free forward passes (bit-identical: both run the same kernels).

use std::sync::Arc;

use ndarray::{s, Array2, ArrayView2};
use rand::{Rng, RngExt};

use super::NnError;
pub use crate::autodiff::kernels::Activation;
use crate::autodiff::sparse::{self, SparseRows, SparseView, MAX_SPARSE_DENSITY};
use crate::autodiff::{kernels, pool, Real, Tape, Var};

/// The shape of an MLP: `input → hidden… → output`, the last layer linear.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MlpSpec {
    /// Input features.
    pub input: usize,
    /// Hidden layer widths (for example `[64, 64]`).
    pub hidden: Vec<usize>,
    /// Output width (actions for a policy, 1 for a value net).
    pub output: usize,
    /// Hidden nonlinearity.
    pub activation: Activation,
    /// Orthogonal-init gain of the output layer (hidden layers use √2).
    pub head_gain: f64,
}

impl MlpSpec {
    /// A policy network: logits over `actions`, head gain 0.01 as the paper's implementation.
    pub fn policy(input: usize, hidden: &[usize], actions: usize, activation: Activation) -> Self {
        MlpSpec { input, hidden: hidden.to_vec(), output: actions, activation, head_gain: 0.01 }
    }

    /// A value network: one output, head gain 1.
    pub fn value(input: usize, hidden: &[usize], activation: Activation) -> Self {
        MlpSpec { input, hidden: hidden.to_vec(), output: 1, activation, head_gain: 1.0 }
    }

    /// `(fan_in, fan_out)` of each dense layer, input to output.
    pub fn layer_dims(&self) -> Vec<(usize, usize)> {
        let mut widths = vec![self.input];
        widths.extend(&self.hidden);
        widths.push(self.output);
        widths.windows(2).map(|w| (w[0], w[1])).collect()
    }

    /// Parameter names and shapes in order: `layers.{i}.weight` (`fan_in × fan_out`) then
    /// `layers.{i}.bias` (`1 × fan_out`) for each layer.
    pub fn param_shapes(&self) -> Vec<(String, (usize, usize))> {
        self.layer_dims()
            .into_iter()
            .enumerate()
            .flat_map(|(i, (fi, fo))| {
                [(format!("layers.{i}.weight"), (fi, fo)), (format!("layers.{i}.bias"), (1, fo))]
            })
            .collect()
    }

    /// Fresh parameters: orthogonal weights (gain √2 on hidden layers, `head_gain` on the
    /// last), zero biases.
    pub fn init<F: Real, R: Rng + ?Sized>(&self, rng: &mut R) -> Params<F> {
        let dims = self.layer_dims();
        let last = dims.len() - 1;
        let mut entries = Vec::with_capacity(2 * dims.len());
        for (i, &(fi, fo)) in dims.iter().enumerate() {
            let gain = if i == last { self.head_gain } else { std::f64::consts::SQRT_2 };
            let w = orthogonal(fi, fo, gain, rng).mapv(F::of);
            entries.push((format!("layers.{i}.weight"), w));
            entries.push((format!("layers.{i}.bias"), Array2::zeros((1, fo))));
        }
        Params { entries }
    }

    /// Check that `params` has exactly this network's names and shapes.
    pub fn check<F>(&self, params: &Params<F>) -> Result<(), NnError> {
        let expected = self.param_shapes();
        if expected.len() != params.entries.len() {
            return Err(NnError::ParamCount {
                expected: expected.len(),
                found: params.entries.len(),
            });
        }
        for ((name, shape), (found_name, value)) in expected.iter().zip(&params.entries) {
            if name != found_name {
                return Err(NnError::ParamName {
                    expected: name.clone(),
                    found: found_name.clone(),
                });
            }
            if *shape != value.dim() {
                return Err(NnError::ParamShape {
                    name: name.clone(),
                    expected: *shape,
                    found: value.dim(),
                });
            }
        }
        Ok(())
    }

    /// Taped forward pass: `x` (`rows × input`) to `rows × output`. `params` are the tensors
    /// in [`MlpSpec::param_shapes`] order (from [`Params::to_tape`] or an optimizer step).
    pub fn forward<'t, F: Real>(&self, params: &[Var<'t, F>], x: Var<'t, F>) -> Var<'t, F> {
        let layers = self.layer_dims().len();
        assert_eq!(
            params.len(),
            2 * layers,
            "Mlp::forward: {} tensors for {layers} layers",
            params.len()
        );
        // Equal input rows (every env of a matrix game) stay equal through every layer: run
        // the network on one row and broadcast its output. Broadcasting's VJP sums the rows'
        // output gradients, so the backward pass (and a second-order sweep over it) is one row
        // too, with the same total the per-row pass would accumulate.
        let n = x.shape().0;
        if n > 1 && kernels::rows_all_equal(x.value().view()) {
            let mut h = x.slice(0, 0, 1);
            for i in 0..layers {
                let act = (i + 1 < layers).then_some(self.activation);
                h = h.dense(params[2 * i], params[2 * i + 1], act);
            }
            return h.broadcast_to((n, self.output));
        }
        // Mostly-zero inputs (Overcooked's planes) take the sparse first layer, as the
        // tape-free pass does on the same rows.
        let rows = SparseRows::from_dense_if_sparse(x.borrow_value().view(), MAX_SPARSE_DENSITY)
            .map(Arc::new);
        let mut h = x;
        for i in 0..layers {
            let act = (i + 1 < layers).then_some(self.activation);
            let (w, b) = (params[2 * i], params[2 * i + 1]);
            h = match &rows {
                Some(rows) if i == 0 => x.tape().sparse_dense_of(Some(x), rows, w, b, act),
                _ => h.dense(w, b, act),
            };
        }
        h
    }

    /// Taped forward pass from constant sparse input rows (`rows × input`, the data a
    /// policy or critic reads; no gradient flows to them): the first layer costs what the
    /// rows' non-zeros cost. The same numbers as [`MlpSpec::forward`] and
    /// [`MlpSpec::forward_plain`] on the dense rows when those take the sparse path.
    pub fn forward_sparse<'t, F: Real>(
        &self,
        params: &[Var<'t, F>],
        x: &Arc<SparseRows<F>>,
    ) -> Var<'t, F> {
        let layers = self.layer_dims().len();
        assert_eq!(
            params.len(),
            2 * layers,
            "Mlp::forward_sparse: {} tensors for {layers} layers",
            params.len()
        );
        let tape = params[0].tape();
        let act = |i: usize| (i + 1 < layers).then_some(self.activation);
        let mut h = tape.sparse_dense(x, params[0], params[1], act(0));
        for i in 1..layers {
            h = h.dense(params[2 * i], params[2 * i + 1], act(i));
        }
        h
    }

    /// [`MlpSpec::forward_sparse`], taking each layer's value from `known` when it is a
    /// complete pass over these rows at parameters bit-equal to the values of `params`
    /// (the rollout's own forward pass, read again by a loss at the same parameters): the
    /// same nodes, so the same numbers and derivatives, without the products.
    pub fn forward_sparse_known<'t, F: Real>(
        &self,
        params: &[Var<'t, F>],
        x: &Arc<SparseRows<F>>,
        known: Option<&KnownForward<F>>,
    ) -> Var<'t, F> {
        let layers = self.layer_dims().len();
        let Some(known) = known.filter(|k| k.matches(params, x.nrows(), layers)) else {
            return self.forward_sparse(params, x);
        };
        let tape = params[0].tape();
        let act = |i: usize| (i + 1 < layers).then_some(self.activation);
        let value = |i: usize| &known.layers[i];
        let mut h = tape.sparse_dense_known(x, params[0], params[1], act(0), value(0));
        for i in 1..layers {
            h = h.dense_known(params[2 * i], params[2 * i + 1], act(i), value(i));
        }
        h
    }

    /// Tape-free forward pass for rollouts, reusing `workspace`'s buffers (no allocation once
    /// they have grown to the batch size). Gives exactly the taped forward's numbers.
    pub fn forward_plain<'w, F: Real>(
        &self,
        params: &Params<F>,
        x: ArrayView2<F>,
        workspace: &'w mut Workspace<F>,
    ) -> &'w Array2<F> {
        let layers = self.layer_dims().len();
        assert_eq!(params.entries.len(), 2 * layers, "Mlp::forward_plain: parameter count");
        // Every env of a matrix game sees the same observation: the network's rows are then
        // all equal, so one row is computed and copied (each output row depends on its input
        // row alone, so the numbers are those of the full pass).
        let same = |a: &F, b: &F| a.integer_decode() == b.integer_decode();
        let uniform = x.nrows() > 1
            && x.rows().into_iter().all(|r| r.iter().zip(x.row(0)).all(|(a, b)| same(a, b)));
        if !uniform {
            let sparse = workspace.sparse.fill_if_sparse(x, MAX_SPARSE_DENSITY);
            let buffers = &mut workspace.buffers;
            if sparse {
                Self::sparse_stack(
                    self.activation,
                    params,
                    workspace.sparse.view(),
                    buffers,
                    layers,
                );
            } else {
                Self::dense_stack(self.activation, params, x, buffers, layers);
            }
            return &workspace.buffers[layers - 1];
        }
        let input = x.slice(s![0..1, ..]);
        Self::dense_stack(self.activation, params, input, &mut workspace.single, layers);
        workspace.buffers.resize_with(layers, || Array2::zeros((0, 0)));
        let row = &workspace.single[layers - 1];
        let sh = (x.nrows(), row.ncols());
        let out = &mut workspace.buffers[layers - 1];
        if out.dim() != sh {
            *out = Array2::zeros(sh);
        }
        out.assign(&row.broadcast(sh).expect("one row broadcasts to every row"));
        out
    }

    /// Tape-free forward pass from sparse input rows (a rollout step's batch), reusing
    /// `workspace`'s buffers: the numbers of [`MlpSpec::forward_plain`] on the same rows
    /// when it takes the sparse path.
    pub fn forward_plain_sparse<'w, F: Real>(
        &self,
        params: &Params<F>,
        x: SparseView<'_, F>,
        workspace: &'w mut Workspace<F>,
    ) -> &'w Array2<F> {
        let layers = self.layer_dims().len();
        assert_eq!(params.entries.len(), 2 * layers, "Mlp::forward_plain_sparse: parameter count");
        Self::sparse_stack(self.activation, params, x, &mut workspace.buffers, layers);
        &workspace.buffers[layers - 1]
    }

    /// [`MlpSpec::forward_plain_sparse`] as rows `from..` of the pass `known` records: written
    /// straight into its layers when it takes those rows next (so nothing is copied), else
    /// into `workspace` and then [`KnownForward::record`]ed. Either way the same kernels on
    /// the same rows, so the same numbers; returns the output rows.
    pub fn forward_plain_sparse_kept<'w, F: Real>(
        &self,
        params: &Params<F>,
        x: SparseView<'_, F>,
        workspace: &'w mut Workspace<F>,
        known: &'w mut KnownForward<F>,
        from: usize,
    ) -> ArrayView2<'w, F> {
        let dims = self.layer_dims();
        let layers = dims.len();
        assert_eq!(params.entries.len(), 2 * layers, "Mlp::forward_plain_sparse: parameter count");
        let rows = from..from + x.nrows();
        if !known.takes_next(rows.clone(), &dims) {
            self.forward_plain_sparse(params, x, workspace);
            known.record(from, workspace);
            return workspace.buffers[layers - 1].view();
        }
        for i in 0..layers {
            let (w, b) = (&params.entries[2 * i].1, &params.entries[2 * i + 1].1);
            let (done, rest) = known.layers.split_at_mut(i);
            let out = Arc::get_mut(&mut rest[0]).expect("checked by takes_next");
            let out = out.slice_mut(s![rows.clone(), ..]);
            let act = (i + 1 < layers).then_some(self.activation);
            if i == 0 {
                sparse::dense_view_into(x, w.view(), Some(b.view()), act, out);
            } else {
                let input = done[i - 1].slice(s![rows.clone(), ..]);
                kernels::dense_view_into(input, w.view(), b.view(), act, out);
            }
        }
        known.filled = rows.end;
        known.layers[layers - 1].slice(s![rows, ..])
    }

    /// [`MlpSpec::dense_stack`] from sparse rows: the first layer by the sparse kernel.
    fn sparse_stack<F: Real>(
        activation: Activation,
        params: &Params<F>,
        x: SparseView<'_, F>,
        buffers: &mut Vec<Array2<F>>,
        layers: usize,
    ) {
        buffers.resize_with(layers, || Array2::zeros((0, 0)));
        for i in 0..layers {
            let (w, b) = (&params.entries[2 * i].1, &params.entries[2 * i + 1].1);
            let (done, rest) = buffers.split_at_mut(i);
            let out = &mut rest[0];
            let act = (i + 1 < layers).then_some(activation);
            if i == 0 {
                sparse::dense_into(x, w.view(), Some(b.view()), act, out);
            } else {
                kernels::dense_into(done[i - 1].view(), w.view(), b.view(), act, out);
            }
        }
    }

    /// The dense layers of a forward pass from `x`, each layer's output in `buffers`.
    fn dense_stack<F: Real>(
        activation: Activation,
        params: &Params<F>,
        x: ArrayView2<F>,
        buffers: &mut Vec<Array2<F>>,
        layers: usize,
    ) {
        buffers.resize_with(layers, || Array2::zeros((0, 0)));
        for i in 0..layers {
            let (w, b) = (&params.entries[2 * i].1, &params.entries[2 * i + 1].1);
            let (done, rest) = buffers.split_at_mut(i);
            let input = if i == 0 { x } else { done[i - 1].view() };
            let out = &mut rest[0];
            let act = (i + 1 < layers).then_some(activation);
            kernels::dense_into(input, w.view(), b.view(), act, out);
        }
    }
}

/// Reusable activation buffers for [`MlpSpec::forward_plain`].
#[derive(Debug, Clone, Default)]
pub struct Workspace<F> {
    buffers: Vec<Array2<F>>,
    /// The one-row pass of a batch whose rows are all equal.
    single: Vec<Array2<F>>,
    /// The input rows, when they are sparse enough for the sparse first layer.
    sparse: SparseRows<F>,
}

impl<F> Workspace<F> {
    /// Empty buffers (they grow on first use).
    pub fn new() -> Self {
        Workspace { buffers: Vec::new(), single: Vec::new(), sparse: SparseRows::new(0) }
    }
}

/// A tape-free forward pass over many rows (every sample of a rollout), kept with the
/// parameter values that produced it: each layer's output, input side first (`rows × width`).
/// A taped pass over the same sparse rows at bit-equal parameters
/// ([`MlpSpec::forward_sparse_known`]) takes its values from here. Filled batch by batch
/// ([`KnownForward::start`], then [`KnownForward::record`] after each
/// [`MlpSpec::forward_plain_sparse`]) or at once ([`KnownForward::take`]); usable once every
/// row is in. The buffers are kept across passes of the same shape.
#[derive(Debug, Clone, Default)]
pub struct KnownForward<F> {
    params: Vec<Array2<F>>,
    /// Shared with the tapes that read them (their nodes' values), so never copied there.
    layers: Vec<Arc<Array2<F>>>,
    /// Rows recorded so far, in order.
    filled: usize,
    /// Rows of the whole pass.
    rows: usize,
    /// Every batch so far was recorded (a batch that was not makes the pass unusable).
    whole: bool,
}

impl<F: Real> KnownForward<F> {
    /// Begin a pass of `spec` at `params` over `rows` rows, to be recorded batch by batch.
    pub fn start(&mut self, spec: &MlpSpec, params: &Params<F>, rows: usize) {
        self.keep_params(params);
        let dims = spec.layer_dims();
        self.layers.resize_with(dims.len(), || Arc::new(Array2::zeros((0, 0))));
        for (layer, &(_, width)) in self.layers.iter_mut().zip(&dims) {
            // A buffer a live tape still reads is left to it.
            if layer.dim() != (rows, width) || Arc::get_mut(layer).is_none() {
                *layer = Arc::new(pool::uninit((rows, width)));
            }
        }
        (self.filled, self.rows, self.whole) = (0, rows, true);
    }

    /// Copy in the pass `workspace` holds from [`MlpSpec::forward_plain_sparse`] of the
    /// pass's parameters, as rows `from..` (the batches come in order).
    pub fn record(&mut self, from: usize, workspace: &Workspace<F>) {
        let fits = |(layer, batch): (&Arc<Array2<F>>, &Array2<F>)| {
            batch.ncols() == layer.ncols() && from + batch.nrows() <= self.rows
        };
        if !self.whole
            || from != self.filled
            || workspace.buffers.len() != self.layers.len()
            || !self.layers.iter().zip(&workspace.buffers).all(fits)
        {
            self.whole = false;
            return;
        }
        for (layer, batch) in self.layers.iter_mut().zip(&workspace.buffers) {
            let Some(layer) = Arc::get_mut(layer) else {
                // `start` made every buffer this pass's own; nothing else holds it yet.
                self.whole = false;
                return;
            };
            pool::copy_into(batch.view(), layer.slice_mut(s![from..from + batch.nrows(), ..]));
        }
        self.filled += workspace.buffers.first().map_or(0, Array2::nrows);
    }

    /// Whether rows `rows` of a network with `dims` layers come next in this pass and every
    /// layer's buffer is its own to write ([`MlpSpec::forward_plain_sparse_kept`]).
    fn takes_next(&mut self, rows: std::ops::Range<usize>, dims: &[(usize, usize)]) -> bool {
        self.whole
            && rows.start == self.filled
            && rows.end <= self.rows
            && self.layers.len() == dims.len()
            && self
                .layers
                .iter_mut()
                .zip(dims)
                .all(|(layer, &(_, width))| layer.ncols() == width && Arc::get_mut(layer).is_some())
    }

    /// Keep the pass over every row that `workspace` holds from
    /// [`MlpSpec::forward_plain_sparse`] at `params`, taking its buffers (no copy).
    pub fn take(&mut self, params: &Params<F>, workspace: &mut Workspace<F>) {
        self.keep_params(params);
        let pass = std::mem::take(&mut workspace.buffers);
        // The old buffers go back to the workspace where no tape holds them.
        workspace.buffers = std::mem::take(&mut self.layers)
            .into_iter()
            .map(|l| Arc::try_unwrap(l).unwrap_or_else(|_| Array2::zeros((0, 0))))
            .collect();
        self.layers = pass.into_iter().map(Arc::new).collect();
        self.rows = self.layers.first().map_or(0, |l| l.nrows());
        (self.filled, self.whole) = (self.rows, true);
    }

    /// Forget the pass (its rows or parameters changed).
    pub fn clear(&mut self) {
        (self.filled, self.rows, self.whole) = (0, 0, false);
    }

    fn keep_params(&mut self, params: &Params<F>) {
        self.params.resize_with(params.entries.len(), || Array2::zeros((0, 0)));
        for (kept, (_, p)) in self.params.iter_mut().zip(&params.entries) {
            if kept.dim() == p.dim() {
                kept.assign(p);
            } else {
                *kept = p.clone();
            }
        }
    }

    /// Whether this is a whole pass of `layers` layers over `rows` rows at the values of
    /// `params`, bit for bit (`-0.0` is not `0.0`; a NaN matches nothing).
    fn matches(&self, params: &[Var<'_, F>], rows: usize, layers: usize) -> bool {
        let same = |a: &F, b: &F| a == b && a.is_sign_negative() == b.is_sign_negative();
        self.whole
            && self.rows == rows
            && self.filled == rows
            && self.layers.len() == layers
            && self.params.len() == params.len()
            && self.params.iter().zip(params).all(|(kept, p)| {
                let v = p.borrow_value();
                v.dim() == kept.dim() && v.iter().zip(kept.iter()).all(|(a, b)| same(a, b))
            })
    }
}

/// A network's parameters as a flat, ordered, named list (what checkpoints save).
#[derive(Debug, Clone, PartialEq)]
pub struct Params<F> {
    /// `(name, tensor)` pairs in the network's order.
    pub entries: Vec<(String, Array2<F>)>,
}

impl<F: Real> Params<F> {
    /// Build from named tensors (for example read from a checkpoint); check with
    /// [`MlpSpec::check`] before use.
    pub fn from_entries(entries: Vec<(String, Array2<F>)>) -> Self {
        Params { entries }
    }

    /// The tensors, in order.
    pub fn arrays(&self) -> Vec<Array2<F>> {
        self.entries.iter().map(|(_, a)| a.clone()).collect()
    }

    /// Put every tensor on `tape` as a leaf, in order.
    pub fn to_tape<'t>(&self, tape: &'t Tape<F>) -> Vec<Var<'t, F>> {
        self.entries.iter().map(|(_, a)| tape.leaf(a.clone())).collect()
    }

    /// The same names with new values (for example the result of an optimizer step).
    pub fn with_values(&self, values: Vec<Array2<F>>) -> Result<Self, NnError> {
        if values.len() != self.entries.len() {
            return Err(NnError::ParamCount { expected: self.entries.len(), found: values.len() });
        }
        let mut entries = Vec::with_capacity(values.len());
        for ((name, old), new) in self.entries.iter().zip(values) {
            if old.dim() != new.dim() {
                return Err(NnError::ParamShape {
                    name: name.clone(),
                    expected: old.dim(),
                    found: new.dim(),
                });
            }
            entries.push((name.clone(), new));
        }
        Ok(Params { entries })
    }

    /// The same names with the values of taped tensors (read off the tape, detached).
    pub fn with_vars(&self, vars: &[Var<'_, F>]) -> Result<Self, NnError> {
        self.with_values(vars.iter().map(|v| (*v.value()).clone()).collect())
    }

    /// The tensor named `name`, if any.
    pub fn get(&self, name: &str) -> Option<&Array2<F>> {
        self.entries.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }

    /// Total number of scalars.
    pub fn num_scalars(&self) -> usize {
        self.entries.iter().map(|(_, a)| a.len()).sum()
    }
}

/// A standard normal sample (Box–Muller), so init needs no extra distribution crate.
fn standard_normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // in (0, 1]: ln is finite
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A `rows × cols` matrix with orthonormal columns (rows ≥ cols) or rows (rows < cols),
/// times `gain`: Gram–Schmidt on a Gaussian matrix, as orthogonal initializers do via QR.
fn orthogonal<R: Rng + ?Sized>(rows: usize, cols: usize, gain: f64, rng: &mut R) -> Array2<f64> {
    let (n, m) = if rows >= cols { (rows, cols) } else { (cols, rows) };
    // Columns of an n × m Gaussian, orthonormalized one by one (modified Gram–Schmidt).
    let mut q = Array2::from_shape_simple_fn((n, m), || standard_normal(rng));
    for j in 0..m {
        for k in 0..j {
            let dot: f64 = (0..n).map(|i| q[(i, j)] * q[(i, k)]).sum();
            for i in 0..n {
                q[(i, j)] -= dot * q[(i, k)];
            }
        }
        let norm: f64 = (0..n).map(|i| q[(i, j)] * q[(i, j)]).sum::<f64>().sqrt();
        let norm = if norm > 1e-12 { norm } else { 1.0 };
        for i in 0..n {
            q[(i, j)] /= norm;
        }
    }
    let w = if rows >= cols { q } else { q.reversed_axes().as_standard_layout().into_owned() };
    w * gain
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Largest absolute difference is at most `tol` (same shapes).
    fn close<F: crate::autodiff::Real>(a: &Array2<F>, b: &Array2<F>, tol: f64) -> bool {
        a.dim() == b.dim()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x.to_f64_lossless() - y.to_f64_lossless()).abs() <= tol)
    }

    #[test]
    fn orthogonal_init_has_orthonormal_columns_and_rows() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (r, c) in [(8, 5), (5, 8), (6, 6)] {
            let w = orthogonal(r, c, 2.0, &mut rng);
            let gram = if r >= c { w.t().dot(&w) } else { w.dot(&w.t()) };
            let k = r.min(c);
            for i in 0..k {
                for j in 0..k {
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((gram[(i, j)] - want).abs() < 1e-9, "{r}x{c} gram[{i},{j}]");
                }
            }
        }
    }

    #[test]
    fn plain_forward_matches_taped_forward_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for activation in [Activation::Tanh, Activation::Relu] {
            let spec = MlpSpec::policy(7, &[16, 16], 5, activation);
            let params: Params<f32> = spec.init(&mut rng);
            spec.check(&params).unwrap();
            let x = Array2::from_shape_fn((33, 7), |(i, j)| ((i * 7 + j) as f32 * 0.37).sin());
            let tape = Tape::new();
            let vars = params.to_tape(&tape);
            let taped = spec.forward(&vars, tape.leaf(x.clone())).value();
            let mut ws = Workspace::new();
            let plain = spec.forward_plain(&params, x.view(), &mut ws).clone();
            assert_eq!(*taped, plain);
            // Reused buffers give the same numbers again.
            assert_eq!(spec.forward_plain(&params, x.view(), &mut ws), &plain);
        }
    }

    #[test]
    fn uniform_batch_shortcut_matches_the_full_pass_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // The matrix games' shapes (2- to 4-wide inputs, 64-wide layers, 2–3 actions) and odd
        // ones that exercise the matmul kernel's partial tiles.
        for (inputs, hidden, outputs, rows) in
            [(2, 64, 3, 128), (3, 64, 2, 128), (4, 64, 1, 256), (7, 13, 5, 33), (5, 9, 1, 8)]
        {
            let spec = MlpSpec::policy(inputs, &[hidden, hidden], outputs, Activation::Tanh);
            let params: Params<f32> = spec.init(&mut rng);
            let row: Vec<f32> = (0..inputs).map(|j| (j as f32 * 0.71 + 0.3).sin()).collect();
            let x = Array2::from_shape_fn((rows, inputs), |(_, j)| row[j]);
            let mut full = Vec::new();
            MlpSpec::dense_stack(spec.activation, &params, x.view(), &mut full, 3);
            let mut ws = Workspace::new();
            let fast = spec.forward_plain(&params, x.view(), &mut ws);
            assert_eq!(fast.dim(), (rows, outputs));
            let bits = |a: &Array2<f32>| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(fast), bits(&full[2]), "{inputs}->{hidden}->{outputs} × {rows}");
            // A batch that differs in one row takes the full pass.
            let mut y = x.clone();
            y[(rows - 1, 0)] += 1.0;
            let mut full_y = Vec::new();
            MlpSpec::dense_stack(spec.activation, &params, y.view(), &mut full_y, 3);
            assert_eq!(bits(spec.forward_plain(&params, y.view(), &mut ws)), bits(&full_y[2]));
        }
    }

    /// A batch of equal rows runs the network on one row and broadcasts the output; its
    /// gradients and second derivatives (through the broadcast's summing VJP) agree with
    /// finite differences, and its values with the per-row pass of a batch that differs.
    #[test]
    fn equal_rows_forward_differentiates_like_the_full_pass() {
        use crate::autodiff::check::{gradcheck, gradgradcheck, tape_fn};
        let spec = MlpSpec::policy(3, &[5, 4], 3, Activation::Tanh);
        let params: Params<f64> = spec.init(&mut ChaCha8Rng::seed_from_u64(4));
        let x = Array2::from_shape_fn((6, 3), |(_, j)| (j as f64 * 0.9 + 0.2).sin());
        let f = tape_fn(|tape, ps| spec.forward(ps, tape.leaf(x.clone())));
        gradcheck(&f, &params.arrays(), 1e-6, 1e-6).unwrap();
        gradgradcheck(&f, &params.arrays(), 1e-5, 1e-5).unwrap();
        let tape = Tape::new();
        let vars = params.to_tape(&tape);
        let fast = spec.forward(&vars, tape.leaf(x.clone())).value().clone();
        let mut y = x.clone();
        y[(5, 0)] += 1.0;
        let full = spec.forward(&vars, tape.leaf(y)).value().clone();
        let head = ndarray::s![0..5, ..];
        assert_eq!(fast.slice(head), full.slice(head));
        assert_eq!(fast.row(5), fast.row(0));
    }

    #[test]
    fn sparse_inputs_take_the_sparse_layer_in_both_passes_alike() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let spec = MlpSpec::policy(40, &[16, 16], 5, Activation::Tanh);
        let params: Params<f32> = spec.init(&mut rng);
        // One entry in ten non-zero: binary planes and small counts, as Overcooked's.
        let x = Array2::from_shape_fn((300, 40), |(i, j)| match (i * 13 + j * 7) % 20 {
            0 => 1.0,
            1 => 3.0,
            _ => 0.0,
        });
        let tape = Tape::new();
        let vars = params.to_tape(&tape);
        let taped = spec.forward(&vars, tape.leaf(x.clone())).value();
        let rows =
            Arc::new(SparseRows::from_dense_if_sparse(x.view(), MAX_SPARSE_DENSITY).unwrap());
        let from_rows = spec.forward_sparse(&vars, &rows).value();
        let mut ws = Workspace::new();
        let plain = spec.forward_plain(&params, x.view(), &mut ws).clone();
        let plain_rows = spec.forward_plain_sparse(&params, rows.view(), &mut ws).clone();
        assert_eq!(*taped, plain);
        assert_eq!(*from_rows, plain);
        assert_eq!(plain_rows, plain);
        // The dense kernels give the same numbers up to rounding.
        let mut dense = Vec::new();
        MlpSpec::dense_stack(spec.activation, &params, x.view(), &mut dense, 3);
        assert!(close(&plain, &dense[2], 1e-5));
        // Gradients from the sparse layer equal the dense layer's up to rounding.
        let g_sparse = tape.grad(spec.forward_sparse(&vars, &rows).square().sum(), &vars);
        let mut h = tape.leaf(x.clone());
        for i in 0..3 {
            h = h.dense(vars[2 * i], vars[2 * i + 1], (i < 2).then_some(Activation::Tanh));
        }
        let g_dense = tape.grad(h.square().sum(), &vars);
        for (a, b) in g_sparse.iter().zip(&g_dense) {
            assert!(close(&a.value(), &b.value(), 1e-4), "{:?}", a.shape());
        }
    }

    /// A seeded 64-wide network's loss, gradients and second-order gradients (the gradient
    /// of the squared gradient norm) are the same bits with the thin matrix-product kernel
    /// as with matrixmultiply's `sgemm` (tolerance: none, bit for bit).
    #[test]
    fn thin_products_leave_first_and_second_order_gradients_bit_exact() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let spec = MlpSpec::policy(23, &[64, 64], 5, Activation::Tanh);
        let params: Params<f32> = spec.init(&mut rng);
        let x = Array2::from_shape_fn((700, 23), |(i, j)| ((i * 23 + j) as f32 * 0.113).sin());
        let run = || {
            let tape = Tape::new();
            let vars = params.to_tape(&tape);
            let out = spec.forward(&vars, tape.leaf(x.clone())).log_softmax(None);
            let loss = (out * out.exp()).sum();
            let grads = tape.grad(loss, &vars);
            let norm = grads.iter().map(|g| g.square().sum()).reduce(|a, b| a + b).unwrap();
            let second = tape.grad(norm, &vars);
            let bits = |v: &Var<'_, f32>| v.value().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let mut all = vec![bits(&loss)];
            all.extend(grads.iter().chain(&second).map(bits));
            all
        };
        let fast = run();
        let before = crate::autodiff::thin::without(run);
        assert_eq!(fast, before);
    }

    /// A pass recorded batch by batch from the tape-free forward stands in for the taped one
    /// at the same parameters: the same loss, gradients and second-order gradients, bit for
    /// bit; at other parameter values, or before every batch is in, it is not used.
    #[test]
    fn a_known_pass_gives_the_bits_of_the_taped_pass() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let spec = MlpSpec::policy(40, &[64, 64], 5, Activation::Tanh);
        let params: Params<f32> = spec.init(&mut rng);
        let x = Array2::from_shape_fn((600, 40), |(i, j)| match (i * 13 + j * 7) % 20 {
            0 => 1.0,
            1 => -2.0,
            _ => 0.0,
        });
        let rows =
            Arc::new(SparseRows::from_dense_if_sparse(x.view(), MAX_SPARSE_DENSITY).unwrap());
        let mut known = KnownForward::default();
        known.start(&spec, &params, rows.nrows());
        let mut ws = Workspace::new();
        for from in (0..600).step_by(200) {
            spec.forward_plain_sparse(&params, rows.rows_view(from, from + 200), &mut ws);
            known.record(from, &ws);
        }
        let run = |at: &Params<f32>, known: Option<&KnownForward<f32>>| {
            let tape = Tape::new();
            let vars = at.to_tape(&tape);
            let out = spec.forward_sparse_known(&vars, &rows, known).log_softmax(None);
            let loss = (out * out.exp()).sum();
            let grads = tape.grad(loss, &vars);
            let norm = grads.iter().map(|g| g.square().sum()).reduce(|a, b| a + b).unwrap();
            let second = tape.grad(norm, &vars);
            let bits = |v: &Var<'_, f32>| v.value().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let mut all = vec![bits(&loss)];
            all.extend(grads.iter().chain(&second).map(bits));
            (all, tape.len())
        };
        let (computed, nodes) = run(&params, None);
        assert_eq!(run(&params, Some(&known)), (computed, nodes));
        let mut other = params.clone();
        other.entries[2].1[(3, 4)] += 0.5;
        assert_eq!(run(&other, Some(&known)), run(&other, None));
        assert!(known.matches(&params.to_tape(&Tape::new()), 600, 3));
        known.start(&spec, &params, rows.nrows());
        known.record(0, &ws);
        assert!(!known.matches(&params.to_tape(&Tape::new()), 600, 3), "out of order");
    }

    /// A rollout's batches written straight into the kept pass are the bits of the batches
    /// computed apart and copied in; out of order, the pass is not whole either way.
    #[test]
    fn a_pass_written_in_place_is_the_pass_copied_in() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let spec = MlpSpec::policy(40, &[64, 64], 5, Activation::Tanh);
        let params: Params<f32> = spec.init(&mut rng);
        let x = Array2::from_shape_fn((600, 40), |(i, j)| match (i * 11 + j * 5) % 17 {
            0 => 1.0,
            1 => -0.75,
            _ => 0.0,
        });
        let rows = SparseRows::from_dense_if_sparse(x.view(), MAX_SPARSE_DENSITY).unwrap();
        let bits = |a: ArrayView2<'_, f32>| a.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let (mut copied, mut kept) = (KnownForward::default(), KnownForward::default());
        copied.start(&spec, &params, rows.nrows());
        kept.start(&spec, &params, rows.nrows());
        let (mut ws, mut ws_kept) = (Workspace::new(), Workspace::new());
        for from in (0..600).step_by(200) {
            let batch = rows.rows_view(from, from + 200);
            let apart = bits(spec.forward_plain_sparse(&params, batch, &mut ws).view());
            copied.record(from, &ws);
            let out = spec.forward_plain_sparse_kept(&params, batch, &mut ws_kept, &mut kept, from);
            assert_eq!(bits(out), apart, "rows {from}..");
        }
        assert!(ws_kept.buffers.is_empty(), "nothing went through the workspace");
        assert_eq!((kept.filled, kept.whole), (copied.filled, copied.whole));
        for (a, b) in kept.layers.iter().zip(&copied.layers) {
            assert_eq!(bits(a.view()), bits(b.view()));
        }
        kept.start(&spec, &params, rows.nrows());
        spec.forward_plain_sparse_kept(
            &params,
            rows.rows_view(200, 400),
            &mut ws_kept,
            &mut kept,
            200,
        );
        assert!(!kept.whole, "out of order");
    }

    #[test]
    fn check_reports_the_wrong_parameter() {
        let spec = MlpSpec::value(3, &[4], Activation::Tanh);
        let mut params: Params<f64> = spec.init(&mut ChaCha8Rng::seed_from_u64(2));
        params.entries[1].1 = Array2::zeros((1, 5));
        let err = spec.check(&params).unwrap_err();
        assert!(err.to_string().contains("layers.0.bias"), "{err}");
    }
}
