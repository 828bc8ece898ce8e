//! The specs shipped in `specs/`, compiled into the binary, so that `rpgc train`, benchmarks,
//! examples and tests can train the paper's algorithms by name from any directory.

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

/// `(name, source)` of CoMeDi's two shipped specs. They resolve by name like
/// [`BUILTIN_SPECS`], but stay out of that list, whose every entry the tests compile at
/// fixed params that CoMeDi's `k` does not take.
pub const COMEDI_SPECS: &[(&str, &str)] = &[
    ("comedi", include_str!("../../specs/comedi.rpg")),
    ("comedi_rpg", include_str!("../../specs/comedi_rpg.rpg")),
];

/// The source of shipped spec `name` (e.g. `ad_rpg`, `comedi`).
pub fn builtin_source(name: &str) -> Option<&'static str> {
    BUILTIN_SPECS.iter().chain(COMEDI_SPECS).find(|(n, _)| *n == name).map(|(_, src)| *src)
}

/// The names of [`BUILTIN_SPECS`], comma-separated.
pub fn builtin_names() -> String {
    BUILTIN_SPECS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// Every name [`builtin_source`] knows, comma-separated (for error messages).
pub fn shipped_names() -> String {
    let all = BUILTIN_SPECS.iter().chain(COMEDI_SPECS);
    all.map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

/// The shipped name nearest `name`, when it is a plausible typo of one.
pub fn nearest_shipped(name: &str) -> Option<&'static str> {
    crate::diag::did_you_mean(name, BUILTIN_SPECS.iter().chain(COMEDI_SPECS).map(|(n, _)| *n))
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
        for (name, src) in COMEDI_SPECS {
            assert_eq!(builtin_source(name), Some(*src));
            assert_eq!(compile_source(name, src, &[]).unwrap().algorithm, *name);
        }
        assert_eq!(nearest_shipped("comedy"), Some("comedi"));
    }
}
