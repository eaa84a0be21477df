//! `Env`: one of peerrl's Rust environments, stepped from Python with NumPy arrays; the
//! package's `make_env` wraps it in a `gymnasium.Env`. And the reset seeds of peerrl's own
//! episodes ([`episode_seeds`]), so that Python can play the episodes the CLI played.

use std::sync::Mutex;

use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArrayLike1};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use peerrl::envs::{self, check_action};
use peerrl::run::rollout;

use crate::peerrl_error;

/// A peerrl environment: `reset(seed)` starts an episode, `step(action)` advances it, with the
/// values the Rust environment (and so the command-line tool) gives.
#[pyclass(module = "peerrl", frozen)]
pub struct Env {
    /// The name it was made under, as the library knows it.
    name: &'static str,
    /// Behind a lock because Python may share the object between threads.
    env: Mutex<Box<dyn envs::Env>>,
    obs_dim: usize,
    act_dim: usize,
    max_episode_steps: usize,
}

#[pymethods]
impl Env {
    /// The environment called `name` (see `env_ids()`).
    #[new]
    fn new(name: &str) -> PyResult<Self> {
        let env = envs::make_env(name).map_err(peerrl_error)?;
        let known = envs::known_envs();
        let name = known
            .into_iter()
            .find(|known| *known == name)
            .ok_or_else(|| peerrl_error(envs::EnvError::unknown_env(name)))?;
        Ok(Self {
            name,
            obs_dim: env.obs_dim(),
            act_dim: env.act_dim(),
            max_episode_steps: env.max_episode_steps(),
            env: Mutex::new(env),
        })
    }

    /// Starts an episode whose initial state `seed` draws; returns its first observation.
    fn reset<'py>(&self, py: Python<'py>, seed: u64) -> Bound<'py, PyArray1<f32>> {
        let observation = py.detach(|| self.lock().reset(seed));
        observation.into_pyarray(py)
    }

    /// Takes `action` (`[act_dim]`, finite); returns the observation after it, the reward, and
    /// whether the episode terminated, was truncated at the time limit, and succeeded.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &self,
        py: Python<'py>,
        action: PyArrayLike1<'py, f32, AllowTypeChange>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool, bool)> {
        let action: Vec<f32> = action.as_array().iter().copied().collect();
        check_action(self.name, self.act_dim, &action)
            .map_err(|e| PyValueError::new_err(e.to_string()))?;
        let step = py.detach(|| self.lock().step(&action));
        Ok((
            step.observation.into_pyarray(py),
            f64::from(step.reward),
            step.terminated,
            step.truncated,
            step.success,
        ))
    }

    /// The name it was made under.
    #[getter]
    fn name(&self) -> &'static str {
        self.name
    }

    /// Components per observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Components per action, each in [-1, 1].
    #[getter]
    fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The time limit: the step with this (1-based) index is truncated.
    #[getter]
    fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }
}

impl Env {
    fn lock(&self) -> std::sync::MutexGuard<'_, Box<dyn envs::Env>> {
        self.env.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The environments `Env` and `make_env` make: the toy tasks, and the MuJoCo ones in a build
/// with MuJoCo.
#[pyfunction]
pub fn env_ids() -> Vec<&'static str> {
    envs::known_envs()
}

/// The first `count` seeds that the episodes of `peerrl datasets collect --seed SEED` and of an
/// online run of seed `SEED` reset with, in order.
#[pyfunction]
pub fn episode_seeds(seed: u64, count: usize) -> Vec<u64> {
    rollout::episode_seeds(seed, count)
}
