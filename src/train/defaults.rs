//! The paper's hyperparameter table (appendix "RPG hyperparameters"), one column per env
//! family, keyed by the family's name: what a run's [`Config`](super::Config) starts from
//! before files and flags override it. The table belongs to training, so the env families
//! declare only their games.

use crate::nn::Activation;

/// A family's column of the paper's hyperparameter table.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingDefaults {
    /// Number of updates.
    pub updates: usize,
    /// Parallel envs per rollout group.
    pub num_envs: usize,
    /// Bases and the lookahead step with Adam (otherwise plain SGD, the matrix games').
    pub adam_bases: bool,
    /// Manipulator learning rate.
    pub manipulator_lr: f32,
    /// Base learning rate (also the critics').
    pub base_lr: f32,
    /// Base learning rate inside the lookahead.
    pub lookahead_lr: f32,
    /// γ, GAE λ and loaded-DiCE λ: the table gives them one value per family.
    pub discount: f32,
    /// Entropy coefficient of base agents.
    pub ent_coef: f32,
    /// Entropy coefficient when every learner only plays with itself.
    pub self_play_ent_coef: f32,
    /// Partner-play weight `eps`.
    pub partner_play: f64,
    /// Append the legal mask to observations.
    pub append_legal: bool,
    /// Hidden layer widths.
    pub hidden: &'static [usize],
    /// Hidden nonlinearity.
    pub activation: Activation,
}

impl TrainingDefaults {
    /// The values the paper's table shares between its deep-RL columns (STORM, Overcooked,
    /// Hanabi): Adam bases, γ = λ = 0.99, entropy 0.01, 1000 updates of 64×64 tanh agents.
    /// They are STORM's column.
    pub const DEEP_RL: TrainingDefaults = TrainingDefaults {
        updates: 1000,
        num_envs: 256,
        adam_bases: true,
        manipulator_lr: 8e-3,
        base_lr: 1e-4,
        lookahead_lr: 4e-4,
        discount: 0.99,
        ent_coef: 0.01,
        self_play_ent_coef: 0.01,
        partner_play: 0.15,
        append_legal: false,
        hidden: &[64, 64],
        activation: Activation::Tanh,
    };

    /// The column of env family `family` (its [`crate::env::Family::name`]), if the table
    /// has one.
    pub fn of(family: &str) -> Option<TrainingDefaults> {
        COLUMNS.iter().find(|(name, _)| *name == family).map(|(_, column)| column.clone())
    }
}

/// The paper's matrix-game column: SGD bases, no entropy bonus, no partner play.
const MATRIX: TrainingDefaults = TrainingDefaults {
    updates: 781,
    num_envs: 128,
    adam_bases: false,
    manipulator_lr: 1e-2,
    base_lr: 1e-2,
    lookahead_lr: 1e-1,
    discount: 0.95,
    ent_coef: 0.0,
    self_play_ent_coef: 0.0,
    partner_play: 0.0,
    append_legal: false,
    hidden: &[64, 64],
    activation: Activation::Tanh,
};

/// The paper's Overcooked column.
const OVERCOOKED: TrainingDefaults = TrainingDefaults {
    num_envs: 512,
    manipulator_lr: 1e-3,
    base_lr: 2e-4,
    lookahead_lr: 2e-4,
    self_play_ent_coef: 0.05,
    partner_play: 0.1,
    ..TrainingDefaults::DEEP_RL
};

/// The paper's Hanabi column: ReLU 512×512 agents that see their legal moves.
const HANABI: TrainingDefaults = TrainingDefaults {
    num_envs: 128,
    manipulator_lr: 2.5e-3,
    base_lr: 5e-3,
    lookahead_lr: 5e-3,
    self_play_ent_coef: 0.05,
    partner_play: 0.1,
    append_legal: true,
    hidden: &[512, 512],
    activation: Activation::Relu,
    ..TrainingDefaults::DEEP_RL
};

/// Every column, by family name.
const COLUMNS: [(&str, TrainingDefaults); 5] = [
    ("matrix", MATRIX),
    // Repeated matrix games are the matrix games' multi-step versions.
    ("repeated", MATRIX),
    ("storm", TrainingDefaults::DEEP_RL),
    ("overcooked", OVERCOOKED),
    ("hanabi", HANABI),
];

#[cfg(test)]
mod tests {
    use super::*;

    /// A column under a name no family has would never be read.
    #[test]
    fn every_column_is_of_a_registered_family() {
        for (name, _) in &COLUMNS {
            assert!(
                crate::env::FAMILIES.iter().any(|f| f.name() == *name),
                "column `{name}` names no registered family"
            );
        }
    }
}
