//! Prints a trained policy's actions on the first `ROWS` states of a dataset, one state per line
//! (`act_dim` numbers, each an f32 written so that it reads back exactly); instant.
//!
//! `cargo run --release -p peerrl --example act_on_dataset -- RUN DATASET [ROWS]`: `RUN` a run
//! directory (its newest checkpoint) or a `step_*.json` sidecar, `DATASET` a D4RL or Minari
//! file, `ROWS` 1000 by default. The policy acts as `peerrl eval` acts: each raw state is
//! standardised with the checkpoint's normaliser and given to the algorithm's evaluation policy.
//! These are the actions the files `peerrl export` writes must reproduce
//! (`python/tests/test_export.py` compares them where the Python module is not installed).

use std::error::Error;
use std::path::Path;

use peerrl::data::read_dataset;
use peerrl::run::checkpoint::load_agent;

fn main() -> Result<(), Box<dyn Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(run), Some(dataset)) = (args.next(), args.next()) else {
        return Err("usage: act_on_dataset RUN DATASET [ROWS]".into());
    };
    let rows: usize = args.next().map_or(Ok(1000), |a| a.parse())?;
    let agent = load_agent(Path::new(&run))?;
    let dataset = read_dataset(Path::new(&dataset))?;
    let (obs_dim, act_dim) = (agent.sidecar.obs_dim, agent.sidecar.act_dim);
    if dataset.obs_dim != obs_dim {
        return Err(format!(
            "the dataset's states have {} components, the policy takes {obs_dim}",
            dataset.obs_dim
        )
        .into());
    }
    let rows = rows.min(dataset.len());
    let mut states = dataset.observations[..rows * obs_dim].to_vec();
    agent.normalizer().normalize_in_place(&mut states);
    let mut actions = vec![0.0; rows * act_dim];
    agent.algorithm.policy().act(&states, rows, &mut actions);
    for row in actions.chunks_exact(act_dim) {
        let line: Vec<String> = row.iter().map(|a| format!("{a:?}")).collect();
        println!("{}", line.join(" "));
    }
    Ok(())
}
