//! The run dir's lock: `run.lock` holds the pid of the process training in it, so a second
//! `train --out` on the same dir stops with an error naming the holder instead of writing
//! into the same files. A lock left by a dead process (a kill) is taken over.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::TrainError;

use super::rundir::LOCK_FILE;

/// A held run dir lock; dropping it removes the file.
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
}

/// Whether process `pid` is alive. Where `/proc` is missing every pid counts as alive, so a
/// lock is never stolen from a live process.
fn alive(pid: u32) -> bool {
    let proc = Path::new("/proc");
    if !proc.is_dir() {
        return true;
    }
    // A killed process whose parent died too lingers as a zombie until init reaps it (in a
    // container, possibly never): it holds no files and trains no more.
    match std::fs::read_to_string(proc.join(pid.to_string()).join("stat")) {
        Ok(stat) => !matches!(
            stat.rsplit_once(')').and_then(|(_, rest)| rest.trim_start().chars().next()),
            Some('Z' | 'X')
        ),
        Err(_) => false,
    }
}

impl RunLock {
    /// Lock run dir `dir` (which must exist) for this process.
    pub fn acquire(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join(LOCK_FILE);
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    writeln!(f, "{}", std::process::id()).map_err(|e| TrainError::io(&path, e))?;
                    return Ok(RunLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let text = std::fs::read_to_string(&path).unwrap_or_default();
                    match text.trim().parse::<u32>() {
                        Ok(pid) if alive(pid) => {
                            return Err(TrainError::RunDir(format!(
                                "{} is in use: process {pid} is training in it ({}); wait for \
                                 it or stop it",
                                dir.display(),
                                path.display()
                            )))
                        }
                        // A dead holder, or a lock file its holder had no time to fill.
                        _ => {
                            std::fs::remove_file(&path).map_err(|e| TrainError::io(&path, e))?;
                        }
                    }
                }
                Err(e) => return Err(TrainError::io(&path, e)),
            }
        }
        Err(TrainError::RunDir(format!("{}: cannot take the lock", path.display())))
    }
}

impl RunLock {
    /// The same lock after its run dir was renamed to `dir`.
    pub fn moved_to(mut self, dir: &Path) -> Self {
        self.path = dir.join(LOCK_FILE);
        self
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_live_holder_is_named_and_a_dead_one_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(dir.path()).unwrap();
        let err = RunLock::acquire(dir.path()).unwrap_err().to_string();
        assert!(err.contains(&format!("process {}", std::process::id())), "{err}");
        drop(lock);
        assert!(!dir.path().join(LOCK_FILE).exists());
        // No process has pid u32::MAX - 1 (Linux caps pids far below).
        std::fs::write(dir.path().join(LOCK_FILE), format!("{}\n", u32::MAX - 1)).unwrap();
        let _lock = RunLock::acquire(dir.path()).unwrap();
        let pid = std::fs::read_to_string(dir.path().join(LOCK_FILE)).unwrap();
        assert_eq!(pid.trim(), std::process::id().to_string());
    }
}
