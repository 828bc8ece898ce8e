//! AD-RPG and self-play train for real on the grid envs (STORM, Overcooked, Hanabi) with
//! the paper's per-family defaults, shrunk to a tiny batch, rollout and network so the test
//! runs in seconds: every update's losses are finite and every learner's parameters move.
//! Every env named here must be registered: an unknown one fails the test.

use std::path::Path;

use rpgc::train::{Config, Trainer};

fn train_tiny(algorithm: &str, env: &str) {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{algorithm}.rpg"));
    let schedule = rpgc::compile::compile_file(&spec, &[]).expect("spec compiles");
    let family = env.split(':').next().unwrap_or("");
    // `Config::defaults` falls back to STORM's column for a family it does not know.
    assert!(
        rpgc::env::FAMILIES.iter().any(|f| f.name() == family),
        "{env}: family `{family}` is not registered"
    );
    let probe = rpgc::env::make(env, 1, 0, &Default::default())
        .unwrap_or_else(|e| panic!("{env} must be registered: {e}"));
    let mut config = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    config.num_envs = 3;
    config.rollout_len = Some(6);
    config.hidden = vec![8, 8];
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
