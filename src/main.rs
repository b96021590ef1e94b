//! The `mial` binary: parse the command line, set up the process, call the library, map
//! errors to exit codes. Everything else is `mial::cli`.

use std::process::ExitCode;

use clap::Parser;
use mial::cli::{args::Args, CliError};

/// Counts allocations per thread so `mial run` can report what each pipeline thread
/// allocates per tick (a thread-local increment per allocation; nothing else changes).
#[global_allocator]
static ALLOC: mial::telemetry::CountingAlloc = mial::telemetry::CountingAlloc;

fn main() -> ExitCode {
    let args = Args::parse();
    if std::env::var_os("MIAL_KEEP_HEAP").is_none_or(|v| v != "0") {
        mial::heap::keep_freed_memory();
    }
    let threads = match std::env::var("MIAL_THREADS") {
        Ok(n) => n.parse().map_err(|_| format!("MIAL_THREADS={n}: not a number")),
        Err(_) => Ok(mial::graph::default_threads()),
    };
    if let Err(e) = threads.and_then(mial::graph::set_threads) {
        eprintln!("mial: {e}");
        return ExitCode::FAILURE;
    }
    let stdout = std::io::stdout();
    match mial::cli::dispatch::run(args, &mut stdout.lock()) {
        Ok(()) => ExitCode::SUCCESS,
        // A closed pipe (`mial inspect … | head`) is not an error.
        Err(CliError::Io(e)) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("mial: {e}");
            ExitCode::FAILURE
        }
    }
}
