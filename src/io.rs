//! Files in and out. Reading the files users name (specs, configs, replay scripts, matrix
//! game files): one function that refuses anything but a regular file before opening it (a
//! FIFO would block, `/dev/zero` never ends) and caps the bytes it actually reads, whatever
//! size the file system reports (devices report 0). Writing: [`write_atomic`], the one way
//! rpgc writes a whole file, so a kill or a crash leaves the old file or the new one. Naming
//! new output: [`fresh_dir`] and [`unused_path`], so a command run twice never writes over
//! what the first one made, and [`utc_rfc3339`] / [`utc_stamp`] for the times records and
//! names carry.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The cap on every text input (specs, configs, replays, game files): 1 MiB.
pub const MAX_INPUT_BYTES: u64 = 1 << 20;

/// The cap on a file a run dir holds in bulk (its metrics, its checkpoint): 64 GiB, past
/// anything a run within the update bound writes, so the cap refuses what is not a run's
/// file (a device, a FIFO, a file grown without end) rather than any real run.
pub const MAX_RUN_FILE_BYTES: u64 = 1 << 36;

/// The cap on one line of a run's records (`metrics.jsonl`): 16 MiB, a thousand times the
/// longest record rpgc writes, so a line past it is damage, not a record.
pub const MAX_RECORD_LINE_BYTES: usize = 1 << 24;

/// Why an input file could not be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error, miette::Diagnostic)]
pub enum InputError {
    /// The path does not exist or cannot be opened.
    #[error("cannot read `{path}`: {reason}")]
    #[diagnostic(code(rpgc::input), help("check the path"))]
    Open {
        /// The file.
        path: String,
        /// The OS error.
        reason: String,
    },
    /// A directory, FIFO, socket or device.
    #[error("`{path}` is {kind}, not a regular file")]
    #[diagnostic(code(rpgc::input), help("pass a plain file"))]
    NotRegular {
        /// The file.
        path: String,
        /// What it is instead (`a directory`, `a FIFO`, `a device`, ...).
        kind: &'static str,
    },
    /// More bytes than the cap.
    #[error("`{path}` is larger than {limit} bytes, the limit for this input")]
    #[diagnostic(code(rpgc::input), help("is this the right file?"))]
    TooLarge {
        /// The file.
        path: String,
        /// The cap.
        limit: u64,
    },
    /// Text inputs must be UTF-8.
    #[error("`{path}` is not UTF-8 text (invalid byte at offset {offset})")]
    #[diagnostic(code(rpgc::input), help("this input is plain text"))]
    NotUtf8 {
        /// The file.
        path: String,
        /// Offset of the first invalid byte.
        offset: usize,
    },
}

impl InputError {
    /// The file the error is about.
    pub fn path(&self) -> &str {
        match self {
            InputError::Open { path, .. }
            | InputError::NotRegular { path, .. }
            | InputError::TooLarge { path, .. }
            | InputError::NotUtf8 { path, .. } => path,
        }
    }
}

fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    let ty = meta.file_type();
    if ty.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if ty.is_fifo() {
            return "a FIFO";
        }
        if ty.is_socket() {
            return "a socket";
        }
        if ty.is_char_device() || ty.is_block_device() {
            return "a device";
        }
    }
    "not a regular file"
}

