//! Training configuration: the paper's per-environment defaults (appendix table "RPG
//! hyperparameters"), overridden by a RON file (`--config`) and then by individual flags.
//! The resolved config is what the run dir records.
//!
//! [`Config`] holds its fields in sections (rollout, optimizer, loss, clipping, network,
//! run), each field named as its key; files, `--cfg`, `config.ron` and `run.json` know only
//! the flat keys, which [`ConfigFile`] reads and the private `ConfigRecord` writes and reads
//! back. Every max gradient norm is a [`MaxGradNorm`]: 0 or unset means no clipping.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::TrainError;
use super::TrainingDefaults;
pub use crate::nn::Activation;

/// An optimizer choice. Bases (and their lookahead steps, differentiably, at `lookahead_lr`
/// from the outer step's state), manipulators and critics each pick one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Optimizer {
    /// Plain gradient descent.
    Sgd,
    /// Optimistic gradient descent (`2g_t − g_{t−1}`; the reference code's matrix bases).
    Optimistic,
    /// Adam (β = 0.9, 0.999; ε = `adam_eps`).
    Adam,
}

/// The most updates a run may ask for (10^8: about a thousand times the paper's longest run,
/// Overcooked's 91 553),
/// so a mistyped count (`--updates 4294967296`, a study's `updates` or `scale`) is refused
/// instead of training without end.
pub const MAX_UPDATES: usize = 100_000_000;

/// The resolved training configuration, in sections. Its serialized form is the flat
/// `ConfigRecord`, keyed as config files are; each field keeps its key's name.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "ConfigRecord", into = "ConfigRecord")]
pub struct Config {
    /// Seed of every random draw of the run.
    pub seed: u64,
    /// Number of updates.
    pub updates: usize,
    /// How rollouts are collected.
    pub rollout: RolloutConfig,
    /// The optimizers, their learning rates and the lookahead.
    pub optimizer: OptimizerConfig,
    /// Discounts and the losses' coefficients.
    pub loss: LossConfig,
    /// Gradient and value clipping.
    pub clipping: ClippingConfig,
    /// The networks and their inputs.
    pub network: NetworkConfig,
    /// What the run writes, and what it may ask of the machine.
    pub run: RunConfig,
}

/// How rollouts are collected.
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutConfig {
    /// Parallel envs per rollout group (the paper's batch size).
    pub num_envs: usize,
    /// Vectorized steps per rollout (default: the env's episode length).
    pub rollout_len: Option<usize>,
    /// Episodes run on across updates: each rollout group's envs keep their states from one
    /// rollout to the next (the reference code's batches) instead of resetting at every
    /// rollout (the default, `false`).
    pub continue_episodes: bool,
    /// Reference-code option: the base step reuses the first lookahead step's rollouts
    /// instead of rolling out again after the manipulator step.
    pub reuse_lookahead_rollouts: bool,
    /// Factor on the env's shaping reward.
    pub shaped_reward_factor: f32,
    /// Family-specific env options.
    pub env_options: BTreeMap<String, f64>,
}

/// The optimizers, their learning rates and the lookahead.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimizerConfig {
    /// Differentiable lookahead steps N.
    pub lookahead: usize,
    /// Optimizer of base steps and of the lookahead (the paper's table: SGD for matrix games,
    /// Adam elsewhere).
    pub base_optimizer: Optimizer,
    /// Optimizer of manipulator steps. The paper does not name it; the reference code uses
    /// Adam for every env (its manipulators' second-order gradients are small, and Adam's
    /// per-parameter scaling is what lets a manipulator move at `manipulator_lr`).
    pub manipulator_optimizer: Optimizer,
    /// Optimizer of critic steps (the reference code: Adam).
    pub critic_optimizer: Optimizer,
    /// Manipulator learning rate.
    pub manipulator_lr: f32,
    /// Base learning rate (the real step).
    pub base_lr: f32,
    /// Base learning rate inside the lookahead.
    pub lookahead_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
    /// Adam's ε (the reference code passes 1e-5 to every Adam).
    pub adam_eps: f32,
    /// Adam's `eps_root` (added under the square root) of base steps and lookahead steps;
    /// unset: 1e-12. The reference code's bases use 1e-5, which shrinks steps of parameters
    /// whose gradients are small (early in training) by up to a few hundred times.
    pub base_adam_eps_root: Option<f32>,
    /// Adam's `eps_root` of manipulator and critic steps; unset: 1e-12 (the reference
    /// code: 0, optax's default).
    pub adam_eps_root: Option<f32>,
    /// Adam's ε of manipulator steps; unset: `adam_eps`. A manipulator's gradient through
    /// the lookahead is often far smaller per parameter than `adam_eps` (STORM: ~1e-7
    /// against 1e-5), so its Adam step is a small fraction of its learning rate (the
    /// `relative_steps` metric); a smaller ε gives it full steps.
    pub manipulator_adam_eps: Option<f32>,
}

