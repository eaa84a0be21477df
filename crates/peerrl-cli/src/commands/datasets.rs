//! `peerrl datasets`: make a built-in dataset, collect one in an environment, list the
//! built-in ones, or describe one.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use peerrl::collect::{CollectConfig, DatasetKind, collect, write_builtin};
use peerrl::data::EpisodeEnds;
use peerrl::envs::BUILTIN_DATASETS;
use peerrl::run::datasets;

use super::common::warn_about_reading;

#[derive(Subcommand)]
pub enum DatasetsCommand {
    /// Write a built-in dataset to an HDF5 file in the D4RL layout.
    Make {
        /// lineworld-easy, lineworld-random, lineworld-medium, lineworld-hard or gridworld.
        name: String,
        /// Output file; one that exists already is refused unless --force.
        #[arg(long)]
        out: PathBuf,
        /// Seed of the behaviour policy (gridworld).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Replace the file --out names if it exists [default: refuse].
        #[arg(long)]
        force: bool,
    },
    /// Collect a D4RL-style dataset in an environment, or convert an online run's replay buffer.
    Collect(CollectArgs),
    /// List the built-in datasets.
    List,
    /// Print a dataset's size, dimensions, episodes, return statistics, content SHA-256 and
    /// metadata.
    Info {
        /// A D4RL HDF5 file, a Minari dataset (its main_data.hdf5 or its directory) or a
        /// built-in dataset name.
        dataset: String,
        /// Print JSON instead of text [default: off].
        #[arg(long)]
        json: bool,
        /// How the episodes of a D4RL file with neither `timeouts` nor `next_observations`
        /// end: `terminals-only`, or `time-limit=N` (an episode also ends at its N-th row);
        /// such a file is refused without it. A run takes it as `--set episode_ends=...`.
        #[arg(long)]
        episode_ends: Option<EpisodeEnds>,
    },
}

#[derive(Args)]
pub struct CollectArgs {
    /// The environment to collect in (an unknown name lists them all).
    #[arg(long)]
    env: String,
    /// random, medium, expert, medium-replay, medium-expert or full-replay; AntMaze: goal
    /// (antmaze-umaze-v2's one start and goal), play or diverse.
    #[arg(long)]
    kind: String,
    /// Output file; one that exists already is refused (before collecting) unless --force.
    #[arg(long)]
    out: PathBuf,
    /// Replace the file --out names if it exists [default: refuse].
    #[arg(long)]
    force: bool,
    /// Transitions to collect (random, medium, expert, goal, play, diverse) [default: 1000000].
    #[arg(long)]
    transitions: Option<usize>,
    /// The checkpoint whose policy acts (medium, expert; the AntGoal controller for goal, play,
    /// diverse): a sidecar or run directory.
    #[arg(long)]
    policy: Option<PathBuf>,
    /// The replay file an online run saved (medium-replay, full-replay).
    #[arg(long)]
    replay: Option<PathBuf>,
    /// The medium file, then the expert file (medium-expert; give it twice).
    #[arg(long)]
    from: Vec<PathBuf>,
    /// Seed of the random policy, the resets and the action noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The algorithm whose freshly initialised policy acts (random) [default: sac].
    #[arg(long)]
    algo: Option<String>,
}

pub fn run(command: DatasetsCommand) -> Result<()> {
    match command {
        DatasetsCommand::Make {
            name,
            out,
            seed,
            force,
        } => {
            let dataset = write_builtin(&name, seed, &out, force)
                .with_context(|| format!("making {name} into {}", out.display()))?;
            println!(
                "wrote {} transitions (obs {}, act {}) to {}",
                dataset.len(),
                dataset.obs_dim(),
                dataset.act_dim(),
                out.display()
            );
        }
        DatasetsCommand::Collect(args) => collect_dataset(args)?,
        DatasetsCommand::List => {
            for name in BUILTIN_DATASETS {
                println!("{name}");
            }
        }
        DatasetsCommand::Info {
            dataset,
            json,
            episode_ends,
        } => {
            let (info, warnings) = datasets::info(&dataset, episode_ends)
                .with_context(|| format!("loading {dataset}"))?;
            warn_about_reading(&dataset, &warnings);
            if json {
                println!("{}", serde_json::to_string_pretty(&info)?);
            } else {
                print!("{info}");
            }
        }
    }
    Ok(())
}

fn collect_dataset(args: CollectArgs) -> Result<()> {
    let kind: DatasetKind = args.kind.parse()?;
    let mut config = CollectConfig::new(args.env, kind);
    config.transitions = args.transitions;
    config.policy = args.policy;
    config.replay = args.replay;
    config.from = args.from;
    config.seed = args.seed;
    config.replace = args.force;
    if let Some(algo) = &args.algo {
        config.algo = algo.parse()?;
    }
    let summary = collect(&config, &args.out)
        .with_context(|| format!("collecting {kind} into {}", args.out.display()))?;
    println!(
        "wrote {} transitions ({} episodes, mean return {:.2}) of {} {} to {}",
        summary.transitions,
        summary.episodes,
        summary.mean_return,
        summary.env,
        summary.kind,
        summary.out.display()
    );
    Ok(())
}
