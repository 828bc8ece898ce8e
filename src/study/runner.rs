//! Running a plan: each run is one `rpgc train` child process (this executable) with its
//! threads capped, launched when the runs it loads from are done, at most `jobs` at once.
//! A run is done when its study marker exists (written atomically after the
//! process succeeded) and its run dir holds the run the study asks for
//! (`identity`); a run dir with a checkpoint but no marker is resumed with
//! `--resume`, and so is a finished run the study now asks to train for more updates.
//! A run dir is deleted (a stale run retrained, a run killed before its first checkpoint)
//! only when it holds nothing but rpgc's own files, and never written through a link.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub use super::identity::{state, RunState};
use super::plan::Plan;
use super::{write_output, StudyError};
use crate::run::dir::DoneMarker;
use crate::run::{Dir, Keeper};

/// Where a run's `rpgc train` process starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrainFrom {
    /// From nothing: the command line that trains the run whole (also what its study
    /// marker records).
    Scratch,
    /// From the run dir's checkpoint (`--resume`).
    Checkpoint,
}

/// The `rpgc train` arguments of run `i` started `from`: its request (`identity::request`,
/// the one builder of a planned run's training request) as a command line. The one place
/// that knows the train command line.
pub fn train_args(plan: &Plan, i: usize, from: TrainFrom) -> Vec<String> {
    let request = super::identity::request(plan, i);
    let mut args = vec![
        "train".to_string(),
        request.spec.display().to_string(),
        "--env".into(),
        request.env,
        "--seed".into(),
        request.seed.unwrap_or_default().to_string(),
        "--updates".into(),
        request.updates.unwrap_or_default().to_string(),
        "--out".into(),
        request.out.unwrap_or_default().display().to_string(),
        "--quiet".into(),
    ];
    for (k, v) in &request.sets {
        args.extend(["--set".into(), format!("{k}={v}")]);
    }
    if let Some(cfg) = request.config {
        args.extend(["--config".into(), cfg.display().to_string()]);
    }
    for load in &request.loads {
        args.extend(["--load".into(), load.to_string()]);
    }
    if from == TrainFrom::Checkpoint {
        args.push("--resume".into());
    }
    args
}

/// The command a study starts for each run, given `rpgc train`'s arguments after `prefix`:
/// this executable, or a host that runs rpgc's command line (`python -m rpgc`).
#[derive(Clone, Debug)]
pub struct TrainProgram {
    /// The executable.
    pub program: PathBuf,
    /// Arguments before `train …`.
    pub prefix: Vec<String>,
}

impl TrainProgram {
    /// The running executable (the `rpgc` binary).
    pub fn this_executable() -> Result<Self, StudyError> {
        let program = std::env::current_exe().map_err(|e| StudyError::io(Path::new("rpgc"), e))?;
        Ok(TrainProgram { program, prefix: Vec::new() })
    }
}

/// Write run `i`'s config file (when it has config keys).
pub fn write_config(plan: &Plan, i: usize) -> Result<(), StudyError> {
    match plan.config_file(i) {
        Some(cfg) => {
            plan.check_inside_out(&cfg)?;
            write_output(&cfg, plan.runs[i].config.to_ron().as_bytes())
        }
        None => Ok(()),
    }
}

/// Remove run `i`'s dir, to train it from scratch: only when it holds nothing but what
/// rpgc wrote there ([`Dir::foreign_entries`]), so no file of the user's is ever deleted.
///
/// # Errors
/// The dir lies outside `--out`, is not a folder, or holds files rpgc did not write, naming
/// it and them.
pub fn remove_run(plan: &Plan, i: usize) -> Result<(), StudyError> {
    let dir = &plan.runs[i].dir;
    plan.check_inside_out(dir)?;
    if dir.symlink_metadata().is_err() {
        return Ok(());
    }
    let foreign = Dir::new(dir).foreign_entries(Keeper::Study)?;
    if !foreign.is_empty() {
        let names: Vec<String> = foreign
            .iter()
            .take(3)
            .map(|p| p.strip_prefix(dir).unwrap_or(p).display().to_string())
            .collect();
        let more = if foreign.len() > 3 { ", …" } else { "" };
        return Err(StudyError::io(
            dir,
            format!(
                "holds files rpgc did not write ({}{more}): refusing to delete it; move them \
                 away, or remove the folder yourself to train run {} from scratch",
                names.join(", "),
                plan.runs[i].id
            ),
        ));
    }
    std::fs::remove_dir_all(dir).map_err(|e| StudyError::io(dir, e))
}

/// Start run `i` as a child process writing to its log, with `threads` worker threads: a
/// run with a checkpoint (partial, or finished and asked for more updates) resumes.
pub fn launch(plan: &Plan, i: usize, threads: usize) -> Result<Child, StudyError> {
    launch_with(plan, i, threads, &TrainProgram::this_executable()?)
}

