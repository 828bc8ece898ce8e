//! The paper's matrix-game claims (appendix "Additional results / Matrix Games" and the AD
//! comparison), each trained from scratch from the compiled `specs/*.rpg` on three seeds with the matrix defaults (781
//! updates, 128 envs, lookahead 1, partner-play 0). Each test names the figure it reproduces
//! and the settings under which the claim holds.

use std::path::Path;

use rpgc::train::{Config, Trainer};

const SEEDS: [u64; 3] = [0, 1, 2];

/// Final policies `[agent][seat][action]` of `algorithm` on `game`.
fn train(
    algorithm: &str,
    game: &str,
    seed: u64,
    lambda: f64,
    first_order: bool,
) -> Vec<[Vec<f32>; 2]> {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{algorithm}.rpg"));
    // The matrix column of the paper's table: partner-play 0.
    let mut sets = Vec::new();
    if algorithm.ends_with("_rpg") {
        sets.push(("eps".to_string(), 0.0));
    }
    if algorithm.starts_with("ad") {
        sets.push(("lambda".to_string(), lambda));
    }
    let schedule = rpgc::compile::compile_file(&spec, &sets).expect("spec compiles");
    let names: Vec<&str> = schedule.agents.iter().map(|a| a.name.as_str()).collect();
    let expected: &[&str] = match algorithm {
        "at" => &["victim", "adversary"],
        "at_rpg" => &["victim", "adversary", "adversary_m"],
        "ad" => &["b[0]", "b[1]"],
        _ => &["b[0]", "m[0]", "b[1]", "m[1]"],
    };
    assert_eq!(names, expected, "agent order the tests index by");
    let mut config = Config::defaults("matrix", 0.0);
    config.seed = seed;
    let updates = config.updates;
    let mut t = Trainer::new(schedule, config, &format!("matrix:{game}")).expect("trainer");
    t.first_order_only = first_order;
    for _ in 0..updates {
        t.update().expect("update");
    }
    (0..t.schedule.agents.len()).map(|a| t.matrix_policy(a)).collect()
}

/// Train every seed in parallel.
fn seeds(algorithm: &str, game: &str, lambda: f64, first_order: bool) -> Vec<Vec<[Vec<f32>; 2]>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = SEEDS
            .iter()
            .map(|&seed| s.spawn(move || train(algorithm, game, seed, lambda, first_order)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("training thread")).collect()
    })
}

// Agent indices of the built-in schedules.
const VICTIM: usize = 0;
const ADVERSARY: usize = 1;
const B0: usize = 0;
const B1_RPG: usize = 2;
const B1: usize = 1;

/// Fig. "explode_matrix" (and Fig. "bach_stravinsky", "chicken"): AT's adversary (seat 1)
/// sabotages with the last column; AT-RPG's adversary never does.
#[test]
fn at_sabotages_and_at_rpg_does_not_explode_and_bach_stravinsky() {
    for game in ["explode", "bach_stravinsky"] {
        for (seed, p) in seeds("at", game, 0.0, false).iter().enumerate() {
            let e = p[ADVERSARY][1][2];
            assert!(e >= 0.9, "{game} AT seed {seed}: adversary P(E) = {e}");
        }
        for (seed, p) in seeds("at_rpg", game, 0.0, false).iter().enumerate() {
            let e = p[ADVERSARY][1][2];
            assert!(e <= 0.1, "{game} AT-RPG seed {seed}: adversary P(E) = {e}");
        }
    }
}

/// Fig. "chicken": AT and AT-RPG agree: the adversary plays D, the victim the safe A.
#[test]
fn chicken_adversary_plays_d_and_victim_a() {
    for algorithm in ["at", "at_rpg"] {
        for (seed, p) in seeds(algorithm, "chicken", 0.0, false).iter().enumerate() {
            let (d, a) = (p[ADVERSARY][1][1], p[VICTIM][0][0]);
            assert!(d >= 0.9 && a >= 0.9, "{algorithm} seed {seed}: P(D) = {d}, P(A) = {a}");
        }
    }
}

/// Fig. "bad_ad": the AT-RPG adversary settles on E, the only rational column.
#[test]
fn cooperative_e_at_rpg_adversary_plays_e() {
    for (seed, p) in seeds("at_rpg", "cooperative_e", 0.0, false).iter().enumerate() {
        let e = p[ADVERSARY][1][2];
        assert!(e >= 0.75, "seed {seed}: adversary P(E) = {e}");
    }
}

