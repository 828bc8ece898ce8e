//! Expansion: evaluates params (with `--set` overrides), unrolls `for` loops, applies `if`
//! guards and resolves indexed names, giving the flat list of agent declarations and terms
//! that the graph stage builds on. Every result keeps the span it came from.

use std::collections::BTreeMap;

use super::ast::*;
use crate::diag::{did_you_mean, Code, Problem, Span};

/// Most declarations, edges and loop iterations one file may expand to.
pub(crate) const MAX_EXPANDED: usize = 10_000;

/// What a declaration declares.
#[derive(Clone, Debug, PartialEq)]
pub enum DeclKind {
    /// `base`.
    Base,
    /// `manipulator NAME shapes TARGET`.
    Manipulator {
        /// Expanded name of the shaped agent.
        shapes: String,
        /// Where that name was written.
        shapes_span: Span,
    },
    /// `fixed`.
    Fixed,
}

/// One declared agent after expansion.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentDecl {
    /// Expanded name, e.g. `b[0]`.
    pub name: String,
    /// Its kind.
    pub kind: DeclKind,
    /// The name as written.
    pub span: Span,
}

/// An agent named in a term's pair.
#[derive(Clone, Debug, PartialEq)]
pub struct SeatRef {
    /// Expanded name.
    pub name: String,
    /// Where it was written.
    pub span: Span,
    /// Seat pin, if any.
    pub pin: Option<u8>,
    /// Expanded names (with spans) of the agents that play the seat before the switch step;
    /// empty when the seat has no switch.
    pub before: Vec<(String, Span)>,
}

/// One term `learner -> (owner, partner) : weight` after expansion.
#[derive(Clone, Debug, PartialEq)]
pub struct TermDecl {
    /// Expanded learner name.
    pub learner: String,
    /// Where it was written.
    pub learner_span: Span,
    /// Whose return.
    pub owner: SeatRef,
    /// The partner.
    pub partner: SeatRef,
    /// `before` or `after` the switch step, with where it was written.
    pub count: Option<(Count, Span)>,
    /// Evaluated weight (may be non-finite; the graph checks report that).
    pub weight: f64,
    /// The weight expression.
    pub weight_span: Span,
    /// The whole edge.
    pub span: Span,
}

/// An outermost `for` loop that ran no iteration (its range `from..to` is empty), kept so
/// that a spec that expands to nothing can say which loop and which bounds did it.
#[derive(Clone, Debug, PartialEq)]
pub struct EmptyLoop {
    /// The range `from..to` as written.
    pub span: Span,
    /// The evaluated first bound.
    pub from: i64,
    /// The evaluated end bound (exclusive).
    pub to: i64,
}

/// A spec with params evaluated and loops unrolled.
#[derive(Clone, Debug, PartialEq)]
pub struct Expanded {
    /// `algorithm NAME`.
    pub algorithm: String,
    /// Where that name was written.
    pub name_span: Span,
    /// The title, empty when absent.
    pub title: String,
    /// Final param values, after `--set`.
    pub params: BTreeMap<String, f64>,
    /// Params in declaration order, with the span of their name.
    pub param_order: Vec<(String, Span)>,
    /// Where `allow irrational` was written, if it was.
    pub allow_irrational: Option<Span>,
    /// Agents in declaration order.
    pub agents: Vec<AgentDecl>,
    /// Terms in source order.
    pub terms: Vec<TermDecl>,
    /// Learners of edges left out because of an error already reported, so that later
    /// checks do not also call those agents untrained.
    pub dropped_learners: Vec<String>,
    /// Outermost loops whose range was empty, in source order.
    pub empty_loops: Vec<EmptyLoop>,
    /// Whether an error left declarations or edges out (later checks then do not call
    /// the spec empty).
    pub incomplete: bool,
}

