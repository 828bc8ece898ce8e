//! Text → [`SpecFile`]: the pest grammar (`grammar/rpg.pest`) plus the conversion of its
//! parse tree into the span-carrying AST. Syntax errors become `rpgc::syntax` problems
//! that name what was expected in words, and nesting is bounded so that no input can
//! exhaust the stack in this or any later (recursive) stage.

use pest::iterators::Pair;
use pest::pratt_parser::{Assoc, Op, PrattParser};
use pest::Parser;

use super::ast::*;
use crate::diag::{Code, Problem, Span};

#[derive(pest_derive::Parser)]
#[grammar = "../grammar/rpg.pest"]
struct RpgParser;

/// Deepest bracket nesting (`(`, `[`, `{` together) accepted in a file.
pub(crate) const MAX_NESTING: usize = 64;
/// Most operators (`+ - * / !`, unary minus) accepted in one expression or condition.
pub(crate) const MAX_OPERATORS: usize = 256;
/// Largest source accepted, in bytes; specs are a few hundred bytes.
pub const MAX_SOURCE_BYTES: usize = 1 << 20;

/// Parses a spec file. On failure every problem found is returned (a syntax error stops
/// parsing; seat pins out of range and over-long expressions are collected).
pub fn parse(src: &str) -> Result<SpecFile, Vec<Problem>> {
    if src.len() > MAX_SOURCE_BYTES {
        return Err(vec![Problem::unlocated(
            Code::Input,
            format!(
                "the file is {} bytes; specs are limited to {} bytes",
                src.len(),
                MAX_SOURCE_BYTES
            ),
        )
        .with_help("a spec describes one algorithm graph; is this the right file?")]);
    }
    if let Some(problem) = check_nesting(src) {
        return Err(vec![problem]);
    }
    pest::set_error_detail(true);
    let mut pairs = RpgParser::parse(Rule::file, src).map_err(|e| vec![syntax_problem(src, &e)])?;
    let file = pairs.next().ok_or_else(|| vec![Problem::unlocated(Code::Syntax, "empty parse")])?;
    let mut builder = Builder { problems: Vec::new() };
    let spec = builder.file(file);
    if builder.problems.is_empty() {
        Ok(spec)
    } else {
        Err(builder.problems)
    }
}

fn pratt() -> PrattParser<Rule> {
    PrattParser::new()
        .op(Op::infix(Rule::add, Assoc::Left) | Op::infix(Rule::sub, Assoc::Left))
        .op(Op::infix(Rule::mul, Assoc::Left) | Op::infix(Rule::div, Assoc::Left))
        .op(Op::prefix(Rule::neg))
}

/// Finds the first bracket nested deeper than [`MAX_NESTING`], skipping comments and strings.
fn check_nesting(src: &str) -> Option<Problem> {
    let bytes = src.as_bytes();
    let mut depth = 0usize;
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'/' if bytes.get(i + 1) == Some(&b'/') => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'"' => {
                i += 1;
                while i < bytes.len() && bytes[i] != b'"' && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            b'(' | b'[' | b'{' => {
                depth += 1;
                if depth > MAX_NESTING {
                    return Some(
                        Problem::error(
                            Code::Syntax,
                            format!("brackets are nested more than {MAX_NESTING} deep"),
                            Span::new(i, i + 1),
                            "too deep",
                        )
                        .with_help(
                            "split the expression with a `param`, or remove redundant brackets",
                        ),
                    );
                }
            }
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        i += 1;
    }
    None
}

