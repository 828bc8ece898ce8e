//! RL core: MLP policies with masked categorical heads, rollouts of one rollout group into
//! reusable buffers (tape-free forward passes), GAE, joint advantage normalization, and the
//! centralized critic (one value MLP per rollout group).
//!
//! A policy is an [`MlpSpec`] whose input is an agent's feature row (its observation,
//! optionally followed by its legal mask as 0/1, as the paper's Hanabi agents do) and whose
//! outputs are logits; illegal actions get probability zero and are never sampled. The critic
//! of a group reads both seats' feature rows concatenated (`[x_seat0; x_seat1]`, length 2F) and
//! outputs one value per seat (2 outputs), because the two seats' returns differ in
//! adversarial and cross-play groups. Losses on these networks are built on the
//! [`crate::autodiff`] tape by the trainer; this module gives the data they read.

use std::rc::Rc;
use std::sync::Arc;

use std::borrow::Cow;

use ndarray::{Array2, ArrayView2, CowArray, Ix2};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::autodiff::sparse::{SparseRows, MAX_SPARSE_DENSITY};
use crate::autodiff::{pool, Indices, Mask, Tape, Var};
use crate::env::{VecEnv, NUM_AGENTS};
use crate::nn::{categorical, Activation, MlpSpec, NnError, Params, Workspace};

/// The network shapes of every agent of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct PolicyShape {
    /// Discrete actions.
    pub actions: usize,
    /// Length of the feature row.
    pub features: usize,
    /// Hidden layer widths (policies and critics alike).
    pub hidden: Vec<usize>,
    /// Nonlinearity of the hidden layers.
    pub activation: Activation,
}

impl PolicyShape {
    /// The policy network.
    pub fn policy(&self) -> MlpSpec {
        MlpSpec::policy(self.features, &self.hidden, self.actions, self.activation)
    }

    /// The centralized critic: both seats' features in, one value per seat out.
    pub fn critic(&self) -> MlpSpec {
        MlpSpec {
            output: NUM_AGENTS,
            ..MlpSpec::value(NUM_AGENTS * self.features, &self.hidden, self.activation)
        }
    }
}

/// Generalized advantage estimation over `[T, B]` rows (`done[t][b]`: the episode ended with
/// step t). `values` has T+1 rows; the last is the bootstrap value after the rollout.
/// Writes advantages and λ-returns (`adv + value`).
#[allow(clippy::too_many_arguments)]
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    steps: usize,
    envs: usize,
    gamma: f32,
    lambda: f32,
    adv: &mut [f32],
    returns: &mut [f32],
) {
    for b in 0..envs {
        let mut last = 0.0;
        for t in (0..steps).rev() {
            let i = t * envs + b;
            let nonterminal = if dones[i] { 0.0 } else { 1.0 };
            let next_value = values[(t + 1) * envs + b];
            let delta = rewards[i] + gamma * next_value * nonterminal - values[i];
            last = delta + gamma * lambda * nonterminal * last;
            adv[i] = last;
            returns[i] = last + values[i];
        }
    }
}

/// Normalize in place to zero mean and unit standard deviation (one value: centred only).
pub fn normalize(values: &mut [f32]) {
    let n = values.len();
    if n == 0 {
        return;
    }
    let mean = values.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let var = values.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n as f64;
    let scale = 1.0 / (var.sqrt() + 1e-8);
    for v in values.iter_mut() {
        *v = ((*v as f64 - mean) * scale) as f32;
    }
}

/// The buffers of one rollout of one group: `T` vectorized steps of `B` envs, plus the
/// scratch the tape-free policy forward passes reuse (nothing is allocated per step).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// T.
    pub steps: usize,
    /// B.
    pub envs: usize,
    /// Feature length F.
    pub features: usize,
    /// Action count A.
    pub actions: usize,
    /// `[T][B][seat][F]` feature rows the actions were chosen from, dense; empty while the
    /// rows are held sparsely (`sparse.seats`): an Overcooked rollout's dense rows are 850 MB
    /// of mostly zeros. Read them with [`Rollout::x_of`] and the `seat_*` / `joint_*` views.
    x: Vec<f32>,
    /// `[T][B][seat][A]` legal masks.
    pub legal: Vec<bool>,
    /// `[T][B][seat]` actions taken.
    pub action: Vec<u32>,
    /// `[seat][T][B]` rewards.
    pub reward: Vec<f32>,
    /// `[T][B]` the episode ended with this step.
    pub done: Vec<bool>,
    /// `[B][seat][F]`: the features after the last step (the critic's bootstrap input).
    pub x_last: Vec<f32>,
    /// `[seat][T][B]` advantages (GAE).
    pub adv: Vec<f32>,
    /// `[seat][T][B]` λ-returns, the critic's targets.
    pub returns: Vec<f32>,
    /// `[seat][T+1][B]` critic values at rollout time (GAE input and the clipped value
    /// loss's reference).
    pub values: Vec<f32>,
    scratch: Scratch,
    sparse: SparseCache,
}

/// The feature rows of the last [`collect`] as sparse rows, when they are sparse enough
/// ([`MAX_SPARSE_DENSITY`]): recorded while collecting instead of the dense `x`, so the
/// passes read them without scanning or storing the dense rows.
#[derive(Clone, Debug, Default)]
struct SparseCache {
    /// Each seat's `T·B × F` rows.
    seats: Option<[Arc<SparseRows<f32>>; NUM_AGENTS]>,
    /// Both seats side by side (`T·B × 2F`), built from `seats` for the critic.
    joint: Option<Arc<SparseRows<f32>>>,
}

