//! A run dir's files for the Python half, read through [`rpgc::run::Dir`] (the one place
//! that knows their names) and handed over as JSON text.

use std::path::PathBuf;

use pyo3::prelude::*;
use rpgc::run::Dir;

use crate::errors;

/// Every update's record of run dir `dir`, as a JSON array (of a published run, the parts
/// it keeps: returns, manipulator steps, recorded policies).
#[pyfunction]
pub fn run_metrics(py: Python<'_>, dir: PathBuf) -> PyResult<String> {
    let records = py.detach(|| Dir::new(dir).metric_records());
    let records = records.map_err(|e| errors::diagnostic(&e))?;
    // Each record as the file spells it: a parse to f64 and back may move a long decimal's
    // last digit.
    let texts: Vec<&str> = records.iter().map(|r| r.get()).collect();
    Ok(format!("[{}]", texts.join(",")))
}

/// The summary of run dir `dir` as JSON, or `None` when it has none (the run has not
/// finished).
#[pyfunction]
pub fn run_summary(py: Python<'_>, dir: PathBuf) -> PyResult<Option<String>> {
    let run = Dir::new(dir);
    if !run.has_summary() {
        return Ok(None);
    }
    let text = py.detach(|| run.summary_text()).map_err(|e| errors::diagnostic(&e))?;
    Ok(Some(text))
}
