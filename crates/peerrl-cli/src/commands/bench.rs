//! `peerrl bench`: time update steps of each algorithm on a synthetic dataset, and
//! environment steps.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use peerrl::algos::AlgoName;
use peerrl::experiments::bench::{BenchConfig, SyntheticStates, bench};
use peerrl::run::TrainConfig;
use peerrl::run::train::TrainOptions;

use crate::progress;

#[derive(Args)]
pub struct BenchArgs {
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
    /// Algorithms to time (repeatable) [default: all].
    #[arg(long = "algo")]
    algos: Vec<String>,
    /// Override any training setting (batch size, hidden sizes, K), as for `train`.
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
    let algos = if args.algos.is_empty() {
        AlgoName::ALL.to_vec()
    } else {
        args.algos
            .iter()
            .map(|a| a.parse())
            .collect::<Result<Vec<AlgoName>, _>>()?
    };
    if args.steps == 0 {
        bail!("--steps must be at least 1");
    }
    let states = match args.states.as_str() {
        "trajectories" => SyntheticStates::Trajectories,
        "uniform" => SyntheticStates::Uniform,
        other => bail!("--states must be trajectories or uniform, not `{other}`"),
    };
    let config = BenchConfig {
        transitions: args.transitions,
        states,
        steps: args.steps,
        warmup: args.warmup,
        algos,
        train: TrainConfig::resolve(None, &args.overrides)?,
        envs: args.envs,
        env_steps: args.env_steps,
        profile: args.profile,
        ..BenchConfig::default()
    };
    let report = bench(
        &config,
        &TrainOptions {
            progress: progress::shown("bench", false),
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