/// Reused buffers of [`collect`] and [`critic_values`].
#[derive(Clone, Debug, Default)]
struct Scratch {
    /// One feature row being written.
    row: Vec<f32>,
    obs: Array2<f32>,
    mask: Array2<bool>,
    log_probs: Array2<f32>,
    picked: Vec<usize>,
    workspace: Workspace<f32>,
}

impl Rollout {
    /// Buffers sized for `steps × envs`.
    pub fn new(steps: usize, envs: usize, features: usize, actions: usize) -> Self {
        let n = steps * envs;
        Rollout {
            steps,
            envs,
            features,
            actions,
            x: Vec::new(),
            legal: vec![false; n * NUM_AGENTS * actions],
            action: vec![0; n * NUM_AGENTS],
            reward: vec![0.0; NUM_AGENTS * n],
            done: vec![false; n],
            x_last: vec![0.0; envs * NUM_AGENTS * features],
            adv: vec![0.0; NUM_AGENTS * n],
            returns: vec![0.0; NUM_AGENTS * n],
            values: vec![0.0; NUM_AGENTS * (n + envs)],
            scratch: Scratch {
                row: vec![0.0; features],
                obs: Array2::zeros((envs, features)),
                mask: Array2::from_elem((envs, actions), false),
                log_probs: Array2::zeros((envs, actions)),
                picked: vec![0; envs],
                workspace: Workspace::new(),
            },
            sparse: SparseCache::default(),
        }
    }

    /// The envs `envs` (a column range of every `[T][B]` buffer) as a rollout of their own:
    /// whole trajectories, so losses built on chunks of envs sum to the loss on all of them.
    /// The copy carries no collection scratch.
    pub fn env_slice(&self, envs: std::ops::Range<usize>) -> Rollout {
        let (steps, all, width) = (self.steps, self.envs, envs.len());
        assert!(envs.end <= all, "env_slice: envs {envs:?} of {all}");
        // Rows `t·B + b` of a `[rows][B][k]`-laid-out buffer, for b in `envs`.
        fn columns<T: Copy>(
            v: &[T],
            rows: usize,
            all: usize,
            envs: &std::ops::Range<usize>,
            k: usize,
        ) -> Vec<T> {
            let mut out = Vec::with_capacity(rows * envs.len() * k);
            for t in 0..rows {
                out.extend_from_slice(&v[(t * all + envs.start) * k..(t * all + envs.end) * k]);
            }
            out
        }
        let per_seat = |v: &[f32], rows: usize| -> Vec<f32> {
            (0..NUM_AGENTS)
                .flat_map(|s| {
                    columns(&v[s * rows * all..(s + 1) * rows * all], rows, all, &envs, 1)
                })
                .collect()
        };
        let (f, a) = (self.features, self.actions);
        // Sparse rows (then `x` is empty) are sliced as rows: `t·B + envs` is a run of rows.
        let slice_rows = |rows: &SparseRows<f32>| {
            let mut out = SparseRows::new(rows.ncols());
            for t in 0..steps {
                out.extend(rows.rows_view(t * all + envs.start, t * all + envs.end));
            }
            Arc::new(out)
        };
        let sparse = SparseCache {
            seats: self.cached_seat_rows().map(|seats| seats.each_ref().map(|r| slice_rows(r))),
            joint: self.sparse.joint.as_deref().map(slice_rows),
        };
        Rollout {
            steps,
            envs: width,
            features: f,
            actions: a,
            x: if sparse.seats.is_some() {
                Vec::new()
            } else {
                columns(&self.x, steps, all, &envs, NUM_AGENTS * f)
            },
            sparse,
            legal: columns(&self.legal, steps, all, &envs, NUM_AGENTS * a),
            action: columns(&self.action, steps, all, &envs, NUM_AGENTS),
            reward: per_seat(&self.reward, steps),
            done: columns(&self.done, steps, all, &envs, 1),
            x_last: columns(&self.x_last, 1, all, &envs, NUM_AGENTS * f),
            adv: per_seat(&self.adv, steps),
            returns: per_seat(&self.returns, steps),
            values: per_seat(&self.values, steps + 1),
            ..Default::default()
        }
    }

    /// The seats' sparse rows recorded by [`collect`], if they were sparse enough (then `x`
    /// is empty).
    fn cached_seat_rows(&self) -> Option<&[Arc<SparseRows<f32>>; NUM_AGENTS]> {
        self.sparse.seats.as_ref()
    }

    /// Replace every feature row (`[T][B][seat][F]`, `T·B·2·F` values), for example to
    /// replay recorded data through the critic.
    ///
    /// # Panics
    /// When `x` has the wrong length (a bug in the caller).
    pub fn set_features(&mut self, x: Vec<f32>) {
        assert_eq!(x.len(), self.len() * NUM_AGENTS * self.features, "set_features: length");
        self.x = x;
        self.sparse = SparseCache::default();
    }

    /// Samples `T·B`.
    pub fn len(&self) -> usize {
        self.steps * self.envs
    }

