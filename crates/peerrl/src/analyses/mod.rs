//! The paper's analyses of trained agents: the Coupling Effect's uncertainty metrics over a
//! sweep ([`coupling`]), the in-distribution ratio of a policy ([`in_distribution`]), and what an
//! agent learned in the toy worlds, as tables and pictures ([`views`]).
//!
//! Built on [`crate::run`] (agents restored from checkpoints, datasets, rollouts, logs), on
//! [`crate::experiments`] for the sweeps the coupling analysis reads, and on [`crate::plots`];
//! only the command-line tool calls it.

pub mod coupling;
pub mod in_distribution;
pub mod views;
