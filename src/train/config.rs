//! Training configuration: the paper's per-environment defaults (appendix table "RPG
//! hyperparameters"), overridden by a RON file (`--config`) and then by individual flags.
//! The resolved config is what the run dir records.
//!
//! Every max gradient norm (`manipulator_max_grad_norm`, `base_max_grad_norm`,
//! `critic_max_grad_norm`) means no clipping when it is 0 or unset.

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

/// The resolved training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Seed of every random draw of the run.
    pub seed: u64,
    /// Number of updates.
    pub updates: usize,
    /// Parallel envs per rollout group (the paper's batch size).
    pub num_envs: usize,
    /// Vectorized steps per rollout (default: the env's episode length).
    pub rollout_len: Option<usize>,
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
    /// Adam's ε (the reference code passes 1e-5 to every Adam).
    pub adam_eps: f32,
    /// Manipulator learning rate.
    pub manipulator_lr: f32,
    /// Base learning rate (the real step).
    pub base_lr: f32,
    /// Base learning rate inside the lookahead.
    pub lookahead_lr: f32,
    /// Critic learning rate.
    pub critic_lr: f32,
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
    /// Max gradient norm of manipulator steps; 0: no clipping.
    pub manipulator_max_grad_norm: f32,
    /// Partner-play weight. Where the spec declares `param eps`, this is the `eps` the run
    /// trains with: the spec's own default unless `--set eps=…` or a config file's
    /// `partner_play` gives another ([`crate::run::EpsSource`]).
    pub partner_play: f64,
    /// Reference-code option: add 1 to bases' normalized advantages.
    pub base_advantage_shift: bool,
    /// Reference-code option: the base step reuses the first lookahead step's rollouts
    /// instead of rolling out again after the manipulator step.
    pub reuse_lookahead_rollouts: bool,
    /// Append the legal mask to the observation (the paper's Hanabi agents).
    pub append_legal: bool,
    /// Factor on the env's shaping reward.
    pub shaped_reward_factor: f32,
    /// Write a checkpoint every this many updates (and at the end).
    pub checkpoint_every: usize,
    /// Hidden layer widths of every policy and critic MLP (paper: 64x64; Hanabi 512x512).
    pub hidden: Vec<usize>,
    /// Nonlinearity of the hidden layers (`Tanh` or `Relu`).
    pub activation: Activation,
    /// Refuse to start a run whose rollouts and loss tapes are estimated to need more than
    /// this many GiB (the machine is shared; an Overcooked AD-RPG run at the paper's batch of
    /// 512 full 400-step episodes per group needs about 20 GiB).
    pub max_memory_gib: f32,
    /// Family-specific env options.
    pub env_options: BTreeMap<String, f64>,
    /// Episodes run on across updates: each rollout group's envs keep their states from one
    /// rollout to the next (the reference code's batches) instead of resetting at every
    /// rollout (the default, `false`).
    #[serde(default)]
    pub continue_episodes: bool,
    /// Adam's `eps_root` (added under the square root) of base steps and lookahead steps;
    /// unset: 1e-12. The reference code's bases use 1e-5, which shrinks steps of parameters
    /// whose gradients are small (early in training) by up to a few hundred times.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_adam_eps_root: Option<f32>,
    /// Adam's `eps_root` of manipulator and critic steps; unset: 1e-12 (the reference
    /// code: 0, optax's default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam_eps_root: Option<f32>,
    /// Adam's ε of manipulator steps; unset: `adam_eps`. A manipulator's gradient through
    /// the lookahead is often far smaller per parameter than `adam_eps` (STORM: ~1e-7
    /// against 1e-5), so its Adam step is a small fraction of its learning rate (the
    /// `relative_steps` metric); a smaller ε gives it full steps.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub manipulator_adam_eps: Option<f32>,
    /// Max gradient norm of each base's real step (never of lookahead steps); unset or 0:
    /// no clipping. The reference code clips at 0.5, over all bases' gradients together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_max_grad_norm: Option<f32>,
    /// Max gradient norm of each critic's step; unset or 0: no clipping. The reference code
    /// clips at 0.5, over all critics' gradients together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critic_max_grad_norm: Option<f32>,
    /// PPO's value clipping range ε of the critic loss; unset: 0.2 (the reference code: 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub value_clip: Option<f32>,
    /// Record every agent's action probabilities at the env's reset state after each update
    /// in the run's metrics (`policies`): on a matrix game the whole policy, so a study can
    /// tell a policy that oscillates from one that settles. Training is the same either way.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub record_policies: bool,
}

