//! Collecting one rollout of one group: vectorized steps of the envs with tape-free policy
//! forward passes, recording the feature rows sparsely while they stay sparse.

use std::sync::Arc;

use rand_chacha::ChaCha8Rng;

use crate::autodiff::sparse::{SparseRows, MAX_SPARSE_DENSITY};
use crate::env::{Batch, ObsMode, VecEnv, NUM_AGENTS};
use crate::nn::{categorical, MlpSpec, NnError, Params};

use super::buffer::{densify, scatter_row, Scratch};
use super::layout::Interleaved;
use super::switch::{collect_switching, SwitchingSeats};
use super::{Features, Rollout};

/// Who plays a rollout and how its rewards are counted.
#[derive(Clone, Copy, Debug)]
pub struct Players<'a> {
    /// The policy network of both seats.
    pub spec: &'a MlpSpec,
    /// Seat `s` plays `seats[s]`.
    pub seats: [&'a Params<f32>; NUM_AGENTS],
    /// How a seat's feature row is written from its observation.
    pub features: Features,
    /// The reward is the game's plus this times its shaping reward.
    pub shaped_factor: f32,
    /// Who may act before the switch step, in a group with one (mixed play).
    pub switching: Option<&'a SwitchingSeats<'a>>,
}

/// Where a rollout's episodes start.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Start {
    /// Reset every env first: each rollout starts new episodes.
    Reset,
    /// Go on from the states where the last collect into the same buffer left the envs (a
    /// buffer's first collect, or its first after `Rollout::restart_episodes`, resets
    /// them): episodes run on across rollouts. The rollout's first step restarts Loaded
    /// DiCE's weights ([`Rollout::episode_starts`]); GAE bootstraps a cut episode from the
    /// critic at the state after the rollout, as it does with [`Start::Reset`].
    Continue,
}

/// The warning for rollouts of `rollout_len` steps that reset every time while episodes last
/// up to `episode_len` steps: every episode is cut, and the states past `rollout_len` never
/// seen. `None` when episodes fit or rollouts continue them.
pub(crate) fn cut_episodes_warning(
    rollout_len: usize,
    episode_len: usize,
    start: Start,
) -> Option<String> {
    (start == Start::Reset && rollout_len < episode_len).then(|| {
        format!(
            "`rollout_len` {rollout_len} is shorter than an episode ({episode_len} steps) and every \
             rollout resets its envs: no state past step {rollout_len} of an episode is ever seen; \
             set `continue_episodes: true` to run episodes on across updates"
        )
    })
}

/// Roll out `T = rollout.steps` vectorized steps of `env` from `start`, seat `s` playing
/// `players.seats[s]` (tape-free forward passes; only legal actions are sampled); actions
/// are drawn from `rng`. Allocates nothing once the buffers are warm. A group with a switch
/// step (`players.switching`, into a rollout made by `Rollout::with_switches`) is rolled
/// out as the `switch` module describes, its rows held densely.
///
/// # Errors
/// When some seat has no legal action (a broken env).
pub fn collect(
    env: &mut dyn VecEnv,
    players: &Players<'_>,
    start: Start,
    rollout: &mut Rollout,
    rng: &mut ChaCha8Rng,
) -> Result<(), NnError> {
    // New rows: no pass of the last rollout applies to them.
    rollout.known.clear();
    if let Some(seats) = players.switching {
        return collect_switching(env, players, seats, start, rollout, rng);
    }
    let start = rollout.begin_collect(start);
    let mut rec = Recorder::take(rollout);
    if rollout.known.keep {
        let n = rollout.len();
        for (known, params) in rollout.known.seats.iter_mut().zip(players.seats) {
            known.start(players.spec, params, n);
        }
    }
    // Where the feature rows are the observations themselves and the env can write their
    // non-zeros directly, it does so into the rows instead of writing dense observations
    // that are then scanned (the same entries either way); the batch is dense again after.
    let direct =
        !players.features.append_legal && env.set_obs_mode(ObsMode::Sparse) == ObsMode::Sparse;
    let stepped = rec.steps(env, players, rollout, direct, start, rng);
    if direct {
        env.set_obs_mode(ObsMode::Dense);
    }
    stepped?;
    let envs = rollout.envs;
    let batch = env.batch();
    let (obs, legal) = env_layouts(batch);
    let (o, l) =
        (batch.obs.as_slice().expect("standard"), batch.legal.as_slice().expect("standard"));
    let x_last = rollout.row_layout();
    for b in 0..envs {
        for seat in 0..NUM_AGENTS {
            let (src, lsrc) = (obs.at(seat, b), legal.at(seat, b));
            players.features.write(&o[src], &l[lsrc], &mut rollout.x_last[x_last.at(seat, b)]);
        }
    }
    rec.finish(rollout);
    Ok(())
}

