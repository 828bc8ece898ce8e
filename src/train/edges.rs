//! A [`Schedule`] built directly from agents and edges, following the compile semantics
//! (two half-weight terms per unpinned edge, groups deduplicated on seats and kind, inner
//! before outer, bases before manipulators, the fixed phase order). Tests and benchmarks use
//! it to train an algorithm without going through a spec file.

use std::collections::BTreeMap;

use crate::compile::{Agent, GroupKind, Learner, LossTerm, Phase, Role, RolloutGroup, Schedule};

/// One edge `learner -> (evaluated, partner) : weight`, optionally pinning `evaluated` to a seat.
#[derive(Clone, Debug)]
pub struct Edge {
    /// L.
    pub learner: String,
    /// O.
    pub evaluated: String,
    /// P.
    pub partner: String,
    /// w.
    pub weight: f64,
    /// `Some(s)`: O plays seat s only.
    pub pin: Option<usize>,
}

/// `L -> (O, P) : w`.
pub fn edge(learner: &str, evaluated: &str, partner: &str, weight: f64) -> Edge {
    Edge {
        learner: learner.into(),
        evaluated: evaluated.into(),
        partner: partner.into(),
        weight,
        pin: None,
    }
}

/// `L -> (O@seat, P) : w`.
pub fn pinned(learner: &str, evaluated: &str, seat: usize, partner: &str, weight: f64) -> Edge {
    Edge { pin: Some(seat), ..edge(learner, evaluated, partner, weight) }
}

/// Build the schedule. Names in `edges` must be declared in `agents`
/// (`(name, role)`, manipulators naming the base they shape).
///
/// # Errors
/// A message naming an undeclared agent.
pub fn schedule(
    algorithm: &str,
    agents: &[(&str, Option<&str>, Role)],
    edges: &[Edge],
) -> Result<Schedule, String> {
    let id = |name: &str| {
        agents.iter().position(|(n, _, _)| *n == name).ok_or(format!("unknown agent `{name}`"))
    };
    let mut list = Vec::new();
    for (name, shapes, role) in agents {
        let role = match (role, shapes) {
            (Role::Manipulator { .. }, Some(b)) => Role::Manipulator { shapes: id(b)? },
            (Role::Manipulator { .. }, None) => return Err(format!("`{name}` shapes nothing")),
            (r, _) => r.clone(),
        };
        list.push(Agent { name: name.to_string(), role });
    }
    let mut raw: Vec<(usize, [usize; 2], GroupKind, usize, f64)> = Vec::new();
    for e in edges {
        let (l, o, p) = (id(&e.learner)?, id(&e.evaluated)?, id(&e.partner)?);
        let kind = match list[l].role {
            Role::Manipulator { .. } => GroupKind::Outer,
            _ => GroupKind::Inner,
        };
        match e.pin {
            Some(0) => raw.push((l, [o, p], kind, 0, e.weight)),
            Some(_) => raw.push((l, [p, o], kind, 1, e.weight)),
            None => {
                raw.push((l, [o, p], kind, 0, e.weight / 2.0));
                raw.push((l, [p, o], kind, 1, e.weight / 2.0));
            }
        }
    }
    let mut groups: Vec<RolloutGroup> = Vec::new();
    for kind in [GroupKind::Inner, GroupKind::Outer] {
        for (_, seats, k, _, _) in &raw {
            if *k == kind && !groups.iter().any(|g| g.seats == *seats && g.kind == kind) {
                groups.push(RolloutGroup { seats: *seats, kind });
            }
        }
    }
    let mut terms: BTreeMap<usize, Vec<LossTerm>> = BTreeMap::new();
    for (l, seats, kind, seat, weight) in raw {
        let group = groups.iter().position(|g| g.seats == seats && g.kind == kind).unwrap_or(0);
        terms.entry(l).or_default().push(LossTerm { group, seat, weight });
    }
    let is_manip = |a: usize| matches!(list[a].role, Role::Manipulator { .. });
    let mut learners: Vec<Learner> = Vec::new();
    for manip in [false, true] {
        for (&agent, t) in &terms {
            if is_manip(agent) == manip {
                learners.push(Learner { agent, terms: t.clone() });
            }
        }
    }
    let bases: Vec<usize> = learners.iter().map(|l| l.agent).filter(|&a| !is_manip(a)).collect();
    let manips: Vec<usize> = learners.iter().map(|l| l.agent).filter(|&a| is_manip(a)).collect();
    let inner: Vec<usize> =
        (0..groups.len()).filter(|&g| groups[g].kind == GroupKind::Inner).collect();
    let outer: Vec<usize> =
        (0..groups.len()).filter(|&g| groups[g].kind == GroupKind::Outer).collect();
    let all: Vec<usize> = (0..groups.len()).collect();
    let phases = if manips.is_empty() {
        vec![
            Phase::InnerRollouts { groups: inner },
            Phase::BaseStep { learners: bases },
            Phase::CriticStep { groups: all },
        ]
    } else {
        vec![
            Phase::InnerRollouts { groups: inner },
            Phase::Lookahead { learners: bases.clone() },
            Phase::OuterRollouts { groups: outer },
            Phase::ManipulatorStep { learners: manips },
            Phase::BaseStep { learners: bases },
            Phase::CriticStep { groups: all },
        ]
    };
    Ok(Schedule {
        algorithm: algorithm.to_string(),
        title: algorithm.to_string(),
        params: BTreeMap::new(),
        agents: list,
        groups,
        learners,
        phases,
    })
}

