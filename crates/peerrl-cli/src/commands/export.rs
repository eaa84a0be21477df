//! `peerrl export`: a run's policy as an ONNX model or a safetensors file for PyTorch.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use peerrl::export::{ExportFormat, export};

#[derive(Args)]
pub struct ExportArgs {
    /// A run directory (its newest checkpoint) or a checkpoint sidecar (step_*.json).
    run: PathBuf,
    /// `onnx` (an ONNX model, input `obs`, output `action`) or `torch` (a safetensors file of
    /// an `nn.Sequential` under `net.`; docs/export.md shows it).
    #[arg(long)]
    format: ExportFormat,
    /// The file to write (its folder is made if needed).
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: ExportArgs) -> Result<()> {
    let exported = export(&args.run, args.format, &args.out)?;
    println!(
        "{} at step {} ({}): {}",
        exported.algorithm,
        exported.step,
        exported.checkpoint.display(),
        exported.description
    );
    println!("wrote {} ({})", exported.path.display(), args.format);
    Ok(())
}
