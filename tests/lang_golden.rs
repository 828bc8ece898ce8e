//! Golden files for every stage: rendered diagnostics of the error fixtures (miette, no
//! colour, 80 columns), the expansion and the compile output of every spec in specs/, graph
//! drawings and rationalized specs. `RPGC_BLESS=1 cargo test --test lang_golden` rewrites
//! them.

mod common;
use common::golden;

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rpgc::compile::{check_source, compile_source, rationalize_source, schedule_text, LangError};
use rpgc::diag::Code;
use rpgc::graph::render::{to_dot, to_json};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn fixtures(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
        .unwrap_or_else(|e| panic!("{dir}: {e}"))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "rpg"))
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no fixtures in {dir}");
    v
}

fn rel(p: &Path) -> String {
    p.strip_prefix(root()).unwrap_or(p).display().to_string()
}

/// `// sets: a=1 b=2` on the first line of a fixture.
fn sets_of(src: &str) -> Vec<(String, f64)> {
    src.lines()
        .next()
        .and_then(|l| l.strip_prefix("// sets:"))
        .map(|s| {
            s.split_whitespace()
                .filter_map(|kv| kv.split_once('='))
                .map(|(k, v)| (k.to_string(), v.parse().expect("fixture set value")))
                .collect()
        })
        .unwrap_or_default()
}

fn diagnostics(path: &Path) -> LangError {
    let src = std::fs::read_to_string(path).expect("fixture");
    match check_source(&rel(path), &src, &sets_of(&src)) {
        Ok(c) => c.warnings,
        Err(e) => e,
    }
}

fn codes_of(dirs: &[&str]) -> BTreeSet<Code> {
    dirs.iter()
        .flat_map(|d| fixtures(d))
        .flat_map(|p| diagnostics(&p).problems)
        .map(|p| p.code)
        .collect()
}

#[test]
fn error_fixtures_render_as_golden() {
    for dir in ["tests/fixtures/spec/err", "tests/fixtures/graph/err", "tests/fixtures/compile/err"]
    {
        for path in fixtures(dir) {
            let err = diagnostics(&path);
            assert!(err.has_errors(), "{} should fail", path.display());
            golden(
                &path.with_extension("txt"),
                &format!("{}{}\n", err.render_plain(80), err.summary()),
            );
        }
    }
}

#[test]
fn syntax_messages_never_name_grammar_rules() {
    let rules = [
        "top_item",
        "seat_index",
        "cond_and",
        "cond_not",
        "cond_atom",
        "EOI",
        "ident",
        "primary",
        "for_loop",
        "if_block",
        "Rule",
    ];
    for path in fixtures("tests/fixtures/spec/err") {
        for p in diagnostics(&path).problems {
            let text = format!(
                "{} {}",
                p.message,
                p.labels.iter().map(|l| l.text.as_str()).collect::<String>()
            );
            assert!(!rules.iter().any(|r| text.contains(r)), "{}: {text}", path.display());
        }
    }
}

#[test]
fn warning_fixtures_pass_with_warnings() {
    for path in fixtures("tests/fixtures/graph/warn") {
        let err = diagnostics(&path);
        assert!(
            !err.has_errors() && err.warning_count() > 0,
            "{}: {}",
            path.display(),
            err.summary()
        );
        golden(
            &path.with_extension("txt"),
            &format!("{}{}\n", err.render_plain(80), err.summary()),
        );
    }
}

#[test]
fn every_diagnostic_code_has_a_fixture() {
    let codes = codes_of(&[
        "tests/fixtures/spec/err",
        "tests/fixtures/graph/err",
        "tests/fixtures/graph/warn",
        "tests/fixtures/compile/err",
    ]);
    // `rpgc::input` is about reading the file, not its text: tests/lang_cli.rs covers it.
    // `rpgc::python::argument` is about a Python call's arguments: python/tests covers it.
    for code in Code::ALL.iter().filter(|&&c| !matches!(c, Code::Input | Code::PythonArgument)) {
        assert!(codes.contains(code), "no fixture produces {code}; got {codes:?}");
    }
}

