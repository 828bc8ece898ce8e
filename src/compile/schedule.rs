//! The schedule: everything the trainer needs to know about an algorithm, and nothing about
//! its source text.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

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

/// An ordered pair of seats rolled out together: `seats[0]` plays seat 0. A seat may be
/// mixed (the language's `A | B ~> C`): before the group's switch step, drawn per env and
/// episode, its action comes each step from one of `before[seat]` drawn uniformly, and
/// `seats[seat]` plays from the switch on. A plain seat is a mixed seat with nothing before
/// the switch; a group whose seats are all plain has no switch step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RolloutGroup {
    /// Who sits where (from the switch step on, in a group with one).
    pub seats: [AgentId; 2],
    /// Who may act in each seat before the switch step (empty: `seats[seat]` plays the whole
    /// episode).
    #[serde(default, skip_serializing_if = "all_plain")]
    pub before: [Vec<AgentId>; 2],
    /// Inner or outer.
    pub kind: GroupKind,
}

fn all_plain(before: &[Vec<AgentId>; 2]) -> bool {
    before.iter().all(Vec::is_empty)
}

impl RolloutGroup {
    /// A group of two plain seats.
    pub fn plain(seats: [AgentId; 2], kind: GroupKind) -> Self {
        RolloutGroup { seats, before: Default::default(), kind }
    }

    /// Whether the group has a switch step (some seat is mixed).
    pub fn has_switch(&self) -> bool {
        !all_plain(&self.before)
    }

    /// Whether `agent` may act in seat `seat` (before or from the switch).
    pub fn may_act(&self, seat: usize, agent: AgentId) -> bool {
        self.seats[seat] == agent || self.before[seat].contains(&agent)
    }
}

/// The part of each episode of a group with a switch step whose return a term counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Part {
    /// Rewards of the steps before the switch.
    Before,
    /// Rewards from the switch step to the end of the episode.
    After,
}

impl Part {
    /// The word a series label writes for it.
    pub fn as_str(self) -> &'static str {
        match self {
            Part::Before => "before",
            Part::After => "after",
        }
    }
}

/// The rollouts a return series reads, as its label names them: a group's kind, and
/// whether its episodes switch agents (`mixed`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SeriesKind {
    /// An inner group's rollouts.
    Inner,
    /// An outer group's rollouts (after the lookahead).
    Outer,
    /// An inner group with a switch step.
    Mixed,
    /// An outer group with a switch step.
    MixedOuter,
}

impl SeriesKind {
    const ALL: [SeriesKind; 4] =
        [SeriesKind::Inner, SeriesKind::Outer, SeriesKind::Mixed, SeriesKind::MixedOuter];

    /// The word a series label writes for it.
    pub fn as_str(self) -> &'static str {
        match self {
            SeriesKind::Inner => "inner",
            SeriesKind::Outer => "outer",
            SeriesKind::Mixed => "mixed",
            SeriesKind::MixedOuter => "mixed outer",
        }
    }
}

/// One return series of a run's metrics: a rollout group's two seats, its kind, and for a
/// group with a switch step the part of its episodes (whole episodes when `None`). Files,
/// displays and study files write it as its label, `p|p (outer)` or
/// `{c,x}~>c|c (mixed) (before)` ([`Schedule::series_keys`] lists a schedule's); everything
/// else compares the typed key.
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub struct SeriesKey {
    /// Each seat as the label writes it: the agent's name, or `{a,b}~>c` for a seat whose
    /// agent switches (the agents before the switch, then the one from it).
    pub seats: [String; 2],
    /// The group's kind.
    pub kind: SeriesKind,
    /// The part of each episode, for a group with a switch step.
    pub part: Option<Part>,
}

impl SeriesKey {
    /// The same group's series of part `part` of its episodes.
    pub fn with_part(&self, part: Part) -> SeriesKey {
        SeriesKey { part: Some(part), ..self.clone() }
    }
}

impl std::fmt::Display for SeriesKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}|{} ({})", self.seats[0], self.seats[1], self.kind.as_str())?;
        match self.part {
            Some(part) => write!(f, " ({})", part.as_str()),
            None => Ok(()),
        }
    }
}

