//! End-to-end tests of `rpgc check | graph | compile | rationalize`: exit codes, output
//! formats, `--set`, and bad input of every kind (missing, empty, binary, huge files).

mod common;
use common::{rpgc, stdout};

use std::path::PathBuf;
use std::process::Output;

fn code(o: &Output) -> i32 {
    o.status.code().expect("exited normally, not by a signal")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn temp_file(name: &str, bytes: &[u8]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).expect("write");
    (dir, path)
}

#[test]
fn check_exit_codes() {
    let o = rpgc(&["check", "specs/ap_rpg.rpg", "specs/ad.rpg"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(stdout(&o).contains("specs/ap_rpg.rpg: ok"));
    let o = rpgc(&["check", "specs/ap_rpg.rpg", "tests/fixtures/graph/err/rationality.rpg"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("rpgc::rationality"), "{}", stderr(&o));
    // Warnings do not fail.
    let o = rpgc(&["check", "tests/fixtures/graph/warn/partner_play.rpg"]);
    assert_eq!(code(&o), 0);
    assert!(stderr(&o).contains("rpgc::partner_play"));
    // A bad command line is exit 2.
    assert_eq!(code(&rpgc(&["check"])), 2);
    assert_eq!(code(&rpgc(&["check", "--set", "eps", "specs/sp.rpg"])), 2);
    assert_eq!(code(&rpgc(&["check", "--format", "xml", "specs/sp.rpg"])), 2);
    assert_eq!(code(&rpgc(&["graph", "specs/sp.rpg", "--format", "png"])), 2);
}

#[test]
fn check_json_lists_every_diagnostic() {
    let o =
        rpgc(&["check", "--format", "json", "tests/fixtures/graph/err/many.rpg", "specs/sp.rpg"]);
    assert_eq!(code(&o), 1);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("json");
    let files = v["files"].as_array().expect("files");
    assert_eq!(files.len(), 2);
    assert_eq!(files[0]["errors"], 7);
    assert_eq!(files[0]["warnings"], 2);
    let first = &files[0]["diagnostics"][0];
    assert_eq!(first["code"], "rpgc::duplicate_agent");
    assert_eq!(first["labels"][0]["line"], 6);
    assert_eq!(first["labels"][0]["column"], 6);
    assert_eq!(files[1]["errors"], 0);
}

#[test]
fn set_overrides_params_and_rejects_unknown_names() {
    let o = rpgc(&["compile", "specs/ad_rpg.rpg", "--json", "--set", "n=3", "--set", "eps=0.1"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let s: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("json");
    assert_eq!(s["agents"].as_array().map(Vec::len), Some(6));
    assert_eq!(s["params"]["eps"], 0.1);
    let o = rpgc(&["check", "specs/ad_rpg.rpg", "--set", "lamda=1"]);
    assert_eq!(code(&o), 1);
    assert!(
        stderr(&o).contains("rpgc::unknown_param") && stderr(&o).contains("did you mean `lambda`?"),
        "{}",
        stderr(&o)
    );
    for cmd in ["graph", "compile", "rationalize"] {
        let o = rpgc(&[cmd, "specs/ad.rpg", "--set", "nope=1"]);
        assert_eq!(code(&o), 1, "{cmd}");
    }
}

#[test]
fn graph_formats() {
    let o = rpgc(&["graph", "specs/ap_rpg.rpg"]);
    assert_eq!(code(&o), 0);
    let dot = stdout(&o);
    assert!(dot.starts_with("digraph \"ap_rpg\""));
    assert!(dot.contains("\"adversary_m\" -> \"adversary\" [style=dashed"));
    assert!(dot.contains("label=\"-1 · U_victim(victim@0, adversary)\""), "{dot}");
    let o = rpgc(&["graph", "specs/ad_rpg.rpg", "--format", "json"]);
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).expect("json");
    assert_eq!(v["nodes"].as_array().map(Vec::len), Some(4));
    assert_eq!(v["edges"].as_array().map(Vec::len), Some(10));
}

#[test]
fn compile_prints_the_schedule() {
    let o = rpgc(&["compile", "specs/at_rpg.rpg"]);
    assert_eq!(code(&o), 0);
    let text = stdout(&o);
    assert!(text.contains("manipulator step (through the lookahead): adversary_m"), "{text}");
    let o = rpgc(&["compile", "specs/at_rpg.rpg", "--format", "json"]);
    let s: rpgc::compile::Schedule = serde_json::from_str(&stdout(&o)).expect("schedule json");
    assert!(s.has_manipulators());
    let o = rpgc(&["compile", "tests/fixtures/graph/err/weight.rpg"]);
    assert_eq!(code(&o), 1);
    assert!(stdout(&o).is_empty());
}

#[test]
fn rationalize_prints_a_spec_that_checks() {
    let o = rpgc(&["rationalize", "specs/ad.rpg", "--eps", "0.05"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let (_dir, path) = temp_file("out.rpg", &o.stdout);
    let o = rpgc(&["check", path.to_str().expect("utf-8 path")]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert_eq!(code(&rpgc(&["rationalize", "specs/ad.rpg", "--eps", "2"])), 2);
    // Errors other than rationality still fail.
    assert_eq!(code(&rpgc(&["rationalize", "tests/fixtures/graph/err/unknown_agent.rpg"])), 1);
}

/// The rationalized AD spec keeps `for` and `param lambda`, so it sweeps like the
/// hand-written AD-RPG: `--set n=3` checks and compiles to six agents.
#[test]
fn rationalized_ad_keeps_its_loops_and_params_and_sweeps_with_set() {
    let o = rpgc(&["rationalize", "specs/ad.rpg"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("for i in 0..n {") && text.contains("param lambda = 0.25"), "{text}");
    assert!(text.contains("b[i] -> (b[i], b_m[i]) : 1 - n * eps"), "{text}");
    let (_dir, path) = temp_file("ad_rpg.rpg", &o.stdout);
    let path = path.to_str().expect("utf-8 path");
    let o = rpgc(&["check", path, "--set", "n=3", "--set", "lambda=0.5"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let o = rpgc(&["compile", path, "--set", "n=3", "--format", "json"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    let s: rpgc::compile::Schedule = serde_json::from_str(&stdout(&o)).expect("schedule json");
    assert_eq!(s.agents.len(), 6, "three bases and their manipulators");
}

#[test]
fn bad_input_is_an_error_never_a_crash() {
    let garbage: Vec<u8> =
        (0..4096u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
    let (_d1, binary) = temp_file("binary.rpg", &garbage);
    let (_d2, empty) = temp_file("empty.rpg", b"");
    let (_d3, big) = temp_file("big.rpg", &vec![b'a'; 10 * 1024 * 1024]);
    let mut almost = b"algorithm big\n".to_vec();
    almost.extend(std::iter::repeat_n(b"base b\n".as_slice(), 100_000).flatten());
    let (_d4, long) = temp_file("long.rpg", &almost);
    let (_d5, text_garbage) =
        temp_file("text.rpg", "algorithm x\n\u{1F600} -> ((( : ]]]".as_bytes());
    let cases = [
        (binary.to_str().expect("path"), "rpgc::input"),
        (empty.to_str().expect("path"), "rpgc::syntax"),
        (big.to_str().expect("path"), "rpgc::input"),
        (long.to_str().expect("path"), "rpgc::expansion_limit"),
        (text_garbage.to_str().expect("path"), "rpgc::syntax"),
        ("does/not/exist.rpg", "rpgc::input"),
        ("specs", "rpgc::input"),
    ];
    for (path, want) in cases {
        for cmd in ["check", "graph", "compile", "rationalize"] {
            let o = rpgc(&[cmd, path]);
            assert_eq!(code(&o), 1, "{cmd} {path}: {}", stderr(&o));
            assert!(stderr(&o).contains(want), "{cmd} {path}: {}", stderr(&o));
        }
    }
}

#[test]
fn help_explains_each_subcommand() {
    for cmd in ["check", "graph", "compile", "rationalize"] {
        let o = rpgc(&[cmd, "--help"]);
        assert_eq!(code(&o), 0);
        assert!(stdout(&o).contains("--set"), "{cmd}");
    }
}

#[test]
fn comedi_checks_compiles_and_trains_convention_after_convention() {
    let root = env!("CARGO_MANIFEST_DIR");
    let spec = format!("{root}/specs/comedi.rpg");
    assert_eq!(code(&rpgc(&["check", &spec])), 0);
    let out = rpgc(&["compile", &spec, "--set", "k=1"]);
    assert_eq!(code(&out), 0);
    assert!(
        stdout(&out).contains("g3   inner  (c | x[0] ~> c, c | x[0] ~> c)"),
        "{}",
        stdout(&out)
    );
    let dir = tempfile::tempdir().expect("temp dir");
    let path = |name: &str| dir.path().join(name).to_str().expect("path").to_string();
    let (first, second, rpg) = (path("conv0"), path("conv1"), path("rpg"));
    let train = |extra: &[&str], out: &str| {
        let mut args = vec!["train", &spec, "--env", "storm:sabotage", "--updates", "2"];
        args.extend_from_slice(extra);
        args.extend_from_slice(&["--out", out, "--quiet"]);
        rpgc(&args)
    };
    // The bare command trains the first convention (the spec's default k = 0).
    let out = train(&[], &first);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let load = format!("x[0]={first}:c");
    let out = train(&["--set", "k=1", "--load", &load], &second);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let metrics = std::fs::read_to_string(dir.path().join("conv1/metrics.jsonl")).expect("metrics");
    assert!(metrics.contains("(mixed) (after)"), "{metrics}");
    // The RPG version trains too: its manipulator's mixed terms are rolled out between
    // looked-ahead conventions (an outer mixed group).
    let rpg_spec = format!("{root}/specs/comedi_rpg.rpg");
    let out = rpgc(&[
        "train",
        &rpg_spec,
        "--env",
        "storm:sabotage",
        "--updates",
        "1",
        "--load",
        &load,
        "--set",
        "k=1",
        "--out",
        &rpg,
        "--quiet",
    ]);
    assert_eq!(code(&out), 0, "{}", stderr(&out));
    let metrics = std::fs::read_to_string(dir.path().join("rpg/metrics.jsonl")).expect("metrics");
    assert!(metrics.contains("(mixed outer) (after)"), "{metrics}");
}

#[test]
fn degenerate_sets_fail_at_check_time() {
    let root = env!("CARGO_MANIFEST_DIR");
    let spec = format!("{root}/specs/ad.rpg");
    for (set, want) in [("n=0", "rpgc::no_learner"), ("n=-1", "rpgc::reversed_range")] {
        let out = rpgc(&["check", &spec, "--set", set]);
        assert_eq!(code(&out), 1, "{set}");
        assert!(stderr(&out).contains(want), "{set}: {}", stderr(&out));
    }
}

/// Every command that reads a spec takes a shipped spec's bare name from a directory without
/// spec files, as `rpgc train` does; a rationalized shipped spec's header names its `--set`;
/// a mistyped name gets the nearest shipped one.
#[test]
fn shipped_spec_names_resolve_in_every_command_that_reads_a_spec() {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = |args: &[&str]| common::rpgc_in(dir.path(), args);
    for cmd in ["check", "graph", "compile"] {
        let o = run(&[cmd, "ad_rpg"]);
        assert_eq!(code(&o), 0, "{cmd}: {}", stderr(&o));
    }
    let o = run(&["rationalize", "comedi", "--set", "k=2"]);
    assert_eq!(code(&o), 0, "{}", stderr(&o));
    assert!(stdout(&o).starts_with("// Generated by `rpgc rationalize comedi --set k=2 --eps 0.1`"));
    let o = run(&["compile", "ad_rgp"]);
    assert_eq!(code(&o), 1);
    assert!(stderr(&o).contains("did you mean the shipped spec `ad_rpg`?"), "{}", stderr(&o));
}
