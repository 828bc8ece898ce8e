//! Criterion: one AD-RPG update (n = 2, lookahead 1, 128 envs) on the matrix games `demo` and
//! `coordination`, the figures of docs/performance.md (the workload of `rpgc bench train`).

use criterion::{criterion_group, criterion_main, Criterion};
use rpgc::bench::train::TrainWorkload;

fn ad_rpg_update(c: &mut Criterion) {
    for game in ["demo", "coordination"] {
        let mut trainer =
            TrainWorkload::ad_rpg(&format!("matrix:{game}")).trainer().expect("trainer");
        c.bench_function(&format!("ad_rpg_update/{game}"), |b| {
            b.iter(|| trainer.update().expect("update"))
        });
    }
}

criterion_group!(benches, ad_rpg_update);
criterion_main!(benches);
