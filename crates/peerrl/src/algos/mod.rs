//! algos (placeholder)
