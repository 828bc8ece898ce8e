//! Run a study from code: plan a shipped study at a budget, run every run, write the report
//! and read its claims' verdicts back as data.
//!
//! ```text
//! cargo build --release && cargo run --release --example study_from_code -- [STUDY] [BUDGET] [OUT]
//! ```
//!
//! The defaults are `studies/matrix.ron`, `smoke` and `runs/study-from-code`. Each run is an
//! `rpgc train` process, as with `rpgc study run`: the `rpgc` binary is `$RPGC` when set,
//! else `release/rpgc` of cargo's target dir (`$CARGO_TARGET_DIR`, else `target`). A second call resumes what the first left unfinished and
//! reuses what it finished.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use rpgc::study::report::{report, ClaimsFile, Scope};
use rpgc::study::runner::{self, RunnerOptions, TrainProgram};
use rpgc::study::{plan, StudyError};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let study = PathBuf::from(args.next().unwrap_or_else(|| "studies/matrix.ron".into()));
    let budget = args.next().unwrap_or_else(|| "smoke".into());
    let out = PathBuf::from(args.next().unwrap_or_else(|| "runs/study-from-code".into()));
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| "target".into(), PathBuf::from);
    let rpgc = std::env::var_os("RPGC").map_or_else(|| target.join("release/rpgc"), PathBuf::from);

    // The plan is every run the study file asks for at this budget, in waves: a run that
    // loads another run's agent waits for it.
    let plan = plan::plan(&study, &budget, Some(&out))?;
    println!(
        "{}: {} runs in {} waves into {}",
        study.display(),
        plan.runs.len(),
        plan.waves.len(),
        out.display()
    );

    let program = TrainProgram { program: rpgc, prefix: Vec::new() };
    let options =
        RunnerOptions { jobs: runner::default_jobs(), progress: true, retrain_stale: false };
    let never_stop = AtomicBool::new(false);
    runner::run_with(&plan, options, &program, &never_stop)?;

    // The report evaluates every pair the study names (cached by content), writes report.md
    // with its figures, and claims.json with each claim's verdict and per-seed figures.
    let report_md = report(&plan, Scope::Finished)?;
    let claims_json = report_md.with_file_name("claims.json");
    let text =
        std::fs::read_to_string(&claims_json).map_err(|e| StudyError::io(&claims_json, e))?;
    let claims: ClaimsFile = serde_json::from_str(&text)?;
    println!(
        "{} at {} ({} runs): report {}",
        claims.title,
        claims.budget,
        claims.runs,
        report_md.display()
    );
    for outcome in &claims.claims {
        println!("  {:<40} {:?}", outcome.name, outcome.verdict);
    }
    Ok(())
}
