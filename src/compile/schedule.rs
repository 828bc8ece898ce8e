//! The schedule: everything the trainer needs to know about an algorithm, and nothing about
//! its source text.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::mixed::{MixedGroup, MixedTerm};

/// Index of an agent in [`Schedule::agents`].
pub type AgentId = usize;
/// Index of a rollout group in [`Schedule::groups`].
pub type GroupId = usize;

/// What an agent is, as the spec declares it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Learns and is kept: the policies an algorithm produces.
    Base,
    /// Exists only during training; moves its objective only through `shapes`' learning.
    Manipulator {
        /// The base agent it shapes.
        shapes: AgentId,
    },
    /// Pretrained and frozen, loaded with `--load NAME=RUN_DIR`.
    Fixed,
}

/// One agent (node of the graph).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    /// Name after expansion, e.g. `b[0]`.
    pub name: String,
    /// Its role.
    pub role: Role,
}

/// When a rollout group is played.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GroupKind {
    /// Played at the current (and, during lookahead, the looked-ahead) parameters for the
    /// terms of base agents; its actions carry gradient to a manipulator partner.
    Inner,
    /// Played between looked-ahead base agents for the terms of manipulators.
    Outer,
}

/// An ordered pair of agents rolled out together: `seats[0]` plays seat 0.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutGroup {
    /// Who sits where.
    pub seats: [AgentId; 2],
    /// Inner or outer.
    pub kind: GroupKind,
}

/// `weight · (return of seat `seat` in group `group`)`, one summand of a learner's objective
/// (to be maximized). An unpinned edge `L -> (O, P) : w` yields two terms of weight `w / 2`,
/// one per seat order; with `O == P` both terms name the same group.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossTerm {
    /// The rollout group.
    pub group: GroupId,
    /// Whose return: the seat that the evaluated agent `O` occupies in the group.
    pub seat: usize,
    /// Weight of the term.
    pub weight: f64,
}

/// One learning agent and its objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Learner {
    /// The agent.
    pub agent: AgentId,
    /// The summands of its objective.
    pub terms: Vec<LossTerm>,
    /// Summands over mixed-play groups (absent from schedules without them).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed_terms: Vec<MixedTerm>,
}

/// One phase of an update (the paper's Algorithm 1), in the shape the trainer runs it: every
/// agent and group a phase names is valid, every stepped agent has a [`Learner`] entry, and
/// every manipulator's base takes lookahead steps (see [`Schedule::validate`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Roll out these groups at the current parameters.
    InnerRollouts {
        /// Inner groups.
        groups: Vec<GroupId>,
    },
    /// The lookahead block: differentiable lookahead steps of the bases, the outer rollouts
    /// between the looked-ahead bases and the manipulators' step through the lookahead.
    Lookahead(LookaheadBlock),
    /// Ordinary policy-gradient step of these bases on their inner terms.
    BaseStep {
        /// The learning bases.
        learners: Vec<AgentId>,
        /// Inner groups rolled out again first, at the parameters the manipulator step left
        /// (after a lookahead block; empty otherwise).
        rollout_again: Vec<GroupId>,
    },
    /// One centralized critic per group learns its returns.
    CriticStep {
        /// Every group.
        groups: Vec<GroupId>,
    },
}

/// The lookahead block of an update: `lookahead` differentiable steps (the count is a
/// training setting) of `learners` on their inner terms, steps after the first rolling out
/// `inner_groups` again at the looked-ahead parameters; then `outer_groups` between the
/// looked-ahead bases; then every manipulator's step on its outer terms, differentiated
/// back through the lookahead.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LookaheadBlock {
    /// Bases that take lookahead steps, each with its manipulator.
    pub learners: Vec<LookaheadLearner>,
    /// Inner groups rolled out again before every lookahead step after the first.
    pub inner_groups: Vec<GroupId>,
    /// Outer groups rolled out between the looked-ahead bases.
    pub outer_groups: Vec<GroupId>,
    /// The manipulators that step, each with the base it shapes (one of `learners`).
    pub manipulators: Vec<ShapingStep>,
}

/// A base taking lookahead steps.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LookaheadLearner {
    /// The base.
    pub agent: AgentId,
    /// Its manipulator, whose log-probabilities enter the base's inner loss where it
    /// partners (so the looked-ahead base depends on it).
    pub manipulator: Option<AgentId>,
}

/// A manipulator's step through its base's lookahead.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ShapingStep {
    /// The manipulator.
    pub agent: AgentId,
    /// The base it shapes.
    pub base: AgentId,
}

/// The compiled algorithm.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Schedule {
    /// `algorithm NAME`.
    pub algorithm: String,
    /// The title string.
    pub title: String,
    /// Parameter values after `--set`.
    pub params: BTreeMap<String, f64>,
    /// All agents, in declaration order.
    pub agents: Vec<Agent>,
    /// Distinct rollout groups, inner before outer.
    pub groups: Vec<RolloutGroup>,
    /// Mixed-play groups (seats with a switch step), inner before outer; absent from
    /// schedules without them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mixed_groups: Vec<MixedGroup>,
    /// Every agent with at least one term (bases first, then manipulators).
    pub learners: Vec<Learner>,
    /// The phases of one update, in order.
    pub phases: Vec<Phase>,
}

impl Schedule {
    /// The agent called `name`.
    pub fn agent_id(&self, name: &str) -> Option<AgentId> {
        self.agents.iter().position(|a| a.name == name)
    }

    /// The learner entry of `agent`, if it learns.
    pub fn learner(&self, agent: AgentId) -> Option<&Learner> {
        self.learners.iter().find(|l| l.agent == agent)
    }

