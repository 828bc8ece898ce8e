//! The training driver: a run started fresh, resumed or observed in its run dir. Every check
//! (`--load`, `--resume`, the out dir) runs before anything is written. A resume refuses,
//! listing what differs, unless the command describes the same run as the run dir's record.
//! A fresh run into a dir that holds something is refused, unless `force` moves that aside
//! (never deleting it). The files themselves are [`Dir`]'s.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::checkpoint::{self, Checkpoint};
use super::dir::Summary;
use super::lock::RunLock;
use super::record::{FixedSource, Resume, RunRecord};
use super::trained::{pick_agent, AgentSource, FixedLoad};
use super::{Dir, Keeper, RunError, CURVES_PERIOD};
use crate::compile::{Role, Schedule};
use crate::train::trainer::{policy_table, Trainer, UpdateMetrics};
use crate::train::{Config, TrainError};

/// Options of one training run besides schedule and config.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// The run dir.
    pub out: PathBuf,
    /// Text of the spec, copied into the run dir.
    pub spec_text: String,
    /// Fixed agents and the trained agents they are loaded from. A resume reads them from
    /// its checkpoint; given again, they must match `run.json`.
    pub loads: Vec<FixedLoad>,
    /// Continue the run in `out` from its last checkpoint.
    pub resume: bool,
    /// A fresh run into an `out` that holds something moves that aside first (to
    /// `OUT.old-STAMP`) instead of refusing.
    pub force: bool,
    /// Whether to draw a progress bar (only drawn on a terminal anyway).
    pub progress: ProgressBar,
    /// The command line, recorded in `run.json` (empty: none recorded).
    pub command: Vec<String>,
}

/// Whether a run draws a progress bar on stderr.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum ProgressBar {
    /// No bar (a quiet run, a library caller, a study's child process).
    #[default]
    Hidden,
    /// A bar of updates done, where stderr is a terminal.
    Shown,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    /// The run dir.
    pub dir: PathBuf,
    /// The run's summary (of its last update done, for a stopped run).
    pub summary: Summary,
    /// The updates the run had before this call (0 for a fresh run).
    pub updates_before: usize,
    /// Where `force` moved what `dir` held before.
    pub moved_aside: Option<PathBuf>,
}

