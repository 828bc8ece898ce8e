//! The buffers of one rollout of one group ([`Rollout`]): its layouts, its views for the
//! losses (per seat, joint, sparse or dense) and its summaries (episode starts, returns).

use std::borrow::Cow;
use std::rc::Rc;
use std::sync::Arc;

use ndarray::{Array2, ArrayView2, CowArray, Ix2};
use rayon::prelude::*;

use crate::autodiff::sparse::{SparseRows, MAX_SPARSE_DENSITY};
use crate::autodiff::{pool, Indices, Mask};
use crate::env::NUM_AGENTS;
use crate::nn::{KnownForward, Workspace};

use super::layout::{Interleaved, SeatMajor};
use super::Start;

/// The buffers of one rollout of one group: `T` vectorized steps of `B` envs, plus the
/// scratch the tape-free policy forward passes reuse (nothing is allocated per step).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// T.
    pub(super) steps: usize,
    /// B.
    pub(super) envs: usize,
    /// Feature length F.
    pub(super) features: usize,
    /// Action count A.
    pub(super) actions: usize,
    /// `[T][B][seat][F]` feature rows the actions were chosen from, dense; empty while the
    /// rows are held sparsely (`sparse.seats`): an Overcooked rollout's dense rows are 850 MB
    /// of mostly zeros. Read them with [`Rollout::x_of`] and the `seat_*` / `joint_*` views.
    pub(super) x: Vec<f32>,
    /// `[T][B][seat][A]` legal masks.
    pub(super) legal: Vec<bool>,
    /// `[T][B][seat]` actions taken.
    pub(super) action: Vec<u32>,
    /// `[seat][T][B]` rewards.
    pub(super) reward: Vec<f32>,
    /// `[T][B]` the episode ended with this step.
    pub(super) done: Vec<bool>,
    /// `[T][B]` the step ended in a state the env marks (`env::Game::marks`).
    pub(super) marked: Vec<bool>,
    /// `[B][seat][F]`: the features after the last step (the critic's bootstrap input).
    pub(super) x_last: Vec<f32>,
    /// `[seat][T][B]` advantages (GAE).
    pub(super) adv: Vec<f32>,
    /// `[seat][T][B]` λ-returns, the critic's targets.
    pub(super) returns: Vec<f32>,
    /// `[seat][T+1][B]` critic values at rollout time (GAE input and the clipped value
    /// loss's reference).
    pub(super) values: Vec<f32>,
    /// `[seat][B]`: each env's return so far, at the rollout's first step, of the episode
    /// then in progress (zero when the rollout started from a reset): what the rewards of
    /// earlier rollouts add to an episode that this one finishes.
    pub(super) carry: Vec<f32>,
    /// The next [`super::collect`] resets the envs whatever its [`super::Start`]: the buffer
    /// is new, or its envs were re-made.
    pub(super) restart: bool,
    /// The `carry` of the next continued collect, when it comes from a checkpoint instead
    /// of this buffer's last rollout ([`Rollout::resume_episodes`]).
    pub(super) resumed: Option<Vec<f32>>,
    pub(super) scratch: Scratch,
    pub(super) sparse: SparseCache,
    pub(super) known: KnownPasses,
    /// What a group with a switch step holds besides (its critic's view, who acted, the
    /// parts); `None` for every other group.
    pub(crate) switches: Option<Box<super::switch::Switches>>,
}

/// The feature rows of the last [`super::collect`] as sparse rows, when they are sparse
/// enough ([`MAX_SPARSE_DENSITY`]): recorded while collecting instead of the dense `x`, so
/// the passes read them without scanning or storing the dense rows.
#[derive(Clone, Debug, Default)]
pub(super) struct SparseCache {
    /// Each seat's `T·B × F` rows.
    pub(super) seats: Option<[Arc<SparseRows<f32>>; NUM_AGENTS]>,
    /// Both seats side by side (`T·B × 2F`), built from `seats` for the critic.
    pub(super) joint: Option<Arc<SparseRows<f32>>>,
}