/// [`launch`] with `program` in place of this executable.
pub fn launch_with(
    plan: &Plan,
    i: usize,
    threads: usize,
    program: &TrainProgram,
) -> Result<Child, StudyError> {
    let run = &plan.runs[i];
    plan.check_run_paths(i)?;
    let from = match state(plan, i) {
        RunState::Fresh => TrainFrom::Scratch,
        RunState::Partial | RunState::Done => TrainFrom::Checkpoint,
    };
    if from == TrainFrom::Scratch && run.dir.exists() {
        // Killed before its first checkpoint: nothing to keep.
        remove_run(plan, i)?;
    }
    if state(plan, i) == RunState::Done {
        // Trained further: done again when the resumed process succeeds.
        Dir::new(&run.dir).remove_done_marker()?;
    }
    write_config(plan, i)?;
    let log_path = plan.log_path(i);
    if let Some(d) = log_path.parent() {
        std::fs::create_dir_all(d).map_err(|e| StudyError::io(d, e))?;
    }
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(|e| StudyError::io(&log_path, e))?;
    let err = log.try_clone().map_err(|e| StudyError::io(&log_path, e))?;
    let mut command = Command::new(&program.program);
    super::die_with_parent(&mut command)
        .args(&program.prefix)
        .args(train_args(plan, i, from))
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdin(Stdio::null())
        .stdout(log)
        .stderr(err)
        .spawn()
        .map_err(|e| StudyError::io(&log_path, e))
}

/// Mark run `i` done (its marker, written atomically, naming the run's identity).
pub fn mark_done(plan: &Plan, i: usize) -> Result<(), StudyError> {
    let run = Dir::new(&plan.runs[i].dir);
    let (recorded, identity) = run.record()?;
    let marker = DoneMarker {
        args: train_args(plan, i, TrainFrom::Scratch),
        id: plan.runs[i].id.clone(),
        identity,
        semantics: recorded.semantics,
    };
    Ok(run.write_done_marker(&marker)?)
}

/// Options of [`run`].
#[derive(Clone, Copy, Debug)]
pub struct RunnerOptions {
    /// Runs at once.
    pub jobs: usize,
    /// Draw a progress bar.
    pub progress: bool,
    /// Retrain runs whose run dirs hold other runs than the study asks for (stale), instead
    /// of refusing.
    pub retrain_stale: bool,
}

/// Default runs at once: one per core, one thread each. Measured on the 2-core machine (two
/// STORM SP runs of 150 updates): 2 runs × 1 thread 14.3 s and 12.6 s, 1 run × 2 threads 20.9 s
/// and 17.8 s (docs/performance.md, "Many runs at once"): a run's parallel sections are too short to keep two cores busy.
pub fn default_jobs() -> usize {
    cores()
}

fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Run every run of `plan` that is not done, in dependency order, `jobs` at once.
///
/// # Errors
/// The first run that fails (after the running ones have finished), with its log's path.
pub fn run(plan: &Plan, opts: RunnerOptions) -> Result<(), StudyError> {
    let never = AtomicBool::new(false);
    run_with(plan, opts, &TrainProgram::this_executable()?, &never).map(|_| ())
}