/// Discounts and the losses' coefficients.
#[derive(Clone, Debug, PartialEq)]
pub struct LossConfig {
    /// Discount γ.
    pub gamma: f32,
    /// GAE λ.
    pub gae_lambda: f32,
    /// Loaded DiCE λ.
    pub dice_lambda: f32,
    /// Value-loss coefficient.
    pub vf_coef: f32,
    /// Entropy coefficient of base agents.
    pub ent_coef: f32,
    /// Partner-play weight. Where the spec declares `param eps`, this is the `eps` the run
    /// trains with: the spec's own default unless `--set eps=…` or a config file's
    /// `partner_play` gives another ([`crate::run::EpsSource`]).
    pub partner_play: f64,
    /// Reference-code option: add 1 to bases' normalized advantages.
    pub base_advantage_shift: bool,
}

/// Gradient and value clipping. Every max gradient norm is a [`MaxGradNorm`]: 0 or unset
/// means no clipping.
#[derive(Clone, Debug, PartialEq)]
pub struct ClippingConfig {
    /// Max gradient norm of manipulator steps.
    pub manipulator_max_grad_norm: MaxGradNorm,
    /// Max gradient norm of each base's real step (never of lookahead steps). The reference
    /// code clips at 0.5, over all bases' gradients together.
    pub base_max_grad_norm: MaxGradNorm,
    /// Max gradient norm of each critic's step. The reference code clips at 0.5, over all
    /// critics' gradients together.
    pub critic_max_grad_norm: MaxGradNorm,
    /// PPO's value clipping range ε of the critic loss; unset: 0.2 (the reference code: 0.5).
    pub value_clip: Option<f32>,
}

/// The networks and their inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkConfig {
    /// Hidden layer widths of every policy and critic MLP (paper: 64x64; Hanabi 512x512).
    pub hidden: Vec<usize>,
    /// Nonlinearity of the hidden layers (`Tanh` or `Relu`).
    pub activation: Activation,
    /// Append the legal mask to the observation (the paper's Hanabi agents).
    pub append_legal: bool,
}

/// What the run writes, and what it may ask of the machine.
#[derive(Clone, Debug, PartialEq)]
pub struct RunConfig {
    /// Write a checkpoint every this many updates (and at the end).
    pub checkpoint_every: usize,
    /// Refuse to start a run whose rollouts and loss tapes are estimated to need more than
    /// this many GiB (the machine is shared; an Overcooked AD-RPG run at the paper's batch of
    /// 512 full 400-step episodes per group needs about 20 GiB).
    pub max_memory_gib: f32,
    /// Record every agent's action probabilities at the env's reset state after each update
    /// in the run's metrics (`policies`): on a matrix game the whole policy, so a study can
    /// tell a policy that oscillates from one that settles. Training is the same either way.
    pub record_policies: bool,
}

/// A max gradient norm: a step's gradients are scaled down to it where their global norm is
/// above it. The one convention of every max norm key: 0 or unset is no clipping. The value
/// is kept as the config spelled it (unset, 0 or a norm), so that the record reads back the
/// same.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MaxGradNorm(Option<f32>);

impl MaxGradNorm {
    /// No clipping (the key unset).
    pub const UNSET: MaxGradNorm = MaxGradNorm(None);

    /// Clip at `norm` (0: no clipping).
    pub fn at(norm: f32) -> Self {
        MaxGradNorm(Some(norm))
    }

    /// The norm to clip at; `None`: no clipping.
    pub fn limit(self) -> Option<f32> {
        self.0.filter(|&norm| norm > 0.0)
    }

    /// The value as the config spelled it (`None`: unset).
    pub fn spelled(self) -> Option<f32> {
        self.0
    }
}

