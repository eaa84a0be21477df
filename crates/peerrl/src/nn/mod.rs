//! The tensor engine: small fused MLPs on `gemm`, with Adam and Polyak updates.
//!
//! peerrl's networks are narrow (a few 256-wide layers) and trained on batches of a few hundred
//! rows, where general autodiff frameworks spend most of a step on overhead rather than
//! arithmetic. This engine instead writes each layer's forward and backward by hand: row-major
//! f32 buffers, one `gemm` call per matrix product (split over the threads when large, with the
//! same bits as on one), bias and activation fused
//! into one pass over its output, and workspaces that keep activations between the forward and
//! backward passes so our code allocates nothing inside a step in steady state (gemm itself may
//! take small packing buffers per call). Every backward is
//! checked against finite differences in the tests.
//!
//! On top of the plain [`Mlp`] sit the pieces of the SAC family: [`EnsembleMlp`] (N critics in
//! one parameter vector, with EDAC's diversity term in closed form; its members may be spread
//! over rayon's threads, each computing exactly what it would alone), [`TanhGaussianPolicy`] and
//! the entropy [`Temperature`]. `torch.nn.init`'s [`xavier_uniform`] and [`orthogonal`]
//! initialise the layers of algorithms whose reference code draws them so.
//!
//! Layout is decided in one place: `linalg` is the only module that turns slices into strided
//! matrices for `gemm`. A network's parameters are one flat `Vec<f32>` (per layer the weight
//! `[in, out]` row-major, then the bias), so optimisers, target-network updates and checkpoints
//! treat a network as a single slice. The views in `linalg` take arbitrary strides so that an
//! ensemble of equally shaped members stored back to back can be driven member by member without
//! copies.

mod adam;
mod chunks;
mod ensemble;
mod gaussian;
mod init;
mod linalg;
mod mlp;
mod ops;
mod temperature;

pub use adam::{Adam, AdamConfig};
pub use ensemble::{
    DIVERSITY_NORM_EPS, EnsembleMlp, EnsembleWorkspace, Threading, argmin_over_members,
    mean_over_members, min_over_members, population_std_over_members, soft_update_ensemble,
    std_over_members,
};
pub use gaussian::{LOG_STD_MAX, LOG_STD_MIN, PolicyWorkspace, TanhCorrection, TanhGaussianPolicy};
pub use init::{orthogonal, xavier_uniform};
pub use linalg::{count_multiply_adds, multiply_adds_counted};
pub use mlp::{Mlp, MlpWorkspace, OutputActivation, soft_update, soft_update_params};
pub use ops::{concat_columns, repeat_rows, right_columns};
pub use temperature::Temperature;

/// Errors from building networks and restoring their state.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum NnError {
    /// An MLP needs at least an input and an output size.
    #[error("MLP layer_sizes needs at least 2 entries (input and output), got {got}")]
    TooFewLayers {
        /// Number of sizes given.
        got: usize,
    },
    /// A layer of width zero.
    #[error("MLP layer_sizes[{index}] is 0 in {layer_sizes:?}; every layer needs a width >= 1")]
    ZeroLayerSize {
        /// Position of the zero.
        index: usize,
        /// The sizes given.
        layer_sizes: Vec<usize>,
    },
    /// A parameter vector of the wrong length.
    #[error("MLP params: expected {expected} values, got {got}")]
    ParamLength {
        /// The network's parameter count.
        expected: usize,
        /// Length of the vector given.
        got: usize,
    },
    /// An ensemble needs at least one member.
    #[error("ensemble num_members is 0; it needs at least 1 member")]
    NoMembers,
    /// A tanh-Gaussian policy with no action dimensions.
    #[error("policy act_dim is 0; it needs at least 1 action dimension")]
    ZeroActionDim,
    /// Log-std clip bounds that are not an interval.
    #[error("policy log_std bounds [{min}, {max}] need min < max, both finite")]
    LogStdBounds {
        /// The lower bound given.
        min: String,
        /// The upper bound given.
        max: String,
    },
    /// Saved optimiser state of the wrong length.
    #[error("Adam state {field}: expected {expected} values, got {got}")]
    AdamStateLength {
        /// Which moment vector (`first_moment` or `second_moment`).
        field: &'static str,
        /// The optimiser's parameter count.
        expected: usize,
        /// Length of the vector given.
        got: usize,
    },
}
