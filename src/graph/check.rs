//! The static checks of an algorithm graph: the RPO rationality constraint (a base only
//! ever maximizes its own return) and the rules that make a graph trainable. Every problem
//! is collected; none stops the others.

use std::collections::BTreeSet;

use petgraph::graph::NodeIndex;

use super::{Algorithm, NodeRole, Term};
use crate::spec::diag::Problem;

/// Runs every check and returns the problems in a stable order (by check, then source).
pub fn check(alg: &Algorithm) -> Vec<Problem> {
    let mut out = Vec::new();
    weights(alg, &mut out);
    fixed_learners(alg, &mut out);
    rationality(alg, &mut out);
    manipulator_roles(alg, &mut out);
    manipulator_partners(alg, &mut out);
    untrained(alg, &mut out);
    partner_play(alg, &mut out);
    out
}

fn is_base(alg: &Algorithm, n: NodeIndex) -> bool {
    alg.graph[n].role == NodeRole::Base
}

fn is_manipulator(alg: &Algorithm, n: NodeIndex) -> bool {
    matches!(alg.graph[n].role, NodeRole::Manipulator { .. })
}

fn weights(alg: &Algorithm, out: &mut Vec<Problem>) {
    for (_, t) in alg.terms() {
        if !t.weight.is_finite() {
            out.push(
                Problem::error(
                    "rpgc::weight",
                    format!("the weight of this term is {}", t.weight),
                    t.spans.weight,
                    format!("evaluates to {}", t.weight),
                )
                .with_help(format!(
                    "weights must be finite numbers; look for a division by zero (params: {})",
                    params_list(alg)
                )),
            );
        }
    }
}

fn params_list(alg: &Algorithm) -> String {
    if alg.params.is_empty() {
        return "none".to_string();
    }
    alg.params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
}

fn fixed_learners(alg: &Algorithm, out: &mut Vec<Problem>) {
    for (_, t) in alg.terms() {
        if alg.graph[t.learner].role == NodeRole::Fixed {
            let name = alg.name_of(t.learner);
            out.push(
                Problem::error("rpgc::fixed_learner", format!("fixed agent `{name}` cannot learn"), t.spans.learner, "fixed agent")
                    .with_help(format!(
                        "fixed agents are loaded pretrained and never train; declare `base {name}` to train it, or delete this edge"
                    )),
            );
        }
    }
}

fn rationality(alg: &Algorithm, out: &mut Vec<Problem>) {
    if alg.allow_irrational {
        return;
    }
    for (_, t) in alg.terms() {
        if !is_base(alg, t.learner) {
            continue;
        }
        let me = alg.name_of(t.learner);
        let other_owner = t.owner != t.learner;
        let negative = t.weight < 0.0;
        if !other_owner && !negative {
            continue;
        }
        let (message, span, label) = if other_owner {
            (
                format!(
                    "base `{me}` optimizes the return of `{}`, not its own",
                    alg.name_of(t.owner)
                ),
                t.spans.owner,
                format!("`{}`'s return", alg.name_of(t.owner)),
            )
        } else {
            (
                format!("base `{me}` minimizes its own return"),
                t.spans.weight,
                "negative weight".to_string(),
            )
        };
        let mut p = Problem::error("rpgc::rationality", message, span, label)
            .with_label(t.spans.learner, "a base: this term risks self-sabotage");
        if other_owner && negative {
            p = p.with_label(t.spans.weight, "and minimizes it");
        }
        let m = format!("{me}_m");
        p.help = Some(format!(
            "route it through a manipulator: `manipulator {m} shapes {me}`, move this term to `{m}`, and give \
             `{me}` the best response `{me} -> ({me}, {m}) : 1 - eps` plus partner-play terms of weight eps \
             (`rpgc rationalize` does this); or write `allow irrational` for a non-RPG baseline"
        ));
        out.push(p);
    }
}

