//! Phase timings of one Overcooked self-play update (rollout, critic values, the base
//! policy's taped loss and gradient, the critic's), for profiling the hot paths:
//! `cargo bench --bench oc_phases`.

use std::time::Instant;

use ndarray::Array2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpgc::autodiff::Tape;
use rpgc::nn::{categorical, Activation, Params};
use rpgc::rl::{
    collect, critic_loss, critic_values, seat_logits, Features, Players, PolicyShape, Rollout,
    Start,
};

/// Process CPU seconds (user + system, all threads) so far, from `/proc/self/stat`.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |k: usize| fields.get(k).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (ticks(11) + ticks(12)) / 100.0
}

fn main() {
    let dense = std::env::args().any(|a| a == "dense");
    let envs = 512;
    let mut env = rpgc::env::make("overcooked:cramped_room", envs, 0, &Default::default())
        .expect("overcooked env");
    let spec0 = env.spec().clone();
    let features =
        Features { obs_dim: spec0.obs_dim, append_legal: false, actions: spec0.num_actions };
    let shape = PolicyShape {
        actions: spec0.num_actions,
        features: features.len(),
        hidden: vec![64, 64],
        activation: Activation::Tanh,
    };
    let (policy, critic) = (shape.policy(), shape.critic());
    let theta: Params<f32> = policy.init(&mut ChaCha8Rng::seed_from_u64(0));
    let w: Params<f32> = critic.init(&mut ChaCha8Rng::seed_from_u64(1));
    let steps = spec0.episode_len;
    let mut r = Rollout::new(steps, envs, shape.features, shape.actions);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for round in 0..2 {
        let (t0, c0) = (Instant::now(), cpu_seconds());
        let players = Players {
            spec: &policy,
            seats: [&theta, &theta],
            features,
            shaped_factor: 0.0,
            switching: None,
        };
        collect(env.as_mut(), &players, Start::Reset, &mut r, &mut rng).expect("legal actions");
        let (t1, c1) = (Instant::now(), cpu_seconds());
        if round == 0 {
            let nnz = r.seat_rows(0).map_or(0, |rows| rows.nnz());
            println!(
                "seat 0: {:.1} non-zeros per row of {}",
                nnz as f64 / r.len() as f64,
                shape.features
            );
        }
        critic_values(&critic, &w, &mut r, 0.99, 0.95);
        let (t2, c2) = (Instant::now(), cpu_seconds());
        let tape = Tape::<f32>::new();
        let th = theta.to_tape(&tape);
        let mut total = None;
        for seat in 0..2 {
            let mask = r.seat_mask(seat);
            // `dense`: the trainer's current call (a dense leaf); else the sparse rows.
            let logits = if dense {
                policy.forward(&th, tape.leaf(r.seat_features(seat)))
            } else {
                seat_logits(&policy, &th, &r, seat)
            };
            let all = categorical::log_probs(logits, Some(&mask));
            let own = categorical::log_prob(all, &r.seat_actions(seat));
            let s = own.reshape((r.steps(), r.envs()));
            let wt = s.scan(0.9, &r.episode_starts(), false);
            let ratio = (wt.magic_box() - (wt - s).magic_box()).reshape((r.len(), 1));
            let adv =
                tape.leaf(Array2::from_shape_vec((r.len(), 1), r.adv_of(seat).to_vec()).unwrap());
            let term =
                (ratio * adv).sum() - categorical::entropy(all, Some(&mask)).sum().scale(0.01);
            total = Some(total.map_or(term, |t| t + term));
        }
        let t3 = Instant::now();
        let g = tape.grad(total.unwrap(), &th);
        let gsum: f32 = g.iter().map(|v| v.value().sum()).sum();
        let t4 = Instant::now();
        drop(tape);
        let c4 = cpu_seconds();
        let tape = Tape::<f32>::new();
        let wv = w.to_tape(&tape);
        let loss = critic_loss(&critic, &wv, &r, 0.5, 0.2);
        let t5 = Instant::now();
        let gc = tape.grad(loss, &wv);
        let csum: f32 = gc.iter().map(|v| v.value().sum()).sum();
        let t6 = Instant::now();
        drop(tape);
        let c6 = cpu_seconds();
        let s = |a: Instant, b: Instant| (b - a).as_secs_f64();
        println!(
            "round {round}: collect {:.3}s critic_values {:.3}s policy fwd {:.3}s bwd {:.3}s critic fwd {:.3}s bwd {:.3}s total {:.3}s (checks {gsum:.6e} {csum:.6e})",
            s(t0, t1), s(t1, t2), s(t2, t3), s(t3, t4), s(t4, t5), s(t5, t6), s(t0, Instant::now())
        );
        println!(
            "  cpu seconds: collect {:.2} critic_values {:.2} policy {:.2} critic {:.2} total {:.2}",
            c1 - c0, c2 - c1, c4 - c2, c6 - c4, c6 - c0
        );
    }
}
