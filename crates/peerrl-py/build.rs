//! Build script: with the `mujoco` feature, lets the installed module find the MuJoCo library.
//!
//! The module is installed into a Python environment's `site-packages/peerrl/`, beside the
//! `mujoco` wheel's `site-packages/mujoco/`, which holds the library under its soname; the
//! loader looks there, relative to the module itself. A link argument from the library crate's
//! build script reaches only that crate's own binaries, so the module needs its own.

fn main() {
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_some() {
        println!("cargo::rustc-link-arg-cdylib=-Wl,-rpath,$ORIGIN/../mujoco");
    }
}