/// Expands `spec` with the `--set` overrides. Returns the expansion (best effort, usable for
/// further checks) and the problems found on the way.
pub fn expand(spec: &SpecFile, sets: &[(String, f64)]) -> (Expanded, Vec<Problem>) {
    let mut ex = Expander {
        out: Expanded {
            algorithm: spec.name.text.clone(),
            name_span: spec.name.span,
            title: spec.title.as_ref().map(|t| t.value.clone()).unwrap_or_default(),
            params: BTreeMap::new(),
            param_order: Vec::new(),
            allow_irrational: None,
            agents: Vec::new(),
            terms: Vec::new(),
            dropped_learners: Vec::new(),
            empty_loops: Vec::new(),
            incomplete: false,
        },
        problems: Vec::new(),
        scope: Vec::new(),
        budget: MAX_EXPANDED,
        budget_reported: false,
    };
    let overrides: BTreeMap<&str, f64> = sets.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    for item in &spec.items {
        match item {
            TopItem::AllowIrrational(span) => {
                ex.out.allow_irrational.get_or_insert(*span);
            }
            TopItem::Param { name, value, .. } => ex.param(name, value, &overrides),
            TopItem::Item(_) => {}
        }
    }
    let declared: Vec<String> = ex.out.param_order.iter().map(|(n, _)| n.clone()).collect();
    for (key, _) in sets {
        if !ex.out.params.contains_key(key) {
            let mut p = Problem::unlocated(
                Code::UnknownParam,
                format!("`--set {key}=…` names no param of this spec"),
            );
            p.help = Some(match did_you_mean(key, declared.iter().map(String::as_str)) {
                Some(s) => format!("did you mean `{s}`?"),
                None if declared.is_empty() => "this spec declares no params".to_string(),
                None => format!("its params are: {}", declared.join(", ")),
            });
            ex.problems.push(p);
        }
    }
    for item in &spec.items {
        if let TopItem::Item(item) = item {
            ex.item(item);
        }
    }
    ex.out.incomplete = ex.problems.iter().any(Problem::is_error);
    (ex.out, ex.problems)
}

struct Expander {
    out: Expanded,
    problems: Vec<Problem>,
    /// Loop variables, innermost last.
    scope: Vec<(String, f64)>,
    budget: usize,
    budget_reported: bool,
}

impl Expander {
    fn param(&mut self, name: &Ident, value: &Expr, overrides: &BTreeMap<&str, f64>) {
        if let Some((_, first)) = self.out.param_order.iter().find(|(n, _)| *n == name.text) {
            let first = *first;
            self.problems.push(
                Problem::error(
                    Code::DuplicateParam,
                    format!("param `{}` is declared twice", name.text),
                    name.span,
                    "declared again here",
                )
                .with_label(first, "first declared here")
                .with_help("rename one of them, or delete the second"),
            );
            return;
        }
        // The default is evaluated even when overridden, so that errors in it are still reported.
        let default = self.eval(value);
        let v = overrides.get(name.text.as_str()).copied().or(default).unwrap_or(f64::NAN);
        self.out.params.insert(name.text.clone(), v);
        self.out.param_order.push((name.text.clone(), name.span));
    }

    fn spend(&mut self, span: Span) -> bool {
        if self.budget == 0 {
            if !self.budget_reported {
                self.budget_reported = true;
                self.problems.push(
                    Problem::error(
                        Code::ExpansionLimit,
                        format!("the spec expands to more than {MAX_EXPANDED} agents, terms and loop iterations"),
                        span,
                        "the limit was reached here",
                    )
                    .with_help("check the loop bounds; algorithms have a handful of agents"),
                );
            }
            return false;
        }
        self.budget -= 1;
        true
    }

    fn item(&mut self, item: &Item) {
        match item {
            Item::Base { name, span } => self.declare(name, DeclKind::Base, *span),
            Item::Fixed { name, span } => self.declare(name, DeclKind::Fixed, *span),
            Item::Manipulator { name, shapes, span } => {
                if let Some(target) = self.name(shapes) {
                    self.declare(
                        name,
                        DeclKind::Manipulator { shapes: target, shapes_span: shapes.span },
                        *span,
                    );
                }
            }
            Item::For { var, from, to, guard, body, .. } => {
                self.for_loop(var, from, to, guard.as_ref(), body)
            }
            Item::If { cond, body, .. } => {
                if self.cond(cond) == Some(true) {
                    for i in body {
                        self.item(i);
                    }
                }
            }
            Item::Edge(e) => self.edge(e),
        }
    }

    fn declare(&mut self, name: &Name, kind: DeclKind, span: Span) {
        if !self.spend(span) {
            return;
        }
        if let Some(n) = self.name(name) {
            self.out.agents.push(AgentDecl { name: n, kind, span: name.span });
        }
    }

    fn for_loop(
        &mut self,
        var: &Ident,
        from: &Expr,
        to: &Expr,
        guard: Option<&Cond>,
        body: &[Item],
    ) {
        if self.scope.iter().any(|(n, _)| *n == var.text) || self.out.params.contains_key(&var.text)
        {
            self.problems.push(
                Problem::error(
                    Code::ShadowedName,
                    format!("loop variable `{}` hides a param or an outer loop variable", var.text),
                    var.span,
                    "already defined",
                )
                .with_help("give the loop variable a name of its own"),
            );
            return;
        }
        let (Some(a), Some(b)) = (self.bound(from), self.bound(to)) else { return };
        if self.scope.is_empty() && a >= b {
            self.empty_range(from.span.join(to.span), a, b);
        }
        for k in a..b {
            if !self.spend(var.span) {
                return;
            }
            self.scope.push((var.text.clone(), k as f64));
            if guard.is_none_or(|g| self.cond(g) == Some(true)) {
                for i in body {
                    self.item(i);
                }
            }
            self.scope.pop();
        }
    }