/// The env batch's `[B][seat][obs]` and `[B][seat][A]` layouts.
fn env_layouts(batch: &Batch) -> (Interleaved, Interleaved) {
    (Interleaved { width: batch.obs.dim().2 }, Interleaved { width: batch.legal.dim().2 })
}

/// Write step `t`'s rewards (with shaping) and dones from the env's batch.
fn record_outcome(batch: &Batch, shaped_factor: f32, rollout: &mut Rollout, t: usize) {
    let reward = batch.reward.as_slice().expect("standard layout");
    let shaped = batch.shaped_reward.as_slice().expect("standard layout");
    let (per_seat, env) = (rollout.sample_layout(), Interleaved { width: 1 });
    for b in 0..rollout.envs {
        let i = t * rollout.envs + b;
        for seat in 0..NUM_AGENTS {
            let j = env.at(seat, b).start;
            rollout.reward[per_seat.at(seat, i)] = reward[j] + shaped_factor * shaped[j];
        }
        rollout.done[i] = batch.done[b];
        rollout.marked[i] = batch.marked[b];
    }
}

/// The buffers one [`collect`] fills, taken out of the rollout while it runs: the actions,
/// the scratch, and each seat's rows recorded sparsely as they are written (reusing last
/// rollout's buffers once the loss tapes have let go of them), while they stay sparse enough.
struct Recorder {
    actions: Vec<u32>,
    scratch: Scratch,
    seat_rows: [Arc<SparseRows<f32>>; NUM_AGENTS],
    /// The seat's rows still go to `seat_rows` (else to the dense `x`).
    recording: [bool; NUM_AGENTS],
    /// Most non-zeros of a seat's whole rollout, and of one step's batch, for sparse rows.
    total_limit: usize,
    batch_limit: usize,
}

impl Recorder {
    /// The rollout's steps from `start`: each seat observes and acts, then the envs step. With `direct`, the env is in [`ObsMode::Sparse`] until a seat's rows turn
    /// dense.
    fn steps(
        &mut self,
        env: &mut dyn VecEnv,
        players: &Players<'_>,
        rollout: &mut Rollout,
        mut direct: bool,
        start: Start,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), NnError> {
        if start == Start::Reset {
            env.reset();
        }
        let envs = rollout.envs;
        let actions = Interleaved { width: 1 };
        for t in 0..rollout.steps {
            for seat in 0..NUM_AGENTS {
                if direct && !self.recording[seat] {
                    // The dense fallback reads the batch's observations.
                    env.set_obs_mode(ObsMode::Dense);
                    direct = false;
                }
                self.observe(env, direct, players.features, rollout, t, seat);
                self.act(players, rollout, t, seat, rng)?;
            }
            let batch = env.step(&self.actions[actions.samples(t * envs..(t + 1) * envs)]);
            record_outcome(batch, players.shaped_factor, rollout, t);
        }
        Ok(())
    }

    fn take(rollout: &mut Rollout) -> Self {
        let (n, f) = (rollout.len(), rollout.features);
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
        Recorder {
            actions: std::mem::take(&mut rollout.action),
            scratch: std::mem::take(&mut rollout.scratch),
            seat_rows,
            recording: [true; NUM_AGENTS],
            total_limit: (MAX_SPARSE_DENSITY * (n * f) as f64) as usize,
            batch_limit: (MAX_SPARSE_DENSITY * (rollout.envs * f) as f64) as usize,
        }
    }

