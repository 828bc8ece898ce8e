//! Polynomials over the atoms of spec expressions, for the number of partner-play terms a
//! base gets through loops (`1 + 2 * k`, `n - i`): sums and products of loop ranges, merged and
//! printed back as the shortest expression a person would write.

use std::collections::BTreeSet;

use crate::diag::Span;
use crate::spec::ast::*;
use crate::spec::pretty;

/// The variables an expression reads.
pub(crate) fn vars(e: &Expr) -> BTreeSet<&str> {
    let mut out = BTreeSet::new();
    fn go<'a>(e: &'a Expr, out: &mut BTreeSet<&'a str>) {
        match &e.kind {
            ExprKind::Number(_) => {}
            ExprKind::Var(v) => {
                out.insert(v.as_str());
            }
            ExprKind::Neg(x) => go(x, out),
            ExprKind::Binary(_, a, b) => {
                go(a, out);
                go(b, out);
            }
        }
    }
    go(e, &mut out);
    out
}

/// A polynomial over atoms (variables, or quotients kept whole so that they evaluate as
/// written): monomials (sorted atom texts) with their coefficients, and the atoms' trees.
#[derive(Clone, Debug, Default)]
pub(crate) struct Poly {
    terms: Vec<(Vec<String>, f64)>,
    atoms: Vec<(String, Expr)>,
}

impl Poly {
    pub(crate) fn constant(c: f64) -> Poly {
        Poly { terms: vec![(Vec::new(), c)], atoms: Vec::new() }.normal()
    }

    fn atom(e: &Expr) -> Poly {
        let key = pretty::expr(e);
        Poly { terms: vec![(vec![key.clone()], 1.0)], atoms: vec![(key, e.clone())] }
    }

    pub(crate) fn of(e: &Expr) -> Poly {
        match &e.kind {
            ExprKind::Number(v) => Poly::constant(*v),
            ExprKind::Var(_) => Poly::atom(e),
            ExprKind::Neg(x) => Poly::constant(-1.0).mul(&Poly::of(x)),
            ExprKind::Binary(BinOp::Add, a, b) => Poly::of(a).add(&Poly::of(b)),
            ExprKind::Binary(BinOp::Sub, a, b) => Poly::of(a).sub(&Poly::of(b)),
            ExprKind::Binary(BinOp::Mul, a, b) => Poly::of(a).mul(&Poly::of(b)),
            ExprKind::Binary(BinOp::Div, ..) => Poly::atom(e),
        }
    }

    fn with_atoms(mut self, other: &Poly) -> Poly {
        for (k, e) in &other.atoms {
            if !self.atoms.iter().any(|(j, _)| j == k) {
                self.atoms.push((k.clone(), e.clone()));
            }
        }
        self
    }

    /// Monomials merged and sorted (by degree, then text), zero coefficients dropped.
    fn normal(mut self) -> Poly {
        self.terms.sort_by(|a, b| (a.0.len(), &a.0).cmp(&(b.0.len(), &b.0)));
        let mut merged: Vec<(Vec<String>, f64)> = Vec::new();
        for (m, c) in self.terms {
            match merged.last_mut() {
                Some((n, d)) if *n == m => *d += c,
                _ => merged.push((m, c)),
            }
        }
        merged.retain(|(_, c)| *c != 0.0);
        self.terms = merged;
        self
    }

    pub(crate) fn add(&self, other: &Poly) -> Poly {
        let mut terms = self.terms.clone();
        terms.extend(other.terms.iter().cloned());
        Poly { terms, atoms: self.atoms.clone() }.with_atoms(other).normal()
    }

    pub(crate) fn sub(&self, other: &Poly) -> Poly {
        self.add(&Poly::constant(-1.0).mul(other))
    }

    pub(crate) fn mul(&self, other: &Poly) -> Poly {
        let mut terms = Vec::new();
        for (m, c) in &self.terms {
            for (n, d) in &other.terms {
                let mut mono: Vec<String> = m.iter().chain(n).cloned().collect();
                mono.sort();
                terms.push((mono, c * d));
            }
        }
        Poly { terms, atoms: self.atoms.clone() }.with_atoms(other).normal()
    }

    pub(crate) fn as_constant(&self) -> Option<f64> {
        match self.terms.as_slice() {
            [] => Some(0.0),
            [(m, c)] if m.is_empty() => Some(*c),
            _ => None,
        }
    }

    /// The variables its atoms read.
    pub(crate) fn vars(&self) -> BTreeSet<String> {
        self.atoms
            .iter()
            .filter(|(k, _)| self.terms.iter().any(|(m, _)| m.contains(k)))
            .flat_map(|(_, e)| vars(e))
            .map(str::to_string)
            .collect()
    }

    /// The polynomial as an expression: a positive constant first, then the monomials with
    /// positive coefficients, then those with negative ones, a negative constant last
    /// (`1 + 2 * k`, `n - i - 1`); coefficients of 1 left out.
    pub(crate) fn to_expr(&self) -> Expr {
        let rank = |(m, c): &(Vec<String>, f64)| match (m.is_empty(), *c > 0.0) {
            (true, true) => 0,
            (false, true) => 1,
            (false, false) => 2,
            (true, false) => 3,
        };
        let mut terms = self.terms.clone();
        terms.sort_by_key(rank);
        let monomial = |m: &[String], c: f64| -> Expr {
            let atoms = m
                .iter()
                .filter_map(|k| self.atoms.iter().find(|(j, _)| j == k).map(|(_, e)| e.clone()));
            let mut factors: Vec<Expr> = Vec::new();
            if c != 1.0 || m.is_empty() {
                factors.push(Expr::number(c));
            }
            factors.extend(atoms);
            let mut it = factors.into_iter();
            let first = it.next().unwrap_or_else(|| Expr::number(1.0));
            it.fold(first, |a, b| Expr::binary(BinOp::Mul, a, b))
        };
        let mut out: Option<Expr> = None;
        for (m, c) in &terms {
            out = Some(match out {
                None if *c < 0.0 => {
                    Expr { kind: ExprKind::Neg(Box::new(monomial(m, -c))), span: Span::default() }
                }
                None => monomial(m, *c),
                Some(e) if *c < 0.0 => Expr::binary(BinOp::Sub, e, monomial(m, -c)),
                Some(e) => Expr::binary(BinOp::Add, e, monomial(m, *c)),
            });
        }
        out.unwrap_or_else(|| Expr::number(0.0))
    }
}
