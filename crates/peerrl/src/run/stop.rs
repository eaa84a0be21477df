//! A request to stop a run before its end, as a cluster's time limit or a user's Ctrl-C makes
//! it. The library installs no signal handler: the program that runs it sets the flag (from a
//! handler of its own), and the loops look at it once per step.
//!
//! What a loop does when it sees the request:
//! - offline training (`train.rs`) finishes the step under way, writes a checkpoint at that
//!   step (a resume point like any other) and returns [`RunError::Stopped`];
//! - online training and fine-tuning (`online.rs`, `finetune.rs`) can resume only from an
//!   episode start, so they play the episode under way to its end (at most the environment's
//!   time limit), write a resume point there and return [`RunError::Stopped`]; where the run's
//!   last step comes first, it simply finishes.
//!
//! In every case the run's lock is released on the way out, and `--resume` continues the run
//! bit for bit as if it had never stopped.
//!
//! [`RunError::Stopped`]: super::RunError::Stopped

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A shared flag that asks the runs holding it to stop; the default is never raised.
///
/// ```
/// use peerrl::run::stop::StopSignal;
///
/// let signal = StopSignal::default();
/// let held_by_a_run = signal.clone();
/// assert!(!held_by_a_run.is_requested());
/// signal.request();
/// assert!(held_by_a_run.is_requested());
/// ```
#[derive(Clone, Debug, Default)]
pub struct StopSignal(Arc<AtomicBool>);

impl StopSignal {
    /// Asks every run holding this signal (or a clone of it) to stop.
    pub fn request(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop has been asked for.
    pub fn is_requested(&self) -> bool {
        self.0.load(Ordering::Acquire)
    }
}

/// What the stop tests of each loop share.
#[cfg(test)]
pub(crate) mod testing {
    use super::StopSignal;
    use crate::run::control::{Progress, ProgressSink};
    use crate::run::train::TrainOptions;

    /// Options whose stop signal is raised as step `at` is done, as a signal would arrive then.
    pub(crate) fn stopping_after(at: u64) -> TrainOptions {
        let stop = StopSignal::default();
        let raise = stop.clone();
        TrainOptions {
            progress: ProgressSink::new(move |progress| {
                if let Progress::Step { step, .. } = progress
                    && *step == at
                {
                    raise.request();
                }
            }),
            stop,
            ..TrainOptions::default()
        }
    }
}
