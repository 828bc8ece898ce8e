//! The RPG transform on the syntax tree, params, `for` loops, `if` guards and weight
//! expressions kept: the rewrite of [`super::rationalize`], written once per base declaration
//! instead of once per expanded base, so that the output can still be swept with `--set`.
//!
//! Which declarations get a manipulator is read off the expanded graph at the params given
//! (a declaration whose bases are irrational in some iterations and rational in others has
//! no uniform rewrite). Everything else is proved from the text alone: which agent a term
//! evaluates its base with, that no two partner-play terms of a base coincide in any
//! iteration, and the number `k` of partner-play terms as an expression in params and outer
//! loop variables (`1 - k * eps`). What cannot be proved is a [`Fallback`], and the driver
//! (`compile::rationalize_source`) prints the expanded transform instead.

use std::collections::BTreeSet;
use std::fmt;

use super::poly::{vars, Poly};
use super::{ident, is_irrational};
use crate::diag::Span;
use crate::graph::{Algorithm, NodeRole};
use crate::spec::ast::*;
use crate::spec::pretty;

/// Why the structure of a spec could not be kept; the driver names it in the output's header.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum Fallback {
    /// A declaration's bases have irrational terms in some iterations and not in others.
    Partial {
        /// The declaration's name as written (`b[i]`).
        base: String,
    },
    /// A term of a rewritten base is written outside its declaration's scope, or names its
    /// learner with other index expressions than the declaration.
    Outside {
        /// The learner as written.
        learner: String,
    },
    /// Whether a term's owner or partner is its learner depends on the iteration.
    Undecided {
        /// The learner as written.
        learner: String,
    },
    /// The number of a base's partner-play terms is not an expression of the spec's params.
    Count {
        /// The base as written.
        base: String,
        /// The construct that makes it so.
        why: &'static str,
    },
    /// Two of a base's partner-play terms may name the same agent in some iteration.
    Overlap {
        /// The base as written.
        base: String,
    },
    /// The seat a base holds in its best response depends on the params.
    Seat {
        /// The base as written.
        base: String,
    },
    /// The kept-structure spec does not expand to the expanded transform (a safeguard of the
    /// driver, which compares the two at the params given and at nearby ones).
    Differs {
        /// The params where they differ, as `--set` flags.
        at: String,
    },
}

impl fmt::Display for Fallback {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Fallback::Partial { base } => write!(
                f,
                "the bases `{base}` have irrational terms in some iterations and not in others"
            ),
            Fallback::Outside { learner } => write!(
                f,
                "a term of `{learner}` is written outside its declaration's loop or with other indices"
            ),
            Fallback::Undecided { learner } => write!(
                f,
                "whether a term of `{learner}` plays `{learner}` itself depends on the iteration"
            ),
            Fallback::Count { base, why } => {
                write!(f, "the partner-play terms of `{base}` cannot be counted: {why}")
            }
            Fallback::Overlap { base } => {
                write!(f, "two partner-play terms of `{base}` may name the same agent")
            }
            Fallback::Seat { base } => {
                write!(f, "the seat of `{base}`'s best response depends on the params")
            }
            Fallback::Differs { at } => write!(
                f,
                "the kept-structure spec differs from the expanded transform at{at} (a safeguard)"
            ),
        }
    }
}

/// The kept-structure transform of a spec.
#[derive(Clone, Debug)]
pub(crate) struct Kept {
    /// The rationalized spec.
    pub(crate) spec: SpecFile,
    /// How many base declarations got a manipulator.
    pub(crate) manipulated: usize,
}

/// Applies the RPG transform to `spec`'s syntax tree. `alg` is `spec` expanded at `sets`
/// (and checked): it decides which declarations need a manipulator. `sets` become the
/// output's param defaults, so that the output alone is the transform at these params.
pub(crate) fn rationalize(
    spec: &SpecFile,
    alg: &Algorithm,
    eps: f64,
    sets: &[(String, f64)],
) -> Result<Kept, Fallback> {
    let sites = Sites::of(spec);
    let rewritten = decisions(&sites, alg)?;
    let eps_name = fresh_param(spec, !rewritten.iter().any(|&r| r));
    let mut taken: BTreeSet<String> = sites.idents.clone();
    let mut plans: Vec<Plan> = Vec::new();
    for (d, decl) in sites.bases.iter().enumerate().filter(|(d, _)| rewritten[*d]) {
        let m = manipulator_ident(&decl.name.ident.text, &plans, &mut taken);
        let edges: Vec<&EdgeSite> =
            sites.edges.iter().filter(|e| owner_decl(&sites, e) == Some(d)).collect();
        plans.push(plan(decl, &edges, m, eps_name.as_deref().unwrap_or("eps"))?);
    }
    for e in &sites.edges {
        let learner = &e.edge.learner;
        let family_rewritten = plans.iter().any(|p| p.decl.name.ident.text == learner.ident.text);
        if family_rewritten && owner_decl(&sites, e).is_none() {
            return Err(Fallback::Outside { learner: pretty::name(learner) });
        }
    }
    Ok(Kept { spec: output(spec, &plans, eps, eps_name, sets), manipulated: plans.len() })
}

