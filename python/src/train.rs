//! `rpgc train` as a function: the same [`rpgc::run::plan`] and run as `src/cli/train.rs`,
//! on a thread of its own while the calling thread waits without the GIL, hands each
//! finished update to a Python callback (the progress bar) and watches for Ctrl-C, which
//! stops the run at the next update boundary with its checkpoint written.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::time::Duration;

use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;
use rpgc::run::{AgentSource, Checkpoint, Dir, FixedLoad, Flow, PlanRequest, Progress, RunError};
use rpgc::train::{AgentRole, ConfigFile, TrainError};

use crate::errors;

/// What the training thread tells the waiting one after each update.
struct Update {
    done: usize,
    total: usize,
    returns: Vec<(String, [f32; 2])>,
}

/// What a finished `train` reports (the library's `TrainReport`, as Python attributes).
#[pyclass(frozen, get_all, module = "rpgc._native")]
pub struct TrainReport {
    /// The spec's `algorithm` name.
    algorithm: String,
    /// Updates done.
    updates: usize,
    /// Matrix games: every agent's policy in both seats (`{agent: [seat 0's, seat 1's]}`).
    policies: BTreeMap<String, Vec<Vec<f32>>>,
    /// The run dir.
    dir: PathBuf,
    /// Wall-clock seconds of the training.
    seconds: f64,
    /// Whether the run stopped before its last update.
    stopped: bool,
}

/// A run dir's verified checkpoint: its hash and the manifest fields the Python half reads.
#[pyclass(frozen, get_all, module = "rpgc._native")]
pub struct CheckpointSummary {
    /// The checkpoint's content hash.
    sha256: String,
    /// The spec's `algorithm` name.
    algorithm: String,
    /// The env it was trained on.
    env: String,
    /// Updates done when it was written.
    update: usize,
    /// Every agent, in schedule order: `(name, role)`, the role as the manifest spells it.
    agents: Vec<(String, String)>,
}

/// Train a spec; returns its [`TrainReport`]. `config_json` holds config keys as JSON (a `ConfigFile`), or
/// `config_path` names a RON config file.
#[pyfunction]
#[pyo3(signature = (
    spec, env, config_json, config_path, updates, seed, out, lookahead, sets, loads, resume,
    force, on_update
))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    spec: PathBuf,
    env: String,
    config_json: Option<String>,
    config_path: Option<PathBuf>,
    updates: Option<usize>,
    seed: Option<u64>,
    out: Option<PathBuf>,
    lookahead: Option<usize>,
    sets: Vec<(String, f64)>,
    loads: Vec<(String, String)>,
    resume: bool,
    force: bool,
    on_update: Option<Py<PyAny>>,
) -> PyResult<TrainReport> {
    let loads = loads
        .into_iter()
        .map(|(agent, source)| match source.parse::<AgentSource>() {
            Ok(source) => Ok(FixedLoad::new(agent, source)),
            Err(e) => Err(errors::argument(format!("loads[{agent:?}]: {e}"))),
        })
        .collect::<PyResult<Vec<_>>>()?;
    let request = PlanRequest {
        spec,
        sets,
        env,
        config: config_path,
        lookahead,
        updates,
        seed,
        out,
        loads,
        resume,
        force,
        cfgs: Vec::new(),
    };
    let planned = py.detach(|| match config_json {
        Some(text) => serde_json::from_str::<ConfigFile>(&text)
            .map_err(|e| {
                rpgc::run::PlanError::Run(RunError::Train(TrainError::Config(e.to_string())))
            })
            .and_then(|file| rpgc::run::plan_with_config(&request, Some(file))),
        None => rpgc::run::plan(&request),
    });
    let plan = planned.map_err(|e| errors::plan(&e))?;
    let stop = AtomicBool::new(false);
    let mut raised: Option<PyErr> = None;
    let (tx, rx) = mpsc::channel::<Update>();
    let result = py.detach(|| {
        let rx = rx; // moved in: a receiver is not shared between threads
        std::thread::scope(|scope| {
            let stop = &stop;
            let worker = scope.spawn(move || {
                let mut observer = |p: Progress<'_>| {
                    // Python names a series by its label.
                    let returns =
                        (p.metrics.returns.iter()).map(|(key, r)| (key.to_string(), *r)).collect();
                    let _ = tx.send(Update { done: p.done, total: p.total, returns });
                    if stop.load(Ordering::Relaxed) {
                        Flow::Stop
                    } else {
                        Flow::Continue
                    }
                };
                plan.run_observed(&mut observer)
            });
            loop {
                let message = rx.recv_timeout(Duration::from_millis(100));
                if let Err(RecvTimeoutError::Disconnected) = message {
                    break;
                }
                Python::attach(|py| {
                    if let (Ok(u), Some(callback)) = (&message, &on_update) {
                        if raised.is_none() {
                            if let Err(e) = callback.call1(py, (u.done, u.total, u.returns.clone()))
                            {
                                raised = Some(e);
                                stop.store(true, Ordering::Relaxed);
                            }
                        }
                    }
                    if let Err(e) = py.check_signals() {
                        raised.get_or_insert(e);
                        stop.store(true, Ordering::Relaxed);
                    }
                });
            }
            worker.join()
        })
    });
    let report = match result {
        Ok(r) => r.map_err(|e| errors::diagnostic(&e))?,
        Err(_) => {
            return Err(pyo3::exceptions::PyRuntimeError::new_err("the training thread panicked"))
        }
    };
    if report.stopped {
        let dir = report.dir.display();
        let why = format!(
            "training stopped after update {} of the run in {dir}; its checkpoint is kept \
             (continue it with rpgc.train(..., out={dir:?}, resume=True))",
            report.updates
        );
        return Err(match raised {
            Some(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => {
                PyKeyboardInterrupt::new_err(why)
            }
            Some(e) => e,
            None => PyKeyboardInterrupt::new_err(why),
        });
    }
    if let Some(e) = raised {
        // The callback failed on the last update: the run finished all the same.
        return Err(e);
    }
    Ok(TrainReport {
        algorithm: report.algorithm,
        updates: report.updates,
        policies: report.policies.into_iter().map(|(k, v)| (k, v.to_vec())).collect(),
        dir: report.dir,
        seconds: report.seconds,
        stopped: report.stopped,
    })
}

/// The verified checkpoint of run dir `dir`, as a [`CheckpointSummary`].
#[pyfunction]
pub fn checkpoint_manifest(py: Python<'_>, dir: PathBuf) -> PyResult<CheckpointSummary> {
    let ck = py.detach(|| Checkpoint::read(&Dir::new(dir))).map_err(|e| errors::diagnostic(&e))?;
    let agents = ck
        .manifest
        .agents
        .iter()
        .map(|a| {
            let role = match a.role {
                AgentRole::Base => "base",
                AgentRole::Manipulator => "manipulator",
                AgentRole::Fixed => "fixed",
            };
            (a.name.clone(), role.to_string())
        })
        .collect();
    Ok(CheckpointSummary {
        sha256: ck.sha256,
        algorithm: ck.manifest.algorithm,
        env: ck.manifest.env,
        update: ck.manifest.update,
        agents,
    })
}