#[test]
fn spec_ok_fixtures_parse_and_round_trip() {
    use rpgc::spec::ast::ClearSpans;
    for path in fixtures("tests/fixtures/spec/ok") {
        let src = std::fs::read_to_string(&path).expect("fixture");
        let mut a = rpgc::spec::parse(&src).unwrap_or_else(|e| panic!("{}: {e:?}", path.display()));
        let text = rpgc::spec::pretty::pretty(&a);
        let mut b = rpgc::spec::parse(&text).expect("pretty output parses");
        a.clear_spans();
        b.clear_spans();
        assert_eq!(a, b, "{}", path.display());
    }
}

#[test]
fn design_examples_match_the_shipped_specs() {
    use rpgc::graph::rationalize::same_shape;
    for (fixture, spec) in [("design_ad_rpg", "ad_rpg"), ("design_ap_rpg", "ap_rpg")] {
        let load = |p: PathBuf| {
            let src = std::fs::read_to_string(&p).expect("file");
            check_source(&rel(&p), &src, &[])
                .unwrap_or_else(|e| panic!("{}", e.render_plain(80)))
                .algorithm
        };
        let a = load(root().join(format!("tests/fixtures/spec/ok/{fixture}.rpg")));
        let b = load(root().join(format!("specs/{spec}.rpg")));
        if spec == "ad_rpg" {
            assert!(same_shape(&a, &b), "{spec}");
        } else {
            // The shipped AP-RPG pins the victim to the row seat; the design notes' text does not.
            assert!(!same_shape(&a, &b));
            assert_eq!(a.graph.node_count(), b.graph.node_count());
            assert_eq!(a.graph.edge_count(), b.graph.edge_count());
        }
    }
}

const SPECS: &[&str] = &[
    "sp",
    "ap",
    "at",
    "paired",
    "ad",
    "ap_rpg",
    "at_rpg",
    "paired_rpg",
    "paired_a_rpg",
    "ad_rpg",
    "comedi",
    "comedi_rpg",
];

/// The params each spec's goldens are drawn at: CoMeDi's default (k = 0) trains its first
/// convention by self-play, so its goldens show the second (k = 1), where mixed play appears.
fn golden_sets(name: &str) -> Vec<(String, f64)> {
    match name {
        "comedi" => vec![("k".to_string(), 1.0)],
        _ => vec![],
    }
}

