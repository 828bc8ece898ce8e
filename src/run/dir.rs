//! The run directory, the one place that knows its file names; every file is read and
//! written here as a typed value:
//! - `run.json`: what the run is ([`super::RunRecord`]: resolved params, env and options,
//!   seed, config, spec and schedule hashes, where each fixed agent came from), written at
//!   the start with the command line and start time, again at each resume and at the end;
//! - `config.ron` (the resolved config) and `spec.rpg` (the spec's text), for people;
//! - `metrics.jsonl`: one record per update, appended and flushed as each update finishes
//!   (a watcher sees it grow), cut back to the checkpoint's update on resume;
//! - `checkpoints/latest.safetensors`: the whole [`crate::train::TrainState`], one atomic,
//!   hashed file ([`super::checkpoint`] documents its tensor names);
//! - `summary.json`: the final returns ([`Summary`]); `curves.svg`/`curves.png`: returns per
//!   group over updates, redrawn at checkpoints (at most every [`CURVES_PERIOD`]) and at the
//!   end;
//! - `run.lock` while a process trains in it ([`super::lock`]);
//! - `study-done.json`, a study's marker of a run it saw finish ([`DoneMarker`]), and
//!   `crossplay.csv` with its heatmaps, which `rpgc eval` writes into the first run it reads
//!   (or into the folder it is given).
//!
//! A published run ([`Dir::publish`]) keeps `run.json`, `config.ron`, `spec.rpg`,
//! `summary.json`, a checkpoint of the final policies alone and `metrics.jsonl.gz`, each
//! update's returns, manipulator steps and recorded policies (what a study report reads)
//! gzipped: a few hundred kilobytes where the run dir had megabytes, read in place of the
//! run dir by every reader, and never resumed.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::RunError;
use crate::compile::SeriesKey;
use crate::io::write_atomic;
use crate::train::config::{input_reason, ron_error, ron_options};
use crate::train::{Config, UpdateMetrics};

/// The run's record, [`super::RunRecord`].
const RECORD_FILE: &str = "run.json";
/// The resolved config, for people and for `--resume`.
const CONFIG_FILE: &str = "config.ron";
/// The spec's text.
const SPEC_FILE: &str = "spec.rpg";
/// One [`UpdateMetrics`] per line.
const METRICS_FILE: &str = "metrics.jsonl";
/// A published run's metrics: [`PublishedLine`]s, gzipped.
const PUBLISHED_METRICS_FILE: &str = "metrics.jsonl.gz";
/// The finished run's [`Summary`].
const SUMMARY_FILE: &str = "summary.json";
/// The one checkpoint ([`super::checkpoint`]).
const CHECKPOINT_FILE: &str = "checkpoints/latest.safetensors";
/// The lock of the process training in the dir ([`super::lock`]).
const LOCK_FILE: &str = "run.lock";
/// The returns plot, `curves.svg` and `curves.png`.
const CURVES_STEM: &str = "curves";
/// A study's marker of a finished run, [`DoneMarker`].
const DONE_FILE: &str = "study-done.json";
/// `rpgc eval`'s long-format table (`.csv`) and its heatmaps (`.svg`, `.png`).
const CROSSPLAY_STEM: &str = "crossplay";
/// The plot is redrawn at a checkpoint only when its last drawing is this old, so drawing
/// stays a small part of a run whose checkpoints come every few seconds.
pub const CURVES_PERIOD: std::time::Duration = std::time::Duration::from_secs(30);

/// Every path `rpgc train` writes inside a run dir, relative to it (temp files beside them
/// aside).
const WRITTEN_FILES: &[&str] = &[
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

/// Who writes into a run dir, and so which of its files are rpgc's.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Keeper {
    /// `rpgc train` alone.
    Train,
    /// A study, which adds its [`DoneMarker`] to what `rpgc train` writes.
    Study,
}

impl Keeper {
    /// The files of a run dir this keeper (and `rpgc train` under it) writes.
    fn files(self) -> Vec<&'static str> {
        match self {
            Keeper::Train => WRITTEN_FILES.to_vec(),
            Keeper::Study => [WRITTEN_FILES, &[DONE_FILE]].concat(),
        }
    }
}

/// A run dir on disk: where each of its files lies, and their contents as typed values.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Dir {
    root: PathBuf,
}

/// Each return series over updates: series → `(update, [seat 0, seat 1])`.
pub type ReturnCurves = BTreeMap<SeriesKey, Vec<(usize, [f64; 2])>>;

