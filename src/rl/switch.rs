//! Rollouts of groups with a switch step (mixed play, the language's `A | B ~> C` seats):
//! a seat's acting policy changes at a switch step drawn per env and per episode, and the
//! group's critic knows which part of the episode it values.
//!
//! The switch steps are drawn as CoMeDi's code draws them (`Diverse-Conventions`,
//! `CoMeDi/train/XD/xd_player.py`, `collect_mp_episode`/`next_mp_step`, and
//! `partner_agents.py`, `MixedAgent`): not at random but stratified, env `j` of `T − 1` envs
//! switching at step `T − 1 − j` in one episode and `j + 1` in the next, so that every step
//! `1..T` is a switch step equally often; before the switch each seat's action comes from one
//! of its pre-switch agents drawn uniformly per step and per seat (`rand < 0.5` between the
//! learner and the partner there). With `B` envs, env `b` takes slot `b mod (T − 1)`; a
//! rollout that resets its envs starts every env at episode index `first_episode` (the
//! trainer passes the update, so the parity alternates with it), and a continued one goes on
//! with each env's own count. An env whose episodes last one step (`T < 2`, matrix games)
//! has no switch step: its episodes are all "before", as CoMeDi's code, which keeps `T − 1`
//! mixed-play envs, has none.
//!
//! The group's critic sees both seats' features and, per seat, a phase feature (1 from the
//! switch on): its view is a second [`Rollout`] of `F + 1` features per seat
//! ([`Rollout::critic_view`]). Its targets are the return of the part the sample is in: GAE
//! treats the switch as an episode boundary, so a sample before the switch values only the
//! rewards before it and a sample after only the rewards after; Loaded DiCE's weights restart
//! there too (the policy view's `done` marks the same boundary).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::compile::Part;
use crate::env::{VecEnv, NUM_AGENTS};
use crate::nn::{categorical, MlpSpec, NnError, Params, Workspace};

use super::layout::{Interleaved, SeatMajor};
use super::{Features, Players, Rollout, Start};

/// Who may act in the seats of a group with a switch step (an agent is a schedule index).
#[derive(Clone, Debug)]
pub struct SwitchingSeats<'a> {
    /// Per seat, the agents that may act before the switch with their parameters (empty:
    /// the seat's player of [`Players::seats`] plays the whole episode).
    pub before: [Vec<(usize, &'a Params<f32>)>; NUM_AGENTS],
    /// The agent that plays each seat from the switch on (whose parameters are
    /// [`Players::seats`]).
    pub after: [usize; NUM_AGENTS],
    /// Episode length of the env (the switch steps' range).
    pub episode_len: usize,
    /// Episode index of every env's first episode when the rollout resets its envs.
    pub first_episode: usize,
}

/// Each env's place in its episode between two rollouts of a group with a switch step:
/// what a continued rollout goes on from besides the envs and the returns so far.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SwitchClock {
    /// Steps taken in the episode in progress.
    pub step: Vec<usize>,
    /// Index of the episode in progress (its parity picks the stratification).
    pub episode: Vec<usize>,
    /// Its switch step.
    pub switch: Vec<usize>,
}

/// What a rollout of a group with a switch step holds besides the policies' view.
#[derive(Clone, Debug, Default)]
pub(crate) struct Switches {
    /// The critic's view: rows with the phase feature appended, the same rewards and
    /// boundaries; its values, returns and advantages.
    pub(crate) critic: Rollout,
    /// `[T][B][seat]`: the agent that chose the action.
    pub(crate) actor: Vec<usize>,
    /// `[T][B]`: the sample is at or after its episode's switch step.
    pub(crate) after: Vec<bool>,
    /// Episodes that ended in the rollout (at least `B`, for mean returns).
    pub(crate) episodes: usize,
    /// Where each env stands after the rollout.
    pub(crate) clock: SwitchClock,
}

impl Switches {
    /// Buffers for `steps × envs` samples of `features` per seat.
    pub(crate) fn new(steps: usize, envs: usize, features: usize, actions: usize) -> Self {
        Switches { critic: Rollout::new(steps, envs, features + 1, actions), ..Default::default() }
    }

    /// The envs `envs` as switches of their own (see [`Rollout::env_slice`]).
    pub(crate) fn env_slice(&self, envs: std::ops::Range<usize>) -> Switches {
        let (all, steps) = (self.critic.envs, self.critic.steps);
        let per_sample = |width: usize| {
            let mut out = Vec::with_capacity(steps * envs.len() * width);
            for t in 0..steps {
                out.extend((t * all + envs.start) * width..(t * all + envs.end) * width);
            }
            out
        };
        Switches {
            critic: self.critic.env_slice(envs.clone()),
            actor: per_sample(NUM_AGENTS).into_iter().map(|i| self.actor[i]).collect(),
            after: per_sample(1).into_iter().map(|i| self.after[i]).collect(),
            episodes: self.episodes,
            clock: SwitchClock::default(),
        }
    }
}

