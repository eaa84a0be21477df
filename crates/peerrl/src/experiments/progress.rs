//! Where each run stands, for runs that take hours: the step it has logged and the one it
//! resumes from, its last evaluation, its recent speed and the time left at that speed, and
//! whether it is running, finished or stopped (with the command that goes on with it).
//!
//! Read from what every offline run writes (`config.toml`, `train.csv`, `eval.csv`, its
//! checkpoints, `summary.json` and its lock), so it can be asked while the runs go on.

use std::path::{Path, PathBuf};

use super::report::read_summary;
use super::sweep::dataset_name;
use crate::run::progress_lines::duration_text;
use crate::run::run_dir::{is_held, read_csv};
use crate::run::{OnlineConfig, RunError, TrainConfig, checkpoint};

/// How many of the newest `train.csv` rows the speed is the median of: enough that one row
/// slowed by a pause or a neighbour does not set it.
const RATE_ROWS: usize = 5;

/// What a run is doing.
#[derive(Clone, Debug, PartialEq)]
pub enum RunState {
    /// It has run all its configured steps (`summary.json` says so).
    Finished,
    /// A live process holds its lock.
    Running,
    /// Nothing runs it; `peerrl train --resume` goes on from the checkpoint at this step
    /// (`None`: it has none yet).
    Stopped(Option<u64>),
}

/// Where one run stands.
#[derive(Clone, Debug, PartialEq)]
pub struct RunProgress {
    /// The run directory.
    pub dir: PathBuf,
    /// The algorithm.
    pub algo: String,
    /// The dataset's name.
    pub dataset: String,
    /// The seed.
    pub seed: u64,
    /// The newest step `train.csv` has a row for.
    pub logged_step: u64,
    /// The steps the run is configured for.
    pub steps: u64,
    /// The step of its newest checkpoint.
    pub checkpoint_step: Option<u64>,
    /// The newest evaluation: its step and its normalised score (or mean return where the task
    /// has no normalisation).
    pub last_eval: Option<(u64, f64)>,
    /// The median of the newest rows' gradient steps per second.
    pub steps_per_second: Option<f64>,
    /// What it is doing.
    pub state: RunState,
}

impl RunProgress {
    /// Seconds to its configured steps at its recent speed (`None` once finished, or with no
    /// speed logged yet).
    pub fn seconds_left(&self) -> Option<f64> {
        if self.state == RunState::Finished {
            return None;
        }
        let left = self.steps.saturating_sub(self.logged_step) as f64;
        self.steps_per_second
            .filter(|rate| *rate > 0.0)
            .map(|rate| left / rate)
    }
}

/// Where each offline run directory stands, in the order given.
///
/// # Errors
/// A directory without the `config.toml` of an offline run, or one whose files do not read.
pub fn progress(run_dirs: &[PathBuf]) -> Result<Vec<RunProgress>, RunError> {
    run_dirs.iter().map(|dir| run_progress(dir)).collect()
}

fn run_progress(dir: &Path) -> Result<RunProgress, RunError> {
    let config = TrainConfig::of_run(dir).map_err(|e| refuse_online_run(dir).unwrap_or(e))?;
    let (logged_step, steps_per_second) = logged_rows(dir)?;
    let checkpoint_step = checkpoint::newest(dir)
        .ok()
        .and_then(|sidecar| checkpoint::step_of(&sidecar));
    let finished = dir.join("summary.json").exists() && read_summary(dir)?.steps >= config.steps;
    let state = if finished {
        RunState::Finished
    } else if is_held(dir) {
        RunState::Running
    } else {
        RunState::Stopped(checkpoint_step)
    };
    Ok(RunProgress {
        dir: dir.to_path_buf(),
        algo: config.algo.to_string(),
        dataset: dataset_name(&config.dataset),
        seed: config.seed,
        logged_step,
        steps: config.steps,
        checkpoint_step,
        last_eval: last_evaluation(dir)?,
        steps_per_second,
        state,
    })
}

