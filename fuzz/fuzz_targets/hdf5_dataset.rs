//! Any bytes, read as an HDF5 dataset file by each loader (D4RL's transitions and simulator
//! states, Minari, and the format sniffing that picks between them), give a dataset or an
//! error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::PathBuf;

fn scratch_file() -> PathBuf {
    // The readers take a path; /dev/shm keeps the per-input write off the disk.
    let dir = ["/dev/shm", "/tmp"]
        .into_iter()
        .map(PathBuf::from)
        .find(|d| d.is_dir())
        .unwrap_or_else(std::env::temp_dir);
    dir.join(format!("peerrl-fuzz-{}-{}.hdf5", env!("CARGO_BIN_NAME"), std::process::id()))
}

fuzz_target!(|bytes: &[u8]| {
    let path = scratch_file();
    std::fs::write(&path, bytes).expect("the scratch file is writable");
    let _ = peerrl::data::read_d4rl(&path);
    let _ = peerrl::data::read_d4rl_states(&path);
    let _ = peerrl::data::read_minari(&path);
    let _ = peerrl::data::read_dataset(&path);
});
