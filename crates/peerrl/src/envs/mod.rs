//! envs (placeholder)
