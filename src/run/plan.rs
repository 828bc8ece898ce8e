//! Planning a run: spec file, `--set` params, env name, config file and command-line
//! overrides become one typed [`Plan`] (schedule, resolved config, run dir, fixed agents),
//! with the spec compiled once and every check that needs no training done before anything
//! is allocated or written: degenerate configs and the memory guard (the trainer's model,
//! [`Footprint`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::driver::{Flow, Progress, ProgressBar, RunOptions};
use super::{Dir, FixedLoad, RunError};
use crate::compile::{compile_source, LangError, Schedule, SeriesKey};
use crate::env::{self, EnvError, EnvSpec, NUM_AGENTS};
use crate::train::memory::{self, Footprint, MemoryError};
use crate::train::{Config, ConfigFile};

/// What the user asked for (`rpgc train`'s arguments, typed).
#[derive(Clone, Debug, Default)]
pub struct PlanRequest {
    /// The spec file.
    pub spec: PathBuf,
    /// `--set NAME=VALUE` params of the spec.
    pub sets: Vec<(String, f64)>,
    /// Env name, e.g. `matrix:demo`.
    pub env: String,
    /// RON config file overriding the family's defaults.
    pub config: Option<PathBuf>,
    /// `--lookahead`.
    pub lookahead: Option<usize>,
    /// `--updates`.
    pub updates: Option<usize>,
    /// `--seed`.
    pub seed: Option<u64>,
    /// Run dir (default `runs/<spec>-<env>-<seed>`; for a fresh run, when that holds
    /// something, a fresh `runs/<spec>-<env>-<seed>-<UTC stamp>`).
    pub out: Option<PathBuf>,
    /// Fixed agents and the trained agents they are loaded from.
    pub loads: Vec<FixedLoad>,
    /// Continue the run in `out`.
    pub resume: bool,
    /// `--cfg KEY=VALUE` config keys (the value in RON), over the config file's.
    pub cfgs: Vec<(String, String)>,
    /// A fresh run into an `out` that holds something moves that aside instead of refusing.
    pub force: bool,
}

/// A run ready to start.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The compiled spec (its `eps` as [`Plan::eps`] says).
    pub schedule: Schedule,
    /// The resolved config (the run dir's own on `--resume`).
    pub config: Config,
    /// Env name.
    pub env: String,
    /// The env's registry entry.
    pub env_spec: EnvSpec,
    /// Run dir, spec text, fixed agents, resume and force flags for [`super::run`]; a
    /// caller may add the command line to record.
    pub run: RunOptions,
    /// The partner-play weight `eps` and where it came from, for a spec that declares it.
    pub eps: Option<EpsChoice>,
}

/// What a finished run reports, read from its summary.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Updates done.
    pub updates: usize,
    /// Both seats' mean return per rollout group at the last update (`None`: not finite).
    pub returns: BTreeMap<SeriesKey, [Option<f64>; NUM_AGENTS]>,
    /// Matrix games: every agent's policy in both seats.
    pub policies: BTreeMap<String, [Vec<f32>; NUM_AGENTS]>,
    /// The run dir.
    pub dir: PathBuf,
    /// Wall-clock seconds of the run.
    pub seconds: f64,
    /// The run was stopped by its observer before its last update ([`Plan::run_observed`]).
    pub stopped: bool,
    /// The updates the run had before this call (0 for a fresh run).
    pub updates_before: usize,
    /// Where `force` moved what the run dir held before.
    pub moved_aside: Option<PathBuf>,
}

impl From<crate::train::TrainError> for PlanError {
    fn from(e: crate::train::TrainError) -> Self {
        PlanError::Run(RunError::Train(e))
    }
}

/// Why a run cannot be planned.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum PlanError {
    /// The spec does not compile.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Lang(#[from] LangError),
    /// The env name or options are wrong.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Env(#[from] EnvError),
    /// A config or run-dir problem.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Run(#[from] RunError),
    /// A config's `partner_play`, which trains as the spec's `eps`, is a value the spec refuses.
    #[error(
        "the config's `partner_play` = {value} trains as the spec's `eps`, and the spec refuses it"
    )]
    #[diagnostic(
        code(rpgc::train::partner_play),
        help("give `partner_play` a value the spec's weights allow (a small weight, e.g. 0.1)")
    )]
    PartnerPlay {
        /// The config's value.
        value: f64,
        /// Why the spec refuses it.
        #[source]
        #[diagnostic_source]
        source: LangError,
    },
    /// A config that would run but could not learn anything.
    #[error("{0}")]
    #[diagnostic(code(rpgc::train::degenerate))]
    Degenerate(String),
    /// The run would need more memory than `max_memory_gib` allows (the trainer's model,
    /// [`Footprint`]).
    #[error(transparent)]
    #[diagnostic(transparent)]
    Memory(#[from] MemoryError),
}

