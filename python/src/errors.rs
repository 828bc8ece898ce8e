//! Library errors as Python exceptions: every error is an instance of a class of
//! `rpgc.errors` carrying the message, the diagnostic code (`rpgc::train::config`, `E0101`,
//! …), the help and, for specs, every diagnostic as the JSON of `rpgc check --format json`.

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;
use rpgc::compile::LangError;
use rpgc::diag::Code;
use rpgc::run::PlanError;

/// One class of `rpgc.errors`, imported on its first use and kept: the classes are defined
/// in Python (their constructors parse the diagnostics), so they are looked up, once.
struct Class {
    name: &'static str,
    cell: PyOnceLock<Py<PyType>>,
}

impl Class {
    const fn new(name: &'static str) -> Self {
        Self { name, cell: PyOnceLock::new() }
    }
}

static RPGC_ERROR: Class = Class::new("RpgcError");
static SPEC_ERROR: Class = Class::new("SpecError");
static ARGUMENT_ERROR: Class = Class::new("ArgumentError");

/// An instance of `rpgc.errors.<class>(message, code, help, diagnostics_json)` as a `PyErr`.
fn raise(
    class: &Class,
    message: String,
    code: Option<String>,
    help: Option<String>,
    diagnostics: Option<String>,
) -> PyErr {
    Python::attach(|py| {
        let made = class
            .cell
            .import(py, "rpgc.errors", class.name)
            .and_then(|c| c.call1((message, code, help, diagnostics)));
        match made {
            Ok(instance) => PyErr::from_value(instance),
            Err(e) => e,
        }
    })
}

/// Any library error: its message, code and help.
pub fn diagnostic(e: &dyn miette::Diagnostic) -> PyErr {
    let code = e.code().map(|c| c.to_string());
    let help = e.help().map(|h| h.to_string());
    raise(&RPGC_ERROR, e.to_string(), code, help, None)
}

/// A spec with errors: `rpgc.errors.SpecError` with every diagnostic.
pub fn spec(e: &LangError) -> PyErr {
    let first = e.problems.iter().find(|p| p.is_error()).or(e.problems.first());
    let code = first.map(|p| p.code.to_string());
    let help = first.and_then(|p| p.help.clone());
    let json = serde_json::to_string(&e.to_json()).unwrap_or_default();
    let message = match first {
        Some(p) => format!("{}: {}", e.summary(), p.message),
        None => e.summary(),
    };
    raise(&SPEC_ERROR, message, code, help, Some(json))
}

/// A planning error: a bad spec as [`spec`], anything else as [`diagnostic`].
pub fn plan(e: &PlanError) -> PyErr {
    match e {
        PlanError::Lang(lang) => spec(lang),
        other => diagnostic(other),
    }
}

/// `sets` checked as `--set` checks each param ([`rpgc::compile::check_set`]).
pub fn sets(sets: Vec<(String, f64)>) -> PyResult<Vec<(String, f64)>> {
    for (name, value) in &sets {
        rpgc::compile::check_set(name, *value).map_err(argument)?;
    }
    Ok(sets)
}

/// A bad argument of a binding's own (shapes, ranges): `rpgc.errors.ArgumentError`, also a
/// `ValueError`, with code `rpgc::python::argument`.
pub fn argument(message: impl Into<String>) -> PyErr {
    invalid(Code::PythonArgument.as_str(), message)
}

/// A bad argument with a code of its own (`rpgc::python::action`, …): `ArgumentError`.
pub fn invalid(code: &str, message: impl Into<String>) -> PyErr {
    raise(&ARGUMENT_ERROR, message.into(), Some(code.to_string()), None, None)
}
