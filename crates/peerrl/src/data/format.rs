//! Telling the supported file layouts apart, so callers can read any dataset file with one
//! call: [`read_dataset`] and [`read_dataset_metadata`].

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::DataError;
use super::d4rl::{read_d4rl_metadata, read_d4rl_with};
use super::dataset::Dataset;
use super::episode_ends::{DatasetRead, EpisodeEnds, ReadWarning};
use super::h5::{guarded, open};
use super::minari::{has_episode_groups, minari_main_file, read_minari, read_minari_metadata};

/// A dataset file layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetFormat {
    /// D4RL: one array per field at the file's root.
    D4rl,
    /// Minari: one group per episode.
    Minari,
}

impl std::fmt::Display for DatasetFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DatasetFormat::D4rl => "D4RL",
            DatasetFormat::Minari => "Minari",
        })
    }
}

/// The metadata of a dataset file of either layout.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct DatasetMetadata {
    /// The file's layout.
    pub format: DatasetFormat,
    /// The environment the data comes from, when the file names it (D4RL: `metadata/env_name`;
    /// Minari: the `id` of `env_spec`).
    pub env_name: Option<String>,
    /// Every other entry by name (D4RL: `source` and the `metadata` entries; Minari: the root
    /// attributes and `metadata.json`).
    pub attributes: BTreeMap<String, String>,
}

/// The layout of the dataset at `path`: Minari for a directory or a file with `episode_<id>`
/// groups at its root, D4RL for a file with an `observations` dataset at its root.
///
/// # Errors
/// [`DataError::FileNotFound`], [`DataError::Io`] or [`DataError::NotHdf5`] when the file
/// cannot be opened, [`DataError::UnknownLayout`] when it is neither layout.
pub fn dataset_format(path: &Path) -> Result<DatasetFormat, DataError> {
    if path.is_dir() {
        minari_main_file(path)?;
        return Ok(DatasetFormat::Minari);
    }
    let file = open(path)?;
    let root_datasets = guarded(path, "/", || file.root_group().dataset_names())?;
    if root_datasets.iter().any(|name| name == "observations") {
        return Ok(DatasetFormat::D4rl);
    }
    if has_episode_groups(&file, path)? {
        return Ok(DatasetFormat::Minari);
    }
    Err(DataError::UnknownLayout {
        path: path.to_path_buf(),
        reason: "neither D4RL (no 'observations' dataset at the root) nor Minari \
                 (no 'episode_<id>' groups)"
            .into(),
    })
}

/// Reads the dataset at `path` in whichever layout [`dataset_format`] finds, with
/// [`crate::data::read_d4rl`] or [`read_minari`].
///
/// # Errors
/// As [`dataset_format`] and the chosen reader.
pub fn read_dataset(path: &Path) -> Result<Dataset, DataError> {
    read_dataset_with(path, None).map(|read| read.dataset)
}

/// As [`read_dataset`], with the `episode_ends` setting for a D4RL file that needs one
/// ([`read_d4rl_with`]) and the warnings the caller should pass on. A Minari dataset keeps
/// each episode apart and needs no setting.
///
/// # Errors
/// As [`read_dataset`].
pub fn read_dataset_with(
    path: &Path,
    episode_ends: Option<EpisodeEnds>,
) -> Result<DatasetRead, DataError> {
    match dataset_format(path)? {
        DatasetFormat::D4rl => read_d4rl_with(path, episode_ends),
        DatasetFormat::Minari => Ok(DatasetRead {
            dataset: read_minari(path)?,
            warnings: episode_ends
                .map(|setting| ReadWarning::UnusedEpisodeEnds {
                    setting,
                    reason: "a Minari dataset keeps each episode in its own group",
                })
                .into_iter()
                .collect(),
        }),
    }
}

/// Reads the metadata of the dataset at `path` in whichever layout [`dataset_format`] finds.
///
/// # Errors
/// As [`dataset_format`], [`read_d4rl_metadata`] and [`read_minari_metadata`].
pub fn read_dataset_metadata(path: &Path) -> Result<DatasetMetadata, DataError> {
    let format = dataset_format(path)?;
    Ok(match format {
        DatasetFormat::D4rl => {
            let metadata = read_d4rl_metadata(path)?;
            let mut attributes = metadata.attributes;
            if !metadata.source.is_empty() {
                attributes.insert("source".into(), metadata.source);
            }
            DatasetMetadata {
                format,
                env_name: metadata.env_name,
                attributes,
            }
        }
        DatasetFormat::Minari => {
            let metadata = read_minari_metadata(path)?;
            DatasetMetadata {
                format,
                env_name: metadata.env_name,
                attributes: metadata.attributes,
            }
        }
    })
}
