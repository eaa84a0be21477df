//! Should print "100000 rows, 100000 distinct states, K = 10 peers, 11 candidates per state", built in about 1 s on two cores.
//!
//! Builds the PIC peer index (Eq. 7) over synthetic 17-dimensional states, the observation size
//! of halfcheetah and walker2d, each with one random 6-dimensional action, and reports its size
//! and build time.
//!
//! `cargo run --release -p peerrl --example peer_index -- [rows] [obs_dim] [k] [data]`
//! (defaults 100000, 17, 10, trajectories). `data` is `trajectories` (random walks of 1000
//! steps, like the episodes of a D4RL dataset) or `uniform` (independent uniform states, the
//! worst case for a KD-tree: in 17 dimensions it prunes almost nothing).
//! `cargo run --release -p peerrl --example peer_index -- FILE.hdf5 [k]` builds it over a
//! dataset file instead (D4RL or Minari layout).

use peerrl::data::{Dataset, read_dataset};
use peerrl::experiments::bench::{SyntheticStates, synthetic_dataset};
use peerrl::peers::{PeerConfig, PeerIndex};
use std::path::Path;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let first = args.next();
    if let Some(path) = first
        .as_deref()
        .filter(|a| a.ends_with(".hdf5") || a.ends_with(".h5"))
    {
        let k: usize = args.next().map_or(Ok(10), |a| a.parse())?;
        let dataset = read_dataset(Path::new(path))?;
        return report(&dataset, k, path);
    }
    let mut args = first.into_iter().chain(args);
    let rows: usize = args.next().map_or(Ok(100_000), |a| a.parse())?;
    let obs_dim: usize = args.next().map_or(Ok(17), |a| a.parse())?;
    let k: usize = args.next().map_or(Ok(10), |a| a.parse())?;
    let data = args.next().unwrap_or_else(|| "trajectories".to_owned());
    let act_dim = 6;

    let layout = match data.as_str() {
        "uniform" => SyntheticStates::Uniform,
        "trajectories" => SyntheticStates::Trajectories,
        other => return Err(format!("data must be trajectories or uniform, not {other}").into()),
    };
    let dataset = synthetic_dataset(rows, obs_dim, act_dim, layout, 0)?;
    report(&dataset, k, &format!("{data} data"))
}

fn report(dataset: &Dataset, k: usize, data: &str) -> Result<(), Box<dyn std::error::Error>> {
    let (observations, actions) = (dataset.observations(), dataset.actions());
    let (obs_dim, act_dim) = (dataset.obs_dim(), dataset.act_dim());
    let config = PeerConfig {
        k,
        ..PeerConfig::default()
    };

    let start = Instant::now();
    let index = PeerIndex::build(observations, obs_dim, actions, act_dim, &config, &|_| {})?;
    let seconds = start.elapsed().as_secs_f64();
    println!(
        "{} rows, {} distinct states, K = {} peers, {} candidates per state (mean {:.2}); \
         {data}, built in {seconds:.2} s on {} threads",
        index.len(),
        index.num_distinct_states(),
        index.k(),
        index.max_candidates_per_state(),
        index.mean_candidates_per_state(),
        rayon::current_num_threads(),
    );
    Ok(())
}
