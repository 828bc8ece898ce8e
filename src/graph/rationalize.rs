//! The RPG transform as a compiler pass (paper §4 and appendix "A Graphical Language for RPG Algorithms"): every base with
//! an irrational term gets a manipulator that takes over the base's whole objective, and the
//! base keeps only a best response to that manipulator plus partner-play terms. The result
//! is a flat spec (an AST, printed with the pretty-printer) that `check` accepts: loops
//! unrolled, params fixed. `structured` writes the same rewrite on the input's syntax tree,
//! params and loops kept, and `rpgc rationalize` prints that where it applies.
//!
//! Mixed partners (beyond the paper): a mixed term moves to the manipulator unchanged, and
//! the base gets, besides its plain partner-play terms, one partner-play term per mixed
//! situation: the same episodes (same seats, switch and count) with the base itself playing
//! the counted part of the owner's seat, weight eps. The base is then trained, rationally,
//! in every situation in which its manipulator evaluates it.
//!
//! Also here: [`same_shape`], graph isomorphism with weights, seats and roles, which tests
//! use to compare a rationalized baseline with the hand-written RPG spec.

mod poly;
pub(crate) mod structured;

use petgraph::algo::is_isomorphic_matching;
use petgraph::graph::{DiGraph, NodeIndex};

use super::{Algorithm, Count, NodeRole, Seating, Term};
use crate::diag::{Code, Problem, Span};
use crate::spec::ast::*;

/// Whether a base term breaks the RPO constraint: it evaluates another agent's return or
/// has a negative weight.
pub fn is_irrational(alg: &Algorithm, t: &Term) -> bool {
    alg.graph[t.learner].role == NodeRole::Base
        && (t.counted_owners().iter().any(|(o, _)| *o != t.learner) || t.weight < 0.0)
}

/// Applies the RPG transform with partner-play weight `eps`. Fails when a base that needs
/// a manipulator already has one (the transform would give it two).
pub fn rationalize(alg: &Algorithm, eps: f64) -> Result<SpecFile, Problem> {
    let (decls, new_manipulators) = declarations(alg)?;
    let mut edges: Vec<Item> = Vec::new();
    for n in alg.graph.node_indices() {
        let me = alg.name_of(n);
        if let Some((_, m)) = new_manipulators.iter().find(|(b, _)| *b == n) {
            manipulated_terms(alg, n, m, &mut edges);
        } else {
            for t in alg.terms_of(n) {
                edges.push(moved(alg, me, t));
            }
        }
    }
    let mut items = vec![TopItem::Param {
        name: ident("eps"),
        value: Expr::number(eps),
        span: Span::default(),
    }];
    items.extend(decls.into_iter().map(TopItem::Item));
    items.extend(edges.into_iter().map(TopItem::Item));
    Ok(SpecFile {
        name: ident(&format!("{}_rpg", alg.name)),
        title: Some(Spanned {
            value: if alg.title.is_empty() {
                "rationalized".to_string()
            } else {
                format!("{}, rationalized", alg.title.replace('"', "'"))
            },
            span: Span::default(),
        }),
        items,
    })
}

/// Declarations in order, and the new manipulators as (shaped base, manipulator name).
type Declarations = (Vec<Item>, Vec<(NodeIndex, String)>);

