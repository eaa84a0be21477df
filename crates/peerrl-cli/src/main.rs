//! The `peerrl` command-line tool.
fn main() {}
