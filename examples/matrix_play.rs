//! Train a shipped spec on a matrix game through the library (`compile_source`, `Trainer`),
//! with no run dir, and print every agent's final policy per seat.
//!
//! ```text
//! cargo run --release --example matrix_play -- [ALGO] [GAME] [SEEDS] [UPDATES] [LOOKAHEAD] [LAMBDA] [EPS]
//! ```
//!
//! The arguments are positional, each with a default: `ALGO` a spec of `specs/` by name
//! (`ad_rpg`), `GAME` a built-in `matrix:GAME` (`demo`), `SEEDS` trains seeds `0..SEEDS` (3),
//! `UPDATES` (781), `LOOKAHEAD` steps (1), and `LAMBDA` (1) and `EPS` (0), set only where the
//! spec declares them. Environment variables change the config: `LR=m,b,la` (manipulator, base
//! and lookahead learning rates), `HIDDEN=16,16`, `ENVS=128`, `FIRST_ORDER=1` (the first-order
//! ablation: the manipulators get no gradient) and `VERBOSE=1` (gradient norms and losses every
//! 100 updates).

use rpgc::compile::{builtin_names, builtin_source, compile_source};
use rpgc::train::{Config, Trainer};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let get = |i: usize, d: &str| args.get(i).cloned().unwrap_or_else(|| d.to_string());
    let algo = get(0, "ad_rpg");
    let game = get(1, "demo");
    let seeds: u64 = get(2, "3").parse().unwrap_or(3);
    let updates: usize = get(3, "781").parse().unwrap_or(781);
    let lookahead: usize = get(4, "1").parse().unwrap_or(1);
    let lambda: f64 = get(5, "1").parse().unwrap_or(1.0);
    let eps: f64 = get(6, "0").parse().unwrap_or(0.0);
    let first_order = std::env::var("FIRST_ORDER").is_ok();
    for seed in 0..seeds {
        let schedule = match compile_builtin(&algo, lambda, eps) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        let mut config = Config::defaults("matrix", 0.0);
        config.seed = seed;
        config.updates = updates;
        config.optimizer.lookahead = lookahead;
        if let Ok(v) = std::env::var("LR") {
            let v: Vec<f32> = v.split(',').filter_map(|x| x.parse().ok()).collect();
            if v.len() == 3 {
                (
                    config.optimizer.manipulator_lr,
                    config.optimizer.base_lr,
                    config.optimizer.lookahead_lr,
                ) = (v[0], v[1], v[2]);
            }
        }
        if let Ok(v) = std::env::var("HIDDEN") {
            config.network.hidden = v.split(',').filter_map(|x| x.parse().ok()).collect();
        }
        if let Ok(v) = std::env::var("ENVS") {
            config.rollout.num_envs = v.parse().unwrap_or(config.rollout.num_envs);
        }
        let mut t = match Trainer::new(schedule, config, &format!("matrix:{game}")) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("{e}");
                std::process::exit(1);
            }
        };
        t.first_order_only = first_order;
        let start = std::time::Instant::now();
        for _ in 0..updates {
            match t.update() {
                Err(e) => {
                    eprintln!("{e}");
                    std::process::exit(1);
                }
                Ok(m) => {
                    if std::env::var("VERBOSE").is_ok() && m.update % 100 == 0 {
                        eprintln!("{:?} {:?}", m.grad_norms, m.losses);
                    }
                }
            }
        }
        let per = start.elapsed().as_secs_f64() * 1e3 / updates as f64;
        print!("seed {seed} ({per:.3} ms/update):");
        for (i, a) in t.schedule.agents.iter().enumerate() {
            let [p0, p1] = t.matrix_policy(i);
            let f = |v: &[f32]| v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" ");
            print!("  {}: [{}] [{}]", a.name, f(&p0), f(&p1));
        }
        println!();
    }
}

/// Shipped spec `name` with `lambda` and `eps` set where the spec declares them.
fn compile_builtin(name: &str, lambda: f64, eps: f64) -> Result<rpgc::compile::Schedule, String> {
    let src = builtin_source(name)
        .ok_or_else(|| format!("no shipped spec `{name}` (known: {})", builtin_names()))?;
    let declared = compile_source(name, src, &[]).map_err(|e| format!("{e:?}"))?.params;
    let sets: Vec<(String, f64)> = [("lambda", lambda), ("eps", eps)]
        .into_iter()
        .filter(|(k, _)| declared.contains_key(*k))
        .map(|(k, v)| (k.to_string(), v))
        .collect();
    compile_source(name, src, &sets).map_err(|e| format!("{e:?}"))
}