/// [`run`] launching `program`, checking `stop` between polls: once it is set, the runs in
/// progress are killed (a later run resumes each from its last checkpoint) and it returns
/// `Ok(false)`; `Ok(true)` when every run is done.
///
/// # Errors
/// As [`run`].
pub fn run_with(
    plan: &Plan,
    opts: RunnerOptions,
    program: &TrainProgram,
    stop: &AtomicBool,
) -> Result<bool, StudyError> {
    let n = plan.runs.len();
    let jobs = opts.jobs.max(1);
    let threads = (cores() / jobs).max(1);
    let survey = super::identity::survey(plan)?;
    if !survey.stale.is_empty() {
        if !opts.retrain_stale {
            return Err(super::identity::refusal(plan, &survey.stale));
        }
        for s in &survey.stale {
            remove_run(plan, s.run)?;
        }
    }
    let mut runs: Vec<Progress> = (0..n).map(|_| Progress::Waiting).collect();
    let mut failure: Option<StudyError> = None;
    let bar = progress_bar(opts.progress, n, 0);
    loop {
        // Runs found finished make their dependents ready: pass again until nothing starts.
        let mut progressed = true;
        while failure.is_none() && progressed && running(&runs) < jobs {
            progressed = false;
            for (i, run) in plan.runs.iter().enumerate() {
                if running(&runs) >= jobs {
                    break;
                }
                let ready = run.loads.iter().all(|l| matches!(runs[l.run], Progress::Done));
                if !matches!(runs[i], Progress::Waiting) || !ready {
                    continue;
                }
                progressed = true;
                // Checked now that its sources are final (unless the survey already found it
                // current): a run started earlier must be the run the study asks for.
                if state(plan, i) != RunState::Fresh && !survey.runs[i].current {
                    if let Some(s) = super::identity::check(plan, i)? {
                        if !opts.retrain_stale {
                            runs[i] = Progress::Failed;
                            failure = Some(super::identity::refusal(plan, &[s]));
                            break;
                        }
                        remove_run(plan, i)?;
                    }
                }
                if state(plan, i) == RunState::Done
                    && super::identity::trained_updates(&run.dir)? >= run.updates
                {
                    runs[i] = Progress::Done;
                    bar.inc(1);
                    continue;
                }
                runs[i] = Progress::Running(launch_with(plan, i, threads, program)?);
            }
        }
        if running(&runs) == 0 {
            break;
        }
        if stop.load(Ordering::Relaxed) {
            for progress in &mut runs {
                if let Progress::Running(child) = progress {
                    // Killed like a terminal's Ctrl-C kills them; their checkpoints are kept.
                    let _ = child.kill();
                    let _ = child.wait();
                }
            }
            bar.finish_and_clear();
            return Ok(false);
        }
        for (i, progress) in runs.iter_mut().enumerate() {
            let Progress::Running(child) = progress else { continue };
            let status = child.try_wait().map_err(|e| StudyError::io(&plan.log_path(i), e))?;
            match status {
                None => {}
                Some(s) if s.success() => {
                    *progress = Progress::Done;
                    mark_done(plan, i)?;
                    bar.inc(1);
                }
                Some(s) => {
                    *progress = Progress::Failed;
                    if failure.is_none() {
                        failure = Some(StudyError::Run {
                            id: plan.runs[i].id.clone(),
                            status: s.to_string(),
                            log: plan.log_path(i).display().to_string(),
                        });
                    }
                }
            }
        }
        let names: Vec<&str> = (runs.iter().zip(&plan.runs))
            .filter(|(p, _)| matches!(p, Progress::Running(_)))
            .map(|(_, run)| run.id.as_str())
            .collect();
        let left = runs.iter().filter(|p| matches!(p, Progress::Waiting | Progress::Failed));
        let left = left.count();
        bar.set_message(format!("running {} ({}), {left} left", names.len(), names.join(", ")));
        std::thread::sleep(Duration::from_millis(100));
    }
    bar.finish_and_clear();
    match failure {
        Some(e) => Err(e),
        None => Ok(true),
    }
}

/// Where one run of a plan stands while [`run_with`] works through it.
enum Progress {
    /// Not started: waiting for its sources or for a free job.
    Waiting,
    /// Its `rpgc train` process runs.
    Running(Child),
    /// Done: found done, or its process succeeded and it was marked so.
    Done,
    /// Its process failed, or its run dir holds another run: the study fails once the
    /// running ones end.
    Failed,
}

/// How many of `runs` have a process running.
fn running(runs: &[Progress]) -> usize {
    runs.iter().filter(|p| matches!(p, Progress::Running(_))).count()
}

fn progress_bar(show: bool, total: usize, done: usize) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{bar:30} {pos}/{len} runs done, {msg} [{elapsed}, ETA {eta}]",
    ) {
        bar.set_style(style);
    }
    bar.set_position(done as u64);
    bar.reset_eta();
    bar.enable_steady_tick(Duration::from_millis(500));
    bar
}

/// A table of where each run stands (`rpgc study status`), and the counts; then the runs
/// whose run dirs hold other runs than the study asks for. Read from the same
/// `identity::survey` as `study report`'s check, so the two agree.
///
/// # Errors
/// A started run's record or checkpoint cannot be read.
pub fn status(plan: &Plan) -> Result<String, StudyError> {
    use super::identity::Standing;
    let mut s = String::new();
    let survey = super::identity::survey(plan)?;
    let mut counts = Counts::default();
    for (w, wave) in plan.waves.iter().enumerate() {
        s.push_str(&format!("wave {w}:\n"));
        for &i in wave {
            let standing = survey.runs[i].standing;
            *match standing {
                Standing::Done => &mut counts.done,
                Standing::Partial | Standing::TrainsFurther { .. } => &mut counts.partial,
                Standing::Fresh => &mut counts.fresh,
                Standing::Stale => &mut counts.stale,
                Standing::Waiting => &mut counts.waiting,
            } += 1;
            let word = standing.describe(plan.runs[i].updates);
            s.push_str(&format!("  {:<40} {word}\n", plan.runs[i].id));
        }
    }
    let stale_count =
        if counts.stale > 0 { format!(", {} stale", counts.stale) } else { String::new() };
    let waiting = if counts.waiting > 0 {
        format!(", {} waiting for their sources", counts.waiting)
    } else {
        String::new()
    };
    s.push_str(&format!(
        "{} runs: {} done, {} partial, {} not started{stale_count}{waiting}; report: {}\n",
        plan.runs.len(),
        counts.done,
        counts.partial,
        counts.fresh,
        if plan.report_path().is_file() {
            plan.report_path().display().to_string()
        } else {
            "not written".into()
        }
    ));
    if !survey.stale.is_empty() {
        s.push_str(&format!(
            "{} stale (`study run` refuses them; `--retrain-stale` retrains them):\n",
            survey.stale.len()
        ));
        for st in &survey.stale {
            s.push_str(&format!("  {}: {}\n", plan.runs[st.run].id, st.differences.join("; ")));
        }
    }
    Ok(s)
}

