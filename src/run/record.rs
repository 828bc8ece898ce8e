//! `run.json`: what a run is, recorded when it starts, so that a resume can check it
//! continues the same run and a study can check a finished run is the run its file asks for.
//! It holds the resolved spec parameters, the env and its options (with the content hash of a
//! game file), the seed, the whole config, hashes of the spec text and of the compiled
//! schedule, the training-semantics version, and for each fixed agent the run dir and
//! checkpoint hash it was loaded from.
//!
//! A run is known by its content: [`RunRecord::identity`] hashes everything that decides what
//! the run computes (spec text and resolved params, the env with its game file's content, the
//! config but for the [`RESUMABLE_KEYS`], the seed, each fixed agent's checkpoint hash and
//! [`TRAINING_SEMANTICS`]) and nothing that does not (paths, the rpgc version, the compiled
//! schedule's serialization). Every checkpoint names that identity, so an edited record is
//! caught too.
//!
//! It also says where and when the run was made, for people: the command line, the git
//! commit rpgc was built from (where the build knew it), when the run started and ended, and
//! each resume. None of that is part of the identity, and each is optional on read, so the
//! records of older runs read and keep their identity.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::checkpoint::sha256;
use super::{Dir, RunError};
use crate::compile::Schedule;
use crate::io::write_atomic;
use crate::train::config::Config;

/// The training-semantics version: raised whenever a change alters what a seeded run
/// computes (a behaviour golden re-blessed), so runs trained before it are known as other
/// runs. Changes that keep every golden bit for bit keep it, and the runs trained before them
/// stay valid.
pub const TRAINING_SEMANTICS: u32 = 1;

/// Config keys a resume may change: they decide how long a run goes and what it may use,
/// never what an update computes.
pub const RESUMABLE_KEYS: [&str; 3] = ["updates", "checkpoint_every", "max_memory_gib"];

/// Where a fixed agent came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedSource {
    /// The agent of this run.
    pub agent: String,
    /// The `--load` value as given (`RUN_DIR` or `RUN_DIR:AGENT`).
    pub load: String,
    /// The agent's name in that run.
    pub from_agent: String,
    /// The content hash of the checkpoint it was read from.
    pub checkpoint_sha256: String,
    /// That checkpoint's update counter.
    pub checkpoint_update: usize,
}

/// One resume of a run: what continued it, when, from which update.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Resume {
    /// The command line that resumed the run (empty when a library caller gave none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
    /// When the resume started ([`crate::io::utc_rfc3339`]).
    pub started: String,
    /// The checkpoint's update it continued from.
    pub from_update: usize,
}

/// What `run.json` says.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// The rpgc version that started the run.
    pub rpgc_version: String,
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Env registry name.
    pub env: String,
    /// The seed.
    pub seed: u64,
    /// Every spec parameter's value, after `--set`.
    pub params: BTreeMap<String, f64>,
    /// The env's options.
    pub env_options: BTreeMap<String, f64>,
    /// SHA-256 of the spec's text.
    pub spec_sha256: String,
    /// SHA-256 of the compiled schedule (as JSON).
    pub schedule_sha256: String,
    /// The resolved config.
    pub config: Config,
    /// Fixed agents and their sources.
    pub fixed: Vec<FixedSource>,
    /// [`TRAINING_SEMANTICS`] of the binary that started the run (0: before it was recorded).
    #[serde(default)]
    pub semantics: u32,
    /// SHA-256 of the game file of a file-backed env (`matrix:FILE.ron`), absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_file_sha256: Option<String>,
    /// SHA-256 of that game's parsed content ([`crate::env::game_file_content`]), so a game
    /// file edited only in comments or layout is known as the same game. Outside the
    /// identity, which keeps hashing the file's bytes; absent for other envs and in records
    /// written before it was kept (those runs are compared by the file's bytes alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_game_sha256: Option<String>,
    /// The git commit the binary that started the run was built from, where the build knew
    /// it (`RPGC_GIT_COMMIT` set at build time).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub git_commit: Option<String>,
    /// The command line that started the run (absent when a library caller gave none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<Vec<String>>,
    /// When the run started ([`crate::io::utc_rfc3339`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub started: Option<String>,
    /// When training last reached the run's final update; absent while it trains.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
    /// Every resume, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub resumes: Vec<Resume>,
}

/// What [`RunRecord::identity`] hashes: the record without what cannot change a result.
#[derive(Serialize)]
struct IdentityView<'a> {
    semantics: u32,
    spec_sha256: &'a str,
    params: &'a BTreeMap<String, f64>,
    /// The env's name, or for a file-backed env the content hash of its file.
    env: &'a str,
    env_options: &'a BTreeMap<String, f64>,
    config: Config,
    /// `(agent, agent of the source run, checkpoint hash)`; the path it came from is not part
    /// of the run.
    fixed: Vec<(&'a str, &'a str, &'a str)>,
}

