//! Behaviour goldens: short seeded training runs on every env family, recorded bit for bit,
//! so that a refactor of the trainer can prove it changed nothing. Each run writes one file
//! under `tests/fixtures/behaviour/`: every metrics line but the wall time (f32 values in
//! `{:?}` form, which round-trips exactly), then a hash of every final tensor (policies,
//! critics, optimizer states) under a stable semantic name. The compiled schedules of every
//! shipped spec are recorded the same way, as the operations one update performs.
//!
//! The data files are the contract and never change; only the adapter below (the functions
//! marked "adapter") reads the trainer's API, so it is what follows API changes.
//! `RPGC_BLESS=1 cargo test --test behaviour_goldens` rewrites the files.

mod common;

use std::fmt::Write as _;
use std::path::PathBuf;

use ndarray::Array2;
use rpgc::compile::{GroupKind, Phase, Role, Schedule};
use rpgc::nn::OptState;
use rpgc::train::{Config, MaxGradNorm, Optimizer, Trainer, UpdateMetrics};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/behaviour")
}

/// Compares `actual` with golden file `name`, or writes it when blessing.
fn golden(name: &str, actual: &str) {
    common::golden(&fixtures().join(name), actual);
}

/// FNV-1a over the shape and the f32 bit patterns: any changed bit changes it.
fn hash(a: &Array2<f32>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for b in bytes {
            h ^= u64::from(*b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    };
    eat(&(a.nrows() as u64).to_le_bytes());
    eat(&(a.ncols() as u64).to_le_bytes());
    for v in a.iter() {
        eat(&v.to_bits().to_le_bytes());
    }
    h
}

/// The label of rollout group `g` by its seats' names and kind (stable across renumbering).
fn group_label(s: &Schedule, g: usize) -> String {
    let grp = &s.groups[g];
    if grp.has_switch() {
        return mixed_group_label(s, g);
    }
    let kind = match grp.kind {
        GroupKind::Inner => "inner",
        GroupKind::Outer => "outer",
    };
    format!("{}|{}:{kind}", s.agents[grp.seats[0]].name, s.agents[grp.seats[1]].name)
}

/// An optimizer state's named slots of tensors.
type Slots<'a> = Vec<(&'static str, &'a [Array2<f32>])>;

/// Adapter: an optimizer state's tensors as `(slot name, tensors)`, and its step count.
fn opt_tensors(state: &OptState<Array2<f32>>) -> (Slots<'_>, u64) {
    match state {
        OptState::Sgd => (Vec::new(), 0),
        OptState::Optimistic(s) => (vec![("prev_grads", &s.prev_grads[..])], 0),
        OptState::Adam(s) => (vec![("mu", &s.mu[..]), ("nu", &s.nu[..])], s.count),
    }
}

/// Adapter: every final tensor of a trainer under a stable name, and the optimizers' step
/// counts: `policy/AGENT/k`, `policy_opt/AGENT/SLOT/k`, `critic/GROUP/k`,
/// `critic_opt/GROUP/SLOT/k` (k: the tensor's index in the network's parameter order).
fn final_state(t: &Trainer) -> Vec<String> {
    let s = &t.schedule;
    let mut out = vec![format!("updates {}", t.update)];
    let mut push = |prefix: String, params: Vec<Array2<f32>>, state: &OptState<Array2<f32>>| {
        for (k, a) in params.iter().enumerate() {
            out.push(format!("{prefix}/{k} {}x{} {:016x}", a.nrows(), a.ncols(), hash(a)));
        }
        let (slots, count) = opt_tensors(state);
        let opt = prefix.replacen('/', "_opt/", 1);
        out.push(format!("{opt} steps {count}"));
        for (slot, tensors) in slots {
            for (k, a) in tensors.iter().enumerate() {
                out.push(format!("{opt}/{slot}/{k} {}x{} {:016x}", a.nrows(), a.ncols(), hash(a)));
            }
        }
    };
    for (i, a) in s.agents.iter().enumerate() {
        push(format!("policy/{}", a.name), t.params(i).arrays(), t.agent_opt(i));
    }
    for g in 0..s.groups.len() {
        let critic = t.group_critic(g);
        push(format!("critic/{}", group_label(s, g)), critic.params.arrays(), &critic.opt);
    }
    out
}

/// The label of mixed-play group `g`: each seat `{before,..}~>after` (its name alone when
/// it has no switch), then the kind.
fn mixed_group_label(s: &Schedule, g: usize) -> String {
    let grp = &s.groups[g];
    let seat = |k: usize| {
        let after = s.agents[grp.seats[k]].name.clone();
        if grp.before[k].is_empty() {
            return after;
        }
        let before: Vec<&str> = grp.before[k].iter().map(|&a| s.agents[a].name.as_str()).collect();
        format!("{{{}}}~>{after}", before.join(","))
    };
    let kind = match grp.kind {
        GroupKind::Inner => "inner",
        GroupKind::Outer => "outer",
    };
    format!("{}|{}:mixed-{kind}", seat(0), seat(1))
}

/// Adapter: agent `to` of `t` takes the policy parameters of agent `from` of `source` (what
/// `--load to=RUN_DIR:from` does; a checkpoint round-trips f32 exactly).
fn load_agent(t: &mut Trainer, to: &str, source: &Trainer, from: &str) {
    let to = t.schedule.agent_id(to).expect("agent to load");
    let from = source.schedule.agent_id(from).expect("agent loaded from");
    t.set_params(to, source.params(from).clone()).expect("the same network");
}

/// Adapter: forces streamed losses in chunks of `envs` envs.
fn force_streaming(t: &mut Trainer, envs: usize) {
    t.stream_chunk_envs = Some(envs);
}

/// Adapter: the first-order ablation.
fn first_order_only(t: &mut Trainer) {
    t.first_order_only = true;
}

/// Adapter: the operations of one update in the order the trainer performs them, one line
/// each, with agents and groups by name (the lookahead block flattened into its steps).
fn schedule_ops(s: &Schedule) -> Vec<String> {
    let agents = |v: &[usize]| v.iter().map(|&a| s.agents[a].name.clone()).collect::<Vec<_>>();
    let groups = |v: &[usize]| v.iter().map(|&g| group_label(s, g)).collect::<Vec<_>>();
    let mut out = Vec::new();
    for p in &s.phases {
        match p {
            Phase::InnerRollouts { groups: g } => {
                out.push(format!("inner rollouts {:?}", groups(g)))
            }
            Phase::Lookahead(block) => {
                let bases: Vec<usize> = block.learners.iter().map(|l| l.agent).collect();
                let manipulators: Vec<usize> = block.manipulators.iter().map(|m| m.agent).collect();
                out.push(format!("lookahead {:?}", agents(&bases)));
                out.push(format!("outer rollouts {:?}", groups(&block.outer_groups)));
                out.push(format!("manipulator step {:?}", agents(&manipulators)));
            }
            Phase::BaseStep { learners, .. } => {
                out.push(format!("base step {:?}", agents(learners)))
            }
            Phase::CriticStep { groups: g } => out.push(format!("critic step {:?}", groups(g))),
        }
    }
    out
}

/// One metrics line without its wall time.
fn metrics_lines(m: &UpdateMetrics) -> Vec<String> {
    let mut out = vec![format!("update {}", m.update)];
    for (label, [a, b]) in &m.returns {
        out.push(format!("  return {label} {a:?} {b:?}"));
    }
    for (name, v) in &m.losses {
        out.push(format!("  loss {name} {v:?}"));
    }
    for (name, v) in &m.grad_norms {
        out.push(format!("  grad_norm {name} {v:?}"));
    }
    for (name, v) in &m.entropy {
        out.push(format!("  entropy {name} {v:?}"));
    }
    out
}

/// The schedule of shipped spec `spec` with `sets`.
fn compile(spec: &str, sets: &[(&str, f64)]) -> Schedule {
    let sets: Vec<(String, f64)> = sets.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    match rpgc::compile::builtin_source(spec) {
        Some(src) => rpgc::compile::compile_source(spec, src, &sets).expect("spec compiles"),
        None => {
            let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("specs/{spec}.rpg"));
            rpgc::compile::compile_file(&path, &sets).expect("spec compiles")
        }
    }
}

