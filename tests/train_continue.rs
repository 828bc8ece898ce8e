//! Rollouts that continue episodes across updates (`continue_episodes`): self-play on
//! Overcooked's cramped room at the reference implementation's shape (128-step rollouts of
//! 400-step episodes; few envs so the test runs in seconds) reaches the last 40 steps of an
//! episode, where the urgency channel lights, which rollouts that reset every time never see.
//! Outer rollouts start where the inner ones of their update started, and `--resume`
//! continues the episodes in progress exactly.

mod common;
use common::{ok, rpgc_threads};

use std::path::Path;

use rpgc::compile::GroupKind;
use rpgc::env::overcooked::{CH_URGENCY, OBS_CHANNELS};
use rpgc::env::NUM_AGENTS;
use rpgc::train::{Config, Trainer};

/// Updates of self-play on cramped room with 128-step rollouts; whether any collected
/// observation of any update had the urgency channel set.
fn urgency_seen(continue_episodes: bool, updates: usize) -> bool {
    let spec = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs/sp.rpg");
    let schedule = rpgc::compile::compile_file(&spec, &[]).expect("spec compiles");
    let env = "overcooked:cramped_room";
    let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env");
    let mut config = Config::defaults("overcooked", probe.spec().default_shaped_reward_factor);
    config.rollout.num_envs = 2;
    config.rollout.rollout_len = Some(128);
    config.network.hidden = vec![8];
    config.rollout.continue_episodes = continue_episodes;
    let mut t = Trainer::new(schedule, config, env).expect("trainer");
    let mut seen = false;
    for _ in 0..updates {
        let m = t.update().expect("update");
        assert!(m.losses.iter().all(|(_, l)| l.is_finite()), "{:?}", m.losses);
        for r in t.rollouts() {
            for i in 0..r.len() {
                for seat in 0..NUM_AGENTS {
                    let x = r.x_of(seat, i);
                    assert_eq!(x.len() % OBS_CHANNELS, 0);
                    seen |= x[CH_URGENCY] == 1.0;
                }
            }
        }
    }
    seen
}

#[test]
fn continued_rollouts_reach_the_urgency_phase_and_reset_ones_do_not() {
    // Steps 256..383 of the first episodes are the third update's: urgency starts at 360.
    assert!(urgency_seen(true, 3), "continued rollouts never reached step 360");
    assert!(!urgency_seen(false, 3), "rollouts that reset every time reached step 360");
}

/// A trainer of `spec` on `env` with tiny networks and 6-step rollouts that continue
/// episodes.
fn continued(spec: &str, sets: &[(&str, f64)], env: &str) -> Trainer {
    let sets: Vec<(String, f64)> = sets.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    let src = rpgc::compile::builtin_source(spec).expect("shipped spec");
    let schedule = rpgc::compile::compile_source(spec, src, &sets).expect("spec compiles");
    let family = env.split(':').next().unwrap_or("");
    let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env");
    let mut config = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    config.rollout.num_envs = 4;
    config.rollout.rollout_len = Some(6);
    config.network.hidden = vec![8];
    config.rollout.continue_episodes = true;
    // The inner groups' buffers then keep the inner rollouts (no base-step rollout after).
    config.rollout.reuse_lookahead_rollouts = true;
    Trainer::new(schedule, config, env).expect("trainer")
}

/// Each outer rollout at θ′ starts from the states (and episode returns so far) that the
/// inner group with the same seats started the same update from; the inner ones go on
/// from where the last update left their envs.
#[test]
fn outer_rollouts_start_where_the_inner_ones_of_the_update_started() {
    let mut t = continued("ad_rpg", &[("lambda", 1.0), ("eps", 0.1)], "storm");
    let s = t.schedule.clone();
    let pairs: Vec<(usize, usize)> = (0..s.groups.len())
        .filter(|&o| s.groups[o].kind == GroupKind::Outer)
        .map(|o| {
            let inner = (0..s.groups.len()).find(|&i| {
                s.groups[i].kind == GroupKind::Inner && s.groups[i].seats == s.groups[o].seats
            });
            (o, inner.expect("AD-RPG's outer groups each have an inner group of their seats"))
        })
        .collect();
    assert_eq!(pairs.len(), 4);
    for update in 0..3 {
        let last: Vec<Vec<f32>> = t
            .rollouts()
            .iter()
            .map(|r| r.joint_features_last().iter().copied().collect())
            .collect();
        t.update().expect("update");
        let r = t.rollouts();
        let layout = r[0].row_layout();
        for &(o, i) in &pairs {
            assert_eq!(r[o].carry(), r[i].carry(), "update {update}: outer g{o}, inner g{i}");
            for b in 0..r[o].envs() {
                for seat in 0..NUM_AGENTS {
                    let (x_o, x_i) = (r[o].x_of(seat, b), r[i].x_of(seat, b));
                    assert_eq!(x_o, x_i, "update {update}: g{o} and g{i}, env {b} seat {seat}");
                    if update > 0 {
                        let before = &last[i][layout.at(seat, b)];
                        assert_eq!(&*x_i, before, "update {update}: g{i} did not go on");
                    }
                }
            }
        }
    }
}

/// With `continue_episodes`, 4 updates straight equal 1 update, a resume to 2 and a resume
/// to 4, bit for bit (checkpoint and metrics), with episodes running on across every
/// interruption: on STORM (AD-RPG: inner, outer and base-step rollouts) and Overcooked
/// (self-play), 6-step rollouts of longer episodes, at 1 and 2 threads.
#[test]
fn resume_is_exact_when_episodes_continue() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    let cfg = "(num_envs: 4, rollout_len: 6, hidden: [8], checkpoint_every: 100, \
               continue_episodes: true)";
    std::fs::write(d.join("cont.ron"), cfg).expect("config");
    let specs = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs");
    for (spec, env) in [("ad_rpg", "storm"), ("sp", "overcooked:cramped_room")] {
        std::fs::copy(specs.join(format!("{spec}.rpg")), d.join(format!("{spec}.rpg"))).unwrap();
        for threads in [1, 2] {
            let file = format!("{spec}.rpg");
            let base = ["train", &file, "--env", env, "--config", "cont.ron", "--quiet"];
            let (full, part) = (format!("full-{spec}-{threads}"), format!("part-{spec}-{threads}"));
            ok(&rpgc_threads(
                d,
                threads,
                &[&base[..], &["--updates", "4", "--out", &full]].concat(),
            ));
            ok(&rpgc_threads(
                d,
                threads,
                &[&base[..], &["--updates", "1", "--out", &part]].concat(),
            ));
            for to in ["2", "4"] {
                ok(&rpgc_threads(
                    d,
                    threads,
                    &[&base[..], &["--updates", to, "--out", &part, "--resume"]].concat(),
                ));
            }
            let file = |run: &str, name: &str| std::fs::read(d.join(run).join(name)).unwrap();
            let ck = |run: &str| {
                std::fs::read(rpgc::run::Dir::new(d.join(run)).checkpoint_path()).unwrap()
            };
            assert!(ck(&full) == ck(&part), "{spec} on {env}, {threads} threads");
            let metrics = |run: &str| -> Vec<serde_json::Value> {
                let text = String::from_utf8(file(run, "metrics.jsonl")).unwrap();
                let mut v: Vec<serde_json::Value> =
                    text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
                v.iter_mut().for_each(|m| m["wall_s"] = 0.into());
                v
            };
            assert_eq!(metrics(&full), metrics(&part), "{spec} on {env}, {threads} threads");
        }
    }
}