/// A config file: any subset of [`Config`]'s fields; unknown keys are errors.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConfigFile {
    seed: Option<u64>,
    updates: Option<usize>,
    num_envs: Option<usize>,
    rollout_len: Option<usize>,
    lookahead: Option<usize>,
    base_optimizer: Option<Optimizer>,
    manipulator_optimizer: Option<Optimizer>,
    critic_optimizer: Option<Optimizer>,
    adam_eps: Option<f32>,
    manipulator_lr: Option<f32>,
    base_lr: Option<f32>,
    lookahead_lr: Option<f32>,
    critic_lr: Option<f32>,
    gamma: Option<f32>,
    gae_lambda: Option<f32>,
    dice_lambda: Option<f32>,
    vf_coef: Option<f32>,
    ent_coef: Option<f32>,
    manipulator_max_grad_norm: Option<f32>,
    partner_play: Option<f64>,
    base_advantage_shift: Option<bool>,
    reuse_lookahead_rollouts: Option<bool>,
    append_legal: Option<bool>,
    shaped_reward_factor: Option<f32>,
    checkpoint_every: Option<usize>,
    hidden: Option<Vec<usize>>,
    activation: Option<Activation>,
    max_memory_gib: Option<f32>,
    env_options: Option<BTreeMap<String, f64>>,
    continue_episodes: Option<bool>,
    base_adam_eps_root: Option<f32>,
    adam_eps_root: Option<f32>,
    manipulator_adam_eps: Option<f32>,
    base_max_grad_norm: Option<f32>,
    critic_max_grad_norm: Option<f32>,
    value_clip: Option<f32>,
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
            num_envs: column.num_envs,
            rollout_len: None,
            lookahead: 1,
            base_optimizer: if column.adam_bases { Optimizer::Adam } else { Optimizer::Sgd },
            manipulator_optimizer: Optimizer::Adam,
            critic_optimizer: Optimizer::Adam,
            adam_eps: 1e-5,
            manipulator_lr: column.manipulator_lr,
            base_lr: column.base_lr,
            lookahead_lr: column.lookahead_lr,
            critic_lr: column.base_lr,
            gamma: column.discount,
            gae_lambda: column.discount,
            dice_lambda: column.discount,
            vf_coef: 0.5,
            ent_coef: column.ent_coef,
            manipulator_max_grad_norm: 0.5,
            partner_play: column.partner_play,
            base_advantage_shift: false,
            reuse_lookahead_rollouts: false,
            append_legal: column.append_legal,
            shaped_reward_factor,
            checkpoint_every: 100,
            hidden: column.hidden.to_vec(),
            activation: column.activation,
            max_memory_gib: 8.0,
            env_options: BTreeMap::new(),
            continue_episodes: false,
            base_adam_eps_root: None,
            adam_eps_root: None,
            manipulator_adam_eps: None,
            base_max_grad_norm: None,
            critic_max_grad_norm: None,
            value_clip: None,
            record_policies: false,
        }
    }

    /// The defaults for a self-play spec: the paper's table gives self-play a larger entropy
    /// coefficient on Overcooked and Hanabi (0.05 instead of 0.01); elsewhere nothing changes.
    pub fn for_self_play(mut self, family: &str) -> Self {
        if let Some(column) = TrainingDefaults::of(family) {
            self.ent_coef = column.self_play_ent_coef;
        }
        self
    }

    /// Apply every field the file sets.
    pub fn apply(&mut self, f: ConfigFile) {
        macro_rules! set {
            ($($field:ident),*) => { $( if let Some(v) = f.$field { self.$field = v; } )* };
        }
        set!(
            seed,
            updates,
            num_envs,
            lookahead,
            base_optimizer,
            manipulator_optimizer,
            critic_optimizer,
            adam_eps,
            manipulator_lr,
            base_lr,
            lookahead_lr,
            critic_lr,
            gamma,
            gae_lambda,
            dice_lambda,
            vf_coef,
            ent_coef,
            manipulator_max_grad_norm,
            partner_play,
            base_advantage_shift,
            reuse_lookahead_rollouts,
            append_legal,
            shaped_reward_factor,
            checkpoint_every,
            hidden,
            activation,
            max_memory_gib,
            env_options,
            continue_episodes,
            record_policies
        );
        macro_rules! set_optional {
            ($($field:ident),*) => { $( if f.$field.is_some() { self.$field = f.$field; } )* };
        }
        set_optional!(
            rollout_len,
            base_adam_eps_root,
            adam_eps_root,
            manipulator_adam_eps,
            base_max_grad_norm,
            critic_max_grad_norm,
            value_clip
        );
    }

    /// Reject values no run can use, naming the field.
    pub fn validate(&self) -> Result<(), TrainError> {
        let bad = |field: &str, why: &str| Err(TrainError::Config(format!("`{field}` {why}")));
        if self.num_envs == 0 {
            return bad("num_envs", "must be positive");
        }
        if self.updates > MAX_UPDATES {
            return bad("updates", &format!("must be at most {MAX_UPDATES}"));
        }
        if self.rollout_len == Some(0) {
            return bad("rollout_len", "must be positive");
        }
        if self.checkpoint_every == 0 {
            return bad("checkpoint_every", "must be positive");
        }
        let rates = [
            ("manipulator_lr", self.manipulator_lr),
            ("base_lr", self.base_lr),
            ("lookahead_lr", self.lookahead_lr),
            ("critic_lr", self.critic_lr),
            ("vf_coef", self.vf_coef),
            ("ent_coef", self.ent_coef),
            ("max_memory_gib", self.max_memory_gib),
            ("manipulator_max_grad_norm", self.manipulator_max_grad_norm),
            ("adam_eps", self.adam_eps),
        ];
        let optional = [
            ("base_adam_eps_root", self.base_adam_eps_root),
            ("adam_eps_root", self.adam_eps_root),
            ("manipulator_adam_eps", self.manipulator_adam_eps),
            ("base_max_grad_norm", self.base_max_grad_norm),
            ("critic_max_grad_norm", self.critic_max_grad_norm),
            ("value_clip", self.value_clip),
        ];
        let set = optional.into_iter().filter_map(|(name, v)| v.map(|v| (name, v)));
        for (name, v) in rates.into_iter().chain(set) {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, "must be a finite non-negative number");
            }
        }
        for (name, v) in [
            ("gamma", self.gamma),
            ("gae_lambda", self.gae_lambda),
            ("dice_lambda", self.dice_lambda),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, "must lie in [0, 1]");
            }
        }
        if self.hidden.contains(&0) {
            return bad("hidden", "widths must be positive");
        }
        if !self.partner_play.is_finite() {
            return bad("partner_play", "must be finite");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_papers_table() {
        let c = Config::defaults("matrix", 0.0);
        assert_eq!((c.base_optimizer, c.num_envs, c.lookahead), (Optimizer::Sgd, 128, 1));
        assert_eq!(
            (c.manipulator_optimizer, c.critic_optimizer),
            (Optimizer::Adam, Optimizer::Adam)
        );
        assert_eq!((c.manipulator_lr, c.base_lr, c.lookahead_lr), (1e-2, 1e-2, 1e-1));
        assert_eq!((c.hidden.as_slice(), c.activation), (&[64, 64][..], Activation::Tanh));
        assert_eq!((c.gamma, c.gae_lambda, c.dice_lambda, c.ent_coef), (0.95, 0.95, 0.95, 0.0));
        assert_eq!((c.manipulator_max_grad_norm, c.partner_play), (0.5, 0.0));
        let h = Config::defaults("hanabi", 0.0);
        assert!(h.append_legal && h.base_optimizer == Optimizer::Adam && h.lookahead_lr == 5e-3);
        assert_eq!(h.hidden, vec![512, 512]);
        assert_eq!(h.ent_coef, 0.01);
        assert_eq!(h.for_self_play("hanabi").ent_coef, 0.05);
        let o = Config::defaults("overcooked", 0.0).for_self_play("overcooked");
        assert_eq!(o.ent_coef, 0.05);
        let s = Config::defaults("storm", 0.0).for_self_play("storm");
        assert_eq!(s.ent_coef, 0.01);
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
        assert_eq!((c.lookahead, c.base_lr, c.manipulator_lr), (8, 0.5, 1e-2));
        let f: ConfigFile = ron_options().from_str("(hidden: [16], activation: Relu)").unwrap();
        c.apply(f);
        assert_eq!((c.hidden.as_slice(), c.activation), (&[16][..], Activation::Relu));
        let inline = ConfigFile::read(Path::new("(num_envs: 16, lookahead: 2)")).unwrap();
        assert_eq!((inline.num_envs, inline.lookahead), (Some(16), Some(2)));
        let bad = ConfigFile::read(Path::new("(num_env: 16)")).unwrap_err().to_string();
        assert!(bad.contains("--config") && bad.contains("num_env"), "{bad}");
        let err = ron_options().from_str::<ConfigFile>("(lookahed: 8)").unwrap_err().to_string();
        assert!(err.contains("lookahed"), "{err}");
        c.gamma = 2.0;
        assert!(c.validate().unwrap_err().to_string().contains("gamma"));
    }
}
