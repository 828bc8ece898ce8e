//! The run directory:
//! - `run.json`: what the run is ([`RunRecord`]: resolved params, env and options, seed,
//!   config, spec and schedule hashes, where each fixed agent came from), written at the
//!   start with the command line and start time, again at each resume and at the end;
//! - `config.ron` (the resolved config) and `spec.rpg` (the spec's text), for people;
//! - `metrics.jsonl`: one record per update, appended and flushed as each update finishes
//!   (a watcher sees it grow), cut back to the checkpoint's update on resume;
//! - `checkpoints/latest.safetensors`: the whole [`super::state::TrainState`], one atomic,
//!   hashed file ([`super::checkpoint`] documents its tensor names);
//! - `summary.json`: the final returns; `curves.svg`/`curves.png`: returns per group over
//!   updates, redrawn at checkpoints (at most every [`CURVES_PERIOD`]) and at the end;
//! - `run.lock` while a process trains in it ([`super::lock`]).
//!
//! A published run ([`RunDir::publish`]) keeps `run.json`, `config.ron`, `spec.rpg`,
//! `summary.json`, a checkpoint of the final policies alone ([`checkpoint::encode_policies`])
//! and `metrics.jsonl.gz`, each update's returns, manipulator steps and recorded policies
//! (what a study report reads) gzipped: a few hundred kilobytes where the run dir had megabytes, read in place of
//! the run dir by every reader, and never resumed.
//!
//! This module owns that layout: the file names are spelled here only, and every other
//! module (eval, study, play) reads a run dir through [`RunDir`].
//!
//! Every check (`--load`, `--resume`, the out dir) runs before anything is written. A resume
//! refuses, listing what differs, unless the command describes the same run as `run.json`. A
//! fresh run into a dir that holds something is refused, unless `force` moves that aside
//! (never deleting it).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use super::checkpoint::{self, Checkpoint};
use super::config::{input_reason, ron_error, ron_options, Config};
use super::lock::RunLock;
use super::record::{FixedSource, Resume, RunRecord};
use super::trained::{pick_agent, AgentSource};
use super::trainer::{policy_table, Trainer, UpdateMetrics};
use super::TrainError;
use crate::compile::{Role, Schedule};
use crate::io::write_atomic;
use serde::Deserialize;

/// The run's record, [`RunRecord`].
pub(crate) const RECORD_FILE: &str = "run.json";
/// The resolved config, for people and for `--resume`.
const CONFIG_FILE: &str = "config.ron";
/// The spec's text.
const SPEC_FILE: &str = "spec.rpg";
/// One [`UpdateMetrics`] per line.
const METRICS_FILE: &str = "metrics.jsonl";
/// A published run's metrics: [`PublishedLine`]s, gzipped.
const PUBLISHED_METRICS_FILE: &str = "metrics.jsonl.gz";
/// The finished run's [`summary`].
const SUMMARY_FILE: &str = "summary.json";
/// The one checkpoint ([`super::checkpoint`]).
pub(crate) const CHECKPOINT_FILE: &str = "checkpoints/latest.safetensors";
/// The lock of the process training in the dir ([`super::lock`]).
pub(crate) const LOCK_FILE: &str = "run.lock";
/// The returns plot, `curves.svg` and `curves.png`.
const CURVES_STEM: &str = "curves";
/// The plot is redrawn at a checkpoint only when its last drawing is this old, so drawing
/// stays a small part of a run whose checkpoints come every few seconds.
pub const CURVES_PERIOD: std::time::Duration = std::time::Duration::from_secs(30);

/// Every path rpgc writes inside a run dir, relative to it (temp files beside them aside).
pub(crate) const WRITTEN_FILES: &[&str] = &[
    RECORD_FILE,
    CONFIG_FILE,
    SPEC_FILE,
    METRICS_FILE,
    SUMMARY_FILE,
    CHECKPOINT_FILE,
    PUBLISHED_METRICS_FILE,
    LOCK_FILE,
    "curves.svg",
    "curves.png",
];

/// A run dir on disk: where each of its files lies, and their contents as typed values.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

/// Each rollout group's returns over updates: label → `(update, [seat 0, seat 1])`.
pub type ReturnCurves = BTreeMap<String, Vec<(usize, [f64; 2])>>;

/// What `summary.json` says, its numbers as the file's decimal text reads in f64.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
pub struct Summary {
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Env registry name.
    pub env: String,
    /// Updates done.
    pub updates: usize,
    /// Both seats' mean return per rollout group at the last update (`None`: not finite,
    /// which JSON writes as `null`).
    #[serde(default)]
    pub returns: BTreeMap<String, [Option<f64>; 2]>,
    /// Matrix games: every agent's action probabilities in both seats; empty elsewhere.
    #[serde(default)]
    pub policies: BTreeMap<String, [Vec<f64>; 2]>,
}

/// The part of a `metrics.jsonl` line a published run keeps: what a study report reads
/// (returns, and the manipulators' steps for the influence figures), as the line's text.
#[derive(Deserialize, serde::Serialize)]
struct PublishedLine {
    update: usize,
    returns: Box<serde_json::value::RawValue>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    relative_steps: Option<Box<serde_json::value::RawValue>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    policies: Option<Box<serde_json::value::RawValue>>,
}

