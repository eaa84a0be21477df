//! Prints a table of environment steps per second, peerrl's Rust environments beside Gymnasium's
//! (Rust typically 1.5–2x faster on the MuJoCo tasks); a few seconds at the default 20000 steps.
//!
//! `cargo run --release --features mujoco --example env_speed [STEPS]`. Each task is timed by
//! [`peerrl::experiments::bench::env_speed`] and then by `scripts/bench_envs.py` under the `.venv`
//! python (or `$PEERRL_PYTHON`), one after the other, on one thread each. Without the `mujoco`
//! feature only the toy environments are timed.

use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::Command;

use peerrl::envs::{ADROIT_ENVS, ANT_MAZE_ENVS, LOCOMOTION_ENVS, known_envs};
use peerrl::experiments::bench::env_speed;

const SEED: u64 = 0;

fn main() -> Result<(), Box<dyn Error>> {
    let steps: usize = match std::env::args().nth(1) {
        Some(arg) => arg.parse()?,
        None => 20_000,
    };
    println!("{steps} random-action steps per environment, one thread\n");
    println!("| environment | peerrl steps/s | gymnasium steps/s | ratio |");
    println!("|---|---:|---:|---:|");
    for name in known_envs() {
        let rust = env_speed(name, steps, SEED)?;
        // The D4RL evaluation variants (antmaze-*) and AntGoal have no Gymnasium twin.
        let twin = LOCOMOTION_ENVS.contains(&name)
            || ADROIT_ENVS.contains(&name)
            || (ANT_MAZE_ENVS.contains(&name) && name.starts_with("AntMaze_"));
        if !twin {
            println!("| {name} | {rust:.0} | | |");
            continue;
        }
        let gymnasium = gymnasium_speed(name, steps)?;
        println!(
            "| {name} | {rust:.0} | {gymnasium:.0} | {:.2} |",
            rust / gymnasium
        );
    }
    Ok(())
}

fn gymnasium_speed(name: &str, steps: usize) -> Result<f64, Box<dyn Error>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = std::env::var_os("PEERRL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join(".venv/bin/python"));
    let output = Command::new(&python)
        .arg(root.join("scripts/bench_envs.py"))
        .args([&steps.to_string(), &SEED.to_string(), name])
        // MuJoCo's Python bindings write their warnings to MUJOCO_LOG.TXT in the working directory.
        .current_dir(std::env::temp_dir())
        .output()
        .map_err(|e| format!("{}: {e} (run `bash scripts/setup.sh`)", python.display()))?;
    if !output.status.success() {
        return Err(String::from_utf8_lossy(&output.stderr).into_owned().into());
    }
    let line: serde_json::Value = serde_json::from_slice(&output.stdout)?;
    line["steps_per_second"]
        .as_f64()
        .ok_or_else(|| format!("bench_envs.py printed no steps_per_second: {line}").into())
}
