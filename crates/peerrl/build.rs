//! Build script: with the `mujoco` feature, lets binaries and tests find the MuJoCo library at run
//! time and bakes in where Gymnasium's and Gymnasium-Robotics' model files are.
//!
//! Both directories come from `.cargo/config.toml` (links made by `scripts/setup.sh`); either can
//! be overridden by setting the variable in the environment. Without the feature this does
//! nothing, so a build without MuJoCo needs neither.

use std::env;
use std::path::Path;

const LINK_DIR_VAR: &str = "MUJOCO_DYNAMIC_LINK_DIR";
const ASSETS_VAR: &str = "PEERRL_GYMNASIUM_ASSETS";
const ROBOTICS_ASSETS_VAR: &str = "PEERRL_GYMNASIUM_ROBOTICS_ASSETS";

fn main() {
    println!("cargo::rerun-if-env-changed={LINK_DIR_VAR}");
    println!("cargo::rerun-if-env-changed={ASSETS_VAR}");
    println!("cargo::rerun-if-env-changed={ROBOTICS_ASSETS_VAR}");
    if env::var_os("CARGO_FEATURE_MUJOCO").is_none() {
        return;
    }
    let link_dir = required_dir(LINK_DIR_VAR, "libmujoco.so");
    // The library's own tests and examples; peerrl-cli's build script does the same for the CLI.
    println!("cargo::rustc-link-arg=-Wl,-rpath,{link_dir}");
    let assets = required_dir(ASSETS_VAR, "hopper.xml");
    println!("cargo::rustc-env=PEERRL_GYMNASIUM_ASSETS_AT_BUILD={assets}");
    let robotics_assets = required_dir(ROBOTICS_ASSETS_VAR, "adroit_hand/adroit_pen.xml");
    println!("cargo::rustc-env=PEERRL_GYMNASIUM_ROBOTICS_ASSETS_AT_BUILD={robotics_assets}");
}

/// The absolute directory in `var`, which must hold `expected_file`.
fn required_dir(var: &str, expected_file: &str) -> String {
    let setup_hint = "run `bash scripts/setup.sh` first, or build without `--features mujoco`";
    let Ok(dir) = env::var(var) else {
        panic!("the `mujoco` feature needs {var} (set by .cargo/config.toml); {setup_hint}");
    };
    println!("cargo::rerun-if-changed={dir}/{expected_file}");
    if !Path::new(&dir).is_absolute() || !Path::new(&dir).join(expected_file).is_file() {
        panic!("{var}={dir} is not an absolute directory holding {expected_file}; {setup_hint}");
    }
    dir
}
