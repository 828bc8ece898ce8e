//! The pretty-printer: an AST back to source text in the canonical layout (one item per
//! line, blocks indented by four spaces, minimal parentheses). Parsing its output gives the
//! same tree again, which the round-trip property test checks; `rpgc rationalize` prints
//! its result through it.

use std::fmt::Write;

use super::ast::*;

/// The canonical text of a spec file.
pub fn pretty(spec: &SpecFile) -> String {
    let mut out = String::new();
    out.push_str("algorithm ");
    out.push_str(&spec.name.text);
    if let Some(t) = &spec.title {
        let _ = write!(out, " \"{}\"", t.value);
    }
    out.push('\n');
    let mut last_kind = "";
    for item in &spec.items {
        let kind = match item {
            TopItem::AllowIrrational(_) => "allow",
            TopItem::Param { .. } => "param",
            TopItem::Item(Item::Edge(_)) => "edge",
            TopItem::Item(Item::For { .. } | Item::If { .. }) => "block",
            TopItem::Item(_) => "decl",
        };
        if kind != last_kind || kind == "block" {
            out.push('\n');
        }
        last_kind = kind;
        match item {
            TopItem::AllowIrrational(_) => out.push_str("allow irrational\n"),
            TopItem::Param { name, value, .. } => {
                let _ = writeln!(out, "param {} = {}", name.text, expr(value));
            }
            TopItem::Item(i) => write_item(&mut out, i, 0),
        }
    }
    out
}

fn write_item(out: &mut String, item: &Item, depth: usize) {
    let pad = "    ".repeat(depth);
    match item {
        Item::Base { name: n, .. } => {
            let _ = writeln!(out, "{pad}base {}", name(n));
        }
        Item::Fixed { name: n, .. } => {
            let _ = writeln!(out, "{pad}fixed {}", name(n));
        }
        Item::Manipulator { name: n, shapes, .. } => {
            let _ = writeln!(out, "{pad}manipulator {} shapes {}", name(n), name(shapes));
        }
        Item::Edge(e) => {
            let _ = writeln!(
                out,
                "{pad}{} -> ({}, {}){} : {}",
                name(&e.learner),
                seat(&e.owner),
                seat(&e.partner),
                e.count.as_ref().map_or(String::new(), |c| format!(" {}", c.value.keyword())),
                expr(&e.weight)
            );
        }
        Item::For { var, from, to, guard, body, .. } => {
            let _ = write!(out, "{pad}for {} in {}..{}", var.text, expr(from), expr(to));
            if let Some(g) = guard {
                let _ = write!(out, " if {}", cond(g));
            }
            write_block(out, body, depth);
        }
        Item::If { cond: c, body, .. } => {
            let _ = write!(out, "{pad}if {}", cond(c));
            write_block(out, body, depth);
        }
    }
}

fn write_block(out: &mut String, body: &[Item], depth: usize) {
    if body.is_empty() {
        out.push_str(" {}\n");
        return;
    }
    out.push_str(" {\n");
    for i in body {
        write_item(out, i, depth + 1);
    }
    let _ = writeln!(out, "{}}}", "    ".repeat(depth));
}

/// The text of an agent name, `b[i]`.
pub(crate) fn name(n: &Name) -> String {
    let mut s = n.ident.text.clone();
    for i in &n.indices {
        let _ = write!(s, "[{}]", expr(i));
    }
    s
}

fn seat(s: &Seat) -> String {
    let mut out = String::new();
    if !s.before.is_empty() {
        let before: Vec<String> = s.before.iter().map(name).collect();
        let _ = write!(out, "{} ~> ", before.join(" | "));
    }
    out.push_str(&name(&s.name));
    if let Some(p) = &s.pin {
        let _ = write!(out, "@{}", p.value);
    }
    out
}

/// The text of an expression with the fewest parentheses that keep its tree.
pub(crate) fn expr(e: &Expr) -> String {
    match &e.kind {
        ExprKind::Number(v) => format_number(*v),
        ExprKind::Var(v) => v.clone(),
        ExprKind::Neg(x) => match x.kind {
            ExprKind::Binary(..) => format!("-({})", expr(x)),
            _ => format!("-{}", expr(x)),
        },
        ExprKind::Binary(op, a, b) => {
            let p = op.precedence();
            let left = match &a.kind {
                ExprKind::Binary(o, ..) if o.precedence() < p => format!("({})", expr(a)),
                _ => expr(a),
            };
            let right = match &b.kind {
                ExprKind::Binary(o, ..) if o.precedence() <= p => format!("({})", expr(b)),
                _ => expr(b),
            };
            format!("{left} {} {right}", op.symbol())
        }
    }
}

/// A number as the grammar writes it: Rust's shortest round-trip form, which never uses
/// an exponent and so always matches the `number` rule for finite non-negative values.
pub(crate) fn format_number(v: f64) -> String {
    format!("{v}")
}

fn cond(c: &Cond) -> String {
    match &c.kind {
        CondKind::Compare(op, a, b) => format!("{} {} {}", expr(a), op.symbol(), expr(b)),
        CondKind::Not(x) => match x.kind {
            CondKind::Compare(..) | CondKind::Not(_) => format!("!{}", cond(x)),
            _ => format!("!({})", cond(x)),
        },
        CondKind::And(cs) => cs
            .iter()
            .map(|c| match c.kind {
                CondKind::And(_) | CondKind::Or(_) => format!("({})", cond(c)),
                _ => cond(c),
            })
            .collect::<Vec<_>>()
            .join(" && "),
        CondKind::Or(cs) => cs
            .iter()
            .map(|c| match c.kind {
                CondKind::Or(_) => format!("({})", cond(c)),
                _ => cond(c),
            })
            .collect::<Vec<_>>()
            .join(" || "),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::parse;

    fn roundtrip(src: &str) -> String {
        let mut a = parse(src).expect("parses");
        let text = pretty(&a);
        let mut b = parse(&text).unwrap_or_else(|e| panic!("{text}\n{e:?}"));
        a.clear_spans();
        b.clear_spans();
        assert_eq!(a, b, "{text}");
        text
    }

    #[test]
    fn canonical_layout() {
        let text = roundtrip(
            "algorithm a \"T\" param n=2 allow irrational for i in 0..n if !(i==1||i<0)&&i>=0 {base b[i] b[i]->(b[i]@0,b[i]):-(1-n)/(2*(n+1))}",
        );
        assert_eq!(
            text,
            "algorithm a \"T\"\n\nparam n = 2\n\nallow irrational\n\nfor i in 0..n if !(i == 1 || i < 0) && i >= 0 {\n    base b[i]\n    b[i] -> (b[i]@0, b[i]) : -(1 - n) / (2 * (n + 1))\n}\n"
        );
    }

    #[test]
    fn associativity_is_kept() {
        roundtrip("algorithm a param x = 1 - (2 - 3) param y = (1 - 2) - 3 param z = 8 / (4 / 2) param w = --1 param v = -(2 * 3)");
        let text = roundtrip("algorithm a param x = 1 - (2 - 3)");
        assert!(text.contains("1 - (2 - 3)"));
    }
}
