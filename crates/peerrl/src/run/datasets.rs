//! Finding a run's dataset: a D4RL or Minari HDF5 dataset, or one of peerrl's built-in datasets
//! made on the fly; and describing a dataset.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::data::{
    Dataset, DatasetFormat, DatasetStats, EpisodeEnds, ReadWarning, read_dataset_metadata,
    read_dataset_with,
};
use crate::envs::{self, BUILTIN_DATASETS};

use super::RunError;

/// A dataset ready for training, and the environment it comes from when known.
#[derive(Clone, Debug)]
pub struct LoadedDataset {
    /// The transitions.
    pub dataset: Dataset,
    /// The environment named by the built-in dataset or the file's metadata.
    pub env: Option<String>,
    /// What the reader reports for the user (episode ends it inferred, a setting not used).
    pub warnings: Vec<ReadWarning>,
}

/// Whether `name` is one of peerrl's built-in datasets.
pub fn is_builtin(name: &str) -> bool {
    BUILTIN_DATASETS.contains(&name)
}

/// Makes the built-in dataset `name` with `seed`.
pub fn make_builtin(name: &str, seed: u64) -> Result<LoadedDataset, RunError> {
    let parts = envs::make_builtin_dataset(name, seed)?;
    Ok(LoadedDataset {
        dataset: Dataset::new(parts)?,
        env: Some(envs::env_for_dataset(name)?.to_string()),
        warnings: Vec::new(),
    })
}

/// Loads `spec`: a built-in dataset name, or else a path to a D4RL HDF5 file or a Minari
/// dataset (its `main_data.hdf5` or its directory), the layout found by
/// [`crate::data::dataset_format`]. A D4RL file with neither `timeouts` nor
/// `next_observations` is refused; [`load_with`] takes the setting that reads it.
pub fn load(spec: &str, seed: u64) -> Result<LoadedDataset, RunError> {
    load_with(spec, seed, None)
}

/// As [`load`], with the run's `episode_ends` setting (see [`EpisodeEnds`]).
pub fn load_with(
    spec: &str,
    seed: u64,
    episode_ends: Option<EpisodeEnds>,
) -> Result<LoadedDataset, RunError> {
    if is_builtin(spec) {
        let mut loaded = make_builtin(spec, seed)?;
        loaded
            .warnings
            .extend(episode_ends.map(|setting| ReadWarning::UnusedEpisodeEnds {
                setting,
                reason: "a built-in dataset marks where its episodes end",
            }));
        return Ok(loaded);
    }
    let path = file_of(spec)?;
    let read = read_dataset_with(path, episode_ends)?;
    let env = read_dataset_metadata(path)?.env_name;
    Ok(LoadedDataset {
        dataset: read.dataset,
        env,
        warnings: read.warnings,
    })
}

/// The file a dataset `spec` that is not a built-in name names. A bare name (no folder) that is
/// no file either is more likely a mistyped built-in name than a missing file, so the error
/// lists the built-in names.
fn file_of(spec: &str) -> Result<&Path, RunError> {
    let path = Path::new(spec);
    let bare_name = path
        .parent()
        .is_some_and(|parent| parent.as_os_str().is_empty());
    if bare_name && !path.exists() {
        return Err(envs::no_such_dataset(spec).into());
    }
    Ok(path)
}

/// A description of a dataset, as `peerrl datasets info` prints it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetInfo {
    /// The name or path asked for.
    pub dataset: String,
    /// The file layout; `None` for a built-in dataset.
    pub format: Option<DatasetFormat>,
    /// The environment, when known.
    pub env: Option<String>,
    /// The file's other metadata entries (empty for a built-in dataset).
    pub metadata: BTreeMap<String, String>,
    /// Size, dimensions, episodes and returns.
    pub stats: DatasetStats,
    /// [`Dataset::content_sha256`]: equal for two files only when their transitions are equal
    /// bit for bit, whatever their metadata.
    pub content_sha256: String,
}

/// Describes `spec` (as [`load_with`] takes it; a built-in dataset is made with seed 0), with
/// the warnings its reading gave.
pub fn info(
    spec: &str,
    episode_ends: Option<EpisodeEnds>,
) -> Result<(DatasetInfo, Vec<ReadWarning>), RunError> {
    let loaded = load_with(spec, 0, episode_ends)?;
    let (format, metadata) = if is_builtin(spec) {
        (None, BTreeMap::new())
    } else {
        let metadata = read_dataset_metadata(file_of(spec)?)?;
        (Some(metadata.format), metadata.attributes)
    };
    let info = DatasetInfo {
        dataset: spec.to_string(),
        format,
        env: loaded.env,
        metadata,
        stats: DatasetStats::of(&loaded.dataset),
        content_sha256: loaded.dataset.content_sha256(),
    };
    Ok((info, loaded.warnings))
}

/// Longest metadata value printed in full; longer ones (Minari's JSON-encoded spaces and env
/// specs) are cut, since `--json` gives them whole.
const SHOWN_VALUE_CHARS: usize = 100;

/// Human-readable: one `name: value` line per item, the metadata indented below.
impl std::fmt::Display for DatasetInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "dataset: {}", self.dataset)?;
        match self.format {
            Some(format) => writeln!(f, "format: {format}")?,
            None => writeln!(f, "format: built-in")?,
        }
        writeln!(f, "env: {}", self.env.as_deref().unwrap_or("unknown"))?;
        write!(f, "{}", self.stats)?;
        writeln!(f, "content sha256: {}", self.content_sha256)?;
        if !self.metadata.is_empty() {
            writeln!(f, "metadata:")?;
            for (key, value) in &self.metadata {
                let shown: String = value.chars().take(SHOWN_VALUE_CHARS).collect();
                let cut = if shown.len() < value.len() {
                    " ..."
                } else {
                    ""
                };
                writeln!(f, "  {key}: {shown}{cut}")?;
            }
        }
        Ok(())
    }
}