/// The pest error as a problem: a label on the offending token and the expectations in words.
fn syntax_problem(src: &str, e: &pest::error::Error<Rule>) -> Problem {
    let pos = match e.location {
        pest::error::InputLocation::Pos(p) => p,
        pest::error::InputLocation::Span((s, _)) => s,
    };
    let pos = pos.min(src.len());
    let found = src[pos..].chars().next();
    let word_len: usize = src[pos..]
        .chars()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .map(char::len_utf8)
        .sum();
    let end = pos + if word_len > 0 { word_len } else { found.map_or(0, char::len_utf8) };
    let found_text = match found {
        None => "end of file".to_string(),
        Some(c) if c.is_whitespace() => "a line break or space".to_string(),
        Some(_) => {
            let word: String =
                src[pos..].chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
            if word.is_empty() {
                format!("`{}`", found.map(String::from).unwrap_or_default())
            } else {
                format!("`{word}`")
            }
        }
    };
    let mut expected: Vec<&'static str> = Vec::new();
    if let pest::error::ErrorVariant::ParsingError { positives, .. } = &e.variant {
        for rule in positives {
            if let Some(w) = rule_words(*rule) {
                expected.push(w);
            }
        }
    } else if let pest::error::ErrorVariant::CustomError { message } = &e.variant {
        return Problem::error(
            Code::Syntax,
            format!("the parser gave up: {message}"),
            Span::new(pos, end),
            "here",
        )
        .with_help(
            "simplify the spec: it is nested or repeated far beyond what an algorithm needs",
        );
    }
    if let Some(attempts) = e.parse_attempts() {
        for token in attempts.expected_tokens() {
            if let Some(w) = token_words(&token.to_string()) {
                expected.push(w);
            }
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    expected.retain(|w| seen.insert(*w));
    expected.sort_by_key(|w| WORD_ORDER.iter().position(|o| o == w).unwrap_or(usize::MAX));
    if expected.contains(&"an expression") {
        // A number or a parenthesis is an expression; listing them too only adds noise.
        expected.retain(|w| *w != "a number" && *w != "`(`");
    }
    if found == Some('"') && !src[pos + 1..].lines().next().unwrap_or("").contains('"') {
        return Problem::error(
            Code::Syntax,
            "this title has no closing quote",
            Span::new(pos, end),
            "opened here",
        )
        .with_help("close the title on the same line: `algorithm NAME \"title\"`");
    }
    let message = if expected.is_empty() {
        format!("unexpected {found_text}")
    } else {
        format!("expected {}, found {found_text}", join_or(&expected))
    };
    // A missing `algorithm` line comes first: a spec that opens with `param` or `allow` has
    // them at the top level already.
    let help = if expected.iter().any(|w| w.contains("algorithm")) {
        "a spec starts with `algorithm NAME \"title\"`"
    } else if found_text == "`param`" {
        "params are declared at the top level, outside loops and `if` blocks"
    } else if found_text == "`allow`" {
        "`allow irrational` is written at the top level"
    } else if expected.iter().any(|w| w.contains("expression")) {
        "an expression is built from numbers, params, loop variables, `+ - * /` and parentheses"
    } else {
        "items are `param`, `base`, `manipulator M shapes B`, `fixed`, `L -> (O, P) : WEIGHT`, \
         `for i in A..B { … }`, `if COND { … }` and `allow irrational`"
    };
    Problem::error(Code::Syntax, message, Span::new(pos, end), format!("unexpected {found_text}"))
        .with_help(help)
}

/// Order in which expectations are listed: the most helpful first.
const WORD_ORDER: &[&str] = &[
    "`algorithm NAME \"title\"`",
    "a name",
    "a quoted title",
    "a number",
    "an expression",
    "an operator",
    "a comparison (`==`, `!=`, `<`, `<=`, `>`, `>=`)",
    "a condition",
    "`->`",
    "`(`",
    "`)`",
    "`,`",
    "`:`",
    "`=`",
    "`..`",
    "`@`",
    "a seat number",
    "`[`",
    "`]`",
    "`{`",
    "`}`",
    "`shapes`",
    "`in`",
    "`irrational`",
    "an item",
    "`&&` or `||`",
    "end of file",
];

fn rule_words(rule: Rule) -> Option<&'static str> {
    Some(match rule {
        Rule::header => "`algorithm NAME \"title\"`",
        Rule::ident | Rule::name | Rule::seat => "a name",
        Rule::string => "a quoted title",
        Rule::number => "a number",
        Rule::expr | Rule::neg => "an expression",
        Rule::add | Rule::sub | Rule::mul | Rule::div => "an operator",
        Rule::cmp_op => "a comparison (`==`, `!=`, `<`, `<=`, `>`, `>=`)",
        Rule::cond | Rule::cond_and | Rule::cond_not | Rule::compare | Rule::not => "a condition",
        Rule::seat_index => "a seat number",
        Rule::index => "`[`",
        Rule::block => "`{`",
        Rule::guard => "`{`",
        Rule::allow
        | Rule::param
        | Rule::base
        | Rule::manipulator
        | Rule::fixed
        | Rule::for_loop
        | Rule::if_block
        | Rule::edge => "an item",
        Rule::EOI => "end of file",
        _ => return None,
    })
}

fn token_words(token: &str) -> Option<&'static str> {
    Some(match token {
        "->" => "`->`",
        "(" => "`(`",
        ")" => "`)`",
        "," => "`,`",
        ":" => "`:`",
        "=" => "`=`",
        ".." => "`..`",
        "@" => "`@`",
        "[" => "`[`",
        "]" => "`]`",
        "{" => "`{`",
        "}" => "`}`",
        "shapes" => "`shapes`",
        "in" => "`in`",
        "irrational" => "`irrational`",
        "&&" | "||" => "`&&` or `||`",
        "algorithm" => "`algorithm NAME \"title\"`",
        "+" | "*" | "/" => "an operator",
        "==" | "!=" | "<" | "<=" | ">" | ">=" => "a comparison (`==`, `!=`, `<`, `<=`, `>`, `>=`)",
        "base" | "manipulator" | "fixed" | "for" | "if" | "param" | "allow" => "an item",
        _ => return None,
    })
}