/// Text that is not a return series' label.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{text}` is not a return series{}: write SEAT|SEAT (KIND), KIND one of inner, outer, \
     mixed, mixed outer, and for a mixed group optionally ` (before)` or ` (after)`",
    near.as_ref().map_or(String::new(), |n| format!(" (did you mean `{n}`?)"))
)]
pub struct SeriesKeyError {
    /// The text given.
    pub text: String,
    /// The label it nearly is, where only its kind is misspelt.
    pub near: Option<String>,
}

impl std::str::FromStr for SeriesKey {
    type Err = SeriesKeyError;

    fn from_str(text: &str) -> Result<Self, SeriesKeyError> {
        let bad = |near| SeriesKeyError { text: text.to_string(), near };
        let (rest, part) = [Part::Before, Part::After]
            .into_iter()
            .find_map(|p| text.strip_suffix(&format!(" ({})", p.as_str())).map(|r| (r, Some(p))))
            .filter(|(rest, _)| rest.ends_with(')'))
            .unwrap_or((text, None));
        let (seats, kind) =
            rest.strip_suffix(')').and_then(|r| r.rsplit_once(" (")).ok_or_else(|| bad(None))?;
        let (a, b) = seats.split_once('|').ok_or_else(|| bad(None))?;
        if a.is_empty() || b.is_empty() || b.contains('|') {
            return Err(bad(None));
        }
        let Some(kind) = SeriesKind::ALL.into_iter().find(|k| k.as_str() == kind) else {
            let names = SeriesKind::ALL.map(SeriesKind::as_str);
            let near = crate::diag::did_you_mean(kind, names)
                .and_then(|k| SeriesKind::ALL.into_iter().find(|x| x.as_str() == k))
                .map(|kind| SeriesKey { seats: [a.into(), b.into()], kind, part }.to_string());
            return Err(bad(near));
        };
        Ok(SeriesKey { seats: [a.to_string(), b.to_string()], kind, part })
    }
}

impl From<SeriesKey> for String {
    fn from(key: SeriesKey) -> String {
        key.to_string()
    }
}

impl TryFrom<String> for SeriesKey {
    type Error = SeriesKeyError;

    fn try_from(text: String) -> Result<Self, SeriesKeyError> {
        text.parse()
    }
}

impl PartialOrd for SeriesKey {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for SeriesKey {
    /// By label text, so that maps keyed by series list them in the order their files
    /// have always had.
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.to_string().cmp(&other.to_string())
    }
}

/// `weight · (return of seat `seat` in group `group`)`, one summand of a learner's objective
/// (to be maximized). An unpinned edge `L -> (O, P) : w` yields two terms of weight `w / 2`,
/// one per seat order; with `O == P` both terms name the same group. In a group with a
/// switch step a term counts one part of each episode; its gradient reaches the learner
/// only through the actions the learner took in that part.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LossTerm {
    /// The rollout group.
    pub group: GroupId,
    /// Whose return: the seat that the evaluated agent `O` occupies in the group.
    pub seat: usize,
    /// Weight of the term.
    pub weight: f64,
    /// The part of each episode that counts (`None`: the whole episode, in a group with no
    /// switch step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<Part>,
}

