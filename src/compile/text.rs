//! The human-readable form of a [`Schedule`], printed by `rpgc compile`.

use std::fmt::Write;

use super::schedule::*;
use crate::graph::render::weight_text;

/// A seat as the language writes it: `A | B ~> C` for a mixed seat, the agent's name else.
fn seat_text(s: &Schedule, g: &RolloutGroup, seat: usize) -> String {
    let name = |a: AgentId| s.agents.get(a).map_or("?", |x| x.name.as_str());
    let after = g.seats.get(seat).map_or("?", |a| name(*a));
    match g.before.get(seat) {
        Some(before) if !before.is_empty() => {
            let before: Vec<&str> = before.iter().map(|&a| name(a)).collect();
            format!("{} ~> {after}", before.join(" | "))
        }
        _ => after.to_string(),
    }
}

fn group_text(s: &Schedule, g: &RolloutGroup) -> String {
    format!("({}, {})", seat_text(s, g, 0), seat_text(s, g, 1))
}

fn kind_text(kind: GroupKind) -> &'static str {
    match kind {
        GroupKind::Inner => "inner",
        GroupKind::Outer => "outer",
    }
}

/// The schedule as an indented listing: agents, rollout groups, each learner's objective
/// and the phases of one update.
pub fn schedule_text(s: &Schedule) -> String {
    let name = |a: AgentId| s.agents.get(a).map_or("?", |x| x.name.as_str());
    let mut out = String::new();
    let _ = writeln!(out, "algorithm {} \"{}\"", s.algorithm, s.title);
    if !s.params.is_empty() {
        let p: Vec<String> =
            s.params.iter().map(|(k, v)| format!("{k} = {}", weight_text(*v))).collect();
        let _ = writeln!(out, "params: {}", p.join(", "));
    }
    out.push_str("agents:\n");
    let width = s.agents.iter().map(|a| a.name.len()).max().unwrap_or(0);
    for (i, a) in s.agents.iter().enumerate() {
        let role = match &a.role {
            Role::Base => "base".to_string(),
            Role::Fixed => "fixed".to_string(),
            Role::Manipulator { shapes } => format!("manipulator shapes {}", name(*shapes)),
        };
        let _ = writeln!(out, "  a{i:<3} {:<width$}  {role}", a.name);
    }
    out.push_str("rollout groups (seat 0, seat 1):\n");
    for (i, g) in s.groups.iter().enumerate() {
        let from =
            s.starts_from(i).map_or(String::new(), |f| format!("  (continued: starts as g{f})"));
        let _ = writeln!(out, "  g{i:<3} {}  {}{from}", kind_text(g.kind), group_text(s, g));
    }
    if s.has_switches() {
        out.push_str(
            "  (A | B ~> C: A or B each step before the group's switch step, C from it)\n",
        );
    }
    out.push_str("learners (objective to maximize):\n");
    for l in &s.learners {
        let _ = writeln!(out, "  {}:", name(l.agent));
        for t in &l.terms {
            let Some(g) = s.groups.get(t.group) else { continue };
            let who = seat_text(s, g, t.seat);
            let part = match t.part {
                None => "in",
                Some(Part::Before) => "before the switch in",
                Some(Part::After) => "from the switch in",
            };
            let w = weight_text(t.weight);
            let sign = if t.weight < 0.0 { "" } else { "+" };
            let _ = writeln!(
                out,
                "    {sign}{w} × return of seat {} ({who}) {part} g{} {}",
                t.seat,
                t.group,
                group_text(s, g)
            );
        }
    }
    out.push_str("phases of one update:\n");
    let agents = |v: &[AgentId]| v.iter().map(|&a| name(a)).collect::<Vec<_>>().join(", ");
    let groups = |v: &[GroupId]| v.iter().map(|g| format!("g{g}")).collect::<Vec<_>>().join(" ");
    for (i, p) in s.phases.iter().enumerate() {
        let line = match p {
            Phase::InnerRollouts { groups: g } => format!("inner rollouts: {}", groups(g)),
            Phase::Lookahead(block) => {
                let bases: Vec<String> = block
                    .learners
                    .iter()
                    .map(|l| match l.manipulator {
                        Some(m) => format!("{} (with {})", name(l.agent), name(m)),
                        None => name(l.agent).to_string(),
                    })
                    .collect();
                let steps: Vec<String> = block
                    .manipulators
                    .iter()
                    .map(|m| format!("{} (shapes {})", name(m.agent), name(m.base)))
                    .collect();
                format!(
                    "lookahead block:\n     \
                     a. lookahead (× N, differentiable): {}; steps after the first roll out {} again\n     \
                     b. outer rollouts at looked-ahead bases: {}\n     \
                     c. manipulator step (through the lookahead): {}",
                    bases.join(", "),
                    groups(&block.inner_groups),
                    groups(&block.outer_groups),
                    steps.join(", ")
                )
            }
            Phase::BaseStep { learners, rollout_again } if !rollout_again.is_empty() => format!(
                "base step: {} (rolling out {} again first)",
                agents(learners),
                groups(rollout_again)
            ),
            Phase::BaseStep { learners, .. } => format!("base step: {}", agents(learners)),
            Phase::CriticStep { groups: g } => format!("critic step: {}", groups(g)),
        };
        let _ = writeln!(out, "  {}. {line}", i + 1);
    }
    out
}
