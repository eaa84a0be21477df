//! Finding a run's dataset: a D4RL-layout HDF5 file, or one of peerrl's built-in datasets made
//! on the fly; and writing built-in datasets to files.

use std::path::Path;

use crate::data::{D4rlMetadata, Dataset, read_d4rl, read_d4rl_metadata, write_d4rl};
use crate::envs::{self, BUILTIN_DATASETS};

use super::RunError;

/// A dataset ready for training, and the environment it comes from when known.
#[derive(Clone, Debug)]
pub struct LoadedDataset {
    /// The transitions.
    pub dataset: Dataset,
    /// The environment named by the built-in dataset or the file's metadata.
    pub env: Option<String>,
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
    })
}

/// Loads `spec`: a built-in dataset name, or else a path to an HDF5 file in the D4RL layout.
pub fn load(spec: &str, seed: u64) -> Result<LoadedDataset, RunError> {
    if is_builtin(spec) {
        return make_builtin(spec, seed);
    }
    let path = Path::new(spec);
    let dataset = read_d4rl(path)?;
    let env = read_d4rl_metadata(path)?.env_name;
    Ok(LoadedDataset { dataset, env })
}

/// Writes the built-in dataset `name` made with `seed` to `out` in the D4RL layout.
pub fn write_builtin(name: &str, seed: u64, out: &Path) -> Result<Dataset, RunError> {
    let loaded = make_builtin(name, seed)?;
    let metadata = D4rlMetadata {
        env_name: loaded.env.clone(),
        source: format!("peerrl datasets make {name} --seed {seed}"),
        ..D4rlMetadata::default()
    };
    write_d4rl(&loaded.dataset, out, &metadata)?;
    Ok(loaded.dataset)
}
