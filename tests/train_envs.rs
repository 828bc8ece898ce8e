//! AD-RPG and self-play train for real on the grid envs (STORM, Overcooked, Hanabi) with
//! the paper's per-family defaults, shrunk to a tiny batch, rollout and network so the test
//! runs in seconds: every update's losses are finite and every learner's parameters move.
//! Every env named here must be registered, and every registered family must have its
//! column of the paper's table: a family without one fails the test.

use std::path::Path;

use rpgc::train::{Config, Trainer, TrainingDefaults};

fn train_tiny(algorithm: &str, env: &str) {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{algorithm}.rpg"));
    let schedule = rpgc::compile::compile_file(&spec, &[]).expect("spec compiles");
    let family = env.split(':').next().unwrap_or("");
    assert!(
        rpgc::env::FAMILIES.iter().any(|f| f.name() == family),
        "{env}: family `{family}` is not registered"
    );
    // `Config::defaults` falls back to STORM's column for a family without one.
    assert!(TrainingDefaults::of(family).is_some(), "{env}: family `{family}` has no defaults");
    let probe = rpgc::env::make(env, 1, 0, &Default::default())
        .unwrap_or_else(|e| panic!("{env} must be registered: {e}"));
    let mut config = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    config.rollout.num_envs = 3;
    config.rollout.rollout_len = Some(6);
    config.network.hidden = vec![8, 8];
    let mut t = Trainer::new(schedule, config, env).expect("trainer");
    let before: Vec<_> = (0..t.schedule.agents.len()).map(|a| t.params(a).clone()).collect();
    for _ in 0..2 {
        let m = t.update().expect("update");
        assert!(m.losses.iter().all(|(_, l)| l.is_finite()), "{env}: {:?}", m.losses);
        assert!(m.grad_norms.iter().all(|(_, g)| g.is_finite()), "{env}: {:?}", m.grad_norms);
    }
    for l in &t.schedule.learners {
        assert_ne!(before[l.agent], *t.params(l.agent), "{env}: agent {} did not move", l.agent);
    }
}

#[test]
fn ad_rpg_and_self_play_train_on_storm() {
    train_tiny("ad_rpg", "storm");
    train_tiny("sp", "storm");
}

#[test]
fn ad_rpg_and_self_play_train_on_overcooked() {
    train_tiny("ad_rpg", "overcooked:cramped_room");
    train_tiny("sp", "overcooked:cramped_room");
}

#[test]
fn ad_rpg_and_self_play_train_on_hanabi() {
    train_tiny("ad_rpg", "hanabi:3x3");
    train_tiny("sp", "hanabi:3x3");
}

#[test]
fn every_registered_family_has_training_defaults() {
    for family in rpgc::env::FAMILIES.iter().map(|f| f.name()) {
        assert!(
            TrainingDefaults::of(family).is_some(),
            "family `{family}` has no column of the paper's table in train::TrainingDefaults"
        );
    }
}
