//! Build script: with the `mujoco` feature, records where the MuJoCo library lies so that
//! `target/release/peerrl` runs without `LD_LIBRARY_PATH`.
//!
//! A link argument from the library crate's build script reaches only that crate's own
//! binaries and tests, so the CLI binary needs its own. The directory comes from
//! `.cargo/config.toml` (a link made by `scripts/setup.sh`).

fn main() {
    println!("cargo::rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    if let Ok(link_dir) = std::env::var("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo::rustc-link-arg=-Wl,-rpath,{link_dir}");
    }
}