/// The part of a `metrics.jsonl` line that [`RunDir::policy_paths`] reads.
#[derive(Deserialize)]
struct PoliciesLine {
    #[serde(default)]
    policies: Vec<(String, [Vec<f64>; 2])>,
}

/// Each agent's recorded action probabilities over updates (`record_policies`): agent →
/// one `[seat 0, seat 1]` row per update, in update order.
pub type PolicyPaths = BTreeMap<String, Vec<[Vec<f64>; 2]>>;

/// The part of a `metrics.jsonl` line that [`RunDir::return_curves`] reads.
#[derive(Deserialize)]
struct ReturnsLine {
    update: usize,
    returns: Vec<(String, [Option<f64>; 2])>,
}

impl RunDir {
    /// The run dir at `root` (nothing is read yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }

    /// The dir itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `run.json`.
    pub fn record_path(&self) -> PathBuf {
        self.root.join(RECORD_FILE)
    }

    /// `config.ron`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join(CONFIG_FILE)
    }

    /// `spec.rpg`.
    pub fn spec_path(&self) -> PathBuf {
        self.root.join(SPEC_FILE)
    }

    /// `metrics.jsonl`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join(METRICS_FILE)
    }

    /// `summary.json`.
    pub fn summary_path(&self) -> PathBuf {
        self.root.join(SUMMARY_FILE)
    }

    /// The checkpoint file.
    pub fn checkpoint_path(&self) -> PathBuf {
        self.root.join(CHECKPOINT_FILE)
    }

    /// The folder the checkpoint lies in.
    pub fn checkpoints_dir(&self) -> PathBuf {
        let path = self.checkpoint_path();
        path.parent().map_or_else(|| self.root.clone(), Path::to_path_buf)
    }

    /// The returns plot in format `ext` (`svg` or `png`).
    pub fn curves_path(&self, ext: &str) -> PathBuf {
        self.root.join(format!("{CURVES_STEM}.{ext}"))
    }

    /// Refuse the run dir when a file rpgc writes in it (or `more` of them, written by a
    /// caller such as a study), or a folder on the way to one, is a symbolic link: a resumed
    /// run would write through it, out of the run dir.
    ///
    /// # Errors
    /// The first link, naming it.
    pub fn refuse_links(&self, more: &[&str]) -> Result<(), TrainError> {
        for rel in WRITTEN_FILES.iter().chain(more) {
            crate::io::refuse_links_below(&self.root, Path::new(rel))?;
        }
        Ok(())
    }

    /// The entries of the run dir that rpgc did not write: anything but the files of
    /// `WRITTEN_FILES` (and `more`, written by a caller such as a study), the checkpoints
    /// folder and the temp files rpgc makes beside them. Links count as foreign, whatever
    /// their name. A folder holding none may be removed as a whole; one holding some is the
    /// user's too.
    ///
    /// # Errors
    /// The dir (or its checkpoints folder) cannot be listed, naming it.
    pub fn foreign_entries(&self, more: &[&str]) -> Result<Vec<PathBuf>, TrainError> {
        let top: Vec<&str> = WRITTEN_FILES.iter().chain(more).copied().collect();
        let ck_dir = self.checkpoints_dir();
        let ck_name = ck_dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
        let ck_file = self.checkpoint_path();
        let ck_file = ck_file.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let mut foreign = foreign_in(&self.root, &top, Some(&ck_name))?;
        if ck_dir.symlink_metadata().is_ok_and(|m| m.is_dir()) {
            foreign.extend(foreign_in(&ck_dir, &[ck_file], None)?);
        }
        foreign.sort();
        Ok(foreign)
    }

    /// The record and its [`RunRecord::identity`].
    ///
    /// # Errors
    /// A missing or malformed `run.json`, naming it.
    pub fn record(&self) -> Result<(RunRecord, String), TrainError> {
        RunRecord::read(&self.root)
    }

    /// The resolved config.
    ///
    /// # Errors
    /// A missing or malformed `config.ron`, naming it.
    pub fn config(&self) -> Result<Config, TrainError> {
        let path = self.config_path();
        let text = crate::io::read_text(&path, crate::io::MAX_INPUT_BYTES).map_err(|e| {
            TrainError::file(&path, format!("{} (is this a run dir?)", input_reason(&e)))
        })?;
        ron_options().from_str(&text).map_err(|e| TrainError::file(&path, ron_error(&e)))
    }

    /// Every update's record, in order.
    ///
    /// # Errors
    /// A missing `metrics.jsonl` or a malformed line, naming the file and the line.
    pub fn metrics(&self) -> Result<Vec<UpdateMetrics>, TrainError> {
        self.metrics_lines()
    }

    /// Each rollout group's returns over updates. The numbers are read from the decimal text
    /// as f64, not widened from [`UpdateMetrics`]' f32s: the two differ in the last bits, and
    /// study reports built from them are compared byte for byte.
    ///
    /// # Errors
    /// As [`RunDir::metrics`].
    pub fn return_curves(&self) -> Result<ReturnCurves, TrainError> {
        let mut curves = ReturnCurves::new();
        for line in self.metrics_lines::<ReturnsLine>()? {
            for (label, r) in line.returns {
                let r = r.map(|x| x.unwrap_or(f64::NAN));
                curves.entry(label).or_default().push((line.update, r));
            }
        }
        Ok(curves)
    }

    /// Each agent's action probabilities over the updates that recorded them (a run with
    /// `record_policies`; empty for any other), read from the decimal text as f64.
    ///
    /// # Errors
    /// As [`RunDir::metrics`].
    pub fn policy_paths(&self) -> Result<PolicyPaths, TrainError> {
        let mut paths = PolicyPaths::new();
        for line in self.metrics_lines::<PoliciesLine>()? {
            for (agent, probs) in line.policies {
                paths.entry(agent).or_default().push(probs);
            }
        }
        Ok(paths)
    }

    /// The non-empty lines of `metrics.jsonl` (of a published run, `metrics.jsonl.gz`),
    /// each read as a `T`. The file is read as bytes and each line checked on its own, so a
    /// line that is not UTF-8 (garbage appended, a disk error) is named by its number like a
    /// line that is not a record.
    fn metrics_lines<T: serde::de::DeserializeOwned>(&self) -> Result<Vec<T>, TrainError> {
        let mut path = self.metrics_path();
        let published = self.root.join(PUBLISHED_METRICS_FILE);
        let bytes = if !path.exists() && published.is_file() {
            path = published;
            let file = std::fs::File::open(&path).map_err(|e| TrainError::io(&path, e))?;
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut flate2::read::GzDecoder::new(file), &mut bytes)
                .map_err(|e| TrainError::file(&path, format!("cannot read: {e}")))?;
            bytes
        } else {
            std::fs::read(&path)
                .map_err(|e| TrainError::file(&path, format!("cannot read: {e}")))?
        };
        (bytes.split(|&b| b == b'\n').enumerate())
            .filter(|(_, l)| !l.trim_ascii().is_empty())
            .map(|(n, line)| {
                let bad = |why: String| {
                    TrainError::file(&path, format!("cannot read line {}: {why}", n + 1))
                };
                let line = std::str::from_utf8(line).map_err(|e| bad(e.to_string()))?;
                serde_json::from_str(line).map_err(|e| bad(e.to_string()))
            })
            .collect()
    }

    /// The finished run's summary.
    ///
    /// # Errors
    /// A missing or malformed `summary.json`, naming it and how to write it again
    /// (a `--resume` of the finished run writes it from the checkpoint and the metrics).
    pub fn summary(&self) -> Result<Summary, TrainError> {
        let path = self.summary_path();
        let again = format!(
            "`rpgc train --resume --out {}` writes it again from the run's checkpoint",
            self.root.display()
        );
        let text = crate::io::read_text(&path, crate::io::MAX_INPUT_BYTES).map_err(|e| {
            TrainError::file(&path, format!("cannot read: {}; {again}", input_reason(&e)))
        })?;
        serde_json::from_str(&text)
            .map_err(|e| TrainError::file(&path, format!("cannot read: {e}; {again}")))
    }

    /// Write this finished run's published form into the empty or absent dir `to`: its
    /// record, config, spec and summary as they are, the final policies alone as its
    /// checkpoint, and each update's returns and manipulator steps as `metrics.jsonl.gz`.
    /// Each file is written atomically.
    ///
    /// # Errors
    /// A file of the run cannot be read (a run without its summary is not finished), or one
    /// of `to` cannot be written.
    pub fn publish(&self, to: &RunDir) -> Result<(), TrainError> {
        self.summary()?;
        for name in [RECORD_FILE, CONFIG_FILE, SPEC_FILE, SUMMARY_FILE] {
            let from = self.root.join(name);
            let bytes = std::fs::read(&from).map_err(|e| TrainError::io(&from, e))?;
            write_atomic(&to.root.join(name), &bytes)?;
        }
        let mut jsonl = Vec::new();
        for line in self.metrics_lines::<PublishedLine>()? {
            serde_json::to_writer(&mut jsonl, &line).map_err(|e| TrainError::Io {
                path: self.metrics_path().display().to_string(),
                reason: e.to_string(),
            })?;
            jsonl.push(b'\n');
        }
        write_atomic(&to.root.join(PUBLISHED_METRICS_FILE), &crate::io::gzip(&jsonl))?;
        let ck = self.checkpoint()?;
        let path = to.checkpoint_path();
        let bytes = checkpoint::encode_policies(&ck)
            .map_err(|reason| TrainError::Io { path: path.display().to_string(), reason })?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| TrainError::io(dir, e))?;
        }
        Ok(write_atomic(&path, &bytes)?)
    }

    /// The checkpoint, read and hash-checked.
    ///
    /// # Errors
    /// A missing, corrupt or foreign checkpoint, naming it.
    pub fn checkpoint(&self) -> Result<Checkpoint, TrainError> {
        Checkpoint::read(&self.root)
    }
}

