//! run (placeholder)
