//! Analyses.

pub mod coupling;
pub mod in_distribution;
pub mod views;
