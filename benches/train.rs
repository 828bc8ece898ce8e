//! Criterion: one AD-RPG update (n = 2, lookahead 1, 128 envs) on the matrix games `demo` and
//! `coordination`, the README's updates/s figures.

use criterion::{criterion_group, criterion_main, Criterion};
use rpgc::compile::{builtin_source, compile_source};
use rpgc::train::{Config, Trainer};

fn ad_rpg_update(c: &mut Criterion) {
    for game in ["demo", "coordination"] {
        let schedule =
            compile_source("ad_rpg", builtin_source("ad_rpg").expect("shipped spec"), &[])
                .expect("shipped spec compiles");
        let mut config = Config::defaults("matrix", 0.0);
        config.checkpoint_every = usize::MAX;
        let mut trainer =
            Trainer::new(schedule, config, &format!("matrix:{game}")).expect("trainer");
        c.bench_function(&format!("ad_rpg_update/{game}"), |b| {
            b.iter(|| trainer.update().expect("update"))
        });
    }
}

criterion_group!(benches, ad_rpg_update);
criterion_main!(benches);
