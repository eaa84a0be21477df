//! What passes between a running loop and the program that runs it: reports out, a stop request
//! in.
//!
//! What a running loop tells whoever watches it: how far the peer search and the steps have
//! come, and each evaluation. The loops hand these reports to a [`ProgressSink`]; the
//! command-line tool draws them as a bar or writes them as lines, so the library itself never
//! prints.
//!
//! A request to stop a run before its end ([`StopSignal`]), as a cluster's time limit or a
//! user's Ctrl-C makes it. The library installs no signal handler: the program that runs it sets
//! the flag (from a handler of its own), and the loops look at it once per step. What a loop
//! does when it sees the request:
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

use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use super::rollout::EvalResult;

/// One report of a running loop.
#[derive(Clone, Copy, Debug)]
pub enum Progress<'a> {
    /// The peer search has searched `done` of its `total` dataset states.
    PeerSearch {
        /// States searched so far; reports come in order, the last with `done == total`.
        done: u64,
        /// States to search.
        total: u64,
    },
    /// Step `step` of `total` is done: a gradient step offline, an environment step online.
    Step {
        /// The step just done.
        step: u64,
        /// The run's last step.
        total: u64,
    },
    /// The policy was evaluated after step `step` (step 0: before any, as fine-tuning does).
    Evaluation {
        /// The step evaluated at.
        step: u64,
        /// The run's last step.
        total: u64,
        /// The evaluation.
        result: &'a EvalResult,
    },
}

/// Where a loop's [`Progress`] goes; the default hears nothing.
///
/// ```
/// use std::sync::{Arc, Mutex};
/// use peerrl::run::control::{Progress, ProgressSink};
///
/// let steps = Arc::new(Mutex::new(Vec::new()));
/// let heard = Arc::clone(&steps);
/// let sink = ProgressSink::new(move |progress| {
///     if let Progress::Step { step, .. } = progress {
///         heard.lock().unwrap().push(*step);
///     }
/// });
/// sink.report(&Progress::Step { step: 1, total: 2 });
/// ProgressSink::default().report(&Progress::Step { step: 2, total: 2 });
/// assert_eq!(*steps.lock().unwrap(), [1]);
/// ```
#[derive(Clone, Default)]
pub struct ProgressSink(Option<Arc<Listener>>);

/// What a [`ProgressSink`] calls with each report.
type Listener = dyn Fn(&Progress<'_>) + Send + Sync;

impl ProgressSink {
    /// A sink that calls `listener` with every report, from the thread that makes it (the
    /// peer search reports from several threads at once).
    pub fn new(listener: impl Fn(&Progress<'_>) + Send + Sync + 'static) -> Self {
        Self(Some(Arc::new(listener)))
    }

    /// Passes `progress` to the listener, if there is one.
    pub fn report(&self, progress: &Progress<'_>) {
        if let Some(listener) = &self.0 {
            listener(progress);
        }
    }
}

impl fmt::Debug for ProgressSink {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(if self.0.is_some() {
            "ProgressSink(listening)"
        } else {
            "ProgressSink(none)"
        })
    }
}

/// A shared flag that asks the runs holding it to stop; the default is never raised.
///
/// ```
/// use peerrl::run::control::StopSignal;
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
