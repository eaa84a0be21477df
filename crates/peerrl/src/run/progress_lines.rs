//! Progress in words: the line a program that draws no bar writes for a run's [`Progress`] (at
//! each evaluation, and at least every [`LINE_EVERY`] between), with the step, the rate, the time
//! left and the last evaluation's return and normalised score. Only the words are made here;
//! the program writing them (the command-line tool, the Python module) decides where they go.

use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::control::{Progress, ProgressSink};

/// The longest a run writes no line when no terminal shows its bar.
pub const LINE_EVERY: Duration = Duration::from_secs(60);

/// Decides when a progress line is due and what it says; the clock is passed in.
pub struct ProgressLines {
    label: String,
    every: Duration,
    last_line: Instant,
    /// The first step this process did, and when.
    first_step: Option<(u64, Instant)>,
    last_eval: Option<(u64, f64, Option<f64>)>,
}

impl ProgressLines {
    /// Lines for the run called `label`, at least every `every` from `now` on.
    pub fn new(label: &str, every: Duration, now: Instant) -> Self {
        Self {
            label: label.to_string(),
            every,
            last_line: now,
            first_step: None,
            last_eval: None,
        }
    }

    /// The line `progress` at `now` calls for: always one for an evaluation, one for a step or
    /// the peer search once `every` has passed since the last line.
    pub fn line(&mut self, progress: &Progress<'_>, now: Instant) -> Option<String> {
        let due = now.saturating_duration_since(self.last_line) >= self.every;
        let line = match *progress {
            Progress::PeerSearch { done, total } => due.then(|| {
                format!(
                    "{}: peer search {done}/{total} states ({}%)",
                    self.label,
                    percent(done, total)
                )
            }),
            Progress::Step { step, total } => {
                self.first_step.get_or_insert((step, now));
                due.then(|| self.describe(step, total, now))
            }
            Progress::Evaluation {
                step,
                total,
                result,
            } => {
                self.last_eval = Some((step, result.mean_return, result.normalized_score));
                Some(self.describe(step, total, now))
            }
        };
        if line.is_some() {
            self.last_line = now;
        }
        line
    }

    fn describe(&self, step: u64, total: u64, now: Instant) -> String {
        let rate = self.first_step.and_then(|(first, at)| {
            let seconds = now.saturating_duration_since(at).as_secs_f64();
            (step > first && seconds > 0.0).then(|| (step - first) as f64 / seconds)
        });
        let eta = rate.map_or("?".to_string(), |rate| {
            duration_text(total.saturating_sub(step) as f64 / rate)
        });
        let evaluation = match self.last_eval {
            Some((at, mean_return, score)) => format!(
                "evaluation at step {at}: return {mean_return:.2}, normalised score {}",
                score.map_or("n/a".to_string(), |s| format!("{s:.1}"))
            ),
            None => "no evaluation yet".to_string(),
        };
        format!(
            "{}: step {step}/{total} ({}%), {}, eta {eta}; {evaluation}",
            self.label,
            percent(step, total),
            rate.map_or("? steps/s".to_string(), rate_text)
        )
    }
}

fn percent(done: u64, total: u64) -> u64 {
    100 * done / total.max(1)
}

/// A progress sink that hands each line of the run called `label` to `write`, at most one
/// every [`LINE_EVERY`] between those a step count or evaluation asks for.
pub fn line_sink(label: &str, write: impl Fn(&str) + Send + Sync + 'static) -> ProgressSink {
    let lines = Mutex::new(ProgressLines::new(label, LINE_EVERY, Instant::now()));
    ProgressSink::new(move |progress| {
        let line = lines
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .line(progress, Instant::now());
        if let Some(line) = line {
            write(&line);
        }
    })
}

