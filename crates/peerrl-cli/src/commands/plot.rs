//! `peerrl plot`: draw runs' training curves and what their agents learned; lineworld
//! policies side by side.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use peerrl::analyses::views::{plot_lineworld, plot_run};
use peerrl::run::checkpoint::load_agent;

#[derive(Args)]
pub struct PlotArgs {
    /// Run directories.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// With several lineworld runs: also draw their policies side by side (Fig. 12) into this PNG.
    #[arg(long)]
    compare: Option<PathBuf>,
}

pub fn run(args: PlotArgs) -> Result<()> {
    for run in &args.runs {
        let written = plot_run(run).with_context(|| format!("plotting {}", run.display()))?;
        for path in written {
            println!("{}", path.display());
        }
    }
    if let Some(out) = &args.compare {
        let agents = args
            .runs
            .iter()
            .map(|run| load_agent(run))
            .collect::<Result<Vec<_>, _>>()?;
        if agents
            .iter()
            .any(|a| a.sidecar.env.as_deref() != Some("lineworld"))
        {
            bail!("--compare draws lineworld policies; every run must be a lineworld run");
        }
        plot_lineworld(&agents, out)?;
        println!("{}", out.display());
    }
    Ok(())
}