/// The entries of `dir` that are none of `known` (files), their temp files, or the folder
/// `subdir` (checked by the caller).
fn foreign_in(
    dir: &Path,
    known: &[&str],
    subdir: Option<&std::ffi::OsStr>,
) -> Result<Vec<PathBuf>, TrainError> {
    let mut foreign = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| TrainError::io(dir, e))? {
        let entry = entry.map_err(|e| TrainError::io(dir, e))?;
        let kind = entry.file_type().map_err(|e| TrainError::io(&entry.path(), e))?;
        let name = entry.file_name();
        let ours = if kind.is_dir() {
            subdir == Some(name.as_os_str())
        } else {
            kind.is_file() && name.to_str().is_some_and(|n| is_written_name(n, known))
        };
        if !ours {
            foreign.push(entry.path());
        }
    }
    foreign.sort();
    Ok(foreign)
}

/// Whether file `name` is one of `known` or a temp file rpgc writes beside one: `NAME.*.tmp`
/// ([`crate::io::write_atomic`]), `.STEM.*.tmp.EXT` (plots), `.run.lock.*` (the lock's).
fn is_written_name(name: &str, known: &[&str]) -> bool {
    if known.contains(&name) {
        return true;
    }
    let bare = name.strip_prefix('.').unwrap_or(name);
    let temp = name.ends_with(".tmp") || name.contains(".tmp.") || bare.starts_with("run.lock.");
    temp && known.iter().any(|k| {
        let stem = k.split('.').next().unwrap_or(k);
        bare.starts_with(&format!("{k}.")) || bare.starts_with(&format!("{stem}."))
    })
}