fn join_or(words: &[&str]) -> String {
    match words {
        [] => String::new(),
        [one] => (*one).to_string(),
        [init @ .., last] => format!("{} or {}", init.join(", "), last),
    }
}

struct Builder {
    problems: Vec<Problem>,
}

static PRATT: std::sync::LazyLock<PrattParser<Rule>> = std::sync::LazyLock::new(pratt);

/// The children of a pair; the grammar guarantees their shape, so a missing child means a
/// grammar/builder mismatch, reported as a syntax problem rather than a panic.
struct Children<'i> {
    inner: pest::iterators::Pairs<'i, Rule>,
    span: Span,
}

impl<'i> Children<'i> {
    fn of(pair: Pair<'i, Rule>) -> Self {
        Children { span: sp(&pair), inner: pair.into_inner() }
    }
    fn next(&mut self) -> Option<Pair<'i, Rule>> {
        self.inner.next()
    }
    fn peek_rule(&self) -> Option<Rule> {
        self.inner.peek().map(|p| p.as_rule())
    }
}

impl Builder {
    fn internal(&mut self, span: Span) {
        self.problems.push(
            Problem::error(Code::Syntax, "the parse tree has an unexpected shape", span, "here")
                .with_help("this is a bug in rpgc; please report it with this file"),
        );
    }

    fn file(&mut self, pair: Pair<'_, Rule>) -> SpecFile {
        let span: Span = sp(&pair);
        let mut c = Children::of(pair);
        let mut spec =
            SpecFile { name: Ident { text: String::new(), span }, title: None, items: Vec::new() };
        if let Some(header) = c.next() {
            let mut h = Children::of(header);
            if let Some(id) = h.next() {
                spec.name = ident(id);
            }
            if let Some(s) = h.next() {
                let text = s.as_str();
                spec.title =
                    Some(Spanned { value: text[1..text.len() - 1].to_string(), span: sp(&s) });
            }
        }
        while let Some(p) = c.next() {
            match p.as_rule() {
                Rule::EOI => break,
                Rule::allow => spec.items.push(TopItem::AllowIrrational(sp(&p))),
                Rule::param => {
                    let pspan: Span = sp(&p);
                    let mut pc = Children::of(p);
                    match (pc.next(), pc.next()) {
                        (Some(n), Some(e)) => {
                            let value = self.expr(e);
                            spec.items.push(TopItem::Param { name: ident(n), value, span: pspan });
                        }
                        _ => self.internal(pspan),
                    }
                }
                _ => {
                    if let Some(item) = self.item(p) {
                        spec.items.push(TopItem::Item(item));
                    }
                }
            }
        }
        spec
    }

    fn items(&mut self, block: Pair<'_, Rule>) -> Vec<Item> {
        block.into_inner().filter_map(|p| self.item(p)).collect()
    }

