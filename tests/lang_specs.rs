//! Every spec in specs/ checks clean (no errors, no warnings) and compiles.

use std::path::Path;

use rpgc::compile::{check_file, compile_file};

const SPECS: &[&str] = &[
    "sp",
    "ap",
    "at",
    "paired",
    "ad",
    "ap_rpg",
    "at_rpg",
    "paired_rpg",
    "paired_a_rpg",
    "ad_rpg",
    "comedi",
    "comedi_rpg",
];

#[test]
fn every_spec_checks_clean() {
    // CoMeDi's default is its first convention (k = 0); later ones are checked too.
    let later_convention = [("k".to_string(), 2.0)];
    let cases = SPECS.iter().map(|n| (*n, &[][..])).chain([("comedi", &later_convention[..])]);
    for (name, sets) in cases {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs").join(format!("{name}.rpg"));
        match check_file(&path, sets) {
            Ok(c) => {
                assert!(c.warnings.problems.is_empty(), "{name}: {}", c.warnings.render_plain(100))
            }
            Err(e) => panic!("{name}: {}", e.render_plain(100)),
        }
        let s = compile_file(&path, sets).expect("compiles");
        assert_eq!(s.algorithm, name);
        assert!(!s.learners.is_empty());
    }
}

#[test]
fn spec_folder_holds_exactly_the_listed_specs() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("specs");
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .expect("specs/ exists")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().trim_end_matches(".rpg").to_string())
        .collect();
    found.sort();
    let mut want: Vec<String> = SPECS.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(found, want);
}