/// Whether spec text declares `param NAME` (read from the syntax tree, so comments and
/// strings never match; a spec that does not parse declares nothing, and compiling it
/// reports why).
fn declares_param(src: &str, name: &str) -> bool {
    crate::spec::parse(src).is_ok_and(|spec| {
        spec.items.iter().any(
            |item| matches!(item, crate::spec::ast::TopItem::Param { name: n, .. } if n.text == name),
        )
    })
}

/// The config of a fresh run: the family's column, self-play's entropy, the file, the flags.
fn resolve_config(
    req: &PlanRequest,
    family: &str,
    shaped: f32,
    file: Option<&ConfigFile>,
    self_play: bool,
) -> Config {
    let mut config = Config::defaults(family, shaped);
    if self_play {
        config = config.for_self_play(family);
    }
    if let Some(f) = file {
        config.apply(f.clone());
    }
    if let Some(v) = req.lookahead {
        config.optimizer.lookahead = v;
    }
    if let Some(v) = req.updates {
        config.updates = v;
    }
    if let Some(v) = req.seed {
        config.seed = v;
    }
    config
}

/// The run dir's recorded config with the flags given on top: the run dir's `run.json` then
/// refuses any that change the run (only the update count may be extended).
fn resumed_config(
    out: &Path,
    req: &PlanRequest,
    file: Option<&ConfigFile>,
) -> Result<Config, RunError> {
    let mut stored = Dir::new(out).config()?;
    if let Some(file) = file {
        stored.apply(file.clone());
    }
    if let Some(v) = req.lookahead {
        stored.optimizer.lookahead = v;
    }
    if let Some(v) = req.seed {
        stored.seed = v;
    }
    if let Some(v) = req.updates {
        stored.updates = v;
    }
    Ok(stored)
}

/// `runs/<spec stem>-<env slug>-<seed>`.
fn default_out(spec: &Path, env: &str, seed: u64) -> PathBuf {
    let stem = spec.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let slug: String =
        env.chars().map(|c| if c.is_ascii_alphanumeric() || c == '_' { c } else { '-' }).collect();
    PathBuf::from("runs").join(format!("{stem}-{slug}-{seed}"))
}

/// Where the partner-play weight `eps` of a spec that declares `param eps` came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EpsSource {
    /// The spec's own `param eps` default.
    Spec,
    /// `--set eps=…` (a study group's or budget's `set` included).
    Set,
    /// A config's `partner_play` (a config file, `--config (…)`, or a study's `config`).
    Config,
    /// The recorded config of the run being resumed.
    Resumed,
}

/// The `eps` a run trains with, where it came from, and the defaults it may differ from, so
/// that `rpgc train` can say so whenever the value is not the spec's own.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpsChoice {
    /// The value trained with.
    pub value: f64,
    /// Where it came from.
    pub source: EpsSource,
    /// The spec's own default.
    pub spec_default: f64,
    /// The env family's partner-play setting (the paper's table).
    pub family_default: f64,
}

impl EpsChoice {
    /// One line for the user where the value is not simply the spec's default that the
    /// paper's setting for this env agrees with; `None` otherwise.
    pub fn note(&self, family: &str) -> Option<String> {
        let (v, spec) = (self.value, self.spec_default);
        if v == spec && self.source != EpsSource::Spec {
            return None;
        }
        let from = match self.source {
            EpsSource::Set => "from `--set eps` or a study's `set`",
            EpsSource::Config => "from the config's `partner_play`",
            EpsSource::Resumed => "from the resumed run's config",
            EpsSource::Spec if spec == self.family_default => return None,
            EpsSource::Spec => {
                return Some(format!(
                    "eps = {v} (the spec's default; the paper's partner-play for {family} is {}: \
                     set `partner_play` in a config, or --set eps=…, to use it)",
                    self.family_default
                ))
            }
        };
        Some(format!("eps = {v} ({from}; the spec says {spec})"))
    }
}

