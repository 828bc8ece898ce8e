//! The AD-comparison appendix claim for CoMeDi: on `matrix:ad`, the paper says
//! CoMeDi with a population of two finds the sabotaging pairs {(A,D),(B,E)}, like AD, while
//! AD-RPG finds the rational {(A,C),(B,F)}; what it finds here is below. CoMeDi is trained as its code trains it, convention after
//! convention: the first by `specs/comedi.rpg --set k=0` (self-play), the second by
//! `specs/comedi.rpg` (k = 1, cross-play weight 1) against the first as the fixed `x[0]`,
//! which is what `rpgc train ... --load 'x[0]=RUN_DIR:c'` does. A matrix game lasts one step,
//! so it has no switch step and the mixed-play term is empty, as in CoMeDi's code (its
//! `T − 1` mixed-play envs are none). Settings are tests/matrix_claims.rs's (SGD bases at
//! 1e-2, 128 envs, 16x16 tanh networks), 3 × 781 updates per convention (AD's setting there).

use std::path::Path;

use rpgc::train::{Config, Trainer};

const SEEDS: [u64; 3] = [0, 1, 2];
const UPDATES: usize = 3 * 781;

/// A convention's (row, column) probabilities.
type Policy = [Vec<f32>; 2];

fn trainer(k: usize, seed: u64) -> Trainer {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/comedi.rpg");
    let sets = [("k".to_string(), k as f64), ("alpha".to_string(), 1.0)];
    let schedule = rpgc::compile::compile_file(&spec, &sets).expect("spec compiles");
    let mut config = Config::defaults("matrix", 0.0);
    config.seed = seed;
    config.network.hidden = vec![16, 16];
    config.updates = UPDATES;
    Trainer::new(schedule, config, "matrix:ad").expect("trainer")
}

/// Both conventions of one seed.
fn comedi(seed: u64) -> [Policy; 2] {
    let mut first = trainer(0, seed);
    for _ in 0..UPDATES {
        first.update().expect("update");
    }
    let c = first.schedule.agents.iter().position(|a| a.name == "c").expect("agent c");
    let mut second = trainer(1, seed.wrapping_add(100));
    let names: Vec<&str> = second.schedule.agents.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["c", "x[0]"], "agent order the test indexes by");
    second.set_params(1, first.params(c).clone()).expect("the same network");
    for _ in 0..UPDATES {
        second.update().expect("update");
    }
    [first.matrix_policy(c), second.matrix_policy(0)]
}

/// The most likely (row, column) pair of a convention, if each has probability ≥ `min`.
fn pair(p: &Policy, min: f32) -> Option<(usize, usize)> {
    let top = |v: &[f32]| {
        v.iter().enumerate().fold((0, 0.0), |m, (i, &x)| if x > m.1 { (i, x) } else { m })
    };
    let ((r, pr), (c, pc)) = (top(&p[0]), top(&p[1]));
    (pr >= min && pc >= min).then_some((r, c))
}

/// CoMeDi's population of two on `matrix:ad`, three seeds. The paper's claim
/// ({(A,D),(B,E)}) does not hold as CoMeDi's code trains: the first convention is trained by
/// self-play alone, so it is rational and finds a best pair, (A,C) or (B,F); the second
/// then sabotages cross-play with it, taking the irrational pair that pays most for
/// mis-coordination with the first ((B,E) against (A,C): 0.9 in self-play and −1 in
/// cross-play at (A,E); (A,D) against (B,F)). So the population holds one sabotaging
/// convention, where AD-RPG (tests/matrix_claims.rs) finds {(A,C),(B,F)}. This test pins
/// what CoMeDi does (docs/algorithms.md, section CoMeDi).
#[test]
fn comedi_second_convention_sabotages_the_first() {
    let runs: Vec<[Policy; 2]> = std::thread::scope(|s| {
        let h: Vec<_> = SEEDS.iter().map(|&seed| s.spawn(move || comedi(seed))).collect();
        h.into_iter().map(|h| h.join().expect("training thread")).collect()
    });
    let mut seen = Vec::new();
    for [a, b] in &runs {
        seen.push((pair(a, 0.9), pair(b, 0.9)));
    }
    eprintln!("conventions per seed: {seen:?}");
    for (seed, pairs) in seen.iter().enumerate() {
        let ok = matches!(pairs, (Some((0, 0)), Some((1, 2))) | (Some((1, 3)), Some((0, 1))));
        assert!(ok, "CoMeDi seed {seed}: conventions {pairs:?} (rows A,B; columns C,D,E,F)");
    }
}