/// The content hash of the game file behind env `name`, when the env reads one.
///
/// # Errors
/// The file cannot be read.
pub fn env_file_sha256(name: &str) -> Result<Option<String>, RunError> {
    let Some(path) = crate::env::game_file(name) else { return Ok(None) };
    let bytes = crate::io::read_capped(path, crate::io::MAX_INPUT_BYTES)
        .map_err(|e| RunError::file(path, crate::train::config::input_reason(&e)))?;
    Ok(Some(sha256(&bytes)))
}

/// The content hash of the game behind env `name` as parsed, when the env reads a game file.
///
/// # Errors
/// The file cannot be read or is not a game.
pub fn env_game_sha256(name: &str) -> Result<Option<String>, RunError> {
    let Some(path) = crate::env::game_file(name) else { return Ok(None) };
    let content = crate::env::game_file_content(name)
        .map_err(|e| RunError::file(path, format!("is not a game: {e}")))?;
    Ok(content.map(|bytes| sha256(&bytes)))
}

impl Dir {
    /// The record and its [`RunRecord::identity`].
    ///
    /// # Errors
    /// A missing or malformed record, naming it.
    pub fn record(&self) -> Result<(RunRecord, String), RunError> {
        RunRecord::read(self)
    }

    /// A run on a game file is played on the game it was trained on: the file `env` names
    /// must still have the content `run.json` recorded.
    ///
    /// # Errors
    /// The record cannot be read, or the game file cannot, or its content changed.
    pub fn check_game_file(&self, env: &str) -> Result<(), RunError> {
        let run = self;
        let Some(file) = crate::env::game_file(env) else { return Ok(()) };
        let (record, _) = run.record()?;
        let Some(recorded) = record.env_file_sha256 else { return Ok(()) };
        // A relative game path was relative to the folder the run was trained from; read from
        // another folder it names another file (or none), which is no change of the game.
        let elsewhere = if file.is_relative() {
            format!(
                "; `{env}` names it relative to the folder {} was trained from: run this command \
                 there",
                run.root().display()
            )
        } else {
            String::new()
        };
        let now = match env_file_sha256(env) {
            Ok(now) => now,
            Err(RunError::File { path, reason }) => {
                return Err(RunError::File { path, reason: format!("{reason}{elsewhere}") })
            }
            Err(e) => return Err(e),
        };
        // A file edited only in comments or layout is still the game the run was trained on.
        let same_game = || {
            record.env_game_sha256.is_some()
                && env_game_sha256(env).ok().flatten() == record.env_game_sha256
        };
        if now.as_deref() != Some(recorded.as_str()) && !same_game() {
            let why = if file.is_relative() {
                format!("is not the game {} was trained on{elsewhere}", run.root().display())
            } else {
                format!(
                    "is not the game {} was trained on (its content changed since; run.json \
                     records SHA-256 {recorded})",
                    run.root().display()
                )
            };
            return Err(RunError::file(file, why));
        }
        Ok(())
    }
}

impl RunRecord {
    /// The record of a run of `schedule` (compiled from `spec_text`) on `env` with `config`;
    /// a file-backed env's game file is read for its content hash.
    ///
    /// # Errors
    /// The env's game file cannot be read.
    pub fn new(
        schedule: &Schedule,
        spec_text: &str,
        env: &str,
        config: &Config,
        fixed: Vec<FixedSource>,
    ) -> Result<Self, RunError> {
        let env_file_sha256 = env_file_sha256(env)?;
        let env_game_sha256 = env_game_sha256(env)?;
        let schedule_json = serde_json::to_vec(schedule).unwrap_or_default();
        Ok(RunRecord {
            rpgc_version: env!("CARGO_PKG_VERSION").to_string(),
            algorithm: schedule.algorithm.clone(),
            env: env.to_string(),
            seed: config.seed,
            params: schedule.params.clone(),
            env_options: config.rollout.env_options.clone(),
            spec_sha256: sha256(spec_text.as_bytes()),
            schedule_sha256: sha256(&schedule_json),
            config: config.clone(),
            fixed,
            semantics: TRAINING_SEMANTICS,
            env_file_sha256,
            env_game_sha256,
            git_commit: option_env!("RPGC_GIT_COMMIT").map(str::to_string),
            command: None,
            started: None,
            ended: None,
            resumes: Vec::new(),
        })
    }