/// Check `loads` against the schedule's fixed agents: each names a fixed agent, once, and
/// every fixed agent is loaded.
fn check_loads(schedule: &Schedule, loads: &[FixedLoad]) -> Result<(), RunError> {
    for (i, FixedLoad { agent, .. }) in loads.iter().enumerate() {
        match schedule.agent_id(agent) {
            None => {
                let names: Vec<&str> = schedule.agents.iter().map(|a| a.name.as_str()).collect();
                let near = crate::diag::did_you_mean(agent, names.iter().copied())
                    .map_or(String::new(), |n| format!("; did you mean `{n}`?"));
                return Err(RunError::Refused(format!(
                    "--load {agent}=...: the spec has no agent `{agent}`{near} (agents: {})",
                    names.join(", ")
                )));
            }
            Some(id) if schedule.agents[id].role != Role::Fixed => {
                return Err(RunError::Refused(format!(
                    "--load {agent}=...: `{agent}` is not a fixed agent"
                )));
            }
            Some(_) if loads[..i].iter().any(|l| l.agent == *agent) => {
                return Err(RunError::Refused(format!("--load {agent}=... is given twice")));
            }
            Some(_) => {}
        }
    }
    for a in &schedule.agents {
        if a.role == Role::Fixed && !loads.iter().any(|l| l.agent == a.name) {
            return Err(RunError::Refused(format!(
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
    load: &FixedLoad,
) -> Result<(Checkpoint, FixedSource), RunError> {
    let agent = load.agent.as_str();
    let load_error = |source| RunError::Load { agent: agent.to_string(), source };
    let AgentSource { run: dir, agent: pick } = &load.source;
    let ck = Dir::new(dir).checkpoint()?;
    if ck.manifest.env != env {
        return Err(RunError::Refused(format!(
            "--load {agent}: {} was trained on `{}`, this run uses `{env}`",
            dir.display(),
            ck.manifest.env,
        )));
    }
    let kept = ck.kept_agents();
    // Unnamed, the source's agent of the same name is taken before its only kept one.
    let wanted = pick.as_deref().or(kept.contains(&agent).then_some(agent));
    let name = pick_agent(dir, wanted, &kept, &kept).map_err(load_error)?;
    let fixed = FixedSource {
        agent: agent.to_string(),
        load: load.source.to_string(),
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
    loads: &[FixedLoad],
) -> Result<Vec<FixedSource>, RunError> {
    check_loads(schedule, loads)?;
    loads.iter().map(|load| resolve_load(env, load).map(|(_, f)| f)).collect()
}

/// Load the fixed agents named in `loads` into `trainer`; returns where each came from.
fn load_fixed(trainer: &mut Trainer, loads: &[FixedLoad]) -> Result<Vec<FixedSource>, RunError> {
    check_loads(&trainer.schedule, loads)?;
    let mut sources = Vec::new();
    for load in loads {
        let (ck, fixed) = resolve_load(&trainer.env_name, load)?;
        let id = trainer.schedule.agent_id(&load.agent).unwrap_or(0);
        trainer.agents[id].params = ck.agent_params(&fixed.from_agent, &trainer.policy)?;
        sources.push(fixed);
    }
    Ok(sources)
}

/// Move what `out` holds aside to `OUT.old-STAMP` (`-2`, … where that is taken), never
/// deleting it; a run dir a live process trains in is refused (its lock is taken for the
/// move). Returns where it went.
fn move_aside(out: &Path) -> Result<PathBuf, RunError> {
    let lock = if out.is_dir() { Some(RunLock::acquire(&Dir::new(out))?) } else { None };
    let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stamp = crate::io::utc_stamp(std::time::SystemTime::now());
    let aside = crate::io::unused_path(&out.with_file_name(format!("{name}.old-{stamp}")));
    std::fs::rename(out, &aside).map_err(|e| RunError::io(out, e))?;
    drop(lock.map(|l| l.moved_to(&Dir::new(&aside))));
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
) -> Result<(RunLock, String, Option<PathBuf>), RunError> {
    let out = &opts.out;
    let taken = |out: &Path| {
        RunError::Refused(format!(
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
        std::fs::remove_dir_all(&tmp).map_err(|e| RunError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| RunError::io(&tmp, e))?;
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
    Ok((lock.moved_to(&Dir::new(out)), hash, moved_aside))
}

/// Refuse an `--out` that is not a folder and cannot become one: a file (or a link to one)
/// is no run dir, and `--force` would move someone's file aside; a link to nothing would
/// make the run dir at wherever it points, or fail late. A missing path or a folder (or a
/// link to one) passes, for the checks that follow.
fn refuse_non_folder(out: &Path) -> Result<(), RunError> {
    let Ok(meta) = std::fs::symlink_metadata(out) else { return Ok(()) };
    if meta.file_type().is_symlink() && !out.exists() {
        let to = std::fs::read_link(out).map(|t| t.display().to_string()).unwrap_or_default();
        return Err(RunError::Refused(format!(
            "--out {} is a symbolic link to `{to}`, which does not exist: give a folder (or a \
             new path) as --out, or remove the link",
            out.display()
        )));
    }
    if !out.is_dir() {
        return Err(RunError::Refused(format!(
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
) -> Result<(RunLock, String), RunError> {
    let run = Dir::new(dir);
    let lock = RunLock::acquire(&run)?;
    let mut record =
        RunRecord::new(&trainer.schedule, &opts.spec_text, env, &trainer.config, fixed)?;
    record.command = (!opts.command.is_empty()).then(|| opts.command.clone());
    record.started = Some(now());
    run.write_config(&trainer.config)?;
    run.write_spec(&opts.spec_text)?;
    run.start_metrics()?;
    let hash = record.write(&run)?;
    checkpoint::write(&run, &trainer.state()?, &hash)?;
    Ok((lock, hash))
}

/// Continue the run in `opts.out`: the command must describe the run `run.json` records;
/// the checkpoint must belong to that record. Returns the lock and the record's hash.
fn resume(
    trainer: &mut Trainer,
    env: &str,
    opts: &RunOptions,
) -> Result<(RunLock, String), RunError> {
    let out = &opts.out;
    if !out.is_dir() {
        return Err(RunError::Refused(format!("--resume: {} is no run dir", out.display())));
    }
    let run = Dir::new(out);
    run.refuse_links(Keeper::Train)?;
    let lock = RunLock::acquire(&run)?;
    let (recorded, hash) = run.record()?;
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
    if let Ok(recorded_text) = run.spec_text() {
        recorded.adopt_equivalent_spec(&mut given, &recorded_text, &opts.spec_text);
    }
    recorded.adopt_equivalent_game(&mut given);
    let diffs = recorded.differences(&given);
    if !diffs.is_empty() {
        return Err(RunError::Refused(format!(
            "--resume: {} holds another run (start a new one with another --out):\n  - {}",
            out.display(),
            diffs.join("\n  - ")
        )));
    }
    let ck = run.checkpoint()?;
    if ck.manifest.run != hash {
        return Err(RunError::file(
            &run.record_path(),
            "does not belong to the checkpoint (it was edited or replaced)",
        ));
    }
    let state = ck.state(&trainer.policy, &trainer.critic)?;
    trainer.set_state(state).map_err(|e| match e {
        TrainError::StateMismatch(reason) => RunError::file(&ck.path, reason),
        other => RunError::Train(other),
    })?;
    run.truncate_metrics(trainer.update)?;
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
    let rewritten = given.write(&run)?;
    if rewritten != hash {
        return Err(RunError::file(&run.record_path(), "changed its identity on resume"));
    }
    run.write_config(&trainer.config)?;
    Ok((lock, hash))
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

/// The summary of a trainer's state: returns per group (a non-finite one as `None`), and
/// for matrix games every agent's policy in both seats, each `f32` widened to `f64`.
pub fn summary(trainer: &Trainer, last: Option<&UpdateMetrics>) -> Summary {
    let finite = |x: f32| x.is_finite().then_some(f64::from(x));
    let returns = (last.iter().flat_map(|m| &m.returns))
        .map(|(label, r)| (label.clone(), r.map(finite)))
        .collect();
    let widen = |p: Vec<f32>| p.into_iter().map(f64::from).collect();
    let policies = if trainer.env_name.starts_with("matrix:") {
        (policy_tables(trainer).into_iter())
            .map(|(agent, [a, b])| (agent, [widen(a), widen(b)]))
            .collect()
    } else {
        BTreeMap::new()
    };
    Summary {
        algorithm: trainer.schedule.algorithm.clone(),
        env: trainer.env_name.clone(),
        policies,
        returns,
        updates: trainer.update,
    }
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

/// Draw the returns plot of run dir `run` from its metrics: each rollout group's seat-0
/// mean return over updates.
pub fn write_curves(run: &Dir) -> Result<(), RunError> {
    let mut series: Vec<crate::plot::Series> = Vec::new();
    for m in run.metrics()? {
        for (label, r) in &m.returns {
            let x = m.update as f64;
            let name = label.to_string();
            match series.iter_mut().find(|s| s.name == name) {
                Some(s) => s.points.push((x, f64::from(r[0]))),
                None => {
                    series.push(crate::plot::Series { name, points: vec![(x, f64::from(r[0]))] })
                }
            }
        }
    }
    if series.is_empty() {
        return Ok(());
    }
    for ext in ["svg", "png"] {
        let out = run.curves_path(ext);
        crate::plot::line_plot(&out, "returns per rollout group", "update", "return", &series)
            .map_err(|e| RunError::Io { path: out.display().to_string(), reason: e.to_string() })?;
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
) -> Result<RunOutcome, RunError> {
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
) -> Result<(RunOutcome, Flow), RunError> {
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
    let run = Dir::new(out);
    trainer.restart_clock();
    let mut metrics = run.append_metrics()?;
    let total = trainer.config.updates;
    let bar = if opts.progress == ProgressBar::Shown {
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
                return Err(update_failed(e, update, culprit).into());
            }
        };
        if let Some(term) = trainer.first_non_finite() {
            return Err(TrainError::NonFinite { update, term }.into());
        }
        if trainer.config.run.record_policies {
            m.policies = policy_tables(&trainer);
        }
        metrics.append(&m)?;
        let flow = observer(Progress { done: trainer.update, total, metrics: &m });
        let checkpoint_due =
            trainer.update % trainer.config.run.checkpoint_every == 0 || trainer.update == total;
        if checkpoint_due || flow == Flow::Stop {
            checkpoint::write(&run, &trainer.state()?, &run_hash)?;
            if trainer.update < total && drawn.is_none_or(|t| t.elapsed() >= CURVES_PERIOD) {
                // A plot that cannot be drawn mid-run (all returns non-finite so far) is no
                // reason to stop training: it is said once per drawing, and the end draws
                // it again.
                if let Err(e) = write_curves(&run) {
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
    run.write_summary(&s)?;
    write_curves(&run)?;
    record_end(&run, &run_hash)?;
    Ok((outcome(s), Flow::Continue))
}

/// Write the end time into `run.json` of the run whose identity is `run_hash`.
fn record_end(run: &Dir, run_hash: &str) -> Result<(), RunError> {
    let (mut record, _) = run.record()?;
    record.ended = Some(now());
    if record.write(run)? != run_hash {
        return Err(RunError::file(&run.record_path(), "changed its identity"));
    }
    Ok(())
}
