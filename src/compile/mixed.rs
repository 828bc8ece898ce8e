//! Mixed-play terms (the language's `A | B ~> C` seats): the groups with a switch step and
//! the terms that count the return before or after it. They are numbered after every group
//! without a switch step, so that a schedule without mixed partners is exactly what it was.

use super::schedule::{AgentId, GroupKind, Part};
use super::RawTerm;
use crate::graph::{Algorithm, Count, NodeRole, Seating, Term};

/// The owner's and the partner's seat of a mixed term: who plays from the switch on, and
/// who may act before it.
fn seats_of(t: &Term) -> ([AgentId; 2], [Vec<AgentId>; 2]) {
    let before = |i: usize| t.before[i].iter().map(|(n, _)| n.index()).collect();
    ([t.owner.index(), t.partner.index()], [before(0), before(1)])
}

/// Every mixed term of a checked graph, in the graph's order of terms. An unpinned term is
/// played in both seat orders with half the weight each, as whole-episode terms are.
pub(super) fn terms(alg: &Algorithm) -> Vec<RawTerm> {
    let mut raw = Vec::new();
    for (_, t) in alg.terms() {
        let kind = match alg.graph[t.learner].role {
            NodeRole::Base => GroupKind::Inner,
            NodeRole::Manipulator { .. } => GroupKind::Outer,
            NodeRole::Fixed => continue,
        };
        let Some((count, _)) = t.count.filter(|_| t.is_mixed()) else { continue };
        let part = match count {
            Count::Before => Part::Before,
            Count::After => Part::After,
        };
        let ([o, p], [bo, bp]) = seats_of(t);
        let learner = t.learner.index();
        let term = |seats, before, seat, weight| RawTerm {
            learner,
            seats,
            before,
            kind,
            seat,
            part: Some(part),
            weight,
        };
        match t.seating {
            Seating::Both => {
                raw.push(term([o, p], [bo.clone(), bp.clone()], 0, t.weight / 2.0));
                raw.push(term([p, o], [bp, bo], 1, t.weight / 2.0));
            }
            Seating::OwnerIn(0) => raw.push(term([o, p], [bo, bp], 0, t.weight)),
            Seating::OwnerIn(_) => raw.push(term([p, o], [bp, bo], 1, t.weight)),
        }
    }
    raw
}