/// The config as a run dir records it (`config.ron`, and `run.json`'s `config`): one flat
/// struct whose keys are those a config file writes, in this order. Its serialized form must
/// never change (a run dir's identity hashes it); [`Config`] reads and writes itself through
/// it. Each field is documented where [`Config`]'s sections hold it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigRecord {
    seed: u64,
    updates: usize,
    num_envs: usize,
    rollout_len: Option<usize>,
    lookahead: usize,
    base_optimizer: Optimizer,
    manipulator_optimizer: Optimizer,
    critic_optimizer: Optimizer,
    adam_eps: f32,
    manipulator_lr: f32,
    base_lr: f32,
    lookahead_lr: f32,
    critic_lr: f32,
    gamma: f32,
    gae_lambda: f32,
    dice_lambda: f32,
    vf_coef: f32,
    ent_coef: f32,
    manipulator_max_grad_norm: f32,
    partner_play: f64,
    base_advantage_shift: bool,
    reuse_lookahead_rollouts: bool,
    append_legal: bool,
    shaped_reward_factor: f32,
    checkpoint_every: usize,
    hidden: Vec<usize>,
    activation: Activation,
    max_memory_gib: f32,
    env_options: BTreeMap<String, f64>,
    #[serde(default)]
    continue_episodes: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    base_adam_eps_root: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    adam_eps_root: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    manipulator_adam_eps: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    base_max_grad_norm: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    critic_max_grad_norm: Option<f32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    value_clip: Option<f32>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    record_policies: bool,
}

/// A config file: any subset of [`Config`]'s fields; unknown keys are errors. Written
/// back ([`ConfigFile::to_ron`]) with only the keys it sets.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    #[serde(skip_serializing_if = "Option::is_none")]
    seed: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    updates: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    num_envs: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rollout_len: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lookahead: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base_optimizer: Option<Optimizer>,
    #[serde(skip_serializing_if = "Option::is_none")]
    manipulator_optimizer: Option<Optimizer>,
    #[serde(skip_serializing_if = "Option::is_none")]
    critic_optimizer: Option<Optimizer>,
    #[serde(skip_serializing_if = "Option::is_none")]
    adam_eps: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    manipulator_lr: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base_lr: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    lookahead_lr: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    critic_lr: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gamma: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gae_lambda: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    dice_lambda: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    vf_coef: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ent_coef: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    manipulator_max_grad_norm: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    partner_play: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base_advantage_shift: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    reuse_lookahead_rollouts: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    append_legal: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    shaped_reward_factor: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    checkpoint_every: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    hidden: Option<Vec<usize>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    activation: Option<Activation>,
    #[serde(skip_serializing_if = "Option::is_none")]
    max_memory_gib: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    env_options: Option<BTreeMap<String, f64>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    continue_episodes: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base_adam_eps_root: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    adam_eps_root: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    manipulator_adam_eps: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    base_max_grad_norm: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    critic_max_grad_norm: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    value_clip: Option<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    record_policies: Option<bool>,
}

/// The reference implementation's settings per env family (`configs/reference/FAMILY.ron`,
/// compiled in): its rollout length, continuing episodes, optimizers and rates, so that a
/// run or a benchmark does exactly the reference's work per update.
const REFERENCE_PRESETS: [(&str, &str); 4] = [
    ("matrix", include_str!("../../configs/reference/matrix.ron")),
    ("storm", include_str!("../../configs/reference/storm.ron")),
    ("overcooked", include_str!("../../configs/reference/overcooked.ron")),
    ("hanabi", include_str!("../../configs/reference/hanabi.ron")),
];

impl ConfigFile {
    /// Whether it sets no key.
    pub fn is_empty(&self) -> bool {
        *self == ConfigFile::default()
    }

    /// As a config file's text: the keys it sets, one per line, in RON with implicit `Some`
    /// (what [`ron_options`] reads back to this same value).
    pub fn to_ron(&self) -> String {
        let pretty = ron::ser::PrettyConfig::default()
            .extensions(ron::extensions::Extensions::IMPLICIT_SOME);
        // Serializing plain data (numbers, names, lists and maps of them) cannot fail.
        let mut text = ron::ser::to_string_pretty(self, pretty).unwrap_or_default();
        text.push('\n');
        text
    }

    /// Whether it records every agent's policies each update (`record_policies`), when set.
    pub fn record_policies(&self) -> Option<bool> {
        self.record_policies
    }

    /// Its reward-shaping factor (`shaped_reward_factor`), when set.
    pub fn shaped_reward_factor(&self) -> Option<f32> {
        self.shaped_reward_factor
    }
}

impl ConfigFile {
    /// The reference implementation's settings for env family `family`, if it has them.
    ///
    /// # Errors
    /// Never for the shipped presets (a test parses each); named as the preset's file.
    pub fn reference_preset(family: &str) -> Option<Result<Self, TrainError>> {
        let (name, text) = REFERENCE_PRESETS.iter().find(|(f, _)| *f == family)?;
        let path = format!("configs/reference/{name}.ron");
        Some(
            ron_options()
                .from_str(text)
                .map_err(|e| TrainError::file(Path::new(&path), e.to_string())),
        )
    }
}

