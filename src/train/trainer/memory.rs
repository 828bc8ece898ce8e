//! Before anything is allocated: the env's description, and the refusal of runs whose
//! rollouts and loss tapes would not fit in `max_memory_gib`.

use super::stream;
use crate::autodiff::sparse::MAX_SPARSE_DENSITY;
use crate::env::{self, EnvSpec, NUM_AGENTS};
use crate::rl::PolicyShape;
use crate::train::{Config, TrainError};

/// The env's description and the non-zeros of a first observation (rollouts keep sparse
/// rows sparse).
pub(super) fn probe_env(env_name: &str, config: &Config) -> Result<(EnvSpec, usize), TrainError> {
    let mut probe = env::make(env_name, 1, config.seed, &config.rollout.env_options)?;
    let spec = probe.spec().clone();
    let nnz = probe.reset().obs.iter().filter(|v| **v != 0.0).count();
    Ok((spec, nnz))
}

/// Refuses a run whose rollouts and loss tapes are estimated to need more than
/// `max_memory_gib`.
pub(super) fn check_memory(
    env_name: &str,
    config: &Config,
    shape: &PolicyShape,
    groups: usize,
    rollout_len: usize,
    probe_nnz: usize,
) -> Result<(), TrainError> {
    // Each group stores both seats' feature rows of T·B samples (sparse rows when the
    // observations are mostly zeros): the dominant memory cost of a run. One-tape losses
    // copy them into every loss's tape on top (measured on dense Overcooked rows: 4.4×
    // the rollouts' size); streamed losses (big groups, lookahead 1) hold a few chunks'
    // tapes (measured 2.2×).
    let samples = (groups * rollout_len * config.rollout.num_envs) as f64;
    let streamed = rollout_len * config.rollout.num_envs >= stream::STREAM_MIN_SAMPLES
        && config.optimizer.lookahead == 1;
    let copies = if streamed { 2.25 } else { 4.5 };
    let dense_row = 4.0 * shape.features as f64;
    let nnz_row = probe_nnz as f64 / NUM_AGENTS as f64;
    let row_bytes = if nnz_row <= MAX_SPARSE_DENSITY * shape.features as f64 {
        // Column index and value per non-zero, with room for denser states later on
        // (measured on Overcooked AD-RPG at 512 envs: 2.8 GB against 3.0 estimated).
        (8.0 * 1.5 * nnz_row + 8.0).min(dense_row)
    } else {
        dense_row
    };
    let gib = copies * samples * NUM_AGENTS as f64 * row_bytes / (1u64 << 30) as f64;
    if gib > f64::from(config.run.max_memory_gib) {
        return Err(TrainError::Memory {
            env: env_name.to_string(),
            groups,
            num_envs: config.rollout.num_envs,
            rollout_len,
            need_gib: gib,
            max_gib: config.run.max_memory_gib,
        });
    }
    Ok(())
}
