//! `rationalize(X)` is isomorphic (petgraph VF2 on the term-incidence graph: roles, the
//! shapes relation, learner/owner/partner of every term, seats and weights) to the
//! hand-written `X_rpg.rpg`, for AP, AT, PAIRED and AD.

use std::path::PathBuf;

use rpgc::compile::{check_source, rationalize_source};
use rpgc::graph::rationalize::same_shape;
use rpgc::graph::Algorithm;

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