/// What `summary.json` says: the trainer's `f32`s widened to `f64` (as the file has always
/// written them), read back as the file's decimal text reads in `f64`, which is what study
/// reports compare byte for byte. The fields are in the file's key order.
#[derive(Clone, Debug, Default, PartialEq, Deserialize, Serialize)]
pub struct Summary {
    /// `algorithm NAME` of the spec.
    pub algorithm: String,
    /// Env registry name.
    pub env: String,
    /// Matrix games: every agent's action probabilities in both seats; empty (and not
    /// written) elsewhere.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub policies: BTreeMap<String, [Vec<f64>; 2]>,
    /// Both seats' mean return per rollout group at the last update (`None`: not finite,
    /// which JSON writes as `null`).
    #[serde(default)]
    pub returns: BTreeMap<SeriesKey, [Option<f64>; 2]>,
    /// Updates done.
    pub updates: usize,
}

/// A study's marker of a finished run: which planned run it is and the identity it was
/// trained as. The fields are in the file's key order.
#[derive(Clone, Debug, PartialEq, Eq, Deserialize, Serialize)]
pub struct DoneMarker {
    /// The `rpgc train` arguments of the run, fresh.
    pub args: Vec<String>,
    /// The run's id in the study.
    pub id: String,
    /// Its record's identity.
    pub identity: String,
    /// The record's training semantics.
    pub semantics: u32,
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

/// The part of a `metrics.jsonl` line that [`Dir::policy_paths`] reads.
#[derive(Deserialize)]
struct PoliciesLine {
    #[serde(default)]
    policies: Vec<(String, [Vec<f64>; 2])>,
}

/// Each agent's recorded action probabilities over updates (`record_policies`): agent →
/// one `[seat 0, seat 1]` row per update, in update order.
pub type PolicyPaths = BTreeMap<String, Vec<[Vec<f64>; 2]>>;

/// The part of a `metrics.jsonl` line that [`Dir::return_curves`] reads.
#[derive(Deserialize)]
struct ReturnsLine {
    update: usize,
    returns: Vec<(SeriesKey, [Option<f64>; 2])>,
}

/// The metrics file of a run being trained, open for appending one record per update.
#[derive(Debug)]
pub struct MetricsLog {
    path: PathBuf,
    file: std::fs::File,
}

impl MetricsLog {
    /// Append `m` as one line, flushed before anything else happens, so a watcher
    /// (`tail -f`) sees every update as it finishes and a crash loses at most the record
    /// being written; a resume cuts the file back to its checkpoint's update anyway.
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn append(&mut self, m: &UpdateMetrics) -> Result<(), RunError> {
        let mut line = serde_json::to_string(m).unwrap_or_default();
        line.push('\n');
        (self.file.write_all(line.as_bytes()))
            .and_then(|()| self.file.flush())
            .map_err(|e| RunError::io(&self.path, e))
    }
}

impl Dir {
    /// The run dir at `root` (nothing is read yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Dir { root: root.into() }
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

    /// Write `bytes` as the checkpoint file, its folder made as needed, through no link
    /// below the run dir ([`crate::io::write_atomic_below`]): a link put in place of the
    /// checkpoints folder after a run's start-up check sends no write out of the run dir.
    pub(crate) fn write_checkpoint_file(&self, bytes: &[u8]) -> Result<(), crate::io::WriteError> {
        crate::io::write_atomic_below(&self.root, Path::new(CHECKPOINT_FILE), bytes)
    }

    /// The folder the checkpoint lies in.
    pub fn checkpoints_dir(&self) -> PathBuf {
        let path = self.checkpoint_path();
        path.parent().map_or_else(|| self.root.clone(), Path::to_path_buf)
    }

    /// The lock file.
    pub fn lock_path(&self) -> PathBuf {
        self.root.join(LOCK_FILE)
    }

    /// The returns plot in format `ext` (`svg` or `png`).
    pub fn curves_path(&self, ext: &str) -> PathBuf {
        self.root.join(format!("{CURVES_STEM}.{ext}"))
    }

    /// A study's [`DoneMarker`].
    pub fn done_marker_path(&self) -> PathBuf {
        self.root.join(DONE_FILE)
    }