/// Parse RON with implicit `Some` (so `lookahead: 4` means `Some(4)`).
pub fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

/// How deep [`ron_options`] lets brackets nest: the RON library's default, which keeps a
/// hostile file from overflowing the stack.
const RON_NESTING: usize = 128;

/// A RON error as rpgc's messages give it: the library's text, except that a file nested
/// too deeply is said so plainly, without the library's advice to its own programmers
/// (options and crates a user of rpgc cannot set).
pub fn ron_error(e: &ron::error::SpannedError) -> String {
    match e.code {
        ron::Error::ExceededRecursionLimit => format!(
            "{}: nested too deeply (brackets may nest at most {RON_NESTING} levels)",
            e.span
        ),
        _ => e.to_string(),
    }
}

impl ConfigFile {
    /// This file with every key `top` sets replaced by `top`'s value (`--cfg` over
    /// `--config`).
    pub fn overlay(self, top: ConfigFile) -> ConfigFile {
        ConfigFile {
            seed: top.seed.or(self.seed),
            updates: top.updates.or(self.updates),
            num_envs: top.num_envs.or(self.num_envs),
            rollout_len: top.rollout_len.or(self.rollout_len),
            lookahead: top.lookahead.or(self.lookahead),
            base_optimizer: top.base_optimizer.or(self.base_optimizer),
            manipulator_optimizer: top.manipulator_optimizer.or(self.manipulator_optimizer),
            critic_optimizer: top.critic_optimizer.or(self.critic_optimizer),
            adam_eps: top.adam_eps.or(self.adam_eps),
            manipulator_lr: top.manipulator_lr.or(self.manipulator_lr),
            base_lr: top.base_lr.or(self.base_lr),
            lookahead_lr: top.lookahead_lr.or(self.lookahead_lr),
            critic_lr: top.critic_lr.or(self.critic_lr),
            gamma: top.gamma.or(self.gamma),
            gae_lambda: top.gae_lambda.or(self.gae_lambda),
            dice_lambda: top.dice_lambda.or(self.dice_lambda),
            vf_coef: top.vf_coef.or(self.vf_coef),
            ent_coef: top.ent_coef.or(self.ent_coef),
            manipulator_max_grad_norm: top
                .manipulator_max_grad_norm
                .or(self.manipulator_max_grad_norm),
            partner_play: top.partner_play.or(self.partner_play),
            base_advantage_shift: top.base_advantage_shift.or(self.base_advantage_shift),
            reuse_lookahead_rollouts: top
                .reuse_lookahead_rollouts
                .or(self.reuse_lookahead_rollouts),
            append_legal: top.append_legal.or(self.append_legal),
            shaped_reward_factor: top.shaped_reward_factor.or(self.shaped_reward_factor),
            checkpoint_every: top.checkpoint_every.or(self.checkpoint_every),
            hidden: top.hidden.or(self.hidden),
            activation: top.activation.or(self.activation),
            max_memory_gib: top.max_memory_gib.or(self.max_memory_gib),
            env_options: top.env_options.or(self.env_options),
            continue_episodes: top.continue_episodes.or(self.continue_episodes),
            base_adam_eps_root: top.base_adam_eps_root.or(self.base_adam_eps_root),
            adam_eps_root: top.adam_eps_root.or(self.adam_eps_root),
            manipulator_adam_eps: top.manipulator_adam_eps.or(self.manipulator_adam_eps),
            base_max_grad_norm: top.base_max_grad_norm.or(self.base_max_grad_norm),
            critic_max_grad_norm: top.critic_max_grad_norm.or(self.critic_max_grad_norm),
            value_clip: top.value_clip.or(self.value_clip),
            record_policies: top.record_policies.or(self.record_policies),
        }
    }

    /// One `--cfg KEY=VALUE`: `VALUE` read as that key's RON value (`0.1`, `[64, 64]`,
    /// `adam`), an unknown key named with the closest known one.
    ///
    /// # Errors
    /// The key is not a config key, or the value is not of its type.
    pub fn from_key_value(key: &str, value: &str) -> Result<Self, TrainError> {
        let field = format!("--cfg {key}");
        ron_options().from_str(&format!("({key}: {value})")).map_err(|e| {
            let reason = match &e.code {
                ron::Error::NoSuchStructField { expected, found, .. } => {
                    let hint = crate::diag::did_you_mean(found, expected.iter().copied())
                        .map_or(String::new(), |k| format!("; did you mean `{k}`?"));
                    format!("`{found}` is no config key{hint} (docs/training.md lists them)")
                }
                other => format!("`{value}` is not a value of `{key}`: {other}"),
            };
            TrainError::file(Path::new(&field), reason)
        })
    }

