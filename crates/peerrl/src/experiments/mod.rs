//! Experiments.

pub mod bench;
pub mod report;
pub mod sweep;
