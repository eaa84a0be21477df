//! peers (placeholder)