/// The switch step of env `b` in its episode `episode`, for episodes of `len` steps
/// (`usize::MAX` when an episode is too short to have one).
pub(crate) fn switch_step(b: usize, episode: usize, len: usize) -> usize {
    if len < 2 {
        return usize::MAX;
    }
    let j = b % (len - 1);
    if episode.is_multiple_of(2) {
        len - 1 - j
    } else {
        j + 1
    }
}

/// The critic of a group with a switch step: both seats' rows with their phase feature in,
/// one value per seat out.
pub(crate) fn switching_critic_spec(
    features: usize,
    hidden: &[usize],
    act: crate::nn::Activation,
) -> MlpSpec {
    MlpSpec { output: NUM_AGENTS, ..MlpSpec::value(NUM_AGENTS * (features + 1), hidden, act) }
}

impl Rollout {
    /// Buffers for a group with a switch step.
    pub(crate) fn with_switches(
        steps: usize,
        envs: usize,
        features: usize,
        actions: usize,
    ) -> Self {
        let mut r = Rollout::new(steps, envs, features, actions);
        r.switches = Some(Box::new(Switches::new(steps, envs, features, actions)));
        r
    }

    /// Whether the rollout is of a group with a switch step.
    pub(crate) fn has_switches(&self) -> bool {
        self.switches.is_some()
    }

    /// The rollout the group's critic reads: the critic's view of a group with a switch
    /// step, the rollout itself else.
    pub(crate) fn critic_view(&self) -> &Rollout {
        self.switches.as_ref().map_or(self, |s| &s.critic)
    }

    /// The agent that chose seat `seat`'s action at sample `i` (`None` without a switch
    /// step: the seat's one player).
    pub(crate) fn actor(&self, i: usize, seat: usize) -> Option<usize> {
        let s = self.switches.as_ref()?;
        Some(s.actor[Interleaved { width: 1 }.at(seat, i).start])
    }

    /// Whether sample `i` lies at or after its episode's switch step (false without one).
    pub(crate) fn after_switch(&self, i: usize) -> bool {
        self.switches.as_ref().is_some_and(|s| s.after[i])
    }

    /// Whether sample `i` lies in part `part` of its episode (without a switch step every
    /// sample lies before it).
    pub(crate) fn in_part(&self, i: usize, part: Part) -> bool {
        self.after_switch(i) == (part == Part::After)
    }

    /// Mean return per episode of `seat` over part `part` of the episodes.
    pub(crate) fn mean_part_return(&self, seat: usize, part: Part) -> f32 {
        let episodes = self.switches.as_ref().map_or(0, |s| s.episodes);
        let rewards = self.reward_of(seat);
        let total: f32 =
            (0..self.len()).filter(|&i| self.in_part(i, part)).map(|i| rewards[i]).sum();
        total / episodes.max(1) as f32
    }
}