/// The declarations of the rationalized spec: every agent as it was, plus a new manipulator
/// (named by [`manipulator_name`] until free) for each base with irrational terms, returned
/// with those new manipulators. A base that has irrational terms and already a manipulator is
/// an error.
fn declarations(alg: &Algorithm) -> Result<Declarations, Problem> {
    let g = &alg.graph;
    let taken = |name: &str| g.node_weights().any(|a| a.name == name);
    let mut decls: Vec<Item> = Vec::new();
    let mut new_manipulators: Vec<(NodeIndex, String)> = Vec::new();
    for n in g.node_indices() {
        let agent = &g[n];
        match &agent.role {
            NodeRole::Base => {
                decls.push(Item::Base { name: name_ast(&agent.name), span: Span::default() })
            }
            NodeRole::Fixed => {
                decls.push(Item::Fixed { name: name_ast(&agent.name), span: Span::default() })
            }
            NodeRole::Manipulator { shapes_name, .. } => decls.push(Item::Manipulator {
                name: name_ast(&agent.name),
                shapes: name_ast(shapes_name),
                span: Span::default(),
            }),
        }
        if agent.role == NodeRole::Base && alg.terms_of(n).any(|t| is_irrational(alg, t)) {
            if let Some(&m) = alg.manipulators_of(n).first() {
                return Err(Problem::error(
                    Code::TwoManipulators,
                    format!(
                        "base `{}` has irrational terms and already a manipulator, `{}`",
                        agent.name,
                        alg.name_of(m)
                    ),
                    agent.span,
                    "needs a manipulator of its own",
                )
                .with_help("move its irrational terms to its manipulator by hand"));
            }
            let mut m = manipulator_name(&agent.name);
            while taken(&m) || new_manipulators.iter().any(|(_, x)| *x == m) {
                m = manipulator_name(&m);
            }
            decls.push(Item::Manipulator {
                name: name_ast(&m),
                shapes: name_ast(&agent.name),
                span: Span::default(),
            });
            new_manipulators.push((n, m));
        }
    }
    Ok((decls, new_manipulators))
}

/// The edges for base `n` under its new manipulator `m`: `n` plays `m` with weight
/// `1 - k·eps` and each of its `k` partners with `eps`, and its own terms move to `m`.
fn manipulated_terms(alg: &Algorithm, n: NodeIndex, m: &str, edges: &mut Vec<Item>) {
    let me = alg.name_of(n);
    // Partners in order of first appearance, with the seat the base held with each.
    let mut partners: Vec<(NodeIndex, Option<u8>)> = Vec::new();
    let mut all_seats: Option<Option<u8>> = None;
    let mut mixed: Vec<Item> = Vec::new();
    for t in alg.terms_of(n) {
        if t.is_mixed() {
            let item = mixed_partner_play(alg, n, t);
            if !mixed.contains(&item) {
                mixed.push(item);
            }
            continue;
        }
        let with = if t.owner == n {
            t.partner
        } else if t.partner == n {
            t.owner
        } else {
            continue;
        };
        let seat = base_seat(t, n);
        all_seats = Some(match all_seats {
            None => seat,
            Some(s) if s == seat => s,
            Some(_) => None,
        });
        match partners.iter_mut().find(|(p, _)| *p == with) {
            Some((_, s)) if *s != seat => *s = None,
            Some(_) => {}
            None => partners.push((with, seat)),
        }
    }
    let k = (partners.len() + mixed.len()) as f64;
    let best = Expr::binary(
        BinOp::Sub,
        Expr::number(1.0),
        if k == 1.0 {
            Expr::var("eps")
        } else {
            Expr::binary(BinOp::Mul, Expr::number(k), Expr::var("eps"))
        },
    );
    edges.push(edge(me, me, all_seats.flatten(), m, best));
    for (p, seat) in &partners {
        edges.push(edge(me, me, *seat, alg.name_of(*p), Expr::var("eps")));
    }
    edges.extend(mixed);
    for t in alg.terms_of(n) {
        edges.push(moved(alg, m, t));
    }
}

/// The seat `base` holds in a term, when the term pins it.
fn base_seat(t: &Term, base: NodeIndex) -> Option<u8> {
    match t.seating {
        Seating::Both => None,
        Seating::OwnerIn(_) if t.owner == base && t.partner == base => None,
        Seating::OwnerIn(s) if t.owner == base => Some(s),
        Seating::OwnerIn(s) => Some(1 - s),
    }
}

/// `b` → `b_m`, `b[0]` → `b_m[0]`.
pub(crate) fn manipulator_name(base: &str) -> String {
    match base.find('[') {
        Some(i) => format!("{}_m{}", &base[..i], &base[i..]),
        None => format!("{base}_m"),
    }
}

