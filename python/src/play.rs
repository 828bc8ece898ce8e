//! Environments, trained policies and cross-play from Python: [`Env`] wraps
//! [`rpgc::env::make`]'s vectorized env, [`Policy`] wraps [`rpgc::view::Policy::load`] (the
//! policy `rpgc play` runs), and [`eval`] is `rpgc eval`'s [`rpgc::eval::cross_play`].

use std::path::PathBuf;
use std::sync::Mutex;

use ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rpgc::env::{self, EnvOptions, VecEnv, NUM_AGENTS};
use rpgc::run::AgentSource;
use rpgc::view::{self, Mode};

use crate::errors;

/// `num_envs` parallel games of one env variant, stepped together.
#[pyclass(module = "rpgc._native")]
pub struct Env {
    inner: Mutex<Box<dyn VecEnv>>,
    spec: env::EnvSpec,
    num_envs: usize,
}

/// Observations `[B, 2, obs_dim]` and legal masks `[B, 2, actions]` of the env's last call.
type Views<'py> = (Bound<'py, PyArray3<f32>>, Bound<'py, PyArray3<bool>>);

#[pymethods]
impl Env {
    #[new]
    #[pyo3(signature = (name, num_envs, seed, options))]
    fn new(name: &str, num_envs: usize, seed: u64, options: EnvOptions) -> PyResult<Self> {
        if num_envs == 0 {
            return Err(errors::argument("num_envs must be positive"));
        }
        let inner =
            env::make(name, num_envs, seed, &options).map_err(|e| errors::diagnostic(&e))?;
        let spec = inner.spec().clone();
        Ok(Env { inner: Mutex::new(inner), spec, num_envs })
    }

    /// The registry entry as JSON.
    fn spec_json(&self) -> String {
        serde_json::to_string(&self.spec).unwrap_or_default()
    }

    /// Parallel games.
    #[getter]
    fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// Reset every game: observations and legal masks.
    fn reset<'py>(&self, py: Python<'py>) -> PyResult<Views<'py>> {
        let mut guard = self.lock()?;
        let env: &mut dyn VecEnv = &mut **guard;
        let batch = py.detach(|| env.reset().clone());
        Ok((batch.obs.into_pyarray(py), batch.legal.into_pyarray(py)))
    }

    /// Step every game with `actions` `[B, 2]` (each legal in the current state): the new
    /// observations and legal masks, rewards `[B, 2]`, shaping rewards `[B, 2]` and dones
    /// `[B]`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actions: PyReadonlyArray2<'py, i64>,
    ) -> PyResult<(
        Bound<'py, PyArray3<f32>>,
        Bound<'py, PyArray3<bool>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let actions = actions.as_array();
        if actions.dim() != (self.num_envs, NUM_AGENTS) {
            return Err(errors::argument(format!(
                "actions must have shape ({}, {NUM_AGENTS}), got {:?}",
                self.num_envs,
                actions.dim()
            )));
        }
        let mut guard = self.lock()?;
        let env: &mut dyn VecEnv = &mut **guard;
        let legal = &env.batch().legal;
        let n = self.spec.num_actions;
        let mut flat = Vec::with_capacity(actions.len());
        for ((b, seat), &a) in actions.indexed_iter() {
            if a < 0 || a as usize >= n {
                return Err(errors::invalid(
                    "rpgc::env::action",
                    format!("env {b}, seat {seat}: action {a} is out of range (0..{n})"),
                ));
            }
            if !legal[[b, seat, a as usize]] {
                return Err(errors::invalid(
                    "rpgc::env::action",
                    format!("env {b}, seat {seat}: action {a} is illegal in that state"),
                ));
            }
            flat.push(a as u32);
        }
        let batch = py.detach(|| env.step(&flat).clone());
        Ok((
            batch.obs.into_pyarray(py),
            batch.legal.into_pyarray(py),
            batch.reward.into_pyarray(py),
            batch.shaped_reward.into_pyarray(py),
            batch.done.into_pyarray(py),
        ))
    }

    /// An ASCII picture of game `index`.
    fn render(&self, index: usize) -> PyResult<String> {
        if index >= self.num_envs {
            return Err(errors::argument(format!(
                "index {index} is out of range (0..{})",
                self.num_envs
            )));
        }
        Ok(self.lock()?.render(index))
    }
}

impl Env {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, Box<dyn VecEnv>>> {
        self.inner.lock().map_err(|_| {
            pyo3::exceptions::PyRuntimeError::new_err("the env is poisoned by a panic")
        })
    }
}