    /// Records an outermost loop that runs no iteration; a reversed range is an error (an
    /// inner loop may be empty by design, e.g. `for j in i + 1..n` at the last `i`).
    fn empty_range(&mut self, span: Span, from: i64, to: i64) {
        self.out.empty_loops.push(EmptyLoop { span, from, to });
        if from > to {
            self.problems.push(
                Problem::error(
                    Code::ReversedRange,
                    format!("the loop range {from}..{to} is reversed: the loop runs no iteration"),
                    span,
                    format!("{from}..{to}"),
                )
                .with_help(format!(
                    "ranges count up from the first bound to one before the second; with these params \
                     ({}) the loop makes nothing: give the bounds values with first < second",
                    self.params_text()
                )),
            );
        }
    }

    /// `n = 2, eps = 0.1`, or `none`.
    fn params_text(&self) -> String {
        if self.out.params.is_empty() {
            return "none".to_string();
        }
        self.out.params.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", ")
    }

    fn bound(&mut self, e: &Expr) -> Option<i64> {
        let v = self.eval(e)?;
        if v.is_finite() && v.fract() == 0.0 && v.abs() <= 1e9 {
            Some(v as i64)
        } else {
            self.problems.push(
                Problem::error(
                    Code::Range,
                    format!("loop bound evaluates to {v}, not an integer"),
                    e.span,
                    "not an integer",
                )
                .with_help("loop bounds must be whole numbers, e.g. `0..n` with `param n = 3`"),
            );
            None
        }
    }

    fn name(&mut self, name: &Name) -> Option<String> {
        let mut s = name.ident.text.clone();
        for idx in &name.indices {
            let v = self.eval(idx)?;
            if v.is_finite() && v.fract() == 0.0 && (0.0..=1e9).contains(&v) {
                s.push_str(&format!("[{}]", v as i64));
            } else {
                self.problems.push(
                    Problem::error(
                        Code::Index,
                        format!("index evaluates to {v}, not a non-negative integer"),
                        idx.span,
                        "bad index",
                    )
                    .with_help("indices are whole numbers ≥ 0, usually a loop variable"),
                );
                return None;
            }
        }
        Some(s)
    }

    fn edge(&mut self, e: &Edge) {
        if !self.spend(e.span) {
            return;
        }
        let learner = self.name(&e.learner);
        let owner = self.seat(&e.owner);
        let partner = self.seat(&e.partner);
        let weight = self.eval(&e.weight);
        if let Some(l) = &learner {
            if owner.is_none() || partner.is_none() || weight.is_none() {
                self.out.dropped_learners.push(l.clone());
            }
        }
        if let (Some(learner), Some(owner), Some(partner), Some(weight)) =
            (learner, owner, partner, weight)
        {
            self.out.terms.push(TermDecl {
                learner,
                learner_span: e.learner.span,
                owner,
                partner,
                count: e.count.as_ref().map(|c| (c.value, c.span)),
                weight,
                weight_span: e.weight.span,
                span: e.span,
            });
        }
    }

    fn seat(&mut self, seat: &Seat) -> Option<SeatRef> {
        let mut before = Vec::with_capacity(seat.before.len());
        for n in &seat.before {
            before.push((self.name(n)?, n.span));
        }
        let name = self.name(&seat.name)?;
        Some(SeatRef {
            name,
            span: seat.name.span,
            pin: seat.pin.as_ref().map(|p| p.value),
            before,
        })
    }

    fn lookup(&self, var: &str) -> Option<f64> {
        self.scope
            .iter()
            .rev()
            .find(|(n, _)| n == var)
            .map(|(_, v)| *v)
            .or_else(|| self.out.params.get(var).copied())
    }

    /// Evaluates an expression; `None` after reporting an unknown name.
    fn eval(&mut self, e: &Expr) -> Option<f64> {
        Some(match &e.kind {
            ExprKind::Number(v) => *v,
            ExprKind::Var(v) => match self.lookup(v) {
                Some(x) => x,
                None => {
                    let known: Vec<&str> = self
                        .scope
                        .iter()
                        .map(|(n, _)| n.as_str())
                        .chain(self.out.params.keys().map(String::as_str))
                        .collect();
                    let help = match did_you_mean(v, known.iter().copied()) {
                        Some(s) => format!("did you mean `{s}`?"),
                        None => {
                            "declare it with `param NAME = VALUE` before its first use".to_string()
                        }
                    };
                    let problem = Problem::error(
                        Code::UnknownParam,
                        format!("`{v}` is not a param or loop variable"),
                        e.span,
                        "unknown name",
                    )
                    .with_help(help);
                    self.problems.push(problem);
                    return None;
                }
            },
            ExprKind::Neg(x) => -self.eval(x)?,
            ExprKind::Binary(op, a, b) => {
                let (a, b) = (self.eval(a), self.eval(b));
                let (a, b) = (a?, b?);
                match op {
                    BinOp::Add => a + b,
                    BinOp::Sub => a - b,
                    BinOp::Mul => a * b,
                    BinOp::Div => a / b,
                }
            }
        })
    }

    fn cond(&mut self, c: &Cond) -> Option<bool> {
        Some(match &c.kind {
            CondKind::Compare(op, a, b) => {
                let (a, b) = (self.eval(a), self.eval(b));
                let (a, b) = (a?, b?);
                match op {
                    CmpOp::Eq => a == b,
                    CmpOp::Ne => a != b,
                    CmpOp::Lt => a < b,
                    CmpOp::Le => a <= b,
                    CmpOp::Gt => a > b,
                    CmpOp::Ge => a >= b,
                }
            }
            CondKind::Not(c) => !self.cond(c)?,
            CondKind::And(cs) => {
                let mut all = true;
                for c in cs {
                    all &= self.cond(c)?;
                }
                all
            }
            CondKind::Or(cs) => {
                let mut any = false;
                for c in cs {
                    any |= self.cond(c)?;
                }
                any
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::parse;

    fn ex(src: &str, sets: &[(String, f64)]) -> (Expanded, Vec<Problem>) {
        expand(&parse(src).expect("parses"), sets)
    }

    const AD: &str = "algorithm ad_rpg\nparam n = 2\nparam lambda = 0.25\nparam eps = 0.05\n\
        for i in 0..n {\n base b[i]\n manipulator m[i] shapes b[i]\n b[i] -> (b[i], m[i]) : 1 - n * eps\n\
        for j in 0..n { b[i] -> (b[i], b[j]) : eps }\n m[i] -> (b[i], b[i]) : 1\n\
        for j in 0..n if j != i { m[i] -> (b[i], b[j]) : -lambda / (n - 1) }\n}\n";

    #[test]
    fn loops_unroll_in_order_with_guards() {
        let (e, p) = ex(AD, &[]);
        assert!(p.is_empty(), "{p:?}");
        let names: Vec<&str> = e.agents.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["b[0]", "m[0]", "b[1]", "m[1]"]);
        assert_eq!(e.terms.len(), 2 * (1 + 2 + 1 + 1));
        let cross: Vec<_> = e.terms.iter().filter(|t| t.weight < 0.0).collect();
        assert_eq!(cross.len(), 2);
        assert_eq!(
            (cross[0].owner.name.as_str(), cross[0].partner.name.as_str()),
            ("b[0]", "b[1]")
        );
        assert!((cross[0].weight + 0.25).abs() < 1e-12);
        assert!((e.terms[0].weight - 0.9).abs() < 1e-12);
    }

    #[test]
    fn set_overrides_and_later_params_follow() {
        let (e, p) = ex("algorithm a\nparam n = 2\nparam m = n * 2", &[("n".into(), 5.0)]);
        assert!(p.is_empty());
        assert_eq!(e.params["n"], 5.0);
        assert_eq!(e.params["m"], 10.0);
        let (e, _) = ex(AD, &[("n".into(), 3.0)]);
        assert_eq!(e.agents.len(), 6);
    }

    #[test]
    fn unknown_names_and_sets_are_errors() {
        let (_, p) = ex(
            "algorithm a\nparam eps = 0.1\nbase b\nb -> (b, b) : 1 - esp",
            &[("epz".into(), 1.0)],
        );
        let codes: Vec<_> = p.iter().map(|p| p.code).collect();
        assert_eq!(codes, [Code::UnknownParam, Code::UnknownParam]);
        assert!(p.iter().all(|p| p.help.as_deref() == Some("did you mean `eps`?")), "{p:?}");
    }

    #[test]
    fn bad_bounds_indices_and_limits() {
        let (_, p) = ex("algorithm a\nfor i in 0..1.5 { base b[i] }", &[]);
        assert_eq!(p[0].code, Code::Range);
        let (_, p) = ex("algorithm a\nbase b[0 - 1]", &[]);
        assert_eq!(p[0].code, Code::Index);
        let (_, p) = ex("algorithm a\nfor i in 0..1000000000 { base b[i] }", &[]);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].code, Code::ExpansionLimit);
        let (_, p) = ex("algorithm a\nparam i = 1\nfor i in 0..2 { base b[i] }", &[]);
        assert_eq!(p[0].code, Code::ShadowedName);
        let (_, p) = ex("algorithm a\nparam x = 1\nparam x = 2", &[]);
        assert_eq!(p[0].code, Code::DuplicateParam);
    }
}