/// Roll out `T = rollout.steps` steps of a group with a switch step (the body of
/// [`super::collect`] for such groups).
pub(super) fn collect_switching(
    env: &mut dyn VecEnv,
    players: &Players<'_>,
    seats: &SwitchingSeats<'_>,
    start: Start,
    rollout: &mut Rollout,
    rng: &mut ChaCha8Rng,
) -> Result<(), NnError> {
    let reset = rollout.begin_collect(start) == Start::Reset;
    let mut sw = rollout.switches.take().expect("a rollout with switches");
    let (steps, envs) = (rollout.steps, rollout.envs);
    let n = steps * envs;
    let (od, na, f) = (env.spec().obs_dim, rollout.actions, rollout.features);
    let (rows, crows) = (Interleaved { width: f }, Interleaved { width: f + 1 });
    let (masks, one) = (Interleaved { width: na }, Interleaved { width: 1 });
    let (env_obs, env_legal) = (Interleaved { width: od }, Interleaved { width: na });
    let per_seat = SeatMajor { len: n };
    let mut x = vec![0.0; rows.len(n)];
    let mut xc = vec![0.0; crows.len(n)];
    sw.actor = vec![0; one.len(n)];
    sw.after = vec![false; n];
    sw.episodes = 0;
    if reset || sw.clock.step.len() != envs {
        let episode = vec![seats.first_episode; envs];
        let switch = (0..envs).map(|b| switch_step(b, episode[b], seats.episode_len)).collect();
        sw.clock = SwitchClock { step: vec![0; envs], episode, switch };
        env.reset();
    }
    let mut obs = ndarray::Array2::<f32>::zeros((envs, f));
    let mut mask = ndarray::Array2::from_elem((envs, na), false);
    let mut logp = ndarray::Array2::<f32>::zeros((envs, na));
    let mut picked = vec![0usize; envs];
    let mut workspace = Workspace::new();
    let mut actions = vec![0u32; one.len(envs)];
    for t in 0..steps {
        let batch = env.batch();
        let o = batch.obs.as_slice().expect("standard layout");
        let legal = batch.legal.as_slice().expect("standard layout");
        let clock = &mut sw.clock;
        for b in 0..envs {
            sw.after[t * envs + b] = clock.step[b] >= clock.switch[b];
        }
        for seat in 0..NUM_AGENTS {
            let before = &seats.before[seat];
            for b in 0..envs {
                let i = t * envs + b;
                let (ob, lg) = (&o[env_obs.at(seat, b)], &legal[env_legal.at(seat, b)]);
                let xo = rows.at(seat, i);
                players.features.write(ob, lg, &mut x[xo.clone()]);
                let co = crows.at(seat, i);
                xc[co.start..co.end - 1].copy_from_slice(&x[xo.clone()]);
                xc[co.end - 1] = if sw.after[i] { 1.0 } else { 0.0 };
                rollout.legal[masks.at(seat, i)].copy_from_slice(lg);
                sw.critic.legal[masks.at(seat, i)].copy_from_slice(lg);
                obs.row_mut(b).iter_mut().zip(&x[xo]).for_each(|(d, s)| *d = *s);
                mask.row_mut(b).iter_mut().zip(lg).for_each(|(d, s)| *d = *s);
                sw.actor[one.at(seat, i).start] = if sw.after[i] || before.is_empty() {
                    seats.after[seat]
                } else {
                    before[rng.random_range(0..before.len())].0
                };
            }
            // Each candidate's policy on the whole batch; an env keeps the action of the
            // agent that acts there.
            let mut candidates: Vec<(usize, &Params<f32>)> = before.clone();
            candidates.push((seats.after[seat], players.seats[seat]));
            candidates.sort_unstable_by_key(|c| c.0);
            candidates.dedup_by_key(|c| c.0);
            for &(agent, params) in &candidates {
                let logits = players.spec.forward_plain(params, obs.view(), &mut workspace);
                categorical::log_probs_plain(logits.view(), Some(mask.view()), &mut logp);
                categorical::sample(logp.view(), rng, &mut picked)?;
                for (b, &a) in picked.iter().enumerate() {
                    if sw.actor[one.at(seat, t * envs + b).start] == agent {
                        actions[one.at(seat, b).start] = a as u32;
                    }
                }
            }
        }
        rollout.action[one.samples(t * envs..(t + 1) * envs)].copy_from_slice(&actions);
        let batch = env.step(&actions);
        let reward = batch.reward.as_slice().expect("standard layout");
        let shaped = batch.shaped_reward.as_slice().expect("standard layout");
        let clock = &mut sw.clock;
        for b in 0..envs {
            let i = t * envs + b;
            for seat in 0..NUM_AGENTS {
                let j = one.at(seat, b).start;
                rollout.reward[per_seat.at(seat, i)] =
                    reward[j] + players.shaped_factor * shaped[j];
            }
            let done = batch.done[b];
            clock.step[b] = if done { 0 } else { clock.step[b] + 1 };
            if done {
                sw.episodes += 1;
                clock.episode[b] += 1;
                clock.switch[b] = switch_step(b, clock.episode[b], seats.episode_len);
            }
            // The switch ends the "before" part: a boundary for GAE and for DiCE.
            rollout.done[i] = done || clock.step[b] == clock.switch[b];
            rollout.marked[i] = batch.marked[b];
        }
    }
    finish(env, players.features, rollout, &mut sw, x, xc);
    rollout.switches = Some(sw);
    Ok(())
}

/// The bootstrap rows after the last step (the critic's with the next step's phase), and
/// the feature rows and shared buffers of both views.
fn finish(
    env: &dyn VecEnv,
    features: Features,
    rollout: &mut Rollout,
    sw: &mut Switches,
    x: Vec<f32>,
    xc: Vec<f32>,
) {
    let (od, na, f) = (env.spec().obs_dim, rollout.actions, rollout.features);
    let (rows, crows) = (Interleaved { width: f }, Interleaved { width: f + 1 });
    let (env_obs, env_legal) = (Interleaved { width: od }, Interleaved { width: na });
    let batch = env.batch();
    let o = batch.obs.as_slice().expect("standard layout");
    let legal = batch.legal.as_slice().expect("standard layout");
    for b in 0..rollout.envs {
        let after = sw.clock.step[b] >= sw.clock.switch[b];
        for seat in 0..NUM_AGENTS {
            let xo = rows.at(seat, b);
            let row = &mut rollout.x_last[xo.clone()];
            features.write(&o[env_obs.at(seat, b)], &legal[env_legal.at(seat, b)], row);
            let co = crows.at(seat, b);
            sw.critic.x_last[co.start..co.end - 1].copy_from_slice(&rollout.x_last[xo]);
            sw.critic.x_last[co.end - 1] = if after { 1.0 } else { 0.0 };
        }
    }
    sw.episodes = sw.episodes.max(rollout.envs);
    sw.critic.action.clone_from(&rollout.action);
    sw.critic.reward.clone_from(&rollout.reward);
    sw.critic.done.clone_from(&rollout.done);
    rollout.set_features(x);
    sw.critic.set_features(xc);
}
