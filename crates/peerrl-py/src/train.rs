//! `train`: an offline run, configured as `peerrl train` is (a preset, then settings with the
//! keys `--set` takes), trained by the library on a thread of its own while the GIL is released.
//! Its progress goes to Python's `sys.stderr` in the lines the command-line tool writes where
//! no terminal shows a bar; Ctrl-C asks the run to stop at its next step, where it leaves a
//! checkpoint that `peerrl train --resume` continues from.

use std::path::PathBuf;
use std::time::Duration;

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use peerrl::run::control::{ProgressSink, StopSignal};
use peerrl::run::datasets;
use peerrl::run::progress_lines::line_sink;
use peerrl::run::train::{TrainOptions, TrainSummary, train_on};
use peerrl::run::{Preset, RunError, TrainConfig};

use crate::{peerrl_error, settings, warn};

/// How often the waiting caller looks for a Ctrl-C that Python has caught.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Trains an agent offline and returns the run's summary (as in its `summary.json`) as a dict.
///
/// `config_or_preset` is a preset file (TOML, as `--preset` takes), a dict of settings, or
/// `None`; `settings` are more settings, applied after it, with the keys of `--set`
/// (`steps=1000`, `**{"pic.delta": 2.0}`, or a dict value: `pic={"delta": 2.0}`). `out` is the
/// run directory [default: `runs/<algo>-<dataset>-s<seed>`]; `quiet` writes no progress.
#[pyfunction]
#[pyo3(signature = (config_or_preset = None, *, out = None, quiet = false, **settings))]
pub fn train<'py>(
    py: Python<'py>,
    config_or_preset: Option<&Bound<'py, PyAny>>,
    out: Option<PathBuf>,
    quiet: bool,
    settings: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyAny>> {
    let mut overrides = Vec::new();
    let mut preset = None;
    if let Some(given) = config_or_preset {
        match given.cast::<PyDict>() {
            Ok(table) => settings::append(table, "", &mut overrides)?,
            Err(_) => {
                let path: PathBuf = given.extract().map_err(|_| {
                    PyTypeError::new_err("config_or_preset is a preset file's path or a dict")
                })?;
                preset = Some(Preset::read(&path).map_err(peerrl_error)?);
            }
        }
    }
    if let Some(settings) = settings {
        settings::append(settings, "", &mut overrides)?;
    }
    let config = TrainConfig::resolve(preset.as_ref(), &overrides).map_err(peerrl_error)?;
    for unread in config.unread_settings(preset.as_ref(), &overrides) {
        warn(py, &unread.warning(config.algo))?;
    }
    let out = out.unwrap_or_else(|| config.default_run_dir());
    let in_run = |e: RunError| peerrl_error(format!("training into {}: {e}", out.display()));
    let loaded = py
        .detach(|| datasets::load_with(&config.dataset, config.seed, config.episode_ends))
        .map_err(in_run)?;
    for warning in &loaded.warnings {
        warn(py, &format!("{}: {warning}", config.dataset))?;
    }
    let stop = StopSignal::default();
    let options = TrainOptions {
        progress: if quiet {
            ProgressSink::default()
        } else {
            progress_on_stderr(config.algo.as_str())
        },
        stop: stop.clone(),
        peer_cache: None,
    };
    match run_stoppable(py, &stop, || train_on(&config, loaded, &out, &options))? {
        Ok(summary) => summary_dict(py, &summary),
        Err(stopped @ RunError::Stopped { .. }) => {
            Err(PyKeyboardInterrupt::new_err(stopped.to_string()))
        }
        Err(e) => Err(in_run(e)),
    }
}

/// Runs `work` on a thread of its own with the GIL released, and raises `stop` when Python
/// catches a Ctrl-C meanwhile; `work` then returns at its next point to resume from.
fn run_stoppable<T: Send>(
    py: Python<'_>,
    stop: &StopSignal,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    let caller = std::thread::current();
    std::thread::scope(|scope| {
        let worker = scope.spawn(move || {
            let result = peerrl::run::on_compute_thread(work);
            caller.unpark();
            result
        });
        while !worker.is_finished() {
            py.detach(|| std::thread::park_timeout(SIGNAL_POLL));
            if !stop.is_requested() && py.check_signals().is_err() {
                stop.request();
                write_stderr(
                    py,
                    "KeyboardInterrupt: stopping at the run's next point to resume from",
                );
            }
        }
        worker
            .join()
            .map_err(|panic| PyRuntimeError::new_err(panic_message(panic.as_ref())))
    })
}

/// What a panic of the training thread said.
fn panic_message(panic: &(dyn std::any::Any + Send)) -> String {
    let said = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_default();
    format!("the training thread panicked: {said}")
}

/// The run's progress as lines on Python's `sys.stderr`.
fn progress_on_stderr(label: &str) -> ProgressSink {
    line_sink(label, |line| Python::attach(|py| write_stderr(py, line)))
}

/// Writes `line` to `sys.stderr`, where notebooks and pytest look for it; a line that cannot
/// be written must not end the run.
fn write_stderr(py: Python<'_>, line: &str) {
    let written = py.import("sys").and_then(|sys| {
        let stderr = sys.getattr("stderr")?;
        stderr.call_method1("write", (format!("{line}\n"),))?;
        stderr.call_method0("flush")
    });
    drop(written);
}

/// `summary` as the dict `json.loads` makes of its `summary.json`.
fn summary_dict<'py>(py: Python<'py>, summary: &TrainSummary) -> PyResult<Bound<'py, PyAny>> {
    let json = serde_json::to_string(summary).map_err(peerrl_error)?;
    py.import("json")?
        .call_method1("loads", (PyString::new(py, &json),))
}