    /// Record `seat`'s legal masks and feature rows of step `t` from the env's batch, the
    /// rows written by the env itself if `direct` (then they are the observations).
    fn observe(
        &mut self,
        env: &dyn VecEnv,
        direct: bool,
        features: Features,
        rollout: &mut Rollout,
        t: usize,
        seat: usize,
    ) {
        let batch = env.batch();
        let obs = batch.obs.as_slice().expect("standard layout");
        let legal = batch.legal.as_slice().expect("standard layout");
        let (env_obs, env_legal) = env_layouts(batch);
        let (x, masks) = (rollout.row_layout(), rollout.mask_layout());
        let rows = Arc::get_mut(&mut self.seat_rows[seat]).expect("collect owns its rows");
        let direct = direct && self.recording[seat];
        if direct {
            env.push_obs_rows(seat, rows);
        }
        for b in 0..rollout.envs {
            let i = t * rollout.envs + b;
            let (src, lsrc) = (env_obs.at(seat, b), env_legal.at(seat, b));
            rollout.legal[masks.at(seat, i)].copy_from_slice(&legal[lsrc.clone()]);
            if direct {
                // Written above.
            } else if self.recording[seat] && !features.append_legal {
                // The feature row is the observation itself: read it where the env wrote it.
                rows.push_row(&obs[src]);
            } else if self.recording[seat] {
                features.write(&obs[src], &legal[lsrc.clone()], &mut self.scratch.row);
                rows.push_row(&self.scratch.row);
            } else {
                features.write(&obs[src], &legal[lsrc.clone()], &mut rollout.x[x.at(seat, i)]);
            }
            if let Some(row) = self.scratch.mask.row_mut(b).as_slice_mut() {
                row.copy_from_slice(&legal[lsrc]);
            }
        }
    }

    /// Sample `seat`'s actions of step `t` from its policy on the rows just observed.
    fn act(
        &mut self,
        players: &Players<'_>,
        rollout: &mut Rollout,
        t: usize,
        seat: usize,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), NnError> {
        let (spec, params, envs) = (players.spec, players.seats[seat], rollout.envs);
        let rows = Arc::get_mut(&mut self.seat_rows[seat]).expect("collect owns its rows");
        let scratch = &mut self.scratch;
        // The batch's rows: sparse (the rule of `forward_plain`'s own test), or copied into a
        // dense batch.
        let step_rows = self.recording[seat].then(|| rows.rows_view(t * envs, (t + 1) * envs));
        // Only a pass of the sparse kernels is what the losses' taped pass on the sparse
        // rows computes (the dense kernels round otherwise): it is kept, written where the
        // rollout's pass keeps it.
        let mut sparse_pass = false;
        let logits = match step_rows {
            Some(v) if v.nnz() <= self.batch_limit => {
                sparse_pass = true;
                let known = &mut rollout.known.seats[seat];
                spec.forward_plain_sparse_kept(params, v, &mut scratch.workspace, known, t * envs)
            }
            Some(v) => {
                scratch.obs.fill(0.0);
                for (b, mut row) in scratch.obs.rows_mut().into_iter().enumerate() {
                    if let Some(row) = row.as_slice_mut() {
                        scatter_row(v.row(b), row);
                    }
                }
                spec.forward_plain(params, scratch.obs.view(), &mut scratch.workspace).view()
            }
            None => {
                let x = rollout.row_layout();
                for b in 0..envs {
                    if let Some(row) = scratch.obs.row_mut(b).as_slice_mut() {
                        row.copy_from_slice(&rollout.x[x.at(seat, t * envs + b)]);
                    }
                }
                spec.forward_plain(params, scratch.obs.view(), &mut scratch.workspace).view()
            }
        };
        categorical::log_probs_plain(logits, Some(scratch.mask.view()), &mut scratch.log_probs);
        categorical::sample(scratch.log_probs.view(), rng, &mut scratch.picked)?;
        if !sparse_pass {
            rollout.known.seats[seat].clear();
        }
        let actions = Interleaved { width: 1 };
        for (b, &a) in scratch.picked.iter().enumerate() {
            self.actions[actions.at(seat, t * envs + b).start] = a as u32;
        }
        if self.recording[seat] && rows.nnz() > self.total_limit {
            // Too dense for the sparse kernels: this seat's rows go to `x` from now on, and
            // those recorded so far too.
            self.recording[seat] = false;
            let samples = rollout.len();
            densify(&mut rollout.x, samples, rows, seat);
            rows.clear(rollout.features);
        }
        Ok(())
    }

    /// Hand the buffers back to the rollout, its rows sparse when every seat's stayed so.
    fn finish(self, rollout: &mut Rollout) {
        rollout.action = self.actions;
        rollout.scratch = self.scratch;
        if self.recording.iter().all(|&r| r) {
            rollout.sparse.seats = Some(self.seat_rows);
            // The dense rows are not needed: free them (850 MB for an Overcooked rollout).
            rollout.x = Vec::new();
        } else {
            // The losses read dense rows, not the sparse rows the kept passes are of.
            rollout.known.clear();
            // `x` holds every row when any seat is dense: expand the seats still sparse.
            for (seat, rows) in self.seat_rows.iter().enumerate() {
                if self.recording[seat] {
                    let samples = rollout.len();
                    densify(&mut rollout.x, samples, rows, seat);
                }
            }
        }
    }
}
