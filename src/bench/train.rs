//! Training workloads: updates of a shipped spec on an env with the family's defaults, what
//! `rpgc bench train` times and `benches/train.rs` runs under criterion.

use std::path::PathBuf;
use std::time::Instant;

use super::BenchError;
use crate::autodiff::flops;
use crate::compile::{builtin_source, compile_source, read_source, shipped_names};
use crate::train::{Config, ConfigFile, PhaseTimes, Trainer};

/// One training workload.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainWorkload {
    /// A shipped spec by name (`sp`, `ad_rpg`, `comedi`, ...) or the path of a spec file.
    pub algorithm: String,
    /// `--set` params of the spec.
    pub sets: Vec<(String, f64)>,
    /// Env name.
    pub env: String,
    /// Lookahead steps.
    pub lookahead: usize,
    /// The reference implementation's settings of the env's family over the family
    /// defaults, before `config` (the reference's work per update: its rollout length,
    /// continuing episodes, and the base step on the lookahead's rollouts).
    pub reference: bool,
    /// A `train` config file applied over the family defaults (sizes, optimizers, ...).
    pub config: Option<PathBuf>,
}

/// What timed updates of a workload measured (all per update, averaged over the timed ones).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrainReport {
    /// Wall seconds per update.
    pub seconds: f64,
    /// CPU seconds per update (all threads), where the OS says.
    pub cpu_seconds: Option<f64>,
    /// The system part of `cpu_seconds` (see [`super::cpu_split`]).
    pub system_seconds: Option<f64>,
    /// Wall seconds per update in each phase.
    pub phases: PhaseTimes,
    /// Matrix-product FLOPs per update ([`flops`]' count).
    pub flops: f64,
    /// The process's peak resident memory in bytes, where the OS says (Linux).
    pub peak_rss: Option<u64>,
}

impl TrainWorkload {
    /// AD-RPG (n = 2, lookahead 1) on `env`: the figures of docs/performance.md.
    pub fn ad_rpg(env: &str) -> Self {
        TrainWorkload {
            algorithm: "ad_rpg".into(),
            sets: Vec::new(),
            env: env.into(),
            lookahead: 1,
            reference: false,
            config: None,
        }
    }

    /// A fresh trainer of the workload (family defaults, self-play's entropy where it applies,
    /// the config file's fields over them, no checkpoints).
    pub fn trainer(&self) -> Result<Trainer, BenchError> {
        let path = std::path::Path::new(&self.algorithm);
        let src = match builtin_source(&self.algorithm) {
            Some(src) => src.to_string(),
            // A name that is no shipped spec is a spec file, when there is one.
            None if path.exists() => read_source(path)?,
            None => {
                return Err(BenchError::UnknownSpec {
                    name: self.algorithm.clone(),
                    known: shipped_names(),
                })
            }
        };
        let schedule = compile_source(&self.algorithm, &src, &self.sets)?;
        let family = crate::env::family::split_name(&self.env).0;
        let mut config = Config::defaults(family, 0.0);
        if schedule.is_self_play() {
            config = config.for_self_play(family);
        }
        config.optimizer.lookahead = self.lookahead;
        if self.reference {
            let preset = ConfigFile::reference_preset(family).ok_or_else(|| {
                crate::train::TrainError::NoReferencePreset { family: family.to_string() }
            })??;
            config.apply(preset);
            config.optimizer.lookahead = self.lookahead;
        }
        if let Some(path) = &self.config {
            config.apply(ConfigFile::read(path)?);
        }
        config.run.checkpoint_every = usize::MAX;
        Ok(Trainer::new(schedule, config, &self.env)?)
    }

    /// Seconds per update over `updates` timed updates after `warmup` untimed ones.
    pub fn seconds_per_update(&self, updates: usize, warmup: usize) -> Result<f64, BenchError> {
        Ok(self.measure(updates, warmup)?.seconds)
    }

    /// Times, phases, FLOPs and peak memory of `updates` timed updates after `warmup`
    /// untimed ones. FLOPs are counted process-wide, so nothing else should run products
    /// meanwhile.
    pub fn measure(&self, updates: usize, warmup: usize) -> Result<TrainReport, BenchError> {
        let mut trainer = self.trainer()?;
        for _ in 0..warmup {
            trainer.update()?;
        }
        trainer.times = PhaseTimes::default();
        let (start, flops_before, cpu) = (Instant::now(), flops::total(), super::cpu_split());
        for _ in 0..updates {
            trainer.update()?;
        }
        let n = updates.max(1) as f64;
        let t = trainer.times;
        Ok(TrainReport {
            seconds: start.elapsed().as_secs_f64() / n,
            cpu_seconds: cpu.zip(super::cpu_split()).map(|(a, b)| (b.0 + b.1 - a.0 - a.1) / n),
            system_seconds: cpu.zip(super::cpu_split()).map(|(a, b)| (b.1 - a.1) / n),
            phases: PhaseTimes {
                rollouts: t.rollouts / n,
                lookahead: t.lookahead / n,
                manipulator: t.manipulator / n,
                base: t.base / n,
                critics: t.critics / n,
            },
            flops: (flops::total() - flops_before) as f64 / n,
            peak_rss: super::peak_rss_bytes(),
        })
    }
}
