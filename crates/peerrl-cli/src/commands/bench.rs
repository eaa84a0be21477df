//! `peerrl bench`: time update steps of each algorithm on a synthetic dataset or a real one, or
//! of a run from one of its checkpoints, and environment steps.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use peerrl::algos::AlgoName;
use peerrl::experiments::bench::{BenchConfig, SyntheticStates, bench};
use peerrl::run::train::TrainOptions;
use peerrl::run::{Preset, TrainConfig};

use crate::progress;

#[derive(Args)]
pub struct BenchArgs {
    /// Time the algorithms on this dataset (a file or a built-in name), its states and rewards
    /// as training sees them, instead of on a synthetic one.
    #[arg(long, conflicts_with_all = ["transitions", "states"])]
    dataset: Option<String>,
    /// Transitions in the synthetic dataset.
    #[arg(long, default_value_t = 1_000_000)]
    transitions: usize,
    /// Timed update steps per algorithm.
    #[arg(long, default_value_t = 500)]
    steps: u64,
    /// Untimed warm-up steps per algorithm.
    #[arg(long, default_value_t = 50)]
    warmup: u64,
    /// Lay the synthetic states out as random-walk episodes (`trajectories`, like a D4RL
    /// dataset) or as independent uniform points (`uniform`, a KD-tree's worst case).
    #[arg(long, default_value = "trajectories")]
    states: String,
    /// Algorithms to time on the synthetic dataset (repeatable) [default: all, or none with
    /// --run].
    #[arg(long = "algo")]
    algos: Vec<String>,
    /// Also time this run (repeatable): its algorithm and settings on its own dataset, from
    /// its newest checkpoint (a run directory) or the one given (a checkpoint's `.json`), as
    /// the run would take its next steps.
    #[arg(long = "run", value_name = "RUN")]
    runs: Vec<PathBuf>,
    /// With --run or --dataset: read the peer lists from this cache (and keep them there), as
    /// `train --peer-cache` does.
    #[arg(long, value_name = "DIR")]
    peer_cache: Option<PathBuf>,
    /// A TOML preset (see presets/) whose settings the algorithms are timed with, under the
    /// --set overrides; without --algo, its algorithm is timed. A --run keeps its own.
    #[arg(long)]
    preset: Option<PathBuf>,
    /// Override any training setting of the timed algorithms (batch size, hidden sizes, K),
    /// as for `train`; a --run keeps its own.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also time this environment's steps (repeatable), e.g. --env Hopper-v5.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// Steps timed per environment.
    #[arg(long, default_value_t = 20_000)]
    env_steps: usize,
    /// Also split each algorithm's step into its phases (target, critics, actor, a*
    /// selection, Adam, sampling, ...): time, share and GFLOP/s of each.
    #[arg(long)]
    profile: bool,
}

pub fn run(args: BenchArgs) -> Result<()> {
    let preset = args.preset.as_deref().map(Preset::read).transpose()?;
    let train = TrainConfig::resolve(preset.as_ref(), &args.overrides)?;
    let algos = if args.algos.is_empty() && preset.is_some() {
        vec![train.algo]
    } else if args.algos.is_empty() && args.runs.is_empty() {
        AlgoName::ALL.to_vec()
    } else {
        args.algos
            .iter()
            .map(|a| a.parse())
            .collect::<Result<Vec<AlgoName>, _>>()?
    };
    if args.peer_cache.is_some() && args.runs.is_empty() && args.dataset.is_none() {
        bail!(
            "--peer-cache needs --run or --dataset: the synthetic dataset is made anew each time"
        );
    }
    if args.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let states = match args.states.as_str() {
        "trajectories" => SyntheticStates::Trajectories,
        "uniform" => SyntheticStates::Uniform,
        other => bail!("--states must be trajectories or uniform, not `{other}`"),
    };
    let config = BenchConfig {
        dataset: args.dataset,
        transitions: args.transitions,
        states,
        steps: args.steps,
        warmup: args.warmup,
        algos,
        runs: args.runs,
        train,
        envs: args.envs,
        env_steps: args.env_steps,
        profile: args.profile,
        ..BenchConfig::default()
    };
    let report = bench(
        &config,
        &TrainOptions {
            progress: progress::shown("bench", false),
            peer_cache: args.peer_cache,
            ..TrainOptions::default()
        },
    )?;
    print!("{}", report.to_markdown());
    if let Some(path) = args.json {
        let json = serde_json::to_string_pretty(&report)?;
        std::fs::write(&path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
