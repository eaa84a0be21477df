//! Should print "pic-td3 on lineworld-hard: success rate 1.00" after about ten seconds of training.
//!
//! Trains PIC-TD3 on the built-in lineworld-hard dataset (Appendix E.2) through the library, the
//! way `peerrl train --preset presets/lineworld-hard.toml --steps 20000` does, and evaluates the
//! last policy. The run directory goes to a temporary folder.
//!
//! `cargo run --release -p peerrl --example train_lineworld`

use peerrl::run::control::{Progress, ProgressSink};
use peerrl::run::train::{TrainOptions, train};
use peerrl::run::{Preset, TrainConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let preset = Preset::parse(
        include_str!("../../../presets/lineworld-hard.toml"),
        "presets/lineworld-hard.toml",
    )?;
    let config = TrainConfig::resolve(Some(&preset), &["steps=20000".to_string()])?;
    let out = std::env::temp_dir().join("peerrl-example-lineworld");
    let progress = ProgressSink::new(|progress| {
        if let Progress::Evaluation { step, result, .. } = progress {
            eprintln!("step {step}: return {:.2}", result.mean_return);
        }
    });
    let options = TrainOptions {
        progress,
        ..TrainOptions::default()
    };
    let summary = train(&config, &out, &options)?;
    let success = summary.final_eval.map_or(0.0, |e| e.success_rate);
    println!(
        "{} on {}: success rate {success:.2}",
        summary.algo, summary.dataset
    );
    Ok(())
}