/// The paper's matrix-game algorithms by name, as their specs compile (`specs/*.rpg`):
/// `sp`, `ap`, `ap_rpg`, `at`, `at_rpg`, `paired`, `paired_rpg`, `ad`, `ad_rpg` (population `n`, cross-play
/// weight `lambda`, partner-play `eps`). The victim / protagonist sits in seat 0.
pub fn builtin(name: &str, n: usize, lambda: f64, eps: f64) -> Result<Schedule, String> {
    let base = Role::Base;
    let manip = Role::Manipulator { shapes: 0 };
    match name {
        "sp" => schedule(name, &[("agent", None, base)], &[edge("agent", "agent", "agent", 1.0)]),
        "ap" => schedule(
            name,
            &[("victim", None, Role::Fixed), ("adversary", None, base)],
            &[pinned("adversary", "victim", 0, "adversary", -1.0)],
        ),
        "ap_rpg" => schedule(
            name,
            &[
                ("victim", None, Role::Fixed),
                ("adversary", None, base),
                ("adversary_m", Some("adversary"), manip),
            ],
            &[
                pinned("adversary", "adversary", 1, "adversary_m", 1.0 - eps),
                pinned("adversary", "adversary", 1, "victim", eps),
                pinned("adversary_m", "victim", 0, "adversary", -1.0),
            ],
        ),
        "at" => schedule(
            name,
            &[("victim", None, base.clone()), ("adversary", None, base)],
            &[
                pinned("victim", "victim", 0, "adversary", 1.0),
                pinned("adversary", "victim", 0, "adversary", -1.0),
            ],
        ),
        "at_rpg" => schedule(
            name,
            &[
                ("victim", None, base.clone()),
                ("adversary", None, base),
                ("adversary_m", Some("adversary"), manip),
            ],
            &[
                pinned("victim", "victim", 0, "adversary", 1.0),
                pinned("adversary", "adversary", 1, "adversary_m", 1.0 - eps),
                pinned("adversary", "adversary", 1, "victim", eps),
                pinned("adversary_m", "victim", 0, "adversary", -1.0),
            ],
        ),
        // PAIRED as coplayer design: protagonist and antagonist play seat 0 with the
        // adversary, who maximizes the regret U(antagonist) − U(protagonist).
        "paired" => schedule(
            name,
            &[
                ("protagonist", None, base.clone()),
                ("antagonist", None, base.clone()),
                ("adversary", None, base),
            ],
            &[
                pinned("protagonist", "protagonist", 0, "adversary", 1.0),
                pinned("antagonist", "antagonist", 0, "adversary", 1.0),
                pinned("adversary", "antagonist", 0, "adversary", 1.0),
                pinned("adversary", "protagonist", 0, "adversary", -1.0),
            ],
        ),
        "paired_rpg" => schedule(
            name,
            &[
                ("protagonist", None, base.clone()),
                ("antagonist", None, base.clone()),
                ("adversary", None, base),
                ("adversary_m", Some("adversary"), manip),
            ],
            &[
                pinned("protagonist", "protagonist", 0, "adversary", 1.0),
                pinned("antagonist", "antagonist", 0, "adversary", 1.0),
                pinned("adversary", "adversary", 1, "adversary_m", 1.0 - 2.0 * eps),
                pinned("adversary", "adversary", 1, "protagonist", eps),
                pinned("adversary", "adversary", 1, "antagonist", eps),
                pinned("adversary_m", "antagonist", 0, "adversary", 1.0),
                pinned("adversary_m", "protagonist", 0, "adversary", -1.0),
            ],
        ),
        "ad" | "ad_rpg" => {
            let names: Vec<String> = (0..n).map(|i| format!("b[{i}]")).collect();
            let mnames: Vec<String> = (0..n).map(|i| format!("m[{i}]")).collect();
            let rpg = name == "ad_rpg";
            let mut agents: Vec<(&str, Option<&str>, Role)> = Vec::new();
            let mut edges = Vec::new();
            for i in 0..n {
                agents.push((&names[i], None, Role::Base));
                if rpg {
                    agents.push((&mnames[i], Some(&names[i]), Role::Manipulator { shapes: 0 }));
                }
                let cross = if n > 1 { -lambda / (n - 1) as f64 } else { 0.0 };
                let obj = if rpg { &mnames[i] } else { &names[i] };
                if rpg {
                    edges.push(edge(&names[i], &names[i], &mnames[i], 1.0 - n as f64 * eps));
                    for j in 0..n {
                        edges.push(edge(&names[i], &names[i], &names[j], eps));
                    }
                }
                edges.push(edge(obj, &names[i], &names[i], 1.0));
                for j in (0..n).filter(|&j| j != i) {
                    edges.push(edge(obj, &names[i], &names[j], cross));
                }
            }
            schedule(name, &agents, &edges)
        }
        _ => Err(format!("unknown built-in algorithm `{name}`")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ad_rpg_compiles_like_the_spec() {
        let s = builtin("ad_rpg", 2, 0.25, 0.05).unwrap();
        assert_eq!(s.agents.len(), 4);
        assert!(s.has_manipulators());
        let m0 = s.agent_id("m[0]").unwrap();
        let l = s.learner(m0).unwrap();
        // Self-play (both seats, 1/2 each) and cross-play in both seat orders.
        assert_eq!(l.terms.len(), 4);
        assert!(l.terms.iter().all(|t| s.groups[t.group].kind == GroupKind::Outer));
        let b0 = s.learner(s.agent_id("b[0]").unwrap()).unwrap();
        let w: f64 = b0.terms.iter().map(|t| t.weight).sum();
        assert!((w - 1.0).abs() < 1e-12);
        assert_eq!(s.phases.len(), 6);
    }

    #[test]
    fn pins_put_the_evaluated_agent_in_its_seat() {
        let s = builtin("at", 1, 0.0, 0.0).unwrap();
        assert_eq!(s.groups.len(), 1);
        assert_eq!(s.groups[0].seats, [0, 1]);
        assert_eq!(s.phases.len(), 3);
    }
}
