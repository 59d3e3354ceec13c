//! `histnav` — the command-line front end. Every verb is a thin wrapper over the library.

mod cli;

use clap::{CommandFactory, FromArgMatches};
use std::process::ExitCode;

fn main() -> ExitCode {
    // Output piped into `head` and the like: end quietly when the reader goes away, as
    // Unix tools do, instead of panicking in `println!` (Rust ignores SIGPIPE by default).
    #[cfg(unix)]
    // SAFETY: restoring a signal's default disposition at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    // SIGINT and SIGTERM (Ctrl-C, a scheduler's preemption): episode sets start no new
    // episode, those running finish and are journaled; a second signal ends at once.
    #[cfg(unix)]
    // SAFETY: installing async-signal-safe handlers (an atomic store, `_exit`) at start-up.
    unsafe {
        libc::signal(libc::SIGINT, on_stop as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop as *const () as libc::sighandler_t);
    }
    // The matches too: `run` records which options were given, not left at their defaults.
    let matches = cli::Cli::command().get_matches();
    let args = cli::Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let filter = tracing_subscriber::EnvFilter::try_from_env("RUST_LOG").unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .with_target(true)
        .init();
    match cli::dispatch(args, &matches) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if !e.error.is::<cli::Quiet>() {
                eprintln!("error: {}", cli::describe(&e.error));
            }
            ExitCode::from(e.code)
        }
    }
}

#[cfg(unix)]
extern "C" fn on_stop(_: libc::c_int) {
    if histnav::run::journal::STOP.swap(true, std::sync::atomic::Ordering::SeqCst) {
        // SAFETY: `_exit` is async-signal-safe.
        unsafe { libc::_exit(130) }
    }
}