/// Plan the run `req` asks for.
pub fn plan(req: &PlanRequest) -> Result<Plan, PlanError> {
    plan_reading(req, || Ok(req.config.as_deref().map(ConfigFile::read).transpose()?))
}

/// [`plan`] with the config overrides given as a [`ConfigFile`] already parsed (from a RON
/// file, or from JSON by a caller that has no file); `req.config` is not read.
pub fn plan_with_config(req: &PlanRequest, file: Option<ConfigFile>) -> Result<Plan, PlanError> {
    plan_reading(req, || Ok(file))
}

/// The value of `param NAME` in spec text as compiled with no `--set` (its default), when
/// the spec declares it and compiles.
fn param_default(name: &str, src: &str) -> Option<f64> {
    if !declares_param(src, name) {
        return None;
    }
    compile_source("spec", src, &[]).ok().and_then(|s| s.params.get(name).copied())
}

/// [`plan`], getting the config overrides from `config` (after the env and the spec are read).
///
/// A spec's `param eps` trains as the spec writes it unless `--set eps=…` or a config's
/// `partner_play` sets it (on `--resume`, as the run dir's config recorded it); the env
/// family's partner-play setting applies only through a config.
fn plan_reading(
    req: &PlanRequest,
    config: impl FnOnce() -> Result<Option<ConfigFile>, RunError>,
) -> Result<Plan, PlanError> {
    let (family, _) = env::resolve(&req.env)?;
    let probe = env::make(&req.env, 1, 0, &Default::default())?;
    let env_spec = probe.spec().clone();
    let spec_text = crate::compile::spec_source(&req.spec)?;
    let mut file = config()?;
    for (key, value) in &req.cfgs {
        let top = ConfigFile::from_key_value(key, value)?;
        file = Some(file.unwrap_or_default().overlay(top));
    }
    let shaped = env_spec.default_shaped_reward_factor;
    let fresh = resolve_config(req, family.name(), shaped, file.as_ref(), false);
    let out = match &req.out {
        Some(out) => out.clone(),
        // The same command run again without `--out` trains a new run beside the first;
        // a resume continues the run under the plain name.
        None if req.resume => default_out(&req.spec, &req.env, fresh.seed),
        None => crate::io::fresh_dir(&default_out(&req.spec, &req.env, fresh.seed)),
    };
    let resumed = if req.resume { Some(resumed_config(&out, req, file.as_ref())?) } else { None };
    let mut sets = req.sets.clone();
    let eps = match param_default("eps", &spec_text) {
        None => None,
        Some(spec_default) => {
            let set = sets.iter().rev().find(|(k, _)| k == "eps").map(|(_, v)| *v);
            let (value, source) =
                match (set, &resumed, file.as_ref().and_then(|f| f.partner_play())) {
                    (Some(v), _, _) => (v, EpsSource::Set),
                    (None, Some(stored), _) => (stored.loss.partner_play, EpsSource::Resumed),
                    (None, None, Some(v)) => (v, EpsSource::Config),
                    (None, None, None) => (spec_default, EpsSource::Spec),
                };
            if set.is_none() && source != EpsSource::Spec {
                sets.push(("eps".into(), value));
            }
            let family_default = Config::defaults(family.name(), shaped).loss.partner_play;
            Some(EpsChoice { value, source, spec_default, family_default })
        }
    };
    let schedule = compile_source(&req.spec.display().to_string(), &spec_text, &sets).map_err(
        |e| match eps {
            Some(EpsChoice { source: EpsSource::Config, value, .. }) => {
                PlanError::PartnerPlay { value, source: e }
            }
            _ => PlanError::Lang(e),
        },
    )?;
    let mut config =
        resolve_config(req, family.name(), shaped, file.as_ref(), schedule.is_self_play());
    if let Some(eps) = eps {
        // The recorded partner-play weight is the one the run trains with.
        config.loss.partner_play = eps.value;
    }
    config.validate()?;
    if let Some(stored) = resumed {
        config = stored;
    }
    for (i, FixedLoad { agent: name, .. }) in req.loads.iter().enumerate() {
        if req.loads[..i].iter().any(|l| l.agent == *name) {
            return Err(PlanError::Degenerate(format!("--load {name}=… is given twice")));
        }
    }
    if config.optimizer.lookahead == 0 && schedule.has_manipulators() {
        return Err(PlanError::Degenerate(format!(
            "`{}` has manipulators, and with lookahead 0 their gradients are exactly 0: \
             use --lookahead 1 or more",
            schedule.algorithm
        )));
    }
    // The trainer's own model and figures, so a run refused there is refused here first,
    // before its run dir is made.
    let (_, first_obs_nnz) = memory::probe(&req.env, &config)?;
    Footprint::of(&schedule, &config, &env_spec, first_obs_nnz).check(config.run.max_memory_gib)?;
    let run = RunOptions {
        out,
        spec_text,
        loads: req.loads.clone(),
        resume: req.resume,
        force: req.force,
        progress: ProgressBar::Hidden,
        command: Vec::new(),
    };
    Ok(Plan { schedule, config, env: req.env.clone(), env_spec, run, eps })
}

