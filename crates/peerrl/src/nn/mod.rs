//! nn (placeholder)
