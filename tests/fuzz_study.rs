//! A seeded random-mutation fuzzer over study files that runs on stable Rust: the same
//! calls as the cargo-fuzz target `study` (`fuzz/common/study_input.rs`: read, plan, train
//! arguments, `status` over a temp `--out`), on mutations of the shipped studies and the fuzz
//! seeds. Ignored, so `cargo test` (and CI) never runs it; run it by hand:
//!
//! ```sh
//! RPGC_FUZZ_SECS=1800 RPGC_FUZZ_SEED=1 nice -n 10 \
//!     cargo test --test fuzz_study -- --ignored --nocapture --test-threads 1
//! ```
//!
//! Without coverage feedback it keeps the inputs that got further (read, or planned) as new
//! parents. Each input is written to `DIR/current.ron` before it runs, so a stack overflow or
//! an abort (which end the process) leaves it behind; a panic is kept as `DIR/crash-N.ron` and
//! the run goes on; an input slower than 10 s is kept as `DIR/slow-N.ron`. `DIR` is
//! `RPGC_FUZZ_DIR`, default `target/fuzz-study`. The last line gives the counts.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[path = "../fuzz/common/study_input.rs"]
mod study_input;

use study_input::Reached;

/// xorshift64*: a tiny seeded generator, so a seed replays the same inputs.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
    fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
}

/// Values a study file's numbers and strings are replaced with: bounds, their neighbours,
/// non-finite floats, long names, path escapes, markup.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1",
    "2",
    "0.0",
    "-0.0",
    "1e300",
    "-1e300",
    "1e-300",
    "NaN",
    "inf",
    "-inf",
    "18446744073709551615",
    "4294967296",
    "100000000",
    "100000001",
    "99999",
    "100000",
    "100001",
    "3.5",
    "0.5",
    "9999999999999999999999",
];

fn strings() -> Vec<String> {
    vec![
        String::new(),
        "a".repeat(201),
        "a".repeat(300),
        "../x".into(),
        "/etc/passwd".into(),
        "a/b".into(),
        ".".into(),
        "..".into(),
        "random".into(),
        "RANDOM".into(),
        "hm.svg".into(),
        "<b>x</b>".into(),
        "x\\ny".into(),
        "é∂ƒ".into(),
        "matrix:demo".into(),
        "matrix:../x.ron".into(),
        "storm".into(),
        "hanabi:1x100000000000".into(),
        "overcooked:cramped_room".into(),
        "../specs/ad_rpg.rpg".into(),
        "../specs/sp.rpg".into(),
        "b[0]|b[0] (inner)".into(),
        "smoke".into(),
    ]
}

/// Byte spans `[start, end)` of tokens in an input.
type Spans = Vec<(usize, usize)>;

/// Byte spans of number tokens and of string literals' contents.
fn tokens(s: &[u8]) -> (Spans, Spans) {
    let (mut nums, mut strs) = (Vec::new(), Vec::new());
    let mut i = 0;
    while i < s.len() {
        if s[i] == b'"' {
            let start = i + 1;
            let mut j = start;
            while j < s.len() && s[j] != b'"' {
                j += if s[j] == b'\\' { 2 } else { 1 };
            }
            strs.push((start, j.min(s.len())));
            i = j + 1;
        } else if s[i].is_ascii_digit()
            || (s[i] == b'-' && s.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            i += 1;
            while i < s.len() && (s[i].is_ascii_alphanumeric() || s[i] == b'.' || s[i] == b'_') {
                i += 1;
            }
            nums.push((start, i));
        } else {
            i += 1;
        }
    }
    (nums, strs)
}

fn splice(s: &mut Vec<u8>, (a, b): (usize, usize), with: &[u8]) {
    let b = b.min(s.len());
    let a = a.min(b);
    s.splice(a..b, with.iter().copied());
}

