//! Fuzz target: any bytes through the whole front end (parse, expand, graph, checks,
//! schedule, rationalize, pretty-printing) must give a result or diagnostics, never a
//! panic or a stack overflow; and accepted ASTs must round-trip through the pretty-printer.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rpgc::spec::ast::ClearSpans;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else { return };
    if let Ok(mut ast) = rpgc::spec::parse(src) {
        let text = rpgc::spec::pretty::pretty(&ast);
        let mut back = rpgc::spec::parse(&text).expect("pretty output parses");
        ast.clear_spans();
        back.clear_spans();
        assert_eq!(ast, back);
    }
    let _ = rpgc::compile::compile_source("fuzz.rpg", src, &[]);
    let _ = rpgc::compile::rationalize_source("fuzz.rpg", src, &[], 0.1);
});
