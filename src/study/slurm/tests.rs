//! The SLURM files of a two-wave study against golden files
//! (`tests/fixtures/slurm/*.golden`; `RPGC_BLESS=1` rewrites them), values the scripts cannot
//! carry, and `run_one`'s refusals.

use std::path::{Path, PathBuf};
use std::process::Output;

use super::*;
use crate::study::plan;

const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/slurm");

/// The fixture study, planned as a lab would: a relative file (tests run in the crate root,
/// so it resolves), the output on a scratch disk.
fn two_waves() -> Plan {
    let file = Path::new("tests/fixtures/slurm/two_waves.ron");
    plan::plan(file, "smoke", Some(Path::new("/scratch/lab/two_waves"))).expect("fixture plans")
}

fn options() -> SlurmOptions {
    SlurmOptions {
        cpus_per_task: 2,
        partition: None,
        time: None,
        mem: None,
        max_running: None,
        max_array_size: DEFAULT_MAX_ARRAY_SIZE,
        sbatch: Vec::new(),
        rpgc: PathBuf::from("/opt/rpgc/bin/rpgc"),
        workdir: PathBuf::from("/home/lab/rpgc"),
    }
}

fn every_option() -> SlurmOptions {
    SlurmOptions {
        cpus_per_task: 4,
        partition: Some("gpu".into()),
        time: Some("2:00:00".into()),
        mem: Some("8G".into()),
        max_running: Some(3),
        sbatch: vec!["--qos=long".into(), "--account=rpg".into()],
        ..options()
    }
}

/// Compares `actual` with golden file `name`, or writes it when blessing.
fn golden(name: &str, actual: &str) {
    let path = Path::new(FIXTURES).join(name);
    if std::env::var_os("RPGC_BLESS").is_some() {
        std::fs::write(&path, actual).expect("write golden file");
        return;
    }
    let expected = std::fs::read_to_string(&path).unwrap_or_else(|_| {
        panic!("missing golden file {} (run with RPGC_BLESS=1)", path.display())
    });
    assert!(
        expected == actual,
        "{} differs:\n--- expected\n{expected}\n--- actual\n{actual}",
        path.display()
    );
}

#[test]
fn scripts_match_their_goldens() {
    let plan = two_waves();
    let opts = options();
    let s = Scripts::new(&plan, &opts, Path::new("slurm")).expect("plain paths");
    golden("task.sbatch.golden", &s.task_script());
    golden("report.sbatch.golden", &s.report_script());
    golden("submit.sh.golden", &s.submit_script());
    golden("manifest.json.golden", &format!("{:#}\n", s.manifest()));
    let opts = every_option();
    let s = Scripts::new(&plan, &opts, Path::new("/scratch/lab/slurm")).expect("plain options");
    golden("task_options.sbatch.golden", &s.task_script());
    golden("submit_options.sh.golden", &s.submit_script());
}

#[test]
fn manifest_maps_array_indices_to_runs_in_wave_order() {
    let plan = two_waves();
    let opts = options();
    let m = Scripts::new(&plan, &opts, Path::new("slurm")).unwrap().manifest();
    let waves = m["waves"].as_array().unwrap();
    assert_eq!(waves.len(), plan.waves.len());
    for (w, wave) in plan.waves.iter().enumerate() {
        let tasks = waves[w]["tasks"].as_array().unwrap();
        assert_eq!(tasks.len(), wave.len());
        for (index, &i) in wave.iter().enumerate() {
            assert_eq!(tasks[index]["index"], index);
            assert_eq!(tasks[index]["run"], plan.runs[i].id.as_str());
            let cmd: Vec<&str> = tasks[index]["command"]
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            assert_eq!(cmd.last(), Some(&plan.runs[i].id.as_str()));
            // Every run loads only from an earlier wave: afterok on the previous wave suffices.
            for l in &plan.runs[i].loads {
                assert!(plan.waves[..w].iter().flatten().any(|&j| j == l.run));
            }
        }
    }
}

#[test]
fn values_that_would_break_a_script_line_are_refused() {
    let plan = two_waves();
    for (field, bad) in
        [("--partition", "a b"), ("--time", "1:00\n#SBATCH --x"), ("--mem", "$(rm)")]
    {
        let mut opts = options();
        match field {
            "--partition" => opts.partition = Some(bad.into()),
            "--time" => opts.time = Some(bad.into()),
            _ => opts.mem = Some(bad.into()),
        }
        let e = Scripts::new(&plan, &opts, Path::new("slurm")).err().expect("refused");
        assert!(matches!(&e, SlurmError::Value { what, .. } if what == field), "{e}");
    }
    let opts = SlurmOptions { workdir: PathBuf::from("/home/my lab"), ..options() };
    let e = Scripts::new(&plan, &opts, Path::new("slurm")).err().expect("refused");
    assert!(e.to_string().contains("/home/my lab"), "{e}");
    let opts = SlurmOptions { sbatch: vec!["--qos=a;b".into()], ..options() };
    assert!(Scripts::new(&plan, &opts, Path::new("slurm")).is_err());
}

