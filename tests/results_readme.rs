//! The README's results block and `results/README.md`'s index are what the committed reports
//! say: `rpgc study results results [--index] --check FILE` regenerates each from every
//! `results/*/claims.json` and compares.

use std::process::Command;

/// `rpgc study results results ARGS --check FILE`, run from the repository: it must pass.
fn check(args: &[&str], file: &str) {
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["study", "results", "results"])
        .args(args)
        .args(["--check", file])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("rpgc runs");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn the_readme_results_block_is_generated_from_the_committed_reports() {
    check(&[], "README.md");
}

#[test]
fn the_results_index_is_generated_from_the_committed_reports() {
    check(&["--index"], "results/README.md");
}
