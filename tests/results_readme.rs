//! The README's results block and `results/README.md`'s index are what the committed reports
//! say: `rpgc study results results [--index] --check FILE` regenerates each from every
//! `results/*/claims.json` and compares. And every published report is what its study file
//! and its published runs give today: re-rendered from them, byte for byte.

mod common;

use std::path::Path;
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

#[test]
fn every_published_report_re_renders_unchanged_from_its_runs() {
    let results = common::root("results");
    let mut published = 0;
    for entry in std::fs::read_dir(&results).unwrap() {
        let folder = entry.unwrap().path();
        if !folder.join("runs").is_dir() {
            continue;
        }
        let claims: serde_json::Value =
            serde_json::from_slice(&std::fs::read(folder.join("claims.json")).unwrap()).unwrap();
        let (study, budget) =
            (claims["study"].as_str().unwrap(), claims["budget"].as_str().unwrap());
        let tmp = tempfile::tempdir().unwrap();
        let copy = tmp.path().join("report");
        common::copy_tree(&folder, &copy);
        let file = common::root(&format!("studies/{study}.ron"));
        let out = common::rpgc(&[
            "study",
            "report",
            file.to_str().unwrap(),
            "--budget",
            budget,
            "--out",
            copy.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}: {}", folder.display(), common::text(&out));
        let (before, after) = (common::tree(&folder), common::tree(&copy));
        assert_eq!(
            after.keys().collect::<Vec<_>>(),
            before.keys().collect::<Vec<_>>(),
            "{}: other files when re-rendered",
            folder.display()
        );
        for (path, bytes) in &before {
            assert!(
                after[path] == *bytes,
                "{} changed when re-rendered from its runs: run `rpgc study report {} --budget {budget} --out {}`",
                Path::new(&folder).join(path).display(),
                file.display(),
                folder.display()
            );
        }
        published += 1;
    }
    assert!(published >= 4, "only {published} published reports under {}", results.display());
}