/// Per base declaration (in [`Sites::bases`] order), whether it gets a manipulator: every
/// base it expands to at these params has an irrational term. Exposed so the driver can tell
/// params at which the same declarations are rewritten.
pub(crate) fn decisions_of(spec: &SpecFile, alg: &Algorithm) -> Result<Vec<bool>, Fallback> {
    decisions(&Sites::of(spec), alg)
}

fn decisions(sites: &Sites, alg: &Algorithm) -> Result<Vec<bool>, Fallback> {
    sites
        .bases
        .iter()
        .map(|decl| {
            let needs: Vec<bool> = alg
                .graph
                .node_indices()
                .filter(|&n| {
                    alg.graph[n].role == NodeRole::Base && alg.graph[n].span == decl.name.span
                })
                .map(|n| alg.terms_of(n).any(|t| is_irrational(alg, t)))
                .collect();
            match (needs.iter().any(|&x| x), needs.iter().all(|&x| x)) {
                (true, false) => Err(Fallback::Partial { base: pretty::name(decl.name) }),
                (any, _) => Ok(any),
            }
        })
        .collect()
}

/// Where an item sits: its index path from the top level (indices into `SpecFile::items`,
/// then into each enclosing body) and the `for`/`if` items around it, outermost first.
#[derive(Clone, Debug, Default)]
struct Site<'a> {
    path: Vec<usize>,
    frames: Vec<&'a Item>,
}

/// A base declaration.
struct DeclSite<'a> {
    name: &'a Name,
    site: Site<'a>,
    /// The items of the body it is written in, with their indices.
    body: Vec<(usize, &'a Item)>,
}

impl DeclSite<'_> {
    /// The path of the body the declaration is written in.
    fn container(&self) -> &[usize] {
        &self.site.path[..self.site.path.len() - 1]
    }
}

/// An edge.
struct EdgeSite<'a> {
    edge: &'a Edge,
    site: Site<'a>,
}

/// Every base declaration and edge of a spec with where it sits, and every agent identifier.
struct Sites<'a> {
    bases: Vec<DeclSite<'a>>,
    edges: Vec<EdgeSite<'a>>,
    idents: BTreeSet<String>,
}