/// Options of one training run besides schedule and config.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// The run dir.
    pub out: PathBuf,
    /// Text of the spec, copied into the run dir.
    pub spec_text: String,
    /// Fixed agents: `(agent, run dir)`, optionally `run dir:AGENT` to pick another name.
    /// A resume reads them from its checkpoint; given again, they must match `run.json`.
    pub loads: Vec<(String, String)>,
    /// Continue the run in `out` from its last checkpoint.
    pub resume: bool,
    /// A fresh run into an `out` that holds something moves that aside first (to
    /// `OUT.old-STAMP`) instead of refusing.
    pub force: bool,
    /// Show a progress bar (only drawn on a terminal anyway).
    pub progress: bool,
    /// The command line, recorded in `run.json` (empty: none recorded).
    pub command: Vec<String>,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The run dir.
    pub dir: PathBuf,
    /// The summary written to `summary.json`.
    pub summary: serde_json::Value,
    /// The updates the run had before this call (0 for a fresh run).
    pub updates_before: usize,
    /// Where `force` moved what `dir` held before.
    pub moved_aside: Option<PathBuf>,
}

/// Check `loads` against the schedule's fixed agents: each names a fixed agent, once, and
/// every fixed agent is loaded.
fn check_loads(schedule: &Schedule, loads: &[(String, String)]) -> Result<(), TrainError> {
    for (i, (agent, _)) in loads.iter().enumerate() {
        match schedule.agent_id(agent) {
            None => {
                let names: Vec<&str> = schedule.agents.iter().map(|a| a.name.as_str()).collect();
                let near = crate::diag::did_you_mean(agent, names.iter().copied())
                    .map_or(String::new(), |n| format!("; did you mean `{n}`?"));
                return Err(TrainError::RunDir(format!(
                    "--load {agent}=...: the spec has no agent `{agent}`{near} (agents: {})",
                    names.join(", ")
                )));
            }
            Some(id) if schedule.agents[id].role != Role::Fixed => {
                return Err(TrainError::RunDir(format!(
                    "--load {agent}=...: `{agent}` is not a fixed agent"
                )));
            }
            Some(_) if loads[..i].iter().any(|(a, _)| a == agent) => {
                return Err(TrainError::RunDir(format!("--load {agent}=... is given twice")));
            }
            Some(_) => {}
        }
    }
    for a in &schedule.agents {
        if a.role == Role::Fixed && !loads.iter().any(|(n, _)| *n == a.name) {
            return Err(TrainError::RunDir(format!(
                "fixed agent `{}` needs --load {}=RUN_DIR",
                a.name, a.name
            )));
        }
    }
    Ok(())
}

/// Resolve `--load AGENT=SOURCE` (`RUN_DIR` or `RUN_DIR:AGENT`) for a run on `env`: the
/// source's checkpoint (read and hash-checked) and where the agent comes from.
pub(crate) fn resolve_load(
    env: &str,
    agent: &str,
    source: &str,
) -> Result<(Checkpoint, FixedSource), TrainError> {
    let load_error = |source| TrainError::Load { agent: agent.to_string(), source };
    let AgentSource { run: dir, agent: pick } = source.parse().map_err(load_error)?;
    let ck = Checkpoint::read(&dir)?;
    if ck.manifest.env != env {
        return Err(TrainError::RunDir(format!(
            "--load {agent}: {} was trained on `{}`, this run uses `{env}`",
            dir.display(),
            ck.manifest.env,
        )));
    }
    let kept = ck.kept_agents();
    // Unnamed, the source's agent of the same name is taken before its only kept one.
    let wanted = pick.as_deref().or(kept.contains(&agent).then_some(agent));
    let name = pick_agent(&dir, wanted, &kept, &kept).map_err(load_error)?;
    let fixed = FixedSource {
        agent: agent.to_string(),
        load: source.to_string(),
        from_agent: name,
        checkpoint_sha256: ck.sha256.clone(),
        checkpoint_update: ck.manifest.update,
    };
    Ok((ck, fixed))
}