    fn item(&mut self, pair: Pair<'_, Rule>) -> Option<Item> {
        let rule = pair.as_rule();
        let mut c = Children::of(pair);
        let span = c.span;
        let item = match rule {
            Rule::base => Item::Base { name: self.name(c.next()?), span },
            Rule::fixed => Item::Fixed { name: self.name(c.next()?), span },
            Rule::manipulator => {
                let name = self.name(c.next()?);
                let shapes = self.name(c.next()?);
                Item::Manipulator { name, shapes, span }
            }
            Rule::for_loop => {
                let var = ident(c.next()?);
                let from = self.expr(c.next()?);
                let to = self.expr(c.next()?);
                let guard = if c.peek_rule() == Some(Rule::guard) {
                    let g = c.next()?;
                    let cond = g.into_inner().next()?;
                    Some(self.cond_checked(cond))
                } else {
                    None
                };
                let body = self.items(c.next()?);
                Item::For { var, from, to, guard, body, span }
            }
            Rule::if_block => {
                let cond = self.cond_checked(c.next()?);
                let body = self.items(c.next()?);
                Item::If { cond, body, span }
            }
            Rule::edge => {
                let learner = self.name(c.next()?);
                let owner = self.seat(c.next()?);
                let partner = self.seat(c.next()?);
                let count = if c.peek_rule() == Some(Rule::count) {
                    let p = c.next()?;
                    let value = if p.as_str() == "before" { Count::Before } else { Count::After };
                    Some(Spanned { value, span: sp(&p) })
                } else {
                    None
                };
                let weight = self.expr(c.next()?);
                Item::Edge(Edge { learner, owner, partner, count, weight, span })
            }
            _ => {
                self.internal(span);
                return None;
            }
        };
        Some(item)
    }

    fn seat(&mut self, pair: Pair<'_, Rule>) -> Seat {
        let span: Span = sp(&pair);
        let mut c = Children::of(pair);
        let before = if c.peek_rule() == Some(Rule::mixture) {
            c.next().map(|m| m.into_inner().map(|n| self.name(n)).collect()).unwrap_or_default()
        } else {
            Vec::new()
        };
        let name = match c.next() {
            Some(n) => self.name(n),
            None => {
                self.internal(span);
                Name { ident: Ident { text: String::new(), span }, indices: Vec::new(), span }
            }
        };
        let pin = c.next().and_then(|p| {
            let pspan: Span = sp(&p);
            match p.as_str() {
                "0" => Some(Spanned { value: 0, span: pspan }),
                "1" => Some(Spanned { value: 1, span: pspan }),
                other => {
                    self.problems.push(
                        Problem::error(
                            Code::Seat,
                            format!("seat `{other}` does not exist: games have two seats"),
                            pspan,
                            "not 0 or 1",
                        )
                        .with_help("pin with `@0` (the row player) or `@1` (the column player)"),
                    );
                    None
                }
            }
        });
        Seat { before, name, pin }
    }

    fn name(&mut self, pair: Pair<'_, Rule>) -> Name {
        let span: Span = sp(&pair);
        let mut c = Children::of(pair);
        let id = match c.next() {
            Some(i) => ident(i),
            None => {
                self.internal(span);
                Ident { text: String::new(), span }
            }
        };
        let mut indices = Vec::new();
        while let Some(index) = c.next() {
            if let Some(e) = index.into_inner().next() {
                indices.push(self.expr(e));
            }
        }
        Name { ident: id, indices, span }
    }

    /// Counts operators before recursing so that a long chain (`1+1+…`) cannot build a
    /// tree deep enough to overflow a later recursive pass.
    fn too_many_operators(&mut self, pair: &Pair<'_, Rule>, what: &str) -> bool {
        let ops = pair
            .clone()
            .into_inner()
            .flatten()
            .filter(|p| {
                matches!(
                    p.as_rule(),
                    Rule::add | Rule::sub | Rule::mul | Rule::div | Rule::neg | Rule::not
                )
            })
            .count();
        if ops > MAX_OPERATORS {
            self.problems.push(
                Problem::error(
                    Code::Syntax,
                    format!("this {what} has {ops} operators; at most {MAX_OPERATORS} are allowed"),
                    sp(pair),
                    "too long",
                )
                .with_help("split it into several `param`s"),
            );
            true
        } else {
            false
        }
    }

    fn expr(&mut self, pair: Pair<'_, Rule>) -> Expr {
        let span: Span = sp(&pair);
        if self.too_many_operators(&pair, "expression") {
            return Expr { kind: ExprKind::Number(0.0), span };
        }
        self.expr_unchecked(pair)
    }

