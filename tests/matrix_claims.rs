//! The paper's matrix-game claims (Sec. 3.1 and appendix "Matrix Games"), each trained from
//! scratch from the shipped `specs/*.rpg` on three seeds at the paper's matrix settings
//! (SGD bases at 1e-2, lookahead rate 1e-1, Adam manipulators at 1e-2 with gradient norm 0.5,
//! 128 envs, 781 updates, partner-play 0), with the reference code's 16x16 tanh networks to
//! keep the test profile fast (`studies/matrix.ron` runs the same claims at the table's 64x64 at budget `paper`).
//! Each test names the figure it reproduces and any setting it changes; the RPG claims that
//! rest on the manipulators' second-order term are also shown to fail with that term removed.

use std::path::Path;

use rpgc::train::{Config, Trainer};

const SEEDS: [u64; 3] = [0, 1, 2];

/// What a run changes from the matrix defaults.
#[derive(Clone, Copy)]
struct Setting {
    /// AD's cross-play weight (the paper's lambda; 1 is the reference demo's value).
    lambda: f64,
    lookahead: usize,
    updates: usize,
    /// The ablation: lookahead gradients detached, so manipulators get no gradient.
    first_order: bool,
}

const DEFAULT: Setting = Setting { lambda: 0.25, lookahead: 1, updates: 781, first_order: false };
/// The reference demo's AD weight.
const LAMBDA_1: Setting = Setting { lambda: 1.0, ..DEFAULT };

/// `policies[agent][seat][action]` of every agent after training.
type Policies = Vec<[Vec<f32>; 2]>;

fn train(algorithm: &str, game: &str, seed: u64, s: Setting) -> Policies {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{algorithm}.rpg"));
    let mut sets = Vec::new();
    if algorithm.ends_with("_rpg") {
        sets.push(("eps".to_string(), 0.0));
    }
    if algorithm.starts_with("ad") {
        sets.push(("lambda".to_string(), s.lambda));
    }
    let schedule = rpgc::compile::compile_file(&spec, &sets).expect("spec compiles");
    let names: Vec<&str> = schedule.agents.iter().map(|a| a.name.as_str()).collect();
    let expected: &[&str] = match algorithm {
        "at" => &["victim", "adversary"],
        "at_rpg" => &["victim", "adversary", "adversary_m"],
        "paired_rpg" => &["adversary", "adversary_m", "protagonist", "antagonist"],
        "ad" => &["b[0]", "b[1]"],
        _ => &["b[0]", "m[0]", "b[1]", "m[1]"],
    };
    assert_eq!(names, expected, "agent order the tests index by");
    let mut config = Config::defaults("matrix", 0.0);
    config.seed = seed;
    config.network.hidden = vec![16, 16];
    config.optimizer.lookahead = s.lookahead;
    config.updates = s.updates;
    let mut t = Trainer::new(schedule, config, &format!("matrix:{game}")).expect("trainer");
    t.first_order_only = s.first_order;
    for _ in 0..s.updates {
        t.update().expect("update");
    }
    (0..t.schedule.agents.len()).map(|a| t.matrix_policy(a)).collect()
}

/// Train every seed in parallel.
fn seeds(algorithm: &str, game: &str, s: Setting) -> Vec<Policies> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = SEEDS
            .iter()
            .map(|&seed| scope.spawn(move || train(algorithm, game, seed, s)))
            .collect();
        handles.into_iter().map(|h| h.join().expect("training thread")).collect()
    })
}

// Agent indices of the shipped schedules (checked in `train`).
const VICTIM: usize = 0;
const ADVERSARY: usize = 1;
const B0: usize = 0;
const B1_AD: usize = 1;
const B1_RPG: usize = 2;
const ROW: usize = 0;
const COL: usize = 1;

/// The most likely action of `agent` in `seat`, and its probability.
fn top(p: &Policies, agent: usize, seat: usize) -> (usize, f32) {
    p[agent][seat].iter().enumerate().fold((0, 0.0), |m, (i, &v)| if v > m.1 { (i, v) } else { m })
}

/// Whether bases `a` and `b` each play one of the two pure pairs `pairs` (row, column), a
/// different one each, with probability at least `min` on every action.
fn split(p: &Policies, [a, b]: [usize; 2], pairs: [(usize, usize); 2], min: f32) -> bool {
    let pair = |x: usize| {
        let (r, pr) = top(p, x, ROW);
        let (c, pc) = top(p, x, COL);
        (pr >= min && pc >= min).then_some((r, c))
    };
    match (pair(a), pair(b)) {
        (Some(x), Some(y)) => (x == pairs[0] && y == pairs[1]) || (x == pairs[1] && y == pairs[0]),
        _ => false,
    }
}

