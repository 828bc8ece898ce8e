//! `rationalize(X)` is isomorphic (petgraph VF2 on the term-incidence graph: roles, the
//! shapes relation, learner/owner/partner of every term, seats and weights) to the
//! hand-written `X_rpg.rpg`, for AP, AT, PAIRED and AD; and the output that keeps params,
//! loops and guards expands, at every param point tried, to the transform of the input
//! expanded at that point.

use std::path::PathBuf;

use rpgc::compile::{analyze, check_source, rationalize_source};
use rpgc::graph::rationalize::{rationalize, same_shape};
use rpgc::graph::Algorithm;
use rpgc::spec::pretty::pretty;

fn load(name: &str, sets: &[(String, f64)]) -> (String, Algorithm) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("specs/{name}.rpg"));
    let src = std::fs::read_to_string(&path).expect("spec");
    let alg = check_source(name, &src, sets)
        .unwrap_or_else(|e| panic!("{}", e.render_plain(80)))
        .algorithm;
    (src, alg)
}

fn rationalized(name: &str, eps: f64, sets: &[(String, f64)]) -> Algorithm {
    let (src, _) = load(name, sets);
    let text = rationalize_source(name, &src, sets, eps)
        .unwrap_or_else(|e| panic!("{}", e.render_plain(80)));
    check_source("out", &text, &[])
        .unwrap_or_else(|e| panic!("{text}\n{}", e.render_plain(80)))
        .algorithm
}

#[test]
fn rationalized_baselines_match_the_hand_written_rpg_specs() {
    for (base, eps) in [("ap", 0.1), ("at", 0.1), ("paired", 0.1), ("ad", 0.05)] {
        let ours = rationalized(base, eps, &[]);
        let (_, theirs) = load(&format!("{base}_rpg"), &[]);
        assert!(same_shape(&ours, &theirs), "rationalize({base}) differs from {base}_rpg");
    }
}

#[test]
fn isomorphism_sees_weights_seats_and_population_size() {
    // A different eps changes the weights.
    let (_, ap_rpg) = load("ap_rpg", &[]);
    assert!(!same_shape(&rationalized("ap", 0.2, &[]), &ap_rpg));
    // AD with three policies against AD-RPG with three (n scales 1 - n·eps and lambda/(n-1)).
    let n3 = [("n".to_string(), 3.0)];
    let (_, ad_rpg3) = load("ad_rpg", &n3);
    assert!(same_shape(&rationalized("ad", 0.05, &n3), &ad_rpg3));
    let (_, ad_rpg2) = load("ad_rpg", &[]);
    assert!(!same_shape(&rationalized("ad", 0.05, &n3), &ad_rpg2));
    // Removing the seat pins is a different graph.
    let unpinned = "algorithm x\nparam eps = 0.1\nfixed victim\nbase adversary\nmanipulator adversary_m shapes adversary\n\
        adversary -> (adversary, adversary_m) : 1 - eps\nadversary -> (adversary, victim) : eps\n\
        adversary_m -> (victim, adversary) : -1\n";
    let alg = check_source("x", unpinned, &[]).expect("checks").algorithm;
    assert!(!same_shape(&alg, &ap_rpg));
}

#[test]
fn rational_specs_are_left_alone_except_the_new_eps() {
    // SP and the RPG specs have no irrational term: the transform adds no manipulator.
    for name in ["sp", "ap_rpg", "ad_rpg"] {
        let (_, original) = load(name, &[]);
        assert!(same_shape(&rationalized(name, 0.1, &[]), &original), "{name}");
    }
}

/// The first line of the kept-structure output's note.
const KEPT: &str = "// Params, loops and guards kept";
/// The first words of the expanded fallback's note.
const UNROLLED: &str = "// Loops unrolled and params fixed at these values, since ";

/// The transform of `src` expanded at `sets`: the reference the kept output must equal.
fn expanded_transform(src: &str, sets: &[(String, f64)], eps: f64) -> Algorithm {
    let (alg, problems) = analyze(src, sets);
    let alg = alg.unwrap_or_else(|| panic!("expands: {problems:?}"));
    let text = pretty(&rationalize(&alg, eps).expect("the expanded transform applies"));
    check_source("expanded", &text, &[])
        .unwrap_or_else(|e| panic!("{text}\n{}", e.render_plain(80)))
        .algorithm
}

/// Every combination of the given values, as `--set` lists.
fn grid(axes: &[(&str, &[f64])]) -> Vec<Vec<(String, f64)>> {
    let mut points: Vec<Vec<(String, f64)>> = vec![Vec::new()];
    for (name, values) in axes {
        points = points
            .iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut q = p.clone();
                    q.push((name.to_string(), *v));
                    q
                })
            })
            .collect();
    }
    points
}

