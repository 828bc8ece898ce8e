//! Hanabi stepping speed: one vectorized step of 1024 envs under random legal play (what
//! `rpgc bench env` times), and one game's observation write. Run with `cargo bench --bench hanabi`.

use criterion::{criterion_group, criterion_main, Criterion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpgc::env::hanabi::{Hanabi, Rules};
use rpgc::env::{make, EnvOptions, Game};

/// A cheap deterministic pick among the legal actions, so the bench times the env, not a sampler.
fn pick(legal: &[bool], salt: usize) -> u32 {
    let count = legal.iter().filter(|&&l| l).count();
    let k = salt % count;
    legal.iter().enumerate().filter(|(_, &l)| l).nth(k).map_or(0, |(i, _)| i as u32)
}

fn vectorized_step(c: &mut Criterion) {
    for variant in ["3x3", "5x5"] {
        let name = format!("hanabi:{variant}");
        let mut env = make(&name, 1024, 0, &EnvOptions::new()).expect("registered");
        let n = env.spec().num_actions;
        env.reset();
        let mut actions = vec![0u32; 2 * 1024];
        let mut t = 0usize;
        c.bench_function(&format!("{name} step 1024 envs"), |b| {
            b.iter(|| {
                let legal = env.batch().legal.as_slice().expect("standard layout");
                for (i, a) in actions.iter_mut().enumerate() {
                    *a = pick(&legal[i * n..(i + 1) * n], t.wrapping_mul(31) + i * 7);
                }
                t += 1;
                env.step(&actions).reward[[0, 0]]
            })
        });
    }
}

fn observation(c: &mut Criterion) {
    let rules = Rules::from_variant("5x5", &EnvOptions::new()).expect("registered");
    let mut game = Hanabi::new(rules);
    game.reset(&mut ChaCha8Rng::seed_from_u64(1));
    let mut out = vec![0.0f32; game.spec().obs_dim];
    c.bench_function("hanabi:5x5 write_obs", |b| {
        b.iter(|| {
            game.write_obs(0, &mut out);
            out[0]
        })
    });
}

criterion_group!(benches, vectorized_step, observation);
criterion_main!(benches);