    /// Whether the rollout holds no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Feature row of `seat` at sample `i = t·B + b` (built from the sparse rows when the
    /// rollout holds them so).
    pub fn x_of(&self, i: usize, seat: usize) -> Cow<'_, [f32]> {
        match self.cached_seat_rows() {
            Some(seats) => {
                let mut row = vec![0.0; self.features];
                scatter_row(seats[seat].row(i), &mut row);
                Cow::Owned(row)
            }
            None => {
                let o = (i * NUM_AGENTS + seat) * self.features;
                Cow::Borrowed(&self.x[o..o + self.features])
            }
        }
    }

    /// Legal mask of `seat` at sample `i`.
    pub fn legal_of(&self, i: usize, seat: usize) -> &[bool] {
        let o = (i * NUM_AGENTS + seat) * self.actions;
        &self.legal[o..o + self.actions]
    }

    /// Action of `seat` at sample `i`.
    pub fn action_of(&self, i: usize, seat: usize) -> usize {
        self.action[i * NUM_AGENTS + seat] as usize
    }

    /// `seat`'s feature rows of every sample (`T·B × F`, row `t·B + b`).
    pub fn seat_features(&self, seat: usize) -> Array2<f32> {
        // A recycled buffer, filled row by row: this copy is hundreds of megabytes.
        let sparse = self.cached_seat_rows().map(|s| &s[seat]);
        let mut out = pool::uninit((self.len(), self.features));
        let f = self.features;
        let block = 4096;
        if f == 0 {
            return out;
        }
        let data = out.as_slice_mut().expect("standard layout");
        // Hundreds of megabytes: both cores write.
        data.par_chunks_mut(block * f).enumerate().for_each(|(k, chunk)| {
            for (r, row) in chunk.chunks_mut(f).enumerate() {
                let i = k * block + r;
                match sparse {
                    Some(rows) => {
                        row.fill(0.0);
                        scatter_row(rows.row(i), row);
                    }
                    None => {
                        let o = (i * NUM_AGENTS + seat) * f;
                        row.copy_from_slice(&self.x[o..o + f]);
                    }
                }
            }
        });
        out
    }

    /// `seat`'s feature rows as sparse rows, when few enough entries are non-zero for the
    /// sparse first layer ([`MAX_SPARSE_DENSITY`]; Overcooked's planes), else `None`.
    pub fn seat_rows(&self, seat: usize) -> Option<Arc<SparseRows<f32>>> {
        if let Some(seats) = self.cached_seat_rows() {
            return Some(seats[seat].clone());
        }
        let f = self.features;
        let limit = (MAX_SPARSE_DENSITY * (self.len() * f) as f64) as usize;
        let mut rows = SparseRows::new(f);
        for i in 0..self.len() {
            let o = (i * NUM_AGENTS + seat) * f;
            rows.push_row(&self.x[o..o + f]);
            if rows.nnz() > limit {
                return None;
            }
        }
        Some(Arc::new(rows))
    }

    /// [`Rollout::joint_features`] as sparse rows when sparse enough, else `None`: the
    /// critic's input without a dense copy.
    pub fn joint_rows(&self) -> Option<Arc<SparseRows<f32>>> {
        if let (Some(joint), Some(_)) = (&self.sparse.joint, self.cached_seat_rows()) {
            return Some(joint.clone());
        }
        SparseRows::from_dense_if_sparse(self.joint_features().view(), MAX_SPARSE_DENSITY)
            .map(Arc::new)
    }

    /// `seat`'s legal masks (`T·B × A`).
    pub fn seat_mask(&self, seat: usize) -> Mask {
        Rc::new(Array2::from_shape_fn((self.len(), self.actions), |(i, k)| {
            self.legal_of(i, seat)[k]
        }))
    }

    /// `seat`'s actions (`T·B`).
    pub fn seat_actions(&self, seat: usize) -> Indices {
        (0..self.len()).map(|i| self.action_of(i, seat)).collect()
    }

    /// Both seats' features side by side (`T·B × 2F`): the critic's input. The dense
    /// buffer's `[i][seat][F]` layout is already this matrix; sparse rows are expanded.
    pub fn joint_features(&self) -> CowArray<'_, f32, Ix2> {
        let shape = (self.len(), NUM_AGENTS * self.features);
        match self.cached_seat_rows() {
            Some(seats) => {
                let f = self.features;
                let mut out = Array2::zeros(shape);
                for (i, mut row) in out.rows_mut().into_iter().enumerate() {
                    if let Some(r) = row.as_slice_mut() {
                        for (seat, rows) in seats.iter().enumerate() {
                            scatter_row(rows.row(i), &mut r[seat * f..(seat + 1) * f]);
                        }
                    }
                }
                CowArray::from(out)
            }
            None => CowArray::from(
                ArrayView2::from_shape(shape, &self.x).expect("x holds T·B·2·F values"),
            ),
        }
    }

    /// Both seats' features after the last step (`B × 2F`).
    pub fn joint_features_last(&self) -> ArrayView2<'_, f32> {
        ArrayView2::from_shape((self.envs, NUM_AGENTS * self.features), &self.x_last)
            .expect("x_last holds B·2·F values")
    }

    /// `T × B`: the sample starts an episode (t = 0 or the previous step ended one); Loaded
    /// DiCE's weights restart there.
    pub fn episode_starts(&self) -> Mask {
        Rc::new(Array2::from_shape_fn((self.steps, self.envs), |(t, b)| {
            t == 0 || self.done[(t - 1) * self.envs + b]
        }))
    }

    /// `seat`'s advantages (`T·B`).
    pub fn adv_of(&self, seat: usize) -> &[f32] {
        &self.adv[seat * self.len()..(seat + 1) * self.len()]
    }

    /// Mean reward per episode of `seat` (sum of rewards over finished episodes, or over the
    /// rollout per env when none finished).
    pub fn mean_return(&self, seat: usize) -> f32 {
        let n = self.len();
        let total: f32 = self.reward[seat * n..(seat + 1) * n].iter().sum();
        let episodes = self.done.iter().filter(|&&d| d).count().max(self.envs);
        total / episodes as f32
    }
}