/// A rate as people read it: `602 steps/s`, `3.5 steps/s`, `0.25 steps/s`.
pub fn rate_text(steps_per_second: f64) -> String {
    if steps_per_second >= 10.0 {
        format!("{steps_per_second:.0} steps/s")
    } else if steps_per_second >= 1.0 {
        format!("{steps_per_second:.1} steps/s")
    } else {
        format!("{steps_per_second:.2} steps/s")
    }
}

/// Seconds as `42s`, `3m 05s` or `2h 07m`.
pub fn duration_text(seconds: f64) -> String {
    let seconds = seconds.round() as u64;
    match seconds {
        0..60 => format!("{seconds}s"),
        60..3600 => format!("{}m {:02}s", seconds / 60, seconds % 60),
        _ => format!("{}h {:02}m", seconds / 3600, seconds % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::rollout::EvalResult;

    fn evaluation(mean_return: f64, normalized_score: Option<f64>) -> EvalResult {
        EvalResult {
            mean_return,
            std_return: 0.0,
            success_rate: 1.0,
            mean_length: 10.0,
            returns: vec![mean_return],
            normalized_score,
        }
    }

    #[test]
    fn rates_and_durations_read_as_people_write_them() {
        assert_eq!(rate_text(602.286806930326), "602 steps/s");
        assert_eq!(rate_text(3.46), "3.5 steps/s");
        assert_eq!(rate_text(0.254), "0.25 steps/s");
        assert_eq!(duration_text(42.4), "42s");
        assert_eq!(duration_text(185.0), "3m 05s");
        assert_eq!(duration_text(7650.0), "2h 07m");
    }

    #[test]
    fn a_line_comes_at_each_evaluation_and_at_least_every_interval_between() {
        let start = Instant::now();
        let at = |seconds: u64| start + Duration::from_secs(seconds);
        let mut lines = ProgressLines::new("bc", Duration::from_secs(60), start);
        let good = evaluation(95.0, Some(93.14));
        let mut printed = Vec::new();
        // One step a second; an evaluation after step 90.
        for step in 1..=300 {
            let total = 300;
            if let Some(line) = lines.line(&Progress::Step { step, total }, at(step)) {
                printed.push((step, line));
            }
            if step == 90 {
                let report = Progress::Evaluation {
                    step,
                    total,
                    result: &good,
                };
                printed.push((step, lines.line(&report, at(step)).expect("a line")));
            }
        }
        let steps: Vec<u64> = printed.iter().map(|(step, _)| *step).collect();
        assert_eq!(steps, [60, 90, 150, 210, 270]);
        assert_eq!(
            printed[0].1,
            "bc: step 60/300 (20%), 1.0 steps/s, eta 4m 00s; no evaluation yet"
        );
        assert_eq!(
            printed[1].1,
            "bc: step 90/300 (30%), 1.0 steps/s, eta 3m 30s; evaluation at step 90: return \
             95.00, normalised score 93.1"
        );
        assert!(
            printed[4]
                .1
                .ends_with("evaluation at step 90: return 95.00, normalised score 93.1"),
            "{}",
            printed[4].1
        );
    }

    #[test]
    fn a_long_peer_search_and_a_task_without_reference_returns_say_so() {
        let start = Instant::now();
        let mut lines = ProgressLines::new("pic-td3", Duration::from_secs(60), start);
        let search = |done| Progress::PeerSearch { done, total: 1000 };
        assert_eq!(
            lines.line(&search(10), start + Duration::from_secs(59)),
            None
        );
        assert_eq!(
            lines
                .line(&search(500), start + Duration::from_secs(61))
                .as_deref(),
            Some("pic-td3: peer search 500/1000 states (50%)")
        );
        let lineworld = evaluation(0.0, None);
        let report = Progress::Evaluation {
            step: 0,
            total: 10,
            result: &lineworld,
        };
        assert_eq!(
            lines
                .line(&report, start + Duration::from_secs(62))
                .as_deref(),
            Some(
                "pic-td3: step 0/10 (0%), ? steps/s, eta ?; evaluation at step 0: return 0.00, \
                 normalised score n/a"
            )
        );
    }
}
