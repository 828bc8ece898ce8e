//! `rpgc study run | status | report` as functions (`src/cli/study.rs`'s library calls). The
//! runs are `python -m rpgc train …` processes (the interpreter given), since this process
//! is a Python interpreter, not the `rpgc` binary.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use pyo3::prelude::*;
use rpgc::study::{plan, report, runner};

use crate::errors;

fn planned(path: &Path, budget: &str, out: Option<&Path>) -> PyResult<plan::Plan> {
    plan::plan(path, budget, out).map_err(|e| errors::diagnostic(&e))
}

/// Run every run not yet done, then write the report; returns its path. Ctrl-C kills the
/// runs in progress (each resumes from its checkpoint next time) and raises
/// `KeyboardInterrupt`.
#[pyfunction]
#[pyo3(signature = (path, budget, out, jobs, retrain_stale, python))]
pub fn study_run(
    py: Python<'_>,
    path: PathBuf,
    budget: &str,
    out: Option<PathBuf>,
    jobs: Option<usize>,
    retrain_stale: bool,
    python: PathBuf,
) -> PyResult<String> {
    let plan = planned(&path, budget, out.as_deref())?;
    let jobs = jobs.unwrap_or_else(runner::default_jobs);
    if jobs == 0 {
        return Err(errors::argument("jobs must be positive"));
    }
    let program =
        runner::TrainProgram { program: python, prefix: vec!["-m".into(), "rpgc".into()] };
    let stop = AtomicBool::new(false);
    let mut raised: Option<PyErr> = None;
    let finished = py.detach(|| {
        std::thread::scope(|scope| {
            let worker = scope.spawn(|| {
                let opts = runner::RunnerOptions { jobs, progress: false, retrain_stale };
                runner::run_with(&plan, opts, &program, &stop)
            });
            while !worker.is_finished() {
                std::thread::sleep(Duration::from_millis(100));
                Python::attach(|py| {
                    if let Err(e) = py.check_signals() {
                        raised.get_or_insert(e);
                        stop.store(true, Ordering::Relaxed);
                    }
                });
            }
            worker.join()
        })
    });
    let finished = match finished {
        Ok(r) => r.map_err(|e| errors::diagnostic(&e))?,
        Err(_) => {
            return Err(pyo3::exceptions::PyRuntimeError::new_err("the study thread panicked"))
        }
    };
    if let Some(e) = raised {
        return Err(e);
    }
    if !finished {
        return Err(pyo3::exceptions::PyKeyboardInterrupt::new_err("the study was stopped"));
    }
    let path = py
        .detach(|| report::report(&plan, report::Scope::Finished))
        .map_err(|e| errors::diagnostic(&e))?;
    Ok(path.display().to_string())
}

/// One run of a study and where it stands.
#[pyclass(frozen, get_all, module = "rpgc._native")]
pub struct StudyRun {
    /// The run's id in the study.
    id: String,
    /// The wave it runs in (0 first).
    wave: usize,
    /// `done`, `partial` (will resume) or `not_started`.
    state: &'static str,
    /// Its run dir.
    dir: PathBuf,
}

/// Where a study stands: its runs, the report's path once written, and the table `rpgc
/// study status` prints.
#[pyclass(frozen, get_all, module = "rpgc._native")]
pub struct StudyStatus {
    /// Every run, wave by wave.
    runs: Vec<Py<StudyRun>>,
    /// The report's path, once written.
    report: Option<PathBuf>,
    /// What `rpgc study status` prints.
    text: String,
}

/// Where a study stands, as a [`StudyStatus`].
#[pyfunction]
#[pyo3(signature = (path, budget, out))]
pub fn study_status(
    py: Python<'_>,
    path: PathBuf,
    budget: &str,
    out: Option<PathBuf>,
) -> PyResult<StudyStatus> {
    let plan = planned(&path, budget, out.as_deref())?;
    let mut runs = Vec::new();
    for (w, wave) in plan.waves.iter().enumerate() {
        for &i in wave {
            let state = match runner::state(&plan, i) {
                runner::RunState::Done => "done",
                runner::RunState::Partial => "partial",
                runner::RunState::Fresh => "not_started",
            };
            let run = &plan.runs[i];
            let run = StudyRun { id: run.id.clone(), wave: w, state, dir: run.dir.clone() };
            runs.push(Py::new(py, run)?);
        }
    }
    let report = plan.report_path();
    Ok(StudyStatus {
        runs,
        report: report.is_file().then_some(report),
        text: runner::status(&plan).map_err(|e| errors::diagnostic(&e))?,
    })
}

/// Evaluate a finished study (with `partial`, the study so far: `rpgc study report
/// --partial`) and write its report; returns the report's path.
#[pyfunction]
#[pyo3(signature = (path, budget, out, partial = false))]
pub fn study_report(
    py: Python<'_>,
    path: PathBuf,
    budget: &str,
    out: Option<PathBuf>,
    partial: bool,
) -> PyResult<String> {
    let plan = planned(&path, budget, out.as_deref())?;
    let scope = if partial { report::Scope::SoFar } else { report::Scope::Finished };
    let path = py.detach(|| report::report(&plan, scope)).map_err(|e| errors::diagnostic(&e))?;
    Ok(path.display().to_string())
}
