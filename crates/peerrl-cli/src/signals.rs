//! Ctrl-C (SIGINT) and SIGTERM (a cluster's time limit, a preemption) during a run. The first
//! asks the run to stop at its next point to resume from (`peerrl::run::control`): it writes its
//! checkpoint there, releases its lock and returns; the command then prints the command line
//! that resumes it and exits with 128 + the signal's number (130, 143), as a shell reports a
//! process the signal ended. A second signal ends the program at once, keeping what was
//! written before it.

use std::fmt;
use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};

use anyhow::{Context, Result};
use peerrl::run::RunError;
use peerrl::run::control::StopSignal;
use signal_hook::consts::{SIGINT, SIGTERM};

/// The handlers of SIGINT and SIGTERM, and the stop request they raise.
pub struct Signals {
    stop: StopSignal,
    received: Arc<AtomicI32>,
}

impl Signals {
    /// Installs the handlers. The handler only writes to a pipe (signal-hook's); a thread of
    /// this program reads it, raises the stop request and says so on stderr.
    pub fn install() -> Result<Self> {
        let stop = StopSignal::default();
        let received = Arc::new(AtomicI32::new(0));
        let mut incoming = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
            .context("installing the SIGINT and SIGTERM handlers")?;
        let (raise, record) = (stop.clone(), Arc::clone(&received));
        std::thread::spawn(move || {
            for signal in incoming.forever() {
                let name = signal_name(signal);
                if raise.is_requested() {
                    let _ = writeln!(
                        std::io::stderr(),
                        "{name} again: stopping now, keeping the checkpoints written so far"
                    );
                    std::process::exit(128 + signal);
                }
                record.store(signal, Ordering::SeqCst);
                raise.request();
                let _ = writeln!(
                    std::io::stderr(),
                    "{name}: stopping at the run's next point to resume from (a second {name} \
                     stops at once)"
                );
            }
        });
        Ok(Self { stop, received })
    }

    /// The stop request the handlers raise, for the runs to look at.
    pub fn stop(&self) -> StopSignal {
        self.stop.clone()
    }

    /// `result` as it is, or, for a run stopped on request, its stop told on stderr with the
    /// command that resumes it (`resume`: the arguments after the program's name) and returned
    /// as [`StoppedBySignal`].
    pub fn unless_stopped<T>(&self, result: Result<T, RunError>, resume: &[String]) -> Result<T> {
        match result {
            Err(RunError::Stopped { step, checkpoint }) => {
                eprintln!(
                    "{}: stopped after step {step}, with a checkpoint to resume from: {}",
                    signal_name(self.received()),
                    checkpoint.display()
                );
                Err(self.stopped(resume).into())
            }
            other => Ok(other?),
        }
    }

    /// Prints the command that resumes what stopped (`resume`: the arguments after the
    /// program's name) and returns the exit status to end with.
    pub fn stopped(&self, resume: &[String]) -> StoppedBySignal {
        let program = std::env::args_os()
            .next()
            .map_or("peerrl".to_string(), |p| p.to_string_lossy().into_owned());
        let words: Vec<String> = std::iter::once(program)
            .chain(resume.iter().cloned())
            .map(|word| shell_word(&word))
            .collect();
        eprintln!("resume with: {}", words.join(" "));
        StoppedBySignal {
            status: 128 + self.received(),
        }
    }

    /// Whether a signal has asked to stop.
    pub fn received_one(&self) -> bool {
        self.stop.is_requested()
    }

    fn received(&self) -> i32 {
        self.received.load(Ordering::SeqCst)
    }
}

/// A run that a signal stopped, told on stderr already; the program exits with `status`.
#[derive(Debug)]
pub struct StoppedBySignal {
    /// 128 + the signal's number.
    pub status: i32,
}

impl fmt::Display for StoppedBySignal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "stopped by {}", signal_name(self.status - 128))
    }
}

impl std::error::Error for StoppedBySignal {}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// `word` as one word of a POSIX shell: as it is when it holds only safe characters, else in
/// single quotes.
fn shell_word(word: &str) -> String {
    let safe = |c: char| c.is_ascii_alphanumeric() || "/._-=+%:,@".contains(c);
    if !word.is_empty() && word.chars().all(safe) {
        word.to_string()
    } else {
        format!("'{}'", word.replace('\'', r"'\''"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shell_words_quote_only_what_a_shell_would_split_or_expand() {
        assert_eq!(shell_word("runs/pic-td3-s0"), "runs/pic-td3-s0");
        assert_eq!(shell_word("my runs/a"), "'my runs/a'");
        assert_eq!(shell_word("it's"), r"'it'\''s'");
        assert_eq!(shell_word("$HOME"), "'$HOME'");
        assert_eq!(shell_word(""), "''");
    }
}