/// Where each fixed agent of `loads` comes from, checked against the schedule's fixed agents.
pub(crate) fn fixed_sources(
    schedule: &Schedule,
    env: &str,
    loads: &[(String, String)],
) -> Result<Vec<FixedSource>, TrainError> {
    check_loads(schedule, loads)?;
    loads.iter().map(|(agent, source)| resolve_load(env, agent, source).map(|(_, f)| f)).collect()
}

/// Load the fixed agents named in `loads` into `trainer`; returns where each came from.
fn load_fixed(
    trainer: &mut Trainer,
    loads: &[(String, String)],
) -> Result<Vec<FixedSource>, TrainError> {
    check_loads(&trainer.schedule, loads)?;
    let mut sources = Vec::new();
    for (agent, source) in loads {
        let (ck, fixed) = resolve_load(&trainer.env_name, agent, source)?;
        let id = trainer.schedule.agent_id(agent).unwrap_or(0);
        trainer.agents[id].params = ck.agent_params(&fixed.from_agent, &trainer.policy)?;
        sources.push(fixed);
    }
    Ok(sources)
}

/// Move what `out` holds aside to `OUT.old-STAMP` (`-2`, … where that is taken), never
/// deleting it; a run dir a live process trains in is refused (its lock is taken for the
/// move). Returns where it went.
fn move_aside(out: &Path) -> Result<PathBuf, TrainError> {
    let lock = if out.is_dir() { Some(RunLock::acquire(out)?) } else { None };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stamp = crate::io::utc_stamp(std::time::SystemTime::now());
    let aside = crate::io::unused_path(&out.with_file_name(format!("{name}.old-{stamp}")));
    std::fs::rename(out, &aside).map_err(|e| TrainError::io(out, e))?;
    drop(lock.map(|l| l.moved_to(&aside)));
    Ok(aside)
}

