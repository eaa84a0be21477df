//! Offline data: the transition [`Dataset`], its observation [`Normalizer`], batch sampling, the
//! online [`ReplayBuffer`], [`DatasetStats`], CORL's [`RewardNormalization`], and the D4RL and
//! Minari HDF5 file layouts.
//!
//! A [`Dataset`] is a structure of arrays (`f32` rows, `bool` flags) that is validated once, when it
//! is built, so every later consumer (normalisation, peer search, sampling) may rely on equal
//! lengths, finite values and actions in `[-1, 1]`. Files enter through [`read_dataset`] (either
//! layout, found by [`dataset_format`]), [`read_d4rl`] and [`read_minari`], and leave through
//! [`write_d4rl`] and [`write_d4rl_with_states`]; nothing else in the library opens data files.

mod d4rl;
mod dataset;
mod episode_ends;
mod format;
mod h5;
mod minari;
mod normalize;
mod replay;
mod rewards;
mod sampler;
mod stats;

use std::path::PathBuf;

pub use d4rl::{
    D4rlMetadata, SimulatorStates, StateColumn, read_d4rl, read_d4rl_metadata, read_d4rl_states,
    read_d4rl_with, write_d4rl, write_d4rl_with_states,
};
pub use dataset::{Dataset, DatasetParts};
pub use episode_ends::{DatasetRead, EpisodeEnds, ReadWarning};
pub use format::{
    DatasetFormat, DatasetMetadata, dataset_format, read_dataset, read_dataset_metadata,
    read_dataset_with,
};
pub use minari::{MinariMetadata, minari_main_file, read_minari, read_minari_metadata};
pub use normalize::Normalizer;
pub use replay::{ReplayBuffer, ReplayState, StateRow, Transition};
pub use rewards::{RewardNormalization, RewardNormalizer};
pub use sampler::Batch;
pub use stats::{DatasetStats, Summary};

