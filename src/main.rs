//! The `rpgc` command-line tool; all logic lives in the library's `cli` module.

// A training update allocates many small tensors per tape op (a matrix-game update is
// thousands of them); mimalloc serves them faster than the system allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

extern "C" {
    // mimalloc's option accessors (linked in with the allocator above).
    fn mi_option_set(option: std::ffi::c_int, value: std::ffi::c_long);
    #[cfg(test)]
    fn mi_option_get(option: std::ffi::c_int) -> std::ffi::c_long;
}

/// `mi_option_purge_delay` in mimalloc v3's `mi_option_t` (the `mimalloc` crate's default
/// version; the test below checks the index by the option's unique default).
const MI_OPTION_PURGE_DELAY: std::ffi::c_int = 15;

fn main() -> std::process::ExitCode {
    // Never hand freed memory back to the OS: each update frees and re-allocates the same
    // few hundred MB of tensors, and with mimalloc's default purging (after 1 s) a STORM
    // AD-RPG update spent a third of its time in the kernel zeroing re-faulted pages. The
    // resident size stays at the run's peak, which an update reaches anyway.
    // SAFETY: a plain setter of an integer option, called before any other thread exists.
    unsafe { mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    // A closed pipe ends rpgc quietly, as it ends other Unix tools (`rpgc env list | head -1`):
    // Rust ignores SIGPIPE, so every print to a closed stdout would panic instead.
    // SAFETY: setting a signal's disposition, before any other thread exists.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL)
    };
    rpgc::cli::main()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_purge_delay_option_has_the_index_we_set() {
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_some() {
            return;
        }
        // SAFETY: a plain getter of an integer option.
        let value = unsafe { mi_option_get(MI_OPTION_PURGE_DELAY) };
        // mimalloc v3's default purge delay (ms); no neighbouring option defaults to it.
        assert_eq!(value, 1000);
    }
}