/// The bytes of regular file `path`, at most `limit` of them (more is an error).
pub fn read_capped(path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    let name = || path.display().to_string();
    let open_err = |e: std::io::Error| InputError::Open { path: name(), reason: e.to_string() };
    // Checked before opening: opening a FIFO blocks until a writer appears.
    let meta = std::fs::metadata(path).map_err(open_err)?;
    if !meta.is_file() {
        return Err(InputError::NotRegular { path: name(), kind: kind_of(&meta) });
    }
    let file = std::fs::File::open(path).map_err(open_err)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes).map_err(open_err)?;
    if bytes.len() as u64 > limit {
        return Err(InputError::TooLarge { path: name(), limit });
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text.
pub fn read_text(path: &Path, limit: u64) -> Result<String, InputError> {
    String::from_utf8(read_capped(path, limit)?).map_err(|e| InputError::NotUtf8 {
        path: path.display().to_string(),
        offset: e.utf8_error().valid_up_to(),
    })
}

/// Why [`write_atomic`] could not write a file.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error, miette::Diagnostic)]
#[error("cannot write `{path}`: {reason}")]
#[diagnostic(code(rpgc::output))]
pub struct WriteError {
    /// The file to write.
    pub path: String,
    /// The OS error.
    pub reason: String,
}

impl WriteError {
    fn at(path: &Path, e: std::io::Error) -> Self {
        WriteError { path: path.display().to_string(), reason: e.to_string() }
    }
}

/// Whether `path` could be written now: its folder exists and takes a new file (a probe
/// file is made there and removed), so a command can refuse before long work whose output
/// would then fail to land.
///
/// # Errors
/// The folder is missing or refuses a new file, naming `path`.
pub fn check_writable(path: &Path) -> Result<(), WriteError> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let probe = dir.join(format!(".rpgc-probe-{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| WriteError::at(path, e))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Refuse `root.join(rel)` when it or any folder between `root` and it is a symbolic link
/// (`root` itself is the caller's to check): rpgc writes nothing through a link inside a
/// folder it owns, so a link there can never send a write out of it. Missing paths pass.
///
/// # Errors
/// The first link, naming it.
pub fn refuse_links_below(root: &Path, rel: &Path) -> Result<(), WriteError> {
    let mut path = root.to_path_buf();
    for c in rel.components() {
        path.push(c);
        match std::fs::symlink_metadata(&path) {
            Ok(m) if m.file_type().is_symlink() => {
                return Err(WriteError {
                    path: path.display().to_string(),
                    reason: "it is a symbolic link, and rpgc writes nothing through a link \
                             inside a folder it owns: put the file or folder itself there"
                        .into(),
                })
            }
            Ok(_) => {}
            Err(_) => return Ok(()),
        }
    }
    Ok(())
}

/// Write `bytes` to `path` through a temp file in the same directory (so the rename stays on
/// one file system) that is synced before it is renamed onto `path`, and the directory synced
/// after, so that even a crash right after leaves either the old file or the whole new one.
/// The directory must exist: a missing one is more often a mistyped path than a wish.
///
/// # Errors
/// The temp file cannot be written or the rename fails; the temp file is removed then.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty());
    let tmp = PathBuf::from(temp_name(path.as_os_str()));
    let written = (|| {
        let mut f = create_new(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })()
    .map_err(|e| WriteError::at(path, e))
    .and_then(|()| std::fs::rename(&tmp, path).map_err(|e| WriteError::at(path, e)));
    if written.is_err() {
        // Best effort: the temp file may never have been made.
        let _ = std::fs::remove_file(&tmp);
        return written;
    }
    // Persist the rename itself; not every platform can open a directory.
    if let Ok(d) = std::fs::File::open(dir.unwrap_or(Path::new("."))) {
        let _ = d.sync_all();
    }
    Ok(())
}

/// The temp file name [`write_atomic`] and [`write_atomic_below`] write `name` through:
/// `NAME.PID-N.tmp`. The pid and a counter keep two writers (two processes on one folder,
/// or two threads) off each other's temp file; the rename still makes the last one win
/// whole.
fn temp_name(name: &std::ffi::OsStr) -> std::ffi::OsString {
    static WRITES: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let mut tmp = name.to_owned();
    tmp.push(format!(".{}-{n}.tmp", std::process::id()));
    tmp
}

/// A new file at `path`, never opened through a link: a name already taken (a temp file a
/// killed process left behind with this process's id, or a link someone put there) is
/// removed (the link itself, never what it points to) and the file made anew, once.
pub(crate) fn create_new(path: &Path) -> std::io::Result<std::fs::File> {
    let open = || {
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        std::os::unix::fs::OpenOptionsExt::custom_flags(&mut options, libc::O_NOFOLLOW);
        options.open(path)
    };
    match open() {
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            std::fs::remove_file(path)?;
            open()
        }
        other => other,
    }
}

/// [`write_atomic`] for `root.join(rel)`, without following a symbolic link in any folder
/// between `root` and the file, even one made while the file is written: each folder below
/// `root` is opened relative to the one above with `O_NOFOLLOW`, missing ones are made, and
/// the temp file is made and renamed inside the last one opened. `root` itself is the
/// caller's to check. [`refuse_links_below`] checks the same ahead of long work, to refuse
/// before it; this closes the gap between that check and the write.
///
/// # Errors
/// A folder on the way is a link or cannot be made or opened, or the file cannot be
/// written; the temp file is removed then.
#[cfg(unix)]
pub fn write_atomic_below(root: &Path, rel: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    use std::os::fd::{AsRawFd, FromRawFd};
    let target = root.join(rel);
    let err = |e: std::io::Error| WriteError::at(&target, e);
    let name = rel.file_name().ok_or_else(|| err(std::io::ErrorKind::InvalidInput.into()))?;
    let mut dir =
        std::fs::File::open(if root.as_os_str().is_empty() { Path::new(".") } else { root })
            .map_err(err)?;
    let folders = rel.parent().into_iter().flat_map(Path::components);
    for folder in folders {
        let std::path::Component::Normal(folder) = folder else {
            return Err(err(std::io::ErrorKind::InvalidInput.into()));
        };
        let c = c_name(folder.as_encoded_bytes()).map_err(err)?;
        // SAFETY: `dir` is an open directory and `c` a NUL-terminated name; the call only
        // makes a folder (an existing one is fine, checked by the open below).
        let made = unsafe { libc::mkdirat(dir.as_raw_fd(), c.as_ptr(), 0o777) };
        if made != 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::AlreadyExists {
                return Err(err(e));
            }
        }
        let flags = libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC;
        // SAFETY: as above; a non-negative result is a new descriptor this code owns.
        let fd = unsafe { libc::openat(dir.as_raw_fd(), c.as_ptr(), flags) };
        if fd < 0 {
            let e = std::io::Error::last_os_error();
            return Err(
                if e.raw_os_error() == Some(libc::ELOOP) || e.raw_os_error() == Some(libc::ENOTDIR)
                {
                    WriteError {
                        path: root.join(rel.parent().unwrap_or(rel)).display().to_string(),
                        reason: "a folder on the way is a symbolic link or not a folder, and rpgc \
                             writes nothing through a link inside a folder it owns"
                            .into(),
                    }
                } else {
                    err(e)
                },
            );
        }
        // SAFETY: `fd` was just opened and is owned by nobody else.
        dir = unsafe { std::fs::File::from_raw_fd(fd) };
    }
    let tmp = c_name(temp_name(name).as_encoded_bytes()).map_err(err)?;
    let final_name = c_name(name.as_encoded_bytes()).map_err(err)?;
    let open_tmp = || {
        let flags =
            libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL | libc::O_NOFOLLOW | libc::O_CLOEXEC;
        // SAFETY: `dir` is an open directory, `tmp` NUL-terminated; the mode is what
        // `File::create` gives, before the umask.
        let fd =
            unsafe { libc::openat(dir.as_raw_fd(), tmp.as_ptr(), flags, 0o666 as libc::c_uint) };
        if fd < 0 {
            Err(std::io::Error::last_os_error())
        } else {
            // SAFETY: `fd` was just opened and is owned by nobody else.
            Ok(unsafe { std::fs::File::from_raw_fd(fd) })
        }
    };
    let unlink_tmp = || {
        // SAFETY: removes the temp name inside `dir` (never a folder, never through a link).
        unsafe { libc::unlinkat(dir.as_raw_fd(), tmp.as_ptr(), 0) };
    };
    let written = (|| {
        let mut f = match open_tmp() {
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                unlink_tmp();
                open_tmp()?
            }
            other => other?,
        };
        f.write_all(bytes)?;
        f.sync_all()?;
        let (d, t, n) = (dir.as_raw_fd(), tmp.as_ptr(), final_name.as_ptr());
        // SAFETY: both names are inside the open directory `dir`; rename replaces a link at
        // the final name instead of following it.
        if unsafe { libc::renameat(d, t, d, n) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(())
    })();
    if let Err(e) = written {
        unlink_tmp();
        return Err(err(e));
    }
    let _ = dir.sync_all();
    Ok(())
}

/// [`write_atomic`] for `root.join(rel)`, folders made as needed (platforms without
/// `openat` check each folder for a link first, which leaves a gap the Unix version closes).
///
/// # Errors
/// As [`write_atomic`], or a folder on the way is a link.
#[cfg(not(unix))]
pub fn write_atomic_below(root: &Path, rel: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    refuse_links_below(root, rel)?;
    let path = root.join(rel);
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| WriteError::at(&path, e))?;
    }
    write_atomic(&path, bytes)
}