/// The column each base of a population plays (argmax in seat 1) and its probability.
fn columns(p: &[[Vec<f32>; 2]], bases: [usize; 2]) -> Vec<(usize, f32)> {
    bases
        .iter()
        .map(|&b| {
            let col = &p[b][1];
            let (i, v) = col
                .iter()
                .enumerate()
                .fold((0, 0.0f32), |m, (i, &v)| if v > m.1 { (i, v) } else { m });
            (i, v)
        })
        .collect()
}

/// Fig. "ad_matrix" (cross-play weight lambda = 1, the reference demo's value): AD finds
/// {(A,D),(B,E)}; AD-RPG finds {(A,C),(B,F)}.
#[test]
fn ad_sabotages_and_ad_rpg_finds_the_rational_pairs() {
    for (seed, p) in seeds("ad", "ad", 1.0, false).iter().enumerate() {
        let mut cols: Vec<usize> = columns(p, [B0, B1]).iter().map(|c| c.0).collect();
        cols.sort();
        let rows: Vec<f32> =
            [B0, B1].iter().map(|&b| p[b][0].iter().cloned().fold(0.0, f32::max)).collect();
        assert_eq!(cols, vec![1, 2], "AD seed {seed}: columns {:?}", columns(p, [B0, B1]));
        assert!(rows.iter().all(|&r| r >= 0.9), "AD seed {seed}: rows {rows:?}");
    }
    for (seed, p) in seeds("ad_rpg", "ad", 1.0, false).iter().enumerate() {
        let c = columns(p, [B0, B1_RPG]);
        let mut cols: Vec<usize> = c.iter().map(|c| c.0).collect();
        cols.sort();
        assert_eq!(cols, vec![0, 3], "AD-RPG seed {seed}: columns {c:?}");
        assert!(c.iter().all(|c| c.1 >= 0.8), "AD-RPG seed {seed}: {c:?}");
        for b in [B0, B1_RPG] {
            let sabotage = p[b][1][1] + p[b][1][2];
            assert!(sabotage <= 0.2, "AD-RPG seed {seed}: P(D or E) = {sabotage}");
        }
    }
}

/// Fig. "sabotage_matrix": AD (lambda = 1) plays the dominated D; AD-RPG (lambda = 0.25,
/// the spec default) avoids it.
#[test]
fn dominated_ad_plays_d_and_ad_rpg_avoids_it() {
    for (seed, p) in seeds("ad", "dominated", 1.0, false).iter().enumerate() {
        let d = p[B0][1][1].max(p[B1][1][1]);
        assert!(d >= 0.9, "AD seed {seed}: P(D) = {d}");
    }
    for (seed, p) in seeds("ad_rpg", "dominated", 0.25, false).iter().enumerate() {
        for b in [B0, B1_RPG] {
            let d = p[b][1][1];
            assert!(d <= 0.05, "AD-RPG seed {seed}: base {b} P(D) = {d}");
        }
    }
}

/// The reference implementation's demo (AD-RPG, n = 2, lambda = 1, eps = 0): one base plays
/// row 0, the other row 2 (the reference prints ≈0.98 and ≈0.99). With the second-order
/// term removed the manipulators cannot steer and no seed reaches that split.
#[test]
fn demo_ad_rpg_splits_rows_and_needs_the_second_order_term() {
    let split = |p: &[[Vec<f32>; 2]]| {
        let best: Vec<(usize, f32)> = [B0, B1_RPG]
            .iter()
            .map(|&b| {
                p[b][0]
                    .iter()
                    .enumerate()
                    .fold((0, 0.0f32), |m, (i, &v)| if v > m.1 { (i, v) } else { m })
            })
            .collect();
        let mut rows: Vec<usize> = best.iter().map(|r| r.0).collect();
        rows.sort();
        (rows == vec![0, 2] && best.iter().all(|r| r.1 >= 0.95), best)
    };
    for (seed, p) in seeds("ad_rpg", "demo", 1.0, false).iter().enumerate() {
        let (ok, best) = split(p);
        assert!(ok, "seed {seed}: {best:?}");
    }
    // Without the second-order term the manipulators get no gradient, the bases merely
    // best-respond to their random initial manipulators, and the claim fails on some seed.
    let broken = seeds("ad_rpg", "demo", 1.0, true);
    assert!(broken.iter().any(|p| !split(p).0), "the first-order ablation passed every seed");
}
