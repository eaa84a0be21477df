//! Reading datasets in Minari's HDF5 layout.
//!
//! A Minari dataset is a directory `<dataset>/data/` holding `main_data.hdf5` and, since
//! Minari 0.5, `metadata.json` (`dataset_id`, `env_spec`, `total_steps`, ...; older versions
//! keep those as attributes of the HDF5 file's root). The file has one group per episode,
//! `episode_<id>` (attributes `id`, `total_steps`, maybe `seed`), holding for its `N` steps:
//! `observations` `[N + 1, ...]` (the first state and every successor), `actions` `[N, ...]`,
//! `rewards` `[N]`, `terminations` `[N]` and `truncations` `[N]` (booleans), and an `infos`
//! group or dataset, which is not read.
//!
//! A dict observation space is a group of arrays (nested dicts nest groups). Its parts are
//! concatenated per row in this order: `achieved_goal`, `observation`, `desired_goal`, then
//! any other keys by name (tuple spaces' `_index_<i>` keys by `i`). For Gymnasium-Robotics'
//! AntMaze, whose `achieved_goal` is the ant's x-y position and `observation` the rest of
//! its state, this gives D4RL's antmaze state (x-y, then the other joints and velocities)
//! followed by the goal.
//!
//! Transitions: for step `t` of an episode, `(obs[t], actions[t], rewards[t], obs[t + 1])`,
//! terminal when `terminations[t]`; a non-terminal step is a timeout when `truncations[t]` or
//! when it is the episode's last step, so every episode ends in the dataset where it ends in
//! the file. Episodes are read in order of their numeric id; one with no steps adds nothing.
//! The checks of the D4RL reader apply (dtypes, row counts, finite values, actions in
//! `[-1, 1]` with no tolerance), and every episode must have the first one's dimensions.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rust_hdf5::H5File;

use super::DataError;
use super::d4rl::attribute_text;
use super::dataset::{Dataset, DatasetParts};
use super::h5::{KeyReader, Matrix, Rank, guarded, open};

const MAIN_FILE: &str = "main_data.hdf5";
const METADATA_FILE: &str = "metadata.json";
const OBSERVATION_KEY_ORDER: [&str; 3] = ["achieved_goal", "observation", "desired_goal"];

/// What a Minari dataset says about itself, from its `metadata.json` and the attributes of
/// its HDF5 file's root.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct MinariMetadata {
    /// `dataset_id`, e.g. `mujoco/hopper/medium-v0`.
    pub dataset_id: Option<String>,
    /// The `id` inside the `env_spec` JSON, e.g. `Hopper-v5`.
    pub env_name: Option<String>,
    /// Every entry, by name: strings as stored, other JSON values as JSON text, numbers in
    /// decimal. `metadata.json` wins over a root attribute of the same name.
    pub attributes: BTreeMap<String, String>,
}

/// The `main_data.hdf5` that `path` names: the file itself, or the one in `path/data/` or
/// `path/` when `path` is a directory.
///
/// # Errors
/// [`DataError::FileNotFound`] when `path` does not exist, [`DataError::UnknownLayout`] for
/// a directory without `main_data.hdf5`.
pub fn minari_main_file(path: &Path) -> Result<PathBuf, DataError> {
    if !path.exists() {
        return Err(DataError::FileNotFound {
            path: path.to_path_buf(),
        });
    }
    if !path.is_dir() {
        return Ok(path.to_path_buf());
    }
    [path.join("data").join(MAIN_FILE), path.join(MAIN_FILE)]
        .into_iter()
        .find(|candidate| candidate.is_file())
        .ok_or_else(|| DataError::UnknownLayout {
            path: path.to_path_buf(),
            reason: format!("a directory holding neither data/{MAIN_FILE} nor {MAIN_FILE}"),
        })
}

