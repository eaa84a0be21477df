//! How a run's progress shows on stderr. In a terminal: a bar with its rate in steps per second
//! and the last evaluation. Anywhere else (nohup, Slurm, a pipe), where a bar draws nothing: a
//! line at each evaluation and at least every [`LINE_EVERY`] in between, with the step, the
//! rate, the time left and the last evaluation's return and normalised score.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressState, ProgressStyle};
use peerrl::run::control::{Progress, ProgressSink};
use peerrl::run::progress_lines::{line_sink, rate_text};
use peerrl::run::rollout::EvalResult;

/// The progress of the run called `label`: a bar where stderr is a terminal, else lines;
/// nothing when `quiet`.
pub fn shown(label: &str, quiet: bool) -> ProgressSink {
    if quiet {
        ProgressSink::default()
    } else if std::io::stderr().is_terminal() {
        bars(label)
    } else {
        lines(label)
    }
}

/// The progress of the run called `label` as lines on stderr, whatever stderr is (a sweep's
/// runs go in parallel, and their bars would draw over one another).
pub fn lines(label: &str) -> ProgressSink {
    line_sink(label, |line| {
        // A line that cannot be written must not end the run.
        let _ = writeln!(std::io::stderr(), "{line}");
    })
}

/// The progress of the run called `label` as bars: one for the peer search, one for the steps.
fn bars(label: &str) -> ProgressSink {
    let bars = Mutex::new(Bars {
        label: label.to_string(),
        peer_search: None,
        steps: None,
        message: String::new(),
    });
    ProgressSink::new(move |progress| {
        bars.lock()
            .unwrap_or_else(|p| p.into_inner())
            .show(progress)
    })
}

struct Bars {
    label: String,
    peer_search: Option<ProgressBar>,
    steps: Option<ProgressBar>,
    /// The last evaluation in words, shown after the step bar.
    message: String,
}

impl Bars {
    fn show(&mut self, progress: &Progress<'_>) {
        match *progress {
            Progress::PeerSearch { done, total } => {
                let bar = match &self.peer_search {
                    Some(bar) if !bar.is_finished() => bar,
                    _ => self
                        .peer_search
                        .insert(new_bar(total, "peer index", "states/s")),
                };
                bar.set_position(done);
                if done >= total {
                    bar.finish_and_clear();
                }
            }
            Progress::Step { step, total } => {
                if let Some(search) = self.peer_search.take() {
                    search.finish_and_clear();
                }
                let bar = self.steps.get_or_insert_with(|| {
                    let bar = new_bar(total, &self.label, "steps/s").with_position(step - 1);
                    bar.set_message(self.message.clone());
                    bar
                });
                bar.set_position(step);
                if step >= total {
                    bar.finish_and_clear();
                }
            }
            Progress::Evaluation { result, .. } => {
                self.message = evaluation_text(result);
                if let Some(bar) = &self.steps {
                    bar.set_message(self.message.clone());
                }
            }
        }
    }
}

fn evaluation_text(result: &EvalResult) -> String {
    let mut text = format!(
        "return {:.2} success {:.0}%",
        result.mean_return,
        100.0 * result.success_rate
    );
    if let Some(score) = result.normalized_score {
        text += &format!(" score {score:.1}");
    }
    text
}

/// A bar of `len` on stderr, its rate written by [`rate_text`] (`unit` for other units).
fn new_bar(len: u64, label: &str, unit: &'static str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    let rate = move |state: &ProgressState, w: &mut dyn std::fmt::Write| {
        let text = rate_text(state.per_sec());
        let _ = write!(w, "{}", text.replace("steps/s", unit));
    };
    if let Ok(style) =
        ProgressStyle::with_template("{prefix:>10} {bar:30} {pos}/{len} {rate:>14} eta {eta} {msg}")
    {
        bar.set_style(style.with_key("rate", rate));
    }
    bar.set_prefix(label.to_string());
    bar
}
