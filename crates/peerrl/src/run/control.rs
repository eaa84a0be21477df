//! What a running loop tells whoever watches it: how far the peer search and the steps have
//! come, and each evaluation. The loops hand these reports to a [`ProgressSink`]; the
//! command-line tool draws them as a bar or writes them as lines, so the library itself never
//! prints.

use std::fmt;
use std::sync::Arc;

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
/// use peerrl::run::progress::{Progress, ProgressSink};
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
