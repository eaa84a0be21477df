//! Shared HDF5 reading for the D4RL and Minari layouts: opening a file, turning decoder errors
//! and panics into [`DataError`]s that name the file and key, and reading float arrays and
//! flags with the checks every layout needs (dtype, rank, finite values, action bounds).
//!
//! The HDF5 decoder runs under [`std::panic::catch_unwind`]: a malformed file becomes a
//! [`DataError`], never a panic in the caller (the default panic hook still reports it on
//! stderr).

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use rust_hdf5::format::messages::datatype::IeeeFormat;
use rust_hdf5::{DatatypeMessage, H5Dataset, H5File, Hdf5Error};

use super::DataError;

/// Opens `path` for reading, telling a missing file, an unreadable one and a non-HDF5 one apart.
pub(super) fn open(path: &Path) -> Result<H5File, DataError> {
    match std::fs::metadata(path) {
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
            return Err(DataError::FileNotFound {
                path: path.to_path_buf(),
            });
        }
        Err(error) => {
            return Err(DataError::Io {
                path: path.to_path_buf(),
                reason: error.to_string(),
            });
        }
        Ok(_) => {}
    }
    let opened = catch_unwind(|| H5File::options().best_effort_locking().open(path));
    match opened {
        Ok(Ok(file)) => Ok(file),
        Ok(Err(Hdf5Error::Io(error))) => Err(DataError::Io {
            path: path.to_path_buf(),
            reason: error.to_string(),
        }),
        Ok(Err(error)) => Err(DataError::NotHdf5 {
            path: path.to_path_buf(),
            reason: error.to_string(),
        }),
        Err(panic) => Err(DataError::NotHdf5 {
            path: path.to_path_buf(),
            reason: panic_reason(panic.as_ref()),
        }),
    }
}

/// Runs one HDF5 operation on `key`, turning its errors and panics into [`DataError::Hdf5`].
pub(super) fn guarded<T>(
    path: &Path,
    key: &str,
    operation: impl FnOnce() -> Result<T, Hdf5Error>,
) -> Result<T, DataError> {
    let hdf5_error = |reason: String| DataError::Hdf5 {
        path: path.to_path_buf(),
        key: key.to_string(),
        reason,
    };
    match catch_unwind(AssertUnwindSafe(operation)) {
        Ok(Ok(value)) => Ok(value),
        Ok(Err(error)) => Err(hdf5_error(error.to_string())),
        Err(panic) => Err(hdf5_error(panic_reason(panic.as_ref()))),
    }
}

fn panic_reason(panic: &(dyn std::any::Any + Send)) -> String {
    let message = panic
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown cause".into());
    format!("the HDF5 decoder failed on malformed data: {message}")
}

/// The most a file's values are taken to be compressed, counted against the whole file: gzip
/// gains a few times at most on the float arrays that make up most of a D4RL or Minari file
/// (an all-zero flag column compresses far more, but is a small part of the file).
const MAX_COMPRESSION: u64 = 100;

/// Values allowed whatever the file's size, so tiny files with small arrays are never refused.
const MIN_ROOM_BYTES: u64 = 1 << 20;

/// A row-major `[rows, columns]` float array read from a file.
pub(super) struct Matrix {
    pub rows: usize,
    pub columns: usize,
    pub values: Vec<f32>,
}

impl Matrix {
    pub fn row(&self, i: usize) -> &[f32] {
        &self.values[i * self.columns..(i + 1) * self.columns]
    }
}

/// The shapes a float array may have.
#[derive(Clone, Copy)]
pub(super) enum Rank {
    /// `[rows, columns]` only.
    Two,
    /// `[rows]` (one column) or `[rows, d1, d2, ...]`, flattened to `d1 * d2 * ...` columns.
    AnyFlattened,
}

/// Reads the keys of one open file, naming the file and key in every error. Keys are full
/// paths inside the file (`observations`, `episode_3/actions`).
pub(super) struct KeyReader<'a> {
    pub file: &'a H5File,
    pub path: &'a Path,
}

