//! The report of a study, in three phases. `measure` reads the finished runs and computes
//! what needs computing: the evaluations (cached as long CSVs under `eval/`, each under a hash
//! of its inputs), a uniform-random pair per env evaluated the same way, and the episodes the
//! figures show. `model` is a pure function of that data: the verdict of each of the
//! paper's claims the study states ([`super::claims`]), the paper's tables filled with
//! measured numbers beside the paper's (each seed's value below five seeds, the mean with its
//! 95% bootstrap interval over seeds from five) and what every figure shows. Last, the texts
//! are formatted (`render`: `report.md`, `claims.json`, `csv/training.csv.gz`) and the
//! figures drawn (`draw`: SVG and PNG, GIFs) from the model, and written.

mod data;
pub(crate) mod doc;
mod draw;
mod measure;
mod model;
mod render;

use std::path::PathBuf;

use super::plan::Plan;
use super::{write_output, StudyError};

pub use self::model::ClaimsFile;

/// What a report covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// The finished study: every run done (`study report`).
    Finished,
    /// The study so far (`study report --partial`): every run started, each unfinished one
    /// read at its latest checkpoint (its evaluations, its records up to that update), and the
    /// report says which at its top and in `claims.json`.
    SoFar,
}

/// A run a partial report reads before it finished.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct UnfinishedRun {
    /// The run's id.
    pub run: String,
    /// The updates of the checkpoint the report read.
    pub trained: usize,
    /// The updates the study asks of it.
    pub updates: usize,
}

/// Run (or read back) every evaluation and write the report; returns `report.md`'s path.
///
/// # Errors
/// Missing runs (the study has not finished; with [`Scope::SoFar`], a run not started),
/// unreadable run dirs, unwritable outputs.
pub fn report(plan: &Plan, scope: Scope) -> Result<PathBuf, StudyError> {
    let data = measure::measure(plan, scope)?;
    let report = model::model(&data);
    let texts = render::texts(&report);
    // Gzipped: the matrix study's is 40 MB as text, 3 MB so, and readers (pandas, zcat)
    // open it as it is.
    let training = crate::io::gzip(texts.training.as_bytes());
    write_output(&plan.out.join("csv").join("training.csv.gz"), &training)?;
    write_output(&plan.out.join("claims.json"), texts.claims.as_bytes())?;
    draw::figures(&plan.out, &report.drawings)?;
    // Last: a report.md beside its figures says they are complete.
    let path = plan.report_path();
    write_output(&path, texts.markdown.as_bytes())?;
    Ok(path)
}
