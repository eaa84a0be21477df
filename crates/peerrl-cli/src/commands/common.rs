//! What several commands share: the settings their flags stand for, the wiring that lets a
//! signal stop a run and tells how to resume it, and the warnings and words they print alike.

use std::fmt::Display;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::Result;

use peerrl::algos::AlgoName;
use peerrl::data::ReadWarning;
use peerrl::run::RunError;
use peerrl::run::config::UnreadSetting;
use peerrl::run::rollout::EvalResult;
use peerrl::run::train::TrainOptions;

use crate::progress;
use crate::signals::Signals;

/// The settings a command's own flags stand for, as `KEY=VALUE` lines in the order given,
/// ahead of the user's `--set` lines.
#[derive(Default)]
pub struct FlagSettings(Vec<String>);

impl FlagSettings {
    /// `KEY="VALUE"` for a flag given, once `VALUE` reads as a `T` (an algorithm, a metric).
    pub fn parsed<T>(&mut self, key: &str, value: Option<&str>) -> Result<()>
    where
        T: FromStr,
        T::Err: std::error::Error + Send + Sync + 'static,
    {
        if let Some(value) = value {
            value.parse::<T>()?;
            self.0.push(format!("{key}=\"{value}\""));
        }
        Ok(())
    }

    /// `KEY=VALUE` for a flag given, `VALUE` written as a TOML string.
    pub fn text(&mut self, key: &str, value: Option<&str>) {
        if let Some(value) = value {
            let literal = toml::Value::String(value.to_string());
            self.0.push(format!("{key}={literal}"));
        }
    }

    /// `KEY=VALUE` for a flag given, `VALUE` a number.
    pub fn number(&mut self, key: &str, value: Option<impl Display>) {
        if let Some(value) = value {
            self.0.push(format!("{key}={value}"));
        }
    }

    /// These settings, then `overrides` (the user's `--set` lines, applied last).
    pub fn then(mut self, overrides: &[String]) -> Vec<String> {
        self.0.extend(overrides.iter().cloned());
        self.0
    }
}

/// Names the settings `algo` never reads: they change nothing, which the user may not expect.
pub fn warn_unread(algo: AlgoName, unread: &[UnreadSetting]) {
    for setting in unread {
        eprintln!("warning: {}", setting.warning(algo));
    }
}

/// A run of `peerrl COMMAND` that a signal may stop: its progress on stderr, the stop request
/// the signal raises, and, once stopped, the command line that resumes it.
pub struct Resumable<'a> {
    signals: Signals,
    command: &'static str,
    peer_cache: Option<&'a Path>,
    quiet: bool,
}

impl<'a> Resumable<'a> {
    /// Installs the signal handlers for a run of `peerrl COMMAND` given `--peer-cache` and
    /// `--quiet` as these say, the flags a resume takes again.
    pub fn install(
        command: &'static str,
        peer_cache: Option<&'a Path>,
        quiet: bool,
    ) -> Result<Self> {
        Ok(Self {
            signals: Signals::install()?,
            command,
            peer_cache,
            quiet,
        })
    }

    /// The options of the run called `label`.
    pub fn options(&self, label: &str) -> TrainOptions {
        TrainOptions {
            progress: progress::shown(label, self.quiet),
            stop: self.signals.stop(),
            peer_cache: self.peer_cache.map(Path::to_path_buf),
        }
    }

    /// `result` as it is, or, for the run in `run_dir` stopped by a signal, its stop told with
    /// the command that resumes it.
    pub fn unless_stopped<T>(&self, result: Result<T, RunError>, run_dir: &Path) -> Result<T> {
        self.signals
            .unless_stopped(result, &self.resume_args(run_dir))
    }

    /// The arguments of `peerrl COMMAND --resume RUN_DIR`, with the flags of the interrupted
    /// command that a resume takes again.
    fn resume_args(&self, run_dir: &Path) -> Vec<String> {
        let mut words = vec![
            self.command.to_string(),
            "--resume".to_string(),
            run_dir.display().to_string(),
        ];
        if let Some(cache) = self.peer_cache {
            words.extend(["--peer-cache".to_string(), cache.display().to_string()]);
        }
        if self.quiet {
            words.push("--quiet".to_string());
        }
        words
    }
}

/// Names the resume points a resume passed over because they did not read back.
pub fn warn_skipped(skipped: &[PathBuf]) {
    for path in skipped {
        eprintln!(
            "warning: skipped an unreadable resume point: {}",
            path.display()
        );
    }
}

/// Passes on what a dataset's reader reported, one `warning:` line each.
pub fn warn_about_reading(dataset: &str, warnings: &[ReadWarning]) {
    for warning in warnings {
        eprintln!("warning: {dataset}: {warning}");
    }
}

/// One evaluation in words: return, success rate, length and, where the task has reference
/// returns, the D4RL-normalised score.
pub fn describe(eval: &EvalResult) -> String {
    let mut text = format!(
        "return {:.2} ± {:.2}, success rate {:.2}, length {:.1}",
        eval.mean_return, eval.std_return, eval.success_rate, eval.mean_length
    );
    if let Some(score) = eval.normalized_score {
        text += &format!(", normalised score {score:.1}");
    }
    text
}

/// Reads a count that must be at least 1, such as a number of episodes.
pub fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("must be at least 1".to_string()),
        Ok(count) => Ok(count),
        Err(error) => Err(error.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flag_settings_keep_their_order_quote_text_as_toml_and_come_before_the_users() {
        let mut settings = FlagSettings::default();
        settings
            .parsed::<AlgoName>("algo", Some("pic-td3"))
            .unwrap();
        settings.text("dataset", Some(r#"my "data".hdf5"#));
        settings.number("steps", Some(300));
        settings.number("seed", None::<u64>);
        let user = vec!["steps=400".to_string()];
        assert_eq!(
            settings.then(&user),
            [
                r#"algo="pic-td3""#,
                r#"dataset='my "data".hdf5'"#,
                "steps=300",
                "steps=400",
            ]
        );
    }

    #[test]
    fn a_flag_that_does_not_parse_is_refused_and_sets_nothing() {
        let mut settings = FlagSettings::default();
        assert!(
            settings
                .parsed::<AlgoName>("algo", Some("no-such-algo"))
                .is_err()
        );
        assert!(settings.then(&[]).is_empty());
    }
}
