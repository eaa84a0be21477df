//! Reading and writing datasets in the D4RL HDF5 layout.
//!
//! Layout (one row per transition, `N` rows):
//! `observations` `[N, obs_dim]`, `actions` `[N, act_dim]`, `rewards` `[N]` (or `[N, 1]`),
//! `terminals` `[N]`, `timeouts` `[N]`, `next_observations` `[N, obs_dim]`, a `metadata` group
//! whose attributes describe the data, and, in D4RL's MuJoCo files, `infos/qpos` and
//! `infos/qvel` (not read: the simulator state is not part of a [`Dataset`]).
//!
//! Float arrays may be stored as float32 or float64 (cast to `f32`); flags as h5py booleans
//! (an enum over int8), any integer type or floats holding 0 and 1.
//!
//! `timeouts` is optional on read (then no row is a timeout). `next_observations` is optional
//! too; without it the transitions are built as D4RL's `qlearning_dataset` builds them: row `i`
//! takes `observations[i + 1]` as its successor, and rows that are timeouts, and the last row,
//! are dropped because their successor is not in the file. The kept row just before a dropped
//! timeout is flagged as a timeout, so episode boundaries survive (a timeout never stops
//! bootstrapping, so learning sees exactly `qlearning_dataset`'s transitions).
//!
//! The HDF5 decoder runs under [`std::panic::catch_unwind`]: a malformed file becomes a
//! [`DataError`], never a panic in the caller (the default panic hook still reports it on
//! stderr).

use std::collections::BTreeMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use rust_hdf5::format::messages::datatype::{EnumMember, IeeeFormat};
use rust_hdf5::{DatatypeMessage, H5Dataset, H5File, HBool, Hdf5Error};

use super::DataError;
use super::dataset::{Dataset, DatasetParts};

const METADATA_GROUP: &str = "metadata";
const ENV_NAME_ATTRIBUTE: &str = "env_name";
const SOURCE_ATTRIBUTE: &str = "source";
/// Bytes per compressed chunk written; large enough that chunk indexing costs nothing, small
/// enough that reading one row range decompresses little.
const CHUNK_BYTES: usize = 1 << 20;
const DEFLATE_LEVEL: u32 = 4;

/// Descriptive attributes stored in the `metadata` group of a D4RL file.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct D4rlMetadata {
    /// The environment the data was collected in (attribute `env_name`), e.g. `hopper-v5`.
    pub env_name: Option<String>,
    /// How the data was made (attribute `source`), e.g. `sac medium, seed 0`.
    pub source: String,
    /// Any further attributes, by name. Numeric attributes read from other tools' files are
    /// given in decimal.
    pub attributes: BTreeMap<String, String>,
}

