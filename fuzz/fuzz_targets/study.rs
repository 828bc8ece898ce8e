//! Fuzz target: any bytes as a study file, planned the way `rpgc study status` plans it
//! (`study::plan::plan` reads the file, checks every group, spec, env, param, config key,
//! load, evaluation, table and figure, expands the runs), then each run's `rpgc train`
//! arguments and the status table. The file is written into a temp `studies/` folder whose
//! `../specs` is the repository's, so the shipped studies' relative spec paths resolve.
#![no_main]

use std::path::PathBuf;
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use rpgc::study::{file, plan, runner};

/// The temp root (kept for the process's life) and the study file's path in it.
fn study_path() -> &'static PathBuf {
    static PATH: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &PATH
        .get_or_init(|| {
            let root = tempfile::tempdir().expect("temp dir");
            let specs = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../specs");
            std::os::unix::fs::symlink(
                specs.canonicalize().expect("specs"),
                root.path().join("specs"),
            )
            .expect("link specs");
            std::fs::create_dir(root.path().join("studies")).expect("studies dir");
            let path = root.path().join("studies/fuzz.ron");
            (root, path)
        })
        .1
}

fuzz_target!(|data: &[u8]| {
    if std::str::from_utf8(data).is_err() {
        return;
    }
    let path = study_path();
    std::fs::write(path, data).expect("write the study file");
    let Ok(study) = file::read(path) else { return };
    // `--budget smoke` is the default; a file without it is planned at its first budget.
    let budget = if study.budgets.contains_key("smoke") {
        "smoke".to_string()
    } else {
        match study.budgets.keys().next() {
            Some(b) => b.clone(),
            None => return,
        }
    };
    let out = path.with_file_name("out");
    let Ok(plan) = plan::plan(path, &budget, Some(&out)) else { return };
    for i in 0..plan.runs.len() {
        let _ = runner::train_args(&plan, i, false);
    }
    let _ = runner::status(&plan);
});