    /// `rpgc eval`'s table (`csv`) or one of its heatmaps (`svg`, `png`) in this dir.
    pub fn crossplay_path(&self, ext: &str) -> PathBuf {
        self.root.join(format!("{CROSSPLAY_STEM}.{ext}"))
    }

    /// `rpgc eval`'s heatmap in format `ext` beside its table at `csv`, wherever that is.
    pub fn crossplay_beside(csv: &Path, ext: &str) -> PathBuf {
        csv.with_file_name(format!("{CROSSPLAY_STEM}.{ext}"))
    }

    /// Refuse the run dir when a file `keeper` writes in it, or a folder on the way to one,
    /// is a symbolic link: a resumed run would write through it, out of the run dir.
    ///
    /// # Errors
    /// The first link, naming it.
    pub fn refuse_links(&self, keeper: Keeper) -> Result<(), RunError> {
        for rel in keeper.files() {
            crate::io::refuse_links_below(&self.root, Path::new(rel))?;
        }
        Ok(())
    }

    /// The entries of the run dir that rpgc did not write: anything but the files `keeper`
    /// writes, the checkpoints folder and the temp files rpgc makes beside them. Links count
    /// as foreign, whatever their name. A folder holding none may be removed as a whole; one
    /// holding some is the user's too.
    ///
    /// # Errors
    /// The dir (or its checkpoints folder) cannot be listed, naming it.
    pub fn foreign_entries(&self, keeper: Keeper) -> Result<Vec<PathBuf>, RunError> {
        let top = keeper.files();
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

    /// Whether the dir holds a checkpoint file (read nothing).
    pub fn has_checkpoint(&self) -> bool {
        self.checkpoint_path().is_file()
    }

    /// Whether the dir holds a resolved config (a run dir made by `rpgc train`; one written
    /// by other means may hold only the checkpoint).
    pub fn has_config(&self) -> bool {
        self.config_path().exists()
    }

    /// The resolved config.
    ///
    /// # Errors
    /// A missing or malformed `config.ron`, naming it.
    pub fn config(&self) -> Result<Config, RunError> {
        let path = self.config_path();
        let text = crate::io::read_text(&path, crate::io::MAX_INPUT_BYTES).map_err(|e| {
            RunError::file(&path, format!("{} (is this a run dir?)", input_reason(&e)))
        })?;
        ron_options().from_str(&text).map_err(|e| RunError::file(&path, ron_error(&e)))
    }

    /// Write the resolved config, for people and for `--resume`.
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn write_config(&self, config: &Config) -> Result<(), RunError> {
        let path = self.config_path();
        let text =
            ron::ser::to_string_pretty(config, ron::ser::PrettyConfig::default()).map_err(|e| {
                RunError::Io { path: path.display().to_string(), reason: e.to_string() }
            })?;
        Ok(write_atomic(&path, text.as_bytes())?)
    }

    /// The text of the spec the run was trained on.
    ///
    /// # Errors
    /// A missing or unreadable `spec.rpg` (a run dir written by other means has none).
    pub fn spec_text(&self) -> Result<String, crate::io::InputError> {
        crate::io::read_text(&self.spec_path(), crate::io::MAX_INPUT_BYTES)
    }

    /// Write the spec's text.
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn write_spec(&self, text: &str) -> Result<(), RunError> {
        Ok(write_atomic(&self.spec_path(), text.as_bytes())?)
    }

    /// Every update's record, in order.
    ///
    /// # Errors
    /// A missing `metrics.jsonl` or a malformed line, naming the file and the line.
    pub fn metrics(&self) -> Result<Vec<UpdateMetrics>, RunError> {
        self.metrics_lines()
    }

    /// Every update's record as the file spells it, each line's text checked to be JSON (of a
    /// published run, the parts it keeps): for readers that parse every field themselves,
    /// such as Python's, so each number reaches them as written.
    ///
    /// # Errors
    /// As [`Dir::metrics`].
    pub fn metric_records(&self) -> Result<Vec<Box<serde_json::value::RawValue>>, RunError> {
        self.metrics_lines()
    }

    /// Whether the run has its summary (a finished run; a stopped one has none).
    pub fn has_summary(&self) -> bool {
        self.summary_path().exists()
    }

    /// Start the metrics of a fresh run: an empty file.
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn start_metrics(&self) -> Result<(), RunError> {
        Ok(write_atomic(&self.metrics_path(), b"")?)
    }

    /// The metrics file, open for appending the updates to come.
    ///
    /// # Errors
    /// The file cannot be opened, naming it.
    pub fn append_metrics(&self) -> Result<MetricsLog, RunError> {
        let path = self.metrics_path();
        let mut options = std::fs::OpenOptions::new();
        options.append(true);
        // Never through a link put in its place after the run's start-up check.
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::custom_flags(&mut options, libc::O_NOFOLLOW);
        let file = options.open(&path).map_err(|e| RunError::io(&path, e))?;
        Ok(MetricsLog { path, file })
    }

    /// Keep the records of updates `0..update`: later ones were written after the
    /// checkpoint the run resumes from (the last one possibly cut short by a kill), and the
    /// resumed run writes them again.
    ///
    /// # Errors
    /// A kept line is not the record of its update, or fewer are there, naming the file.
    pub fn truncate_metrics(&self, update: usize) -> Result<(), RunError> {
        let path = self.metrics_path();
        // Lossy: a kill mid-record may have cut a character in two, past the kept lines.
        let bytes = read_run_file(&path, crate::io::MAX_RUN_FILE_BYTES).unwrap_or_default();
        let text = String::from_utf8_lossy(&bytes);
        let mut kept = String::new();
        for (i, line) in text.lines().enumerate().take(update) {
            let m: UpdateMetrics = serde_json::from_str(line)
                .map_err(|e| RunError::file(&path, format!("line {}: {e}", i + 1)))?;
            if m.update != i {
                return Err(RunError::file(
                    &path,
                    format!("line {} is update {}", i + 1, m.update),
                ));
            }
            kept.push_str(line);
            kept.push('\n');
        }
        if kept.lines().count() != update {
            return Err(RunError::file(
                &path,
                format!("holds fewer than the checkpoint's {update} updates"),
            ));
        }
        Ok(write_atomic(&path, kept.as_bytes())?)
    }

    /// Each rollout group's returns over updates. The numbers are read from the decimal text
    /// as f64, not widened from [`UpdateMetrics`]' f32s: the two differ in the last bits, and
    /// study reports built from them are compared byte for byte.
    ///
    /// # Errors
    /// As [`Dir::metrics`].
    pub fn return_curves(&self) -> Result<ReturnCurves, RunError> {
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
    /// As [`Dir::metrics`].
    pub fn policy_paths(&self) -> Result<PolicyPaths, RunError> {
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
    fn metrics_lines<T: serde::de::DeserializeOwned>(&self) -> Result<Vec<T>, RunError> {
        let mut path = self.metrics_path();
        let published = self.root.join(PUBLISHED_METRICS_FILE);
        let bytes = if !path.exists() && published.is_file() {
            path = published;
            let gz = read_run_file(&path, crate::io::MAX_RUN_FILE_BYTES)?;
            let mut bytes = Vec::new();
            let cap = crate::io::MAX_RUN_FILE_BYTES;
            let unzipped = flate2::read::GzDecoder::new(gz.as_slice());
            std::io::Read::read_to_end(&mut std::io::Read::take(unzipped, cap + 1), &mut bytes)
                .map_err(|e| RunError::file(&path, format!("cannot read: {e}")))?;
            if bytes.len() as u64 > cap {
                return Err(RunError::file(&path, format!("unzips to more than {cap} bytes")));
            }
            bytes
        } else {
            read_run_file(&path, crate::io::MAX_RUN_FILE_BYTES)?
        };
        (bytes.split(|&b| b == b'\n').enumerate())
            .filter(|(_, l)| !l.trim_ascii().is_empty())
            .map(|(n, line)| {
                let bad = |why: String| {
                    RunError::file(&path, format!("cannot read line {}: {why}", n + 1))
                };
                if line.len() > crate::io::MAX_RECORD_LINE_BYTES {
                    return Err(bad(format!(
                        "{} bytes, more than the {} of any record rpgc writes",
                        line.len(),
                        crate::io::MAX_RECORD_LINE_BYTES
                    )));
                }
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
    pub fn summary(&self) -> Result<Summary, RunError> {
        Ok(self.summary_checked()?.1)
    }

    /// The summary's text as written, checked to be a summary: for readers that parse the
    /// numbers themselves (Python), so each reaches them as the file spells it (a parse to
    /// f64 and back may move a long decimal's last digit).
    ///
    /// # Errors
    /// As [`Dir::summary`].
    pub fn summary_text(&self) -> Result<String, RunError> {
        Ok(self.summary_checked()?.0)
    }

    /// The summary's text and its typed reading.
    fn summary_checked(&self) -> Result<(String, Summary), RunError> {
        let path = self.summary_path();
        let again = format!(
            "`rpgc train --resume --out {}` writes it again from the run's checkpoint",
            self.root.display()
        );
        let text = crate::io::read_text(&path, crate::io::MAX_INPUT_BYTES).map_err(|e| {
            RunError::file(&path, format!("cannot read: {}; {again}", input_reason(&e)))
        })?;
        let summary = serde_json::from_str(&text)
            .map_err(|e| RunError::file(&path, format!("cannot read: {e}; {again}")))?;
        Ok((text, summary))
    }

    /// Whether the summary is there and whole JSON. Only its syntax is checked, so
    /// summaries of earlier versions, whose fields may differ, still count.
    pub fn summary_readable(&self) -> bool {
        crate::io::read_capped(&self.summary_path(), crate::io::MAX_INPUT_BYTES)
            .is_ok_and(|b| serde_json::from_slice::<serde::de::IgnoredAny>(&b).is_ok())
    }

    /// Write the finished run's summary (pretty JSON, as it was always written).
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn write_summary(&self, summary: &Summary) -> Result<(), RunError> {
        let text = serde_json::to_string_pretty(summary).unwrap_or_default();
        Ok(write_atomic(&self.summary_path(), text.as_bytes())?)
    }

    /// Whether a study marked this run done.
    pub fn is_marked_done(&self) -> bool {
        self.done_marker_path().is_file()
    }

    /// Mark the run done for a study.
    ///
    /// # Errors
    /// The file cannot be written, naming it.
    pub fn write_done_marker(&self, marker: &DoneMarker) -> Result<(), RunError> {
        let text = serde_json::to_string_pretty(marker).unwrap_or_default();
        Ok(write_atomic(&self.done_marker_path(), text.as_bytes())?)
    }

    /// Take a study's done mark away (a finished run trained further).
    ///
    /// # Errors
    /// The file cannot be removed, naming it.
    pub fn remove_done_marker(&self) -> Result<(), RunError> {
        let path = self.done_marker_path();
        std::fs::remove_file(&path).map_err(|e| RunError::io(&path, e))
    }

    /// Copy the study's done marker of this run, as it is, into run dir `to`.
    ///
    /// # Errors
    /// The marker cannot be read here or written there, naming the file.
    pub fn copy_done_marker(&self, to: &Dir) -> Result<(), RunError> {
        let from = self.done_marker_path();
        let bytes = read_run_file(&from, crate::io::MAX_INPUT_BYTES)?;
        Ok(write_atomic(&to.done_marker_path(), &bytes)?)
    }

    /// Copy the record, config, spec and summary, as they are, into run dir `to`, and the
    /// metrics as a published run keeps them (gzipped, each update's returns, manipulator
    /// steps and recorded policies): the files of a published run besides its checkpoint.
    ///
    /// # Errors
    /// A file of the run cannot be read (a run without its summary is not finished), or one
    /// of `to` cannot be written.
    pub(crate) fn copy_published_files(&self, to: &Dir) -> Result<(), RunError> {
        self.summary()?;
        for name in [RECORD_FILE, CONFIG_FILE, SPEC_FILE, SUMMARY_FILE] {
            let from = self.root.join(name);
            let bytes = read_run_file(&from, crate::io::MAX_INPUT_BYTES)?;
            write_atomic(&to.root.join(name), &bytes)?;
        }
        let mut jsonl = Vec::new();
        for line in self.metrics_lines::<PublishedLine>()? {
            serde_json::to_writer(&mut jsonl, &line).map_err(|e| RunError::Io {
                path: self.metrics_path().display().to_string(),
                reason: e.to_string(),
            })?;
            jsonl.push(b'\n');
        }
        Ok(write_atomic(&to.root.join(PUBLISHED_METRICS_FILE), &crate::io::gzip(&jsonl))?)
    }
}

fn foreign_in(
    dir: &Path,
    known: &[&str],
    subdir: Option<&std::ffi::OsStr>,
) -> Result<Vec<PathBuf>, RunError> {
    let mut foreign = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| RunError::io(dir, e))? {
        let entry = entry.map_err(|e| RunError::io(dir, e))?;
        let kind = entry.file_type().map_err(|e| RunError::io(&entry.path(), e))?;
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

/// The bytes of run-dir file `path`, through the capped reader: a regular file of at most
/// `cap` bytes.
///
/// # Errors
/// Missing, not a regular file, or larger, naming the file.
pub(crate) fn read_run_file(path: &Path, cap: u64) -> Result<Vec<u8>, RunError> {
    read_run_file_or(path, cap, "")
}

/// [`read_run_file`], with `hint` (say ` (is this a run dir?)`) after "cannot read" when
/// the file cannot be opened.
pub(crate) fn read_run_file_or(path: &Path, cap: u64, hint: &str) -> Result<Vec<u8>, RunError> {
    crate::io::read_capped(path, cap).map_err(|e| match e {
        crate::io::InputError::Open { reason, .. } => {
            RunError::file(path, format!("cannot read{hint}: {reason}"))
        }
        other => RunError::file(path, crate::train::config::input_reason(&other)),
    })
}

/// Whether file `name` is one of `known` or a temp file rpgc writes beside one: `NAME.*.tmp`
/// ([`crate::io::write_atomic`]), `.STEM.*.tmp.EXT` (plots, as binaries before plots went
/// through `write_atomic` left them), `.run.lock.*` (the lock's).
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
        let run = Dir::new(dir.path());
        std::fs::create_dir_all(run.checkpoints_dir()).unwrap();
        std::fs::write(run.checkpoint_path(), "").unwrap();
        std::fs::write(run.metrics_path(), "").unwrap();
        assert_eq!(run.foreign_entries(Keeper::Train).unwrap(), Vec::<PathBuf>::new());
        std::fs::write(run.checkpoints_dir().join("old.safetensors"), "").unwrap();
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        std::os::unix::fs::symlink("/", dir.path().join("summary.json")).unwrap();
        assert_eq!(
            run.foreign_entries(Keeper::Train).unwrap(),
            vec![
                run.checkpoints_dir().join("old.safetensors"),
                dir.path().join("sub"),
                dir.path().join("summary.json")
            ]
        );
    }

    /// A record line longer than any rpgc writes is damage, named by its line; a FIFO in
    /// place of the metrics is refused before it is opened (opening one would block).
    #[test]
    fn run_files_are_read_through_the_capped_reader() {
        let tmp = tempfile::tempdir().unwrap();
        let run = Dir::new(tmp.path());
        let long = format!("{{\"update\": 0, \"pad\": \"{}\"}}\n", "x".repeat(1 << 24));
        std::fs::write(run.metrics_path(), long).unwrap();
        let e = run.metrics().unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("more than the"), "{e}");
        std::fs::remove_file(run.metrics_path()).unwrap();
        let fifo = std::ffi::CString::new(run.metrics_path().as_os_str().as_encoded_bytes());
        // SAFETY: a NUL-free path; mkfifo only makes the FIFO.
        assert_eq!(unsafe { libc::mkfifo(fifo.unwrap().as_ptr(), 0o600) }, 0);
        let e = run.metrics().unwrap_err().to_string();
        assert!(e.contains("FIFO"), "{e}");
    }

    /// The checkpoints folder swapped for a link after a run's start-up check (the check
    /// is not repeated here) gets no checkpoint: the write is refused inside the run dir.
    #[test]
    fn a_checkpoint_is_never_written_through_a_link_made_after_the_check() {
        let tmp = tempfile::tempdir().unwrap();
        let (root, outside) = (tmp.path().join("r"), tmp.path().join("outside"));
        std::fs::create_dir_all(&outside).unwrap();
        let run = Dir::new(&root);
        std::fs::create_dir_all(&root).unwrap();
        run.write_checkpoint_file(b"ck").unwrap();
        assert_eq!(std::fs::read(run.checkpoint_path()).unwrap(), b"ck");
        std::fs::remove_dir_all(run.checkpoints_dir()).unwrap();
        std::os::unix::fs::symlink(&outside, run.checkpoints_dir()).unwrap();
        assert!(run.write_checkpoint_file(b"ck2").is_err());
        assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 0);
        std::fs::remove_file(run.checkpoints_dir()).unwrap();
        std::fs::write(run.metrics_path(), "").unwrap();
        std::fs::remove_file(run.metrics_path()).unwrap();
        std::os::unix::fs::symlink(outside.join("m"), run.metrics_path()).unwrap();
        std::fs::write(outside.join("m"), "").unwrap();
        assert!(run.append_metrics().is_err(), "metrics are never appended through a link");
    }
}