impl<'a> Sites<'a> {
    fn of(spec: &'a SpecFile) -> Sites<'a> {
        let mut s = Sites { bases: Vec::new(), edges: Vec::new(), idents: BTreeSet::new() };
        let top: Vec<(usize, &Item)> = spec
            .items
            .iter()
            .enumerate()
            .filter_map(|(i, t)| match t {
                TopItem::Item(item) => Some((i, item)),
                _ => None,
            })
            .collect();
        s.visit_body(&top, &Site::default());
        s
    }

    fn visit_body(&mut self, body: &[(usize, &'a Item)], around: &Site<'a>) {
        for &(i, item) in body {
            let mut path = around.path.clone();
            path.push(i);
            self.visit(item, Site { path, frames: around.frames.clone() }, body);
        }
    }

    fn visit(&mut self, item: &'a Item, site: Site<'a>, body: &[(usize, &'a Item)]) {
        match item {
            Item::Base { name, .. } => {
                self.idents.insert(name.ident.text.clone());
                self.bases.push(DeclSite { name, site, body: body.to_vec() });
            }
            Item::Fixed { name, .. } => {
                self.idents.insert(name.ident.text.clone());
            }
            Item::Manipulator { name, shapes, .. } => {
                self.idents.insert(name.ident.text.clone());
                self.idents.insert(shapes.ident.text.clone());
            }
            Item::Edge(e) => {
                for n in edge_names(e) {
                    self.idents.insert(n.ident.text.clone());
                }
                self.edges.push(EdgeSite { edge: e, site });
            }
            Item::For { body: inner, .. } | Item::If { body: inner, .. } => {
                let inner: Vec<(usize, &Item)> = inner.iter().enumerate().collect();
                let mut frames = site.frames.clone();
                frames.push(item);
                self.visit_body(&inner, &Site { path: site.path, frames });
            }
        }
    }
}

fn edge_names(e: &Edge) -> impl Iterator<Item = &Name> {
    std::iter::once(&e.learner)
        .chain(e.owner.before.iter())
        .chain(std::iter::once(&e.owner.name))
        .chain(e.partner.before.iter())
        .chain(std::iter::once(&e.partner.name))
}

/// The base declaration an edge's learner is, when the text proves it: the edge is written
/// in the declaration's body (at any depth) and names the learner exactly as declared, so in
/// every iteration it names the base that iteration declared.
fn owner_decl(sites: &Sites, e: &EdgeSite) -> Option<usize> {
    sites
        .bases
        .iter()
        .position(|d| e.site.path.starts_with(d.container()) && same_name(d.name, &e.edge.learner))
}

/// The fresh identifier of the manipulators of base identifier `base` (shared by all its
/// declarations): `b_m`, or `b_m_m` if that is taken, and so on.
fn manipulator_ident(base: &str, plans: &[Plan], taken: &mut BTreeSet<String>) -> String {
    if let Some(p) = plans.iter().find(|p| p.decl.name.ident.text == base) {
        return p.manipulator.ident.text.clone();
    }
    let mut m = super::manipulator_name(base);
    while taken.contains(&m) {
        m = super::manipulator_name(&m);
    }
    taken.insert(m.clone());
    m
}

/// The name of the partner-play param: `eps` where the spec has no such name, else the first
/// free `rpg_eps…`; `None` (declare nothing) when `eps` is taken and no base is rewritten.
fn fresh_param(spec: &SpecFile, nothing_rewritten: bool) -> Option<String> {
    let mut used: BTreeSet<String> = BTreeSet::new();
    for top in &spec.items {
        match top {
            TopItem::Param { name, value, .. } => {
                used.insert(name.text.clone());
                used.extend(vars(value).into_iter().map(str::to_string));
            }
            TopItem::Item(item) => item_vars(item, &mut used),
            TopItem::AllowIrrational(_) => {}
        }
    }
    if !used.contains("eps") {
        return Some("eps".to_string());
    }
    if nothing_rewritten {
        return None;
    }
    (0..)
        .map(|i| if i == 0 { "rpg_eps".to_string() } else { format!("rpg_eps{i}") })
        .find(|n| !used.contains(n))
}

fn item_vars(item: &Item, used: &mut BTreeSet<String>) {
    let mut exprs: Vec<&Expr> = Vec::new();
    match item {
        Item::Base { name, .. } | Item::Fixed { name, .. } => exprs.extend(&name.indices),
        Item::Manipulator { name, shapes, .. } => {
            exprs.extend(name.indices.iter().chain(&shapes.indices))
        }
        Item::Edge(e) => {
            exprs.extend(edge_names(e).flat_map(|n| &n.indices));
            exprs.push(&e.weight);
        }
        Item::For { var, from, to, guard, body, .. } => {
            used.insert(var.text.clone());
            exprs.extend([from, to]);
            exprs.extend(guard.iter().flat_map(cond_exprs));
            body.iter().for_each(|i| item_vars(i, used));
        }
        Item::If { cond, body, .. } => {
            exprs.extend(cond_exprs(cond));
            body.iter().for_each(|i| item_vars(i, used));
        }
    }
    used.extend(exprs.into_iter().flat_map(vars).map(str::to_string));
}

fn cond_exprs(c: &Cond) -> Vec<&Expr> {
    match &c.kind {
        CondKind::Compare(_, a, b) => vec![a, b],
        CondKind::Not(x) => cond_exprs(x),
        CondKind::And(cs) | CondKind::Or(cs) => cs.iter().flat_map(cond_exprs).collect(),
    }
}

/// The rewrite of one base declaration.
struct Plan<'a> {
    decl: &'a DeclSite<'a>,
    /// The new manipulator's name: the declaration's, with the fresh identifier.
    manipulator: Name,
    /// Paths of the edges whose learner becomes the manipulator.
    moved: Vec<Vec<usize>>,
    /// The base's best response to its manipulator.
    best: Item,
    /// The partner-play edges, by the path of the edge each stands beside.
    partner_play: Vec<(Vec<usize>, Item)>,
    /// Index (in the declaration's body) of the first item holding one of its edges: the
    /// best response and the partner-play terms are written before it.
    first: usize,
}

/// What a loop iteration knows: the loop variables bound inside the term's own nest (below
/// the base's declaration), and the facts `var ≠ expr` its guards give.
struct Ctx<'a> {
    locals: BTreeSet<&'a str>,
    facts: Vec<(&'a str, &'a Expr)>,
}

impl<'a> Ctx<'a> {
    fn new(frames: &[&'a Item], nest_from: usize) -> Ctx<'a> {
        let mut ctx = Ctx { locals: BTreeSet::new(), facts: Vec::new() };
        for (i, f) in frames.iter().enumerate() {
            match f {
                Item::For { var, from, to, guard, .. } => {
                    if i >= nest_from {
                        ctx.locals.insert(var.text.as_str());
                    }
                    // `for j in x + 1..to`: j < to, and j > x.
                    ctx.facts.push((var.text.as_str(), to));
                    if let ExprKind::Binary(BinOp::Add, x, c) = &from.kind {
                        if matches!(c.kind, ExprKind::Number(c) if c >= 1.0) {
                            ctx.facts.push((var.text.as_str(), x));
                        }
                    }
                    if let Some(g) = guard {
                        facts(g, &mut ctx.facts);
                    }
                }
                Item::If { cond, .. } => facts(cond, &mut ctx.facts),
                _ => {}
            }
        }
        ctx
    }
}

/// `a != b`, `a < b` and `a > b` (alone or in a conjunction) with a variable on one side.
fn facts<'a>(c: &'a Cond, out: &mut Vec<(&'a str, &'a Expr)>) {
    match &c.kind {
        CondKind::Compare(CmpOp::Ne | CmpOp::Lt | CmpOp::Gt, a, b) => {
            for (x, y) in [(a, b), (b, a)] {
                if let ExprKind::Var(v) = &x.kind {
                    out.push((v.as_str(), y));
                }
            }
        }
        CondKind::And(cs) => cs.iter().for_each(|c| facts(c, out)),
        _ => {}
    }
}

/// One partner-play term of a base before merging: the agents it names in a fixed layout
/// (the partner alone, or every name of a mixed term), where it sits, and its seat.
struct Partner<'a> {
    layout: Layout,
    names: Vec<Name>,
    site: &'a Site<'a>,
    ctx: Ctx<'a>,
    /// The seat the base holds (plain terms).
    seat: Option<u8>,
    /// The mixed partner-play edge (mixed terms).
    mixed: Option<Edge>,
}

/// The shape of a partner-play term's key: two keys of different layouts never coincide.
#[derive(Clone, Debug, PartialEq)]
enum Layout {
    Plain,
    Mixed { before: [usize; 2], pin: Option<u8>, count: Option<Count> },
}

fn plan<'a>(
    decl: &'a DeclSite<'a>,
    edges: &[&'a EdgeSite<'a>],
    manipulator_ident: String,
    eps: &str,
) -> Result<Plan<'a>, Fallback> {
    let base = || pretty::name(decl.name);
    let depth = decl.site.frames.len();
    let mut partners: Vec<Partner> = Vec::new();
    // Seats the base holds in its plain terms, with whether the term is in every iteration
    // and the body it is written in.
    let mut seats: Vec<(Option<u8>, bool, &[usize])> = Vec::new();
    for e in edges {
        let ctx = Ctx::new(&e.site.frames, depth);
        let t = e.edge;
        if is_mixed(t) {
            let (layout, edge) = mixed_partner_play(t, decl.name, eps);
            let names = edge_names(&edge).skip(1).cloned().collect();
            partners.push(Partner {
                layout,
                names,
                site: &e.site,
                ctx,
                seat: None,
                mixed: Some(edge),
            });
            continue;
        }
        let me = decl.name;
        let is = |n: &Name| -> Result<bool, Fallback> {
            if same_name(n, me) {
                Ok(true)
            } else if distinct_name(n, &ctx, me, &ctx, true) {
                Ok(false)
            } else {
                Err(Fallback::Undecided { learner: base() })
            }
        };
        let pin = owner_pin(t);
        let (with, seat) = if is(&t.owner.name)? {
            let seat = match pin {
                Some(s) if !is(&t.partner.name)? => Some(s),
                _ => None,
            };
            (&t.partner.name, seat)
        } else if is(&t.partner.name)? {
            (&t.owner.name, pin.map(|s| 1 - s))
        } else {
            continue;
        };
        seats.push((seat, e.site.frames.len() == depth, &e.site.path[..e.site.path.len() - 1]));
        partners.push(Partner {
            layout: Layout::Plain,
            names: vec![with.clone()],
            site: &e.site,
            ctx,
            seat,
            mixed: None,
        });
    }
    let partners = merge_siblings(partners);
    let mut k = Poly::constant(0.0);
    for (i, p) in partners.iter().enumerate() {
        let nest = &p.site.frames[depth..];
        k = k.add(
            &count(&decl.site.frames, nest).map_err(|why| Fallback::Count { base: base(), why })?,
        );
        let injective = nest.iter().all(|f| match f {
            Item::For { var, .. } => p.names.iter().any(|n| {
                n.indices.iter().any(|x| matches!(&x.kind, ExprKind::Var(v) if *v == var.text))
            }),
            _ => true,
        });
        let apart = |q: &Partner| {
            p.layout != q.layout
                || p.names
                    .iter()
                    .zip(&q.names)
                    .any(|(a, b)| distinct_name(a, &p.ctx, b, &q.ctx, false))
        };
        if !injective || !partners[i + 1..].iter().all(apart) {
            return Err(Fallback::Overlap { base: base() });
        }
    }
    let best_seat = best_response_seat(&seats).ok_or_else(|| Fallback::Seat { base: base() })?;
    let mut manipulator = decl.name.clone();
    manipulator.ident = ident(&manipulator_ident);
    let one_minus = |k: Expr| Expr::binary(BinOp::Sub, Expr::number(1.0), k);
    let weight = match k.as_constant() {
        Some(1.0) => one_minus(Expr::var(eps)),
        _ => one_minus(Expr::binary(BinOp::Mul, k.to_expr(), Expr::var(eps))),
    };
    let best = Item::Edge(plain(decl.name, best_seat, &manipulator, weight));
    let partner_play = partners
        .iter()
        .map(|p| {
            let edge = match &p.mixed {
                Some(m) => m.clone(),
                None => plain(decl.name, p.seat, &p.names[0], Expr::var(eps)),
            };
            (p.site.path.clone(), Item::Edge(edge))
        })
        .collect();
    let container = decl.container().len();
    let first = edges.iter().map(|e| e.site.path[container]).min().unwrap_or(0);
    Ok(Plan {
        decl,
        manipulator,
        moved: edges.iter().map(|e| e.site.path.clone()).collect(),
        best,
        partner_play,
        first,
    })
}

/// Plain partner terms written side by side (in the same body) with the same partner are
/// one partner, as the expanded transform counts them: unpinned if their seats differ. Equal
/// mixed partner-play terms side by side are one term.
fn merge_siblings(partners: Vec<Partner>) -> Vec<Partner> {
    let mut out: Vec<Partner> = Vec::new();
    for p in partners {
        let body = &p.site.path[..p.site.path.len() - 1];
        let twin = out.iter_mut().find(|q| {
            q.site.path[..q.site.path.len() - 1] == *body
                && q.layout == p.layout
                && q.names.len() == p.names.len()
                && q.names.iter().zip(&p.names).all(|(a, b)| same_name(a, b))
                && q.mixed.as_ref().map(cleared) == p.mixed.as_ref().map(cleared)
        });
        match twin {
            Some(q) if q.seat != p.seat => q.seat = None,
            Some(_) => {}
            None => out.push(p),
        }
    }
    out
}

fn cleared(e: &Edge) -> Edge {
    let mut item = Item::Edge(e.clone());
    item.clear_spans();
    match item {
        Item::Edge(e) => e,
        _ => e.clone(),
    }
}

/// The seat of the best response, as the expanded transform picks it: the one seat the base
/// holds in all its plain partner terms, else unpinned. `None` when that depends on which
/// terms the params let exist. Each seat comes with whether its term exists in every
/// iteration and the path of the body it is written in (terms of one body exist together).
fn best_response_seat(seats: &[(Option<u8>, bool, &[usize])]) -> Option<Option<u8>> {
    let all: BTreeSet<Option<u8>> = seats.iter().map(|(s, ..)| *s).collect();
    let always: BTreeSet<Option<u8>> =
        seats.iter().filter(|(_, always, _)| *always).map(|(s, ..)| *s).collect();
    // Unpinned whichever terms exist: each body that has terms has an unpinned one or two seats.
    let every_body_mixes = seats.iter().all(|(_, _, body)| {
        let here: BTreeSet<Option<u8>> =
            seats.iter().filter(|(_, _, b)| b == body).map(|(s, ..)| *s).collect();
        here.contains(&None) || here.len() >= 2
    });
    if always.contains(&None) || always.len() >= 2 || every_body_mixes {
        return Some(None);
    }
    match (always.iter().next(), all.len()) {
        (Some(&s), 1) => Some(s),
        _ => None,
    }
}

fn is_mixed(e: &Edge) -> bool {
    !e.owner.before.is_empty() || !e.partner.before.is_empty()
}

/// The seat the owner is pinned to, from either pin (as the graph's seating reads them).
fn owner_pin(e: &Edge) -> Option<u8> {
    match (&e.owner.pin, &e.partner.pin) {
        (Some(o), _) => Some(o.value),
        (None, Some(p)) => Some(1 - p.value),
        (None, None) => None,
    }
}

/// The base's partner-play term for mixed term `t`: `t`'s episodes with the base playing the
/// counted part of the owner's seat, weight eps (as `super::mixed_partner_play`).
fn mixed_partner_play(t: &Edge, base: &Name, eps: &str) -> (Layout, Edge) {
    let mut owner = Seat { before: t.owner.before.clone(), name: t.owner.name.clone(), pin: None };
    match t.count.as_ref().map(|c| c.value) {
        Some(Count::Before) if !owner.before.is_empty() => owner.before = vec![base.clone()],
        _ => owner.name = base.clone(),
    }
    let pin = owner_pin(t);
    owner.pin = pin.map(|value| Spanned { value, span: Span::default() });
    let partner =
        Seat { before: t.partner.before.clone(), name: t.partner.name.clone(), pin: None };
    let layout = Layout::Mixed {
        before: [owner.before.len(), partner.before.len()],
        pin,
        count: t.count.as_ref().map(|c| c.value),
    };
    let edge = Edge {
        learner: base.clone(),
        owner,
        partner,
        count: t.count.clone(),
        weight: Expr::var(eps),
        span: Span::default(),
    };
    (layout, edge)
}

/// `learner -> (learner[@pin], partner) : weight`.
fn plain(learner: &Name, pin: Option<u8>, partner: &Name, weight: Expr) -> Edge {
    Edge {
        learner: learner.clone(),
        owner: Seat {
            before: Vec::new(),
            name: learner.clone(),
            pin: pin.map(|value| Spanned { value, span: Span::default() }),
        },
        partner: Seat { before: Vec::new(), name: partner.clone(), pin: None },
        count: None,
        weight,
        span: Span::default(),
    }
}

/// The number of iterations of `nest` (the loops between a base's declaration and one of
/// its terms) per base, as a polynomial in params and the declaration's loop variables.
/// `outer` are the loops around the declaration. Each loop's count must be provably
/// `to - from` (its range is never reversed) less what its guard leaves out, and may not
/// depend on the nest's own variables.
fn count(outer: &[&Item], nest: &[&Item]) -> Result<Poly, &'static str> {
    let nest_vars: BTreeSet<&str> = nest
        .iter()
        .filter_map(|f| match f {
            Item::For { var, .. } => Some(var.text.as_str()),
            _ => None,
        })
        .collect();
    let mut total = Poly::constant(1.0);
    for (i, f) in nest.iter().enumerate() {
        let Item::For { var, from, to, guard, .. } = f else {
            return Err("an `if` around a term makes their number depend on the iteration");
        };
        let around: Vec<(&str, &Expr, &Expr)> = outer
            .iter()
            .chain(&nest[..i])
            .filter_map(|f| match f {
                Item::For { var, from, to, .. } => Some((var.text.as_str(), from, to)),
                _ => None,
            })
            .collect();
        let mut level = match (closed(from), closed(to)) {
            (Some(a), Some(b)) => Poly::constant((b - a).max(0.0)),
            _ if never_reversed(&around, from, to) => Poly::of(to).sub(&Poly::of(from)),
            _ => return Err("a loop range around a term may be empty in some iterations"),
        };
        if let Some(g) = guard {
            let left_out = left_out(&around, &var.text, from, to, g)
                .ok_or("a loop guard other than `j != i` around a term")?;
            level = level.sub(&Poly::constant(left_out));
        }
        if level.vars().iter().any(|v| nest_vars.contains(v.as_str())) {
            return Err("a loop range depends on an outer loop between the base and its term");
        }
        total = total.mul(&level);
    }
    Ok(total)
}