/// Write one sparse row's entries into a zeroed dense row.
fn scatter_row((cols, vals): (&[u32], &[f32]), out: &mut [f32]) {
    for (&c, &v) in cols.iter().zip(vals) {
        out[c as usize] = v;
    }
}

/// Writes an agent's feature row from its observation and legal mask.
#[derive(Clone, Copy, Debug)]
pub struct Features {
    /// Observation length.
    pub obs_dim: usize,
    /// Append the legal mask (as 0/1) after the observation, as the paper's Hanabi agents do.
    pub append_legal: bool,
    /// Action count.
    pub actions: usize,
}

impl Features {
    /// Feature length.
    pub fn len(&self) -> usize {
        self.obs_dim + if self.append_legal { self.actions } else { 0 }
    }

    /// Whether rows are empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Write the row of one agent into `out` (length [`Features::len`]).
    pub fn write(&self, obs: &[f32], legal: &[bool], out: &mut [f32]) {
        out[..self.obs_dim].copy_from_slice(obs);
        if self.append_legal {
            for (o, &l) in out[self.obs_dim..].iter_mut().zip(legal) {
                *o = if l { 1.0 } else { 0.0 };
            }
        }
    }
}

/// Roll out `T = rollout.steps` vectorized steps of `env` from a reset, seat `s` playing
/// policy `seats[s]` (tape-free forward passes; only legal actions are sampled); actions are
/// drawn from `rng`; the reward is the game's plus `shaped_factor` times its shaping reward.
/// Allocates nothing once the buffers are warm.
///
/// # Errors
/// When some seat has no legal action (a broken env).
#[allow(clippy::too_many_arguments)]
pub fn collect(
    env: &mut dyn VecEnv,
    spec: &MlpSpec,
    seats: [&Params<f32>; NUM_AGENTS],
    features: Features,
    shaped_factor: f32,
    rollout: &mut Rollout,
    rng: &mut ChaCha8Rng,
) -> Result<(), NnError> {
    let envs = rollout.envs;
    let n = rollout.len();
    let (od, na, f) = (env.spec().obs_dim, rollout.actions, rollout.features);
    let mut actions = std::mem::take(&mut rollout.action);
    let mut scratch = std::mem::take(&mut rollout.scratch);
    // Each seat's rows are recorded sparsely as they are written (reusing last rollout's
    // buffers once the loss tapes have let go of them), while they stay sparse enough.
    let cached = std::mem::take(&mut rollout.sparse.seats);
    rollout.sparse.joint = None;
    let mut seat_rows: [Arc<SparseRows<f32>>; NUM_AGENTS] = match cached {
        Some(s) => s,
        None => std::array::from_fn(|_| Arc::new(SparseRows::new(f))),
    };
    for rows in seat_rows.iter_mut() {
        match Arc::get_mut(rows) {
            Some(r) => r.clear(f),
            None => *rows = Arc::new(SparseRows::new(f)),
        }
    }
    let total_limit = (MAX_SPARSE_DENSITY * (n * f) as f64) as usize;
    let batch_limit = (MAX_SPARSE_DENSITY * (envs * f) as f64) as usize;
    let mut recording = [true; NUM_AGENTS];
    env.reset();
    for t in 0..rollout.steps {
        {
            let batch = env.batch();
            let obs = batch.obs.as_slice().expect("standard layout");
            let legal = batch.legal.as_slice().expect("standard layout");
            for (seat, params) in seats.iter().enumerate() {
                let rows = Arc::get_mut(&mut seat_rows[seat]).expect("collect owns its rows");
                for b in 0..envs {
                    let i = t * envs + b;
                    let src = (b * NUM_AGENTS + seat) * od;
                    let lsrc = (b * NUM_AGENTS + seat) * na;
                    let xo = (i * NUM_AGENTS + seat) * f;
                    let lo = (i * NUM_AGENTS + seat) * na;
                    rollout.legal[lo..lo + na].copy_from_slice(&legal[lsrc..lsrc + na]);
                    if recording[seat] {
                        features.write(
                            &obs[src..src + od],
                            &legal[lsrc..lsrc + na],
                            &mut scratch.row,
                        );
                        rows.push_row(&scratch.row);
                    } else {
                        features.write(
                            &obs[src..src + od],
                            &legal[lsrc..lsrc + na],
                            &mut rollout.x[xo..xo + f],
                        );
                    }
                    if let Some(row) = scratch.mask.row_mut(b).as_slice_mut() {
                        row.copy_from_slice(&legal[lsrc..lsrc + na]);
                    }
                }
                // The batch's rows: sparse (the rule of `forward_plain`'s own test), or
                // copied into a dense batch.
                let step_rows = recording[seat].then(|| rows.rows_view(t * envs, (t + 1) * envs));
                let logits = match step_rows {
                    Some(v) if v.nnz() <= batch_limit => {
                        spec.forward_plain_sparse(params, v, &mut scratch.workspace)
                    }
                    Some(v) => {
                        scratch.obs.fill(0.0);
                        for (b, mut row) in scratch.obs.rows_mut().into_iter().enumerate() {
                            if let Some(row) = row.as_slice_mut() {
                                scatter_row(v.row(b), row);
                            }
                        }
                        spec.forward_plain(params, scratch.obs.view(), &mut scratch.workspace)
                    }
                    None => {
                        for b in 0..envs {
                            let xo = ((t * envs + b) * NUM_AGENTS + seat) * f;
                            if let Some(row) = scratch.obs.row_mut(b).as_slice_mut() {
                                row.copy_from_slice(&rollout.x[xo..xo + f]);
                            }
                        }
                        spec.forward_plain(params, scratch.obs.view(), &mut scratch.workspace)
                    }
                };
                categorical::log_probs_plain(
                    logits.view(),
                    Some(scratch.mask.view()),
                    &mut scratch.log_probs,
                );
                categorical::sample(scratch.log_probs.view(), rng, &mut scratch.picked)?;
                for (b, &a) in scratch.picked.iter().enumerate() {
                    actions[(t * envs + b) * NUM_AGENTS + seat] = a as u32;
                }
                if recording[seat] && rows.nnz() > total_limit {
                    // Too dense for the sparse kernels: this seat's rows go to `x` from now
                    // on, and those recorded so far too.
                    recording[seat] = false;
                    densify(&mut rollout.x, n * NUM_AGENTS * f, rows, seat, f);
                    rows.clear(f);
                }
            }
        }
        let off = t * envs * NUM_AGENTS;
        let batch = env.step(&actions[off..off + envs * NUM_AGENTS]);
        let reward = batch.reward.as_slice().expect("standard layout");
        let shaped = batch.shaped_reward.as_slice().expect("standard layout");
        for b in 0..envs {
            let i = t * envs + b;
            for seat in 0..NUM_AGENTS {
                let j = b * NUM_AGENTS + seat;
                rollout.reward[seat * n + i] = reward[j] + shaped_factor * shaped[j];
            }
            rollout.done[i] = batch.done[b];
        }
    }
    let batch = env.batch();
    let obs = batch.obs.as_slice().expect("standard layout");
    let legal = batch.legal.as_slice().expect("standard layout");
    for b in 0..envs {
        for seat in 0..NUM_AGENTS {
            let src = (b * NUM_AGENTS + seat) * od;
            let lsrc = (b * NUM_AGENTS + seat) * na;
            let xo = (b * NUM_AGENTS + seat) * f;
            features.write(
                &obs[src..src + od],
                &legal[lsrc..lsrc + na],
                &mut rollout.x_last[xo..xo + f],
            );
        }
    }
    rollout.action = actions;
    rollout.scratch = scratch;
    if recording.iter().all(|&r| r) {
        rollout.sparse.seats = Some(seat_rows);
        // The dense rows are not needed: free them (850 MB for an Overcooked rollout).
        rollout.x = Vec::new();
    } else {
        // `x` holds every row when any seat is dense: expand the seats still sparse.
        for (seat, rows) in seat_rows.iter().enumerate() {
            if recording[seat] {
                densify(&mut rollout.x, n * NUM_AGENTS * f, rows, seat, f);
            }
        }
    }
    Ok(())
}

