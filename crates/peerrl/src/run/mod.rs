//! Running algorithms: the offline, online and fine-tuning loops, and what they read and write —
//! configurations, datasets, agents built or restored from checkpoints, rollouts and evaluation,
//! checkpoints and resume points, run directories and their logs, and a trained policy as a user
//! acts with it ([`policy::Policy`]). Written once here and shared by every algorithm.
//!
//! This is the layer that touches files: algorithms below it only compute, the CLI above it only
//! parses arguments and prints what these functions return. It calls [`crate::algos`] and the
//! layers under it (`data`, `envs`, `peers`, `nn`, `rng`), and nothing above: dataset making
//! ([`crate::collect`]), experiments ([`crate::experiments`]) and analyses
//! ([`crate::analyses`]) are built on it and share its error type, [`RunError`].

mod a_star_probe;
pub mod checkpoint;
pub mod config;
pub mod control;
pub mod datasets;
pub mod finetune;
pub mod machine;
pub mod online;
mod peer_cache;
pub mod policy;
pub mod progress_lines;
mod resume_point;
pub mod rollout;
pub mod run_dir;
pub mod saved_eval;
mod tensorboard;
pub mod train;

use std::path::PathBuf;

use thiserror::Error;

pub use config::{OnlineConfig, Preset, SaveReplay, TrainConfig};

/// Errors of the run layer and of the modules built on it: configuration, I/O, and those of the
/// layers below.
#[derive(Debug, Error)]
pub enum RunError {
    /// A configuration that cannot run.
    #[error("configuration: {0}")]
    Config(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// A checkpoint that cannot be used.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
    /// A dataset that cannot be used.
    #[error(transparent)]
    Data(#[from] crate::data::DataError),
    /// An environment that cannot be made.
    #[error(transparent)]
    Env(#[from] crate::envs::EnvError),
    /// The peer index could not be built.
    #[error(transparent)]
    Peers(#[from] crate::peers::PeerError),
    /// The algorithm rejected its configuration or state.
    #[error(transparent)]
    Algo(#[from] crate::algos::AlgoError),
    /// A picture (of an analysis or an experiment) could not be drawn.
    #[error(transparent)]
    Plot(#[from] crate::plots::PlotError),
    /// Training produced a non-finite value.
    #[error("training diverged at step {step}: {term} is {value}")]
    Diverged {
        /// The step.
        step: u64,
        /// What stopped being finite: a quoted metric (`` `critic_loss` ``), a weight tensor, an
        /// action.
        term: String,
        /// Its value.
        value: f64,
    },
    /// The run stopped before its end because its [`control::StopSignal`] asked it to, leaving a
    /// checkpoint (offline) or resume point (online, fine-tuning) that `--resume` continues from.
    #[error("stopped on request after step {step}; {} continues it", .checkpoint.display())]
    Stopped {
        /// The last step done.
        step: u64,
        /// The sidecar of the checkpoint or resume point written at that step.
        checkpoint: PathBuf,
    },
}

/// The stack of each of rayon's global threads once [`on_compute_thread`] builds the pool: the
/// main thread's usual size, since a whole command runs on one of them.
const COMPUTE_THREAD_STACK: usize = 8 << 20;

/// Runs `work` on one of rayon's global threads and returns what it returns.
///
/// The parallel parts of an update step (critics side by side, matrix products split by tiles,
/// Adam in chunks) are rayon splits. Started from a rayon thread, a split over one thread runs
/// inline and one over several hands its halves to the sibling threads directly; started from
/// any other thread, every split is handed to the pool and waited for, which cost a 256-256
/// TD3+BC step more than a quarter of its time (docs/benchmarks.md). Results are the same bits either way. The pool is
/// built here unless something built it already (its size follows `RAYON_NUM_THREADS`).
pub fn on_compute_thread<T: Send>(work: impl FnOnce() -> T + Send) -> T {
    // An error only says the global pool exists already, which is all this needs.
    let _ = rayon::ThreadPoolBuilder::new()
        .stack_size(COMPUTE_THREAD_STACK)
        .build_global();
    rayon::scope(|_| work())
}

impl RunError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        RunError::Io {
            path: path.into(),
            source,
        }
    }
}
