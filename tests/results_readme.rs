//! The README's results block is what the committed reports say: `rpgc study results results
//! --check README.md` regenerates it from every `results/*/claims.json` and compares.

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
