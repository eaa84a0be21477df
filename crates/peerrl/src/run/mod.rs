//! run (placeholder)

pub mod plots;
