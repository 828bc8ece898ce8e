//! The run dir's lock: `run.lock` names the process training in it (its pid, host name, boot
//! id and pid namespace), so a second `train --out` on the same dir, on this machine or on
//! another node of a shared disk, stops with an error naming the holder instead of writing
//! into the same files. The lock is created whole and atomically (written to a temp file,
//! then hard-linked into place, which fails when a lock exists, on NFS too). A lock is taken
//! over only when its holder is provably gone: a process of this host, this boot and this
//! pid namespace that is no longer alive. A lock of another host or boot is refused with
//! the holder named and how to remove the lock once that holder is known to be dead.
//! A lock holding only a pid (written by earlier versions) is read as one of this host.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Dir, RunError};

/// A held run dir lock; dropping it removes the file (when it is still this one's).
#[derive(Debug)]
pub struct RunLock {
    path: PathBuf,
    /// What this process wrote into it.
    text: String,
}

/// Who holds a lock: the lock file's content.
#[derive(Clone, Debug, PartialEq, Eq)]
struct Owner {
    /// Process id, in the holder's pid namespace.
    pid: u32,
    /// Host name; empty in a lock of an earlier version (a bare pid) or when unknown.
    host: String,
    /// `/proc/sys/kernel/random/boot_id` of the holder's boot, where the system has one.
    boot_id: Option<String>,
    /// The holder's pid namespace (`/proc/self/ns/pid`), where the system has one: a
    /// container on the same host and boot counts its pids apart.
    pid_ns: Option<String>,
    /// A bare pid: written by an earlier version on a host it does not name.
    legacy: bool,
}

impl Owner {
    /// This process.
    fn this_process() -> Self {
        let read = |path: &str| {
            std::fs::read_to_string(path)
                .ok()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty() && !s.contains(char::is_whitespace))
        };
        let pid_ns = std::fs::read_link("/proc/self/ns/pid")
            .ok()
            .map(|p| p.display().to_string())
            .filter(|s| !s.is_empty() && !s.contains(char::is_whitespace));
        Owner {
            pid: std::process::id(),
            host: host_name().unwrap_or_default(),
            boot_id: read("/proc/sys/kernel/random/boot_id"),
            pid_ns,
            legacy: false,
        }
    }

    /// The lock file's text: one `key value` line each.
    fn to_text(&self) -> String {
        let mut t = format!("pid {}\nhost {}\n", self.pid, self.host);
        if let Some(b) = &self.boot_id {
            t.push_str(&format!("boot_id {b}\n"));
        }
        if let Some(n) = &self.pid_ns {
            t.push_str(&format!("pid_ns {n}\n"));
        }
        t
    }

    /// A lock file's owner: `key value` lines (unknown keys ignored), or a bare pid.
    fn parse(text: &str) -> Option<Self> {
        if let Ok(pid) = text.trim().parse::<u32>() {
            return Some(Owner {
                pid,
                host: String::new(),
                boot_id: None,
                pid_ns: None,
                legacy: true,
            });
        }
        let mut pid = None;
        let mut owner =
            Owner { pid: 0, host: String::new(), boot_id: None, pid_ns: None, legacy: false };
        for line in text.lines() {
            let (key, value) = line.split_once(' ').unwrap_or((line, ""));
            match key {
                "pid" => pid = Some(value.parse().ok()?),
                "host" => owner.host = value.to_string(),
                "boot_id" => owner.boot_id = Some(value.to_string()),
                "pid_ns" => owner.pid_ns = Some(value.to_string()),
                _ => {}
            }
        }
        owner.pid = pid?;
        Some(owner)
    }

    /// Whether this process can tell if the holder lives: it runs on this host, in this boot
    /// and pid namespace (a legacy lock is taken to be of this host).
    fn on_this_machine(&self, me: &Owner) -> bool {
        self.legacy
            || (!self.host.is_empty()
                && self.host == me.host
                && self.boot_id.is_some()
                && self.boot_id == me.boot_id
                && self.pid_ns == me.pid_ns)
    }
}

