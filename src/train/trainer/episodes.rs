//! Where each rollout of an update starts when episodes continue across updates
//! (`continue_episodes`): every group walks its own envs from where its last rollout left
//! them, except that a group the schedule starts from another
//! ([`crate::compile::Schedule::starts_from`]: an outer group, from the inner group of its
//! seats) starts each update from the envs' states (and the episodes' returns so far,
//! and for a group with a switch step each env's place in its episode) that the other group
//! started the update from, so that the rollouts at θ′ see the states the inner ones at θ
//! started from.
//!
//! With reset-every-rollout (the default) every rollout resets its envs and none of this
//! applies.

use super::Trainer;
use crate::compile::GroupId;
use crate::rl::EpisodeCarry;
use crate::train::TrainError;

/// A group's envs and episodes as the update found them.
pub(super) struct UpdateStart {
    group: GroupId,
    envs: Vec<u8>,
    episodes: EpisodeCarry,
}

impl Trainer {
    /// Before the inner rollouts `inner`: remember where each of them that another group
    /// starts from stands (nothing when rollouts reset).
    pub(super) fn record_update_starts(&mut self, inner: &[GroupId]) {
        self.update_starts.clear();
        if !self.config.rollout.continue_episodes {
            return;
        }
        for g in 0..self.schedule.groups.len() {
            let Some(from) = self.schedule.starts_from(g).filter(|f| inner.contains(f)) else {
                continue;
            };
            if self.update_starts.iter().any(|s| s.group == from) {
                continue;
            }
            let state = &self.groups[from];
            let Some(envs) = state.envs.as_ref() else { continue };
            let (envs, episodes) = (envs.snapshot(), state.rollout.episodes());
            self.update_starts.push(UpdateStart { group: from, envs, episodes });
        }
    }

    /// Before the rollouts `groups`: put each that starts from another group where that
    /// group started the update.
    pub(super) fn start_from_recorded(&mut self, groups: &[GroupId]) -> Result<(), TrainError> {
        for &g in groups {
            let Some(from) = self.schedule.starts_from(g) else { continue };
            let Some(start) = self.update_starts.iter().find(|s| s.group == from) else {
                continue;
            };
            let bad = |e: &dyn std::fmt::Display| TrainError::GroupStart {
                group: g,
                from,
                reason: e.to_string(),
            };
            let state = &mut self.groups[g];
            if let Some(envs) = state.envs.as_mut() {
                envs.restore(&start.envs).map_err(|e| bad(&e))?;
            }
            state.rollout.resume_episodes(start.episodes.clone()).map_err(|e| bad(&e))?;
        }
        Ok(())
    }
}