/// Start a fresh run in `opts.out`: checks, then the run dir's files and the update-0
/// checkpoint, made in a sibling temp dir that is renamed into place (a kill leaves no run
/// dir, or a whole one). Returns the lock, the hash of `run.json` and where `opts.force`
/// moved what `out` held.
fn start_fresh(
    trainer: &mut Trainer,
    env: &str,
    opts: &RunOptions,
) -> Result<(RunLock, String, Option<PathBuf>), TrainError> {
    let out = &opts.out;
    let taken = |out: &Path| {
        TrainError::RunDir(format!(
            "{} exists and is not empty: pass --resume to continue it, --force to move it \
             aside, or another --out for a new run",
            out.display()
        ))
    };
    let occupied = |out: &Path| {
        out.exists() && std::fs::read_dir(out).map(|mut d| d.next().is_some()).unwrap_or(true)
    };
    refuse_non_folder(out)?;
    if occupied(out) && !opts.force {
        return Err(taken(out));
    }
    let fixed = load_fixed(trainer, &opts.loads)?;
    // Only now, every check passed: nothing is moved for a run that cannot start.
    let moved_aside = if occupied(out) { Some(move_aside(out)?) } else { None };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = out.with_file_name(format!(".{name}.init-{}", std::process::id()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| TrainError::io(&tmp, e))?;
    let made = init_dir(trainer, env, opts, fixed, &tmp).and_then(|(lock, hash)| {
        if out.exists() {
            // An empty dir (checked above): renaming onto it needs it gone.
            std::fs::remove_dir(out).map_err(|_| taken(out))?;
        }
        std::fs::rename(&tmp, out).map_err(|_| taken(out))?;
        Ok((lock, hash))
    });
    let (lock, hash) = match made {
        Ok(made) => made,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
    };
    Ok((lock.moved_to(out), hash, moved_aside))
}

/// Refuse an `--out` that is not a folder and cannot become one: a file (or a link to one)
/// is no run dir, and `--force` would move someone's file aside; a link to nothing would
/// make the run dir at wherever it points, or fail late. A missing path or a folder (or a
/// link to one) passes, for the checks that follow.
fn refuse_non_folder(out: &Path) -> Result<(), TrainError> {
    let Ok(meta) = std::fs::symlink_metadata(out) else { return Ok(()) };
    if meta.file_type().is_symlink() && !out.exists() {
        let to = std::fs::read_link(out).map(|t| t.display().to_string()).unwrap_or_default();
        return Err(TrainError::RunDir(format!(
            "--out {} is a symbolic link to `{to}`, which does not exist: give a folder (or a \
             new path) as --out, or remove the link",
            out.display()
        )));
    }
    if !out.is_dir() {
        return Err(TrainError::RunDir(format!(
            "--out {} is a file, not a run dir: give a folder (or a new path) as --out",
            out.display()
        )));
    }
    Ok(())
}

/// Now, as `run.json` records times.
fn now() -> String {
    crate::io::utc_rfc3339(std::time::SystemTime::now())
}

/// Write a fresh run's files and its update-0 checkpoint into `dir`, locked.
fn init_dir(
    trainer: &mut Trainer,
    env: &str,
    opts: &RunOptions,
    fixed: Vec<FixedSource>,
    dir: &Path,
) -> Result<(RunLock, String), TrainError> {
    let lock = RunLock::acquire(dir)?;
    let mut record =
        RunRecord::new(&trainer.schedule, &opts.spec_text, env, &trainer.config, fixed)?;
    record.command = (!opts.command.is_empty()).then(|| opts.command.clone());
    record.started = Some(now());
    let run = RunDir::new(dir);
    write_config(&run, &trainer.config)?;
    write_atomic(&run.spec_path(), opts.spec_text.as_bytes())?;
    write_atomic(&run.metrics_path(), b"")?;
    let hash = record.write(dir)?;
    checkpoint::write(dir, &trainer.state()?, &hash)?;
    Ok((lock, hash))
}

/// Write `config.ron`, the resolved config for people.
fn write_config(run: &RunDir, config: &Config) -> Result<(), TrainError> {
    let path = run.config_path();
    let text = ron::ser::to_string_pretty(config, ron::ser::PrettyConfig::default())
        .map_err(|e| TrainError::Io { path: path.display().to_string(), reason: e.to_string() })?;
    Ok(write_atomic(&path, text.as_bytes())?)
}

/// Continue the run in `opts.out`: the command must describe the run `run.json` records;
/// the checkpoint must belong to that record. Returns the lock and the record's hash.
fn resume(
    trainer: &mut Trainer,
    env: &str,
    opts: &RunOptions,
) -> Result<(RunLock, String), TrainError> {
    let out = &opts.out;
    if !out.is_dir() {
        return Err(TrainError::RunDir(format!("--resume: {} is no run dir", out.display())));
    }
    RunDir::new(out).refuse_links(&[])?;
    let lock = RunLock::acquire(out)?;
    let (recorded, hash) = RunRecord::read(out)?;
    // Fixed agents not given again are read from the checkpoint; given ones must be the
    // same agents (compared by checkpoint content, so any path to the same run will do).
    let fixed = if opts.loads.is_empty() {
        recorded.fixed.clone()
    } else {
        fixed_sources(&trainer.schedule, env, &opts.loads)?
    };
    let mut given =
        RunRecord::new(&trainer.schedule, &opts.spec_text, env, &trainer.config, fixed)?;
    // A spec edited only in comments or layout is the same run (spec.rpg is the text the
    // run was trained on; a run dir without it is compared by hash alone).
    if let Ok(recorded_text) =
        crate::io::read_text(&RunDir::new(out).spec_path(), crate::io::MAX_INPUT_BYTES)
    {
        recorded.adopt_equivalent_spec(&mut given, &recorded_text, &opts.spec_text);
    }
    let diffs = recorded.differences(&given);
    if !diffs.is_empty() {
        return Err(TrainError::RunDir(format!(
            "--resume: {} holds another run (start a new one with another --out):\n  - {}",
            out.display(),
            diffs.join("\n  - ")
        )));
    }
    let run = RunDir::new(out);
    let ck = run.checkpoint()?;
    if ck.manifest.run != hash {
        return Err(TrainError::file(
            &run.record_path(),
            "does not belong to the checkpoint (it was edited or replaced)",
        ));
    }
    let state = ck.state(&trainer.policy, &trainer.critic)?;
    trainer.set_state(state).map_err(|e| match e {
        TrainError::RunDir(reason) => TrainError::file(&ck.path, reason),
        other => other,
    })?;
    truncate_metrics(&run.metrics_path(), trainer.update)?;
    // The record and the dumped config follow the resume (a new update count, a checkpoint
    // interval): they differ from the recorded ones only in keys outside the identity. Where
    // and when the run started stays; this resume is added, and the run has not ended.
    (given.command, given.started) = (recorded.command, recorded.started);
    given.resumes = recorded.resumes;
    given.resumes.push(Resume {
        command: opts.command.clone(),
        started: now(),
        from_update: trainer.update,
    });
    let rewritten = given.write(out)?;
    if rewritten != hash {
        return Err(TrainError::file(&run.record_path(), "changed its identity on resume"));
    }
    write_config(&run, &trainer.config)?;
    Ok((lock, hash))
}

/// Keep the records of updates `0..update` in `path`: later ones were written after the
/// checkpoint the run resumes from (the last one possibly cut short by a kill), and the
/// resumed run writes them again.
fn truncate_metrics(path: &Path, update: usize) -> Result<(), TrainError> {
    // Lossy: a kill mid-record may have cut a character in two, past the kept lines.
    let bytes = std::fs::read(path).unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    let mut kept = String::new();
    for (i, line) in text.lines().enumerate().take(update) {
        let m: UpdateMetrics = serde_json::from_str(line)
            .map_err(|e| TrainError::file(path, format!("line {}: {e}", i + 1)))?;
        if m.update != i {
            return Err(TrainError::file(path, format!("line {} is update {}", i + 1, m.update)));
        }
        kept.push_str(line);
        kept.push('\n');
    }
    if kept.lines().count() != update {
        return Err(TrainError::file(
            path,
            format!("holds fewer than the checkpoint's {update} updates"),
        ));
    }
    Ok(write_atomic(path, kept.as_bytes())?)
}

/// The error for a failed update: a sampling step that found no action names the update
/// and the step that made a policy non-finite or overflow its logits (`bad`).
fn update_failed(e: TrainError, update: usize, bad: Option<String>) -> TrainError {
    match (e, bad) {
        (TrainError::Nn(nn), Some(term)) => TrainError::NonFinite {
            update,
            term: format!("{term}, found by sampling a rollout ({nn})"),
        },
        (TrainError::Nn(nn), None) => {
            TrainError::NonFinite { update, term: format!("sampling a rollout ({nn})") }
        }
        (other, _) => other,
    }
}

/// The summary of a trainer's state: returns per group, and for matrix games every
/// agent's policy in both seats.
pub fn summary(trainer: &Trainer, last: Option<&UpdateMetrics>) -> serde_json::Value {
    let returns: BTreeMap<String, [f32; 2]> =
        last.map(|m| m.returns.iter().cloned().collect()).unwrap_or_default();
    let mut s = serde_json::json!({
        "algorithm": trainer.schedule.algorithm,
        "env": trainer.env_name,
        "updates": trainer.update,
        "returns": returns,
    });
    if trainer.env_name.starts_with("matrix:") {
        let policies: BTreeMap<String, [Vec<f32>; 2]> =
            policy_tables(trainer).into_iter().collect();
        s["policies"] = serde_json::json!(policies);
    }
    s
}

/// Every agent's action probabilities in both seats at the env's reset state, in schedule
/// order ([`policy_table`]).
fn policy_tables(trainer: &Trainer) -> Vec<(String, [Vec<f32>; 2])> {
    (trainer.schedule.agents.iter().enumerate())
        .map(|(i, a)| {
            let params = &trainer.agents[i].params;
            let table = policy_table(&trainer.policy, params, trainer.features, &trainer.env_name);
            (a.name.clone(), table)
        })
        .collect()
}

/// Draw `curves.svg` and `curves.png` into `dir` from its `metrics.jsonl`: each rollout
/// group's seat-0 mean return over updates.
pub fn write_curves(dir: &Path) -> Result<(), TrainError> {
    let run = RunDir::new(dir);
    let mut series: Vec<crate::plot::Series> = Vec::new();
    for m in run.metrics()? {
        for (label, r) in &m.returns {
            let x = m.update as f64;
            match series.iter_mut().find(|s| s.name == *label) {
                Some(s) => s.points.push((x, f64::from(r[0]))),
                None => series.push(crate::plot::Series {
                    name: label.clone(),
                    points: vec![(x, f64::from(r[0]))],
                }),
            }
        }
    }
    if series.is_empty() {
        return Ok(());
    }
    for ext in ["svg", "png"] {
        let out = run.curves_path(ext);
        crate::plot::line_plot(&out, "returns per rollout group", "update", "return", &series)
            .map_err(|e| TrainError::Io {
                path: out.display().to_string(),
                reason: e.to_string(),
            })?;
    }
    Ok(())
}

/// What the observer of a run decides after each update ([`run_observed`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    /// Go on training.
    Continue,
    /// Stop here: the checkpoint and the metrics of every update done are written first.
    Stop,
}