#[test]
fn run_one_refuses_unknown_runs_and_runs_whose_sources_are_not_done() {
    let tmp = tempfile::tempdir().unwrap();
    let file = Path::new(FIXTURES).join("two_waves.ron");
    let plan = plan::plan(&file, "smoke", Some(tmp.path())).unwrap();
    let e = run_one(&plan, "nope-s0").unwrap_err();
    assert!(matches!(e, SlurmError::UnknownRun { .. }), "{e}");
    assert!(e.to_string().contains("sp-s0"), "names the runs it has: {e}");
    let e = run_one(&plan, "ap_rpg-victim-sp-s1").unwrap_err();
    match e {
        SlurmError::NotReady { id, source_run } => {
            assert_eq!((id.as_str(), source_run.as_str()), ("ap_rpg-victim-sp-s1", "sp-s1"));
        }
        e => panic!("{e}"),
    }
    assert!(!tmp.path().join("runs").exists(), "nothing ran");
}

#[test]
fn out_folders_that_bash_or_slurm_would_expand_are_refused() {
    let file = Path::new("tests/fixtures/slurm/two_waves.ron");
    for out in ["/scratch/{a,b}", "/scratch/run[1]", "/scratch/~x", "/scratch/100%"] {
        let plan = plan::plan(file, "smoke", Some(Path::new(out))).expect("plans");
        let e = Scripts::new(&plan, &options(), Path::new("/scratch/slurm")).err();
        assert!(
            matches!(&e, Some(SlurmError::Value { what, .. }) if what == "output folder"),
            "{out}: {e:?}"
        );
    }
}

#[test]
fn shell_quoting_keeps_every_word_whole() {
    for word in ["plain", "two words", "it's", "$(id)", "`id`", "*", "{a,b}", "a\\b", ""] {
        let o = std::process::Command::new("bash")
            .args(["-c", &format!("printf '%s' {}", shell_quote(word))])
            .output()
            .expect("bash runs");
        assert_eq!(String::from_utf8_lossy(&o.stdout), word);
    }
}

#[test]
fn max_array_size_is_read_from_scontrol_show_config() {
    let config = "Configuration data as of 2026-01-01T00:00:00\nAccountingStorageType   = (null)\n\
                  MaxArraySize            = 1001\nMaxJobCount             = 10000\n";
    assert_eq!(parse_max_array_size(config), Some(1001));
    assert_eq!(parse_max_array_size("MaxJobCount = 3\n"), None);
    assert_eq!(parse_max_array_size("MaxArraySize = 0\n"), None);
}

/// A wave longer than `MaxArraySize` becomes several arrays, the next wave waits for all of
/// them, and each array task runs the run at its offset: submit.sh against a fake `sbatch`,
/// task.sbatch against a fake rpgc.
#[test]
fn a_wave_longer_than_the_array_limit_is_split_and_each_task_runs_its_run() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    let log = tmp.path().join("sbatch.log");
    counting_sbatch(&bin, &log);
    let fake_rpgc = fake_tool(&bin, "rpgc", "#!/bin/bash\nprintf '%s\\n' \"$@\"\n");
    let file = Path::new("tests/fixtures/slurm/two_waves.ron");
    let plan = plan::plan(file, "smoke", Some(&tmp.path().join("out"))).unwrap();
    let opts = SlurmOptions {
        max_array_size: 1,
        rpgc: fake_rpgc,
        workdir: std::env::current_dir().unwrap(),
        ..options()
    };
    let (files, o) = submit(&plan, &opts, tmp.path(), &bin);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 5, "2 + 2 arrays of one task, then the report: {calls:?}");
    for (k, call) in calls[..4].iter().enumerate() {
        assert!(call.contains("--array=0-0 "), "{call}");
        assert!(call.contains(&format!("RPGC_WAVE={},RPGC_OFFSET={}", k / 2, k % 2)), "{call}");
    }
    assert!(!calls[0].contains("--dependency") && !calls[1].contains("--dependency"));
    for call in &calls[2..4] {
        assert!(call.contains("--dependency=afterok:101:102 "), "{call}");
    }
    assert!(calls[4].contains("--dependency=afterok:103:104 "), "{}", calls[4]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.ends_with("jobs: 101 102 103 104 105\n"), "{stdout}");
    for (w, wave) in plan.waves.iter().enumerate() {
        for (offset, &i) in wave.iter().enumerate() {
            let o = std::process::Command::new("bash")
                .arg(files.dir.join(TASK_SCRIPT))
                .env("RPGC_WAVE", w.to_string())
                .env("RPGC_OFFSET", offset.to_string())
                .env("SLURM_ARRAY_TASK_ID", "0")
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let args = String::from_utf8_lossy(&o.stdout);
            assert_eq!(args.lines().last(), Some(plan.runs[i].id.as_str()), "{args}");
        }
    }
}

/// Writes an executable script `name` into `bin`.
fn fake_tool(bin: &Path, name: &str, body: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt as _;
    std::fs::create_dir_all(bin).unwrap();
    let p = bin.join(name);
    std::fs::write(&p, body).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    p
}