/// The term `t` with `learner` as its learner, seats, switch, count and weight unchanged.
fn moved(alg: &Algorithm, learner: &str, t: &Term) -> Item {
    let before = t.before.clone().map(|b| b.into_iter().map(|(n, _)| n).collect());
    mixed_edge(alg, learner, t, [t.owner, t.partner], before, weight_expr(t.weight))
}

/// The base's partner-play term for the situation of mixed term `t`: `t`'s episodes with
/// `base` playing the counted part of the owner's seat, weight eps.
fn mixed_partner_play(alg: &Algorithm, base: NodeIndex, t: &Term) -> Item {
    let mut before: [Vec<NodeIndex>; 2] =
        t.before.clone().map(|b| b.into_iter().map(|(n, _)| n).collect());
    let mut after = [t.owner, t.partner];
    match t.count {
        Some((Count::Before, _)) if !before[0].is_empty() => before[0] = vec![base],
        _ => after[0] = base,
    }
    let me = alg.name_of(base);
    mixed_edge(alg, me, t, after, before, Expr::var("eps"))
}

/// An edge with `t`'s seat pins and count, the given players and weight.
fn mixed_edge(
    alg: &Algorithm,
    learner: &str,
    t: &Term,
    after: [NodeIndex; 2],
    before: [Vec<NodeIndex>; 2],
    weight: Expr,
) -> Item {
    let owner_pin = match t.seating {
        Seating::Both => None,
        Seating::OwnerIn(s) => Some(s),
    };
    let [bo, bp] = before.map(|b| b.into_iter().map(|n| name_ast(alg.name_of(n))).collect());
    let mut e =
        plain_edge(learner, alg.name_of(after[0]), owner_pin, alg.name_of(after[1]), weight);
    e.owner.before = bo;
    e.partner.before = bp;
    e.count = t.count.map(|(value, _)| Spanned { value, span: Span::default() });
    Item::Edge(e)
}

fn weight_expr(w: f64) -> Expr {
    if w < 0.0 {
        Expr { kind: ExprKind::Neg(Box::new(Expr::number(-w))), span: Span::default() }
    } else {
        Expr::number(w)
    }
}

fn edge(learner: &str, owner: &str, owner_pin: Option<u8>, partner: &str, weight: Expr) -> Item {
    Item::Edge(plain_edge(learner, owner, owner_pin, partner, weight))
}

/// `learner -> (owner[@pin], partner) : weight`.
fn plain_edge(
    learner: &str,
    owner: &str,
    owner_pin: Option<u8>,
    partner: &str,
    weight: Expr,
) -> Edge {
    Edge {
        learner: name_ast(learner),
        owner: Seat {
            before: Vec::new(),
            name: name_ast(owner),
            pin: owner_pin.map(|p| Spanned { value: p, span: Span::default() }),
        },
        partner: Seat { before: Vec::new(), name: name_ast(partner), pin: None },
        count: None,
        weight,
        span: Span::default(),
    }
}

fn ident(text: &str) -> Ident {
    Ident { text: text.to_string(), span: Span::default() }
}

/// An expanded name (`b[0][1]`) as an AST name with literal indices.
fn name_ast(expanded: &str) -> Name {
    let (base, rest) = expanded.split_at(expanded.find('[').unwrap_or(expanded.len()));
    let indices = rest
        .split(['[', ']'])
        .filter(|s| !s.is_empty())
        .map(|s| Expr::number(s.parse().unwrap_or(0.0)))
        .collect();
    Name { ident: ident(base), indices, span: Span::default() }
}

impl Expr {
    fn number(v: f64) -> Expr {
        Expr { kind: ExprKind::Number(v), span: Span::default() }
    }
    fn var(v: &str) -> Expr {
        Expr { kind: ExprKind::Var(v.to_string()), span: Span::default() }
    }
    fn binary(op: BinOp, a: Expr, b: Expr) -> Expr {
        Expr { kind: ExprKind::Binary(op, Box::new(a), Box::new(b)), span: Span::default() }
    }
}