/// Whether `from..to` is provably not reversed (so that it runs `to - from` times): a loop
/// outside every loop (where a reversed range is an error), the same range as a loop around
/// it (which runs, so the range is not empty), `v..to` and `v + 1..to` inside
/// `for v in _..to`, or `from..v` inside `for v in from.._`.
fn never_reversed(around: &[(&str, &Expr, &Expr)], from: &Expr, to: &Expr) -> bool {
    if around.is_empty() {
        return true;
    }
    let up_to_v = |v: &str| matches!(&to.kind, ExprKind::Var(x) if x == v);
    around.iter().any(|(v, a, b)| {
        (up_to_v(v) && same_expr(a, from))
            || same_expr(b, to) && {
                let from_v = match &from.kind {
                    ExprKind::Var(x) => x == v,
                    ExprKind::Binary(BinOp::Add, x, one) => {
                        matches!(&x.kind, ExprKind::Var(x) if x == v)
                            && matches!(one.kind, ExprKind::Number(c) if c == 1.0)
                    }
                    _ => false,
                };
                from_v || same_expr(a, from)
            }
    })
}

/// How many of `from..to`'s iterations guard `g` leaves out, when the text proves it: for
/// `j != x`, one when `x` is the variable of a loop around it over the same range (so
/// `x` is in the range), or the count itself when everything is a number.
fn left_out(
    around: &[(&str, &Expr, &Expr)],
    var: &str,
    from: &Expr,
    to: &Expr,
    g: &Cond,
) -> Option<f64> {
    let CondKind::Compare(CmpOp::Ne, a, b) = &g.kind else { return None };
    let other = match (&a.kind, &b.kind) {
        (ExprKind::Var(v), _) if v == var => b,
        (_, ExprKind::Var(v)) if v == var => a,
        _ => return None,
    };
    if vars(other).contains(var) {
        return None;
    }
    if let (Some(x), Some(lo), Some(hi)) = (closed(other), closed(from), closed(to)) {
        return Some(if x.fract() == 0.0 && lo <= x && x < hi { 1.0 } else { 0.0 });
    }
    let ExprKind::Var(x) = &other.kind else { return None };
    around.iter().any(|(v, a, b)| v == x && same_expr(a, from) && same_expr(b, to)).then_some(1.0)
}