/// The tape-free passes of the last [`super::collect`] and [`super::critic_values`] over the
/// whole rollout, kept (when [`Rollout::keep_forward_passes`] asks) for the taped passes of
/// the losses that read the same sparse rows at the same parameter values: each seat's
/// policy, batch by batch, and the critic.
#[derive(Clone, Debug, Default)]
pub(super) struct KnownPasses {
    pub(super) keep: bool,
    pub(super) seats: [KnownForward<f32>; NUM_AGENTS],
    pub(super) critic: KnownForward<f32>,
}

impl KnownPasses {
    /// Forget every pass (the rows changed).
    pub(super) fn clear(&mut self) {
        self.seats.iter_mut().for_each(KnownForward::clear);
        self.critic.clear();
    }
}

/// Reused buffers of [`super::collect`] and [`super::critic_values`].
#[derive(Clone, Debug, Default)]
pub(super) struct Scratch {
    /// One feature row being written.
    pub(super) row: Vec<f32>,
    pub(super) obs: Array2<f32>,
    pub(super) mask: Array2<bool>,
    pub(super) log_probs: Array2<f32>,
    pub(super) picked: Vec<usize>,
    pub(super) workspace: Workspace<f32>,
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
            legal: vec![false; Interleaved { width: actions }.len(n)],
            action: vec![0; Interleaved { width: 1 }.len(n)],
            reward: vec![0.0; SeatMajor { len: n }.total()],
            done: vec![false; n],
            marked: vec![false; n],
            x_last: vec![0.0; Interleaved { width: features }.len(envs)],
            adv: vec![0.0; SeatMajor { len: n }.total()],
            returns: vec![0.0; SeatMajor { len: n }.total()],
            values: vec![0.0; SeatMajor { len: n + envs }.total()],
            carry: vec![0.0; SeatMajor { len: envs }.total()],
            restart: true,
            resumed: None,
            scratch: Scratch {
                row: vec![0.0; features],
                obs: Array2::zeros((envs, features)),
                mask: Array2::from_elem((envs, actions), false),
                log_probs: Array2::zeros((envs, actions)),
                picked: vec![0; envs],
                workspace: Workspace::new(),
            },
            sparse: SparseCache::default(),
            known: KnownPasses::default(),
            switches: None,
        }
    }

    /// Keep the policies' and the critic's tape-free passes over the whole rollout (each
    /// layer's output: about `T·B·(2·Σ hidden + A)` values per seat and critic), so that a
    /// loss reading the same rows at the same parameter values takes them instead of
    /// computing the forward pass again. Off by default; a trainer whose losses read the
    /// whole rollout on one tape turns it on.
    pub(crate) fn keep_forward_passes(&mut self, keep: bool) {
        self.known.keep = keep;
        if !keep {
            self.known = KnownPasses::default();
        }
    }

    /// `seat`'s policy pass of the last collect, when kept ([`Rollout::keep_forward_passes`]).
    pub(crate) fn known_policy(&self, seat: usize) -> Option<&KnownForward<f32>> {
        self.known.keep.then(|| &self.known.seats[seat])
    }

    /// The critic's pass of the last [`super::critic_values`], when kept.
    pub(crate) fn known_critic(&self) -> Option<&KnownForward<f32>> {
        self.known.keep.then_some(&self.known.critic)
    }

    /// Layout of the feature rows `x` and `x_last`.
    pub fn row_layout(&self) -> Interleaved {
        Interleaved { width: self.features }
    }

    /// Layout of the legal masks.
    pub(crate) fn mask_layout(&self) -> Interleaved {
        Interleaved { width: self.actions }
    }

    /// Layout of `reward`, `adv` and `returns` (`[seat][T·B]`).
    pub(crate) fn sample_layout(&self) -> SeatMajor {
        SeatMajor { len: self.len() }
    }

    /// Layout of `values` (`[seat][(T+1)·B]`: the last `B` of each seat bootstrap).
    pub(crate) fn value_layout(&self) -> SeatMajor {
        SeatMajor { len: self.len() + self.envs }
    }

    /// The envs `envs` (a column range of every `[T][B]` buffer) as a rollout of their own:
    /// whole trajectories, so losses built on chunks of envs sum to the loss on all of them.
    /// The copy carries no collection scratch.
    pub(crate) fn env_slice(&self, envs: std::ops::Range<usize>) -> Rollout {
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
        let per_seat = |v: &[f32], layout: SeatMajor| -> Vec<f32> {
            let rows = layout.len / all;
            (0..NUM_AGENTS).flat_map(|s| columns(&v[layout.seat(s)], rows, all, &envs, 1)).collect()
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
        let (samples, values) = (self.sample_layout(), self.value_layout());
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
            reward: per_seat(&self.reward, samples),
            done: columns(&self.done, steps, all, &envs, 1),
            x_last: columns(&self.x_last, 1, all, &envs, NUM_AGENTS * f),
            adv: per_seat(&self.adv, samples),
            returns: per_seat(&self.returns, samples),
            values: per_seat(&self.values, values),
            carry: per_seat(&self.carry, SeatMajor { len: all }),
            switches: self.switches.as_ref().map(|s| Box::new(s.env_slice(envs.clone()))),
            ..Default::default()
        }
    }

    /// The seats' sparse rows recorded by [`super::collect`], if they were sparse enough
    /// (then `x` is empty).
    pub(super) fn cached_seat_rows(&self) -> Option<&[Arc<SparseRows<f32>>; NUM_AGENTS]> {
        self.sparse.seats.as_ref()
    }

    /// Replace every feature row (`[T][B][seat][F]`, `T·B·2·F` values), for example to
    /// replay recorded data through the critic.
    ///
    /// # Panics
    /// When `x` has the wrong length (a bug in the caller).
    pub(crate) fn set_features(&mut self, x: Vec<f32>) {
        assert_eq!(x.len(), self.row_layout().len(self.len()), "set_features: length");
        self.x = x;
        self.sparse = SparseCache::default();
        self.known.clear();
    }

    /// T: the vectorized steps.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// B: the envs stepped side by side.
    pub fn envs(&self) -> usize {
        self.envs
    }

    /// The sample `i = t·B + b` of step `t` in env `b`: the index every per-sample
    /// accessor takes.
    pub(crate) fn sample(&self, t: usize, b: usize) -> usize {
        t * self.envs + b
    }

    /// `[seat][B]`: each env's return so far, at the rollout's first step, of the episode
    /// then in progress (zero for a rollout that started from a reset).
    pub fn carry(&self) -> &[f32] {
        &self.carry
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
    pub fn x_of(&self, seat: usize, i: usize) -> Cow<'_, [f32]> {
        match self.cached_seat_rows() {
            Some(seats) => {
                let mut row = vec![0.0; self.features];
                scatter_row(seats[seat].row(i), &mut row);
                Cow::Owned(row)
            }
            None => Cow::Borrowed(&self.x[self.row_layout().at(seat, i)]),
        }
    }

    /// Legal mask of `seat` at sample `i`.
    pub(crate) fn legal_of(&self, seat: usize, i: usize) -> &[bool] {
        &self.legal[self.mask_layout().at(seat, i)]
    }

    /// Action of `seat` at sample `i`.
    pub(crate) fn action_of(&self, seat: usize, i: usize) -> usize {
        self.action[Interleaved { width: 1 }.at(seat, i).start] as usize
    }

    /// Reward of `seat` at sample `i`.
    pub(crate) fn reward_at(&self, seat: usize, i: usize) -> f32 {
        self.reward[self.sample_layout().at(seat, i)]
    }

    /// Whether the episode ended with sample `i`.
    pub(crate) fn done_at(&self, i: usize) -> bool {
        self.done[i]
    }

    /// Whether sample `i`'s step ended in a marked state (`env::Game::marks`).
    pub(crate) fn marked_at(&self, i: usize) -> bool {
        self.marked[i]
    }

    /// Critic value of `seat` at sample `i` (`i` in `T·B..(T+1)·B`: the bootstrap row).
    pub(crate) fn value_of(&self, seat: usize, i: usize) -> f32 {
        self.values[self.value_layout().at(seat, i)]
    }

    /// `seat`'s feature rows of every sample (`T·B × F`, row `t·B + b`).
    pub fn seat_features(&self, seat: usize) -> Array2<f32> {
        // A recycled buffer, filled row by row: this copy is hundreds of megabytes.
        let sparse = self.cached_seat_rows().map(|s| &s[seat]);
        let mut out = pool::uninit((self.len(), self.features));
        let (f, layout) = (self.features, self.row_layout());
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
                    None => row.copy_from_slice(&self.x[layout.at(seat, i)]),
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
        let (f, layout) = (self.features, self.row_layout());
        let limit = (MAX_SPARSE_DENSITY * (self.len() * f) as f64) as usize;
        let mut rows = SparseRows::new(f);
        for i in 0..self.len() {
            rows.push_row(&self.x[layout.at(seat, i)]);
            if rows.nnz() > limit {
                return None;
            }
        }
        Some(Arc::new(rows))
    }

    /// [`Rollout::joint_features`] as sparse rows when sparse enough, else `None`: the
    /// critic's input without a dense copy.
    pub(crate) fn joint_rows(&self) -> Option<Arc<SparseRows<f32>>> {
        if let (Some(joint), Some(_)) = (&self.sparse.joint, self.cached_seat_rows()) {
            return Some(joint.clone());
        }
        SparseRows::from_dense_if_sparse(self.joint_features().view(), MAX_SPARSE_DENSITY)
            .map(Arc::new)
    }

    /// `seat`'s legal masks (`T·B × A`).
    pub fn seat_mask(&self, seat: usize) -> Mask {
        Rc::new(Array2::from_shape_fn((self.len(), self.actions), |(i, k)| {
            self.legal_of(seat, i)[k]
        }))
    }

    /// `seat`'s actions (`T·B`).
    pub fn seat_actions(&self, seat: usize) -> Indices {
        (0..self.len()).map(|i| self.action_of(seat, i)).collect()
    }

    /// Both seats' features side by side (`T·B × 2F`): the critic's input. The dense
    /// buffer's `[i][seat][F]` layout is already this matrix; sparse rows are expanded.
    pub(crate) fn joint_features(&self) -> CowArray<'_, f32, Ix2> {
        let shape = (self.len(), NUM_AGENTS * self.features);
        match self.cached_seat_rows() {
            Some(seats) => {
                let layout = self.row_layout();
                let mut out = Array2::zeros(shape);
                for (i, mut row) in out.rows_mut().into_iter().enumerate() {
                    if let Some(r) = row.as_slice_mut() {
                        for (seat, rows) in seats.iter().enumerate() {
                            // Row i of the matrix is sample i's `[seat][F]` block.
                            scatter_row(rows.row(i), &mut r[layout.at(seat, 0)]);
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
    /// DiCE's weights restart there. A rollout that continues its envs' episodes restarts
    /// them at t = 0 too: the weights of the steps before it belong to the last update.
    pub fn episode_starts(&self) -> Mask {
        Rc::new(Array2::from_shape_fn((self.steps, self.envs), |(t, b)| {
            t == 0 || self.done[(t - 1) * self.envs + b]
        }))
    }

    /// `seat`'s advantages (`T·B`).
    pub fn adv_of(&self, seat: usize) -> &[f32] {
        &self.adv[self.sample_layout().seat(seat)]
    }

    /// `seat`'s rewards (`T·B`).
    pub(crate) fn reward_of(&self, seat: usize) -> &[f32] {
        &self.reward[self.sample_layout().seat(seat)]
    }

    /// Mean return of `seat` over the episodes that finished within this rollout: each one's
    /// rewards from its first step, those of earlier rollouts included (`carry`) when the
    /// rollout continued its envs' episodes. Episodes the rollout cut count only once they
    /// finish. When none finished, the mean over envs of the return so far of the episodes
    /// in progress at the rollout's end (for a rollout that started from a reset, its rewards
    /// per env), so that a run whose episodes outlast a rollout still logs something.
    pub(crate) fn mean_return(&self, seat: usize) -> f32 {
        let envs = self.envs;
        let rewards = self.reward_of(seat);
        let carry = &self.carry[SeatMajor { len: envs }.seat(seat)];
        // The step with which each env's last finished episode ended.
        let mut last_end = vec![None; envs];
        for (i, _) in self.done.iter().enumerate().filter(|(_, &d)| d) {
            last_end[i % envs.max(1)] = Some(i / envs.max(1));
        }
        let episodes = self.done.iter().filter(|&&d| d).count();
        // Summed in sample order (as the total of every reward, when no episode was cut):
        // a rollout whose episodes all finish reports the same bits as plain sum / count.
        let (total, carried, count): (f32, f32, usize) = if episodes == 0 {
            (rewards.iter().sum(), carry.iter().sum(), envs)
        } else {
            let finished = |i: usize| last_end[i % envs].is_some_and(|t| i / envs <= t);
            let total = rewards.iter().enumerate().filter(|(i, _)| finished(*i)).map(|(_, r)| r);
            let carried = (0..envs).filter(|&b| last_end[b].is_some()).map(|b| &carry[b]);
            (total.sum(), carried.sum(), episodes)
        };
        // Zero carries (every rollout that started from a reset) leave the sum's bits alone.
        let total = if carried != 0.0 { total + carried } else { total };
        total / count as f32
    }

    /// How a collect asked to start from `start` starts (from a reset where the episodes
    /// were restarted since the last one), with `carry` set for it.
    pub(super) fn begin_collect(&mut self, start: Start) -> Start {
        let start = if self.restart { Start::Reset } else { start };
        // The returns of the episodes this rollout takes over, before its rewards overwrite
        // them.
        self.carry_episodes(start);
        self.restart = false;
        start
    }

    /// Set `carry` for a rollout that follows this one on the same envs: continued, the
    /// rewards since each env's last episode end are carried on; after a reset, zero.
    pub(super) fn carry_episodes(&mut self, start: Start) {
        let resumed = self.resumed.take();
        self.carry = match (start, resumed) {
            (Start::Continue, Some(saved)) => saved,
            (Start::Continue, None) => self.returns_in_progress(),
            (Start::Reset, _) => vec![0.0; SeatMajor { len: self.envs }.total()],
        };
    }

    /// `[seat][B]`: each env's return so far, after this rollout's last step, of the episode
    /// then in progress (`carry` plus the rewards since the env's last episode end).
    fn returns_in_progress(&self) -> Vec<f32> {
        let (envs, samples) = (self.envs, self.sample_layout());
        let carried = SeatMajor { len: envs };
        let mut out = vec![0.0; carried.total()];
        for seat in 0..NUM_AGENTS {
            for b in 0..envs {
                let mut acc = self.carry[carried.at(seat, b)];
                for t in 0..self.steps {
                    let i = t * envs + b;
                    acc = if self.done[i] { 0.0 } else { acc + self.reward[samples.at(seat, i)] };
                }
                out[carried.at(seat, b)] = acc;
            }
        }
        out
    }

    /// What a continued collect into this buffer takes over from the last one: whether it
    /// goes on with the envs' episodes, and their returns so far. With the envs' snapshot,
    /// all a checkpoint needs to continue `continue_episodes` rollouts exactly.
    pub(crate) fn episodes(&self) -> EpisodeCarry {
        let returns = self.resumed.clone().unwrap_or_else(|| self.returns_in_progress());
        let clock = self.switches.as_ref().map(|s| s.clock.clone());
        EpisodeCarry { continues: !self.restart, returns, clock }
    }

    /// Take over `carry` ([`Rollout::episodes`] of a buffer of the same size, saved or of
    /// another group) for the next collect.
    ///
    /// # Errors
    /// When `carry` holds returns for another number of envs.
    pub(crate) fn resume_episodes(&mut self, carry: EpisodeCarry) -> Result<(), ResumeError> {
        let expected = SeatMajor { len: self.envs }.total();
        if carry.returns.len() != expected {
            return Err(ResumeError { found: carry.returns.len(), expected });
        }
        self.restart = !carry.continues;
        self.resumed = Some(carry.returns);
        if let Some(switches) = &mut self.switches {
            match carry.clock {
                Some(clock) => switches.clock = clock,
                // Without each env's place in its episode there is no switch step to go on
                // with: the next collect starts new episodes.
                None => self.restart = true,
            }
        }
        Ok(())
    }

    /// The next [`super::collect()`] into this buffer resets its envs and carries no return:
    /// for envs that were just made.
    pub(crate) fn restart_episodes(&mut self) {
        self.restart = true;
        self.resumed = None;
    }
}

/// Writers for tests that build a rollout by hand instead of collecting one.
#[cfg(test)]
impl Rollout {
    /// Set `seat`'s reward at sample `i`.
    pub(crate) fn set_reward(&mut self, seat: usize, i: usize, reward: f32) {
        let at = self.sample_layout().at(seat, i);
        self.reward[at] = reward;
    }

    /// Set `seat`'s advantage at sample `i`.
    pub(crate) fn set_adv(&mut self, seat: usize, i: usize, adv: f32) {
        let at = self.sample_layout().at(seat, i);
        self.adv[at] = adv;
    }

    /// Mark sample `i` as the end of its episode.
    pub(crate) fn set_done(&mut self, i: usize, done: bool) {
        self.done[i] = done;
    }

    /// Mark sample `i`'s state (`env::Game::marks`).
    pub(crate) fn set_marked(&mut self, i: usize, marked: bool) {
        self.marked[i] = marked;
    }

    /// Set `seat`'s action at sample `i` and the actions legal there.
    pub(crate) fn set_action(&mut self, seat: usize, i: usize, action: usize, legal: &[usize]) {
        self.action[Interleaved { width: 1 }.at(seat, i).start] = action as u32;
        let at = self.mask_layout().at(seat, i);
        let mask = &mut self.legal[at];
        mask.fill(false);
        legal.iter().for_each(|&a| mask[a] = true);
    }
}

/// Why [`Rollout::resume_episodes`] refused an [`EpisodeCarry`]: it holds returns for
/// another number of envs (a checkpoint or a start of a group of another size).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("episode returns of {found} seat-envs, this rollout has {expected}")]
pub(crate) struct ResumeError {
    /// Seat-envs (`2·B`) the carry holds returns for.
    pub found: usize,
    /// Seat-envs of this rollout.
    pub expected: usize,
}

/// Where the episodes of a group's envs stand between two rollouts, beside the envs' own
/// state: what [`super::Start::Continue`] reads from the last rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeCarry {
    /// The next collect continues the envs' episodes (false: it resets them, as after the
    /// envs were made).
    pub continues: bool,
    /// `[seat][B]`: each env's return so far of the episode in progress.
    pub returns: Vec<f32>,
    /// Each env's place in its episode, for a group with a switch step (`None` for other
    /// groups, and in a checkpoint, which does not hold it: such a group then starts new
    /// episodes when the run resumes).
    pub clock: Option<super::SwitchClock>,
}

/// Write one sparse row's entries into a zeroed dense row.
pub(super) fn scatter_row((cols, vals): (&[u32], &[f32]), out: &mut [f32]) {
    for (&c, &v) in cols.iter().zip(vals) {
        out[c as usize] = v;
    }
}

/// Write `seat`'s sparse `rows` (the first `rows.nrows()` samples) into the dense
/// `[i][seat][F]` buffer `x`, sized to `samples` samples first.
pub(super) fn densify(x: &mut Vec<f32>, samples: usize, rows: &SparseRows<f32>, seat: usize) {
    let layout = Interleaved { width: rows.ncols() };
    x.resize(layout.len(samples), 0.0);
    for i in 0..rows.nrows() {
        let out = &mut x[layout.at(seat, i)];
        out.fill(0.0);
        scatter_row(rows.row(i), out);
    }
}
