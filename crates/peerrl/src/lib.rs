//! peerrl: offline reinforcement learning with the Peer-Influenced Constraint.
//!
//! The modules in layers, each calling only those below it (`docs/architecture.md` lists every
//! file):
//! - [`rng`], [`data`], [`envs`], [`plots`]: seeded generators; datasets, buffers and their file
//!   formats; the environments; PNG figures drawn from plain numbers;
//! - [`nn`], then [`peers`]: the networks and their hand-written gradients; the peer index;
//! - [`algos`]: the algorithms, which only compute;
//! - [`run`]: running an algorithm — the offline, online and fine-tuning loops and what they
//!   read and write;
//! - [`collect`] (making datasets), [`experiments`] (sweeps, reports, benchmarks) and
//!   [`export`] (a trained policy as ONNX or PyTorch files), all on top of `run`; [`analyses`]
//!   (the paper's analyses of trained agents) on top of `run` and `experiments`, whose sweeps it
//!   reads.
//!
//! The command-line tool (`crates/peerrl-cli`) sits above them all.
#![deny(missing_docs)]

pub mod algos;
pub mod analyses;
pub mod collect;
pub mod data;
pub mod envs;
pub mod experiments;
pub mod export;
mod hex;
pub mod nn;
pub mod peers;
pub mod plots;
pub mod rng;
pub mod run;