/// Whether two names are the same text (so the same agent, in one iteration).
fn same_name(a: &Name, b: &Name) -> bool {
    a.ident.text == b.ident.text
        && a.indices.len() == b.indices.len()
        && a.indices.iter().zip(&b.indices).all(|(x, y)| same_expr(x, y))
}

fn same_expr(a: &Expr, b: &Expr) -> bool {
    match (&a.kind, &b.kind) {
        (ExprKind::Number(x), ExprKind::Number(y)) => x == y,
        (ExprKind::Var(x), ExprKind::Var(y)) => x == y,
        (ExprKind::Neg(x), ExprKind::Neg(y)) => same_expr(x, y),
        (ExprKind::Binary(o, a1, b1), ExprKind::Binary(p, a2, b2)) => {
            o == p && same_expr(a1, a2) && same_expr(b1, b2)
        }
        _ => false,
    }
}

/// Whether names `a` (in `ca`) and `b` (in `cb`) differ in every iteration: other
/// identifiers, other numbers of indices, or one index pair that differs (two different
/// numbers, or `j` and `x` where a guard says `j != x`). With `same` both are in one
/// iteration of one term; else in any two iterations of two terms of the same base, where
/// only variables outside both terms' own loops have the same value.
fn distinct_name(a: &Name, ca: &Ctx, b: &Name, cb: &Ctx, same: bool) -> bool {
    a.ident.text != b.ident.text
        || a.indices.len() != b.indices.len()
        || a.indices.iter().zip(&b.indices).any(|(x, y)| {
            matches!((closed(x), closed(y)), (Some(u), Some(v)) if u != v)
                || guarded_apart(x, ca, y, cb, same)
                || guarded_apart(y, cb, x, ca, same)
        })
}