/// Reads the Minari dataset at `path` (its `main_data.hdf5`, or a directory as
/// [`minari_main_file`] resolves it) into a validated [`Dataset`], with the transition rules
/// of the module documentation.
///
/// # Errors
/// As [`minari_main_file`]; as [`crate::data::read_d4rl`] for the keys of each episode
/// (named `episode_<id>/<key>`); [`DataError::MissingKey`] for a file without episode groups
/// (key `episode_0`); [`DataError::ObservationCount`] when an episode's observations are not
/// one more than its steps.
pub fn read_minari(path: &Path) -> Result<Dataset, DataError> {
    let main_file = minari_main_file(path)?;
    let path = main_file.as_path();
    let file = open(path)?;
    let reader = KeyReader { file: &file, path };
    let episodes = episode_groups(&file, path)?;
    let Some(&(first_id, _)) = episodes.first() else {
        return Err(reader.missing("episode_0"));
    };
    let mut parts: Option<DatasetParts> = None;
    for (_, name) in &episodes {
        let episode = read_episode(&reader, name)?;
        let parts = parts.get_or_insert_with(|| {
            DatasetParts::empty(episode.observations.columns, episode.actions.columns)
        });
        for (key, found, expected) in [
            ("observations", episode.observations.columns, parts.obs_dim),
            ("actions", episode.actions.columns, parts.act_dim),
        ] {
            if found != expected {
                return Err(reader.shape_mismatch(
                    &format!("{name}/{key}"),
                    &format!("episode_{first_id}/{key}"),
                    "columns",
                    found,
                    expected,
                ));
            }
        }
        let steps = episode.rewards.len();
        for t in 0..steps {
            let terminal = episode.terminations[t];
            let timeout = !terminal && (episode.truncations[t] || t + 1 == steps);
            parts.push(
                episode.observations.row(t),
                episode.actions.row(t),
                episode.rewards[t],
                episode.observations.row(t + 1),
                terminal,
                timeout,
            );
        }
    }
    let parts = parts.unwrap_or_default();
    Dataset::new(parts).map_err(|source| DataError::InvalidFile {
        path: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Reads the metadata of the Minari dataset at `path` (file or directory, as
/// [`minari_main_file`] resolves it): the root attributes of `main_data.hdf5` and the
/// `metadata.json` beside it, when there is one.
///
/// # Errors
/// As [`minari_main_file`], [`DataError::Hdf5`] when an attribute cannot be decoded,
/// [`DataError::InvalidMetadata`] when `metadata.json` is not a JSON object.
pub fn read_minari_metadata(path: &Path) -> Result<MinariMetadata, DataError> {
    let main_file = minari_main_file(path)?;
    let file = open(&main_file)?;
    let root = file.root_group();
    let mut attributes = BTreeMap::new();
    guarded(&main_file, "/", || {
        for name in root.attr_names()? {
            if let Some(value) = attribute_text(&root, &name)? {
                attributes.insert(name, value);
            }
        }
        Ok(())
    })?;
    let json_path = main_file.with_file_name(METADATA_FILE);
    if json_path.is_file() {
        let invalid = |reason: String| DataError::InvalidMetadata {
            path: json_path.clone(),
            reason,
        };
        let text = std::fs::read_to_string(&json_path).map_err(|error| DataError::Io {
            path: json_path.clone(),
            reason: error.to_string(),
        })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|error| invalid(error.to_string()))?;
        let serde_json::Value::Object(entries) = value else {
            return Err(invalid("the top level is not a JSON object".into()));
        };
        for (name, value) in entries {
            let text = match value {
                serde_json::Value::String(text) => text,
                other => other.to_string(),
            };
            attributes.insert(name, text);
        }
    }
    let env_name = attributes
        .get("env_spec")
        .and_then(|spec| serde_json::from_str::<serde_json::Value>(spec).ok())
        .and_then(|spec| spec.get("id")?.as_str().map(str::to_string));
    Ok(MinariMetadata {
        dataset_id: attributes.get("dataset_id").cloned(),
        env_name,
        attributes,
    })
}

/// Whether the open file's root holds `episode_<id>` groups.
pub(super) fn has_episode_groups(file: &H5File, path: &Path) -> Result<bool, DataError> {
    Ok(!episode_groups(file, path)?.is_empty())
}

/// The root's `episode_<id>` groups as `(id, name)`, by id.
fn episode_groups(file: &H5File, path: &Path) -> Result<Vec<(u64, String)>, DataError> {
    let names = guarded(path, "/", || file.root_group().group_names())?;
    let mut episodes: Vec<(u64, String)> = names
        .into_iter()
        .filter_map(|name| {
            let id = name.strip_prefix("episode_")?.parse().ok()?;
            Some((id, name))
        })
        .collect();
    episodes.sort();
    Ok(episodes)
}

/// The arrays of one episode, checked against each other.
struct Episode {
    observations: Matrix,
    actions: Matrix,
    rewards: Vec<f32>,
    terminations: Vec<bool>,
    truncations: Vec<bool>,
}

fn read_episode(reader: &KeyReader, name: &str) -> Result<Episode, DataError> {
    let rewards_key = format!("{name}/rewards");
    let rewards = reader.column(&rewards_key)?;
    let steps = rewards.len();
    let observations = read_observations(reader, &format!("{name}/observations"))?;
    if observations.rows != steps + 1 {
        return Err(DataError::ObservationCount {
            path: reader.path.to_path_buf(),
            key: format!("{name}/observations"),
            found: observations.rows,
            steps,
        });
    }
    let actions_key = format!("{name}/actions");
    let actions = reader.matrix(&actions_key, Rank::AnyFlattened)?;
    reader.check_rows(&actions_key, actions.rows, &rewards_key, steps)?;
    reader.check_action_bounds(&actions_key, &actions)?;
    let mut flags = Vec::with_capacity(2);
    for flag in ["terminations", "truncations"] {
        let key = format!("{name}/{flag}");
        let values = reader.flags(&key)?;
        reader.check_rows(&key, values.len(), &rewards_key, steps)?;
        flags.push(values);
    }
    let truncations = flags.pop().unwrap_or_default();
    let terminations = flags.pop().unwrap_or_default();
    Ok(Episode {
        observations,
        actions,
        rewards,
        terminations,
        truncations,
    })
}

/// The observations at `key`: one array, or a dict group flattened in the documented order.
fn read_observations(reader: &KeyReader, key: &str) -> Result<Matrix, DataError> {
    if reader.dataset(key)?.is_some() {
        return reader.matrix(key, Rank::AnyFlattened);
    }
    let (datasets, groups) = match guarded(reader.path, key, || {
        let group = reader.file.root_group().group(key)?;
        Ok((group.dataset_names()?, group.group_names()?))
    }) {
        Ok(names) => names,
        Err(_) => return Err(reader.missing(key)),
    };
    let mut names: Vec<String> = datasets.into_iter().chain(groups).collect();
    names.sort_by_key(|name| observation_key_rank(name));
    let mut parts: Vec<(String, Matrix)> = Vec::with_capacity(names.len());
    for name in &names {
        let part_key = format!("{key}/{name}");
        let part = read_observations(reader, &part_key)?;
        if let Some((first_key, first)) = parts.first() {
            reader.check_rows(&part_key, part.rows, first_key, first.rows)?;
        }
        parts.push((part_key, part));
    }
    let Some(rows) = parts.first().map(|(_, part)| part.rows) else {
        return Err(reader.missing(&format!("{key}/observation")));
    };
    let columns = parts.iter().map(|(_, part)| part.columns).sum();
    let mut values = Vec::with_capacity(rows * columns);
    for row in 0..rows {
        for (_, part) in &parts {
            values.extend_from_slice(part.row(row));
        }
    }
    Ok(Matrix {
        rows,
        columns,
        values,
    })
}

/// Sort key of a dict observation's part: the named keys first, in their order, then tuple
/// indices by number, then the rest by name.
fn observation_key_rank(name: &str) -> (usize, u64, String) {
    if let Some(position) = OBSERVATION_KEY_ORDER.iter().position(|key| *key == name) {
        return (position, 0, String::new());
    }
    match name.strip_prefix("_index_").and_then(|i| i.parse().ok()) {
        Some(index) => (OBSERVATION_KEY_ORDER.len(), index, String::new()),
        None => (OBSERVATION_KEY_ORDER.len() + 1, 0, name.to_string()),
    }
}