/// One seeded run's description.
struct Run {
    name: &'static str,
    spec: &'static str,
    sets: &'static [(&'static str, f64)],
    env: &'static str,
    updates: usize,
    tweak: fn(&mut Config),
    stream: Option<usize>,
    first_order: bool,
    /// `(fixed agent, env)`: the fixed agent is loaded from a short self-play run on env.
    victim: Option<(&'static str, &'static str)>,
}

/// Tiny sizes: a few envs, a short rollout, one hidden layer of 8.
fn tiny_config(env: &str, seed: u64) -> Config {
    let family = env.split(':').next().unwrap_or("");
    let probe = rpgc::env::make(env, 1, 0, &Default::default()).expect("env registered");
    let mut c = Config::defaults(family, probe.spec().default_shaped_reward_factor);
    c.seed = seed;
    c.rollout.num_envs = 7;
    c.network.hidden = vec![8];
    c.run.checkpoint_every = 2;
    if family != "matrix" {
        c.rollout.rollout_len = Some(6);
    }
    c
}

/// A short self-play run that provides a fixed agent, on `env`.
fn victim_source(env: &'static str) -> Trainer {
    let mut t = Trainer::new(compile("sp", &[]), tiny_config(env, 11), env).expect("trainer");
    for _ in 0..2 {
        t.update().expect("sp update");
    }
    t
}