/// `x` is a variable `j` and a guard in `cx` says `j != y`, with `y` meaning the same in
/// both iterations.
fn guarded_apart(x: &Expr, cx: &Ctx, y: &Expr, cy: &Ctx, same: bool) -> bool {
    let ExprKind::Var(j) = &x.kind else { return false };
    let shared = same || vars(y).iter().all(|v| !cx.locals.contains(v) && !cy.locals.contains(v));
    shared && cx.facts.iter().any(|(v, e)| v == j && same_expr(e, y))
}

/// The value of an expression without variables.
fn closed(e: &Expr) -> Option<f64> {
    Some(match &e.kind {
        ExprKind::Number(v) => *v,
        ExprKind::Var(_) => return None,
        ExprKind::Neg(x) => -closed(x)?,
        ExprKind::Binary(op, a, b) => {
            let (a, b) = (closed(a)?, closed(b)?);
            match op {
                BinOp::Add => a + b,
                BinOp::Sub => a - b,
                BinOp::Mul => a * b,
                BinOp::Div => a / b,
            }
        }
    })
}

/// The output spec: the input with `allow irrational` dropped, the `--set` params given as
/// their defaults, the partner-play param after the params, and each plan applied where its
/// declaration and edges are written.
fn output(
    spec: &SpecFile,
    plans: &[Plan],
    eps: f64,
    eps_name: Option<String>,
    sets: &[(String, f64)],
) -> SpecFile {
    let mut items: Vec<TopItem> = Vec::new();
    let last_param = spec.items.iter().rposition(|t| matches!(t, TopItem::Param { .. }));
    let eps_item = eps_name.map(|n| TopItem::Param {
        name: ident(&n),
        value: Expr::number(eps),
        span: Span::default(),
    });
    let mut eps_item = eps_item;
    if last_param.is_none() {
        items.extend(eps_item.take());
    }
    for (i, top) in spec.items.iter().enumerate() {
        match top {
            TopItem::AllowIrrational(_) => {}
            TopItem::Param { name, value, span } => {
                let value = match sets.iter().rev().find(|(k, _)| *k == name.text) {
                    Some((_, v)) => super::weight_expr(*v),
                    None => value.clone(),
                };
                items.push(TopItem::Param { name: name.clone(), value, span: *span });
            }
            TopItem::Item(item) => {
                items.extend(rewrite(item, vec![i], plans).into_iter().map(TopItem::Item))
            }
        }
        if Some(i) == last_param {
            items.extend(eps_item.take());
        }
    }
    let title = if spec.title.as_ref().is_none_or(|t| t.value.is_empty()) {
        "rationalized".to_string()
    } else {
        format!("{}, rationalized", spec.title.as_ref().map_or("", |t| t.value.as_str()))
    };
    SpecFile {
        name: ident(&format!("{}_rpg", spec.name.text)),
        title: Some(Spanned { value: title, span: Span::default() }),
        items,
    }
}

