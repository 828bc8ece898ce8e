//! The README's results block and `results/README.md`'s index are what the committed reports
//! say: `rpgc study results results [--index] --check FILE` regenerates each from every
//! `results/*/claims.json` and compares.

use std::process::Command;

#[test]
fn the_readme_results_block_is_generated_from_the_committed_reports() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["study", "results", "results", "--check", "README.md"])
        .current_dir(root)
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
fn the_results_index_is_generated_from_the_committed_reports() {
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["study", "results", "results", "--index", "--check", "results/README.md"])
        .current_dir(root)
        .output()
        .expect("rpgc runs");
    assert!(
        out.status.success(),
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
