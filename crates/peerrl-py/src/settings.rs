//! Python values as the `key=value` settings `peerrl train --set` takes: each value written as
//! the TOML literal it stands for, so that the library reads a setting from Python exactly as
//! it reads the same setting from the command line. A dict's entries become dotted keys.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyList, PyString, PyTuple};

/// Appends `key=value` for every entry of `settings`; a dict value adds its entries under
/// `key.` (`{"pic": {"delta": 1.0}}` is `pic.delta=1.0`).
pub fn append(settings: &Bound<'_, PyDict>, prefix: &str, out: &mut Vec<String>) -> PyResult<()> {
    for (key, value) in settings.iter() {
        let key: String = key
            .extract()
            .map_err(|_| PyTypeError::new_err("setting names must be strings"))?;
        let key = format!("{prefix}{key}");
        match value.cast::<PyDict>() {
            Ok(table) => append(table, &format!("{key}."), out)?,
            Err(_) => out.push(format!("{key}={}", literal(&key, &value)?)),
        }
    }
    Ok(())
}

/// `value` as a TOML literal: a bool, an integer, a float, a string (or path), or a list of
/// these.
fn literal(key: &str, value: &Bound<'_, PyAny>) -> PyResult<toml::Value> {
    if let Ok(flag) = value.cast::<PyBool>() {
        return Ok(toml::Value::Boolean(flag.is_true()));
    }
    if let Ok(text) = value.cast::<PyString>() {
        return Ok(toml::Value::String(text.to_str()?.to_string()));
    }
    if value.is_instance_of::<PyList>() || value.is_instance_of::<PyTuple>() {
        return value
            .try_iter()?
            .map(|item| literal(key, &item?))
            .collect::<PyResult<Vec<_>>>()
            .map(toml::Value::Array);
    }
    if !value.is_instance_of::<PyFloat>()
        && let Ok(integer) = value.extract::<i64>()
    {
        return Ok(toml::Value::Integer(integer));
    }
    if let Ok(number) = value.extract::<f64>() {
        return Ok(toml::Value::Float(number));
    }
    if let Ok(path) = value.extract::<std::path::PathBuf>() {
        let text = path
            .to_str()
            .ok_or_else(|| PyValueError::new_err(format!("`{key}`: {path:?} is not UTF-8")))?;
        return Ok(toml::Value::String(text.to_string()));
    }
    Err(PyTypeError::new_err(format!(
        "`{key}`: a setting is a bool, number, string, path or list of these, not {}",
        value.get_type().name()?
    )))
}
