//! `rpgc bench train --config` end to end on a matrix game: the config's sizes are used, the
//! phases and FLOPs are reported, and the last line is `s/update: X flop_util: Y`.

use std::process::Command;

fn bench_train(dir: &std::path::Path, config: &str) -> std::process::Output {
    let path = dir.join("c.ron");
    std::fs::write(&path, config).expect("write config");
    Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["bench", "train", "--algorithm", "ad_rpg", "--env", "matrix:demo"])
        .args(["--updates", "3", "--warmup", "1", "--config"])
        .arg(&path)
        .output()
        .expect("run rpgc")
}

/// Matmul FLOPs per update, from the report's `matmul FLOPs: X per update` line.
fn gflop_per_update(stdout: &str) -> f64 {
    let line = stdout.lines().find(|l| l.starts_with("matmul FLOPs:")).expect("a FLOPs line");
    line.split_whitespace().nth(2).and_then(|v| v.parse().ok()).expect("a number")
}

#[test]
fn bench_train_reads_the_config_and_ends_with_speed_and_utilization() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = bench_train(dir.path(), "(num_envs: 64, rollout_len: Some(1), hidden: Some([8, 8]))");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    for phase in ["rollouts", "lookahead", "manipulator gradient", "base step", "critics"] {
        assert!(stdout.contains(phase), "{stdout}");
    }
    assert!(stdout.contains("peak memory"), "{stdout}");
    let last = stdout.lines().last().unwrap_or_default();
    let fields: Vec<&str> = last.split_whitespace().collect();
    assert_eq!(fields.len(), 4, "last line: {last}");
    assert_eq!((fields[0], fields[2]), ("s/update:", "flop_util:"), "last line: {last}");
    for value in [fields[1], fields[3]] {
        let v: f64 = value.parse().unwrap_or_else(|_| panic!("not a number: {value}"));
        assert!(v.is_finite() && v > 0.0, "{last}");
    }
    // Wider networks do more counted work per update: the config reaches the trainer.
    let wide =
        bench_train(dir.path(), "(num_envs: 64, rollout_len: Some(1), hidden: Some([32, 32]))");
    assert!(wide.status.success(), "stderr: {}", String::from_utf8_lossy(&wide.stderr));
    let narrow = gflop_per_update(&stdout);
    assert!(gflop_per_update(&String::from_utf8_lossy(&wide.stdout)) > 4.0 * narrow, "{stdout}");
}

#[test]
fn bench_train_names_an_unknown_config_key() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = bench_train(dir.path(), "(num_envz: 64)");
    assert_eq!(out.status.code(), Some(1), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stderr).contains("num_envz"));
}

/// `--algorithm` takes what `train` takes: any shipped spec's name (CoMeDi's too) or a spec
/// file's path; anything else is refused naming the shipped ones.
#[test]
fn bench_train_takes_comedi_and_a_spec_path() {
    let bench = |algorithm: &str| {
        Command::new(env!("CARGO_BIN_EXE_rpgc"))
            .args(["bench", "train", "--algorithm", algorithm, "--env", "matrix:demo"])
            .args(["--updates", "2", "--warmup", "0"])
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("run rpgc")
    };
    for algorithm in ["comedi", "comedi_rpg", "specs/at_rpg.rpg"] {
        let out = bench(algorithm);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{algorithm}: {stderr}");
        assert!(String::from_utf8_lossy(&out.stdout).starts_with(algorithm), "{algorithm}");
    }
    let out = bench("comedy");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("comedi_rpg"));
}