/// One agent's policy network read from a run dir.
#[pyclass(module = "rpgc._native", frozen)]
pub struct Policy {
    inner: view::Policy,
}

#[pymethods]
impl Policy {
    #[new]
    fn new(py: Python<'_>, dir: PathBuf, name: String) -> PyResult<Self> {
        let inner = py
            .detach(|| {
                view::Policy::load(&AgentSource { run: dir, agent: Some(name) }, Mode::Sample)
            })
            .map_err(|e| errors::diagnostic(&e))?;
        Ok(Policy { inner })
    }

    /// `run/agent`.
    #[getter]
    fn label(&self) -> String {
        self.inner.label.clone()
    }

    /// The env it was trained on.
    #[getter]
    fn env(&self) -> String {
        self.inner.env.clone()
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Action count.
    #[getter]
    fn num_actions(&self) -> usize {
        self.inner.num_actions()
    }

    /// Action probabilities `[n, actions]` of `obs` `[n, obs_dim]` under `legal`
    /// `[n, actions]`.
    fn probs<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        legal: PyReadonlyArray2<'py, bool>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        Ok(self.probs_of(&obs, &legal)?.into_pyarray(py))
    }

    /// One action per row: the most probable legal one (`greedy`) or a draw seeded `seed`.
    fn act<'py>(
        &self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        legal: PyReadonlyArray2<'py, bool>,
        greedy: bool,
        seed: u64,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let probs = self.probs_of(&obs, &legal)?;
        let legal = legal.as_array();
        let mode = if greedy { Mode::Greedy } else { Mode::Sample };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut actions = Array1::zeros(probs.nrows());
        for (i, (p, l)) in probs.rows().into_iter().zip(legal.rows()).enumerate() {
            let (p, l) = (p.to_vec(), l.to_vec());
            let picked = view::agent::choose(&p, &l, mode, &mut rng)
                .map_err(|e| errors::invalid("rpgc::python::action", format!("row {i}: {e}")))?;
            let a = picked.ok_or_else(|| {
                errors::invalid("rpgc::python::action", format!("row {i} has no legal action"))
            })?;
            actions[i] = a as i64;
        }
        Ok(actions.into_pyarray(py))
    }
}

impl Policy {
    fn probs_of(
        &self,
        obs: &PyReadonlyArray2<'_, f32>,
        legal: &PyReadonlyArray2<'_, bool>,
    ) -> PyResult<Array2<f32>> {
        let (obs, legal) = (obs.as_array(), legal.as_array());
        if let Some(row) = legal.rows().into_iter().position(|r| !r.iter().any(|&l| l)) {
            return Err(errors::argument(format!("legal mask row {row} has no legal action")));
        }
        self.inner.probs_rows(obs, legal).map_err(|e| errors::diagnostic(&e))
    }
}

/// `rpgc eval`'s cross-play of the kept agents of `runs`: one dict per row of its CSV.
#[pyfunction]
pub fn eval<'py>(
    py: Python<'py>,
    runs: Vec<PathBuf>,
    episodes: usize,
    seed: u64,
    max_memory_gib: f32,
) -> PyResult<Vec<Bound<'py, PyDict>>> {
    if episodes == 0 {
        return Err(errors::argument("episodes must be positive"));
    }
    if runs.is_empty() {
        return Err(errors::argument("give at least one run dir"));
    }
    py.detach(|| rpgc::run::plan::check_eval(&runs[0], episodes, max_memory_gib))
        .map_err(|e| errors::plan(&e))?;
    let grid = py
        .detach(|| rpgc::eval::cross_play(&runs, episodes, seed))
        .map_err(|e| errors::diagnostic(&e))?;
    let mut rows = Vec::with_capacity(grid.cells.len());
    for c in &grid.cells {
        let row = PyDict::new(py);
        row.set_item("env", &c.env)?;
        row.set_item("row_run", &c.row_run)?;
        row.set_item("row_agent", &c.row_agent)?;
        row.set_item("col_run", &c.col_run)?;
        row.set_item("col_agent", &c.col_agent)?;
        row.set_item("seating", c.seating.as_str())?;
        row.set_item("metric", c.metric.as_str())?;
        row.set_item("mean", c.mean)?;
        row.set_item("stderr", c.stderr)?;
        row.set_item("ci_low", c.ci_low)?;
        row.set_item("ci_high", c.ci_high)?;
        row.set_item("episodes", c.episodes)?;
        row.set_item("eval_seed", c.eval_seed)?;
        rows.push(row);
    }
    Ok(rows)
}
