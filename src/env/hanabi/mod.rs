//! The `hanabi` family (not built yet: its issue owns this file).

use super::{EnvError, EnvOptions, EnvSpec, ReplayRecord, VecEnv, NUM_AGENTS};

/// Registered variants of this family.
pub fn variants() -> Vec<EnvSpec> {
    Vec::new()
}

/// Make `num_envs` instances of `variant`.
pub fn make(
    variant: &str,
    _num_envs: usize,
    _seed: u64,
    _options: &EnvOptions,
) -> Result<Box<dyn VecEnv>, EnvError> {
    Err(EnvError::Unknown { name: format!("hanabi:{variant}"), known: String::new() })
}

/// Replay a scripted episode of `variant`.
pub fn replay(
    variant: &str,
    _reset: &serde_json::Value,
    _actions: &[[i64; NUM_AGENTS]],
    _render: bool,
) -> Result<Vec<ReplayRecord>, EnvError> {
    Err(EnvError::Unknown { name: format!("hanabi:{variant}"), known: String::new() })
}