fn record(run: &Run) -> String {
    let mut config = tiny_config(run.env, 7);
    (run.tweak)(&mut config);
    let schedule = compile(run.spec, run.sets);
    let mut t = Trainer::new(schedule, config, run.env).expect("trainer");
    let mut out = String::new();
    let _ = writeln!(out, "# {} on {} ({} updates)", run.spec, run.env, run.updates);
    if let Some((fixed, env)) = run.victim {
        let source = victim_source(env);
        load_agent(&mut t, fixed, &source, "p");
        for line in final_state(&source).iter().filter(|l| l.starts_with("policy/p/")) {
            let _ = writeln!(out, "loaded {fixed} from {line}");
        }
    }
    if let Some(chunk) = run.stream {
        force_streaming(&mut t, chunk);
    }
    if run.first_order {
        first_order_only(&mut t);
    }
    for _ in 0..run.updates {
        let m = t.update().unwrap_or_else(|e| panic!("{}: {e}", run.name));
        for line in metrics_lines(&m) {
            let _ = writeln!(out, "{line}");
        }
    }
    for line in final_state(&t) {
        let _ = writeln!(out, "{line}");
    }
    out
}

fn keep(_: &mut Config) {}

const AD: &[(&str, f64)] = &[("lambda", 1.0), ("eps", 0.1)];
const EPS: &[(&str, f64)] = &[("eps", 0.1)];
const K1: &[(&str, f64)] = &[("k", 1.0)];