/// How many runs of a plan stand where, as `rpgc study status` counts them.
#[derive(Default)]
struct Counts {
    /// Done.
    done: usize,
    /// Partial, or done and asked to train further.
    partial: usize,
    /// Not started.
    fresh: usize,
    /// Holding another run than the study asks for.
    stale: usize,
    /// Waiting for their sources.
    waiting: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A study with a swept param, a swept config key and a loaded
    /// victim, planned from its file: each run's train command carries exactly the values its
    /// sweep point and group name, the budget's updates, its own seed and run dir, the
    /// victim's run dir and agent, and `--resume` only when it continues a checkpoint. The
    /// request the identity check plans is the same one ([`super::super::identity::request`]).
    #[test]
    fn each_planned_run_trains_with_what_its_file_says() {
        let tmp = tempfile::tempdir().unwrap();
        let specs = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs");
        let study = format!(
            r#"Study(title: "t", env: "matrix:demo",
    budgets: {{"b": Budget(updates: 7, episodes: 4, config: {{"num_envs": 8}})}},
    runs: [
        Group(name: "sp", spec: "{sp}", seeds: [3]),
        Group(name: "ap", spec: "{ap}", seeds: [3],
              sweep: {{"set.eps": [0.1, 0.2], "config.ent_coef": [0.01]}},
              load: {{"victim": ["sp:p"]}}),
    ])"#,
            sp = specs.join("sp.rpg").display(),
            ap = specs.join("ap_rpg.rpg").display(),
        );
        let file = tmp.path().join("t.ron");
        std::fs::write(&file, study).unwrap();
        let out = tmp.path().join("out");
        let plan = crate::study::plan::plan(&file, "b", Some(&out)).unwrap();
        let ids: Vec<&str> = plan.runs.iter().map(|r| r.id.as_str()).collect();
        assert_eq!(ids.len(), 3, "{ids:?}");
        let sp = plan.runs.iter().position(|r| r.id == "sp-s3").unwrap();
        for (i, run) in plan.runs.iter().enumerate().filter(|(i, _)| *i != sp) {
            let args = train_args(&plan, i, TrainFrom::Scratch);
            let has =
                |flag: &str, value: &str| args.windows(2).any(|w| w[0] == flag && w[1] == value);
            let eps = run.sets.iter().find(|(k, _)| k == "eps").map(|(_, v)| *v).unwrap();
            assert!([0.1, 0.2].contains(&eps), "{:?}", run.sets);
            assert!(has("--set", &format!("eps={eps}")), "{args:?}");
            assert!(has("--seed", "3") && has("--updates", "7"), "{args:?}");
            assert!(has("--env", "matrix:demo"), "{args:?}");
            assert!(has("--out", &run.dir.display().to_string()), "{args:?}");
            assert!(run.dir.starts_with(out.join("runs")), "{}", run.dir.display());
            let victim = format!("victim={}:p", plan.runs[sp].dir.display());
            assert!(has("--load", &victim), "{args:?}");
            assert!(!args.contains(&"--resume".to_string()), "{args:?}");
            let config = plan.config_file(i).unwrap();
            assert!(has("--config", &config.display().to_string()), "{args:?}");
            let text = run.config.to_ron();
            assert!(text.contains("ent_coef: 0.01") && text.contains("num_envs: 8"), "{text}");
            let request = super::super::identity::request(&plan, i);
            assert_eq!((request.seed, request.updates), (Some(3), Some(7)));
            assert_eq!(request.sets, run.sets);
            assert!(train_args(&plan, i, TrainFrom::Checkpoint).contains(&"--resume".into()));
        }
        let points: std::collections::BTreeSet<String> = (plan.runs.iter())
            .filter_map(|r| r.sets.iter().find(|(k, _)| k == "eps"))
            .map(|(_, v)| v.to_string())
            .collect();
        assert_eq!(points.into_iter().collect::<Vec<_>>(), ["0.1", "0.2"]);
    }
}