/// Where byte `at` of `src` is, as `line:column` (both from 1).
fn line_col(src: &str, at: usize) -> String {
    let before = &src[..at.min(src.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("{line}:{col}")
}

/// The expansion of `src` as text: params, agents and terms in order, each with where it was
/// written, then the problems expansion found.
fn expansion_text(src: &str, sets: &[(String, f64)]) -> String {
    use rpgc::spec::expand::{DeclKind, SeatRef};
    let spec = rpgc::spec::parse(src).unwrap_or_else(|e| panic!("parses: {e:?}"));
    let (ex, problems) = rpgc::spec::expand(&spec, sets);
    let at = |span: rpgc::diag::Span| line_col(src, span.start);
    let mut out = format!("algorithm {} @{}\n", ex.algorithm, at(ex.name_span));
    if !ex.title.is_empty() {
        let _ = writeln!(out, "title {:?}", ex.title);
    }
    if let Some(span) = ex.allow_irrational {
        let _ = writeln!(out, "allow irrational @{}", at(span));
    }
    for (name, span) in &ex.param_order {
        let _ = writeln!(out, "param {name} @{} = {}", at(*span), ex.params[name]);
    }
    for a in &ex.agents {
        let kind = match &a.kind {
            DeclKind::Base => "base".to_string(),
            DeclKind::Fixed => "fixed".to_string(),
            DeclKind::Manipulator { shapes, shapes_span } => {
                format!("manipulator shaping {shapes} @{}", at(*shapes_span))
            }
        };
        let _ = writeln!(out, "agent {} @{} {kind}", a.name, at(a.span));
    }
    let seat = |s: &SeatRef| {
        let mut text = s.name.clone();
        if let Some(pin) = s.pin {
            let _ = write!(text, "@seat{pin}");
        }
        if !s.before.is_empty() {
            let before: Vec<&str> = s.before.iter().map(|(n, _)| n.as_str()).collect();
            text = format!("{} ~> {text}", before.join(" | "));
        }
        text
    };
    for t in &ex.terms {
        let count = t.count.as_ref().map_or(String::new(), |(c, _)| format!(" {}", c.keyword()));
        let _ = writeln!(
            out,
            "term {} -> ({}, {}){count} : {} @{}",
            t.learner,
            seat(&t.owner),
            seat(&t.partner),
            t.weight,
            at(t.span)
        );
    }
    for l in &ex.empty_loops {
        let _ = writeln!(out, "empty loop {}..{} @{}", l.from, l.to, at(l.span));
    }
    if !ex.dropped_learners.is_empty() {
        let _ = writeln!(out, "dropped learners {}", ex.dropped_learners.join(", "));
    }
    if ex.incomplete {
        out.push_str("incomplete\n");
    }
    for p in &problems {
        let _ = writeln!(out, "problem {}: {}", p.code, p.message);
    }
    out
}

#[test]
fn expansions_are_golden() {
    let dir = root().join("tests/fixtures/expand/ok");
    for name in SPECS {
        let src = std::fs::read_to_string(root().join(format!("specs/{name}.rpg"))).expect("spec");
        golden(&dir.join(format!("{name}.txt")), &expansion_text(&src, &golden_sets(name)));
    }
    for path in fixtures("tests/fixtures/spec/ok") {
        let src = std::fs::read_to_string(&path).expect("fixture");
        let name = path.file_stem().expect("a file name").to_string_lossy();
        golden(&dir.join(format!("fixture_{name}.txt")), &expansion_text(&src, &sets_of(&src)));
    }
}

#[test]
fn compile_output_of_every_spec_is_golden() {
    for name in SPECS {
        let path = root().join(format!("specs/{name}.rpg"));
        let src = std::fs::read_to_string(&path).expect("spec");
        let s = compile_source(&rel(&path), &src, &golden_sets(name))
            .unwrap_or_else(|e| panic!("{}", e.render_plain(80)));
        let dir = root().join("tests/fixtures/compile/ok");
        golden(&dir.join(format!("{name}.txt")), &schedule_text(&s));
        golden(
            &dir.join(format!("{name}.json")),
            &(serde_json::to_string_pretty(&s).expect("json") + "\n"),
        );
        let back: rpgc::compile::Schedule =
            serde_json::from_str(&serde_json::to_string(&s).expect("json")).expect("parses back");
        assert_eq!(back, s);
    }
}

#[test]
fn graph_drawings_are_golden() {
    for name in ["ap_rpg", "ad_rpg", "paired_rpg", "comedi", "comedi_rpg"] {
        let path = root().join(format!("specs/{name}.rpg"));
        let src = std::fs::read_to_string(&path).expect("spec");
        let alg = check_source(&rel(&path), &src, &golden_sets(name)).expect("checks").algorithm;
        let dir = root().join("tests/fixtures/graph/ok");
        golden(&dir.join(format!("{name}.dot")), &to_dot(&alg));
        golden(
            &dir.join(format!("{name}.json")),
            &(serde_json::to_string_pretty(&to_json(&alg)).expect("json") + "\n"),
        );
    }
}

#[test]
fn rationalized_baselines_are_golden() {
    for (name, eps) in [("ap", 0.1), ("at", 0.1), ("paired", 0.1), ("ad", 0.05), ("comedi", 0.1)] {
        let path = root().join(format!("specs/{name}.rpg"));
        let src = std::fs::read_to_string(&path).expect("spec");
        let text = rationalize_source(&format!("specs/{name}.rpg"), &src, &golden_sets(name), eps)
            .unwrap_or_else(|e| panic!("{}", e.render_plain(80)));
        golden(&root().join(format!("tests/fixtures/rationalize/ok/{name}.rpg")), &text);
    }
}

#[test]
fn rationalized_comedi_is_the_shipped_comedi_rpg() {
    use rpgc::graph::rationalize::same_shape;
    let read = |p: &str| std::fs::read_to_string(root().join(p)).expect("file");
    let sets = golden_sets("comedi");
    let text = rationalize_source("specs/comedi.rpg", &read("specs/comedi.rpg"), &sets, 0.1)
        .unwrap_or_else(|e| panic!("{}", e.render_plain(80)));
    let a = check_source("rationalized", &text, &[]).expect("checks clean").algorithm;
    let b = check_source("specs/comedi_rpg.rpg", &read("specs/comedi_rpg.rpg"), &[])
        .expect("checks")
        .algorithm;
    assert!(same_shape(&a, &b));
    let mixed = |alg: &rpgc::graph::Algorithm| alg.terms().filter(|(_, t)| t.is_mixed()).count();
    assert_eq!((mixed(&a), mixed(&b)), (2, 2));
}