fn manipulator_roles(alg: &Algorithm, out: &mut Vec<Problem>) {
    for m in alg.graph.node_indices() {
        let NodeRole::Manipulator { shapes: Some(target), shapes_span, .. } = &alg.graph[m].role
        else {
            continue;
        };
        let (target, shapes_span) = (*target, *shapes_span);
        let mname = alg.name_of(m);
        let tname = alg.name_of(target);
        if !is_base(alg, target) {
            out.push(
                Problem::error(
                    "rpgc::manipulator_target",
                    format!("manipulator `{mname}` shapes `{tname}`, which is not a base agent"),
                    shapes_span,
                    format!("`{tname}` is a {} agent", alg.graph[target].role.keyword()),
                )
                .with_label(alg.graph[target].span, "declared here")
                .with_help(format!(
                    "a manipulator acts only through the learning of a base; shape a base, or declare `base {tname}`"
                )),
            );
            continue;
        }
        let all = alg.manipulators_of(target);
        if all.len() > 1 && all[0] != m {
            out.push(
                Problem::error(
                    "rpgc::two_manipulators",
                    format!("base `{tname}` already has a manipulator, `{}`", alg.name_of(all[0])),
                    alg.graph[m].span,
                    "second manipulator",
                )
                .with_label(alg.graph[all[0]].span, "first manipulator")
                .with_help("a base best-responds to one manipulator; merge their objectives into one of them"),
            );
            continue;
        }
        let used = alg.terms_of(target).any(|t| t.owner == m || t.partner == m);
        if !used {
            out.push(
                Problem::error(
                    "rpgc::manipulator_unused",
                    format!("base `{tname}` never trains with its manipulator `{mname}`"),
                    alg.graph[m].span,
                    "has no influence",
                )
                .with_help(format!(
                    "a manipulator acts only through its base's learning: add `{tname} -> ({tname}, {mname}) : 1 - eps`"
                )),
            );
        }
    }
}

fn manipulator_partners(alg: &Algorithm, out: &mut Vec<Problem>) {
    for (_, t) in alg.terms() {
        if !is_manipulator(alg, t.learner) {
            continue;
        }
        for (who, span) in [(t.owner, t.spans.owner), (t.partner, t.spans.partner)] {
            if is_manipulator(alg, who) {
                out.push(
                    Problem::error(
                        "rpgc::manipulator_partner",
                        format!(
                            "manipulator `{}`'s objective evaluates manipulator `{}`",
                            alg.name_of(t.learner),
                            alg.name_of(who)
                        ),
                        span,
                        "a manipulator",
                    )
                    .with_help(
                        "manipulator objectives are evaluated between the looked-ahead base (and fixed) agents; \
                         name the base agent it shapes instead",
                    ),
                );
                break;
            }
        }
    }
}

fn untrained(alg: &Algorithm, out: &mut Vec<Problem>) {
    for n in alg.graph.node_indices() {
        let agent = &alg.graph[n];
        let has_terms = alg.terms_of(n).next().is_some();
        let what = match agent.role {
            NodeRole::Fixed => continue,
            NodeRole::Base if has_terms || !alg.manipulators_of(n).is_empty() => continue,
            NodeRole::Manipulator { .. } if has_terms => continue,
            NodeRole::Base => "base",
            NodeRole::Manipulator { .. } => "manipulator",
        };
        out.push(
            Problem::warning(
                "rpgc::untrained",
                format!("{what} `{}` has no objective: nothing trains it", agent.name),
                agent.span,
                "no edge out of it",
            )
            .with_help(format!(
                "give it an edge such as `{0} -> ({0}, …) : 1`, declare it `fixed` to load a pretrained policy, or delete it",
                agent.name
            )),
        );
    }
}

fn partner_play(alg: &Algorithm, out: &mut Vec<Problem>) {
    let mut reported = BTreeSet::new();
    for (_, t) in alg.terms() {
        let NodeRole::Manipulator { shapes: Some(base), .. } = alg.graph[t.learner].role else {
            continue;
        };
        if !is_base(alg, base) {
            continue;
        }
        let others: Vec<(NodeIndex, _)> = if t.owner == base && t.partner == base {
            vec![(base, t.spans.owner)]
        } else if t.owner == base {
            vec![(t.partner, t.spans.partner)]
        } else if t.partner == base {
            vec![(t.owner, t.spans.owner)]
        } else {
            Vec::new()
        };
        for (other, span) in others {
            if is_manipulator(alg, other)
                || trains_with(alg, base, other)
                || !reported.insert((base, other))
            {
                continue;
            }
            let (b, o) = (alg.name_of(base), alg.name_of(other));
            out.push(
                Problem::warning(
                    "rpgc::partner_play",
                    format!("`{}` evaluates its base `{b}` with `{o}`, but `{b}` never trains with `{o}`", alg.name_of(t.learner)),
                    span,
                    format!("`{b}` is evaluated with `{o}` here"),
                )
                .with_help(format!(
                    "add partner-play regularization `{b} -> ({b}, {o}) : eps` so that `{b}` is not out of distribution with `{o}`"
                )),
            );
        }
    }
}

fn trains_with(alg: &Algorithm, base: NodeIndex, partner: NodeIndex) -> bool {
    alg.terms_of(base).any(|t: &Term| t.owner == base && t.partner == partner)
}
