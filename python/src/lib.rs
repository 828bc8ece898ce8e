//! `rpgc._native`: the compiled half of the Python package `rpgc`. Each function calls one
//! entry point of the `rpgc` library, the ones the command line calls, and hands back plain
//! data (JSON text the Python half parses, strings, numpy arrays); the Python half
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
    let code = py.detach(|| rpgc::cli::main_with_args(args));
    (0..=u8::MAX).find(|&k| std::process::ExitCode::from(k) == code).unwrap_or(1)
}

/// The module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add_function(wrap_pyfunction!(lang::check, m)?)?;
    m.add_function(wrap_pyfunction!(lang::compile, m)?)?;
    m.add_function(wrap_pyfunction!(lang::graph, m)?)?;
    m.add_function(wrap_pyfunction!(lang::rationalize, m)?)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::checkpoint_manifest, m)?)?;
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
