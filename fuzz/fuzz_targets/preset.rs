//! Any text, parsed as a preset and resolved into a training configuration, gives a
//! configuration or an error, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use peerrl::run::{Preset, TrainConfig};

fuzz_target!(|bytes: &[u8]| {
    if let Ok(text) = std::str::from_utf8(bytes)
        && let Ok(preset) = Preset::parse(text, "fuzz input")
    {
        let _ = TrainConfig::resolve(Some(&preset), &[]);
    }
});