    /// The run's identity (see the module's documentation): equal for two records exactly
    /// when they describe the same computation, whatever paths or binary version they name.
    /// The [`RESUMABLE_KEYS`] are cleared, so a run resumed with more updates is the
    /// uninterrupted run.
    pub fn identity(&self) -> String {
        let mut config = self.config.clone();
        (config.updates, config.run.checkpoint_every, config.run.max_memory_gib) = (0, 0, 0.0);
        let view = IdentityView {
            semantics: self.semantics,
            spec_sha256: &self.spec_sha256,
            params: &self.params,
            env: self.env_file_sha256.as_deref().unwrap_or(&self.env),
            env_options: &self.env_options,
            config,
            fixed: self
                .fixed
                .iter()
                .map(|f| (f.agent.as_str(), f.from_agent.as_str(), f.checkpoint_sha256.as_str()))
                .collect(),
        };
        sha256(&serde_json::to_vec(&view).unwrap_or_default())
    }

    /// Write the record of run dir `dir`; returns its [`RunRecord::identity`].
    pub fn write(&self, dir: &Dir) -> Result<String, RunError> {
        let mut bytes = serde_json::to_vec_pretty(self).unwrap_or_default();
        bytes.push(b'\n');
        write_atomic(&dir.record_path(), &bytes)?;
        Ok(self.identity())
    }

    /// Read the record of run dir `dir` and its [`RunRecord::identity`].
    pub fn read(dir: &Dir) -> Result<(Self, String), RunError> {
        let path = dir.record_path();
        let bytes = super::dir::read_run_file_or(
            &path,
            crate::io::MAX_INPUT_BYTES,
            " (is this a run dir of this rpgc?)",
        )?;
        let record: RunRecord =
            serde_json::from_slice(&bytes).map_err(|e| RunError::file(&path, e.to_string()))?;
        let id = record.identity();
        Ok((record, id))
    }

    /// What differs between this (the run dir's) record and `given` (the command's), one
    /// line per part of the [`RunRecord::identity`]: empty exactly when both identities are
    /// equal. Fixed agents are compared by the checkpoint they were read from, never by path.
    pub fn differences(&self, given: &RunRecord) -> Vec<String> {
        let mut out = Vec::new();
        let mut field = |name: &str, ours: String, theirs: String| {
            if ours != theirs {
                out.push(format!("{name}: the run dir has {ours}, this command {theirs}"));
            }
        };
        field("algorithm", self.algorithm.clone(), given.algorithm.clone());
        // A file-backed env is known by its game file's content (compared below), as the
        // identity knows it, not by the path that named it: a moved study folder, a copy of
        // the file or a resume from another folder names the same game by another path.
        let env = |r: &RunRecord| match r.env_file_sha256 {
            Some(_) => format!("`{}:` with a game file", r.env.split(':').next().unwrap_or("")),
            None => format!("`{}`", r.env),
        };
        field("env", env(self), env(given));
        field("seed", self.seed.to_string(), given.seed.to_string());
        for key in
            self.params.keys().chain(given.params.keys().filter(|k| !self.params.contains_key(*k)))
        {
            let show =
                |m: &BTreeMap<String, f64>| m.get(key).map_or("unset".into(), |v| v.to_string());
            field(&format!("param `{key}`"), show(&self.params), show(&given.params));
        }
        field("training semantics", self.semantics.to_string(), given.semantics.to_string());
        field("spec text (SHA-256)", self.spec_sha256.clone(), given.spec_sha256.clone());
        let file = |r: &RunRecord| r.env_file_sha256.clone().unwrap_or_else(|| "none".into());
        field("env game file (SHA-256)", file(self), file(given));
        let mut options: Vec<&String> = self.env_options.keys().collect();
        options.extend(given.env_options.keys().filter(|k| !self.env_options.contains_key(*k)));
        for key in options {
            let show =
                |m: &BTreeMap<String, f64>| m.get(key).map_or("unset".into(), |v| v.to_string());
            field(
                &format!("env option `{key}`"),
                show(&self.env_options),
                show(&given.env_options),
            );
        }
        let source = |r: &RunRecord, agent: &str| {
            r.fixed.iter().find(|f| f.agent == agent).map_or("nothing".into(), |f| {
                format!("`{}` of checkpoint {}", f.from_agent, short(&f.checkpoint_sha256))
            })
        };
        let mut agents: Vec<&str> = self.fixed.iter().map(|f| f.agent.as_str()).collect();
        agents.extend(
            given
                .fixed
                .iter()
                .map(|f| f.agent.as_str())
                .filter(|a| !agents.contains(a))
                .collect::<Vec<_>>(),
        );
        for agent in agents {
            field(&format!("fixed agent `{agent}`"), source(self, agent), source(given, agent));
        }
        let as_map = |c: &Config| match serde_json::to_value(c) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => serde_json::Map::new(),
        };
        let (ours, theirs) = (as_map(&self.config), as_map(&given.config));
        for (key, v) in &ours {
            if RESUMABLE_KEYS.contains(&key.as_str()) {
                continue;
            }
            let other = theirs.get(key).cloned().unwrap_or(serde_json::Value::Null);
            field(&format!("config `{key}`"), v.to_string(), other.to_string());
        }
        for (key, v) in theirs.iter().filter(|(k, _)| !ours.contains_key(*k)) {
            field(&format!("config `{key}`"), "unset".into(), v.to_string());
        }
        out
    }
}

