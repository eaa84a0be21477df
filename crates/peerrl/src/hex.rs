//! Lowercase hexadecimal text of digests, as checkpoints and `datasets info` print them.

/// `bytes` as lowercase hex, two digits per byte.
pub(crate) fn lower_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|byte| format!("{byte:02x}")).collect()
}