/// Everything that can go wrong while building, reading or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A dataset with no transitions.
    #[error("dataset is empty: it holds no transitions")]
    Empty,
    /// A replay buffer asked to hold no transitions.
    #[error("replay buffer capacity is 0; it must hold at least one transition")]
    ZeroCapacity,
    /// A saved replay buffer whose parts do not fit together.
    #[error("saved replay buffer is inconsistent: {reason}")]
    InvalidReplay {
        /// What does not fit.
        reason: String,
    },
    /// `obs_dim` or `act_dim` is zero.
    #[error("{field} is 0; every transition needs at least one {field} component")]
    ZeroDimension {
        /// `"obs_dim"` or `"act_dim"`.
        field: &'static str,
    },
    /// A field's length does not match the number of transitions times its row width.
    #[error("{field} has {found} values, expected {expected} ({rows} rows x {width})")]
    LengthMismatch {
        /// The field whose length is wrong.
        field: &'static str,
        /// Number of transitions (the length of `rewards`).
        rows: usize,
        /// Values per row of this field.
        width: usize,
        /// `rows * width`.
        expected: usize,
        /// The length found.
        found: usize,
    },
    /// A further simulator-state column without one row of its width per transition.
    #[error("infos/{name} has {found} values, expected {rows} rows x {width} (width at least 1)")]
    InvalidStateColumn {
        /// The key below `infos/`.
        name: String,
        /// Number of transitions.
        rows: usize,
        /// Values per row.
        width: usize,
        /// The length found.
        found: usize,
    },
    /// A NaN or infinite value.
    #[error("{field}[{row}][{column}] is {value}, not a finite number")]
    NonFinite {
        /// The field holding the value.
        field: &'static str,
        /// Transition index.
        row: usize,
        /// Component within the row (0 for scalar fields).
        column: usize,
        /// The offending value.
        value: f32,
    },
    /// An action component outside `[-1, 1]`.
    #[error("actions[{row}][{column}] is {value}, outside the action bounds [-1, 1]")]
    ActionOutOfBounds {
        /// Transition index.
        row: usize,
        /// Action component.
        column: usize,
        /// The offending value.
        value: f32,
    },
    /// The file does not exist.
    #[error("{}: no such file", path.display())]
    FileNotFound {
        /// The path asked for.
        path: PathBuf,
    },
    /// The operating system refused to open, create or rename the file.
    #[error("{}: {reason}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        reason: String,
    },
    /// The file exists but is not an HDF5 file this reader can open.
    #[error("{}: not an HDF5 file ({reason})", path.display())]
    NotHdf5 {
        /// The file.
        path: PathBuf,
        /// What the HDF5 decoder reported.
        reason: String,
    },
    /// A required dataset is absent.
    #[error("{}: required key '{key}' is missing", path.display())]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The missing key.
        key: String,
    },
    /// A dataset is stored with a type the field cannot hold.
    #[error("{}: key '{key}' has datatype {found}, expected {expected}", path.display())]
    WrongDtype {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The stored datatype.
        found: String,
        /// What the field accepts.
        expected: &'static str,
    },
    /// A dataset has the wrong number of dimensions.
    #[error("{}: key '{key}' has shape {shape:?}, expected {expected}", path.display())]
    WrongRank {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The stored shape.
        shape: Vec<usize>,
        /// The shape the field needs.
        expected: &'static str,
    },
    /// Two datasets of one file disagree in their number of rows or row width.
    #[error(
        "{}: key '{key}' has {found} {what}, but '{reference}' has {expected}",
        path.display()
    )]
    KeyShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The key that disagrees.
        key: String,
        /// The key it is compared with.
        reference: String,
        /// `"rows"` or `"columns"`.
        what: &'static str,
        /// The length found in `key`.
        found: usize,
        /// The length in `reference`.
        expected: usize,
    },
    /// A flag dataset (`terminals`, `timeouts`) holds a value other than 0 or 1.
    #[error("{}: {key}[{row}] is {value}, expected 0 or 1", path.display())]
    InvalidFlag {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// Row index.
        row: usize,
        /// The offending value.
        value: f64,
    },
    /// The HDF5 decoder or encoder failed on one key (corrupt data, unsupported filter, ...).
    #[error("{}: key '{key}': {reason}", path.display())]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// The key being read or written.
        key: String,
        /// What the HDF5 library reported.
        reason: String,
    },
    /// The file's contents read fine but do not form a valid dataset.
    #[error("{}: {source}", path.display())]
    InvalidFile {
        /// The file.
        path: PathBuf,
        /// The validation rule that failed.
        #[source]
        source: Box<DataError>,
    },
    /// A NaN or infinite value in a file's array, at the file's row.
    #[error("{}: {key}[{row}][{column}] is {value}, not a finite number", path.display())]
    NonFiniteInFile {
        /// The file.
        path: PathBuf,
        /// The key holding the value.
        key: String,
        /// Row in the file.
        row: usize,
        /// Component within the row (0 for a `[rows]` array).
        column: usize,
        /// The offending value.
        value: f32,
    },
    /// An action component outside `[-1, 1]` in a file, at the file's row.
    #[error(
        "{}: {key}[{row}][{column}] is {value}, outside the action bounds [-1, 1]",
        path.display()
    )]
    ActionOutOfBoundsInFile {
        /// The file.
        path: PathBuf,
        /// The actions key.
        key: String,
        /// Row in the file.
        row: usize,
        /// Action component.
        column: usize,
        /// The offending value.
        value: f32,
    },
    /// A Minari episode whose observations are not one more than its steps.
    #[error(
        "{}: key '{key}' has {found} rows, expected {} (one more than the {steps} steps in rewards)",
        path.display(),
        steps + 1
    )]
    ObservationCount {
        /// The file.
        path: PathBuf,
        /// The observations key of the episode.
        key: String,
        /// Rows found.
        found: usize,
        /// Steps of the episode (the length of its rewards).
        steps: usize,
    },
    /// CORL's return-range reward normalisation cannot be fitted to the dataset.
    #[error("reward_normalization = \"return_range\": {reason}")]
    ReturnRange {
        /// Why not.
        reason: String,
    },
    /// The path is neither a D4RL nor a Minari dataset.
    #[error("{}: not a dataset this reader knows: {reason}", path.display())]
    UnknownLayout {
        /// The file or directory.
        path: PathBuf,
        /// What was looked for and not found.
        reason: String,
    },
    /// A D4RL file with neither `timeouts` nor `next_observations`, read without an
    /// [`EpisodeEnds`] setting.
    #[error(
        "{}: the file has neither 'timeouts' nor 'next_observations', so episode ends other \
         than terminals cannot be known, and successors taken from the next row would make \
         transitions across episode boundaries (one episode's last state followed by the next \
         one's first); say how its episodes end with the setting episode_ends: \
         \"terminals-only\" (only terminals end an episode) or \"time-limit=N\" (an episode \
         also ends at its N-th row, as D4RL's max_episode_steps) — `--set episode_ends=...` \
         for a run, `--episode-ends ...` for `peerrl datasets info`",
        path.display()
    )]
    NoEpisodeEnds {
        /// The file.
        path: PathBuf,
    },
    /// An [`EpisodeEnds`] setting that is neither `terminals-only` nor `time-limit=N`.
    #[error(
        "`{value}` is not an episode_ends setting: give terminals-only or time-limit=N with N \
         at least 1"
    )]
    InvalidEpisodeEnds {
        /// The text given.
        value: String,
    },
    /// A metadata file that cannot be parsed.
    #[error("{}: invalid metadata: {reason}", path.display())]
    InvalidMetadata {
        /// The metadata file.
        path: PathBuf,
        /// What the parser reported.
        reason: String,
    },
}