/// Write `seat`'s sparse `rows` (the first `rows.nrows()` samples) into the dense
/// `[i][seat][F]` buffer `x`, sized to `len` values first.
fn densify(x: &mut Vec<f32>, len: usize, rows: &SparseRows<f32>, seat: usize, f: usize) {
    x.resize(len, 0.0);
    for i in 0..rows.nrows() {
        let o = (i * NUM_AGENTS + seat) * f;
        let out = &mut x[o..o + f];
        out.fill(0.0);
        scatter_row(rows.row(i), out);
    }
}

/// The policy's logits on `seat`'s feature rows of `rollout` (`T·B × A`) on the tape of
/// `params`: from sparse rows when they are sparse enough, with no dense copy of the rollout
/// on the tape. The same numbers as `spec.forward(params, tape.leaf(r.seat_features(seat)))`.
pub fn seat_logits<'t>(
    spec: &MlpSpec,
    params: &[Var<'t, f32>],
    rollout: &Rollout,
    seat: usize,
) -> Var<'t, f32> {
    match rollout.seat_rows(seat) {
        Some(rows) => spec.forward_sparse(params, &rows),
        None => spec.forward(params, params[0].tape().leaf(rollout.seat_features(seat))),
    }
}

/// Fill `rollout.values` with the group critic's values (tape-free) and `rollout.adv` and
/// `rollout.returns` by GAE.
pub fn critic_values(
    spec: &MlpSpec,
    critic: &Params<f32>,
    rollout: &mut Rollout,
    gamma: f32,
    lambda: f32,
) {
    let (t_max, envs) = (rollout.steps, rollout.envs);
    let n = t_max * envs;
    let mut scratch = std::mem::take(&mut rollout.scratch);
    if rollout.sparse.joint.is_none() {
        rollout.sparse.joint = rollout.cached_seat_rows().map(|[r0, r1]| {
            // Row i of the critic's input is seat 0's row i then seat 1's, shifted by F.
            let f = rollout.features;
            let mut joint = SparseRows::new(NUM_AGENTS * f);
            joint.reserve(n, r0.nnz() + r1.nnz());
            for i in 0..n {
                joint.push_sparse(r0.row(i), 0);
                joint.push_sparse(r1.row(i), f);
                joint.finish_row();
            }
            Arc::new(joint)
        });
    }
    {
        let v = match &rollout.sparse.joint {
            Some(rows) => spec.forward_plain_sparse(critic, rows.view(), &mut scratch.workspace),
            None => {
                let x = rollout.joint_features();
                spec.forward_plain(critic, x.view(), &mut scratch.workspace)
            }
        };
        for seat in 0..NUM_AGENTS {
            let base = seat * (n + envs);
            for i in 0..n {
                rollout.values[base + i] = v[(i, seat)];
            }
        }
    }
    {
        let v = spec.forward_plain(critic, rollout.joint_features_last(), &mut scratch.workspace);
        for seat in 0..NUM_AGENTS {
            let base = seat * (n + envs);
            for b in 0..envs {
                rollout.values[base + n + b] = v[(b, seat)];
            }
        }
    }
    rollout.scratch = scratch;
    for seat in 0..NUM_AGENTS {
        let base = seat * (n + envs);
        gae(
            &rollout.reward[seat * n..(seat + 1) * n],
            &rollout.values[base..base + n + envs],
            &rollout.done,
            t_max,
            envs,
            gamma,
            lambda,
            &mut rollout.adv[seat * n..(seat + 1) * n],
            &mut rollout.returns[seat * n..(seat + 1) * n],
        );
    }
}