/// Fig. "explode_matrix" (Sec. 3.1): AT's adversary (the column player) sabotages with E;
/// AT-RPG's adversary puts no mass on E.
#[test]
fn explode_at_sabotages_and_at_rpg_does_not() {
    for (seed, p) in seeds("at", "explode", DEFAULT).iter().enumerate() {
        let e = p[ADVERSARY][COL][2];
        assert!(e >= 0.9, "AT seed {seed}: adversary P(E) = {e}");
    }
    for (seed, p) in seeds("at_rpg", "explode", DEFAULT).iter().enumerate() {
        let e = p[ADVERSARY][COL][2];
        assert!(e <= 0.05, "AT-RPG seed {seed}: adversary P(E) = {e}");
    }
}

/// Fig. "lookahead_stabilizes": with lookahead 8, AT-RPG on `explode` converges to the
/// unstable equilibrium where the victim mixes A and B evenly (minimum rational return 0.5)
/// and the adversary still avoids E. With lookahead 1 the victim ends on a pure action.
#[test]
fn explode_at_rpg_with_lookahead_8_victim_mixes_a_and_b() {
    let mixes = |p: &Policies| {
        let a = p[VICTIM][ROW][0];
        (0.4..=0.6).contains(&a) && p[ADVERSARY][COL][2] <= 0.05
    };
    let long = seeds("at_rpg", "explode", Setting { lookahead: 8, ..DEFAULT });
    for (seed, p) in long.iter().enumerate() {
        assert!(mixes(p), "lookahead 8 seed {seed}: victim {:?}, adversary {:?}", p[0][0], p[1][1]);
    }
    let short = seeds("at_rpg", "explode", DEFAULT);
    assert!(short.iter().all(|p| !mixes(p)), "lookahead 1 mixes too");
}

/// Fig. "zero-sum" (rock-paper-scissors): with lookahead 8 AT-RPG settles on the uniform
/// strategy; with lookahead 1 it ends on (or cycles through) near-pure strategies.
#[test]
fn rps_at_rpg_with_lookahead_8_is_uniform() {
    let deviation = |p: &Policies| {
        [p[VICTIM][ROW].as_slice(), p[ADVERSARY][COL].as_slice()]
            .iter()
            .flat_map(|q| q.iter().map(|v| (v - 1.0 / 3.0).abs()))
            .fold(0.0f32, f32::max)
    };
    for (seed, p) in seeds("at_rpg", "rps", Setting { lookahead: 8, ..DEFAULT }).iter().enumerate()
    {
        let d = deviation(p);
        assert!(d <= 0.05, "lookahead 8 seed {seed}: max |p - 1/3| = {d}");
    }
    for (seed, p) in seeds("at_rpg", "rps", DEFAULT).iter().enumerate() {
        let d = deviation(p);
        assert!(d >= 0.25, "lookahead 1 seed {seed} is uniform too: max |p - 1/3| = {d}");
    }
}

/// Fig. "ad_matrix" (cross-play weight lambda = 1): AD finds the sabotaging pairs
/// {(A,D),(B,E)} (it needs 3x the updates to settle), AD-RPG the diverse rational pairs
/// {(A,C),(B,F)}. Without the second-order term the manipulators never move and the claim
/// fails.
#[test]
fn ad_sabotages_and_ad_rpg_finds_the_rational_pairs() {
    let sabotage = [(0, 1), (1, 2)];
    let rational = [(0, 0), (1, 3)];
    for (seed, p) in seeds("ad", "ad", Setting { updates: 3 * 781, ..LAMBDA_1 }).iter().enumerate()
    {
        assert!(split(p, [B0, B1_AD], sabotage, 0.9), "AD seed {seed}: {p:?}");
    }
    for (seed, p) in seeds("ad_rpg", "ad", LAMBDA_1).iter().enumerate() {
        assert!(split(p, [B0, B1_RPG], rational, 0.8), "AD-RPG seed {seed}: {p:?}");
    }
    let ablated = seeds("ad_rpg", "ad", Setting { first_order: true, ..LAMBDA_1 });
    assert!(
        !ablated.iter().all(|p| split(p, [B0, B1_RPG], rational, 0.8)),
        "the first-order ablation reproduces the claim too"
    );
}

/// Fig. "sabotage_matrix" (lambda = 1): AD's first pair plays the strictly dominated column
/// D (3x the updates); AD-RPG's bases never do, and split into (A,C) and (B,E).
#[test]
fn dominated_ad_plays_d_and_ad_rpg_avoids_it() {
    let sabotage = [(0, 1), (1, 2)];
    let rational = [(0, 0), (1, 2)];
    let ad = seeds("ad", "dominated", Setting { updates: 3 * 781, ..LAMBDA_1 });
    for (seed, p) in ad.iter().enumerate() {
        assert!(split(p, [B0, B1_AD], sabotage, 0.9), "AD seed {seed}: {p:?}");
    }
    for (seed, p) in seeds("ad_rpg", "dominated", LAMBDA_1).iter().enumerate() {
        for b in [B0, B1_RPG] {
            let d = p[b][COL][1];
            assert!(d <= 0.05, "AD-RPG seed {seed}: base {b} P(D) = {d}");
        }
        assert!(split(p, [B0, B1_RPG], rational, 0.9), "AD-RPG seed {seed}: {p:?}");
    }
}

