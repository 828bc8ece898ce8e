//! What the integration tests share: running the `rpgc` binary and reading what it printed,
//! and golden files that `RPGC_BLESS=1` rewrites. Each test binary uses a part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_rpgc");

/// The repository root: specs, studies and fixtures are found from here.
pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// `path` under the repository root.
pub fn root(path: &str) -> PathBuf {
    Path::new(ROOT).join(path)
}

/// `specs/NAME.rpg`, as an argument.
pub fn spec(name: &str) -> String {
    root(&format!("specs/{name}.rpg")).display().to_string()
}

/// `rpgc ARGS` run from `dir`, stdin closed, on `threads` rayon threads (the machine's count
/// when `None`).
pub fn command(dir: &Path, threads: Option<usize>, args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.current_dir(dir).args(args).stdin(Stdio::null());
    if let Some(n) = threads {
        c.env("RAYON_NUM_THREADS", n.to_string());
    }
    c
}

/// `rpgc ARGS` run from the repository root.
pub fn rpgc(args: &[&str]) -> Output {
    rpgc_in(Path::new(ROOT), args)
}

/// `rpgc ARGS` run from `dir`.
pub fn rpgc_in(dir: &Path, args: &[&str]) -> Output {
    command(dir, None, args).output().expect("rpgc runs")
}

/// `rpgc ARGS` run from `dir` on `threads` rayon threads.
pub fn rpgc_threads(dir: &Path, threads: usize, args: &[&str]) -> Output {
    command(dir, Some(threads), args).output().expect("rpgc runs")
}

/// `rpgc ARGS` run from `dir`, killed (and the test failed) when it runs past `limit`: for
/// commands that must refuse quickly rather than hang.
pub fn rpgc_within(dir: &Path, limit: Duration, args: &[&str]) -> Output {
    let mut child = command(dir, None, args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("rpgc runs");
    let start = Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("{args:?} did not finish in {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// What it printed: stdout, then stderr.
pub fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// Its stdout.
pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Its stderr.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// [`text`] with miette's box and line wrapping undone: single spaces between words, so a
/// message can be matched whatever the terminal width.
pub fn flat(o: &Output) -> String {
    text(o).replace(['│', '×'], " ").split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Whether it succeeded, and [`text`].
pub fn outcome(o: &Output) -> (bool, String) {
    (o.status.success(), text(o))
}

/// Its stdout, failing the test (with what it printed) unless it succeeded.
pub fn ok(o: &Output) -> String {
    assert!(o.status.success(), "rpgc failed:\n{}", text(o));
    stdout(o)
}

/// Compare `actual` with golden file `path`, or write it (and its folder) when `RPGC_BLESS`
/// is set. A difference names the first line that differs, and shows both texts when they
/// are short enough to read.
pub fn golden(path: &Path, actual: &str) {
    if std::env::var_os("RPGC_BLESS").is_some() {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).expect("golden folder");
        }
        std::fs::write(path, actual).expect("write golden file");
        return;
    }
    let expected = std::fs::read_to_string(path).unwrap_or_else(|_| {
        panic!("missing golden file {} (run with RPGC_BLESS=1)", path.display())
    });
    if expected == actual {
        return;
    }
    let first = expected
        .lines()
        .zip(actual.lines())
        .position(|(a, b)| a != b)
        .unwrap_or(expected.lines().count().min(actual.lines().count()));
    let line = |s: &str| s.lines().nth(first).unwrap_or("<end>").to_string();
    let whole = if expected.len() + actual.len() < 8000 {
        format!("\n--- expected\n{expected}\n--- actual\n{actual}")
    } else {
        String::new()
    };
    panic!(
        "{} differs first at line {}:\n  expected: {}\n  actual:   {}{whole}",
        path.display(),
        first + 1,
        line(&expected),
        line(actual),
    );
}

/// Its exit code (-1 when killed by a signal), and [`text`].
pub fn status(o: &Output) -> (i32, String) {
    (o.status.code().unwrap_or(-1), text(o))
}

/// Whether it succeeded, and [`flat`].
pub fn outcome_flat(o: &Output) -> (bool, String) {
    (o.status.success(), flat(o))
}

/// Whether it succeeded, its stdout and its stderr.
pub fn streams(o: &Output) -> (bool, String, String) {
    (o.status.success(), stdout(o), stderr(o))
}

/// `study run` of study file `body` in a fresh folder, which must be refused: exit 1, the
/// message names the file, `field` and `reason`, and the output folder was not created.
/// The folder is returned for a test that looks further.
pub fn study_refused(body: &str, field: &str, reason: &str) -> tempfile::TempDir {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join("bad.ron");
    std::fs::write(&file, body).unwrap();
    let out = tmp.path().join("out");
    let o =
        rpgc(&["study", "run", file.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"]);
    let msg = flat(&o);
    assert_eq!(o.status.code(), Some(1), "{msg}");
    assert!(msg.contains("bad.ron"), "names the file: {msg}");
    assert!(msg.contains(field), "names the field {field}: {msg}");
    assert!(msg.contains(reason), "says {reason}: {msg}");
    assert!(!out.exists(), "nothing written");
    tmp
}

/// A study report's per-update returns, `csv/training.csv.gz` of output folder `out`, as text.
pub fn training_csv(out: &Path) -> String {
    use std::io::Read as _;
    let path = out.join("csv").join("training.csv.gz");
    let file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut text = String::new();
    flate2::read::GzDecoder::new(file).read_to_string(&mut text).expect("valid gzip");
    text
}

/// The files of folder `dir` (recursively), each with its bytes.
pub fn tree(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut files = std::collections::BTreeMap::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                todo.push(path);
            } else {
                let bytes = std::fs::read(&path).unwrap();
                files.insert(path.strip_prefix(dir).unwrap().to_path_buf(), bytes);
            }
        }
    }
    files
}

/// Copy folder `from` (recursively) to `to`, which must not exist.
pub fn copy_tree(from: &Path, to: &Path) {
    for (path, bytes) in tree(from) {
        let dest = to.join(path);
        std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
        std::fs::write(dest, bytes).unwrap();
    }
}
