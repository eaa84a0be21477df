//! peerrl: offline reinforcement learning with the Peer-Influenced Constraint.
#![deny(missing_docs)]

pub mod algos;
pub mod data;
pub mod envs;
pub mod nn;
pub mod peers;
pub mod rng;
pub mod run;
