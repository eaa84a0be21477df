//! `Policy`: a checkpoint's deterministic policy with its normaliser ([`peerrl::run::policy`]),
//! acting on NumPy observations.

use std::path::PathBuf;

use numpy::{AllowTypeChange, IntoPyArray, PyArrayLikeDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use peerrl::run::policy;

use crate::peerrl_error;

/// A trained agent's deterministic policy, the training normaliser included: raw observations
/// in, the actions `peerrl eval` takes out.
#[pyclass(module = "peerrl", frozen)]
pub struct Policy {
    inner: policy::Policy,
}

#[pymethods]
impl Policy {
    /// Reads the policy of a checkpoint sidecar (`step_*.json`), or of the newest checkpoint of
    /// a run directory.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py
            .detach(|| policy::Policy::load(&path))
            .map_err(peerrl_error)?;
        Ok(Self { inner })
    }

    /// The actions for `observations`: one observation `[obs_dim]` gives one action
    /// `[act_dim]`, a batch `[N, obs_dim]` gives `[N, act_dim]` (float32; other dtypes are
    /// converted).
    fn act<'py>(
        &self,
        py: Python<'py>,
        observations: PyArrayLikeDyn<'py, f32, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (obs_dim, act_dim) = (self.inner.obs_dim(), self.inner.act_dim());
        let shape = observations.shape().to_vec();
        let rows = match shape[..] {
            [dim] if dim == obs_dim => None,
            [rows, dim] if dim == obs_dim => Some(rows),
            _ => {
                return Err(PyValueError::new_err(format!(
                    "observations of shape {shape:?}; this policy takes [{obs_dim}] or \
                     [N, {obs_dim}]"
                )));
            }
        };
        // A copy, in row-major order whatever the array's layout, that no Python thread can
        // change while the GIL is released.
        let values: Vec<f32> = observations.as_array().iter().copied().collect();
        let actions = py
            .detach(|| self.inner.act(&values))
            .map_err(peerrl_error)?
            .into_pyarray(py);
        Ok(match rows {
            None => actions.into_any(),
            Some(rows) => actions.reshape([rows, act_dim])?.into_any(),
        })
    }

    /// The sidecar the policy was read from.
    #[getter]
    fn path(&self) -> PathBuf {
        self.inner.path().to_path_buf()
    }

    /// The algorithm that trained it.
    #[getter]
    fn algorithm(&self) -> String {
        self.inner.sidecar().algorithm.clone()
    }

    /// The gradient step of its checkpoint.
    #[getter]
    fn step(&self) -> u64 {
        self.inner.sidecar().step
    }

    /// The environment it was evaluated in, if its run had one.
    #[getter]
    fn env(&self) -> Option<String> {
        self.inner.sidecar().env.clone()
    }

    /// Components per observation.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.inner.obs_dim()
    }

    /// Components per action.
    #[getter]
    fn act_dim(&self) -> usize {
        self.inner.act_dim()
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy({} at step {}, obs_dim {}, act_dim {}, from {})",
            self.algorithm(),
            self.step(),
            self.obs_dim(),
            self.act_dim(),
            self.inner.path().display()
        )
    }
}
