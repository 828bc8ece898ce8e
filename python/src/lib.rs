//! `rpgc._native`: the compiled half of the Python package `rpgc`. Each function calls one
//! entry point of the `rpgc` library, the ones the command line calls, and hands back typed
//! values (classes with attributes, strings, numpy arrays; JSON text only for documents the
//! CLI prints as JSON); the Python half
//! (`python/rpgc/`) shapes it into the documented API. Errors become the exceptions of
//! `rpgc.errors`, carrying the library's diagnostic code.

mod errors;
mod lang;
mod play;
mod run;
mod study;
mod train;

use pyo3::prelude::*;

/// Run rpgc's command line on `args` (the program name first) and return its exit status:
/// `python -m rpgc …`, which the study runner also launches for each run.
#[pyfunction]
fn cli_main(py: Python<'_>, args: Vec<String>) -> u8 {
    py.detach(|| rpgc::cli::main_with_args(args)).code()
}

/// The module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("ARGUMENT_CODE", rpgc::diag::Code::PythonArgument.as_str())?;
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add_function(wrap_pyfunction!(lang::check, m)?)?;
    m.add_function(wrap_pyfunction!(lang::compile, m)?)?;
    m.add_function(wrap_pyfunction!(lang::graph, m)?)?;
    m.add_function(wrap_pyfunction!(lang::rationalize, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::checkpoint_manifest, m)?)?;
    m.add_class::<train::TrainRequest>()?;
    m.add_class::<train::TrainReport>()?;
    m.add_class::<train::CheckpointSummary>()?;
    m.add_class::<study::StudyStatus>()?;
    m.add_class::<study::StudyRun>()?;
    m.add_function(wrap_pyfunction!(run::run_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(run::run_summary, m)?)?;
    m.add_function(wrap_pyfunction!(play::eval, m)?)?;
    m.add_class::<play::Env>()?;
    m.add_class::<play::Policy>()?;
    m.add_function(wrap_pyfunction!(study::study_run, m)?)?;
    m.add_function(wrap_pyfunction!(study::study_status, m)?)?;
    m.add_function(wrap_pyfunction!(study::study_report, m)?)?;
    Ok(())
}