    /// The partner-play weight this file sets, if it sets one.
    pub fn partner_play(&self) -> Option<f64> {
        self.partner_play
    }

    /// Read and parse a config file (a regular file of at most [`crate::io::MAX_INPUT_BYTES`]),
    /// or, where no such file exists and the text is a RON struct (`(num_envs: 16)`), the
    /// config written inline.
    pub fn read(path: &Path) -> Result<Self, TrainError> {
        let inline = path.to_str().filter(|t| t.trim_start().starts_with('(') && !path.exists());
        if let Some(text) = inline {
            let field = Path::new("--config (inline)");
            return ron_options()
                .from_str(text)
                .map_err(|e| TrainError::file(field, ron_error(&e)));
        }
        let text = crate::io::read_text(path, crate::io::MAX_INPUT_BYTES)
            .map_err(|e| TrainError::file(path, input_reason(&e)))?;
        ron_options().from_str(&text).map_err(|e| TrainError::file(path, ron_error(&e)))
    }
}

/// An input error's reason without the path, which [`TrainError::File`] names itself.
pub fn input_reason(e: &crate::io::InputError) -> String {
    let text = e.to_string();
    let quoted = format!("`{}`", e.path());
    text.replace(&format!("{quoted}: "), "").replace(&quoted, "the file")
}

impl Config {
    /// The defaults of env family `family`'s column of the paper's table (a family without
    /// a column gets the STORM column).
    pub fn defaults(family: &str, shaped_reward_factor: f32) -> Self {
        let column = TrainingDefaults::of(family).unwrap_or(TrainingDefaults::DEEP_RL);
        Self::from_column(&column, shaped_reward_factor)
    }

    /// The config a family's column of the paper's table gives.
    pub fn from_column(column: &TrainingDefaults, shaped_reward_factor: f32) -> Self {
        Config {
            seed: 0,
            updates: column.updates,
            rollout: RolloutConfig {
                num_envs: column.num_envs,
                rollout_len: None,
                continue_episodes: false,
                reuse_lookahead_rollouts: false,
                shaped_reward_factor,
                env_options: BTreeMap::new(),
            },
            optimizer: OptimizerConfig {
                lookahead: 1,
                base_optimizer: if column.adam_bases { Optimizer::Adam } else { Optimizer::Sgd },
                manipulator_optimizer: Optimizer::Adam,
                critic_optimizer: Optimizer::Adam,
                manipulator_lr: column.manipulator_lr,
                base_lr: column.base_lr,
                lookahead_lr: column.lookahead_lr,
                critic_lr: column.base_lr,
                adam_eps: 1e-5,
                base_adam_eps_root: None,
                adam_eps_root: None,
                manipulator_adam_eps: None,
            },
            loss: LossConfig {
                gamma: column.discount,
                gae_lambda: column.discount,
                dice_lambda: column.discount,
                vf_coef: 0.5,
                ent_coef: column.ent_coef,
                partner_play: column.partner_play,
                base_advantage_shift: false,
            },
            clipping: ClippingConfig {
                manipulator_max_grad_norm: MaxGradNorm::at(0.5),
                base_max_grad_norm: MaxGradNorm::UNSET,
                critic_max_grad_norm: MaxGradNorm::UNSET,
                value_clip: None,
            },
            network: NetworkConfig {
                hidden: column.hidden.to_vec(),
                activation: column.activation,
                append_legal: column.append_legal,
            },
            run: RunConfig { checkpoint_every: 100, max_memory_gib: 8.0, record_policies: false },
        }
    }

    /// The defaults for a self-play spec: the paper's table gives self-play a larger entropy
    /// coefficient on Overcooked and Hanabi (0.05 instead of 0.01); elsewhere nothing changes.
    pub fn for_self_play(mut self, family: &str) -> Self {
        if let Some(column) = TrainingDefaults::of(family) {
            self.loss.ent_coef = column.self_play_ent_coef;
        }
        self
    }

