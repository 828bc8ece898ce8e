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
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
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

/// One `rpgc train` request, checked once where Python makes it: the spec, env and flags
/// of [`PlanRequest`], and a config dict read key by key as `--cfg KEY=VALUE` reads its
/// value, or the path of a RON config file.
#[pyclass(frozen, module = "rpgc._native")]
pub struct TrainRequest {
    request: PlanRequest,
    config: Option<ConfigFile>,
}

#[pymethods]
impl TrainRequest {
    #[new]
    #[pyo3(signature = (
        spec, env, *, config=None, config_path=None, updates=None, seed=None, out=None,
        lookahead=None, sets=Vec::new(), loads=Vec::new(), resume=false, force=false
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        spec: PathBuf,
        env: String,
        config: Option<Bound<'_, PyDict>>,
        config_path: Option<PathBuf>,
        updates: Option<usize>,
        seed: Option<u64>,
        out: Option<PathBuf>,
        lookahead: Option<usize>,
        sets: Vec<(String, f64)>,
        loads: Vec<(String, String)>,
        resume: bool,
        force: bool,
    ) -> PyResult<Self> {
        if resume && force {
            return Err(errors::argument(
                "resume and force exclude each other: resume continues the run in out, force \
                 moves it aside to start afresh",
            ));
        }
        let loads = loads
            .into_iter()
            .map(|(agent, source)| match source.parse::<AgentSource>() {
                Ok(source) => Ok(FixedLoad::new(agent, source)),
                Err(e) => Err(errors::argument(format!("loads[{agent:?}]: {e}"))),
            })
            .collect::<PyResult<Vec<_>>>()?;
        let sets = errors::sets(sets)?;
        let config = config.map(|dict| config_of(&dict)).transpose()?;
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
        Ok(TrainRequest { request, config })
    }
}

/// A config dict as the config it sets: each key read as `--cfg KEY=VALUE` reads it, its
/// value written as RON ([`ron_value`]), so a dict trains exactly as the same RON file; a
/// `None` value leaves its key unset.
fn config_of(dict: &Bound<'_, PyDict>) -> PyResult<ConfigFile> {
    let mut config = ConfigFile::default();
    for (key, value) in dict.iter() {
        let key: String = key.extract().map_err(|_| errors::argument("config keys are names"))?;
        if value.is_none() {
            continue;
        }
        let text = ron_value(&value).map_err(|why| {
            errors::argument(format!("config[{key:?}]: {why} (numbers, booleans, names, lists)"))
        })?;
        let one = ConfigFile::from_key_value(&key, &text).map_err(|e| {
            let reason = match e {
                TrainError::File { reason, .. } => reason,
                other => other.to_string(),
            };
            let e = TrainError::Config { field: format!("config[{key:?}]"), why: reason };
            errors::plan(&rpgc::run::PlanError::Run(RunError::Train(e)))
        })?;
        config = config.overlay(one);
    }
    Ok(config)
}

/// A Python config value as RON text: a bool, int or float as its literal, a `str` as a
/// bare name (an enum variant such as `adam`; no config key takes text), a list or tuple as
/// a list, a dict (`env_options`) as a map.
fn ron_value(value: &Bound<'_, PyAny>) -> Result<String, String> {
    if let Ok(b) = value.cast::<PyBool>() {
        return Ok(b.is_true().to_string());
    }
    if let Ok(i) = value.cast::<PyInt>() {
        return i.extract::<i128>().map(|i| i.to_string()).map_err(|e| e.to_string());
    }
    if let Ok(x) = value.cast::<PyFloat>() {
        // Debug writes the shortest text that reads back to the same f64, always with a
        // point or an exponent, as RON's floats are written.
        return Ok(format!("{:?}", x.value()));
    }
    if let Ok(text) = value.cast::<PyString>() {
        let name = text.to_string();
        let bare = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        return if bare { Ok(name) } else { Err(format!("{name:?} is not a name")) };
    }
    if let Ok(dict) = value.cast::<PyDict>() {
        let mut entries = Vec::new();
        for (k, v) in dict.iter() {
            let k: String = k.extract().map_err(|_| "map keys are names".to_string())?;
            entries.push(format!("{k:?}: {}", ron_value(&v)?));
        }
        return Ok(format!("{{{}}}", entries.join(", ")));
    }
    if value.cast::<PyList>().is_ok() || value.cast::<PyTuple>().is_ok() {
        let items: Vec<String> = value
            .try_iter()
            .map_err(|e| e.to_string())?
            .map(|v| v.map_err(|e| e.to_string()).and_then(|v| ron_value(&v)))
            .collect::<Result<_, _>>()?;
        return Ok(format!("[{}]", items.join(", ")));
    }
    Err(format!(
        "a {} is not a config value",
        value.get_type().name().map_or("value".into(), |n| n.to_string())
    ))
}

/// Train as `request` says; returns its [`TrainReport`]. `on_update(done, total, returns)`
/// is called after each update, `returns` as `[(series label, [seat 0, seat 1])]`.
#[pyfunction]
#[pyo3(signature = (request, on_update))]
pub fn train(
    py: Python<'_>,
    request: &TrainRequest,
    on_update: Option<Py<PyAny>>,
) -> PyResult<TrainReport> {
    let planned = py.detach(|| match &request.config {
        Some(file) => rpgc::run::plan_with_config(&request.request, Some(file.clone())),
        None => rpgc::run::plan(&request.request),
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
