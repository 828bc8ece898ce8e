//! `rpgc bench autodiff` end to end, on shrunken batches so it runs in seconds.

use std::process::Command;

#[test]
fn bench_autodiff_prints_both_ratios_last() {
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["bench", "autodiff", "--iters", "1", "--shrink", "256"])
        .output()
        .expect("run rpgc");
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().unwrap_or_default();
    let fields: Vec<&str> = last.split_whitespace().collect();
    assert_eq!(fields.len(), 4, "last line: {last}");
    assert_eq!((fields[0], fields[2]), ("overhead:", "second_order:"), "last line: {last}");
    for value in [fields[1], fields[3]] {
        let v: f64 = value.parse().unwrap_or_else(|_| panic!("not a number: {value}"));
        assert!(v.is_finite() && v > 0.0, "{last}");
    }
    assert!(stdout.contains("GFLOP/s"), "{stdout}");
}

#[test]
fn bench_autodiff_rejects_zero_iterations() {
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(["bench", "autodiff", "--iters", "0"])
        .output()
        .expect("run rpgc");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--iters"));
}