    /// Apply every field the file sets.
    pub fn apply(&mut self, f: ConfigFile) {
        // `section.key`: the file's `key` sets that field; `?` marks a field that is itself
        // optional (set only where the file sets it).
        macro_rules! set {
            ($($section:ident . $field:ident),* $(,)?) => {
                $( if let Some(v) = f.$field { self.$section.$field = v; } )*
            };
        }
        macro_rules! set_optional {
            ($($section:ident . $field:ident),* $(,)?) => {
                $( if f.$field.is_some() { self.$section.$field = f.$field; } )*
            };
        }
        macro_rules! set_max_norm {
            ($($field:ident),* $(,)?) => {
                $( if let Some(v) = f.$field { self.clipping.$field = MaxGradNorm::at(v); } )*
            };
        }
        if let Some(v) = f.seed {
            self.seed = v;
        }
        if let Some(v) = f.updates {
            self.updates = v;
        }
        set!(
            rollout.num_envs,
            rollout.continue_episodes,
            rollout.reuse_lookahead_rollouts,
            rollout.shaped_reward_factor,
            rollout.env_options,
            optimizer.lookahead,
            optimizer.base_optimizer,
            optimizer.manipulator_optimizer,
            optimizer.critic_optimizer,
            optimizer.manipulator_lr,
            optimizer.base_lr,
            optimizer.lookahead_lr,
            optimizer.critic_lr,
            optimizer.adam_eps,
            loss.gamma,
            loss.gae_lambda,
            loss.dice_lambda,
            loss.vf_coef,
            loss.ent_coef,
            loss.partner_play,
            loss.base_advantage_shift,
            network.hidden,
            network.activation,
            network.append_legal,
            run.checkpoint_every,
            run.max_memory_gib,
            run.record_policies,
        );
        set_optional!(
            rollout.rollout_len,
            optimizer.base_adam_eps_root,
            optimizer.adam_eps_root,
            optimizer.manipulator_adam_eps,
            clipping.value_clip,
        );
        set_max_norm!(manipulator_max_grad_norm, base_max_grad_norm, critic_max_grad_norm);
    }

    /// Reject values no run can use, naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |field: &str, why: &str| {
            Err(TrainError::Config { field: field.to_string(), why: why.to_string() })
        };
        let (r, o, l, c) = (&self.rollout, &self.optimizer, &self.loss, &self.clipping);
        if r.num_envs == 0 {
            return bad("num_envs", "must be positive");
        }
        if self.updates > MAX_UPDATES {
            return bad("updates", &format!("must be at most {MAX_UPDATES}"));
        }
        if r.rollout_len == Some(0) {
            return bad("rollout_len", "must be positive");
        }
        if self.run.checkpoint_every == 0 {
            return bad("checkpoint_every", "must be positive");
        }
        let rates = [
            ("manipulator_lr", Some(o.manipulator_lr)),
            ("base_lr", Some(o.base_lr)),
            ("lookahead_lr", Some(o.lookahead_lr)),
            ("critic_lr", Some(o.critic_lr)),
            ("vf_coef", Some(l.vf_coef)),
            ("ent_coef", Some(l.ent_coef)),
            ("max_memory_gib", Some(self.run.max_memory_gib)),
            ("manipulator_max_grad_norm", c.manipulator_max_grad_norm.spelled()),
            ("adam_eps", Some(o.adam_eps)),
            ("base_adam_eps_root", o.base_adam_eps_root),
            ("adam_eps_root", o.adam_eps_root),
            ("manipulator_adam_eps", o.manipulator_adam_eps),
            ("base_max_grad_norm", c.base_max_grad_norm.spelled()),
            ("critic_max_grad_norm", c.critic_max_grad_norm.spelled()),
            ("value_clip", c.value_clip),
        ];
        let set = rates.into_iter().filter_map(|(name, v)| v.map(|v| (name, v)));
        for (name, v) in set {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, "must be a finite non-negative number");
            }
        }
        for (name, v) in
            [("gamma", l.gamma), ("gae_lambda", l.gae_lambda), ("dice_lambda", l.dice_lambda)]
        {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, "must lie in [0, 1]");
            }
        }
        if self.network.hidden.contains(&0) {
            return bad("hidden", "widths must be positive");
        }
        if !l.partner_play.is_finite() {
            return bad("partner_play", "must be finite");
        }
        Ok(())
    }
}