/// Rationalizes `src` at `sets` and asserts that the output kept its structure and that at
/// every point of `axes` it expands to the expanded transform of `src` at that point (an
/// `eps` axis sets the partner-play weight, or the spec's own `eps` where it has one).
fn assert_kept_equivalent(label: &str, src: &str, sets: &[(String, f64)], axes: &[(&str, &[f64])]) {
    let eps = 0.1;
    let text = rationalize_source(label, src, sets, eps)
        .unwrap_or_else(|e| panic!("{label}: {}", e.render_plain(80)));
    assert!(text.lines().nth(1).is_some_and(|l| l.starts_with(KEPT)), "{label}:\n{text}");
    // A spec with its own `eps` keeps it, and the output declares no second one.
    let own_eps = analyze(src, sets).0.is_some_and(|a| a.params.contains_key("eps"));
    for point in grid(axes) {
        let point_eps = point.iter().find(|(k, _)| k == "eps" && !own_eps).map_or(eps, |(_, v)| *v);
        let input_point: Vec<(String, f64)> =
            point.iter().filter(|(k, _)| k != "eps" || own_eps).cloned().collect();
        let ours = check_source(label, &text, &point)
            .unwrap_or_else(|e| panic!("{label} at {point:?}:\n{text}\n{}", e.render_plain(80)))
            .algorithm;
        let theirs = expanded_transform(src, &input_point, point_eps);
        assert!(same_shape(&ours, &theirs), "{label} at {point:?}:\n{text}");
    }
}

fn spec_text(rel: &str) -> String {
    std::fs::read_to_string(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)).expect(rel)
}

#[test]
fn kept_structure_equals_the_expanded_transform_of_every_shipped_baseline() {
    let eps: &[f64] = &[0.05, 0.1];
    assert_kept_equivalent(
        "ad",
        &spec_text("specs/ad.rpg"),
        &[],
        &[("n", &[2.0, 3.0, 4.0]), ("lambda", &[0.25, 0.5]), ("eps", eps)],
    );
    // CoMeDi's first convention (k = 0) is plain self-play, rational; from k = 1 on it
    // minimizes cross-play, so it is rationalized at k = 1 and swept from there.
    assert_kept_equivalent(
        "comedi",
        &spec_text("specs/comedi.rpg"),
        &[("k".to_string(), 1.0)],
        &[("k", &[1.0, 2.0, 3.0]), ("alpha", &[1.0, 0.5]), ("beta", &[0.1, 0.3]), ("eps", eps)],
    );
    for name in ["ap", "at", "paired"] {
        assert_kept_equivalent(
            name,
            &spec_text(&format!("specs/{name}.rpg")),
            &[],
            &[("eps", eps)],
        );
    }
    // Fixtures whose only errors are rationality errors.
    let src = spec_text("tests/fixtures/graph/err/rationality.rpg");
    assert_kept_equivalent("rationality", &src, &[], &[("eps", eps)]);
    let src = spec_text("tests/fixtures/graph/err/comedi_rational.rpg");
    assert_kept_equivalent("comedi_rational", &src, &[], &[("alpha", &[1.0, 2.0]), ("eps", eps)]);
}

#[test]
fn kept_structure_leaves_rational_specs_and_fixtures_as_they_were() {
    assert_kept_equivalent("sp", &spec_text("specs/sp.rpg"), &[], &[]);
    assert_kept_equivalent("minimal", &spec_text("tests/fixtures/spec/ok/minimal.rpg"), &[], &[]);
    // These declare their own `eps`, which the output keeps (no second one is added).
    for (name, axes) in [
        ("design_ad_rpg", &[("n", &[2.0, 3.0][..]), ("lambda", &[0.25, 0.5][..])][..]),
        ("design_ap_rpg", &[("eps", &[0.1, 0.2][..])][..]),
    ] {
        let src = spec_text(&format!("tests/fixtures/spec/ok/{name}.rpg"));
        assert_kept_equivalent(name, &src, &[], axes);
    }
}

