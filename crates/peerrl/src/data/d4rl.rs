//! Reading and writing datasets in the D4RL HDF5 layout.
//!
//! Layout (one row per transition, `N` rows):
//! `observations` `[N, obs_dim]`, `actions` `[N, act_dim]`, `rewards` `[N]` (or `[N, 1]`),
//! `terminals` `[N]`, `timeouts` `[N]`, `next_observations` `[N, obs_dim]`, in D4RL's MuJoCo
//! files `infos/qpos` `[N, nq]` and `infos/qvel` `[N, nv]` (float64, the simulator state whose
//! observation is `observations[i]`), and a `metadata` group of scalar datasets
//! (`metadata/algorithm`, `metadata/iteration`, `metadata/policy/nonlinearity`, ...) and
//! possibly array datasets (`metadata/policy/fc0/weight`, not read).
//!
//! Float arrays may be stored as float32 or float64 (cast to `f32`); flags as h5py booleans
//! (an enum over int8), any integer type or floats holding 0 and 1. The reader checks the raw
//! arrays before building transitions, so an error names the file's key and row: a missing
//! required key, a wrong datatype or rank, keys whose row counts disagree, a NaN or infinite
//! value, an action component outside `[-1, 1]` (strictly: D4RL's files hold actions already
//! clipped to the action space, so no tolerance is allowed).
//!
//! # Transitions (`qlearning_dataset` semantics)
//! `terminals[i]` ends an episode with no bootstrapping (`not_done = 0`); `timeouts[i]` ends
//! an episode at the time limit, and the target still bootstraps. `timeouts` is optional, but
//! episode ends are never invented (`episode_ends.rs`): a file without it but with
//! `next_observations` ends an episode wherever `next_observations[i]` is not
//! `observations[i + 1]`, and a file with neither key is read only with an [`EpisodeEnds`]
//! setting the caller chooses (D4RL's own fallback, counting steps up to the env's
//! `max_episode_steps`, is [`EpisodeEnds::TimeLimit`]).
//!
//! - With `next_observations` in the file, every row is a transition, with the file's
//!   successor and flags as stored (as the readers of CORL and d3rlpy that use the file's
//!   `next_observations` do).
//! - Without it, the rows are built as D4RL's `d4rl.qlearning_dataset(env, dataset)` builds
//!   them (`terminate_on_end = False`): for `i` in `0..N-1`, row `i` takes
//!   `observations[i + 1]` as its successor, and is skipped when `timeouts[i]` is set (its
//!   successor is the next episode's first state), terminal or not; rows with `terminals[i]`
//!   are kept, and the last row `N - 1` is dropped. D4RL's output has no timeouts; here the
//!   kept row just before a skipped timeout row is flagged as a timeout (unless it is a
//!   terminal), so episode boundaries survive for statistics. Learning sees exactly
//!   `qlearning_dataset`'s transitions, since a timeout never stops bootstrapping.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};

use rust_hdf5::format::messages::datatype::EnumMember;
use rust_hdf5::{DatatypeMessage, H5File, H5Group, HBool, Hdf5Error};

use super::DataError;
use super::dataset::{Dataset, DatasetParts};
use super::episode_ends::{
    DatasetRead, EpisodeEnds, ReadWarning, infer_timeouts, time_limit_timeouts,
};
use super::h5::{KeyReader, Matrix, Rank, guarded, open};

const METADATA_GROUP: &str = "metadata";
const ENV_NAME_KEY: &str = "env_name";
const SOURCE_KEY: &str = "source";
const QPOS_KEY: &str = "infos/qpos";
const QVEL_KEY: &str = "infos/qvel";
/// Bytes per compressed chunk written; large enough that chunk indexing costs nothing, small
/// enough that reading one row range decompresses little.
const CHUNK_BYTES: usize = 1 << 20;
const DEFLATE_LEVEL: u32 = 4;

/// Descriptive entries of the `metadata` group of a D4RL file.
///
/// Keys are paths below `metadata/`, e.g. `algorithm` or `policy/nonlinearity` (D4RL's own
/// names). Peerrl's dataset collection adds `kind`, `seed`, `peerrl_version` and
/// `policy/checkpoint` (see [`D4rlMetadata::collected`]).
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct D4rlMetadata {
    /// The environment the data was collected in (`metadata/env_name`), e.g. `Hopper-v5`.
    pub env_name: Option<String>,
    /// How the data was made (`metadata/source`), e.g. `sac medium, seed 0`.
    pub source: String,
    /// Any further entries, by key. Numbers read from other tools' files are given in decimal.
    pub attributes: BTreeMap<String, String>,
}

