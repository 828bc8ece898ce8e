//! `rpgc env list | show | replay` and `rpgc bench env` on Overcooked, end to end through
//! the binary: the JSON lines of `replay` must carry JaxMARL's recorded episode exactly.

mod common;
use common::{ok, rpgc};

use rpgc::env::ReplayRecord;

#[test]
fn list_names_every_layout_with_its_sizes() {
    let text = ok(&rpgc(&["env", "list"]));
    for (name, obs) in [
        ("overcooked:cramped_room", 520),
        ("overcooked:asymm_advantages", 1170),
        ("overcooked:coord_ring", 650),
        ("overcooked:forced_coord", 650),
        ("overcooked:counter_circuit", 1040),
    ] {
        let line = text.lines().find(|l| l.split_whitespace().next() == Some(name));
        let fields: Vec<&str> =
            line.unwrap_or_else(|| panic!("{name} missing")).split_whitespace().collect();
        assert_eq!(fields[1..], [obs.to_string().as_str(), "6", "400"], "{name}");
    }
}

#[test]
fn show_draws_the_kitchen() {
    let text = ok(&rpgc(&["env", "show", "overcooked", "--seed", "3"]));
    assert!(text.starts_with("WWPWW\nO0 1O\nW   W\nWBWXW\nstep 0/400\nagent 0: faces "), "{text}");
    assert!(text.contains("pot (2,0): 0 onion(s)"), "{text}");
}

/// The first 60 steps of the first recorded cramped_room episode, replayed by the binary,
/// against the full observations JaxMARL recorded.
#[test]
fn replay_prints_jaxmarls_episode_as_json_lines() {
    let fixture_path =
        concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/overcooked/cramped_room.json");
    let fixture: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture_path).unwrap()).unwrap();
    let episode = &fixture["episodes"][0];
    let actions: Vec<serde_json::Value> = episode["actions"].as_array().unwrap()[..60].to_vec();
    let script = serde_json::json!({"env": "overcooked:cramped_room", "reset": episode["reset"], "actions": actions});
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("episode.json");
    std::fs::write(&file, script.to_string()).unwrap();
    let out = rpgc(&["env", "replay", file.to_str().unwrap(), "--render"]);
    let text = ok(&out);
    let records: Vec<ReplayRecord> =
        text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 61);
    for (t, record) in records.iter().enumerate() {
        for agent in 0..2 {
            let mut expected = vec![0.0f32; 520];
            for pair in episode["obs"][t][agent].as_array().unwrap() {
                expected[pair[0].as_u64().unwrap() as usize] = pair[1].as_f64().unwrap() as f32;
            }
            assert_eq!(record.obs[agent], expected, "t {t} agent {agent}");
        }
        if t > 0 {
            let want = |field: &str| -> [f32; 2] {
                serde_json::from_value(episode[field][t - 1].clone()).unwrap()
            };
            assert_eq!(record.reward, Some(want("reward")), "t {t}");
            assert_eq!(record.shaped_reward, Some(want("shaped_reward")), "t {t}");
            assert_eq!(record.done, Some(false));
        }
    }
    // Frames go to stderr, one per state.
    let frames = String::from_utf8(out.stderr).unwrap();
    assert_eq!(frames.matches("step ").count(), 61);
}

#[test]
fn a_bad_replay_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bad.json");
    std::fs::write(
        &file,
        r#"{"env": "overcooked:coord_ring", "reset": {"dirs": [0, 9]}, "actions": []}"#,
    )
    .unwrap();
    let out = rpgc(&["env", "replay", file.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("reset.dirs[1]"), "{err}");
    std::fs::write(
        &file,
        r#"{"env": "overcooked", "reset": {"dirs": [0, 1]}, "actions": [[0, 7]]}"#,
    )
    .unwrap();
    let out = rpgc(&["env", "replay", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("out of range"), "{err}");
}

#[test]
fn bench_reports_steps_per_second() {
    let text = ok(&rpgc(&[
        "bench",
        "env",
        "--env",
        "overcooked:counter_circuit",
        "--envs",
        "64",
        "--steps",
        "8",
    ]));
    let last = text.lines().last().unwrap();
    let rate: f64 = last.strip_prefix("steps/s: ").unwrap().parse().unwrap();
    assert!(rate > 0.0);
}