    /// Rollout group `g`'s label in metrics: `seat0|seat1 (inner)` or `(outer)`.
    pub fn group_label(&self, g: usize) -> String {
        let grp = &self.groups[g];
        let kind = match grp.kind {
            GroupKind::Inner => "inner",
            GroupKind::Outer => "outer",
        };
        let name = |a: usize| self.agents[a].name.as_str();
        format!("{}|{} ({kind})", name(grp.seats[0]), name(grp.seats[1]))
    }

    /// Mixed group `g`'s label: `seat0|seat1 (mixed)`, a mixed seat written `{c,x}~>c` (the
    /// language's `c | x ~> c`).
    pub fn mixed_label(&self, g: usize) -> String {
        let name = |a: AgentId| self.agents[a].name.clone();
        let seat = |s: &super::mixed::MixedSeat| {
            if s.before.is_empty() {
                return name(s.after);
            }
            // `,` rather than the language's `|`, which separates the seats of a label.
            let before: Vec<String> = s.before.iter().map(|&a| name(a)).collect();
            format!("{{{}}}~>{}", before.join(","), name(s.after))
        };
        let grp = &self.mixed_groups[g];
        format!("{}|{} (mixed)", seat(&grp.seats[0]), seat(&grp.seats[1]))
    }

    /// Every return series a run of this schedule writes to `metrics.jsonl`: each rollout
    /// group's label, and each mixed group's before and after the switch.
    pub fn series_labels(&self) -> Vec<String> {
        let mut labels: Vec<String> = (0..self.groups.len()).map(|g| self.group_label(g)).collect();
        for g in 0..self.mixed_groups.len() {
            for part in ["before", "after"] {
                labels.push(format!("{} ({part})", self.mixed_label(g)));
            }
        }
        labels
    }

    /// Checks what [`Phase`] promises the trainer, for a schedule that [`crate::compile`]
    /// did not make (deserialized or built by hand): every index in range, every stepped
    /// agent a learner, every manipulator step's base looked ahead and playing in one of the
    /// manipulator's groups. Says what is wrong.
    pub fn validate(&self) -> Result<(), String> {
        let n = self.agents.len();
        let agent = |a: AgentId| (a < n).then_some(()).ok_or(format!("no agent {a}"));
        let group =
            |g: GroupId| (g < self.groups.len()).then_some(()).ok_or(format!("no group {g}"));
        let groups = |v: &[GroupId]| v.iter().try_for_each(|&g| group(g));
        let learns = |a: AgentId| {
            agent(a)?;
            self.learner(a)
                .map(|_| ())
                .ok_or(format!("`{}` is stepped but has no terms", self.agents[a].name))
        };
        for a in &self.agents {
            if let Role::Manipulator { shapes } = a.role {
                agent(shapes).map_err(|e| format!("`{}` shapes a missing agent: {e}", a.name))?;
            }
        }
        for g in &self.groups {
            g.seats.iter().try_for_each(|&a| agent(a))?;
        }
        for l in &self.learners {
            agent(l.agent)?;
            for t in &l.terms {
                group(t.group)?;
                if t.seat > 1 {
                    return Err(format!(
                        "a term of `{}` names seat {}",
                        self.agents[l.agent].name, t.seat
                    ));
                }
            }
        }
        for phase in &self.phases {
            match phase {
                Phase::InnerRollouts { groups: g } | Phase::CriticStep { groups: g } => groups(g)?,
                Phase::BaseStep { learners, rollout_again } => {
                    learners.iter().try_for_each(|&a| learns(a))?;
                    groups(rollout_again)?;
                }
                Phase::Lookahead(block) => self.validate_lookahead(block, &learns)?,
            }
        }
        Ok(())
    }

    fn validate_lookahead(
        &self,
        block: &LookaheadBlock,
        learns: &dyn Fn(AgentId) -> Result<(), String>,
    ) -> Result<(), String> {
        for g in block.inner_groups.iter().chain(&block.outer_groups) {
            if *g >= self.groups.len() {
                return Err(format!("no group {g}"));
            }
        }
        for l in &block.learners {
            learns(l.agent)?;
            if let Some(m) = l.manipulator {
                if self.agents.get(m).map(|a| &a.role)
                    != Some(&Role::Manipulator { shapes: l.agent })
                {
                    return Err(format!(
                        "agent {m} is not the manipulator of `{}`",
                        self.agents[l.agent].name
                    ));
                }
            }
        }
        for step in &block.manipulators {
            learns(step.agent)?;
            let (m, b) = (&self.agents[step.agent].name, step.base);
            if self.agents[step.agent].role != (Role::Manipulator { shapes: b }) {
                return Err(format!(
                    "`{m}` steps as a manipulator of agent {b}, which it does not shape"
                ));
            }
            if !block.learners.iter().any(|l| l.agent == b && l.manipulator == Some(step.agent)) {
                return Err(format!("the base of manipulator `{m}` takes no lookahead step"));
            }
            let plays = self
                .learner(step.agent)
                .is_some_and(|l| l.terms.iter().any(|t| self.groups[t.group].seats.contains(&b)));
            if !plays {
                return Err(format!(
                    "manipulator `{m}`'s base `{}` plays in none of its outer groups",
                    self.agents[b].name
                ));
            }
        }
        Ok(())
    }

    /// Whether any manipulator exists (else the update is plain actor-critic).
    pub fn has_manipulators(&self) -> bool {
        self.agents.iter().any(|a| matches!(a.role, Role::Manipulator { .. }))
    }

    /// Whether every learner only plays with itself (self-play, whose entropy the paper's
    /// table sets apart).
    pub fn is_self_play(&self) -> bool {
        !self.learners.is_empty()
            && self
                .learners
                .iter()
                .all(|l| l.terms.iter().all(|t| self.groups[t.group].seats == [l.agent, l.agent]))
    }
}