impl From<ConfigRecord> for Config {
    fn from(r: ConfigRecord) -> Self {
        Config {
            seed: r.seed,
            updates: r.updates,
            rollout: RolloutConfig {
                num_envs: r.num_envs,
                rollout_len: r.rollout_len,
                continue_episodes: r.continue_episodes,
                reuse_lookahead_rollouts: r.reuse_lookahead_rollouts,
                shaped_reward_factor: r.shaped_reward_factor,
                env_options: r.env_options,
            },
            optimizer: OptimizerConfig {
                lookahead: r.lookahead,
                base_optimizer: r.base_optimizer,
                manipulator_optimizer: r.manipulator_optimizer,
                critic_optimizer: r.critic_optimizer,
                manipulator_lr: r.manipulator_lr,
                base_lr: r.base_lr,
                lookahead_lr: r.lookahead_lr,
                critic_lr: r.critic_lr,
                adam_eps: r.adam_eps,
                base_adam_eps_root: r.base_adam_eps_root,
                adam_eps_root: r.adam_eps_root,
                manipulator_adam_eps: r.manipulator_adam_eps,
            },
            loss: LossConfig {
                gamma: r.gamma,
                gae_lambda: r.gae_lambda,
                dice_lambda: r.dice_lambda,
                vf_coef: r.vf_coef,
                ent_coef: r.ent_coef,
                partner_play: r.partner_play,
                base_advantage_shift: r.base_advantage_shift,
            },
            clipping: ClippingConfig {
                manipulator_max_grad_norm: MaxGradNorm::at(r.manipulator_max_grad_norm),
                base_max_grad_norm: MaxGradNorm(r.base_max_grad_norm),
                critic_max_grad_norm: MaxGradNorm(r.critic_max_grad_norm),
                value_clip: r.value_clip,
            },
            network: NetworkConfig {
                hidden: r.hidden,
                activation: r.activation,
                append_legal: r.append_legal,
            },
            run: RunConfig {
                checkpoint_every: r.checkpoint_every,
                max_memory_gib: r.max_memory_gib,
                record_policies: r.record_policies,
            },
        }
    }
}

