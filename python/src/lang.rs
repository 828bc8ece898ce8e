//! `rpgc check | compile | graph | rationalize` as functions: the same library calls as
//! `src/cli/lang.rs`, returning the text the command line prints (JSON where it prints JSON).
//! A spec is a file (`path`) or text (`source`, named `name` in diagnostics).

use std::path::Path;

use pyo3::prelude::*;
use rpgc::compile::{analyze, check_source, rationalize_source, read_source, schedule, LangError};
use rpgc::graph::render::{to_dot, to_json};

use crate::errors;

/// A spec's name for diagnostics and its text, or the unreadable file's diagnostics.
fn load(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
) -> Result<(String, String), LangError> {
    match (path, source) {
        (Some(p), _) => Ok((Path::new(p).display().to_string(), read_source(Path::new(p))?)),
        (None, Some(src)) => Ok((name.to_string(), src)),
        (None, None) => Ok((name.to_string(), String::new())),
    }
}

/// `rpgc check --format json`'s entry of one spec: every diagnostic, errors and warnings.
#[pyfunction]
#[pyo3(signature = (path, source, name, sets))]
pub fn check(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
    sets: Vec<(String, f64)>,
) -> PyResult<String> {
    let sets = errors::sets(sets)?;
    let err = match load(path, source, name) {
        Ok((file, src)) => {
            let (_, problems) = analyze(&src, &sets);
            LangError::new(&file, &src, problems)
        }
        Err(e) => e,
    };
    Ok(serde_json::to_string(&err.to_json()).unwrap_or_default())
}

/// The checked graph of a spec, or `SpecError`.
fn checked(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
    sets: &[(String, f64)],
) -> PyResult<rpgc::compile::Checked> {
    let (file, src) = load(path, source, name).map_err(|e| errors::spec(&e))?;
    check_source(&file, &src, sets).map_err(|e| errors::spec(&e))
}

/// `rpgc compile --format json`: the schedule as JSON.
#[pyfunction]
#[pyo3(signature = (path, source, name, sets))]
pub fn compile(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
    sets: Vec<(String, f64)>,
) -> PyResult<String> {
    let c = checked(path, source, name, &errors::sets(sets)?)?;
    serde_json::to_string(&schedule(&c.algorithm)).map_err(|e| {
        errors::invalid("rpgc::python::json", format!("cannot print the schedule: {e}"))
    })
}

/// `rpgc graph --format json|dot`: JSON text or Graphviz dot.
#[pyfunction]
#[pyo3(signature = (path, source, name, sets, dot))]
pub fn graph(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
    sets: Vec<(String, f64)>,
    dot: bool,
) -> PyResult<String> {
    let c = checked(path, source, name, &errors::sets(sets)?)?;
    Ok(if dot {
        to_dot(&c.algorithm)
    } else {
        serde_json::to_string(&to_json(&c.algorithm)).unwrap_or_default()
    })
}

/// `rpgc rationalize --eps EPS`: the rationalized spec text.
#[pyfunction]
#[pyo3(signature = (path, source, name, sets, eps))]
pub fn rationalize(
    path: Option<&str>,
    source: Option<String>,
    name: &str,
    sets: Vec<(String, f64)>,
    eps: f64,
) -> PyResult<String> {
    if !(eps.is_finite() && (0.0..1.0).contains(&eps)) {
        return Err(errors::argument(format!("eps must be a number in [0, 1), got {eps}")));
    }
    let sets = errors::sets(sets)?;
    let (file, src) = load(path, source, name).map_err(|e| errors::spec(&e))?;
    rationalize_source(&file, &src, &sets, eps).map_err(|e| errors::spec(&e))
}
