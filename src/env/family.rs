//! The env family interface: each family (matrix, repeated, storm, overcooked, hanabi) declares its
//! name, its registered variants and how to make, replay and play live a variant.
//! [`super::FAMILIES`] is the registry every env name resolves through.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::watch::Live;
use super::{
    record_episode, EnvError, EnvOptions, EnvSpec, Game, ReplayRecord, ReplayScript, VecEnv,
    FAMILIES, NUM_AGENTS,
};

/// What [`Family::make`] is asked for.
#[derive(Clone, Copy, Debug)]
pub struct MakeRequest<'a> {
    /// The part of the env name after `family:` (`""` for the family's default variant).
    pub variant: &'a str,
    /// B.
    pub num_envs: usize,
    /// Seed of env `i`'s stream `i`.
    pub seed: u64,
    /// The config's `env_options`.
    pub options: &'a EnvOptions,
}

/// One env family.
pub trait Family: Sync {
    /// The family's name: the part of an env name before the first `:`.
    fn name(&self) -> &'static str;
    /// Its registered variants, default first.
    fn variants(&self) -> Vec<EnvSpec>;
    /// Make `req.num_envs` instances of `req.variant` (call [`Family::make_variant`], which
    /// refuses options for families that take none).
    fn make(&self, req: &MakeRequest<'_>) -> Result<Box<dyn VecEnv>, EnvError>;
    /// Whether `env_options` mean anything to this family.
    fn takes_options(&self) -> bool {
        false
    }
    /// Replay `script` on `variant`, stopping at the first done; its `reset` holds the pins
    /// [`Family::live`] wrote.
    fn replay(&self, variant: &str, script: &ReplayScript, render: bool) -> ReplayResult;
    /// A fresh episode of `variant` for people to watch or play: its reset drawn from `rng`
    /// exactly as [`Game::reset`] draws it in training, its random draws written down as the
    /// pins of a replay script that [`Family::replay`] plays again, and what people see of
    /// it ([`super::watch::Shown`]).
    fn live(&self, variant: &str, rng: &mut ChaCha8Rng) -> Result<Box<dyn Live>, EnvError>;

    /// [`Family::make`] with the request spelled out, refusing options the family does not
    /// take.
    fn make_variant(
        &self,
        variant: &str,
        num_envs: usize,
        seed: u64,
        options: &EnvOptions,
    ) -> Result<Box<dyn VecEnv>, EnvError> {
        if !self.takes_options() {
            if let Some(key) = options.keys().next() {
                return Err(EnvError::BadOption {
                    env: format!("{}:{variant}", self.name()).trim_end_matches(':').to_string(),
                    key: key.clone(),
                    reason: "this environment takes no options".to_string(),
                });
            }
        }
        self.make(&MakeRequest { variant, num_envs, seed, options })
    }

    /// [`Family::replay`] of a script with these pins and actions.
    fn replay_pins(
        &self,
        variant: &str,
        reset: &serde_json::Value,
        actions: &[[i64; NUM_AGENTS]],
        render: bool,
    ) -> ReplayResult {
        let env = format!("{}:{variant}", self.name());
        let script = ReplayScript { env, reset: reset.clone(), actions: actions.to_vec() };
        self.replay(variant, &script, render)
    }
}

/// The records of a replayed episode.
pub type ReplayResult = Result<Vec<ReplayRecord>, EnvError>;

/// `family:variant` split at the first colon (`variant` is `""` without one).
pub fn split_name(name: &str) -> (&str, &str) {
    match name.split_once(':') {
        Some((family, variant)) => (family, variant),
        None => (name, ""),
    }
}

/// The family of env `name` and the variant part of the name.
pub fn resolve(name: &str) -> Result<(&'static dyn Family, &str), EnvError> {
    let (family, variant) = split_name(name);
    match FAMILIES.iter().find(|f| f.name() == family) {
        Some(f) => Ok((*f, variant)),
        None => {
            let known: Vec<String> = super::list().into_iter().map(|s| s.name).collect();
            Err(EnvError::unknown(name, &known))
        }
    }
}

/// The error for a variant name the family does not have, listing the ones it has.
pub fn unknown_variant<'a>(name: String, known: impl IntoIterator<Item = &'a str>) -> EnvError {
    let known: Vec<String> = known.into_iter().map(str::to_string).collect();
    EnvError::unknown(&name, &known)
}

/// Replay `actions` from `game`'s current state for a game whose steps draw nothing (every
/// random draw of the episode was pinned when `game` was built).
pub fn replay_undrawn<G: Game>(
    game: G,
    actions: &[[i64; NUM_AGENTS]],
    render: bool,
) -> ReplayResult {
    // Never consulted by such a game; any seed would do.
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    record_episode(game, actions, render, |game, _, joint| Ok(game.step(joint, &mut rng)))
}

#[cfg(test)]
mod tests {
    use miette::Diagnostic;

    /// A near miss of an env's name (a typo, another case, a wrong variant) is told the name
    /// it was near, beside the list.
    #[test]
    fn unknown_envs_suggest_the_near_name() {
        for (asked, meant) in [
            ("stomr", "storm"),
            ("Storm", "storm"),
            ("overcooked:cramped", "overcooked:cramped_room"),
            ("matrix:dmeo", "matrix:demo"),
        ] {
            let err = crate::env::make(asked, 1, 0, &Default::default()).err().unwrap();
            let help = err.help().map(|h| h.to_string()).unwrap_or_default();
            assert!(help.starts_with(&format!("did you mean `{meant}`?")), "{asked}: {help}");
        }
        let err = crate::env::make("chess", 1, 0, &Default::default()).err().unwrap();
        let help = err.help().map(|h| h.to_string()).unwrap_or_default();
        assert!(help.starts_with("known environments: "), "{help}");
    }
}
