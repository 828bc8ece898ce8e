//! The RPG transform as a compiler pass (paper §4, DESIGN.md "Rationalize"): every base with
//! an irrational term gets a manipulator that takes over the base's whole objective, and the
//! base keeps only a best response to that manipulator plus partner-play terms. The result
//! is a flat spec (an AST, printed with the pretty-printer) that `check` accepts.
//!
//! Also here: [`same_shape`], graph isomorphism with weights, seats and roles, which tests
//! use to compare a rationalized baseline with the hand-written RPG spec.

use petgraph::algo::is_isomorphic_matching;
use petgraph::graph::{DiGraph, NodeIndex};

use super::{Algorithm, NodeRole, Seating, Term};
use crate::spec::ast::*;
use crate::spec::diag::{Problem, Span};

/// Whether a base term breaks the RPO constraint: it evaluates another agent's return or
/// has a negative weight.
pub fn is_irrational(alg: &Algorithm, t: &Term) -> bool {
    alg.graph[t.learner].role == NodeRole::Base && (t.owner != t.learner || t.weight < 0.0)
}

/// Applies the RPG transform with partner-play weight `eps`. Fails when a base that needs
/// a manipulator already has one (the transform would give it two).
pub fn rationalize(alg: &Algorithm, eps: f64) -> Result<SpecFile, Problem> {
    let g = &alg.graph;
    let taken = |name: &str| g.node_weights().any(|a| a.name == name);
    let mut decls: Vec<Item> = Vec::new();
    let mut edges: Vec<Item> = Vec::new();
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
                    "rpgc::two_manipulators",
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
    for n in g.node_indices() {
        let me = alg.name_of(n);
        if let Some((_, m)) = new_manipulators.iter().find(|(b, _)| *b == n) {
            // Partners in order of first appearance, with the seat the base held with each.
            let mut partners: Vec<(NodeIndex, Option<u8>)> = Vec::new();
            let mut all_seats: Option<Option<u8>> = None;
            for t in alg.terms_of(n) {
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
            let k = partners.len() as f64;
            let best = Expr::binary(
                BinOp::Sub,
                Expr::number(1.0),
                if partners.len() == 1 {
                    Expr::var("eps")
                } else {
                    Expr::binary(BinOp::Mul, Expr::number(k), Expr::var("eps"))
                },
            );
            edges.push(edge(me, me, all_seats.flatten(), m, best));
            for (p, seat) in &partners {
                edges.push(edge(me, me, *seat, alg.name_of(*p), Expr::var("eps")));
            }
            for t in alg.terms_of(n) {
                edges.push(moved(alg, m, t));
            }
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
fn manipulator_name(base: &str) -> String {
    match base.find('[') {
        Some(i) => format!("{}_m{}", &base[..i], &base[i..]),
        None => format!("{base}_m"),
    }
}

/// The term `t` with `learner` as its learner, seats and weight unchanged.
fn moved(alg: &Algorithm, learner: &str, t: &Term) -> Item {
    let (owner, partner) = (alg.name_of(t.owner), alg.name_of(t.partner));
    let owner_pin = match t.seating {
        Seating::Both => None,
        Seating::OwnerIn(s) => Some(s),
    };
    edge(learner, owner, owner_pin, partner, weight_expr(t.weight))
}

fn weight_expr(w: f64) -> Expr {
    if w < 0.0 {
        Expr { kind: ExprKind::Neg(Box::new(Expr::number(-w))), span: Span::default() }
    } else {
        Expr::number(w)
    }
}

fn edge(learner: &str, owner: &str, owner_pin: Option<u8>, partner: &str, weight: Expr) -> Item {
    Item::Edge(Edge {
        learner: name_ast(learner),
        owner: Seat {
            name: name_ast(owner),
            pin: owner_pin.map(|p| Spanned { value: p, span: Span::default() }),
        },
        partner: Seat { name: name_ast(partner), pin: None },
        weight,
        span: Span::default(),
    })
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