/// PPO's clipped value loss of a group critic on the tape:
/// `vf_coef · mean over samples and seats of ½·max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²)`
/// with `V_old` the values recorded at rollout time.
pub fn critic_loss<'t>(
    spec: &MlpSpec,
    critic: &[Var<'t, f32>],
    rollout: &Rollout,
    vf_coef: f32,
    clip: f32,
) -> Var<'t, f32> {
    let tape: &'t Tape<f32> = critic[0].tape();
    let n = rollout.len();
    let envs = rollout.envs;
    // Sparse rows (Overcooked) need no dense copy of the rollout on the tape.
    let v = match rollout.joint_rows() {
        Some(rows) => spec.forward_sparse(critic, &rows),
        None => spec.forward(critic, tape.leaf(rollout.joint_features().to_owned())),
    };
    let target = Array2::from_shape_fn((n, NUM_AGENTS), |(i, s)| rollout.returns[s * n + i]);
    let old = Array2::from_shape_fn((n, NUM_AGENTS), |(i, s)| rollout.values[s * (n + envs) + i]);
    let value = v.value();
    let inside =
        Rc::new(Array2::from_shape_fn((n, NUM_AGENTS), |ix| (value[ix] - old[ix]).abs() <= clip));
    let edge = Array2::from_shape_fn((n, NUM_AGENTS), |ix| {
        old[ix] + clip * (value[ix] - old[ix]).signum()
    });
    let clipped = tape.select(&inside, v, tape.leaf(edge));
    let target = tape.leaf(target);
    let unclipped_sq = (v - target).square();
    let clipped_sq = (clipped - target).square();
    let (u, c) = (unclipped_sq.value(), clipped_sq.value());
    let larger = Rc::new(Array2::from_shape_fn((n, NUM_AGENTS), |ix| u[ix] >= c[ix]));
    tape.select(&larger, unclipped_sq, clipped_sq).mean().scale(0.5 * vf_coef)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A slice of envs holds exactly those envs' samples, seat by seat, with their
    /// episode starts.
    #[test]
    fn env_slice_keeps_the_chosen_envs_trajectories() {
        let (steps, envs, f, a) = (3, 5, 2, 3);
        let mut r = Rollout::new(steps, envs, f, a);
        let n = steps * envs;
        // Mostly zeros, so the rows can also be held sparsely (as `collect` keeps them).
        r.set_features(
            (0..n * NUM_AGENTS * f).map(|i| if i % 7 == 0 { i as f32 } else { 0.0 }).collect(),
        );
        r.legal.iter_mut().enumerate().for_each(|(i, v)| *v = i % 3 != 0);
        r.action.iter_mut().enumerate().for_each(|(i, v)| *v = (i % 3) as u32);
        r.done.iter_mut().enumerate().for_each(|(i, v)| *v = i % 4 == 1);
        for buf in [&mut r.reward, &mut r.adv, &mut r.returns] {
            buf.iter_mut().enumerate().for_each(|(i, v)| *v = 0.5 * i as f32);
        }
        r.values.iter_mut().enumerate().for_each(|(i, v)| *v = -(i as f32));
        r.x_last.iter_mut().enumerate().for_each(|(i, v)| *v = 100.0 + i as f32);
        let mut sparse = r.clone();
        let seats = [0, 1].map(|seat| {
            let mut rows = SparseRows::new(f);
            (0..n).for_each(|i| rows.push_row(&r.x_of(i, seat)));
            Arc::new(rows)
        });
        (sparse.sparse.seats, sparse.x) = (Some(seats), Vec::new());
        for seat in 0..NUM_AGENTS {
            assert_eq!(
                sparse.env_slice(1..4).seat_features(seat),
                r.env_slice(1..4).seat_features(seat)
            );
        }
        let c = r.env_slice(1..4);
        assert_eq!((c.steps, c.envs, c.len()), (steps, 3, 9));
        let starts = (r.episode_starts(), c.episode_starts());
        for t in 0..steps {
            for (k, b) in (1..4).enumerate() {
                let (i, j) = (t * envs + b, t * 3 + k);
                for seat in 0..NUM_AGENTS {
                    assert_eq!(c.x_of(j, seat), r.x_of(i, seat));
                    assert_eq!(c.legal_of(j, seat), r.legal_of(i, seat));
                    assert_eq!(c.action_of(j, seat), r.action_of(i, seat));
                    assert_eq!(c.adv_of(seat)[j], r.adv_of(seat)[i]);
                    assert_eq!(c.reward[seat * 9 + j], r.reward[seat * n + i]);
                    assert_eq!(c.returns[seat * 9 + j], r.returns[seat * n + i]);
                    assert_eq!(c.values[seat * 12 + j], r.values[seat * (n + envs) + i]);
                }
                assert_eq!(c.done[j], r.done[i]);
                assert_eq!(starts.1[(t, k)], starts.0[(t, b)]);
            }
        }
        assert_eq!(c.values[12 + 9 + 2], r.values[(n + envs) + n + 3], "bootstrap row");
        assert_eq!(&c.x_last[..NUM_AGENTS * f], &r.x_last[NUM_AGENTS * f..2 * NUM_AGENTS * f]);
    }

    #[test]
    fn gae_matches_a_hand_worked_two_step_episode() {
        // One env, rewards 1 then 2, episode ends at t=1; values 0.5, 0.25, bootstrap 9 (ignored).
        let (mut adv, mut ret) = ([0.0; 2], [0.0; 2]);
        gae(&[1.0, 2.0], &[0.5, 0.25, 9.0], &[false, true], 2, 1, 0.9, 0.8, &mut adv, &mut ret);
        let d1 = 2.0 - 0.25;
        let d0 = 1.0 + 0.9 * 0.25 - 0.5;
        assert!((adv[1] - d1).abs() < 1e-6);
        assert!((adv[0] - (d0 + 0.9 * 0.8 * d1)).abs() < 1e-6);
        assert!((ret[0] - (adv[0] + 0.5)).abs() < 1e-6);
    }

    #[test]
    fn normalization_gives_zero_mean_unit_std() {
        let mut v = [1.0, 2.0, 3.0, 6.0];
        normalize(&mut v);
        let mean: f32 = v.iter().sum::<f32>() / 4.0;
        let var: f32 = v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-4);
    }

    fn filled_rollout() -> Rollout {
        let mut r = Rollout::new(2, 3, 2, 2);
        r.set_features((0..2 * 3 * 2 * 2).map(|i| ((i * 7) % 5) as f32 * 0.3 - 0.5).collect());
        for (i, x) in r.x_last.iter_mut().enumerate() {
            *x = ((i * 3) % 4) as f32 * 0.2;
        }
        for (i, v) in r.reward.iter_mut().enumerate() {
            *v = (i as f32 * 0.37).sin();
        }
        r
    }

    #[test]
    fn clipped_value_loss_equals_half_squared_error_at_the_rollout_values() {
        let shape =
            PolicyShape { actions: 2, features: 2, hidden: vec![4], activation: Activation::Tanh };
        let spec = shape.critic();
        let critic: Params<f32> = spec.init(&mut ChaCha8Rng::seed_from_u64(3));
        let mut r = filled_rollout();
        critic_values(&spec, &critic, &mut r, 0.9, 0.8);
        let tape = Tape::new();
        let loss = critic_loss(&spec, &critic.to_tape(&tape), &r, 0.5, 0.2).item();
        // Independent computation: the critic's plain outputs against the λ-returns.
        let n = r.len();
        let v =
            spec.forward_plain(&critic, r.joint_features().view(), &mut Workspace::new()).clone();
        let mut se = 0.0;
        for i in 0..n {
            for s in 0..NUM_AGENTS {
                se += (v[(i, s)] - r.returns[s * n + i]).powi(2);
            }
        }
        let expected = 0.5 * 0.5 * se / (n * NUM_AGENTS) as f32;
        assert!((loss - expected).abs() < 1e-5, "{loss} vs {expected}");
    }

    /// Collected feature rows, however they are stored (sparse for Overcooked, dense for
    /// denser games), read back through every view as the env's own observations.
    #[test]
    fn collected_rows_read_back_as_the_envs_observations() {
        use crate::env;
        let mut stored_sparse = Vec::new();
        for name in ["overcooked:cramped_room", "storm", "hanabi:3x3"] {
            let envs = 16;
            let mut e = env::make(name, envs, 7, &Default::default()).expect(name);
            let es = e.spec().clone();
            let features =
                Features { obs_dim: es.obs_dim, append_legal: false, actions: es.num_actions };
            let shape = PolicyShape {
                actions: es.num_actions,
                features: features.len(),
                hidden: vec![8],
                activation: Activation::Tanh,
            };
            let spec = shape.policy();
            let p: Params<f32> = spec.init(&mut ChaCha8Rng::seed_from_u64(1));
            let mut r = Rollout::new(3, envs, shape.features, shape.actions);
            let mut rng = ChaCha8Rng::seed_from_u64(2);
            collect(e.as_mut(), &spec, [&p, &p], features, 0.0, &mut r, &mut rng)
                .expect("legal actions exist");
            // The first step's rows are the reset observations of the same envs.
            let mut fresh = env::make(name, envs, 7, &Default::default()).expect(name);
            let obs = fresh.reset().obs.clone();
            for b in 0..envs {
                for seat in 0..NUM_AGENTS {
                    let want: Vec<f32> = obs.slice(ndarray::s![b, seat, ..]).to_vec();
                    assert_eq!(&*r.x_of(b, seat), &want[..], "{name} env {b} seat {seat}");
                }
            }
            // Again: this collect reuses the first one's buffers.
            collect(e.as_mut(), &spec, [&p, &p], features, 0.0, &mut r, &mut rng)
                .expect("legal actions exist");
            let joint = r.joint_features();
            for seat in 0..NUM_AGENTS {
                let dense = r.seat_features(seat);
                for i in 0..r.len() {
                    assert_eq!(dense.row(i).as_slice().unwrap(), &*r.x_of(i, seat), "{name} {i}");
                    let f = r.features;
                    assert_eq!(
                        joint.row(i).slice(ndarray::s![seat * f..(seat + 1) * f]),
                        dense.row(i)
                    );
                }
                if let Some(rows) = r.seat_rows(seat) {
                    assert_eq!(rows.to_dense(), dense, "{name} sparse rows");
                }
            }
            if let Some(rows) = r.joint_rows() {
                assert_eq!(rows.to_dense(), joint.to_owned(), "{name} joint rows");
            }
            stored_sparse.push(r.sparse.seats.is_some());
        }
        // Overcooked's planes and STORM's grid are sparse; Hanabi's card knowledge is not:
        // both storage paths were read back.
        assert_eq!(stored_sparse, [true, true, false]);
    }

    #[test]
    fn sparse_critic_values_match_the_dense_forward_pass() {
        use crate::env;
        let mut e = env::make("overcooked:cramped_room", 8, 3, &Default::default()).expect("env");
        let es = e.spec().clone();
        let features =
            Features { obs_dim: es.obs_dim, append_legal: false, actions: es.num_actions };
        let shape = PolicyShape {
            actions: es.num_actions,
            features: features.len(),
            hidden: vec![16],
            activation: Activation::Tanh,
        };
        let (policy, critic) = (shape.policy(), shape.critic());
        let p: Params<f32> = policy.init(&mut ChaCha8Rng::seed_from_u64(1));
        let c: Params<f32> = critic.init(&mut ChaCha8Rng::seed_from_u64(2));
        let mut r = Rollout::new(5, 8, shape.features, shape.actions);
        collect(
            e.as_mut(),
            &policy,
            [&p, &p],
            features,
            0.0,
            &mut r,
            &mut ChaCha8Rng::seed_from_u64(4),
        )
        .expect("legal actions exist");
        critic_values(&critic, &c, &mut r, 0.9, 0.8);
        // Independent: the dense product on the expanded rows, by ndarray's `dot`.
        let x = r.joint_features().to_owned();
        let (w0, b0) = (&c.entries[0].1, &c.entries[1].1);
        let (w1, b1) = (&c.entries[2].1, &c.entries[3].1);
        let h = (x.dot(w0) + b0).mapv(f32::tanh);
        let v = h.dot(w1) + b1;
        let n = r.len();
        for i in 0..n {
            for seat in 0..NUM_AGENTS {
                let got = r.values[seat * (n + r.envs) + i];
                assert!((got - v[(i, seat)]).abs() < 1e-4, "{i} {seat}: {got} vs {}", v[(i, seat)]);
            }
        }
        // And the taped critic loss reads the same values (clip inactive at V = V_old).
        let tape = Tape::new();
        let loss = critic_loss(&critic, &c.to_tape(&tape), &r, 1.0, 0.2).item();
        let mut se = 0.0;
        for i in 0..n {
            for s in 0..NUM_AGENTS {
                se += (r.values[s * (n + r.envs) + i] - r.returns[s * n + i]).powi(2);
            }
        }
        let want = 0.5 * se / (n * NUM_AGENTS) as f32;
        assert!((loss - want).abs() < 1e-5 * want.max(1.0), "{loss} vs {want}");
    }

    #[test]
    fn sampling_never_picks_an_illegal_action() {
        use crate::env;
        // Hanabi masks actions in most states, so sampling must respect them.
        let mut e = env::make("hanabi:3x3", 64, 0, &Default::default()).expect("hanabi:3x3");
        let spec0 = e.spec().clone();
        let features =
            Features { obs_dim: spec0.obs_dim, append_legal: false, actions: spec0.num_actions };
        let shape = PolicyShape {
            actions: spec0.num_actions,
            features: features.len(),
            hidden: vec![8],
            activation: Activation::Tanh,
        };
        let spec = shape.policy();
        let p: Params<f32> = spec.init(&mut ChaCha8Rng::seed_from_u64(1));
        let mut r = Rollout::new(spec0.episode_len.clamp(1, 4), 64, shape.features, shape.actions);
        collect(
            e.as_mut(),
            &spec,
            [&p, &p],
            features,
            0.0,
            &mut r,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .expect("legal actions exist");
        for i in 0..r.len() {
            for s in 0..NUM_AGENTS {
                assert!(r.legal_of(i, s)[r.action_of(i, s)], "sample {i} seat {s}");
            }
        }
    }
}