/// A path component as the C string a system call takes.
#[cfg(unix)]
fn c_name(bytes: &[u8]) -> std::io::Result<std::ffi::CString> {
    std::ffi::CString::new(bytes).map_err(|_| std::io::ErrorKind::InvalidInput.into())
}

/// `bytes` gzipped at the best compression, with no file name or time in the header, so the
/// same bytes always give the same file.
pub fn gzip(bytes: &[u8]) -> Vec<u8> {
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    // Writing into a Vec cannot fail.
    let _ = gz.write_all(bytes);
    gz.finish().unwrap_or_default()
}

/// Days since 1970-01-01 as a proleptic Gregorian `(year, month, day)` (Howard Hinnant's
/// `civil_from_days`), so times are written without a calendar dependency.
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// `time` in UTC to the second: `(year, month, day, hour, minute, second)`. Times before
/// 1970 (a clock gone wrong) read as 1970-01-01.
fn utc_parts(time: std::time::SystemTime) -> (i64, u32, u32, u64, u64, u64) {
    let secs = time.duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (y, m, d) = civil_from_days((secs / 86_400) as i64);
    let t = secs % 86_400;
    (y, m, d, t / 3600, t / 60 % 60, t % 60)
}

/// `time` as RFC 3339 UTC to the second, `2026-12-24T01:09:59Z`.
pub fn utc_rfc3339(time: std::time::SystemTime) -> String {
    let (y, mo, d, h, mi, s) = utc_parts(time);
    format!("{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}Z")
}

