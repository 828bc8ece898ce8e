//! CoMeDi-RPG (`specs/comedi_rpg.rpg`) trains: its manipulator's mixed-play terms are
//! rolled out between looked-ahead conventions (an outer group with a switch step), its
//! base's mixed-play terms take part in the lookahead, mixed groups continue their episodes
//! across updates, and the streamed losses of mixed groups equal the one-tape ones.

use std::path::Path;

use rpgc::compile::GroupKind;
use rpgc::train::{Config, Trainer};

/// CoMeDi-RPG against one earlier convention on `env` at tiny sizes.
fn trainer(env: &str, continue_episodes: bool) -> Trainer {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/comedi_rpg.rpg");
    let schedule =
        rpgc::compile::compile_file(&spec, &[("k".to_string(), 1.0)]).expect("spec compiles");
    let family = env.split(':').next().unwrap_or(env);
    let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env registered");
    let mut config = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    config.seed = 3;
    config.rollout.num_envs = 7;
    config.network.hidden = vec![8];
    config.rollout.continue_episodes = continue_episodes;
    if family != "matrix" {
        config.rollout.rollout_len = Some(6);
    }
    Trainer::new(schedule, config, env).expect("trainer")
}

/// Every parameter: policies, then critics.
fn flat(t: &Trainer) -> Vec<f32> {
    let critics = (0..t.schedule.groups.len()).map(|g| &t.group_critic(g).params);
    let all = (0..t.schedule.agents.len()).map(|a| t.params(a)).chain(critics);
    all.flat_map(|p| p.arrays().into_iter().flat_map(|a| a.into_iter())).collect()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn comedi_rpg_trains_on_a_matrix_game_and_on_storm() {
    for (env, continued) in [("matrix:ad", false), ("storm:sabotage", true)] {
        let mut t = trainer(env, continued);
        let s = &t.schedule;
        let outer_mixed = s.groups.iter().any(|g| g.kind == GroupKind::Outer && g.has_switch());
        assert!(outer_mixed, "{env}: the manipulator's mixed terms have an outer mixed group");
        let id = |name: &str| s.agent_id(name).expect("agent");
        let (c, c_m, x) = (id("c"), id("c_m"), id("x[0]"));
        let before: Vec<_> = (0..s.agents.len()).map(|a| t.params(a).clone()).collect();
        for _ in 0..4 {
            let m = t.update().unwrap_or_else(|e| panic!("{env}: {e}"));
            let norm = |who: &str| m.grad_norms.iter().find(|(n, _)| n == who).map(|(_, v)| *v);
            for who in ["c", "c_m"] {
                let g = norm(who).unwrap_or_else(|| panic!("{env}: no step of {who}"));
                assert!(g.is_finite() && g > 0.0, "{env}: {who}'s gradient {g}");
            }
            let mixed = (m.returns.iter())
                .filter(|(key, _)| key.kind == rpgc::compile::SeriesKind::MixedOuter);
            assert_eq!(mixed.count(), 2, "{env}: the outer mixed group's parts are logged");
        }
        assert_ne!(before[c], *t.params(c), "{env}: c did not move");
        assert_ne!(before[c_m], *t.params(c_m), "{env}: c_m did not move");
        assert_eq!(before[x], *t.params(x), "{env}: the fixed convention moved");
    }
}

/// Streaming changes only the order of summation, for mixed-play terms too (their counted
/// samples are sliced with the envs): on STORM, where the switch falls inside the rollouts.
#[test]
fn comedi_rpg_streamed_update_equals_the_one_tape_update() {
    let before = flat(&trainer("storm:sabotage", true));
    let mut full = trainer("storm:sabotage", true);
    let mut streamed = trainer("storm:sabotage", true);
    streamed.stream_chunk_envs = Some(3);
    for _ in 0..2 {
        full.update().expect("update");
        streamed.update().expect("update");
    }
    let (full, streamed) = (flat(&full), flat(&streamed));
    let moved = max_abs_diff(&full, &before);
    let diff = max_abs_diff(&full, &streamed);
    assert!(moved > 1e-4, "nothing moved ({moved})");
    assert!(diff <= 1e-4 * moved.max(1.0), "streamed differs by {diff} (moved {moved})");
}