/// This machine's host name.
fn host_name() -> Option<String> {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return None;
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let name = String::from_utf8_lossy(&buf[..end]).trim().to_string();
    (!name.is_empty() && !name.contains(char::is_whitespace)).then_some(name)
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

/// Put `text` at `path` whole, failing with `AlreadyExists` when a file is there: written
/// to a temp file, then hard-linked into place (atomic, on NFS too). Where the file system
/// has no hard links, an exclusive create and a write.
fn create_whole(path: &Path, text: &str) -> std::io::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = (|| {
        let mut f = crate::io::create_new(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    let linked = std::fs::hard_link(&tmp, path);
    // NFS may lose the reply of a link that was made: the temp file's link count tells.
    let made = linked.is_ok() || nlink(&tmp) == Some(2);
    let _ = std::fs::remove_file(&tmp);
    match linked {
        _ if made => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => Err(e),
        Err(_) => {
            let mut f = std::fs::OpenOptions::new().write(true).create_new(true).open(path)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()
        }
        Ok(()) => Ok(()),
    }
}

/// The link count of `path`.
fn nlink(path: &Path) -> Option<u64> {
    use std::os::unix::fs::MetadataExt as _;
    std::fs::symlink_metadata(path).ok().map(|m| m.nlink())
}

impl RunLock {
    /// Lock run dir `dir` (which must exist) for this process.
    ///
    /// # Errors
    /// The dir is locked by a live process, by one on another host or boot, or by a lock
    /// file rpgc cannot read, naming the holder and the lock; or the lock cannot be written.
    pub fn acquire(run: &Dir) -> Result<Self, RunError> {
        let (dir, path) = (run.root(), run.lock_path());
        let me = Owner::this_process();
        let text = me.to_text();
        for _ in 0..3 {
            match create_whole(&path, &text) {
                Ok(()) => return Ok(RunLock { path, text }),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let held = std::fs::read_to_string(&path).unwrap_or_default();
                    match Owner::parse(&held) {
                        Some(o) if o.on_this_machine(&me) && !alive(o.pid) => {
                            take_over(&path, &held)?;
                        }
                        Some(o) => return Err(in_use(dir, &path, &o, &me)),
                        None if !path.exists() => {} // Removed meanwhile: try again.
                        None => {
                            return Err(RunError::Refused(format!(
                                "{} is locked by {}, which names no process rpgc can read; if \
                                 no process trains in the dir, remove {} and run again",
                                dir.display(),
                                path.display(),
                                path.display()
                            )))
                        }
                    }
                }
                Err(e) => return Err(RunError::io(&path, e)),
            }
        }
        Err(RunError::Refused(format!("{}: cannot take the lock", path.display())))
    }

    /// The same lock after its run dir was renamed to `dir`.
    pub fn moved_to(mut self, dir: &Dir) -> Self {
        self.path = dir.lock_path();
        self
    }
}

/// Remove the stale lock at `path` whose text was `judged`: renamed aside first, so a lock
/// another process made in its place meanwhile is put back, not removed.
fn take_over(path: &Path, judged: &str) -> Result<(), RunError> {
    let aside = path.with_file_name(format!(".run.lock.stale-{}", std::process::id()));
    match std::fs::rename(path, &aside) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(RunError::io(path, e)),
    }
    if std::fs::read_to_string(&aside).unwrap_or_default() != judged {
        // Another process's fresh lock: back into place (if a third made one meanwhile,
        // that one stands).
        let _ = std::fs::hard_link(&aside, path);
    }
    std::fs::remove_file(&aside).map_err(|e| RunError::io(&aside, e))
}

/// The error for a lock held by `owner`, who may be alive.
fn in_use(dir: &Path, path: &Path, owner: &Owner, me: &Owner) -> RunError {
    if owner.on_this_machine(me) {
        return RunError::Refused(format!(
            "{} is in use: process {} is training in it ({}); wait for it or stop it",
            dir.display(),
            owner.pid,
            path.display()
        ));
    }
    let boot = owner.boot_id.as_deref().map(|b| format!(", boot {b}")).unwrap_or_default();
    let elsewhere =
        if owner.host == me.host { " (another boot or container of this host)" } else { "" };
    let host = if owner.host.is_empty() { "an unnamed host" } else { &owner.host };
    RunError::Refused(format!(
        "{} is in use: process {} on host {host}{boot}{elsewhere} holds its lock {}, and rpgc \
         cannot tell from here whether it still runs; wait for it, or once it is known dead \
         (its job ended, its node rebooted) remove {} and run again",
        dir.display(),
        owner.pid,
        path.display(),
        path.display()
    ))
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // Only this process's lock: one put in its place (by hand, by another node) stays.
        if std::fs::read_to_string(&self.path).is_ok_and(|t| t == self.text) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The `pid` line of the lock in `dir`.
    fn locked_pid(dir: &Path) -> String {
        let text = std::fs::read_to_string(Dir::new(dir).lock_path()).unwrap();
        text.lines().find_map(|l| l.strip_prefix("pid ")).unwrap_or_default().to_string()
    }

    #[test]
    fn a_live_holder_is_named_and_a_dead_one_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(&Dir::new(dir.path())).unwrap();
        let err = RunLock::acquire(&Dir::new(dir.path())).unwrap_err().to_string();
        assert!(err.contains(&format!("process {}", std::process::id())), "{err}");
        drop(lock);
        assert!(!Dir::new(dir.path()).lock_path().exists());
        // No process has pid u32::MAX - 1 (Linux caps pids far below).
        std::fs::write(Dir::new(dir.path()).lock_path(), format!("{}\n", u32::MAX - 1)).unwrap();
        let _lock = RunLock::acquire(&Dir::new(dir.path())).unwrap();
        assert_eq!(locked_pid(dir.path()), std::process::id().to_string());
    }

    #[test]
    fn the_lock_names_its_host_boot_and_process() {
        let dir = tempfile::tempdir().unwrap();
        let _lock = RunLock::acquire(&Dir::new(dir.path())).unwrap();
        let text = std::fs::read_to_string(Dir::new(dir.path()).lock_path()).unwrap();
        let me = Owner::this_process();
        assert!(!me.host.is_empty());
        assert!(text.contains(&format!("host {}\n", me.host)), "{text}");
        assert!(text.contains(&format!("pid {}\n", std::process::id())), "{text}");
        if let Some(boot) = &me.boot_id {
            assert!(text.contains(&format!("boot_id {boot}\n")), "{text}");
        }
        assert_eq!(Owner::parse(&text), Some(me));
    }

    /// A dead pid on this host, in this boot, is provably gone; the same pid on another host
    /// (or in another boot of this host) says nothing about the process that holds the lock.
    #[test]
    fn only_a_lock_of_this_host_and_boot_whose_process_is_dead_is_taken_over() {
        let me = Owner::this_process();
        let dead = u32::MAX - 1;
        let lock_text = |host: &str, boot: Option<&str>, ns: Option<&str>| {
            let mut t = format!("pid {dead}\nhost {host}\n");
            if let Some(b) = boot {
                t.push_str(&format!("boot_id {b}\n"));
            }
            if let Some(n) = ns {
                t.push_str(&format!("pid_ns {n}\n"));
            }
            t
        };
        let (boot, ns) = (me.boot_id.as_deref(), me.pid_ns.as_deref());
        let refused = [
            lock_text("some-other-node", boot, ns),
            lock_text(&me.host, Some("another-boot"), ns),
            lock_text(&me.host, boot, Some("pid:[1]")),
        ];
        for text in refused {
            let dir = tempfile::tempdir().unwrap();
            let path = Dir::new(dir.path()).lock_path();
            std::fs::write(&path, &text).unwrap();
            let err = RunLock::acquire(&Dir::new(dir.path())).unwrap_err().to_string();
            assert!(err.contains(&format!("process {dead}")), "{err}");
            assert!(err.contains("remove"), "says how to free it: {err}");
            assert!(err.contains(&path.display().to_string()), "{err}");
            assert!(!err.contains('\n'), "one line: {err}");
            assert_eq!(std::fs::read_to_string(&path).unwrap(), text, "left as it was");
        }
        let err = {
            let dir = tempfile::tempdir().unwrap();
            std::fs::write(
                Dir::new(dir.path()).lock_path(),
                lock_text("some-other-node", boot, ns),
            )
            .unwrap();
            RunLock::acquire(&Dir::new(dir.path())).unwrap_err().to_string()
        };
        assert!(err.contains("host some-other-node"), "{err}");
        if me.boot_id.is_some() {
            let dir = tempfile::tempdir().unwrap();
            std::fs::write(Dir::new(dir.path()).lock_path(), lock_text(&me.host, boot, ns))
                .unwrap();
            let _lock = RunLock::acquire(&Dir::new(dir.path())).unwrap();
            assert_eq!(locked_pid(dir.path()), std::process::id().to_string());
        }
    }

    #[test]
    fn an_unreadable_lock_is_refused_not_taken_over() {
        let dir = tempfile::tempdir().unwrap();
        let path = Dir::new(dir.path()).lock_path();
        std::fs::write(&path, "garbage").unwrap();
        let err = RunLock::acquire(&Dir::new(dir.path())).unwrap_err().to_string();
        assert!(err.contains(&path.display().to_string()) && err.contains("remove"), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "garbage");
    }

    /// A lock some other process put in place of this one's is not removed with this one.
    #[test]
    fn dropping_a_lock_leaves_another_holders_lock() {
        let dir = tempfile::tempdir().unwrap();
        let lock = RunLock::acquire(&Dir::new(dir.path())).unwrap();
        let path = Dir::new(dir.path()).lock_path();
        std::fs::write(&path, "pid 1\nhost some-other-node\n").unwrap();
        drop(lock);
        assert!(path.exists());
    }
}