/// One to eight stacked mutations of `parent` (mostly one or two, so that many inputs still
/// read and plan), with `other` for splices.
fn mutate(rng: &mut Rng, parent: &[u8], other: &[u8], strs: &[String]) -> Vec<u8> {
    let mut s = parent.to_vec();
    let count = if rng.below(4) == 0 { 1 + rng.below(8) } else { 1 + rng.below(2) };
    for _ in 0..count {
        let (nums, lits) = tokens(&s);
        let len = s.len();
        match rng.below(11) {
            0 | 1 if !nums.is_empty() => {
                let t = *rng.pick(&nums);
                splice(&mut s, t, rng.pick(NUMBERS).as_bytes());
            }
            2 | 3 if !lits.is_empty() => {
                let t = *rng.pick(&lits);
                let with = rng.pick(strs).clone();
                splice(&mut s, t, with.as_bytes());
            }
            4 if len > 0 => {
                // delete a span
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                splice(&mut s, (a, b), b"");
            }
            5 if len > 0 => {
                // duplicate a span elsewhere (repeats a group, a key, a table)
                let a = rng.below(len);
                let b = (a + 1 + rng.below(200)).min(len);
                let chunk = s[a..b].to_vec();
                let at = rng.below(len + 1);
                splice(&mut s, (at, at), &chunk);
            }
            6 if !other.is_empty() => {
                let a = rng.below(other.len());
                let b = (a + 1 + rng.below(300)).min(other.len());
                let at = rng.below(len + 1);
                splice(&mut s, (at, at), &other[a..b]);
            }
            7 => {
                const PUNCT: &[&str] = &[
                    "(", ")", "[", "]", "{", "}", ",", ":", "\"", "//", "/*", "Some(", "None",
                    "true", " ",
                ];
                let at = rng.below(len + 1);
                splice(&mut s, (at, at), rng.pick(PUNCT).as_bytes());
            }
            8 => {
                // deep nesting
                let depth = 1 + rng.below(400);
                let at = rng.below(len + 1);
                let nest = format!("{}0{}", "[".repeat(depth), "]".repeat(depth));
                splice(&mut s, (at, at), nest.as_bytes());
            }
            9 if len > 0 => {
                let at = rng.below(len);
                s[at] = (rng.next() & 0x7f) as u8;
            }
            _ if !lits.is_empty() => {
                // a long swept value list or a long name
                let t = *rng.pick(&lits);
                let n = 1 + rng.below(300);
                splice(&mut s, t, "x".repeat(n).as_bytes());
            }
            _ => {}
        }
        // keep inputs within what the readers accept (1 MiB) and what is useful
        s.truncate(64 * 1024);
    }
    s
}

fn seeds(repo: &Path) -> Vec<Vec<u8>> {
    let mut files: Vec<PathBuf> = Vec::new();
    for dir in ["studies", "fuzz/seeds/study"] {
        if let Ok(rd) = std::fs::read_dir(repo.join(dir)) {
            files.extend(
                rd.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "ron")),
            );
        }
    }
    files.sort();
    files.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn env_or<T: std::str::FromStr>(key: &str, default: T) -> T {
    std::env::var(key).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

#[test]
#[ignore = "a fuzz campaign: minutes to hours; run by hand"]
fn fuzz_study_files() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let secs: u64 = env_or("RPGC_FUZZ_SECS", 60);
    let seed: u64 = env_or("RPGC_FUZZ_SEED", 1);
    let dir = PathBuf::from(env_or(
        "RPGC_FUZZ_DIR",
        repo.join("target/fuzz-study").display().to_string(),
    ));
    std::fs::create_dir_all(&dir).expect("fuzz dir");
    let root = study_input::Root::new(repo);
    let strs = strings();
    let mut pool = seeds(repo);
    assert!(!pool.is_empty(), "no seeds");
    let base = pool.len();
    let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
    // the panic message goes to stderr as usual; the input is kept below
    let (start, limit) = (Instant::now(), Duration::from_secs(secs));
    let (mut execs, mut crashes, mut slow) = (0u64, 0u64, 0u64);
    let mut reached = [0u64; 3];
    let mut last_report = Instant::now();
    while start.elapsed() < limit {
        let parent = rng.below(pool.len());
        let other = rng.below(pool.len());
        let input = mutate(&mut rng, &pool[parent], &pool[other], &strs);
        std::fs::write(dir.join("current.ron"), &input).expect("write current input");
        let t = Instant::now();
        let got = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            study_input::run(&root, &input)
        }));
        let took = t.elapsed();
        execs += 1;
        match got {
            Ok(r) => {
                reached[r as usize] += 1;
                // keep inputs that got as far as their parent or further, a few thousand at most
                let keep = match r {
                    Reached::Planned => true,
                    Reached::Read => rng.below(8) == 0,
                    Reached::Refused => false,
                };
                if keep && pool.len() < base + 4000 {
                    pool.push(input.clone());
                }
            }
            Err(_) => {
                crashes += 1;
                std::fs::write(dir.join(format!("crash-{crashes}.ron")), &input)
                    .expect("keep crash");
                // a panic may leave files in the temp --out; clear them for the next input
                for e in std::fs::read_dir(&root.out).expect("out").flatten() {
                    let _ = std::fs::remove_dir_all(e.path())
                        .or_else(|_| std::fs::remove_file(e.path()));
                }
            }
        }
        if took > Duration::from_secs(10) {
            slow += 1;
            std::fs::write(dir.join(format!("slow-{slow}.ron")), &input).expect("keep slow input");
        }
        if last_report.elapsed() > Duration::from_secs(60) {
            last_report = Instant::now();
            eprintln!(
                "fuzz_study: {:.0} s, {execs} inputs ({} refused, {} read, {} planned), {crashes} crashes, {slow} slow, pool {}",
                start.elapsed().as_secs_f64(),
                reached[0],
                reached[1],
                reached[2],
                pool.len()
            );
        }
    }
    let _ = std::fs::remove_file(dir.join("current.ron"));
    eprintln!(
        "fuzz_study done: seed {seed}, {:.0} s, {execs} inputs ({} refused, {} read, {} planned), {crashes} crashes, {slow} slow (>10 s), pool {}",
        start.elapsed().as_secs_f64(),
        reached[0],
        reached[1],
        reached[2],
        pool.len()
    );
    assert_eq!(crashes, 0, "crashing inputs kept in {}", dir.display());
}