    fn expr_unchecked(&mut self, pair: Pair<'_, Rule>) -> Expr {
        PRATT
            .map_primary(|p| {
                let span: Span = sp(&p);
                match p.as_rule() {
                    Rule::number => {
                        let v: f64 = p.as_str().parse().unwrap_or(f64::INFINITY);
                        if !v.is_finite() {
                            self.problems.push(
                                Problem::error(
                                    Code::Syntax,
                                    format!("`{}` is too large for a number", p.as_str()),
                                    span,
                                    "out of range",
                                )
                                .with_help("numbers must fit a 64-bit float (below about 1.8e308)"),
                            );
                        }
                        Expr { kind: ExprKind::Number(if v.is_finite() { v } else { 0.0 }), span }
                    }
                    Rule::ident => Expr { kind: ExprKind::Var(p.as_str().to_string()), span },
                    _ => self.expr_unchecked(p),
                }
            })
            .map_prefix(|op, e| Expr {
                span: sp(&op).join(e.span),
                kind: ExprKind::Neg(Box::new(e)),
            })
            .map_infix(|l, op, r| {
                let bin = match op.as_rule() {
                    Rule::add => BinOp::Add,
                    Rule::sub => BinOp::Sub,
                    Rule::mul => BinOp::Mul,
                    _ => BinOp::Div,
                };
                Expr {
                    span: l.span.join(r.span),
                    kind: ExprKind::Binary(bin, Box::new(l), Box::new(r)),
                }
            })
            .parse(pair.into_inner())
    }

    fn cond_checked(&mut self, pair: Pair<'_, Rule>) -> Cond {
        let span = sp(&pair);
        if self.too_many_operators(&pair, "condition") {
            return Cond { kind: CondKind::And(Vec::new()), span };
        }
        self.cond(pair)
    }

    fn cond(&mut self, pair: Pair<'_, Rule>) -> Cond {
        let span = sp(&pair);
        let empty = Cond { kind: CondKind::And(Vec::new()), span };
        match pair.as_rule() {
            Rule::cond | Rule::cond_and => {
                let is_or = pair.as_rule() == Rule::cond;
                let mut parts: Vec<Cond> = pair.into_inner().map(|p| self.cond(p)).collect();
                if parts.len() == 1 {
                    parts.pop().unwrap_or(empty)
                } else if is_or {
                    Cond { kind: CondKind::Or(parts), span }
                } else {
                    Cond { kind: CondKind::And(parts), span }
                }
            }
            Rule::cond_not => {
                let mut nots = Vec::new();
                let mut inner = None;
                for p in pair.into_inner() {
                    if p.as_rule() == Rule::not {
                        nots.push(sp(&p).start);
                    } else {
                        inner = Some(self.cond(p));
                    }
                }
                let mut c = inner.unwrap_or(empty);
                for start in nots.into_iter().rev() {
                    let span = Span::new(start, span.end);
                    c = Cond { kind: CondKind::Not(Box::new(c)), span };
                }
                c
            }
            Rule::compare => {
                let mut c = Children::of(pair);
                match (c.next(), c.next(), c.next()) {
                    (Some(a), Some(op), Some(b)) => {
                        let op = match op.as_str() {
                            "==" => CmpOp::Eq,
                            "!=" => CmpOp::Ne,
                            "<=" => CmpOp::Le,
                            ">=" => CmpOp::Ge,
                            "<" => CmpOp::Lt,
                            _ => CmpOp::Gt,
                        };
                        let kind =
                            CondKind::Compare(op, self.expr_unchecked(a), self.expr_unchecked(b));
                        Cond { kind, span }
                    }
                    _ => {
                        self.internal(span);
                        empty
                    }
                }
            }
            _ => {
                self.internal(span);
                empty
            }
        }
    }
}

/// The span of a pair without trailing whitespace and comments, which pest attaches to a
/// rule that ends in a repetition just before the end of input.
fn sp(pair: &Pair<'_, Rule>) -> Span {
    let s = pair.as_span();
    Span::new(s.start(), s.start() + trimmed_len(s.as_str()))
}

fn trimmed_len(text: &str) -> usize {
    let mut t = text.trim_end();
    loop {
        let line_start = t.rfind('\n').map_or(0, |i| i + 1);
        match comment_start(&t[line_start..]) {
            Some(c) => t = t[..line_start + c].trim_end(),
            None => return t.len(),
        }
    }
}

/// Where a `//` comment starts in one line, ignoring `//` inside a quoted string.
fn comment_start(line: &str) -> Option<usize> {
    let bytes = line.as_bytes();
    let mut in_string = false;
    for i in 0..bytes.len() {
        match bytes[i] {
            b'"' => in_string = !in_string,
            b'/' if !in_string && bytes.get(i + 1) == Some(&b'/') => return Some(i),
            _ => {}
        }
    }
    None
}

fn ident(pair: Pair<'_, Rule>) -> Ident {
    Ident { text: pair.as_str().to_string(), span: sp(&pair) }
}

#[cfg(test)]
mod tests;