fn runs() -> Vec<Run> {
    let run = |name, spec, sets, env| Run {
        name,
        spec,
        sets,
        env,
        updates: 2,
        tweak: keep,
        stream: None,
        first_order: false,
        victim: None,
    };
    vec![
        // Matrix games: plain actor-critic, SGD and optimistic bases, lookahead 1 and 3.
        Run { updates: 3, ..run("matrix_sp", "sp", &[], "matrix:demo") },
        Run { updates: 3, ..run("matrix_ad_rpg_sgd", "ad_rpg", AD, "matrix:demo") },
        Run {
            tweak: |c| c.optimizer.base_optimizer = Optimizer::Optimistic,
            ..run("matrix_ad_rpg_optimistic", "ad_rpg", AD, "matrix:demo")
        },
        Run {
            tweak: |c| c.optimizer.lookahead = 3,
            ..run("matrix_ad_rpg_lookahead3", "ad_rpg", AD, "matrix:demo")
        },
        Run { ..run("matrix_at_rpg", "at_rpg", EPS, "matrix:bach_stravinsky") },
        Run {
            stream: Some(3),
            ..run("matrix_at_rpg_streamed", "at_rpg", EPS, "matrix:bach_stravinsky")
        },
        Run {
            tweak: |c| {
                c.rollout.reuse_lookahead_rollouts = true;
                c.loss.base_advantage_shift = true;
                c.clipping.manipulator_max_grad_norm = MaxGradNorm::at(0.0);
            },
            ..run("matrix_ad_rpg_reference_options", "ad_rpg", AD, "matrix:demo")
        },
        Run { first_order: true, ..run("matrix_ad_rpg_first_order", "ad_rpg", AD, "matrix:demo") },
        Run { ..run("matrix_ad_baseline", "ad", &[("lambda", 1.0)], "matrix:demo") },
        Run { ..run("matrix_paired_rpg", "paired_rpg", EPS, "matrix:demo") },
        // STORM: Adam lookahead on one tape and streamed, Adam lookahead 2, SGD streamed.
        Run { ..run("storm_ad_rpg_adam", "ad_rpg", AD, "storm") },
        Run { stream: Some(3), ..run("storm_ad_rpg_adam_streamed", "ad_rpg", AD, "storm") },
        Run {
            tweak: |c| c.optimizer.lookahead = 2,
            ..run("storm_ad_rpg_adam_lookahead2", "ad_rpg", AD, "storm")
        },
        Run {
            tweak: |c| c.optimizer.base_optimizer = Optimizer::Sgd,
            stream: Some(3),
            ..run("storm_ad_rpg_sgd_streamed", "ad_rpg", AD, "storm")
        },
        Run {
            tweak: |c| c.optimizer.lookahead = 2,
            stream: Some(3),
            ..run("storm_ad_rpg_lookahead2_streamed", "ad_rpg", AD, "storm")
        },
        Run { stream: Some(2), ..run("storm_sp_streamed", "sp", &[], "storm") },
        // Episodes continued across updates (6-step rollouts of 20-step episodes), the outer
        // rollouts starting where their inner groups started.
        Run {
            tweak: |c| c.rollout.continue_episodes = true,
            updates: 3,
            ..run("storm_ad_rpg_continue", "ad_rpg", AD, "storm")
        },
        // A fixed agent: AP-RPG against a victim from a short self-play run.
        Run {
            victim: Some(("victim", "storm")),
            ..run("storm_ap_rpg_victim", "ap_rpg", EPS, "storm")
        },
        Run {
            victim: Some(("victim", "storm")),
            stream: Some(3),
            ..run("storm_ap_rpg_victim_streamed", "ap_rpg", EPS, "storm")
        },
        // Mixed play: CoMeDi's second convention against the first (a fixed agent), on a
        // matrix game (one-step episodes: no switch step) and on STORM (20-step episodes).
        Run {
            victim: Some(("x[0]", "matrix:ad")),
            ..run("matrix_comedi", "comedi", K1, "matrix:ad")
        },
        Run { victim: Some(("x[0]", "storm")), ..run("storm_comedi", "comedi", K1, "storm") },
        // Overcooked and Hanabi.
        Run { ..run("overcooked_ad_rpg", "ad_rpg", AD, "overcooked:cramped_room") },
        Run {
            stream: Some(4),
            ..run("overcooked_at_rpg_streamed", "at_rpg", EPS, "overcooked:cramped_room")
        },
        Run { ..run("overcooked_sp", "sp", &[], "overcooked:cramped_room") },
        Run { ..run("hanabi_ad_rpg", "ad_rpg", AD, "hanabi:3x3") },
        Run { stream: Some(3), ..run("hanabi_ad_rpg_streamed", "ad_rpg", AD, "hanabi:3x3") },
        Run { ..run("hanabi_sp", "sp", &[], "hanabi:3x3") },
    ]
}

#[test]
fn seeded_runs_match_their_goldens_bit_for_bit() {
    let mut failures = Vec::new();
    for run in runs() {
        let text = record(&run);
        if let Err(e) = std::panic::catch_unwind(|| golden(&format!("{}.txt", run.name), &text)) {
            let msg = e
                .downcast_ref::<String>()
                .cloned()
                .unwrap_or_else(|| format!("{} differs", run.name));
            failures.push(msg);
        }
    }
    assert!(failures.is_empty(), "{} run(s) changed:\n{}", failures.len(), failures.join("\n"));
}

#[test]
fn compiled_schedules_match_their_goldens() {
    let mut out = String::new();
    for name in rpgc::compile::builtin_names().split(", ") {
        for sets in [&[][..], &[("eps", 0.2), ("lambda", 0.5), ("n", 3.0)][..]] {
            let declared = compile(name, &[]).params;
            let sets: Vec<(&str, f64)> =
                sets.iter().copied().filter(|(k, _)| declared.contains_key(*k)).collect();
            let s = compile(name, &sets);
            let _ = writeln!(out, "# {name} {sets:?}");
            for a in &s.agents {
                let role = match a.role {
                    Role::Base => "base".to_string(),
                    Role::Fixed => "fixed".to_string(),
                    Role::Manipulator { shapes } => {
                        format!("manipulator of {}", s.agents[shapes].name)
                    }
                };
                let _ = writeln!(out, "agent {} {role}", a.name);
            }
            for g in 0..s.groups.len() {
                let _ = writeln!(out, "group {}", group_label(&s, g));
            }
            for l in &s.learners {
                for t in &l.terms {
                    let _ = writeln!(
                        out,
                        "term {} seat {} of {} weight {:?}",
                        s.agents[l.agent].name,
                        t.seat,
                        group_label(&s, t.group),
                        t.weight
                    );
                }
            }
            for op in schedule_ops(&s) {
                let _ = writeln!(out, "op {op}");
            }
        }
    }
    golden("schedules.txt", &out);
}