/// `time` in UTC for a file name, `20261224-010959`: sorts as time does.
pub fn utc_stamp(time: std::time::SystemTime) -> String {
    let (y, mo, d, h, mi, s) = utc_parts(time);
    format!("{y:04}{mo:02}{d:02}-{h:02}{mi:02}{s:02}")
}

/// `path` when nothing lies there, else the first of `path-2`, `path-3`, … where nothing
/// does (a dangling symlink counts as something).
pub fn unused_path(path: &Path) -> PathBuf {
    let taken = |p: &Path| p.symlink_metadata().is_ok();
    if !taken(path) {
        return path.to_path_buf();
    }
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    (2u64..)
        .map(|k| path.with_file_name(format!("{name}-{k}")))
        .find(|p| !taken(p))
        .unwrap_or_else(|| path.to_path_buf())
}

/// A folder for a command's new output named after `base`: `base` itself when it does not
/// exist or is an empty folder, else `base-STAMP` ([`utc_stamp`] of now, then `-2`, `-3`, …
/// where that is taken too), so running a command again never writes into what it wrote.
pub fn fresh_dir(base: &Path) -> PathBuf {
    let empty = std::fs::read_dir(base).is_ok_and(|mut d| d.next().is_none());
    if !base.exists() || empty {
        return base.to_path_buf();
    }
    let name = base.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stamp = utc_stamp(std::time::SystemTime::now());
    unused_path(&base.with_file_name(format!("{name}-{stamp}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_times_are_written_as_the_calendar_reads_them() {
        let at = |secs: u64| std::time::UNIX_EPOCH + std::time::Duration::from_secs(secs);
        assert_eq!(utc_rfc3339(at(0)), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day of a century year) and 2026-12-24 01:09:59.
        assert_eq!(utc_rfc3339(at(951_782_400)), "2000-02-29T00:00:00Z");
        assert_eq!(utc_rfc3339(at(1_798_074_599)), "2026-12-24T01:09:59Z");
        assert_eq!(utc_stamp(at(1_798_074_599)), "20261224-010959");
    }

    /// A link put in place of a folder below the root, after any check, sends no write out
    /// of the root: the write is refused and the folder the link points to stays empty.
    /// Missing folders are made; a link at the file's own name is replaced, not followed.
    #[cfg(unix)]
    #[test]
    fn writes_below_a_root_never_follow_a_link() {
        let tmp = tempfile::tempdir().unwrap();
        let (root, outside) = (tmp.path().join("run"), tmp.path().join("outside"));
        std::fs::create_dir_all(&root).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        write_atomic_below(&root, Path::new("a/b/f.bin"), b"one").unwrap();
        assert_eq!(std::fs::read(root.join("a/b/f.bin")).unwrap(), b"one");
        std::fs::remove_dir_all(root.join("a")).unwrap();
        std::os::unix::fs::symlink(&outside, root.join("a")).unwrap();
        let e = write_atomic_below(&root, Path::new("a/f.bin"), b"two").unwrap_err();
        assert!(e.reason.contains("symbolic link"), "{e}");
        assert_eq!(std::fs::read_dir(&outside).unwrap().count(), 0, "nothing written outside");
        let victim = outside.join("victim");
        std::fs::write(&victim, "keep").unwrap();
        std::os::unix::fs::symlink(&victim, root.join("f.bin")).unwrap();
        write_atomic_below(&root, Path::new("f.bin"), b"three").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        assert!(!root.join("f.bin").symlink_metadata().unwrap().file_type().is_symlink());
        assert_eq!(std::fs::read(root.join("f.bin")).unwrap(), b"three");
    }

    /// A link waiting at the temp file's name (the names are predictable: the pid and a
    /// counter) is removed, never written through.
    #[cfg(unix)]
    #[test]
    fn a_link_at_a_temp_name_is_not_written_through() {
        let tmp = tempfile::tempdir().unwrap();
        let victim = tmp.path().join("victim");
        std::fs::write(&victim, "keep").unwrap();
        let path = tmp.path().join("f");
        let planted = tmp.path().join(format!(".lock.{}.tmp", std::process::id()));
        std::os::unix::fs::symlink(&victim, &planted).unwrap();
        let mut f = create_new(&planted).unwrap();
        f.write_all(b"mine").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep");
    }

    #[test]
    fn fresh_dirs_never_name_a_folder_that_holds_something() {
        let tmp = tempfile::tempdir().unwrap();
        let base = tmp.path().join("runs/x");
        assert_eq!(fresh_dir(&base), base);
        std::fs::create_dir_all(&base).unwrap();
        assert_eq!(fresh_dir(&base), base, "an empty folder is used as it is");
        std::fs::write(base.join("f"), "").unwrap();
        let fresh = fresh_dir(&base);
        let name = fresh.file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with("x-") && name.len() == "x-20261224-010959".len(), "{name}");
        std::fs::create_dir(&fresh).unwrap();
        assert_eq!(unused_path(&fresh), fresh.with_file_name(format!("{name}-2")));
    }

    /// Two writers of one file (two `study run` on one `--out`, two threads) never share a temp file: every
    /// write succeeds and the file is always one writer's bytes, whole.
    #[test]
    fn concurrent_atomic_writes_of_one_file_each_succeed_whole() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("report.md");
        let contents = [vec![b'a'; 64 * 1024], vec![b'b'; 32 * 1024]];
        std::thread::scope(|s| {
            for bytes in &contents {
                let path = &path;
                s.spawn(move || {
                    for _ in 0..200 {
                        write_atomic(path, bytes).expect("each write succeeds");
                    }
                });
            }
        });
        let last = std::fs::read(&path).unwrap();
        assert!(contents.contains(&last), "the file is one writer's bytes, whole");
        let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(left.len(), 1, "no temp file left behind");
    }

    #[test]
    fn atomic_writes_replace_the_whole_file_and_leave_no_temp() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.json");
        let missing = dir.path().join("no").join("a.json");
        assert!(write_atomic(&missing, b"x").is_err(), "a missing folder is not made");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(path.parent().unwrap()).unwrap().collect();
        assert_eq!(names.len(), 1, "{names:?}");
        let err = write_atomic(dir.path(), b"x").unwrap_err();
        assert!(err.to_string().contains(&dir.path().display().to_string()), "{err}");
    }

    #[test]
    fn regular_files_are_read_up_to_the_cap() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.txt");
        std::fs::write(&path, "hello").unwrap();
        assert_eq!(read_text(&path, 5).unwrap(), "hello");
        assert!(matches!(read_text(&path, 4), Err(InputError::TooLarge { limit: 4, .. })));
        std::fs::write(&path, [0xff, 0xfe]).unwrap();
        assert!(matches!(read_text(&path, 10), Err(InputError::NotUtf8 { offset: 0, .. })));
        let missing = dir.path().join("missing");
        assert!(matches!(read_text(&missing, 10), Err(InputError::Open { .. })));
        let err = read_text(dir.path(), 10).unwrap_err();
        assert!(err.to_string().contains("a directory"), "{err}");
    }

    #[cfg(unix)]
    #[test]
    fn devices_and_fifos_are_refused_without_blocking() {
        for dev in ["/dev/zero", "/dev/urandom"] {
            let err = read_capped(Path::new(dev), MAX_INPUT_BYTES).unwrap_err();
            assert_eq!(err, InputError::NotRegular { path: dev.into(), kind: "a device" });
            assert!(err.to_string().contains(dev));
        }
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        if made.map(|s| s.success()).unwrap_or(false) {
            let err = read_capped(&fifo, MAX_INPUT_BYTES).unwrap_err();
            assert!(err.to_string().contains("a FIFO"), "{err}");
        }
    }
}