/// Reads the D4RL file at `path` into a validated [`Dataset`].
///
/// # Errors
/// [`DataError::FileNotFound`], [`DataError::Io`], [`DataError::NotHdf5`] when the file cannot be
/// opened; [`DataError::MissingKey`], [`DataError::WrongDtype`], [`DataError::WrongRank`],
/// [`DataError::KeyShapeMismatch`], [`DataError::InvalidFlag`] or [`DataError::Hdf5`] naming the
/// key at fault; [`DataError::InvalidFile`] when the arrays break a [`Dataset`] rule.
pub fn read_d4rl(path: &Path) -> Result<Dataset, DataError> {
    let file = open(path)?;
    let reader = KeyReader { file: &file, path };
    let observations = reader.matrix("observations")?;
    let actions = reader.matrix("actions")?;
    let rewards = reader.column("rewards")?;
    let terminals = reader.flags("terminals")?;
    let timeouts = reader.optional_flags("timeouts")?;
    let next_observations = reader.optional_matrix("next_observations")?;

    let rows = observations.rows;
    reader.check_rows("actions", actions.rows, rows)?;
    reader.check_rows("rewards", rewards.len(), rows)?;
    reader.check_rows("terminals", terminals.len(), rows)?;
    if let Some(timeouts) = &timeouts {
        reader.check_rows("timeouts", timeouts.len(), rows)?;
    }
    let parts = match next_observations {
        Some(next) => {
            reader.check_rows("next_observations", next.rows, rows)?;
            if next.columns != observations.columns {
                return Err(DataError::KeyShapeMismatch {
                    path: path.to_path_buf(),
                    key: "next_observations".into(),
                    reference: "observations".into(),
                    what: "columns",
                    found: next.columns,
                    expected: observations.columns,
                });
            }
            DatasetParts {
                obs_dim: observations.columns,
                act_dim: actions.columns,
                observations: observations.values,
                actions: actions.values,
                rewards,
                next_observations: next.values,
                terminals,
                timeouts: timeouts.unwrap_or_else(|| vec![false; rows]),
            }
        }
        None => qlearning_transitions(
            observations,
            actions,
            rewards,
            terminals,
            timeouts.unwrap_or_else(|| vec![false; rows]),
        ),
    };
    Dataset::new(parts).map_err(|source| DataError::InvalidFile {
        path: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Reads the attributes of the `metadata` group of the D4RL file at `path`; a file without
/// that group has empty metadata. Scalar string datasets in the group (the form D4RL's own
/// files use) are read as attributes too.
///
/// # Errors
/// As [`read_d4rl`] when the file cannot be opened, [`DataError::Hdf5`] when an attribute
/// cannot be decoded.
pub fn read_d4rl_metadata(path: &Path) -> Result<D4rlMetadata, DataError> {
    let file = open(path)?;
    guarded(path, METADATA_GROUP, || {
        let mut attributes = BTreeMap::new();
        let group = match file.root_group().group(METADATA_GROUP) {
            Ok(group) => group,
            Err(Hdf5Error::NotFound(_)) => return Ok(D4rlMetadata::default()),
            Err(error) => return Err(error),
        };
        for name in group.attr_names()? {
            let attribute = group.attr(&name)?;
            let value = match attribute.datatype()? {
                DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => {
                    attribute.read_string()?
                }
                DatatypeMessage::FloatingPoint { .. } => {
                    match attribute.read_numeric_as::<f64>()?.as_slice() {
                        [value] => value.to_string(),
                        _ => continue,
                    }
                }
                DatatypeMessage::FixedPoint { .. } => {
                    match attribute.read_numeric_as::<i64>()?.as_slice() {
                        [value] => value.to_string(),
                        _ => continue,
                    }
                }
                _ => continue,
            };
            attributes.insert(name, value);
        }
        for name in group.dataset_names()? {
            let key = format!("{METADATA_GROUP}/{name}");
            if let Ok(strings) = file.dataset(&key).and_then(|d| d.read_strings())
                && let [value] = strings.as_slice()
            {
                attributes.entry(name).or_insert_with(|| value.clone());
            }
        }
        Ok(D4rlMetadata {
            env_name: attributes.remove(ENV_NAME_ATTRIBUTE),
            source: attributes.remove(SOURCE_ATTRIBUTE).unwrap_or_default(),
            attributes,
        })
    })
}

/// Writes `dataset` to `path` in the D4RL layout, with `metadata` as string attributes of the
/// `metadata` group.
///
/// Arrays are stored chunked and compressed (shuffle + deflate), floats as float32 and flags
/// as h5py booleans. The file is written under a temporary name beside `path` and renamed
/// into place, so a failed write never leaves a truncated file at `path`.
///
/// # Errors
/// [`DataError::Io`] when the file cannot be created or renamed, [`DataError::Hdf5`] naming
/// the key whose write failed.
pub fn write_d4rl(
    dataset: &Dataset,
    path: &Path,
    metadata: &D4rlMetadata,
) -> Result<(), DataError> {
    let mut partial_name = path.as_os_str().to_owned();
    partial_name.push(".partial");
    let partial = PathBuf::from(partial_name);
    let written = write_file(dataset, &partial, metadata);
    let renamed = written.and_then(|()| {
        std::fs::rename(&partial, path).map_err(|error| DataError::Io {
            path: path.to_path_buf(),
            reason: error.to_string(),
        })
    });
    if renamed.is_err() {
        // The partial file is useless once the write failed; a failed removal changes nothing.
        let _ = std::fs::remove_file(&partial);
    }
    renamed
}

fn write_file(dataset: &Dataset, path: &Path, metadata: &D4rlMetadata) -> Result<(), DataError> {
    let file = guarded(path, "<file>", || H5File::create(path)).map_err(|error| match error {
        DataError::Hdf5 { path, reason, .. } => DataError::Io { path, reason },
        other => other,
    })?;
    let rows = dataset.len();
    write_floats(
        &file,
        path,
        "observations",
        dataset.observations(),
        rows,
        dataset.obs_dim(),
    )?;
    write_floats(
        &file,
        path,
        "actions",
        dataset.actions(),
        rows,
        dataset.act_dim(),
    )?;
    write_floats(&file, path, "rewards", dataset.rewards(), rows, 0)?;
    write_floats(
        &file,
        path,
        "next_observations",
        dataset.next_observations(),
        rows,
        dataset.obs_dim(),
    )?;
    write_flags(&file, path, "terminals", dataset.terminals())?;
    write_flags(&file, path, "timeouts", dataset.timeouts())?;
    guarded(path, METADATA_GROUP, || {
        let group = file.create_group(METADATA_GROUP)?;
        if let Some(env_name) = &metadata.env_name {
            group.set_attr_string(ENV_NAME_ATTRIBUTE, env_name)?;
        }
        group.set_attr_string(SOURCE_ATTRIBUTE, &metadata.source)?;
        for (name, value) in &metadata.attributes {
            group.set_attr_string(name, value)?;
        }
        Ok(())
    })?;
    guarded(path, "<file>", || file.close())
}

/// Writes `values` as `[rows, columns]`, or `[rows]` when `columns` is 0.
fn write_floats(
    file: &H5File,
    path: &Path,
    key: &str,
    values: &[f32],
    rows: usize,
    columns: usize,
) -> Result<(), DataError> {
    let width = columns.max(1);
    let chunk_rows = chunk_rows(rows, width * size_of::<f32>());
    let (shape, chunk) = if columns == 0 {
        (vec![rows], vec![chunk_rows])
    } else {
        (vec![rows, columns], vec![chunk_rows, columns])
    };
    guarded(path, key, || {
        file.new_dataset::<f32>()
            .shape(&shape)
            .chunk(&chunk)
            .shuffle_deflate(DEFLATE_LEVEL)
            .create(key)?
            .write_raw(values)
    })
}

fn write_flags(file: &H5File, path: &Path, key: &str, flags: &[bool]) -> Result<(), DataError> {
    let values: Vec<HBool> = flags.iter().map(|&flag| HBool::from(flag)).collect();
    let chunk_rows = chunk_rows(flags.len(), 1);
    guarded(path, key, || {
        file.new_dataset::<HBool>()
            .datatype(h5py_bool())
            .shape([flags.len()])
            .chunk(&[chunk_rows])
            .deflate(DEFLATE_LEVEL)
            .create(key)?
            .write_raw(&values)
    })
}

/// h5py's boolean: an enum over int8 with members FALSE = 0 and TRUE = 1, which h5py and
/// NumPy read back as `bool`.
fn h5py_bool() -> DatatypeMessage {
    DatatypeMessage::Enum {
        base: Box::new(DatatypeMessage::i8_type()),
        members: vec![
            EnumMember {
                name: "FALSE".into(),
                value: vec![0],
            },
            EnumMember {
                name: "TRUE".into(),
                value: vec![1],
            },
        ],
    }
}

fn chunk_rows(rows: usize, row_bytes: usize) -> usize {
    (CHUNK_BYTES / row_bytes).clamp(1, rows.max(1))
}

fn open(path: &Path) -> Result<H5File, DataError> {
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
fn guarded<T>(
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

/// A row-major `[rows, columns]` float array read from a file.
struct Matrix {
    rows: usize,
    columns: usize,
    values: Vec<f32>,
}

/// Reads the keys of one open file, naming the file and key in every error.
struct KeyReader<'a> {
    file: &'a H5File,
    path: &'a Path,
}

impl KeyReader<'_> {
    fn dataset(&self, key: &str) -> Result<Option<H5Dataset>, DataError> {
        match catch_unwind(AssertUnwindSafe(|| self.file.dataset(key))) {
            Ok(Ok(dataset)) => Ok(Some(dataset)),
            Ok(Err(Hdf5Error::NotFound(_))) => Ok(None),
            Ok(Err(error)) => Err(self.hdf5_error(key, error.to_string())),
            Err(panic) => Err(self.hdf5_error(key, panic_reason(panic.as_ref()))),
        }
    }

    fn required(&self, key: &str) -> Result<H5Dataset, DataError> {
        self.dataset(key)?.ok_or_else(|| DataError::MissingKey {
            path: self.path.to_path_buf(),
            key: key.to_string(),
        })
    }

    fn matrix(&self, key: &str) -> Result<Matrix, DataError> {
        let dataset = self.required(key)?;
        self.read_matrix(key, &dataset)
    }

    fn optional_matrix(&self, key: &str) -> Result<Option<Matrix>, DataError> {
        self.dataset(key)?
            .map(|dataset| self.read_matrix(key, &dataset))
            .transpose()
    }

    fn read_matrix(&self, key: &str, dataset: &H5Dataset) -> Result<Matrix, DataError> {
        let shape = guarded(self.path, key, || Ok(dataset.shape()))?;
        let [rows, columns] = shape[..] else {
            return Err(self.wrong_rank(key, shape, "[rows, columns]"));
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
        Ok(Matrix {
            rows,
            columns,
            values,
        })
    }

    /// A `[N]` or `[N, 1]` float array.
    fn column(&self, key: &str) -> Result<Vec<f32>, DataError> {
        let dataset = self.required(key)?;
        self.check_column_shape(key, &dataset)?;
        self.floats(key, &dataset)
    }

    fn flags(&self, key: &str) -> Result<Vec<bool>, DataError> {
        let dataset = self.required(key)?;
        self.read_flags(key, &dataset)
    }

    fn optional_flags(&self, key: &str) -> Result<Option<Vec<bool>>, DataError> {
        self.dataset(key)?
            .map(|dataset| self.read_flags(key, &dataset))
            .transpose()
    }

    fn read_flags(&self, key: &str, dataset: &H5Dataset) -> Result<Vec<bool>, DataError> {
        self.check_column_shape(key, dataset)?;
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

    fn check_column_shape(&self, key: &str, dataset: &H5Dataset) -> Result<(), DataError> {
        let shape = guarded(self.path, key, || Ok(dataset.shape()))?;
        match shape[..] {
            [_] | [_, 1] => Ok(()),
            _ => Err(self.wrong_rank(key, shape, "[rows] or [rows, 1]")),
        }
    }

    fn check_rows(&self, key: &str, found: usize, expected: usize) -> Result<(), DataError> {
        if found == expected {
            return Ok(());
        }
        Err(DataError::KeyShapeMismatch {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            reference: "observations".into(),
            what: "rows",
            found,
            expected,
        })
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

    fn hdf5_error(&self, key: &str, reason: String) -> DataError {
        DataError::Hdf5 {
            path: self.path.to_path_buf(),
            key: key.to_string(),
            reason,
        }
    }
}

/// Builds `(s, a, r, s')` rows from consecutive observations, as D4RL's `qlearning_dataset`
/// does with `terminate_on_end = False`: row `i` gets `observations[i + 1]`; timeout rows and
/// the last row are dropped; the kept row before a dropped timeout becomes a timeout.
///
/// `observations`, `actions` and the flag and reward vectors must agree in their rows.
fn qlearning_transitions(
    observations: Matrix,
    actions: Matrix,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    timeouts: Vec<bool>,
) -> DatasetParts {
    let (obs_dim, act_dim) = (observations.columns, actions.columns);
    let mut parts = DatasetParts {
        obs_dim,
        act_dim,
        ..DatasetParts::default()
    };
    let rows = observations.rows;
    let mut last_kept = None;
    for i in 0..rows {
        if timeouts[i] {
            // The kept row before a truncation ends the same episode.
            if let Some(last) = last_kept
                && last + 1 == i
            {
                let kept = parts.rewards.len() - 1;
                parts.timeouts[kept] = !parts.terminals[kept];
            }
            continue;
        }
        if i + 1 == rows {
            break;
        }
        parts
            .observations
            .extend_from_slice(&observations.values[i * obs_dim..(i + 1) * obs_dim]);
        parts
            .next_observations
            .extend_from_slice(&observations.values[(i + 1) * obs_dim..(i + 2) * obs_dim]);
        parts
            .actions
            .extend_from_slice(&actions.values[i * act_dim..(i + 1) * act_dim]);
        parts.rewards.push(rewards[i]);
        parts.terminals.push(terminals[i]);
        parts.timeouts.push(false);
        last_kept = Some(i);
    }
    parts
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests")
            .join("data")
            .join(name)
    }

    /// Writes a file holding only what `fill` creates.
    fn write_raw_file(path: &Path, fill: impl FnOnce(&H5File) -> Result<(), Hdf5Error>) {
        let file = H5File::create(path).unwrap();
        fill(&file).unwrap();
        file.close().unwrap();
    }

    fn write_f32(
        file: &H5File,
        key: &str,
        shape: &[usize],
        values: &[f32],
    ) -> Result<(), Hdf5Error> {
        file.new_dataset::<f32>()
            .shape(shape)
            .create(key)?
            .write_raw(values)
    }

    fn varied_dataset() -> Dataset {
        let rows = 300;
        let (obs_dim, act_dim) = (5, 3);
        Dataset::new(DatasetParts {
            obs_dim,
            act_dim,
            observations: (0..rows * obs_dim)
                .map(|v| (v as f32).sin() * 37.5)
                .collect(),
            actions: (0..rows * act_dim)
                .map(|v| ((v as f32) * 0.37).cos())
                .collect(),
            rewards: (0..rows).map(|i| i as f32 * -0.125 + 3.0).collect(),
            next_observations: (0..rows * obs_dim)
                .map(|v| (v as f32).cos() * 1e-3)
                .collect(),
            terminals: (0..rows).map(|i| i % 41 == 40).collect(),
            timeouts: (0..rows).map(|i| i % 50 == 49).collect(),
        })
        .unwrap()
    }

    #[test]
    fn d4rl_round_trip_preserves_every_field() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("round_trip.hdf5");
        let dataset = varied_dataset();
        let metadata = D4rlMetadata {
            env_name: Some("hopper-v5".into()),
            source: "sac medium, seed 3".into(),
            attributes: BTreeMap::from([("policy_steps".into(), "250000".into())]),
        };
        write_d4rl(&dataset, &path, &metadata).unwrap();
        assert_eq!(read_d4rl(&path).unwrap(), dataset);
        assert_eq!(read_d4rl_metadata(&path).unwrap(), metadata);
        assert!(!dir.path().join("round_trip.hdf5.partial").exists());
    }

    #[test]
    fn written_arrays_are_chunked_and_deflate_compressed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("compressed.hdf5");
        write_d4rl(&varied_dataset(), &path, &D4rlMetadata::default()).unwrap();
        let file = H5File::open(&path).unwrap();
        for key in ["observations", "rewards", "terminals"] {
            let dataset = file.dataset(key).unwrap();
            assert!(dataset.is_chunked(), "{key} is chunked");
            assert!(
                dataset
                    .filters()
                    .unwrap()
                    .iter()
                    .any(|f| f.id == rust_hdf5::format::messages::filter::FILTER_DEFLATE),
                "{key} is deflate-compressed"
            );
        }
    }

    #[test]
    fn reads_h5py_gzip_chunked_file_with_bool_terminals() {
        let path = fixture("d4rl_gzip_chunked.hdf5");
        let dataset = read_d4rl(&path).unwrap();
        let rows = 50;
        assert_eq!(
            (dataset.len(), dataset.obs_dim(), dataset.act_dim()),
            (rows, 3, 2)
        );
        for i in 0..rows {
            for j in 0..3 {
                let obs = 0.5 * (3 * i + j) as f32;
                assert_eq!(dataset.observation(i)[j], obs, "observations[{i}][{j}]");
                assert_eq!(dataset.next_observation(i)[j], obs + 1000.0);
            }
            for j in 0..2 {
                let action = ((((2 * i + j) % 21) as f64 - 10.0) / 10.0) as f32;
                assert_eq!(dataset.action(i)[j], action, "actions[{i}][{j}]");
            }
            assert_eq!(dataset.rewards()[i], 0.25 * i as f32);
            let terminal = i % 17 == 16;
            assert_eq!(dataset.terminals()[i], terminal, "terminals[{i}]");
            assert_eq!(
                dataset.timeouts()[i],
                i % 10 == 9 && !terminal,
                "timeouts[{i}]"
            );
        }
        let metadata = read_d4rl_metadata(&path).unwrap();
        assert_eq!(metadata.env_name.as_deref(), Some("fixture-v0"));
        assert_eq!(metadata.attributes["algorithm"], "fixture");
        assert_eq!(metadata.attributes["iteration"], "7");
    }

    #[test]
    fn missing_next_observations_follow_qlearning_dataset() {
        let dataset = read_d4rl(&fixture("d4rl_no_next_obs.hdf5")).unwrap();
        // 50 rows; timeouts at 9 and 34 and the last row are dropped.
        let kept: Vec<usize> = (0..49).filter(|&i| i != 9 && i != 34).collect();
        assert_eq!(dataset.len(), kept.len());
        let obs = |i: usize| [(0.1 * i as f64) as f32, (-0.1 * i as f64) as f32];
        for (row, &i) in kept.iter().enumerate() {
            assert_eq!(
                dataset.observation(row),
                obs(i),
                "row {row} is file row {i}"
            );
            assert_eq!(dataset.next_observation(row), obs(i + 1));
            assert_eq!(dataset.action(row), [((i % 5) as f32 - 2.0) / 2.0]);
            assert_eq!(dataset.rewards()[row], i as f32);
            assert_eq!(dataset.terminals()[row], i == 19);
            assert_eq!(dataset.timeouts()[row], i == 8 || i == 33, "row {row}");
        }
        let returns: Vec<f32> = [0..=8, 10..=19, 20..=33, 35..=48]
            .into_iter()
            .map(|episode| episode.sum::<usize>() as f32)
            .collect();
        assert_eq!(dataset.episode_returns(), returns);
    }

    #[test]
    fn qlearning_without_timeouts_drops_only_the_last_row() {
        let matrix = |columns: usize, values: Vec<f32>| Matrix {
            rows: values.len() / columns,
            columns,
            values,
        };
        let parts = qlearning_transitions(
            matrix(1, vec![0.0, 1.0, 2.0, 3.0]),
            matrix(1, vec![0.1, 0.2, 0.3, 0.4]),
            vec![1.0, 2.0, 3.0, 4.0],
            vec![false, true, false, false],
            vec![false; 4],
        );
        assert_eq!(parts.observations, vec![0.0, 1.0, 2.0]);
        assert_eq!(parts.next_observations, vec![1.0, 2.0, 3.0]);
        assert_eq!(parts.actions, vec![0.1, 0.2, 0.3]);
        assert_eq!(parts.rewards, vec![1.0, 2.0, 3.0]);
        assert_eq!(parts.terminals, vec![false, true, false]);
        assert_eq!(parts.timeouts, vec![false; 3]);
    }

    #[test]
    fn missing_key_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no_actions.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[2, 1], &[0.0, 1.0])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::MissingKey { key, .. } if key == "actions"),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!("{}: required key 'actions' is missing", path.display())
        );
    }

    #[test]
    fn integer_observations_are_a_wrong_dtype_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("int_obs.hdf5");
        write_raw_file(&path, |file| {
            file.new_dataset::<i32>()
                .shape([2usize, 1])
                .create("observations")?
                .write_raw(&[0, 1])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::WrongDtype { key, .. } if key == "observations"),
            "{error:?}"
        );
        assert!(error.to_string().contains("expected float32 or float64"));
    }

    #[test]
    fn flat_observations_are_a_wrong_rank_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("flat_obs.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[2], &[0.0, 1.0])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::WrongRank { key, shape, .. }
                if key == "observations" && shape == &[2]),
            "{error:?}"
        );
    }

    #[test]
    fn keys_with_different_row_counts_are_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("short_rewards.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[3, 1], &[0.0, 1.0, 2.0])?;
            write_f32(file, "actions", &[3, 1], &[0.0, 1.0, -1.0])?;
            write_f32(file, "rewards", &[2], &[0.0, 1.0])?;
            write_f32(file, "terminals", &[3], &[0.0, 0.0, 1.0])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::KeyShapeMismatch { key, found: 2, expected: 3, .. }
                if key == "rewards"),
            "{error:?}"
        );
        assert!(
            error
                .to_string()
                .contains("'rewards' has 2 rows, but 'observations' has 3")
        );
    }

    #[test]
    fn flag_values_other_than_zero_and_one_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad_flags.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[2, 1], &[0.0, 1.0])?;
            write_f32(file, "actions", &[2, 1], &[0.0, 1.0])?;
            write_f32(file, "rewards", &[2, 1], &[0.0, 1.0])?;
            write_f32(file, "terminals", &[2], &[0.0, 0.5])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::InvalidFlag { key, row: 1, .. } if key == "terminals"),
            "{error:?}"
        );
    }

    #[test]
    fn invalid_values_in_a_file_name_the_file_and_the_rule() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big_action.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[2, 1], &[0.0, 1.0])?;
            write_f32(file, "actions", &[2, 1], &[2.0, 0.0])?;
            write_f32(file, "rewards", &[2], &[0.0, 1.0])?;
            write_f32(file, "terminals", &[2], &[0.0, 1.0])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(matches!(
            &error,
            DataError::InvalidFile { source, .. }
                if matches!(**source, DataError::ActionOutOfBounds { row: 0, .. })
        ));
        assert!(error.to_string().starts_with(&path.display().to_string()));
    }

    #[test]
    fn not_hdf5_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notes.hdf5");
        std::fs::write(&path, "observations, actions, rewards\n1, 2, 3\n").unwrap();
        let error = read_d4rl(&path).unwrap_err();
        assert!(matches!(&error, DataError::NotHdf5 { .. }), "{error:?}");
        assert!(error.to_string().contains("not an HDF5 file"));
    }

    #[test]
    fn missing_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("absent.hdf5");
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::FileNotFound { .. }),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!("{}: no such file", path.display())
        );
    }

    #[test]
    fn truncated_file_is_an_error_not_a_panic() {
        let bytes = std::fs::read(fixture("d4rl_gzip_chunked.hdf5")).unwrap();
        let dir = tempfile::tempdir().unwrap();
        // Past about 64% this file holds only infos/qpos and infos/qvel, which read_d4rl does
        // not read, so every cut here removes part of an array it needs.
        for fraction in [0.05, 0.25, 0.5] {
            let path = dir.path().join(format!("truncated_{fraction}.hdf5"));
            std::fs::write(&path, &bytes[..(bytes.len() as f64 * fraction) as usize]).unwrap();
            assert!(read_d4rl(&path).is_err(), "truncated at {fraction}");
        }
    }
}