/// Node of the incidence graph used for isomorphism: agents by role, terms by weight and
/// seating.
#[derive(Clone, Debug)]
enum IsoNode {
    Agent(&'static str),
    Term(f64, Seating),
}

/// Which parts of a term an incidence edge stands for (a bit set: learner 1, owner 2,
/// partner 4; 8 for "shapes").
type IsoEdge = u8;

fn incidence(alg: &Algorithm) -> DiGraph<IsoNode, IsoEdge> {
    let mut h = DiGraph::new();
    let agents: Vec<NodeIndex> = alg
        .graph
        .node_indices()
        .map(|n| h.add_node(IsoNode::Agent(alg.graph[n].role.keyword())))
        .collect();
    for n in alg.graph.node_indices() {
        if let NodeRole::Manipulator { shapes: Some(s), .. } = alg.graph[n].role {
            h.add_edge(agents[n.index()], agents[s.index()], 8);
        }
    }
    for (_, t) in alg.terms() {
        // Canonical seating: pinning the owner and pinning the partner are the same thing.
        let term = h.add_node(IsoNode::Term(t.weight, t.seating));
        let mut parts: Vec<(NodeIndex, u8)> = Vec::new();
        for (n, bit) in [(t.learner, 1), (t.owner, 2), (t.partner, 4)] {
            match parts.iter_mut().find(|(m, _)| *m == n) {
                Some((_, b)) => *b |= bit,
                None => parts.push((n, bit)),
            }
        }
        for (n, bits) in parts {
            h.add_edge(term, agents[n.index()], bits);
        }
    }
    h
}

/// Whether two algorithm graphs are isomorphic: same roles, same shapes relation, and terms
/// matching in learner, owner, partner, seating and weight (to 1e-9 relative).
pub fn same_shape(a: &Algorithm, b: &Algorithm) -> bool {
    let (ga, gb) = (incidence(a), incidence(b));
    is_isomorphic_matching(
        &ga,
        &gb,
        |x, y| match (x, y) {
            (IsoNode::Agent(r), IsoNode::Agent(s)) => r == s,
            (IsoNode::Term(w, s), IsoNode::Term(v, t)) => {
                s == t && (w - v).abs() <= 1e-9 * w.abs().max(v.abs()).max(1.0)
            }
            _ => false,
        },
        |e, f| e == f,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::{check_source, rationalize_source};

    #[test]
    fn manipulator_names_keep_indices_and_avoid_collisions() {
        assert_eq!(manipulator_name("b[0][2]"), "b_m[0][2]");
        assert_eq!(manipulator_name("adv"), "adv_m");
        let src = "algorithm c\nallow irrational\nbase a\nbase a_m\na -> (a_m, a) : -1\na_m -> (a_m, a) : 1\n";
        let text = rationalize_source("c", src, &[], 0.1).expect("rationalizes");
        assert!(text.contains("manipulator a_m_m shapes a"), "{text}");
        let alg = check_source("out", &text, &[]).expect("checks").algorithm;
        let a = alg.node("a").expect("a");
        let weights: Vec<f64> = alg.terms_of(a).map(|t| t.weight).collect();
        assert_eq!(weights, [0.9, 0.1]);
    }

    #[test]
    fn mixed_seats_leave_partner_play_unpinned() {
        let src = "algorithm m\nallow irrational\nbase a\nbase v\nv -> (v, a) : 1\na -> (v@0, a) : -1\na -> (a@0, v) : -1\n";
        let text = rationalize_source("m", src, &[], 0.2).expect("rationalizes");
        assert!(text.contains("a -> (a, a_m) : 1 - eps"), "{text}");
        assert!(text.contains("a -> (a, v) : eps"), "{text}");
        assert!(
            text.contains("a_m -> (v@0, a) : -1") && text.contains("a_m -> (a@0, v) : -1"),
            "{text}"
        );
    }

    #[test]
    fn a_base_with_a_manipulator_and_irrational_terms_is_refused() {
        let src = "algorithm r\nallow irrational\nbase a\nmanipulator m shapes a\na -> (a, m) : 1\na -> (a, a) : -1\nm -> (a, a) : 1\n";
        let err = rationalize_source("r", src, &[], 0.1).expect_err("refused");
        assert_eq!(err.problems[0].code, Code::TwoManipulators);
    }
}