impl D4rlMetadata {
    /// The metadata of a dataset made by `peerrl datasets collect`: `env_name`, a `source`
    /// naming the command, and the entries `kind` (`random`, `medium`, ...), `seed`,
    /// `peerrl_version` and, when a trained policy acted, `policy/checkpoint`.
    ///
    /// ```
    /// let metadata = peerrl::data::D4rlMetadata::collected("Hopper-v5", "medium", 3, Some("runs/sac/step_100000"));
    /// assert_eq!(metadata.env_name.as_deref(), Some("Hopper-v5"));
    /// assert_eq!(metadata.attributes["seed"], "3");
    /// assert_eq!(metadata.attributes["policy/checkpoint"], "runs/sac/step_100000");
    /// ```
    pub fn collected(
        env_name: &str,
        kind: &str,
        seed: u64,
        policy_checkpoint: Option<&str>,
    ) -> D4rlMetadata {
        let mut attributes = BTreeMap::from([
            ("kind".to_string(), kind.to_string()),
            ("seed".to_string(), seed.to_string()),
            (
                "peerrl_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
        ]);
        if let Some(checkpoint) = policy_checkpoint {
            attributes.insert("policy/checkpoint".into(), checkpoint.to_string());
        }
        D4rlMetadata {
            env_name: Some(env_name.to_string()),
            source: format!("peerrl datasets collect --env {env_name} --kind {kind} --seed {seed}"),
            attributes,
        }
    }
}

/// The simulator state behind each transition, as D4RL's `infos/qpos` and `infos/qvel`:
/// row `i` is the MuJoCo state whose observation is `observations[i]`; and the further
/// per-row values D4RL keeps beside them under `infos/` (AntMaze's `goal`, an Adroit task's
/// layout such as `desired_orien`).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct SimulatorStates {
    /// Generalised coordinates per row (MuJoCo's `nq`).
    pub nq: usize,
    /// Generalised velocities per row (MuJoCo's `nv`).
    pub nv: usize,
    /// Row-major `[n, nq]` positions.
    pub qpos: Vec<f64>,
    /// Row-major `[n, nv]` velocities.
    pub qvel: Vec<f64>,
    /// The further `infos/<name>` columns, by name.
    pub extras: Vec<StateColumn>,
}

/// One further per-row value of [`SimulatorStates`], written as `infos/<name>`.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct StateColumn {
    /// The key below `infos/`.
    pub name: String,
    /// Values per row.
    pub width: usize,
    /// Row-major `[n, width]` values.
    pub values: Vec<f64>,
}

impl SimulatorStates {
    /// No rows yet, with the given widths and no further columns.
    pub fn empty(nq: usize, nv: usize) -> Self {
        Self {
            nq,
            nv,
            ..Self::default()
        }
    }