impl RunRecord {
    /// Take the recorded spec hash into `given` (the command's record) when the two spec
    /// texts differ only in comments and layout: both parse, and their canonical forms (the
    /// pretty-printer's text) are equal. The identity hashes the spec's bytes, and run dirs
    /// made so must keep theirs; this comparison by parsed content is how an edit that changes
    /// nothing a run computes is told from one that does, without re-identifying any run.
    /// `recorded_text` is the run dir's `spec.rpg`, `given_text` the spec now.
    pub(crate) fn adopt_equivalent_spec(
        &self,
        given: &mut RunRecord,
        recorded_text: &str,
        given_text: &str,
    ) {
        if self.spec_sha256 != given.spec_sha256
            && sha256(recorded_text.as_bytes()) == self.spec_sha256
            && same_spec_content(recorded_text, given_text)
        {
            given.spec_sha256.clone_from(&self.spec_sha256);
        }
    }
}

impl RunRecord {
    /// Take the recorded game file hash into `given` (the command's record) when both
    /// records know their game's parsed content and it is the same: the file was edited only
    /// in comments or layout (or spelled its table another way). Like
    /// [`RunRecord::adopt_equivalent_spec`], this keeps every run's identity while an edit
    /// that changes nothing a run computes keeps the run. A record without the parsed hash
    /// (written before it was kept) is compared by the file's bytes alone.
    pub(crate) fn adopt_equivalent_game(&self, given: &mut RunRecord) {
        if self.env_file_sha256.is_some()
            && self.env_file_sha256 != given.env_file_sha256
            && self.env_game_sha256.is_some()
            && self.env_game_sha256 == given.env_game_sha256
        {
            given.env_file_sha256.clone_from(&self.env_file_sha256);
        }
    }
}

/// Whether two spec texts are one spec: both parse and print to the same canonical text.
fn same_spec_content(a: &str, b: &str) -> bool {
    match (crate::spec::parse(a), crate::spec::parse(b)) {
        (Ok(a), Ok(b)) => crate::spec::pretty::pretty(&a) == crate::spec::pretty::pretty(&b),
        _ => false,
    }
}

/// The first 12 hex digits of a hash, for messages.
fn short(hash: &str) -> &str {
    hash.get(..12).unwrap_or(hash)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seed: u64, lr: f32) -> RunRecord {
        let src = "algorithm sp \"Self-play\"\nbase p\np -> (p, p) : 1\n";
        let schedule = crate::compile::compile_source("sp.rpg", src, &[]);
        let mut config = Config::defaults("matrix", 1.0);
        config.seed = seed;
        config.optimizer.base_lr = lr;
        match schedule {
            Ok(s) => RunRecord::new(&s, "text", "matrix:demo", &config, Vec::new()).unwrap(),
            Err(e) => panic!("{e:?}"),
        }
    }

    #[test]
    fn differences_name_each_field_and_skip_the_resumable_keys() {
        let a = record(1, 0.1);
        assert!(a.differences(&a).is_empty());
        let mut b = record(2, 0.2);
        b.config.updates += 5;
        b.config.run.checkpoint_every += 5;
        let d = a.differences(&b);
        assert_eq!(d.len(), 3, "{d:?}");
        assert!(d[0].starts_with("seed: the run dir has 1, this command 2"), "{d:?}");
        assert!(d.iter().any(|l| l.starts_with("config `base_lr`")), "{d:?}");
        assert!(d.iter().any(|l| l.starts_with("config `seed`")), "{d:?}");
    }

    #[test]
    fn where_and_when_a_run_was_made_is_outside_its_identity() {
        let a = record(1, 0.1);
        let mut b = a.clone();
        b.rpgc_version = "0.0.0".into();
        b.git_commit = Some("abc".into());
        b.command = Some(vec!["rpgc".into(), "train".into()]);
        (b.started, b.ended) = (Some("2026-01-01T00:00:00Z".into()), Some("later".into()));
        b.resumes.push(Resume { command: vec![], started: "now".into(), from_update: 3 });
        assert_eq!(a.identity(), b.identity());
        assert!(a.differences(&b).is_empty());
        // A record written without them reads with them absent.
        let mut json = serde_json::to_value(&a).unwrap();
        for key in ["git_commit", "command", "started", "ended", "resumes"] {
            json.as_object_mut().unwrap().remove(key);
        }
        let read: RunRecord = serde_json::from_value(json).unwrap();
        assert_eq!(read.identity(), a.identity());
    }
}