/// The error for an online run's directory, whose `config.toml` is not a training run's.
fn refuse_online_run(dir: &Path) -> Option<RunError> {
    let text = std::fs::read_to_string(dir.join("config.toml")).ok()?;
    toml::from_str::<OnlineConfig>(&text).ok()?;
    Some(RunError::Config(format!(
        "{} is an online run (`peerrl online`); --progress reads offline training runs",
        dir.display()
    )))
}

/// The newest logged step and the median speed of the newest rows of `train.csv` (none before
/// its first row).
fn logged_rows(dir: &Path) -> Result<(u64, Option<f64>), RunError> {
    let path = dir.join("train.csv");
    if !path.exists() {
        return Ok((0, None));
    }
    let (columns, rows) = read_csv(&path)?;
    let column = |name: &str| columns.iter().position(|c| c == name);
    let (Some(step), Some(rate)) = (column("step"), column("steps_per_second")) else {
        return Ok((0, None));
    };
    let logged_step = rows.last().map_or(0, |row| row[step] as u64);
    let mut rates: Vec<f64> = rows
        .iter()
        .rev()
        .take(RATE_ROWS)
        .map(|row| row[rate])
        .filter(|r| r.is_finite())
        .collect();
    rates.sort_by(f64::total_cmp);
    let median = (!rates.is_empty()).then(|| rates[rates.len() / 2]);
    Ok((logged_step, median))
}

/// The newest row of `eval.csv`: its step and normalised score, or mean return.
fn last_evaluation(dir: &Path) -> Result<Option<(u64, f64)>, RunError> {
    let path = dir.join("eval.csv");
    if !path.exists() {
        return Ok(None);
    }
    let (columns, rows) = read_csv(&path)?;
    let column = |name: &str| columns.iter().position(|c| c == name);
    let Some(last) = rows.last() else {
        return Ok(None);
    };
    let step = column("step").map(|i| last[i] as u64);
    let score = column("normalized_score")
        .map(|i| last[i])
        .filter(|s| s.is_finite())
        .or_else(|| column("mean_return").map(|i| last[i]));
    Ok(step.zip(score))
}