    /// The same, with empty further columns of these names and widths.
    pub fn with_extras<'a>(mut self, columns: impl IntoIterator<Item = (&'a str, usize)>) -> Self {
        self.extras = columns
            .into_iter()
            .map(|(name, width)| StateColumn {
                name: name.to_owned(),
                width,
                values: Vec::new(),
            })
            .collect();
        self
    }

    /// Whether `other` has the same widths and the same further columns.
    pub fn same_columns(&self, other: &SimulatorStates) -> bool {
        (self.nq, self.nv) == (other.nq, other.nv)
            && self.extras.len() == other.extras.len()
            && self
                .extras
                .iter()
                .zip(&other.extras)
                .all(|(a, b)| (&a.name, a.width) == (&b.name, b.width))
    }

    /// Appends `other`'s rows when it has the same widths and columns; `None` otherwise.
    pub fn append(mut self, other: SimulatorStates) -> Option<Self> {
        if !self.same_columns(&other) {
            return None;
        }
        self.qpos.extend(other.qpos);
        self.qvel.extend(other.qvel);
        for (column, more) in self.extras.iter_mut().zip(other.extras) {
            column.values.extend(more.values);
        }
        Some(self)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.qpos.len().checked_div(self.nq).unwrap_or(0)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Reads the D4RL file at `path` into a validated [`Dataset`], with the transition rules of
/// the module documentation; episode ends inferred from `next_observations` are not reported
/// ([`read_d4rl_with`] reports them).
///
/// # Errors
/// [`DataError::FileNotFound`], [`DataError::Io`], [`DataError::NotHdf5`] when the file cannot be
/// opened; [`DataError::MissingKey`], [`DataError::WrongDtype`], [`DataError::WrongRank`],
/// [`DataError::KeyShapeMismatch`], [`DataError::InvalidFlag`],
/// [`DataError::NonFiniteInFile`], [`DataError::ActionOutOfBoundsInFile`] or
/// [`DataError::Hdf5`] naming the key at fault; [`DataError::NoEpisodeEnds`] for a file with
/// neither `timeouts` nor `next_observations`; [`DataError::InvalidFile`] when the arrays
/// break another [`Dataset`] rule (e.g. no transitions left).
pub fn read_d4rl(path: &Path) -> Result<Dataset, DataError> {
    read_d4rl_with(path, None).map(|read| read.dataset)
}

/// As [`read_d4rl`], with `episode_ends` for a file that has neither `timeouts` nor
/// `next_observations`, and the warnings the caller should pass on: how many episode ends
/// were inferred, and a setting the file did not need.
///
/// # Errors
/// As [`read_d4rl`]; [`DataError::NoEpisodeEnds`] only when `episode_ends` is `None`.
pub fn read_d4rl_with(
    path: &Path,
    episode_ends: Option<EpisodeEnds>,
) -> Result<DatasetRead, DataError> {
    let file = open(path)?;
    let reader = KeyReader { file: &file, path };
    let observations = reader.matrix("observations", Rank::Two)?;
    let actions = reader.matrix("actions", Rank::Two)?;
    let rewards = reader.column("rewards")?;
    let terminals = reader.flags("terminals")?;
    let timeouts = reader.optional_flags("timeouts")?;
    let next_observations = reader.optional_matrix("next_observations", Rank::Two)?;

    let rows = observations.rows;
    reader.check_rows("actions", actions.rows, "observations", rows)?;
    reader.check_rows("rewards", rewards.len(), "observations", rows)?;
    reader.check_rows("terminals", terminals.len(), "observations", rows)?;
    if let Some(timeouts) = &timeouts {
        reader.check_rows("timeouts", timeouts.len(), "observations", rows)?;
    }
    reader.check_action_bounds("actions", &actions)?;
    if let Some(next) = &next_observations {
        reader.check_rows("next_observations", next.rows, "observations", rows)?;
        if next.columns != observations.columns {
            return Err(reader.shape_mismatch(
                "next_observations",
                "observations",
                "columns",
                next.columns,
                observations.columns,
            ));
        }
    }
    let mut warnings = Vec::new();
    let mut unused = |setting: Option<EpisodeEnds>, reason| {
        if let Some(setting) = setting {
            warnings.push(ReadWarning::UnusedEpisodeEnds { setting, reason });
        }
    };
    let timeouts = match (timeouts, &next_observations, episode_ends) {
        (Some(timeouts), _, setting) => {
            unused(setting, "the file has 'timeouts'");
            timeouts
        }
        (None, Some(next), setting) => {
            unused(
                setting,
                "the file has 'next_observations', which tell where its episodes end",
            );
            let (timeouts, count) = infer_timeouts(
                &observations.values,
                &next.values,
                observations.columns,
                &terminals,
            );
            if count > 0 {
                warnings.push(ReadWarning::InferredEpisodeEnds { count });
            }
            timeouts
        }
        (None, None, None) if rows > 0 => {
            return Err(DataError::NoEpisodeEnds {
                path: path.to_path_buf(),
            });
        }
        (None, None, None | Some(EpisodeEnds::TerminalsOnly)) => vec![false; rows],
        (None, None, Some(EpisodeEnds::TimeLimit(limit))) => time_limit_timeouts(&terminals, limit),
    };
    let parts = match next_observations {
        Some(next) => DatasetParts {
            obs_dim: observations.columns,
            act_dim: actions.columns,
            observations: observations.values,
            actions: actions.values,
            rewards,
            next_observations: next.values,
            terminals,
            timeouts,
        },
        None => qlearning_transitions(observations, actions, rewards, terminals, timeouts),
    };
    let dataset = Dataset::new(parts).map_err(|source| DataError::InvalidFile {
        path: path.to_path_buf(),
        source: Box::new(source),
    })?;
    Ok(DatasetRead { dataset, warnings })
}

/// Reads the `metadata` group of the D4RL file at `path`; a file without that group has
/// empty metadata. Scalar datasets anywhere below the group (D4RL's form, e.g.
/// `metadata/policy/nonlinearity`) and attributes of the group itself (the form of other
/// tools) are read; array datasets such as policy weights are skipped.
///
/// # Errors
/// As [`read_d4rl`] when the file cannot be opened, [`DataError::Hdf5`] when an entry
/// cannot be decoded.
pub fn read_d4rl_metadata(path: &Path) -> Result<D4rlMetadata, DataError> {
    let file = open(path)?;
    let mut attributes = BTreeMap::new();
    let group = match guarded(path, METADATA_GROUP, || {
        match file.root_group().group(METADATA_GROUP) {
            Ok(group) => Ok(Some(group)),
            Err(Hdf5Error::NotFound(_)) => Ok(None),
            Err(error) => Err(error),
        }
    })? {
        Some(group) => group,
        None => return Ok(D4rlMetadata::default()),
    };
    guarded(path, METADATA_GROUP, || {
        for name in group.attr_names()? {
            if let Some(value) = attribute_text(&group, &name)? {
                attributes.insert(name, value);
            }
        }
        Ok(())
    })?;
    read_scalar_entries(&file, path, &group, "", &mut attributes)?;
    Ok(D4rlMetadata {
        env_name: attributes.remove(ENV_NAME_KEY),
        source: attributes.remove(SOURCE_KEY).unwrap_or_default(),
        attributes,
    })
}

/// The text of a scalar string or number attribute; `None` for other shapes and types.
pub(super) fn attribute_text(group: &H5Group, name: &str) -> Result<Option<String>, Hdf5Error> {
    let attribute = group.attr(name)?;
    Ok(match attribute.datatype()? {
        DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => {
            Some(attribute.read_string()?)
        }
        DatatypeMessage::FloatingPoint { .. } => {
            single(attribute.read_numeric_as::<f64>()?).map(|v| v.to_string())
        }
        DatatypeMessage::FixedPoint { .. } | DatatypeMessage::Enum { .. } => {
            single(attribute.read_numeric_as::<i64>()?).map(|v| v.to_string())
        }
        _ => None,
    })
}

fn single<T>(values: Vec<T>) -> Option<T> {
    let mut values = values.into_iter();
    match (values.next(), values.next()) {
        (Some(value), None) => Some(value),
        _ => None,
    }
}

/// Collects the one-value datasets of `group` and its subgroups into `entries`, keyed by
/// their path below `metadata/`.
fn read_scalar_entries(
    file: &H5File,
    path: &Path,
    group: &H5Group,
    prefix: &str,
    entries: &mut BTreeMap<String, String>,
) -> Result<(), DataError> {
    let group_key = format!("{METADATA_GROUP}/{prefix}");
    let (datasets, subgroups) = guarded(path, &group_key, || {
        Ok((group.dataset_names()?, group.group_names()?))
    })?;
    for name in datasets {
        let key = format!("{METADATA_GROUP}/{prefix}{name}");
        let value = guarded(path, &key, || {
            let dataset = file.dataset(&key)?;
            if dataset.shape().iter().product::<usize>() != 1 {
                return Ok(None);
            }
            Ok(match dataset.datatype()? {
                DatatypeMessage::FixedString { .. } | DatatypeMessage::VarLenString { .. } => {
                    single(dataset.read_strings()?)
                }
                DatatypeMessage::FloatingPoint { .. } => {
                    single(dataset.read_numeric_as::<f64>()?).map(|v| v.to_string())
                }
                DatatypeMessage::FixedPoint { .. } | DatatypeMessage::Enum { .. } => {
                    single(dataset.read_numeric_as::<i64>()?).map(|v| v.to_string())
                }
                _ => None,
            })
        })?;
        if let Some(value) = value {
            entries.entry(format!("{prefix}{name}")).or_insert(value);
        }
    }
    for name in subgroups {
        let key = format!("{METADATA_GROUP}/{prefix}{name}");
        let subgroup = guarded(path, &key, || group.group(&name))?;
        read_scalar_entries(file, path, &subgroup, &format!("{prefix}{name}/"), entries)?;
    }
    Ok(())
}

/// Reads `infos/qpos` and `infos/qvel` of the D4RL file at `path`, `None` when the file has
/// neither (a file with one of them only is a [`DataError::MissingKey`] for the other).
///
/// # Errors
/// As [`read_d4rl`] for the two keys.
pub fn read_d4rl_states(path: &Path) -> Result<Option<SimulatorStates>, DataError> {
    let file = open(path)?;
    let reader = KeyReader { file: &file, path };
    let (Some(qpos), Some(qvel)) = (reader.dataset(QPOS_KEY)?, reader.dataset(QVEL_KEY)?) else {
        return match (reader.dataset(QPOS_KEY)?, reader.dataset(QVEL_KEY)?) {
            (None, None) => Ok(None),
            (None, Some(_)) => Err(reader.missing(QPOS_KEY)),
            _ => Err(reader.missing(QVEL_KEY)),
        };
    };
    let read = |key: &str, dataset: &rust_hdf5::H5Dataset| {
        reader.check_declared_size(key, dataset)?;
        guarded(path, key, || {
            Ok((dataset.shape(), dataset.read_numeric_as::<f64>()?))
        })
    };
    let (qpos_shape, qpos) = read(QPOS_KEY, &qpos)?;
    let (qvel_shape, qvel) = read(QVEL_KEY, &qvel)?;
    let (&[rows, nq], &[qvel_rows, nv]) = (&qpos_shape[..], &qvel_shape[..]) else {
        return Err(DataError::WrongRank {
            path: path.to_path_buf(),
            key: if qpos_shape.len() == 2 {
                QVEL_KEY
            } else {
                QPOS_KEY
            }
            .into(),
            shape: if qpos_shape.len() == 2 {
                qvel_shape
            } else {
                qpos_shape
            },
            expected: "[rows, columns]",
        });
    };
    reader.check_rows(QVEL_KEY, qvel_rows, QPOS_KEY, rows)?;
    Ok(Some(SimulatorStates {
        nq,
        nv,
        qpos,
        qvel,
        extras: read_state_columns(&file, &reader, path, rows)?,
    }))
}

/// The other numeric `infos/*` arrays with one row (or one value) per state, by name: D4RL's
/// task values (AntMaze's `goal`, …) and whatever else a file keeps there
/// (`action_log_probs`, …).
fn read_state_columns(
    file: &H5File,
    reader: &KeyReader,
    path: &Path,
    rows: usize,
) -> Result<Vec<StateColumn>, DataError> {
    let group = guarded(path, "infos", || file.root_group().group("infos"))?;
    let mut names = guarded(path, "infos", || group.dataset_names())?;
    names.sort();
    let mut columns = Vec::new();
    for name in names {
        let key = format!("infos/{name}");
        if key == QPOS_KEY || key == QVEL_KEY {
            continue;
        }
        let Some(dataset) = reader.dataset(&key)? else {
            continue;
        };
        let width = match dataset.shape()[..] {
            [n] if n == rows => 1,
            [n, width] if n == rows && width > 0 => width,
            _ => continue,
        };
        reader.check_declared_size(&key, &dataset)?;
        let Ok(values) = guarded(path, &key, || dataset.read_numeric_as::<f64>()) else {
            continue;
        };
        columns.push(StateColumn {
            name,
            width,
            values,
        });
    }
    Ok(columns)
}

/// Writes `dataset` to `path` in the D4RL layout, with `metadata` in the `metadata` group.
/// Same as [`write_d4rl_with_states`] without simulator states.
///
/// # Errors
/// As [`write_d4rl_with_states`].
pub fn write_d4rl(
    dataset: &Dataset,
    path: &Path,
    metadata: &D4rlMetadata,
) -> Result<(), DataError> {
    write_d4rl_with_states(dataset, None, path, metadata)
}

/// Writes `dataset` to `path` in the D4RL layout, with `states` as `infos/qpos` and
/// `infos/qvel` (float64) when given, and `metadata` as scalar datasets below `metadata/`
/// (D4RL's form: h5py reads `f["metadata/env_name"][()]`). An entry whose value is a
/// canonical decimal integer (`"7"`, `"-3"`, not `"007"`) is stored as an int64 scalar, as
/// D4RL stores `metadata/iteration`; every other value as a UTF-8 string. A key with `/`
/// (`policy/checkpoint`) makes subgroups.
///
/// Arrays are stored chunked and compressed (shuffle + deflate), floats as float32 (the
/// states as float64) and flags as h5py booleans. The file is written under a temporary name
/// beside `path` (`path` + `.partial`), synced and renamed into place, so a failed or killed
/// write never leaves a truncated file at `path`.
///
/// # Errors
/// [`DataError::LengthMismatch`] when `states` does not hold one row per transition,
/// [`DataError::Io`] when the file cannot be created or renamed, [`DataError::Hdf5`] naming
/// the key whose write failed.
pub fn write_d4rl_with_states(
    dataset: &Dataset,
    states: Option<&SimulatorStates>,
    path: &Path,
    metadata: &D4rlMetadata,
) -> Result<(), DataError> {
    if let Some(states) = states {
        check_states(states, dataset.len())?;
    }
    let mut partial_name = path.as_os_str().to_owned();
    partial_name.push(".partial");
    let partial = PathBuf::from(partial_name);
    // Synced before the rename, so that after a crash the final name holds the whole file.
    let written = write_file(dataset, states, &partial, metadata).and_then(|()| {
        std::fs::File::open(&partial)
            .and_then(|file| file.sync_all())
            .map_err(|error| DataError::Io {
                path: partial.clone(),
                reason: error.to_string(),
            })
    });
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

fn check_states(states: &SimulatorStates, rows: usize) -> Result<(), DataError> {
    for column in &states.extras {
        if column.width == 0 || column.values.len() != rows * column.width {
            return Err(DataError::InvalidStateColumn {
                name: column.name.clone(),
                rows,
                width: column.width,
                found: column.values.len(),
            });
        }
    }
    for (field, width, found) in [
        (QPOS_KEY, states.nq, states.qpos.len()),
        (QVEL_KEY, states.nv, states.qvel.len()),
    ] {
        if width == 0 {
            return Err(DataError::ZeroDimension { field });
        }
        if found != rows * width {
            return Err(DataError::LengthMismatch {
                field,
                rows,
                width,
                expected: rows * width,
                found,
            });
        }
    }
    Ok(())
}

fn write_file(
    dataset: &Dataset,
    states: Option<&SimulatorStates>,
    path: &Path,
    metadata: &D4rlMetadata,
) -> Result<(), DataError> {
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
    if let Some(states) = states {
        let infos = guarded(path, "infos", || file.create_group("infos"))?;
        write_f64_matrix(&infos, path, QPOS_KEY, &states.qpos, rows, states.nq)?;
        write_f64_matrix(&infos, path, QVEL_KEY, &states.qvel, rows, states.nv)?;
        for column in &states.extras {
            let key = format!("infos/{}", column.name);
            write_f64_matrix(&infos, path, &key, &column.values, rows, column.width)?;
        }
    }
    write_metadata(&file, path, metadata)?;
    guarded(path, "<file>", || file.close())
}

fn write_metadata(file: &H5File, path: &Path, metadata: &D4rlMetadata) -> Result<(), DataError> {
    let mut entries: BTreeMap<&str, &str> = metadata
        .attributes
        .iter()
        .map(|(key, value)| (key.as_str(), value.as_str()))
        .collect();
    entries.insert(SOURCE_KEY, &metadata.source);
    if let Some(env_name) = &metadata.env_name {
        entries.insert(ENV_NAME_KEY, env_name);
    }
    guarded(path, METADATA_GROUP, || file.create_group(METADATA_GROUP))?;
    let mut created: HashSet<String> = HashSet::from([METADATA_GROUP.to_string()]);
    for (key, value) in entries {
        let full_key = format!("{METADATA_GROUP}/{key}");
        let (parent, name) = full_key.rsplit_once('/').unwrap_or((METADATA_GROUP, key));
        guarded(path, &full_key, || {
            let mut walked = METADATA_GROUP.to_string();
            for part in parent.split('/').skip(1) {
                let below = format!("{walked}/{part}");
                if created.insert(below.clone()) {
                    file.root_group().group(&walked)?.create_group(part)?;
                }
                walked = below;
            }
            write_scalar(&file.root_group().group(parent)?, name, value)
        })?;
    }
    Ok(())
}

/// Writes `value` as a scalar dataset: int64 when it is a canonical decimal integer, else a
/// null-padded UTF-8 string (h5py reads it as `bytes`, as D4RL's `np.string_` entries).
fn write_scalar(group: &H5Group, name: &str, value: &str) -> Result<(), Hdf5Error> {
    if let Ok(number) = value.parse::<i64>()
        && number.to_string() == value
    {
        return group
            .new_dataset::<i64>()
            .scalar()
            .create(name)?
            .write_raw(&[number]);
    }
    let mut bytes = value.as_bytes().to_vec();
    if bytes.is_empty() {
        bytes.push(0);
    }
    group
        .new_dataset::<u8>()
        .datatype(DatatypeMessage::FixedString {
            size: bytes.len() as u32,
            padding: 1,
            charset: 1,
        })
        .scalar()
        .create(name)?
        .write_raw_bytes(&bytes)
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

/// Writes `values` as `[rows, columns]` float64 into `group`, under the last part of `key`.
fn write_f64_matrix(
    group: &H5Group,
    path: &Path,
    key: &str,
    values: &[f64],
    rows: usize,
    columns: usize,
) -> Result<(), DataError> {
    let chunk_rows = chunk_rows(rows, columns * size_of::<f64>());
    let name = key.rsplit('/').next().unwrap_or(key);
    guarded(path, key, || {
        group
            .new_dataset::<f64>()
            .shape([rows, columns])
            .chunk(&[chunk_rows, columns])
            .shuffle_deflate(DEFLATE_LEVEL)
            .create(name)?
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
    fn states_and_collection_metadata_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("collected.hdf5");
        let dataset = varied_dataset();
        let rows = dataset.len();
        let states = SimulatorStates {
            nq: 6,
            nv: 5,
            qpos: (0..rows * 6)
                .map(|v| (v as f64).sqrt() * 1e-9 + 0.1)
                .collect(),
            qvel: (0..rows * 5).map(|v| -(v as f64) / 7.0).collect(),
            extras: vec![StateColumn {
                name: "goal".into(),
                width: 2,
                values: (0..rows * 2).map(|v| v as f64 * 0.25).collect(),
            }],
        };
        let mut metadata =
            D4rlMetadata::collected("Hopper-v5", "medium", 11, Some("runs/sac/step_100000"));
        metadata.attributes.insert("algorithm".into(), "SAC".into());
        metadata.attributes.insert("padded".into(), "007".into());
        write_d4rl_with_states(&dataset, Some(&states), &path, &metadata).unwrap();
        assert_eq!(read_d4rl(&path).unwrap(), dataset);
        assert_eq!(read_d4rl_states(&path).unwrap(), Some(states));
        assert_eq!(read_d4rl_metadata(&path).unwrap(), metadata);
        let file = H5File::open(&path).unwrap();
        let seed = file.dataset("metadata/seed").unwrap();
        assert!(seed.shape().is_empty(), "metadata entries are scalars");
        assert_eq!(seed.read_numeric_as::<i64>().unwrap(), vec![11]);
        let padded = file.dataset("metadata/padded").unwrap();
        assert_eq!(padded.read_strings().unwrap(), vec!["007".to_string()]);
    }

    #[test]
    fn a_further_state_column_of_the_wrong_length_is_rejected_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("short_goal.hdf5");
        let dataset = varied_dataset();
        let states = SimulatorStates {
            qpos: vec![0.0; dataset.len()],
            qvel: vec![0.0; dataset.len()],
            ..SimulatorStates::empty(1, 1)
        }
        .with_extras([("goal", 2)]);
        let error =
            write_d4rl_with_states(&dataset, Some(&states), &path, &D4rlMetadata::default())
                .unwrap_err();
        assert_eq!(
            error.to_string(),
            format!(
                "infos/goal has 0 values, expected {} rows x 2 (width at least 1)",
                dataset.len()
            )
        );
        assert!(!path.exists());
    }

    #[test]
    fn a_file_without_infos_has_no_states() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plain.hdf5");
        write_d4rl(&varied_dataset(), &path, &D4rlMetadata::default()).unwrap();
        assert_eq!(read_d4rl_states(&path).unwrap(), None);
    }

    #[test]
    fn states_of_the_wrong_length_are_rejected_before_writing() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("short_states.hdf5");
        let dataset = varied_dataset();
        let states = SimulatorStates {
            nq: 2,
            nv: 1,
            qpos: vec![0.0; 2 * dataset.len()],
            qvel: vec![0.0; dataset.len() - 1],
            extras: Vec::new(),
        };
        let error =
            write_d4rl_with_states(&dataset, Some(&states), &path, &D4rlMetadata::default())
                .unwrap_err();
        assert!(
            matches!(
                error,
                DataError::LengthMismatch {
                    field: "infos/qvel",
                    found: 299,
                    ..
                }
            ),
            "{error:?}"
        );
        assert!(!path.exists());
    }

    #[test]
    fn nan_in_a_file_names_the_key_and_the_file_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("nan_reward.hdf5");
        write_raw_file(&path, |file| {
            write_f32(file, "observations", &[3, 1], &[0.0, 1.0, 2.0])?;
            write_f32(file, "actions", &[3, 1], &[0.0, 1.0, -1.0])?;
            write_f32(file, "rewards", &[3], &[0.0, f32::NAN, 1.0])?;
            write_f32(file, "terminals", &[3], &[0.0, 0.0, 1.0])
        });
        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::NonFiniteInFile { key, row: 1, column: 0, .. }
                if key == "rewards"),
            "{error:?}"
        );
        assert!(error.to_string().contains("rewards[1][0] is NaN"));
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

    /// Writes the D4RL keys a file must have, `next_observations` when given, no `timeouts`.
    fn write_without_timeouts(
        path: &Path,
        observations: &[f32],
        next_observations: Option<&[f32]>,
        terminal_rows: &[usize],
    ) {
        let rows = observations.len();
        let terminals: Vec<f32> = (0..rows)
            .map(|i| f32::from(u8::from(terminal_rows.contains(&i))))
            .collect();
        write_raw_file(path, |file| {
            write_f32(file, "observations", &[rows, 1], observations)?;
            if let Some(next) = next_observations {
                write_f32(file, "next_observations", &[rows, 1], next)?;
            }
            write_f32(file, "actions", &[rows, 1], &vec![0.5; rows])?;
            write_f32(file, "rewards", &[rows], &vec![1.0; rows])?;
            write_f32(file, "terminals", &[rows], &terminals)
        });
    }

    #[test]
    fn without_timeouts_episodes_end_where_next_observations_leave_the_next_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("one_step_episodes.hdf5");
        let rows = 2000;
        let observations: Vec<f32> = (0..rows).map(|i| i as f32).collect();
        let next_observations: Vec<f32> = (0..rows).map(|i| -(i as f32) - 1.0).collect();
        let terminal_rows: Vec<usize> = (0..10).map(|k| 200 * k + 199).collect();
        write_without_timeouts(
            &path,
            &observations,
            Some(&next_observations),
            &terminal_rows,
        );
        let read = read_d4rl_with(&path, None).unwrap();
        assert_eq!(
            read.warnings,
            [ReadWarning::InferredEpisodeEnds { count: 1990 }]
        );
        assert_eq!(
            read.warnings[0].to_string(),
            "no 'timeouts' key: 1990 episode ends inferred where next_observations[t] differs \
             from observations[t + 1]"
        );
        let dataset = read.dataset;
        assert_eq!(dataset.next_observations(), next_observations, "as stored");
        let stats = crate::data::DatasetStats::of(&dataset);
        assert_eq!(
            (stats.episodes, stats.terminals, stats.timeouts),
            (2000, 10, 1990)
        );
        assert_eq!(stats.episode_lengths.max, 1.0);
        assert_eq!(read_d4rl(&path).unwrap(), dataset);

        let continuous = dir.path().join("continuous.hdf5");
        let next_rows: Vec<f32> = (1..=6).map(|i| i as f32).collect();
        write_without_timeouts(
            &continuous,
            &[0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            Some(&next_rows),
            &[2],
        );
        let read = read_d4rl_with(&continuous, None).unwrap();
        assert!(
            read.warnings.is_empty(),
            "nothing inferred: {:?}",
            read.warnings
        );
        assert_eq!(read.dataset.timeouts(), [false; 6]);
    }

    #[test]
    fn a_file_with_neither_timeouts_nor_next_observations_needs_a_setting() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("neither.hdf5");
        let observations: Vec<f32> = (0..200).map(|i| (i % 50) as f32).collect();
        write_without_timeouts(&path, &observations, None, &[]);

        let error = read_d4rl(&path).unwrap_err();
        assert!(
            matches!(&error, DataError::NoEpisodeEnds { .. }),
            "{error:?}"
        );
        let message = error.to_string();
        for fragment in [
            "neither 'timeouts' nor 'next_observations'",
            "transitions across episode boundaries",
            "terminals-only",
            "time-limit=N",
        ] {
            assert!(message.contains(fragment), "{message}");
        }

        let stream = read_d4rl_with(&path, Some(EpisodeEnds::TerminalsOnly)).unwrap();
        assert!(stream.warnings.is_empty());
        assert_eq!(
            stream.dataset.len(),
            199,
            "every row but the last, as chosen"
        );
        assert_eq!(stream.dataset.next_observation(49), &[0.0]);

        let limited = read_d4rl_with(&path, Some(EpisodeEnds::TimeLimit(50))).unwrap();
        let dataset = limited.dataset;
        assert_eq!(
            dataset.len(),
            4 * 49,
            "each episode's 50th row has no successor"
        );
        for i in 0..dataset.len() {
            assert_eq!(
                dataset.next_observation(i)[0],
                dataset.observation(i)[0] + 1.0,
                "transition {i} stays in its episode"
            );
        }
        let stats = crate::data::DatasetStats::of(&dataset);
        assert_eq!((stats.episodes, stats.timeouts), (4, 4));
    }

    #[test]
    fn a_file_with_timeouts_reads_as_before_and_a_setting_it_does_not_need_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("with_timeouts.hdf5");
        let dataset = varied_dataset();
        write_d4rl(&dataset, &path, &D4rlMetadata::default()).unwrap();
        let plain = read_d4rl_with(&path, None).unwrap();
        assert_eq!((plain.dataset, plain.warnings), (dataset.clone(), vec![]));
        let read = read_d4rl_with(&path, Some(EpisodeEnds::TimeLimit(7))).unwrap();
        assert_eq!(read.dataset, dataset);
        assert_eq!(
            read.warnings,
            [ReadWarning::UnusedEpisodeEnds {
                setting: EpisodeEnds::TimeLimit(7),
                reason: "the file has 'timeouts'"
            }]
        );
        assert_eq!(
            read.warnings[0].to_string(),
            "episode_ends = time-limit=7 is not used: the file has 'timeouts'"
        );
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
        assert!(
            matches!(&error, DataError::ActionOutOfBoundsInFile { key, row: 0, column: 0, .. }
                if key == "actions"),
            "{error:?}"
        );
        assert_eq!(
            error.to_string(),
            format!(
                "{}: actions[0][0] is 2, outside the action bounds [-1, 1]",
                path.display()
            )
        );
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
}
