//! Overcooked stepping cost without the action sampling of `rpgc bench env`: 1024 kitchens
//! of each layout stepped with a fixed cycle of joint actions (moves, turns, interacts), so
//! the figure is the env's own (rules, observation writing, auto-reset).
//!
//! Run with `cargo bench --bench overcooked`.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rpgc::env::{self, EnvOptions};

const NUM_ENVS: usize = 1024;

fn stepping(c: &mut Criterion) {
    let mut group = c.benchmark_group("overcooked_step_1024");
    group.throughput(Throughput::Elements(NUM_ENVS as u64));
    for spec in env::list().into_iter().filter(|s| s.name.starts_with("overcooked:")) {
        let mut vec_env =
            env::make(&spec.name, NUM_ENVS, 0, &EnvOptions::new()).expect("registered");
        vec_env.reset();
        // A different action per seat and env, cycling through all six over time.
        let cycles: Vec<Vec<u32>> = (0..6u32)
            .map(|shift| (0..2 * NUM_ENVS as u32).map(|i| (i * 7 + shift) % 6).collect())
            .collect();
        let mut k = 0;
        group.bench_function(spec.name.trim_start_matches("overcooked:"), |b| {
            b.iter(|| {
                k = (k + 1) % cycles.len();
                std::hint::black_box(vec_env.step(&cycles[k]).reward.sum())
            })
        });
    }
    group.finish();
}

criterion_group!(benches, stepping);
criterion_main!(benches);