/// The runs as a Markdown table, then the time left over all of them, one after another.
pub fn progress_to_markdown(runs: &[RunProgress]) -> String {
    let mut out = String::from(
        "| run | algorithm | dataset | seed | step | of | newest checkpoint | last evaluation | steps/s | left | state |\n\
         |---|---|---|---:|---:|---:|---:|---|---:|---:|---|\n",
    );
    for run in runs {
        let checkpoint = run
            .checkpoint_step
            .map_or("—".to_string(), |step| step.to_string());
        let evaluation = run.last_eval.map_or("—".to_string(), |(step, score)| {
            format!("{score:.1} at {step}")
        });
        let rate = run
            .steps_per_second
            .map_or("—".to_string(), |rate| format!("{rate:.1}"));
        let left = run.seconds_left().map_or("—".to_string(), duration_text);
        let state = match &run.state {
            RunState::Finished => "finished".to_string(),
            RunState::Running => "running".to_string(),
            RunState::Stopped(Some(step)) => format!(
                "stopped; `peerrl train --resume {}` goes on from step {step}",
                run.dir.display()
            ),
            RunState::Stopped(None) => "stopped before its first checkpoint".to_string(),
        };
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {checkpoint} | {evaluation} | {rate} | {left} | {state} |\n",
            run.dir.display(),
            run.algo,
            run.dataset,
            run.seed,
            run.logged_step,
            run.steps,
        ));
    }
    let unknown = runs
        .iter()
        .filter(|run| run.state != RunState::Finished && run.seconds_left().is_none())
        .count();
    let total: f64 = runs.iter().filter_map(RunProgress::seconds_left).sum();
    out.push_str(&format!(
        "\nleft in all, one run after another at these speeds: {}",
        duration_text(total)
    ));
    if unknown > 0 {
        out.push_str(&format!(
            ", and {unknown} run(s) that have logged no speed yet"
        ));
    }
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::train::{TrainOptions, train};

    fn tiny_run(dir: &Path, steps: u64) -> TrainConfig {
        let config = TrainConfig {
            algo: crate::algos::AlgoName::Td3Bc,
            dataset: "lineworld-easy".to_string(),
            steps,
            eval_every: 20,
            eval_episodes: 1,
            log_every: 10,
            checkpoint_every: 20,
            td3: crate::algos::td3_bc::Td3Config {
                hidden: vec![8],
                ..Default::default()
            },
            ..Default::default()
        };
        train(&config, dir, &TrainOptions::quiet()).expect("a tiny run trains");
        config
    }

    #[test]
    fn a_finished_run_reads_as_finished_with_no_time_left() {
        let root = tempfile::tempdir().expect("temp dir");
        let dir = root.path().join("run");
        tiny_run(&dir, 40);
        let [run] = progress(std::slice::from_ref(&dir))
            .expect("progress")
            .try_into()
            .unwrap();
        assert_eq!(run.state, RunState::Finished);
        assert_eq!(
            (run.logged_step, run.steps, run.checkpoint_step),
            (40, 40, Some(40))
        );
        assert_eq!(run.last_eval.map(|(step, _)| step), Some(40));
        assert!(run.steps_per_second.is_some_and(|rate| rate > 0.0));
        assert_eq!(run.seconds_left(), None);
        assert!(progress_to_markdown(&[run]).contains("| finished |"));
    }

    #[test]
    fn a_run_given_more_steps_is_stopped_with_its_resume_point_and_time_left() {
        let root = tempfile::tempdir().expect("temp dir");
        let dir = root.path().join("run");
        let mut config = tiny_run(&dir, 40);
        config.steps = 100;
        std::fs::write(dir.join("config.toml"), config.to_toml().unwrap()).unwrap();
        let [run] = progress(std::slice::from_ref(&dir))
            .expect("progress")
            .try_into()
            .unwrap();
        assert_eq!(run.state, RunState::Stopped(Some(40)));
        let rate = run.steps_per_second.expect("a speed");
        let left = run.seconds_left().expect("time left");
        assert!((left - 60.0 / rate).abs() < 1e-9 * left.max(1.0));
        let table = progress_to_markdown(&[run]);
        assert!(table.contains(&format!(
            "`peerrl train --resume {}` goes on from step 40",
            dir.display()
        )));
    }

    #[test]
    fn the_speed_is_the_median_of_the_newest_rows() {
        let root = tempfile::tempdir().expect("temp dir");
        let dir = root.path();
        let rows: String = [
            (10, 1.0),
            (20, 100.0),
            (30, 3.0),
            (40, 0.5),
            (50, 4.0),
            (60, 2.0),
        ]
        .iter()
        .map(|(step, rate)| format!("{step},{rate},0.1\n"))
        .collect();
        std::fs::write(
            dir.join("train.csv"),
            format!("step,steps_per_second,loss\n{rows}"),
        )
        .unwrap();
        // The newest five: 100, 3, 0.5, 4, 2 → median 3.
        assert_eq!(logged_rows(dir).unwrap(), (60, Some(3.0)));
    }

    #[test]
    fn an_online_run_is_refused_by_name() {
        let root = tempfile::tempdir().expect("temp dir");
        let config = toml::to_string(&OnlineConfig::default()).unwrap();
        std::fs::write(root.path().join("config.toml"), config).unwrap();
        let err = progress(&[root.path().to_path_buf()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("is an online run (`peerrl online`)"), "{err}");
    }

    #[test]
    fn a_directory_that_is_not_a_run_is_an_error_naming_it() {
        let root = tempfile::tempdir().expect("temp dir");
        let err = progress(&[root.path().to_path_buf()])
            .unwrap_err()
            .to_string();
        assert!(err.contains("config.toml"), "{err}");
    }
}
