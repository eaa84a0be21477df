//! `peerrl inspect`: a lineworld run's min-over-critics Q of both moves and its policy's
//! action, cell by cell.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use peerrl::analyses::views::lineworld_table;
use peerrl::run::checkpoint::load_agent;

#[derive(Args)]
pub struct InspectArgs {
    /// A run directory or checkpoint sidecar.
    run: PathBuf,
}

pub fn run(args: InspectArgs) -> Result<()> {
    let agent = load_agent(&args.run)?;
    if agent.sidecar.env.as_deref() != Some("lineworld") {
        bail!(
            "inspect reads lineworld runs; {} is not one",
            args.run.display()
        );
    }
    println!("{} at step {}", agent.label(), agent.sidecar.step);
    println!("cell  Q(s,-1)   Q(s,+1)   pi(s)");
    for c in lineworld_table(&agent) {
        println!(
            "{:4} {:9.3} {:9.3} {:7.3}",
            c.cell, c.q_left, c.q_right, c.action
        );
    }
    Ok(())
}
