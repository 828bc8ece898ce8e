//! The specs shipped in `specs/`, compiled into the binary, so that benchmarks, examples and
//! tests can train the paper's algorithms by name from any directory.

/// `(name, source)` of every shipped spec.
pub const BUILTIN_SPECS: &[(&str, &str)] = &[
    ("sp", include_str!("../../specs/sp.rpg")),
    ("ap", include_str!("../../specs/ap.rpg")),
    ("at", include_str!("../../specs/at.rpg")),
    ("paired", include_str!("../../specs/paired.rpg")),
    ("ad", include_str!("../../specs/ad.rpg")),
    ("ap_rpg", include_str!("../../specs/ap_rpg.rpg")),
    ("at_rpg", include_str!("../../specs/at_rpg.rpg")),
    ("paired_rpg", include_str!("../../specs/paired_rpg.rpg")),
    ("paired_a_rpg", include_str!("../../specs/paired_a_rpg.rpg")),
    ("ad_rpg", include_str!("../../specs/ad_rpg.rpg")),
];

/// The source of shipped spec `name` (e.g. `ad_rpg`).
pub fn builtin_source(name: &str) -> Option<&'static str> {
    BUILTIN_SPECS.iter().find(|(n, _)| *n == name).map(|(_, src)| *src)
}

/// The names of the shipped specs, comma-separated (for error messages).
pub fn builtin_names() -> String {
    BUILTIN_SPECS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::compile::compile_source;

    #[test]
    fn every_shipped_spec_compiles() {
        for (name, src) in BUILTIN_SPECS {
            let schedule = compile_source(name, src, &[]).unwrap();
            assert_eq!(schedule.algorithm, *name);
        }
        assert!(builtin_source("nope").is_none());
    }
}
