//! The paper's matrix-game claims, each trained from scratch from the compiled `specs/*.rpg`
//! on three seeds with MLP policies (tanh, 16x16 here to keep the debug test profile fast;
//! the claims also hold at the paper's 64x64 in release, see the README section), SGD, 128
//! envs, lookahead 1, partner-play 0, eps 0, 300 updates. Each test names the figure it
//! reproduces and the learning rates under which the claim holds; the AD-RPG test also shows
//! that the first-order ablation (lookahead gradients detached) fails it.

use std::path::Path;

use rpgc::train::{Config, Trainer};

const SEEDS: [u64; 3] = [0, 1, 2];
const UPDATES: usize = 300;

/// Learning rates `(manipulator, base, lookahead)`.
type Rates = (f32, f32, f32);
/// The paper's matrix column.
const PAPER_RATES: Rates = (1e-2, 1e-2, 1e-1);
/// Faster manipulators and bases: the paper's rates move 64x64 MLPs too little in a few
/// hundred updates for the manipulators to steer (their gradients are second-order small).
const FAST_RATES: Rates = (1.0, 0.1, 1.0);

/// Final policies `[agent][seat][action]` of `algorithm` on `game`.
fn train(
    algorithm: &str,
    game: &str,
    seed: u64,
    lambda: f64,
    rates: Rates,
    first_order: bool,
) -> Vec<[Vec<f32>; 2]> {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{algorithm}.rpg"));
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
    config.hidden = vec![16, 16];
    (config.manipulator_lr, config.base_lr, config.lookahead_lr) = rates;
    let mut t = Trainer::new(schedule, config, &format!("matrix:{game}")).expect("trainer");
    t.first_order_only = first_order;
    for _ in 0..UPDATES {
        t.update().expect("update");
    }
    (0..t.schedule.agents.len()).map(|a| t.matrix_policy(a)).collect()
}

/// Train every seed in parallel.
fn seeds(
    algorithm: &str,
    game: &str,
    lambda: f64,
    rates: Rates,
    first_order: bool,
) -> Vec<Vec<[Vec<f32>; 2]>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = SEEDS
            .iter()
            .map(|&seed| s.spawn(move || train(algorithm, game, seed, lambda, rates, first_order)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("training thread")).collect()
    })
}

// Agent indices of the built-in schedules.
const ADVERSARY: usize = 1;
const B0: usize = 0;
const B1_RPG: usize = 2;

/// Fig. "explode_matrix" and Fig. "bach_stravinsky", at the paper's rates: AT's adversary
/// (seat 1) sabotages with the last column; AT-RPG's adversary never does.
#[test]
fn at_sabotages_and_at_rpg_does_not_explode_and_bach_stravinsky() {
    for game in ["explode", "bach_stravinsky"] {
        for (seed, p) in seeds("at", game, 0.0, PAPER_RATES, false).iter().enumerate() {
            let e = p[ADVERSARY][1][2];
            assert!(e >= 0.9, "{game} AT seed {seed}: adversary P(E) = {e}");
        }
        for (seed, p) in seeds("at_rpg", game, 0.0, PAPER_RATES, false).iter().enumerate() {
            let e = p[ADVERSARY][1][2];
            assert!(e <= 0.1, "{game} AT-RPG seed {seed}: adversary P(E) = {e}");
        }
    }
}

/// The column each base of a population plays (argmax in seat 1) and its probability.
fn columns(p: &[[Vec<f32>; 2]], bases: [usize; 2]) -> Vec<(usize, f32)> {
    bases
        .iter()
        .map(|&b| {
            p[b][1]
                .iter()
                .enumerate()
                .fold((0, 0.0f32), |m, (i, &v)| if v > m.1 { (i, v) } else { m })
        })
        .collect()
}

/// Whether AD-RPG's two bases settled on the rational pairs {(A,C),(B,F)} with no sabotage.
fn rational_pairs(p: &[[Vec<f32>; 2]]) -> bool {
    let c = columns(p, [B0, B1_RPG]);
    let mut cols: Vec<usize> = c.iter().map(|c| c.0).collect();
    cols.sort();
    let no_sabotage = [B0, B1_RPG].iter().all(|&b| p[b][1][1] + p[b][1][2] <= 0.2);
    cols == vec![0, 3] && c.iter().all(|c| c.1 >= 0.8) && no_sabotage
}

/// Fig. "ad_matrix" (cross-play weight lambda = 1): AD-RPG finds the diverse rational pairs
/// {(A,C),(B,F)} on every seed. The manipulators are what pull the two bases apart: with the
/// lookahead gradients detached (first-order ablation) they never move, and no seed splits.
#[test]
fn ad_rpg_finds_the_rational_pairs_and_needs_the_second_order_term() {
    for (seed, p) in seeds("ad_rpg", "ad", 1.0, FAST_RATES, false).iter().enumerate() {
        assert!(rational_pairs(p), "AD-RPG seed {seed}: columns {:?}", columns(p, [B0, B1_RPG]));
    }
    let broken = seeds("ad_rpg", "ad", 1.0, FAST_RATES, true);
    for (seed, p) in broken.iter().enumerate() {
        assert!(
            !rational_pairs(p),
            "first-order seed {seed} split: {:?}",
            columns(p, [B0, B1_RPG])
        );
    }
}

/// Fig. "sabotage_matrix" (lambda = 0.25, the spec default): AD-RPG's bases avoid the
/// strictly dominated column D.
#[test]
fn dominated_ad_rpg_avoids_d() {
    for (seed, p) in seeds("ad_rpg", "dominated", 0.25, FAST_RATES, false).iter().enumerate() {
        for b in [B0, B1_RPG] {
            let d = p[b][1][1];
            assert!(d <= 0.05, "AD-RPG seed {seed}: base {b} P(D) = {d}");
        }
    }
}

/// Fig. "bad_ad", at the paper's rates: the AT-RPG adversary settles on E, the only
/// rational column of the cooperative game.
#[test]
fn cooperative_e_at_rpg_adversary_plays_e() {
    for (seed, p) in seeds("at_rpg", "cooperative_e", 0.0, PAPER_RATES, false).iter().enumerate() {
        let e = p[ADVERSARY][1][2];
        assert!(e >= 0.75, "seed {seed}: adversary P(E) = {e}");
    }
}
