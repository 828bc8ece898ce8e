//! Env workloads: throughput of any registered env under uniformly random legal actions (the
//! measurement `rpgc bench env` prints; docs/performance.md's throughput table compares it with the same
//! measurement made on JaxMARL with jit + vmap + scan), and [`CheapPlay`], B envs stepped with a
//! cheap deterministic legal pick, so that `cargo bench` times the env, not a sampler.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::env::{make, EnvError, EnvOptions, VecEnv, NUM_AGENTS};

/// Result of one throughput measurement.
#[derive(Clone, Debug)]
pub struct Throughput {
    /// Env name.
    pub env: String,
    /// B.
    pub num_envs: usize,
    /// T.
    pub steps: usize,
    /// Wall-clock seconds of the T vectorized steps (action sampling included).
    pub seconds: f64,
}

impl Throughput {
    /// Env steps per second (one vectorized step of B envs counts B).
    pub fn steps_per_second(&self) -> f64 {
        (self.num_envs * self.steps) as f64 / self.seconds
    }
}

/// Step `num_envs` envs `steps` times with uniformly random legal actions.
pub fn random_play(
    name: &str,
    num_envs: usize,
    steps: usize,
    seed: u64,
) -> Result<Throughput, EnvError> {
    let mut env = make(name, num_envs, seed, &EnvOptions::new())?;
    let num_actions = env.spec().num_actions;
    let mut rngs: Vec<ChaCha8Rng> = (0..num_envs)
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9e37_79b9_7f4a_7c15);
            rng.set_stream(i as u64);
            rng
        })
        .collect();
    let mut actions = vec![0u32; NUM_AGENTS * num_envs];
    env.reset();
    let start = Instant::now();
    for _ in 0..steps {
        let legal = env.batch().legal.as_slice().expect("standard layout");
        actions
            .par_chunks_mut(NUM_AGENTS)
            .zip(legal.par_chunks(NUM_AGENTS * num_actions))
            .zip(rngs.par_iter_mut())
            .with_min_len(64)
            .for_each(|((act, legal), rng)| {
                for (seat, a) in act.iter_mut().enumerate() {
                    *a = sample_legal(&legal[seat * num_actions..(seat + 1) * num_actions], rng);
                }
            });
        env.step(&actions);
    }
    Ok(Throughput {
        env: name.to_string(),
        num_envs,
        steps,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// A uniformly random index among the `true` entries of `legal` (which has at least one).
fn sample_legal(legal: &[bool], rng: &mut ChaCha8Rng) -> u32 {
    let count = legal.iter().filter(|&&l| l).count();
    let mut k = rng.random_range(0..count);
    for (i, &l) in legal.iter().enumerate() {
        if l {
            if k == 0 {
                return i as u32;
            }
            k -= 1;
        }
    }
    unreachable!("k < count")
}

/// B envs stepped with a cheap deterministic pick among the legal actions.
pub struct CheapPlay {
    env: Box<dyn VecEnv>,
    actions: Vec<u32>,
    t: usize,
}

impl CheapPlay {
    /// `num_envs` envs of `name`, reset with `seed`.
    pub fn new(name: &str, num_envs: usize, seed: u64) -> Result<Self, EnvError> {
        let mut env = make(name, num_envs, seed, &EnvOptions::new())?;
        env.reset();
        Ok(CheapPlay { env, actions: vec![0; NUM_AGENTS * num_envs], t: 0 })
    }

    /// One vectorized step; returns env 0's seat-0 reward (for `black_box`).
    pub fn step(&mut self) -> f32 {
        let n = self.env.spec().num_actions;
        let legal = self.env.batch().legal.as_slice().expect("standard layout");
        for (i, a) in self.actions.iter_mut().enumerate() {
            let row = &legal[i * n..(i + 1) * n];
            let count = row.iter().filter(|&&l| l).count().max(1);
            let k = (self.t.wrapping_mul(31) + i * 7) % count;
            *a = row.iter().enumerate().filter(|(_, &l)| l).nth(k).map_or(0, |(i, _)| i as u32);
        }
        self.t += 1;
        self.env.step(&self.actions).reward[[0, 0]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_only_picks_legal_actions_and_reaches_each() {
        let legal = [false, true, false, true, true];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut seen = [0usize; 5];
        for _ in 0..3000 {
            seen[sample_legal(&legal, &mut rng) as usize] += 1;
        }
        assert_eq!((seen[0], seen[2]), (0, 0));
        for i in [1, 3, 4] {
            assert!((800..1200).contains(&seen[i]), "{seen:?}");
        }
    }

    #[test]
    fn cheap_play_only_plays_legal_actions() {
        // The vectorized env asserts legality on every step; Hanabi masks most actions.
        let mut play = CheapPlay::new("hanabi:3x3", 16, 0).unwrap();
        for _ in 0..100 {
            play.step();
        }
        assert_eq!(play.t, 100);
    }
}