/// A fake `sbatch` in `bin` that logs its arguments, one call a line, to `log` and answers
/// job ids 101, 102, ...
fn counting_sbatch(bin: &Path, log: &Path) {
    fake_tool(
        bin,
        "sbatch",
        &format!(
            "#!/bin/bash\necho \"$*\" >> {0}\necho $((100 + $(wc -l < {0})))\n",
            shell_quote(&log.display().to_string())
        ),
    );
}

/// `plan`'s scripts written under `dir` with `opts`, and submit.sh run with `bin` first on
/// the PATH: the scripts and bash's output.
fn submit(plan: &Plan, opts: &SlurmOptions, dir: &Path, bin: &Path) -> (SlurmFiles, Output) {
    let files = Scripts::new(plan, opts, &dir.join("slurm")).unwrap().write().unwrap();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    let o =
        std::process::Command::new("bash").arg(&files.submit).env("PATH", &path).output().unwrap();
    (files, o)
}

/// The job ids a `--dependency=` value names, each with its kind (`afterok`, `afterany`).
fn dependencies(call: &str) -> Vec<(String, String)> {
    let Some(spec) = call.split(' ').find_map(|w| w.strip_prefix("--dependency=")) else {
        return Vec::new();
    };
    let mut deps = Vec::new();
    for part in spec.split(',') {
        let mut words = part.split(':');
        let kind = words.next().unwrap().to_string();
        deps.extend(words.map(|id| (kind.clone(), id.to_string())));
    }
    deps
}

/// `--max-running N` bounds a whole wave, not each of its arrays: with one task per array and
/// at most one at once, every array of a wave starts only after the one before it ended
/// (afterany, so one failed run does not hold back the rest of its wave), and each is `%1`.
/// Checked on the dependencies submit.sh hands a fake `sbatch`: any two arrays of one wave
/// are ordered, so no two run at once.
#[test]
fn max_running_bounds_every_task_of_a_wave_across_its_arrays() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    let log = tmp.path().join("sbatch.log");
    counting_sbatch(&bin, &log);
    let file = Path::new("tests/fixtures/slurm/two_waves.ron");
    let plan = plan::plan(file, "smoke", Some(&tmp.path().join("out"))).unwrap();
    let opts = SlurmOptions {
        max_array_size: 1,
        max_running: Some(1),
        workdir: std::env::current_dir().unwrap(),
        ..options()
    };
    let (_, o) = submit(&plan, &opts, tmp.path(), &bin);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let calls = std::fs::read_to_string(&log).unwrap();
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(calls.len(), 5, "2 + 2 arrays of one task, then the report: {calls:?}");
    // Job k (0-based) is id 101 + k; job j precedes job k when k depends on j, transitively.
    let deps: Vec<Vec<usize>> = calls
        .iter()
        .map(|c| dependencies(c).iter().map(|(_, id)| id.parse::<usize>().unwrap() - 101).collect())
        .collect();
    let precedes = |j: usize, k: usize| {
        let mut todo = vec![k];
        let mut seen = vec![false; calls.len()];
        while let Some(x) = todo.pop() {
            for &d in &deps[x] {
                if d == j {
                    return true;
                }
                if !seen[d] {
                    seen[d] = true;
                    todo.push(d);
                }
            }
        }
        false
    };
    for wave in [[0, 1], [2, 3]] {
        for &k in &wave {
            assert!(calls[k].contains("--array=0-0%1 "), "{}", calls[k]);
        }
        assert!(precedes(wave[0], wave[1]), "arrays of one wave may overlap: {calls:?}");
        let chained = dependencies(calls[wave[1]]);
        assert!(
            chained.contains(&("afterany".to_string(), (101 + wave[0]).to_string())),
            "{}",
            calls[wave[1]]
        );
    }
    for call in &calls[2..4] {
        let deps = dependencies(call);
        for id in ["101", "102"] {
            assert!(deps.contains(&("afterok".to_string(), id.to_string())), "{call}");
        }
    }
    assert!(calls[4].contains("afterok:103:104"), "{}", calls[4]);
}

/// A failing `sbatch` stops submit.sh at once with exit 1 and one line naming the call and
/// what sbatch said; no later job is submitted.
#[test]
fn a_failing_sbatch_stops_the_submission_naming_the_call() {
    let tmp = tempfile::tempdir().unwrap();
    let bin = tmp.path().join("bin");
    let log = tmp.path().join("sbatch.log");
    fake_tool(
        &bin,
        "sbatch",
        &format!(
            "#!/bin/bash\necho \"$*\" >> {}\n\
             echo 'sbatch: error: Batch job submission failed: Unable to contact slurm controller (connect failure)' >&2\n\
             exit 1\n",
            shell_quote(&log.display().to_string())
        ),
    );
    let plan = two_waves();
    let opts = SlurmOptions { workdir: std::env::current_dir().unwrap(), ..options() };
    let (_, o) = submit(&plan, &opts, tmp.path(), &bin);
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stdout));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("sbatch --parsable --job-name=rpgc-two_waves-smoke-w0"), "{stderr}");
    assert!(stderr.contains("Unable to contact slurm controller"), "{stderr}");
    assert_eq!(std::fs::read_to_string(&log).unwrap().lines().count(), 1, "one call, then stop");
}
