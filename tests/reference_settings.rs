//! The training settings that make rpgc behave as the reference implementation does, each
//! checked against an independent computation: Adam's `eps_root` against a hand-computed
//! step, the base and critic gradient clips against the norm of the step they take, the value
//! clip against its known inactivity at the rollout's values; and every reference preset
//! under `configs/reference/` parses, validates and trains one update at a tiny size.

use std::path::PathBuf;

use ndarray::Array2;
use rpgc::compile::Schedule;
use rpgc::nn::Optimizer as Step;
use rpgc::train::trainer::{base_optimizer, optimizer};
use rpgc::train::{Config, ConfigFile, MaxGradNorm, Optimizer, Trainer};

fn compile(spec: &str) -> Schedule {
    let src = rpgc::compile::builtin_source(spec).expect("shipped spec");
    rpgc::compile::compile_source(spec, src, &[]).expect("spec compiles")
}

/// Tiny sizes on `env`: a few envs, a short rollout, one hidden layer of 8.
fn tiny(env: &str) -> Config {
    let family = env.split(':').next().unwrap_or("");
    let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env registered");
    let mut c = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    c.seed = 3;
    c.rollout.num_envs = 6;
    c.network.hidden = vec![8];
    if family != "matrix" {
        c.rollout.rollout_len = Some(5);
    }
    c
}

/// The first Adam step from zero moments, by hand: the bias-corrected moments are g and g²,
/// so each parameter moves by −lr·g / (sqrt(g² + eps_root) + eps).
fn first_adam_step(lr: f64, eps: f64, eps_root: f64, g: f64) -> f64 {
    -lr * g / ((g * g + eps_root).sqrt() + eps)
}

fn one_step(step: Step, grads: &[f64]) -> Vec<f64> {
    let p = vec![Array2::<f64>::zeros((1, grads.len()))];
    let g = vec![Array2::from_shape_vec((1, grads.len()), grads.to_vec()).expect("shape")];
    let (next, _) = step.step(&p, &g, &step.init(&p));
    next[0].iter().copied().collect()
}

#[test]
fn adam_eps_root_goes_under_the_square_root_of_base_and_lookahead_steps_only() {
    let mut c = tiny("storm");
    c.optimizer.base_optimizer = Optimizer::Adam;
    c.optimizer.base_adam_eps_root = Some(1e-5);
    let grads = [1e-5, 1e-3, 0.5, -2.0];
    let (lr, eps) = (f64::from(0.1f32), f64::from(c.optimizer.adam_eps));
    let eps_root = f64::from(1e-5f32);
    for (k, moved) in one_step(base_optimizer(&c, 0.1), &grads).into_iter().enumerate() {
        let expected = first_adam_step(lr, eps, eps_root, grads[k]);
        assert!((moved - expected).abs() <= 1e-15 + 1e-12 * expected.abs(), "{k}: {moved}");
    }
    // A gradient of 1e-5 moves over a hundred times less than without the root term.
    let small = one_step(base_optimizer(&c, 0.1), &[1e-5])[0];
    let without = first_adam_step(lr, eps, 1e-12, 1e-5);
    assert!(without / small > 100.0, "{}", without / small);
    // Manipulators and critics keep their own eps_root (unset: 1e-12) ...
    let manip = one_step(optimizer(&c, Optimizer::Adam, 0.1), &[1e-5])[0];
    assert!((manip - without).abs() <= 1e-15, "{manip} vs {without}");
    // ... which `adam_eps_root` sets.
    c.optimizer.adam_eps_root = Some(0.0);
    let manip = one_step(optimizer(&c, Optimizer::Adam, 0.1), &[1e-5])[0];
    assert!((manip - first_adam_step(lr, eps, 0.0, 1e-5)).abs() <= 1e-15);
    // Unset, the base optimizer is the default Adam exactly.
    let d = tiny("storm");
    assert_eq!(base_optimizer(&d, 0.1), optimizer(&d, Optimizer::Adam, 0.1));
}

/// A self-play run's policy and critic parameters.
type Snapshot = (Vec<Array2<f32>>, Vec<Array2<f32>>);

/// The policy and critic parameters of a self-play run of `config` before and after one
/// update.
fn one_update(config: Config, env: &str) -> [Snapshot; 2] {
    let mut t = Trainer::new(compile("sp"), config, env).expect("trainer");
    let before = (t.params(0).arrays(), t.critic_params(0).arrays());
    t.update().expect("update");
    [before, (t.params(0).arrays(), t.critic_params(0).arrays())]
}