/// One learning agent and its objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Learner {
    /// The agent.
    pub agent: AgentId,
    /// The summands of its objective: whole-episode terms first, then terms counting a
    /// part of the episodes of groups with a switch step.
    pub terms: Vec<LossTerm>,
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
    /// Distinct rollout groups: those without a switch step first, inner before outer in
    /// each.
    pub groups: Vec<RolloutGroup>,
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

    /// Rollout group `g`'s return series (whole episodes): label `seat0|seat1 (inner)` or
    /// `(outer)`; in a group with a switch step each mixed seat written `{c,x}~>c` (the
    /// language's `c | x ~> c`, with `,` rather than the language's `|`, which separates the
    /// seats of a label) and the kind `(mixed)` or `(mixed outer)`.
    pub fn series_key(&self, g: usize) -> SeriesKey {
        let grp = &self.groups[g];
        let name = |a: AgentId| self.agents[a].name.as_str();
        let seat = |s: usize| {
            if grp.before[s].is_empty() {
                return name(grp.seats[s]).to_string();
            }
            let before: Vec<&str> = grp.before[s].iter().map(|&a| name(a)).collect();
            format!("{{{}}}~>{}", before.join(","), name(grp.seats[s]))
        };
        let kind = match (grp.has_switch(), grp.kind) {
            (false, GroupKind::Inner) => SeriesKind::Inner,
            (false, GroupKind::Outer) => SeriesKind::Outer,
            (true, GroupKind::Inner) => SeriesKind::Mixed,
            (true, GroupKind::Outer) => SeriesKind::MixedOuter,
        };
        SeriesKey { seats: [seat(0), seat(1)], kind, part: None }
    }

    /// Rollout group `g`'s label in metrics: its [`Schedule::series_key`] as text.
    pub fn group_label(&self, g: usize) -> String {
        self.series_key(g).to_string()
    }

    /// Every return series a run of this schedule can write to its metrics: each rollout
    /// group's, and for a group with a switch step also its parts before and after the
    /// switch (a rollout whose episodes never reach a switch records the whole group's).
    pub fn series_keys(&self) -> Vec<SeriesKey> {
        let mut keys = Vec::new();
        for (g, grp) in self.groups.iter().enumerate() {
            let key = self.series_key(g);
            if grp.has_switch() {
                keys.extend([Part::Before, Part::After].map(|part| key.with_part(part)));
            }
            keys.push(key);
        }
        keys
    }

    /// Checks what [`Phase`] promises the trainer, for a schedule that [`crate::compile`]
    /// did not make (deserialized or built by hand): every index in range, every stepped
    /// agent a learner, every manipulator step's base looked ahead and playing in one of the
    /// manipulator's groups. Says what is wrong.
    pub fn validate(&self) -> Result<(), ScheduleError> {
        let n = self.agents.len();
        let agent = |a: AgentId| (a < n).then_some(()).ok_or(ScheduleError::NoAgent(a));
        let group =
            |g: GroupId| (g < self.groups.len()).then_some(()).ok_or(ScheduleError::NoGroup(g));
        let groups = |v: &[GroupId]| v.iter().try_for_each(|&g| group(g));
        let learns = |a: AgentId| {
            agent(a)?;
            self.learner(a)
                .map(|_| ())
                .ok_or_else(|| ScheduleError::NoTerms(self.agents[a].name.clone()))
        };
        for a in &self.agents {
            if let Role::Manipulator { shapes } = a.role {
                agent(shapes).map_err(|_| ScheduleError::ShapesMissing {
                    manipulator: a.name.clone(),
                    agent: shapes,
                })?;
            }
        }
        for g in &self.groups {
            g.seats.iter().chain(g.before.iter().flatten()).try_for_each(|&a| agent(a))?;
        }
        for l in &self.learners {
            agent(l.agent)?;
            for t in &l.terms {
                group(t.group)?;
                if t.seat > 1 {
                    return Err(ScheduleError::NoSeat {
                        agent: self.agents[l.agent].name.clone(),
                        seat: t.seat,
                    });
                }
                if t.part.is_some() != self.groups[t.group].has_switch() {
                    return Err(ScheduleError::PartWithoutSwitch {
                        agent: self.agents[l.agent].name.clone(),
                        group: t.group,
                        counts_part: t.part.is_some(),
                    });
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
        learns: &dyn Fn(AgentId) -> Result<(), ScheduleError>,
    ) -> Result<(), ScheduleError> {
        for g in block.inner_groups.iter().chain(&block.outer_groups) {
            if *g >= self.groups.len() {
                return Err(ScheduleError::NoGroup(*g));
            }
        }
        for l in &block.learners {
            learns(l.agent)?;
            if let Some(m) = l.manipulator {
                if self.agents.get(m).map(|a| &a.role)
                    != Some(&Role::Manipulator { shapes: l.agent })
                {
                    return Err(ScheduleError::NotItsManipulator {
                        agent: m,
                        base: self.agents[l.agent].name.clone(),
                    });
                }
            }
        }
        for step in &block.manipulators {
            learns(step.agent)?;
            let (m, b) = (&self.agents[step.agent].name, step.base);
            if self.agents[step.agent].role != (Role::Manipulator { shapes: b }) {
                return Err(ScheduleError::StepsOther { manipulator: m.clone(), base: b });
            }
            if !block.learners.iter().any(|l| l.agent == b && l.manipulator == Some(step.agent)) {
                return Err(ScheduleError::BaseNotLookedAhead(m.clone()));
            }
            let plays = self.learner(step.agent).is_some_and(|l| {
                l.terms.iter().any(|t| (0..2).any(|s| self.groups[t.group].may_act(s, b)))
            });
            if !plays {
                return Err(ScheduleError::BaseDoesNotPlay {
                    manipulator: m.clone(),
                    base: self.agents[b].name.clone(),
                });
            }
        }
        Ok(())
    }

    /// When episodes continue across updates, the group whose envs and episodes (as the
    /// update found them) group `g` starts each update from: an outer group starts where
    /// the first inner group of the same seats started, so that the rollouts at θ′ see the
    /// states the inner ones at θ started from. `None`: the group walks its own envs.
    /// `rpgc compile` lists it.
    pub fn starts_from(&self, g: GroupId) -> Option<GroupId> {
        let group = self.groups.get(g).filter(|x| x.kind == GroupKind::Outer)?;
        self.groups.iter().position(|i| {
            i.kind == GroupKind::Inner && i.seats == group.seats && i.before == group.before
        })
    }

    /// Whether some group has a switch step (mixed play).
    pub fn has_switches(&self) -> bool {
        self.groups.iter().any(RolloutGroup::has_switch)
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

/// What [`Schedule::validate`] finds wrong with a schedule, in the words of its message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ScheduleError {
    /// An agent index out of range.
    #[error("no agent {0}")]
    NoAgent(AgentId),
    /// A group index out of range.
    #[error("no group {0}")]
    NoGroup(GroupId),
    /// A manipulator shapes an agent index out of range.
    #[error("`{manipulator}` shapes a missing agent: no agent {agent}")]
    ShapesMissing {
        /// The manipulator.
        manipulator: String,
        /// The index it shapes.
        agent: AgentId,
    },
    /// A stepped agent without loss terms.
    #[error("`{0}` is stepped but has no terms")]
    NoTerms(String),
    /// A loss term's seat is not 0 or 1.
    #[error("a term of `{agent}` names seat {seat}")]
    NoSeat {
        /// The learner.
        agent: String,
        /// The seat named.
        seat: usize,
    },
    /// A term counts a part of the episode in a group without a switch step, or no part in
    /// one with it.
    #[error(
        "a term of `{agent}` in group {group} {} a part of the episode, but the group {} switch step",
        if *counts_part { "counts" } else { "does not count" },
        if *counts_part { "has no" } else { "has a" }
    )]
    PartWithoutSwitch {
        /// The learner.
        agent: String,
        /// The group.
        group: GroupId,
        /// Whether the term counts a part.
        counts_part: bool,
    },
    /// A lookahead learner names as its manipulator an agent that does not shape it.
    #[error("agent {agent} is not the manipulator of `{base}`")]
    NotItsManipulator {
        /// The agent named.
        agent: AgentId,
        /// The base.
        base: String,
    },
    /// A manipulator step for a base the manipulator does not shape.
    #[error("`{manipulator}` steps as a manipulator of agent {base}, which it does not shape")]
    StepsOther {
        /// The manipulator.
        manipulator: String,
        /// The base index.
        base: AgentId,
    },
    /// A manipulator whose base takes no lookahead step.
    #[error("the base of manipulator `{0}` takes no lookahead step")]
    BaseNotLookedAhead(String),
    /// A manipulator whose base plays in none of its outer groups.
    #[error("manipulator `{manipulator}`'s base `{base}` plays in none of its outer groups")]
    BaseDoesNotPlay {
        /// The manipulator.
        manipulator: String,
        /// Its base.
        base: String,
    },
}