impl KeyReader<'_> {
    pub fn dataset(&self, key: &str) -> Result<Option<H5Dataset>, DataError> {
        match catch_unwind(AssertUnwindSafe(|| self.file.dataset(key))) {
            Ok(Ok(dataset)) => Ok(Some(dataset)),
            Ok(Err(Hdf5Error::NotFound(_))) => Ok(None),
            Ok(Err(error)) => Err(self.hdf5_error(key, error.to_string())),
            Err(panic) => Err(self.hdf5_error(key, panic_reason(panic.as_ref()))),
        }
    }

    pub fn required(&self, key: &str) -> Result<H5Dataset, DataError> {
        self.dataset(key)?.ok_or_else(|| self.missing(key))
    }

    pub fn missing(&self, key: &str) -> DataError {
        DataError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        }
    }

    /// The float array at `key`, every value finite.
    pub fn matrix(&self, key: &str, rank: Rank) -> Result<Matrix, DataError> {
        let dataset = self.required(key)?;
        self.read_matrix(key, &dataset, rank)
    }

    pub fn optional_matrix(&self, key: &str, rank: Rank) -> Result<Option<Matrix>, DataError> {
        self.dataset(key)?
            .map(|dataset| self.read_matrix(key, &dataset, rank))
            .transpose()
    }

    fn read_matrix(&self, key: &str, dataset: &H5Dataset, rank: Rank) -> Result<Matrix, DataError> {
        let shape = guarded(self.path, key, || Ok(dataset.shape()))?;
        let (rows, columns) = match (rank, &shape[..]) {
            (Rank::Two, &[rows, columns]) => (rows, columns),
            (Rank::Two, _) => return Err(self.wrong_rank(key, shape, "[rows, columns]")),
            (Rank::AnyFlattened, &[rows, ref rest @ ..]) => (rows, rest.iter().product()),
            (Rank::AnyFlattened, []) => return Err(self.wrong_rank(key, shape, "[rows, ...]")),
        };
        let values = self.floats(key, dataset)?;
        if values.len() != rows * columns {
            return Err(self.hdf5_error(
                key,
                format!(
                    "decoded {} values for shape [{rows}, {columns}]",
                    values.len()
                ),
            ));
        }
        self.check_finite(key, &values, columns)?;
        Ok(Matrix {
            rows,
            columns,
            values,
        })
    }

    /// A `[N]` or `[N, 1]` float array, every value finite.
    pub fn column(&self, key: &str) -> Result<Vec<f32>, DataError> {
        let dataset = self.required(key)?;
        self.check_column_shape(key, &dataset)?;
        let values = self.floats(key, &dataset)?;
        self.check_finite(key, &values, 1)?;
        Ok(values)
    }

    pub fn flags(&self, key: &str) -> Result<Vec<bool>, DataError> {
        let dataset = self.required(key)?;
        self.read_flags(key, &dataset)
    }

    pub fn optional_flags(&self, key: &str) -> Result<Option<Vec<bool>>, DataError> {
        self.dataset(key)?
            .map(|dataset| self.read_flags(key, &dataset))
            .transpose()
    }

    fn read_flags(&self, key: &str, dataset: &H5Dataset) -> Result<Vec<bool>, DataError> {
        self.check_column_shape(key, dataset)?;
        self.check_declared_size(key, dataset)?;
        let datatype = guarded(self.path, key, || dataset.datatype())?;
        let values: Vec<f64> = match datatype {
            DatatypeMessage::FloatingPoint { .. } => {
                guarded(self.path, key, || dataset.read_numeric_as::<f64>())?
            }
            DatatypeMessage::FixedPoint { .. }
            | DatatypeMessage::BitField { .. }
            | DatatypeMessage::Enum { .. } => {
                guarded(self.path, key, || dataset.read_numeric_as::<i64>())?
                    .into_iter()
                    .map(|v| v as f64)
                    .collect()
            }
            other => return Err(self.wrong_dtype(key, &other, "a boolean, integer or float")),
        };
        values
            .into_iter()
            .enumerate()
            .map(|(row, value)| match value {
                0.0 => Ok(false),
                1.0 => Ok(true),
                _ => Err(DataError::InvalidFlag {
                    path: self.path.to_path_buf(),
                    key: key.to_string(),
                    row,
                    value,
                }),
            })
            .collect()
    }

    fn floats(&self, key: &str, dataset: &H5Dataset) -> Result<Vec<f32>, DataError> {
        const EXPECTED: &str = "float32 or float64";
        self.check_declared_size(key, dataset)?;
        let datatype = guarded(self.path, key, || dataset.datatype())?;
        match datatype.ieee_format() {
            Some(IeeeFormat::Binary64) => {
                Ok(
                    guarded(self.path, key, || dataset.read_numeric_as::<f64>())?
                        .into_iter()
                        .map(|v| v as f32)
                        .collect(),
                )
            }
            Some(IeeeFormat::Binary32 | IeeeFormat::Binary16) => {
                guarded(self.path, key, || dataset.read_numeric_as::<f32>())
            }
            None => Err(self.wrong_dtype(key, &datatype, EXPECTED)),
        }
    }

    /// Refuses a key whose shape declares more values than the file could hold compressed
    /// [`MAX_COMPRESSION`]-fold: a corrupt header would otherwise have the decoder allocate and
    /// fill gigabytes (a fuzzed 219 kB file asked for 6 GB) before it finds the data missing.
    pub(crate) fn check_declared_size(
        &self,
        key: &str,
        dataset: &H5Dataset,
    ) -> Result<(), DataError> {
        let shape = guarded(self.path, key, || Ok(dataset.shape()))?;
        let values = shape
            .iter()
            .try_fold(1u64, |n, &d| n.checked_mul(d as u64))
            .unwrap_or(u64::MAX);
        let file_bytes = std::fs::metadata(self.path).map_or(0, |m| m.len());
        let room = file_bytes
            .saturating_mul(MAX_COMPRESSION)
            .saturating_add(MIN_ROOM_BYTES);
        // One byte per value at the least (a boolean flag); floats need four or eight.
        if values > room {
            return Err(self.hdf5_error(
                key,
                format!(
                    "its shape {shape:?} declares {values} values, more than a {file_bytes}-byte \
                     file can hold even compressed {MAX_COMPRESSION}-fold; the file is corrupt"
                ),
            ));
        }
        Ok(())
    }

    fn check_finite(&self, key: &str, values: &[f32], columns: usize) -> Result<(), DataError> {
        match values.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(position) => Err(DataError::NonFiniteInFile {
                path: self.path.to_path_buf(),
                key: key.to_string(),
                row: position / columns.max(1),
                column: position % columns.max(1),
                value: values[position],
            }),
        }
    }

    /// Rejects the first action component outside `[-1, 1]`, with no tolerance: D4RL and
    /// Minari store actions already clipped to the action space.
    pub fn check_action_bounds(&self, key: &str, actions: &Matrix) -> Result<(), DataError> {
        match actions
            .values
            .iter()
            .position(|a| !(-1.0..=1.0).contains(a))
        {
            None => Ok(()),
            Some(position) => Err(DataError::ActionOutOfBoundsInFile {
                path: self.path.to_path_buf(),
                key: key.to_string(),
                row: position / actions.columns.max(1),
                column: position % actions.columns.max(1),
                value: actions.values[position],
            }),
        }
    }

    fn check_column_shape(&self, key: &str, dataset: &H5Dataset) -> Result<(), DataError> {
        let shape = guarded(self.path, key, || Ok(dataset.shape()))?;
        match shape[..] {
            [_] | [_, 1] => Ok(()),
            _ => Err(self.wrong_rank(key, shape, "[rows] or [rows, 1]")),
        }
    }

    /// Requires `key` to hold `expected` rows, as `reference` does.
    pub fn check_rows(
        &self,
        key: &str,
        found: usize,
        reference: &str,
        expected: usize,
    ) -> Result<(), DataError> {
        if found == expected {
            return Ok(());
        }
        Err(self.shape_mismatch(key, reference, "rows", found, expected))
    }

    pub fn shape_mismatch(
        &self,
        key: &str,
        reference: &str,
        what: &'static str,
        found: usize,
        expected: usize,
    ) -> DataError {
        DataError::KeyShapeMismatch {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            reference: reference.to_string(),
            what,
            found,
            expected,
        }
    }

    fn wrong_rank(&self, key: &str, shape: Vec<usize>, expected: &'static str) -> DataError {
        DataError::WrongRank {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            shape,
            expected,
        }
    }

    fn wrong_dtype(
        &self,
        key: &str,
        datatype: &DatatypeMessage,
        expected: &'static str,
    ) -> DataError {
        DataError::WrongDtype {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            found: datatype.to_string(),
            expected,
        }
    }

    pub fn hdf5_error(&self, key: &str, reason: String) -> DataError {
        DataError::Hdf5 {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            reason,
        }
    }
}
