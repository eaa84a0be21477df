//! `peerrl report`: tabulate finished runs' evaluations, or a sweep's Table-1 layout, timing
//! and training-curve plots.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;

use peerrl::experiments::report;
use peerrl::experiments::sweep::{MANIFEST_FILE, SweepManifest};

#[derive(Args)]
pub struct ReportArgs {
    /// Run directories (each with a summary.json), or one sweep directory.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Tabulate the evaluations logged at this step instead (eval.csv), finished or not.
    #[arg(long, value_name = "STEP")]
    at_step: Option<u64>,
    /// For a sweep: also the training time of each cell (the paper's Fig. 11).
    #[arg(long)]
    timing: bool,
}

pub fn run(args: ReportArgs) -> Result<()> {
    if let [dir] = args.runs.as_slice()
        && dir.join(MANIFEST_FILE).exists()
    {
        if args.at_step.is_some() {
            bail!("--at-step tabulates run directories, not a sweep directory");
        }
        return report_sweep(dir, args.timing);
    }
    if args.timing {
        bail!("--timing reads a sweep directory (one with a manifest.json)");
    }
    let summary = match args.at_step {
        Some(step) => report::summarize_at_step(&args.runs, step)?,
        None => report::summarize(&args.runs)?,
    };
    print!("{}", report::to_markdown(&summary.rows));
    let why = match args.at_step {
        Some(step) => format!("no evaluation at step {step}"),
        None => "no summary.json".to_string(),
    };
    for dir in &summary.unfinished {
        eprintln!("not counted ({why}): {}", dir.display());
    }
    Ok(())
}

fn report_sweep(dir: &Path, timing: bool) -> Result<()> {
    let manifest = SweepManifest::read(dir)?;
    let summary = report::summarize_sweep(&manifest)?;
    print!("{}", report::sweep_to_markdown(&summary));
    if timing {
        println!();
        print!("{}", report::timing_to_markdown(&summary));
    }
    for path in report::plot_sweep_curves(&manifest, &summary)? {
        eprintln!("curves: {}", path.display());
    }
    for dir in &summary.unfinished {
        eprintln!("not counted (no summary.json): {}", dir.display());
    }
    Ok(())
}