impl Plan {
    /// The resolved run for people (`rpgc train --dry-run`): the algorithm and its params,
    /// the env, the run dir and every config value, as the run would record them.
    pub fn describe(&self) -> String {
        let params: Vec<String> =
            self.schedule.params.iter().map(|(k, v)| format!("{k} = {v}")).collect();
        let config = ron::ser::to_string_pretty(&self.config, ron::ser::PrettyConfig::default())
            .unwrap_or_default();
        format!(
            "algorithm: {}\nparams: {}\nenv: {}\nrun dir: {}{}\nconfig: {config}\n",
            self.schedule.algorithm,
            if params.is_empty() { "none".into() } else { params.join(", ") },
            self.env,
            self.run.out.display(),
            if self.run.resume { " (resumed)" } else { "" },
        )
    }

    /// The `run.json` record this plan's run gets (the fixed agents read from their
    /// checkpoints), so that a caller can know a run's [`super::record::RunRecord::identity`]
    /// before training it, or check a finished run is this one.
    ///
    /// # Errors
    /// A fixed agent's source cannot be read, or the env's game file cannot.
    pub fn record(&self) -> Result<super::record::RunRecord, RunError> {
        let fixed = super::driver::fixed_sources(&self.schedule, &self.env, &self.run.loads)?;
        super::record::RunRecord::new(
            &self.schedule,
            &self.run.spec_text,
            &self.env,
            &self.config,
            fixed,
        )
    }

    /// Train as planned (with a progress bar where `progress` shows one and stderr is a
    /// terminal).
    pub fn run(self, progress: ProgressBar) -> Result<Report, RunError> {
        let opts = RunOptions { progress, ..self.run.clone() };
        self.run_with(&opts, &mut |_| Flow::Continue)
    }