/// Item `item` at `path` in the output: a rewritten base followed by its manipulator, a moved
/// edge with the manipulator as learner, loops and guards with their bodies rewritten; and,
/// before the first item holding a rewritten base's edges, that base's best response and
/// partner-play terms.
fn rewrite(item: &Item, path: Vec<usize>, plans: &[Plan]) -> Vec<Item> {
    let mut out: Vec<Item> = Vec::new();
    let (body_path, index) = path.split_at(path.len() - 1);
    for p in plans.iter().filter(|p| p.decl.container() == body_path && p.first == index[0]) {
        out.push(p.best.clone());
        out.extend(project(&p.decl.body, body_path, &p.partner_play));
    }
    match item {
        Item::Base { .. } => {
            out.push(item.clone());
            if let Some(p) = plans.iter().find(|p| p.decl.site.path == path) {
                out.push(Item::Manipulator {
                    name: p.manipulator.clone(),
                    shapes: p.decl.name.clone(),
                    span: Span::default(),
                });
            }
        }
        Item::Edge(e) => {
            let mut e = e.clone();
            if let Some(p) = plans.iter().find(|p| p.moved.contains(&path)) {
                e.learner.ident = p.manipulator.ident.clone();
            }
            out.push(Item::Edge(e));
        }
        Item::For { var, from, to, guard, body, span } => out.push(Item::For {
            var: var.clone(),
            from: from.clone(),
            to: to.clone(),
            guard: guard.clone(),
            body: rewrite_body(body, &path, plans),
            span: *span,
        }),
        Item::If { cond, body, span } => out.push(Item::If {
            cond: cond.clone(),
            body: rewrite_body(body, &path, plans),
            span: *span,
        }),
        Item::Fixed { .. } | Item::Manipulator { .. } => out.push(item.clone()),
    }
    out
}

fn rewrite_body(body: &[Item], path: &[usize], plans: &[Plan]) -> Vec<Item> {
    body.iter()
        .enumerate()
        .flat_map(|(i, item)| {
            let mut p = path.to_vec();
            p.push(i);
            rewrite(item, p, plans)
        })
        .collect()
}

