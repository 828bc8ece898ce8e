//! Fuzz target: any bytes as a replay script, read and replayed the way `rpgc env replay`
//! does (`--render` on, and each record printed as a JSON line): a result or an error,
//! never a panic; a replay stops at the first done and holds the reset plus one record per
//! played action.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(script) = rpgc::env::parse_replay(text, Path::new("fuzz.json")) else { return };
    let Ok(records) = rpgc::env::replay(&script, true) else { return };
    assert!(!records.is_empty() && records.len() <= script.actions.len() + 1);
    let played = records.len() - 1;
    for (t, record) in records.iter().enumerate() {
        assert_eq!(record.t, t);
        assert_eq!(record.done.is_some(), t > 0);
        let ended = record.done == Some(true);
        assert!(!ended || t == played, "a replay goes on after a done");
        serde_json::to_string(record).expect("a record prints as JSON");
    }
    let warning = rpgc::env::unplayed_actions(&script, &records);
    assert_eq!(warning.is_some(), played < script.actions.len());
});