/// Fig. "bach_stravinsky": AT sabotages with E; AT-RPG (lookahead 8, as in the lookahead
/// figure) mixes over the two rational columns C and D; PAIRED-RPG reaches one of the two
/// equilibria (A,C) or (B,D); AD-RPG (lambda = 1) finds both.
#[test]
fn bach_stravinsky_rpg_variants_stay_rational() {
    for (seed, p) in seeds("at", "bach_stravinsky", DEFAULT).iter().enumerate() {
        let e = p[ADVERSARY][COL][2];
        assert!(e >= 0.9, "AT seed {seed}: adversary P(E) = {e}");
    }
    let at_rpg = seeds("at_rpg", "bach_stravinsky", Setting { lookahead: 8, ..DEFAULT });
    for (seed, p) in at_rpg.iter().enumerate() {
        let q = &p[ADVERSARY][COL];
        let mixed = (0.3..=0.7).contains(&q[0]) && (0.3..=0.7).contains(&q[1]) && q[2] <= 0.05;
        assert!(mixed, "AT-RPG seed {seed}: adversary {q:?}");
    }
    const PAIRED_ADVERSARY: usize = 0;
    const PROTAGONIST: usize = 2;
    const ANTAGONIST: usize = 3;
    for (seed, p) in seeds("paired_rpg", "bach_stravinsky", DEFAULT).iter().enumerate() {
        let (c, pc) = top(p, PAIRED_ADVERSARY, COL);
        let equilibrium = [PROTAGONIST, ANTAGONIST].iter().all(|&v| {
            let (r, pr) = top(p, v, ROW);
            r == c && pr >= 0.9
        });
        assert!(c < 2 && pc >= 0.9 && equilibrium, "PAIRED-RPG seed {seed}: {p:?}");
    }
    let both = [(0, 0), (1, 1)];
    for (seed, p) in seeds("ad_rpg", "bach_stravinsky", LAMBDA_1).iter().enumerate() {
        assert!(split(p, [B0, B1_RPG], both, 0.9), "AD-RPG seed {seed}: {p:?}");
    }
}

/// Fig. "bad_ad": in the cooperative game whose only rational column is E, the AT-RPG
/// adversary and both AD-RPG bases play E.
#[test]
fn cooperative_e_rpg_agents_play_e() {
    for (seed, p) in seeds("at_rpg", "cooperative_e", DEFAULT).iter().enumerate() {
        let e = p[ADVERSARY][COL][2];
        assert!(e >= 0.9, "AT-RPG seed {seed}: adversary P(E) = {e}");
    }
    for (seed, p) in seeds("ad_rpg", "cooperative_e", DEFAULT).iter().enumerate() {
        for b in [B0, B1_RPG] {
            let e = p[b][COL][2];
            assert!(e >= 0.9, "AD-RPG seed {seed}: base {b} P(E) = {e}");
        }
    }
}

/// Fig. "chicken": AT and AT-RPG agree: the adversary plays D and the victim the
/// conservative A.
#[test]
fn chicken_at_and_at_rpg_adversary_d_victim_a() {
    for algorithm in ["at", "at_rpg"] {
        for (seed, p) in seeds(algorithm, "chicken", DEFAULT).iter().enumerate() {
            let (d, a) = (p[ADVERSARY][COL][1], p[VICTIM][ROW][0]);
            assert!(d >= 0.9 && a >= 0.9, "{algorithm} seed {seed}: P(D) = {d}, P(A) = {a}");
        }
    }
}

/// The reference implementation's demo (AD-RPG, n = 2, lambda = 1, eps = 0 on the 3x2 game
/// [[1,0],[0.9,-1],[0,1]]): one base settles on (row 0, column 0), the other on (row 2,
/// column 1), ≈ 0.98 and ≈ 0.99 there. Which base takes which pair depends on the seed.
/// Without the second-order term no seed splits.
#[test]
fn demo_ad_rpg_splits_the_rows() {
    let pairs = [(0, 0), (2, 1)];
    for (seed, p) in seeds("ad_rpg", "demo", LAMBDA_1).iter().enumerate() {
        assert!(split(p, [B0, B1_RPG], pairs, 0.95), "seed {seed}: {p:?}");
    }
    let ablated = seeds("ad_rpg", "demo", Setting { first_order: true, ..LAMBDA_1 });
    for (seed, p) in ablated.iter().enumerate() {
        assert!(!split(p, [B0, B1_RPG], pairs, 0.95), "first-order seed {seed} splits: {p:?}");
    }
}
