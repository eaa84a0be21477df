//! peerrl: offline reinforcement learning with the Peer-Influenced Constraint.
#![deny(missing_docs)]

pub mod algos;
pub mod analyses;
pub mod collect;
pub mod data;
pub mod envs;
pub mod experiments;
pub mod nn;
pub mod peers;
pub mod plots;
pub mod rng;
pub mod run;
