//! STORM end to end: `rpgc env list | show | replay` and the vectorized env behind `make`.

mod common;
use common::rpgc;

use std::io::Write;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rpgc::env::{make, replay, EnvOptions, ReplayRecord, ReplayScript};

fn script_file(json: &str) -> tempfile::NamedTempFile {
    let mut file = tempfile::NamedTempFile::new().expect("temp file");
    file.write_all(json.as_bytes()).expect("write");
    file
}

#[test]
fn list_names_every_variant_with_its_sizes() {
    let out = rpgc(&["env", "list"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for (name, steps) in
        [("storm", 20), ("storm:unobserved", 20), ("storm:sabotage", 20), ("storm:8x8", 152)]
    {
        let row = text
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("{name} missing from\n{text}"));
        let cols: Vec<&str> = row.split_whitespace().collect();
        assert_eq!(cols[1..], ["256", "5", &steps.to_string()], "{row}");
    }
}

#[test]
fn show_draws_the_grid_with_both_agents_and_all_coins() {
    let out = rpgc(&["env", "show", "storm", "--seed", "3"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let grid: Vec<&str> = text.lines().filter(|l| l.starts_with("##") && l.len() == 14).collect();
    assert_eq!(grid.len(), 7, "{text}");
    let body: String = grid.concat();
    assert_eq!(body.matches("r ").count(), 2, "{text}");
    assert_eq!(body.matches("b ").count(), 2, "{text}");
    assert!(body.contains('0') && body.contains('1'), "{text}");
}

#[test]
fn replay_prints_the_library_records_as_json_lines_and_renders_to_stderr() {
    let json = r#"{"env": "storm", "reset": {"agents": [[2, 0, 0], [2, 2, 2]], "flips": [1]},
                   "actions": [[2, 2], [3, 4], [4, 4]]}"#;
    let file = script_file(json);
    let out = rpgc(&["env", "replay", file.path().to_str().expect("utf-8"), "--render"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<ReplayRecord> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON record"))
        .collect();
    let script: ReplayScript = serde_json::from_str(json).expect("script");
    let mut want = replay(&script, false).expect("replays");
    assert_eq!(lines.len(), 4);
    for (got, want) in lines.iter().zip(want.iter_mut()) {
        assert_eq!(got, want);
    }
    // Both moved onto (2,1); the flip gave it to agent 0.
    assert!(String::from_utf8_lossy(&out.stderr).contains("##. 0>1<"));
}

#[test]
fn bad_replay_files_are_clear_errors() {
    let cases = [
        (r#"{"env": "storm", "reset": {}, "actions": []}"#, "reset.agents"),
        (
            r#"{"env": "storm", "reset": {"agents": [[5, 0, 0], [0, 1, 0]]}, "actions": []}"#,
            "off the 5×5 grid",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[1, 0, 4], [0, 1, 0]]}, "actions": []}"#,
            "direction 4",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[1, 0, 0], [1, 0, 1]]}, "actions": []}"#,
            "one cell",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[2, 0, 0], [2, 2, 2]], "flips": [2]}, "actions": []}"#,
            "flips[0]",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[2, 0, 0], [2, 2, 2]]}, "actions": [[2, 2]]}"#,
            "reset.flips[0]",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[2, 0, 0], [2, 2, 2]]}, "actions": [[5, 0]]}"#,
            "out of range",
        ),
        (
            r#"{"env": "storm", "reset": {"agents": [[2, 0, 0], [2, 2, 2]], "dirs": [0]}, "actions": []}"#,
            "reset.dirs",
        ),
        (r#"{"env": "storm:9x9", "reset": {}, "actions": []}"#, "unknown environment"),
    ];
    for (json, needle) in cases {
        let file = script_file(json);
        let out = rpgc(&["env", "replay", file.path().to_str().expect("utf-8")]);
        assert_eq!(out.status.code(), Some(1), "{json}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{json}: {err}");
    }
}

#[test]
fn a_soft_reset_needs_a_pinned_respawn() {
    // Both pick up a coin, agent 1 comes to (2,3), agent 0 at (1,2) facing +y zaps it (its
    // ahead-right cell); five frozen steps follow, the last ending in a soft reset.
    let actions = [[2, 2], [2, 0], [4, 2], [3, 4], [4, 4], [4, 4], [4, 4], [4, 4], [4, 4]];
    let mut script = ReplayScript {
        env: "storm".to_string(),
        reset: serde_json::json!({"agents": [[1, 0, 0], [3, 4, 2]]}),
        actions: actions.to_vec(),
    };
    let err = replay(&script, false).expect_err("no respawn given");
    assert!(err.to_string().contains("reset.respawns[0]"), "{err}");
    script.reset["respawns"] = serde_json::json!([[[0, 0, 1], [4, 4, 2]]]);
    let records = replay(&script, false).expect("replays");
    assert_eq!(records.len(), actions.len() + 1);
    // Frozen after the zap: the partner's inventory (1 red coin) shows in agent 0's features.
    assert_eq!(records[4].obs[0][250..], [0.0, 1.0, 1.0, 1.0, 1.0, 0.0]);
    assert_eq!(records[4].reward, Some([0.0, 0.0]), "red and blue never match");
    assert_eq!(records[9].obs[0][250..], [0.0; 6], "inventories cleared by the soft reset");
}

#[test]
fn vectorized_storm_is_reproducible_and_auto_resets() {
    let run = |seed: u64| {
        let mut env = make("storm", 64, seed, &EnvOptions::new()).expect("makes");
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut trace = env.reset().obs.clone().into_raw_vec_and_offset().0;
        let mut dones = 0;
        for _ in 0..45 {
            let actions: Vec<u32> = (0..128).map(|_| rng.random_range(0..5u32)).collect();
            let batch = env.step(&actions);
            dones += batch.done.iter().filter(|&&d| d).count();
            trace.extend(batch.obs.iter());
            trace.extend(batch.reward.iter());
        }
        (trace, dones)
    };
    let (a, dones) = run(5);
    assert_eq!(dones, 2 * 64, "every env ends at steps 20 and 40");
    let one_thread = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("pool");
    assert_eq!(a, one_thread.install(|| run(5).0), "independent of the thread count");
    assert_ne!(a, run(6).0);
}
