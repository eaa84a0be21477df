//! `load_dataset`: a D4RL or Minari file, or a built-in dataset, read by the library's loader
//! and handed over as NumPy arrays in the D4RL layout.

use std::path::PathBuf;

use numpy::{IntoPyArray, PyArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use peerrl::data::{DatasetParts, EpisodeEnds};
use peerrl::run::datasets;

use crate::{peerrl_error, warn};

/// A dataset as a dict of NumPy arrays in the D4RL layout: `observations` `[N, obs_dim]`,
/// `actions` `[N, act_dim]`, `rewards` `[N]`, `next_observations` `[N, obs_dim]` (float32),
/// `terminals` and `timeouts` `[N]` (bool).
///
/// `name_or_path` is a built-in dataset (`gridworld`, `lineworld-easy`, `lineworld-random`,
/// `lineworld-medium`, `lineworld-hard`), a D4RL HDF5 file, or a Minari dataset (its
/// `main_data.hdf5` or its directory). `seed` makes the gridworld dataset (a run of seed S
/// trains on the one of seed S). `episode_ends` (`"terminals-only"` or `"time-limit=N"`)
/// reads a D4RL file that has neither `timeouts` nor `next_observations`.
#[pyfunction]
#[pyo3(signature = (name_or_path, *, seed = 0, episode_ends = None))]
pub fn load_dataset<'py>(
    py: Python<'py>,
    name_or_path: PathBuf,
    seed: u64,
    episode_ends: Option<&str>,
) -> PyResult<Bound<'py, PyDict>> {
    let spec = name_or_path
        .to_str()
        .ok_or_else(|| PyValueError::new_err(format!("{name_or_path:?} is not valid UTF-8")))?
        .to_string();
    let episode_ends = episode_ends
        .map(str::parse::<EpisodeEnds>)
        .transpose()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let loaded = py
        .detach(|| datasets::load_with(&spec, seed, episode_ends))
        .map_err(peerrl_error)?;
    for warning in &loaded.warnings {
        warn(py, &format!("{spec}: {warning}"))?;
    }
    d4rl_dict(py, loaded.dataset.into_parts())
}

/// The arrays of `parts` under D4RL's names, moved into NumPy without copying.
fn d4rl_dict<'py>(py: Python<'py>, parts: DatasetParts) -> PyResult<Bound<'py, PyDict>> {
    let rows = parts.len();
    let (obs_dim, act_dim) = (parts.obs_dim, parts.act_dim);
    let dict = PyDict::new(py);
    let table = |values: Vec<f32>, columns: usize| values.into_pyarray(py).reshape([rows, columns]);
    dict.set_item("observations", table(parts.observations, obs_dim)?)?;
    dict.set_item("actions", table(parts.actions, act_dim)?)?;
    dict.set_item("rewards", parts.rewards.into_pyarray(py))?;
    dict.set_item(
        "next_observations",
        table(parts.next_observations, obs_dim)?,
    )?;
    dict.set_item("terminals", parts.terminals.into_pyarray(py))?;
    dict.set_item("timeouts", parts.timeouts.into_pyarray(py))?;
    Ok(dict)
}
