//! Fuzz target: any bytes as a study file, planned the way `rpgc study status` plans it
//! (`study::plan::plan` reads the file, checks every group, spec, env, param, config key,
//! load, evaluation, table and figure, expands the runs), then each run's `rpgc train`
//! arguments and the status table over a temp `--out` (which must stay empty). The body is
//! `fuzz/common/study_input.rs`, shared with the stable driver `tests/fuzz_study.rs`.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;

#[path = "../common/study_input.rs"]
mod study_input;

fn root() -> &'static study_input::Root {
    static ROOT: OnceLock<study_input::Root> = OnceLock::new();
    ROOT.get_or_init(|| {
        study_input::Root::new(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
    })
}

fuzz_target!(|data: &[u8]| {
    study_input::run(root(), data);
});
