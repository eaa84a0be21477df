//! data (placeholder)
