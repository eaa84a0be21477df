//! Printing that never panics: `print!`, `println!` and `eprintln!` for the whole binary,
//! shadowing the standard ones, which panic when a write fails.
//!
//! The usual failure is a closed pipe: `peerrl datasets list | head -1` closes stdout as soon as
//! `head` has its line. Like `ripgrep`, peerrl then ends quietly with exit 0: the command still
//! finishes its work (the files it writes are written), what it would have printed is dropped,
//! and `main` asks [`stdout_failure`] at the end whether stdout failed in any other way (a full
//! disk), which is an error. A failed write to stderr is dropped: there is nowhere left to say so.

use std::fmt;
use std::io::{self, Write};
use std::sync::OnceLock;

/// The first error a write to stdout met; later output is dropped.
static STDOUT_ERROR: OnceLock<io::Error> = OnceLock::new();

/// Writes to stdout unless a write has failed before, keeping the first failure.
pub fn write_stdout(args: fmt::Arguments) {
    if STDOUT_ERROR.get().is_some() {
        return;
    }
    if let Err(error) = io::stdout().lock().write_fmt(args) {
        let _ = STDOUT_ERROR.set(error);
    }
}

/// Writes to stderr, dropping a failure.
pub fn write_stderr(args: fmt::Arguments) {
    let _ = io::stderr().lock().write_fmt(args);
}

/// Flushes stdout and returns how writing to it failed, if it failed other than by the reader
/// closing the pipe.
pub fn stdout_failure() -> Option<&'static io::Error> {
    if STDOUT_ERROR.get().is_none()
        && let Err(error) = io::stdout().lock().flush()
    {
        let _ = STDOUT_ERROR.set(error);
    }
    STDOUT_ERROR
        .get()
        .filter(|error| error.kind() != io::ErrorKind::BrokenPipe)
}

macro_rules! print {
    ($($arg:tt)*) => {
        $crate::output::write_stdout(format_args!($($arg)*))
    };
}

macro_rules! println {
    () => {
        $crate::output::write_stdout(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::write_stdout(format_args!("{}\n", format_args!($($arg)*)))
    };
}

macro_rules! eprintln {
    () => {
        $crate::output::write_stderr(format_args!("\n"))
    };
    ($($arg:tt)*) => {
        $crate::output::write_stderr(format_args!("{}\n", format_args!($($arg)*)))
    };
}
