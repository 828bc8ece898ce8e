//! The `rpgc` command-line tool; all logic lives in the library's `cli` module.

// A training update allocates many small tensors per tape op (a matrix-game update is
// thousands of them); mimalloc serves them faster than the system allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    rpgc::cli::main()
}