impl From<Config> for ConfigRecord {
    fn from(c: Config) -> Self {
        let Config { seed, updates, rollout, optimizer, loss, clipping, network, run } = c;
        ConfigRecord {
            seed,
            updates,
            num_envs: rollout.num_envs,
            rollout_len: rollout.rollout_len,
            lookahead: optimizer.lookahead,
            base_optimizer: optimizer.base_optimizer,
            manipulator_optimizer: optimizer.manipulator_optimizer,
            critic_optimizer: optimizer.critic_optimizer,
            adam_eps: optimizer.adam_eps,
            manipulator_lr: optimizer.manipulator_lr,
            base_lr: optimizer.base_lr,
            lookahead_lr: optimizer.lookahead_lr,
            critic_lr: optimizer.critic_lr,
            gamma: loss.gamma,
            gae_lambda: loss.gae_lambda,
            dice_lambda: loss.dice_lambda,
            vf_coef: loss.vf_coef,
            ent_coef: loss.ent_coef,
            // The record's manipulator norm is always written: unset reads as no clipping.
            manipulator_max_grad_norm: clipping.manipulator_max_grad_norm.spelled().unwrap_or(0.0),
            partner_play: loss.partner_play,
            base_advantage_shift: loss.base_advantage_shift,
            reuse_lookahead_rollouts: rollout.reuse_lookahead_rollouts,
            append_legal: network.append_legal,
            shaped_reward_factor: rollout.shaped_reward_factor,
            checkpoint_every: run.checkpoint_every,
            hidden: network.hidden,
            activation: network.activation,
            max_memory_gib: run.max_memory_gib,
            env_options: rollout.env_options,
            continue_episodes: rollout.continue_episodes,
            base_adam_eps_root: optimizer.base_adam_eps_root,
            adam_eps_root: optimizer.adam_eps_root,
            manipulator_adam_eps: optimizer.manipulator_adam_eps,
            base_max_grad_norm: clipping.base_max_grad_norm.spelled(),
            critic_max_grad_norm: clipping.critic_max_grad_norm.spelled(),
            value_clip: clipping.value_clip,
            record_policies: run.record_policies,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_papers_table() {
        let c = Config::defaults("matrix", 0.0);
        assert_eq!(
            (c.optimizer.base_optimizer, c.rollout.num_envs, c.optimizer.lookahead),
            (Optimizer::Sgd, 128, 1)
        );
        assert_eq!(
            (c.optimizer.manipulator_optimizer, c.optimizer.critic_optimizer),
            (Optimizer::Adam, Optimizer::Adam)
        );
        let o = &c.optimizer;
        assert_eq!((o.manipulator_lr, o.base_lr, o.lookahead_lr), (1e-2, 1e-2, 1e-1));
        assert_eq!(
            (c.network.hidden.as_slice(), c.network.activation),
            (&[64, 64][..], Activation::Tanh)
        );
        let l = &c.loss;
        assert_eq!((l.gamma, l.gae_lambda, l.dice_lambda, l.ent_coef), (0.95, 0.95, 0.95, 0.0));
        assert_eq!(
            (c.clipping.manipulator_max_grad_norm.limit(), l.partner_play),
            (Some(0.5), 0.0)
        );
        assert_eq!(c.clipping.base_max_grad_norm.limit(), None);
        let h = Config::defaults("hanabi", 0.0);
        assert!(h.network.append_legal && h.optimizer.base_optimizer == Optimizer::Adam);
        assert_eq!(h.optimizer.lookahead_lr, 5e-3);
        assert_eq!(h.network.hidden, vec![512, 512]);
        assert_eq!(h.loss.ent_coef, 0.01);
        assert_eq!(h.for_self_play("hanabi").loss.ent_coef, 0.05);
        let o = Config::defaults("overcooked", 0.0).for_self_play("overcooked");
        assert_eq!(o.loss.ent_coef, 0.05);
        let s = Config::defaults("storm", 0.0).for_self_play("storm");
        assert_eq!(s.loss.ent_coef, 0.01);
    }

    #[test]
    fn every_reference_preset_parses_and_validates() {
        for (family, _) in REFERENCE_PRESETS {
            let preset = ConfigFile::reference_preset(family).unwrap().unwrap();
            let mut c = Config::defaults(family, 0.0);
            c.apply(preset);
            c.validate().unwrap();
        }
        let storm = ConfigFile::reference_preset("storm").unwrap().unwrap();
        assert_eq!((storm.num_envs, storm.rollout_len), (Some(256), Some(80)));
        assert_eq!(storm.reuse_lookahead_rollouts, Some(true));
        assert!(ConfigFile::reference_preset("repeated").is_none());
    }

    #[test]
    fn files_override_and_unknown_keys_are_rejected() {
        let f: ConfigFile = ron_options().from_str("(lookahead: 8, base_lr: 0.5)").unwrap();
        let mut c = Config::defaults("matrix", 0.0);
        c.apply(f);
        let o = &c.optimizer;
        assert_eq!((o.lookahead, o.base_lr, o.manipulator_lr), (8, 0.5, 1e-2));
        let f: ConfigFile = ron_options().from_str("(hidden: [16], activation: Relu)").unwrap();
        c.apply(f);
        assert_eq!(
            (c.network.hidden.as_slice(), c.network.activation),
            (&[16][..], Activation::Relu)
        );
        let inline = ConfigFile::read(Path::new("(num_envs: 16, lookahead: 2)")).unwrap();
        assert_eq!((inline.num_envs, inline.lookahead), (Some(16), Some(2)));
        let bad = ConfigFile::read(Path::new("(num_env: 16)")).unwrap_err().to_string();
        assert!(bad.contains("--config") && bad.contains("num_env"), "{bad}");
        let err = ron_options().from_str::<ConfigFile>("(lookahed: 8)").unwrap_err().to_string();
        assert!(err.contains("lookahed"), "{err}");
        c.loss.gamma = 2.0;
        assert!(c.validate().unwrap_err().to_string().contains("gamma"));
    }

    /// The record is the flat form config files write, key for key, and reads back to the
    /// same config: a max norm spelled 0 stays 0 and an unset one stays unset, though both
    /// mean no clipping.
    #[test]
    fn the_record_is_flat_and_keeps_each_norm_as_spelled() {
        let mut c = Config::defaults("storm", 0.0);
        c.apply(ron_options().from_str("(base_max_grad_norm: 0, value_clip: 0.5)").unwrap());
        let text = ron::ser::to_string_pretty(&c, ron::ser::PrettyConfig::default()).unwrap();
        assert!(text.starts_with("(\n    seed: 0,\n    updates: "), "{text}");
        assert!(text.contains("    manipulator_max_grad_norm: 0.5,\n"), "{text}");
        assert!(text.contains("    base_max_grad_norm: Some(0.0),\n"), "{text}");
        assert!(!text.contains("critic_max_grad_norm") && !text.contains("rollout:"), "{text}");
        let back: Config = ron::from_str(&text).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.clipping.base_max_grad_norm.limit(), None);
        assert_eq!(back.clipping.critic_max_grad_norm, MaxGradNorm::UNSET);
        let json = serde_json::to_string(&c).unwrap();
        assert!(json.starts_with(r#"{"seed":0,"updates":"#), "{json}");
        assert_eq!(serde_json::from_str::<Config>(&json).unwrap(), c);
    }
}