/// One finished update, as the observer of [`run_observed`] sees it.
#[derive(Clone, Copy, Debug)]
pub struct Progress<'a> {
    /// Updates done so far (the run's, counting those before a resume).
    pub done: usize,
    /// Updates the run will have when finished.
    pub total: usize,
    /// What the update just done measured.
    pub metrics: &'a UpdateMetrics,
}

/// Train `schedule` on `env` with `config` into `opts.out` (fresh, or resumed).
pub fn run(
    schedule: Schedule,
    config: Config,
    env: &str,
    opts: &RunOptions,
) -> Result<RunOutcome, TrainError> {
    run_observed(schedule, config, env, opts, &mut |_| Flow::Continue).map(|(outcome, _)| outcome)
}

/// [`run`], telling `observer` after every update and stopping when it says
/// [`Flow::Stop`]: the run dir then holds the checkpoint of the last update done and its
/// metrics (a `--resume` continues it as if it had never stopped), and no `summary.json` is
/// written. Returns the outcome and whether the observer stopped the run; a stopped run's
/// summary is that of its last update done.
pub fn run_observed(
    schedule: Schedule,
    config: Config,
    env: &str,
    opts: &RunOptions,
    observer: &mut dyn FnMut(Progress<'_>) -> Flow,
) -> Result<(RunOutcome, Flow), TrainError> {
    let out = &opts.out;
    let mut trainer = Trainer::new(schedule, config, env)?;
    let (_lock, run_hash, moved_aside) = if opts.resume {
        let (lock, hash) = resume(&mut trainer, env, opts)?;
        (lock, hash, None)
    } else {
        start_fresh(&mut trainer, env, opts)?
    };
    let updates_before = trainer.update;
    let outcome = |summary| RunOutcome {
        dir: out.clone(),
        summary,
        updates_before,
        moved_aside: moved_aside.clone(),
    };
    let run = RunDir::new(out);
    let metrics_path = run.metrics_path();
    trainer.restart_clock();
    let mut metrics_file = std::fs::OpenOptions::new()
        .append(true)
        .open(&metrics_path)
        .map_err(|e| TrainError::io(&metrics_path, e))?;
    let total = trainer.config.updates;
    let bar = if opts.progress {
        let b = indicatif::ProgressBar::new(total as u64);
        if let Ok(style) =
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {per_sec} {msg}")
        {
            b.set_style(style);
        }
        b.set_position(trainer.update as u64);
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut last = None;
    let mut drawn: Option<std::time::Instant> = None;
    while trainer.update < total {
        let update = trainer.update;
        let mut m = match trainer.update() {
            Ok(m) => m,
            Err(e) => {
                let culprit = trainer.first_non_finite().or_else(|| trainer.largest_policy());
                return Err(update_failed(e, update, culprit));
            }
        };
        if let Some(term) = trainer.first_non_finite() {
            return Err(TrainError::NonFinite { update, term });
        }
        if trainer.config.record_policies {
            m.policies = policy_tables(&trainer);
        }
        // One write per record, flushed before anything else happens, so a watcher
        // (`tail -f`) sees every update as it finishes and a crash loses at most the record
        // being written; a resume cuts the file back to its checkpoint's update anyway.
        let mut line = serde_json::to_string(&m).unwrap_or_default();
        line.push('\n');
        metrics_file
            .write_all(line.as_bytes())
            .and_then(|()| metrics_file.flush())
            .map_err(|e| TrainError::io(&metrics_path, e))?;
        let flow = observer(Progress { done: trainer.update, total, metrics: &m });
        let checkpoint_due =
            trainer.update % trainer.config.checkpoint_every == 0 || trainer.update == total;
        if checkpoint_due || flow == Flow::Stop {
            checkpoint::write(out, &trainer.state()?, &run_hash)?;
            if trainer.update < total && drawn.is_none_or(|t| t.elapsed() >= CURVES_PERIOD) {
                // A plot that cannot be drawn mid-run (all returns non-finite so far) is no
                // reason to stop training: it is said once per drawing, and the end draws
                // it again.
                if let Err(e) = write_curves(out) {
                    bar.suspend(|| eprintln!("warning: {e}"));
                }
                drawn = Some(std::time::Instant::now());
            }
        }
        if let Some((label, r)) = m.returns.first() {
            bar.set_message(format!("{label}: {:.3} {:.3}", r[0], r[1]));
        }
        bar.inc(1);
        last = Some(m);
        if flow == Flow::Stop && trainer.update < total {
            bar.finish_and_clear();
            let s = summary(&trainer, last.as_ref());
            return Ok((outcome(s), Flow::Stop));
        }
    }
    bar.finish_and_clear();
    if last.is_none() {
        // Resumed at its last update (a finished run): the summary is of the last record.
        last = run.metrics()?.pop();
    }
    let s = summary(&trainer, last.as_ref());
    let text = serde_json::to_string_pretty(&s).unwrap_or_default();
    write_atomic(&run.summary_path(), text.as_bytes())?;
    write_curves(out)?;
    record_end(out, &run_hash)?;
    Ok((outcome(s), Flow::Continue))
}

/// Write the end time into `run.json` of the run whose identity is `run_hash`.
fn record_end(out: &Path, run_hash: &str) -> Result<(), TrainError> {
    let (mut record, _) = RunRecord::read(out)?;
    record.ended = Some(now());
    if record.write(out)? != run_hash {
        return Err(TrainError::file(&RunDir::new(out).record_path(), "changed its identity"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rpgc_files_and_their_temp_files_are_not_foreign() {
        for name in [
            "run.json",
            "metrics.jsonl.123-4.tmp",
            ".curves.123.0.tmp.svg",
            ".run.lock.123.tmp",
            ".run.lock.stale-123",
            "study-done.json",
        ] {
            assert!(
                is_written_name(name, &[WRITTEN_FILES, &["study-done.json"]].concat()),
                "{name}"
            );
        }
        for name in ["important.csv", "run.json.bak", "notes.tmp", ".curves.svg.swp"] {
            assert!(!is_written_name(name, WRITTEN_FILES), "{name}");
        }
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        std::fs::create_dir_all(run.checkpoints_dir()).unwrap();
        std::fs::write(run.checkpoint_path(), "").unwrap();
        std::fs::write(run.metrics_path(), "").unwrap();
        assert_eq!(run.foreign_entries(&[]).unwrap(), Vec::<PathBuf>::new());
        std::fs::write(run.checkpoints_dir().join("old.safetensors"), "").unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        std::os::unix::fs::symlink("/", dir.path().join("summary.json")).unwrap();
        assert_eq!(
            run.foreign_entries(&[]).unwrap(),
            vec![
                run.checkpoints_dir().join("old.safetensors"),
                dir.path().join("sub"),
                dir.path().join("summary.json")
            ]
        );
    }
}