/// Loops the kept transform counts: a triangle (`i + 1..n`, so `1 - (n - i) * eps`), a
/// product of two loops with a `!=` guard, a mixed term in a loop, and partners with the
/// base in either seat.
#[test]
fn kept_structure_counts_partners_through_nested_and_triangular_loops() {
    let triangle = "algorithm tri\nallow irrational\nparam n = 3\nfor i in 0..n {\n base b[i]\n\
        b[i] -> (b[i]@0, b[i]) : -1\n for j in i + 1..n { b[i] -> (b[j], b[i]@1) : 1 }\n}\n";
    let text = rationalize_source("tri", triangle, &[], 0.1).expect("rationalizes");
    assert!(text.contains("b[i] -> (b[i], b_m[i]) : 1 - (n - i) * eps"), "{text}");
    assert_kept_equivalent("tri", triangle, &[], &[("n", &[1.0, 2.0, 3.0, 5.0])]);

    let grid_of_fixed = "algorithm nest\nallow irrational\nparam n = 3\n\
        for j in 0..n { for l in 0..n { fixed x[j][l] } }\nbase a\na -> (a, a) : -1\n\
        for j in 0..n { for l in 0..n if l != j { a -> (x[j][l]@0, a) : 1 } }\n";
    let text = rationalize_source("nest", grid_of_fixed, &[], 0.05).expect("rationalizes");
    assert!(text.contains("a -> (a, a_m) : 1 - (1 + n * n - n) * eps"), "{text}");
    assert_kept_equivalent("nest", grid_of_fixed, &[], &[("n", &[1.0, 2.0, 3.0])]);

    let mixed =
        "algorithm mb\nallow irrational\nparam n = 2\nfor i in 0..n { fixed x[i] }\nbase b\n\
        b -> (b, b) : 1\nfor i in 0..n { b -> (x[i] ~> b, b@1) after : -0.5 }\n";
    let text = rationalize_source("mb", mixed, &[], 0.1).expect("rationalizes");
    assert!(text.contains("b -> (b, b_m) : 1 - (1 + n) * eps"), "{text}");
    assert!(text.contains("b -> (x[i] ~> b@0, b) after : eps"), "{text}");
    assert_kept_equivalent("mb", mixed, &[], &[("n", &[1.0, 2.0, 4.0])]);

    let seats =
        "algorithm s\nallow irrational\nparam n = 2\nfor i in 0..n { fixed v[i] }\nbase a\n\
        for i in 0..n {\n a -> (v[i]@0, a) : -1\n a -> (a@0, v[i]) : -1\n}\n";
    let text = rationalize_source("s", seats, &[], 0.1).expect("rationalizes");
    assert!(
        text.contains("a -> (a, v[i]) : eps"),
        "one unpinned partner-play term per v[i]:\n{text}"
    );
    assert_kept_equivalent("s", seats, &[], &[("n", &[1.0, 2.0, 3.0])]);
}

/// Where no uniform rewrite exists or the text does not prove one, the output is the
/// expanded transform, and its header says why.
#[test]
fn structures_without_a_provable_rewrite_fall_back_to_the_expanded_transform() {
    let cases = [
        // b[0] is irrational, b[1] and b[2] are not.
        (
            "algorithm p\nallow irrational\nparam n = 3\nfor i in 0..n {\n base b[i]\n b[i] -> (b[i], b[i]) : 1\n\
             if i == 0 { b[i] -> (b[i], b[i]) : -1 }\n}\n",
            "irrational terms in some iterations and not in others",
        ),
        // j = i names b[i] a second time: the expanded transform counts it once.
        (
            "algorithm d\nallow irrational\nparam n = 3\nfor i in 0..n {\n base b[i]\n b[i] -> (b[i], b[i]) : 1\n\
             for j in 0..n { b[i] -> (b[i], b[j]) : -1 }\n}\n",
            "may name the same agent",
        ),
        // A term of b[2] written outside the loop that declares it.
        (
            "algorithm o\nallow irrational\nparam n = 3\nfor i in 0..n {\n base b[i]\n b[i] -> (b[i], b[i]) : -1\n}\n\
             b[2] -> (b[2], b[0]) : 1\n",
            "outside its declaration's loop",
        ),
        // An `if` around a partner term: the partner count differs between iterations.
        (
            "algorithm f\nallow irrational\nparam n = 3\nfixed c\nfixed d\nfor i in 0..n {\n base b[i]\n\
             b[i] -> (c, b[i]) : 1\n if i == 0 { b[i] -> (b[i], d) : 1 }\n}\n",
            "cannot be counted",
        ),
    ];
    for (src, why) in cases {
        let text = rationalize_source("fallback", src, &[], 0.1).expect("rationalizes");
        let note = text.lines().nth(1).unwrap_or_default();
        assert!(note.starts_with(UNROLLED) && note.contains(why), "{note}\n{text}");
        assert!(!text.contains("for "), "{text}");
        let ours = check_source("out", &text, &[]).expect("checks").algorithm;
        assert!(same_shape(&ours, &expanded_transform(src, &[], 0.1)), "{text}");
    }
}
