//! Where each rollout of an update starts when episodes continue across updates
//! (`continue_episodes`): every group walks its own envs from where its last rollout left
//! them, except that an outer group starts each update from the envs' states (and the
//! episodes' returns so far) that the inner group with the same seats started the update
//! from, so that the rollouts at θ′ see the states the inner ones at θ started from.
//! An outer group with no inner group of its seats walks its own envs.
//!
//! With reset-every-rollout (the default) every rollout resets its envs and none of this
//! applies.

use super::Trainer;
use crate::compile::GroupKind;
use crate::rl::EpisodeCarry;
use crate::train::TrainError;

/// An inner group's envs and episodes as the update found them.
pub(super) struct UpdateStart {
    group: usize,
    envs: Vec<u8>,
    episodes: EpisodeCarry,
}

impl Trainer {
    /// The inner group among `candidates` that outer group `outer` starts from: the first
    /// with the same seats.
    fn outer_source(&self, outer: usize, candidates: impl Iterator<Item = usize>) -> Option<usize> {
        let groups = &self.schedule.groups;
        let mut candidates = candidates;
        candidates
            .find(|&i| groups[i].kind == GroupKind::Inner && groups[i].seats == groups[outer].seats)
    }

    /// Before the inner rollouts `inner`: remember where each inner group that an outer
    /// group starts from stands (nothing when rollouts reset).
    pub(super) fn record_update_starts(&mut self, inner: &[usize]) {
        self.update_starts.clear();
        if !self.config.continue_episodes {
            return;
        }
        for o in 0..self.schedule.groups.len() {
            if self.schedule.groups[o].kind != GroupKind::Outer {
                continue;
            }
            let Some(i) = self.outer_source(o, inner.iter().copied()) else { continue };
            if self.update_starts.iter().any(|s| s.group == i) {
                continue;
            }
            let (envs, episodes) = (self.envs[i].snapshot(), self.rollouts[i].episodes());
            self.update_starts.push(UpdateStart { group: i, envs, episodes });
        }
    }

    /// Before the outer rollouts `outer`: put each where its inner group started the update.
    pub(super) fn start_outer_groups(&mut self, outer: &[usize]) -> Result<(), TrainError> {
        for &o in outer {
            let recorded = self.update_starts.iter().map(|s| s.group);
            let Some(i) = self.outer_source(o, recorded) else { continue };
            let Some(start) = self.update_starts.iter().find(|s| s.group == i) else { continue };
            let bad =
                |e: String| TrainError::Schedule(format!("outer group {o} from group {i}: {e}"));
            self.envs[o].restore(&start.envs).map_err(bad)?;
            self.rollouts[o].resume_episodes(start.episodes.clone()).map_err(bad)?;
        }
        Ok(())
    }
}