fn delta(before: &[Array2<f32>], after: &[Array2<f32>]) -> Vec<f64> {
    before
        .iter()
        .zip(after)
        .flat_map(|(b, a)| a.iter().zip(b).map(|(x, y)| f64::from(*x) - f64::from(*y)))
        .collect()
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// With SGD a step is −lr·g, so a clipped step has norm lr·max and the unclipped step's
/// direction.
fn assert_clipped(clipped: &[f64], free: &[f64], lr: f64, max: f64) {
    assert!(norm(free) > 2.0 * lr * max, "the gradient is large enough to clip");
    let n = norm(clipped);
    assert!((n - lr * max).abs() < 1e-3 * lr * max, "step norm {n}, expected {}", lr * max);
    for (c, f) in clipped.iter().zip(free) {
        assert!((c / n - f / norm(free)).abs() < 1e-3, "direction {c} vs {f}");
    }
}

#[test]
fn base_and_critic_clips_cap_the_norm_of_their_steps() {
    let mut c = tiny("storm");
    c.optimizer.base_optimizer = Optimizer::Sgd;
    c.optimizer.critic_optimizer = Optimizer::Sgd;
    c.optimizer.base_lr = 1.0;
    c.optimizer.critic_lr = 1.0;
    let [(p0, w0), (p1, w1)] = one_update(c.clone(), "storm");
    let (free_policy, free_critic) = (delta(&p0, &p1), delta(&w0, &w1));

    let mut clipped = c.clone();
    clipped.clipping.base_max_grad_norm = MaxGradNorm::at((norm(&free_policy) / 4.0) as f32);
    clipped.clipping.critic_max_grad_norm = MaxGradNorm::at((norm(&free_critic) / 4.0) as f32);
    let [(q0, v0), (q1, v1)] = one_update(clipped.clone(), "storm");
    assert_eq!((&p0, &w0), (&q0, &v0), "the same initial parameters");
    let max = f64::from(clipped.clipping.base_max_grad_norm.limit().expect("set"));
    assert_clipped(&delta(&q0, &q1), &free_policy, 1.0, max);
    let max = f64::from(clipped.clipping.critic_max_grad_norm.limit().expect("set"));
    assert_clipped(&delta(&v0, &v1), &free_critic, 1.0, max);

    // A bound above the gradient's norm, or 0, leaves the step as it was, bit for bit.
    let mut loose = c.clone();
    loose.clipping.base_max_grad_norm = MaxGradNorm::at(1e6);
    loose.clipping.critic_max_grad_norm = MaxGradNorm::at(0.0);
    let [_, (r1, u1)] = one_update(loose, "storm");
    assert_eq!((&r1, &u1), (&p1, &w1));
}

#[test]
fn value_clip_is_inactive_when_the_critic_steps_once_per_rollout() {
    // The clipped value loss compares V with the values recorded at rollout time by the same
    // critic; one critic step per rollout sees V = V_old, so the range never binds (rpgc's
    // and the reference code's alike). Any range trains the same parameters.
    let c = tiny("storm");
    let mut wide = c.clone();
    wide.clipping.value_clip = Some(0.5);
    let mut narrow = c.clone();
    narrow.clipping.value_clip = Some(1e-3);
    let mut reference = Vec::new();
    for config in [c, wide, narrow] {
        let mut t = Trainer::new(compile("sp"), config, "storm").expect("trainer");
        for _ in 0..2 {
            t.update().expect("update");
        }
        reference.push(t.critic_params(0).arrays());
    }
    assert_eq!(reference[0], reference[1]);
    assert_eq!(reference[0], reference[2]);
}

#[test]
fn unset_reference_keys_leave_the_serialized_config_unchanged() {
    let c = tiny("storm");
    let text = ron::ser::to_string(&c).expect("serializes");
    for key in ["base_adam_eps_root", "adam_eps_root", "base_max_grad_norm", "critic_max_grad_norm"]
    {
        assert!(!text.contains(key), "{key} in {text}");
    }
    assert!(!text.contains("value_clip"));
    let mut set = c.clone();
    set.clipping.value_clip = Some(0.5);
    let text = ron::ser::to_string(&set).expect("serializes");
    let back: Config = rpgc::train::config::ron_options().from_str(&text).expect("parses");
    assert_eq!(back, set);
}

fn presets() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/reference");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("configs/reference exists")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "ron"))
        .collect();
    files.sort();
    files
}

/// The env a preset's file name stands for, at a size a test can train.
fn preset_env(path: &std::path::Path) -> &'static str {
    match path.file_stem().and_then(|s| s.to_str()) {
        Some("storm") => "storm:unobserved",
        Some("overcooked") => "overcooked:coord_ring",
        Some("matrix") => "matrix:demo",
        Some("hanabi") => "hanabi:3x3",
        other => panic!("no env for preset {other:?}"),
    }
}

#[test]
fn every_reference_preset_parses_validates_and_trains_one_update() {
    let files = presets();
    let names: Vec<_> = files.iter().filter_map(|p| p.file_stem()?.to_str()).collect();
    assert_eq!(names, ["hanabi", "matrix", "overcooked", "storm"]);
    for path in &files {
        let env = preset_env(path);
        let family = env.split(':').next().unwrap_or("");
        let file = ConfigFile::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env");
        let mut config = Config::defaults(family, probe.spec().default_shaped_reward_factor);
        config.apply(file);
        config.validate().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        // The reference code's matrix and deep-RL settings all clip at 0.5.
        assert_eq!(config.clipping.base_max_grad_norm.limit(), Some(0.5), "{}", path.display());
        assert_eq!(config.clipping.critic_max_grad_norm.limit(), Some(0.5), "{}", path.display());
        assert_eq!(config.clipping.value_clip, Some(0.5), "{}", path.display());
        assert!(config.loss.base_advantage_shift && config.rollout.reuse_lookahead_rollouts);
        // Tiny sizes, the preset's every other setting.
        config.rollout.num_envs = 4;
        config.network.hidden = vec![8];
        if family != "matrix" {
            config.rollout.rollout_len = Some(5);
        }
        let mut t = Trainer::new(compile("ad_rpg"), config, env)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let m = t.update().unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(m.losses.iter().all(|(_, l)| l.is_finite()), "{}", path.display());
    }
}