/// The partner-play terms `pp` (by the path of the edge each stands beside) among `items`
/// (the body at `prefix`), in copies of the loops and guards around those edges.
fn project(items: &[(usize, &Item)], prefix: &[usize], pp: &[(Vec<usize>, Item)]) -> Vec<Item> {
    let mut out = Vec::new();
    for &(i, item) in items {
        let mut path = prefix.to_vec();
        path.push(i);
        let inner = |body: &[Item]| {
            let body: Vec<(usize, &Item)> = body.iter().enumerate().collect();
            project(&body, &path, pp)
        };
        match item {
            Item::Edge(_) => {
                out.extend(pp.iter().filter(|(p, _)| *p == path).map(|(_, e)| e.clone()))
            }
            Item::For { var, from, to, guard, body, span } => {
                let body = inner(body);
                if !body.is_empty() {
                    out.push(Item::For {
                        var: var.clone(),
                        from: from.clone(),
                        to: to.clone(),
                        guard: guard.clone(),
                        body,
                        span: *span,
                    });
                }
            }
            Item::If { cond, body, span } => {
                let body = inner(body);
                if !body.is_empty() {
                    out.push(Item::If { cond: cond.clone(), body, span: *span });
                }
            }
            Item::Base { .. } | Item::Fixed { .. } | Item::Manipulator { .. } => {}
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{expand, parse};

    fn kept(src: &str) -> Result<Kept, Fallback> {
        let spec = parse(src).expect("parses");
        let (ex, problems) = expand(&spec, &[]);
        assert!(problems.is_empty(), "{problems:?}");
        let (alg, _) = Algorithm::build(&ex);
        rationalize(&spec, &alg, 0.1, &[])
    }

    fn param_expr(text: &str) -> Expr {
        let spec = parse(&format!("algorithm a\nparam x = {text}")).expect("parses");
        match &spec.items[0] {
            TopItem::Param { value, .. } => value.clone(),
            _ => unreachable!("one param"),
        }
    }

    #[test]
    fn counts_print_as_a_person_writes_them() {
        let print = |text: &str| pretty::expr(&Poly::of(&param_expr(text)).to_expr());
        assert_eq!(print("k + 1 + k"), "1 + 2 * k");
        assert_eq!(print("1 + (n - 1)"), "n");
        assert_eq!(print("n - (i + 1) + 1"), "n - i");
        assert_eq!(print("(n - 1) * n + 1"), "1 + n * n - n");
        assert_eq!(print("n / 2 - 1"), "n / 2 - 1");
        assert_eq!(print("i - i"), "0");
    }

    #[test]
    fn the_best_response_seat_is_the_one_seat_or_unpinned() {
        let top: &[usize] = &[];
        let inner: &[usize] = &[3];
        assert_eq!(best_response_seat(&[]), Some(None));
        assert_eq!(best_response_seat(&[(Some(1), true, top)]), Some(Some(1)));
        assert_eq!(
            best_response_seat(&[(Some(1), true, top), (Some(1), false, inner)]),
            Some(Some(1))
        );
        assert_eq!(best_response_seat(&[(Some(1), true, top), (Some(0), true, top)]), Some(None));
        // Siblings with two seats: unpinned whenever they exist, and unpinned without them.
        assert_eq!(
            best_response_seat(&[(Some(1), false, inner), (Some(0), false, inner)]),
            Some(None)
        );
        // Pinned while the loop runs, unpinned when it runs no iteration.
        assert_eq!(best_response_seat(&[(Some(1), false, inner)]), None);
        assert_eq!(best_response_seat(&[(Some(1), true, top), (Some(0), false, inner)]), None);
    }

    #[test]
    fn ranges_count_only_where_they_are_provably_not_reversed() {
        let with_inner = |range: &str| {
            kept(&format!(
                "algorithm a\nallow irrational\nparam n = 3\nparam m = 2\nfixed x[9]\n\
                 for i in 0..n {{\n base b[i]\n b[i] -> (b[i], b[i]) : -1\n\
                 for j in {range} {{ b[i] -> (b[i], x[j]) : 1 }}\n}}\n"
            ))
        };
        let weight = |k: Kept| {
            let text = pretty::pretty(&k.spec);
            text.lines().find(|l| l.contains("b_m[i]) :")).map(str::to_string).unwrap_or(text)
        };
        // Outside every loop a reversed range is an error, inside it only runs no iteration.
        assert!(weight(with_inner("0..n").expect("kept")).ends_with(": 1 - (1 + n) * eps"));
        assert!(weight(with_inner("i + 1..n").expect("kept")).ends_with(": 1 - (n - i) * eps"));
        assert!(weight(with_inner("0..i").expect("kept")).ends_with(": 1 - (1 + i) * eps"));
        assert!(weight(with_inner("2..5").expect("kept")).ends_with(": 1 - 4 * eps"));
        assert!(matches!(with_inner("0..m"), Err(Fallback::Count { .. })));
        assert!(matches!(with_inner("n..i"), Err(Fallback::Count { .. })));
    }

    #[test]
    fn the_partner_param_avoids_the_specs_own_names() {
        let k =
            kept("algorithm a\nallow irrational\nparam eps = 0.2\nbase b\nb -> (b, b) : -eps\n")
                .expect("kept");
        let text = pretty::pretty(&k.spec);
        assert!(text.contains("param rpg_eps = 0.1") && text.contains("1 - rpg_eps"), "{text}");
        assert!(text.contains("b_m -> (b, b) : -eps"), "{text}");
    }
}
