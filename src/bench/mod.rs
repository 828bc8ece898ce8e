//! Benchmark workloads, named and in one place: `rpgc bench` prints them, `cargo bench`
//! (benches/) times the same ones under criterion.
//!
//! - [`autodiff`]: first- and second-order policy-gradient steps of MLPs at the paper's sizes.
//! - [`env`](mod@env): vectorized env stepping, under uniformly random or cheap deterministic legal play.
//! - [`train`]: whole training updates of a shipped spec on an env.

pub mod autodiff;
pub mod env;
pub mod train;

/// The process's peak resident set size (`VmHWM` of `/proc/self/status`) in bytes; `None`
/// where the OS does not say.
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 =
        line.trim_start_matches("VmHWM:").trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// CPU seconds (user + system, all threads) this process has used (`/proc/self/stat`, in
/// clock ticks of 1/100 s); `None` where the OS does not say. On a machine shared with other
/// work, CPU time moves much less than wall time.
pub fn cpu_seconds() -> Option<f64> {
    cpu_split().map(|(user, system)| user + system)
}

/// [`cpu_seconds`] as `(user, system)`: on a virtual machine whose host backs fresh pages
/// lazily, the system part (the kernel zeroing faulted-in pages) swings by seconds from run
/// to run, while the user part is the computation's own.
pub fn cpu_split() -> Option<(f64, f64)> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesized command name; utime and stime are the 14th and 15th.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|f| f.parse::<u64>().ok());
    Some((ticks(11)? as f64 / 100.0, ticks(12)? as f64 / 100.0))
}

/// Why a benchmark could not be set up.
#[derive(Debug, thiserror::Error, miette::Diagnostic)]
pub enum BenchError {
    /// No shipped spec has that name, and no spec file that path.
    #[error("no shipped spec is called `{name}` and no spec file is there (shipped: {known})")]
    #[diagnostic(code(rpgc::bench::unknown_spec))]
    UnknownSpec {
        /// The name asked for.
        name: String,
        /// The shipped names.
        known: String,
    },
    /// The shipped spec does not compile with the given params.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Lang(#[from] crate::compile::LangError),
    /// The env or trainer could not be made, or an update failed.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Train(#[from] crate::train::TrainError),
    /// The env could not be made.
    #[error(transparent)]
    #[diagnostic(transparent)]
    Env(#[from] crate::env::EnvError),
}
