//! `rpgc env list | show | replay` on Hanabi, end to end through the binary.

mod common;
use common::{rpgc, streams};

/// The 3×3 deck with every colour's cards in rank order, colours interleaved: R1 Y1 G1 R1 ...
fn deck_3x3() -> Vec<[i64; 2]> {
    (0..18).map(|i| [i % 3, [0, 0, 0, 1, 1, 2][(i / 3) as usize]]).collect()
}

#[test]
fn list_names_every_variant_with_its_sizes() {
    let (ok, stdout, _) = streams(&rpgc(&["env", "list"]));
    assert!(ok);
    for (name, obs, actions) in
        [("hanabi:3x3", 278, 17), ("hanabi:4x4", 447, 19), ("hanabi:5x5", 658, 21)]
    {
        let line = stdout.lines().find(|l| l.split_whitespace().next() == Some(name)).expect(name);
        let fields: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(
            (fields[1], fields[2]),
            (obs.to_string().as_str(), actions.to_string().as_str())
        );
    }
}

#[test]
fn show_prints_the_dealt_hands() {
    let (ok, stdout, _) = streams(&rpgc(&["env", "show", "hanabi:4x4", "--seed", "5"]));
    assert!(ok);
    assert!(stdout.contains("info 8/8  lives 3/3  deck 22"), "{stdout}");
    assert!(stdout.contains("player 0:") && stdout.contains("player 1:"), "{stdout}");
}

#[test]
fn replay_prints_one_json_line_per_step_and_stops_at_done() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("episode.json");
    // Hands R1 Y1 G1 R1 Y1 / G1 R1 Y1 G1 R2. Always playing slot 0: R1, G1, Y1 score, then
    // R1, G1, Y1 again fail and lose the three lives; the last step takes the 3 points back.
    let actions = [[5, 16], [16, 5], [5, 16], [16, 5], [5, 16], [16, 5], [5, 16], [16, 5]];
    let script =
        serde_json::json!({"env": "hanabi:3x3", "reset": {"deck": deck_3x3()}, "actions": actions});
    std::fs::write(&path, script.to_string()).unwrap();
    let (ok, stdout, stderr) =
        streams(&rpgc(&["env", "replay", path.to_str().unwrap(), "--render"]));
    assert!(ok, "{stderr}");
    let lines: Vec<serde_json::Value> =
        stdout.lines().map(|l| serde_json::from_str(l).expect("JSON line")).collect();
    assert_eq!(lines[0]["t"], 0);
    assert_eq!(lines[0]["obs"][0].as_array().unwrap().len(), 278);
    assert_eq!(lines[0]["legal"][1].as_array().unwrap().len(), 17);
    assert!(lines[0].get("reward").is_none());
    let rewards: Vec<f64> = lines[1..].iter().map(|l| l["reward"][0].as_f64().unwrap()).collect();
    assert_eq!(rewards, [1.0, 1.0, 1.0, 0.0, 0.0, -3.0], "stops at the first done");
    assert_eq!(lines.last().unwrap()["done"], true);
    assert!(lines[1..6].iter().all(|l| l["done"] == false));
    assert!(stderr.contains("t = 0") && stderr.contains("fireworks"), "{stderr}");
}

#[test]
fn an_illegal_action_in_a_replay_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.json");
    // Discarding at 8 info tokens is illegal.
    let script = serde_json::json!({"env": "hanabi:3x3", "reset": {"deck": deck_3x3()}, "actions": [[0, 16]]});
    std::fs::write(&path, script.to_string()).unwrap();
    let (ok, _, stderr) = streams(&rpgc(&["env", "replay", path.to_str().unwrap()]));
    assert!(!ok);
    assert!(stderr.contains("step 1: action 0 of seat 0 is illegal"), "{stderr}");
}