    /// Train as planned without a progress bar, telling `observer` after every update; it
    /// may stop the run at an update boundary ([`super::driver::run_observed`]: the
    /// checkpoint of the last update done is kept, and the report says `stopped`).
    pub fn run_observed(
        self,
        observer: &mut dyn FnMut(Progress<'_>) -> Flow,
    ) -> Result<Report, RunError> {
        let opts = self.run.clone();
        self.run_with(&opts, observer)
    }

    fn run_with(
        self,
        opts: &RunOptions,
        observer: &mut dyn FnMut(Progress<'_>) -> Flow,
    ) -> Result<Report, RunError> {
        let start = std::time::Instant::now();
        let (outcome, flow) =
            super::driver::run_observed(self.schedule, self.config, &self.env, opts, observer)?;
        let narrow = |p: Vec<f64>| p.into_iter().map(|x| x as f32).collect();
        let summary = outcome.summary;
        Ok(Report {
            algorithm: summary.algorithm,
            updates: summary.updates,
            returns: summary.returns,
            policies: (summary.policies.into_iter())
                .map(|(agent, [a, b])| (agent, [narrow(a), narrow(b)]))
                .collect(),
            dir: outcome.dir,
            seconds: start.elapsed().as_secs_f64(),
            stopped: flow == Flow::Stop,
            updates_before: outcome.updates_before,
            moved_aside: outcome.moved_aside,
        })
    }
}

/// The memory guard of `rpgc eval` on run dir `run` (whose `run.json` names the env): a
/// record that cannot be read is left for the evaluation itself to report, naming the file.
pub fn check_eval(run: &Path, num_envs: usize, limit: f32) -> Result<(), PlanError> {
    let Ok((record, _)) = Dir::new(run).record() else { return Ok(()) };
    let probe = match env::make(&record.env, 1, 0, &Default::default()) {
        Ok(probe) => probe,
        Err(e) => {
            // A game file that cannot be read here (a relative path, read from another
            // folder than the run was trained from) is said as the evaluation says it.
            Dir::new(run).check_game_file(&record.env)?;
            return Err(e.into());
        }
    };
    Ok(memory::check_evaluation(probe.spec(), num_envs, limit)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::builtin_source;

    /// `(eps trained, recorded partner_play, source)` of `ad_rpg` (spec default 0.05) on
    /// `env` with `sets` and config text `config`.
    fn eps_of(env: &str, sets: &[(&str, f64)], config: Option<&str>) -> (f64, f64, EpsSource) {
        let req = PlanRequest {
            spec: "ad_rpg".into(),
            sets: sets.iter().map(|(k, v)| (k.to_string(), *v)).collect(),
            env: env.into(),
            out: Some("unused".into()),
            ..Default::default()
        };
        let file = config.map(ron_options_file);
        let plan = plan_with_config(&req, file).unwrap();
        let eps = plan.eps.unwrap();
        assert_eq!(plan.schedule.params["eps"], eps.value);
        (eps.value, plan.config.loss.partner_play, eps.source)
    }

    fn ron_options_file(text: &str) -> ConfigFile {
        crate::train::config::ron_options().from_str(text).unwrap()
    }

    #[test]
    fn a_specs_eps_trains_as_written_unless_a_set_or_a_config_says_otherwise() {
        // The env families' partner-play settings (matrix 0, STORM 0.15) never replace it.
        for env in ["matrix:demo", "storm"] {
            assert_eq!(eps_of(env, &[], None), (0.05, 0.05, EpsSource::Spec), "{env}");
            let file = Some("(partner_play: 0.2)");
            assert_eq!(eps_of(env, &[], file), (0.2, 0.2, EpsSource::Config), "{env}");
            let set = eps_of(env, &[("eps", 0.3)], file);
            assert_eq!(set, (0.3, 0.3, EpsSource::Set), "{env}");
        }
    }

    /// A config's `partner_play` the spec refuses (1 - 2·eps < 0) is named as the config's.
    #[test]
    fn a_partner_play_the_spec_refuses_is_named_as_the_configs() {
        let req = PlanRequest {
            spec: "ad_rpg".into(),
            env: "matrix:demo".into(),
            out: Some("unused".into()),
            ..Default::default()
        };
        let err = plan_with_config(&req, Some(ron_options_file("(partner_play: 2.0)")));
        assert!(matches!(err, Err(PlanError::PartnerPlay { value, .. }) if value == 2.0));
        let set = PlanRequest { sets: vec![("eps".into(), 2.0)], ..req };
        assert!(matches!(plan_with_config(&set, None), Err(PlanError::Lang(_))));
    }

    #[test]
    fn a_note_names_every_eps_not_the_specs_own() {
        let choice =
            |value, source| EpsChoice { value, source, spec_default: 0.05, family_default: 0.15 };
        let spec = choice(0.05, EpsSource::Spec).note("storm").unwrap();
        assert!(spec.contains("the spec's default") && spec.contains("0.15"), "{spec}");
        let config = choice(0.15, EpsSource::Config).note("storm").unwrap();
        assert_eq!(config, "eps = 0.15 (from the config's `partner_play`; the spec says 0.05)");
        assert_eq!(choice(0.05, EpsSource::Set).note("storm"), None);
        let agreeing = EpsChoice { family_default: 0.05, ..choice(0.05, EpsSource::Spec) };
        assert_eq!(agreeing.note("storm"), None);
    }

    #[test]
    fn params_are_found_in_the_syntax_tree() {
        let src = "algorithm a\n// param eps = 1\nparam eps = 0.1\nbase p\np -> (p, p) : 1\n";
        assert!(declares_param(src, "eps"));
        assert!(!declares_param(&src.replace("param eps = 0.1\n", ""), "eps"));
        assert!(declares_param(builtin_source("ad_rpg").unwrap(), "eps"));
        assert!(!declares_param("not a spec", "eps"));
    }

    #[test]
    fn default_run_dirs_name_spec_env_and_seed() {
        let out = default_out(Path::new("specs/ad_rpg.rpg"), "matrix:g.ron", 3);
        assert_eq!(out, Path::new("runs/ad_rpg-matrix-g-ron-3"));
    }
}
