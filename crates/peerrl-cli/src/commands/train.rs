//! `peerrl train`: train an agent offline, resume or extend a run, or fill a peer cache.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use peerrl::algos::AlgoName;
use peerrl::experiments::sweep::{self, SweepManifest, SweepRun};
use peerrl::peers::PeerMetric;
use peerrl::run::control::ProgressSink;
use peerrl::run::datasets;
use peerrl::run::train::{
    TrainOptions, TrainSummary, fill_peer_cache, find_resume_point, resume, train_on,
};
use peerrl::run::{Preset, TrainConfig};

use super::common::{FlagSettings, Resumable, describe, warn_about_reading, warn_unread};
use super::sweep::{report_event, report_outcome};
use crate::progress;
use crate::signals::Signals;

/// The preset `peerrl train` runs when given no dataset and no preset: PIC-TD3 on lineworld-hard.
const EMBEDDED_DEFAULT: &str = include_str!("../../../../presets/lineworld-hard.toml");

#[derive(Args)]
pub struct TrainArgs {
    /// Algorithm: td3-bc, pic-td3, sac-n, edac, epic, pic-sac, iql, pic-iql, cql, prdc, bc, bear
    /// (or the online agents td3, sac) [default: the preset's, else pic-td3].
    #[arg(long)]
    algo: Option<String>,
    /// A D4RL-layout HDF5 file or a built-in dataset name [default: the preset's, else lineworld-hard].
    #[arg(long)]
    dataset: Option<String>,
    /// Gradient steps [default: the preset's]. With --resume, the run's new total: a finished
    /// run continues to this many steps, with the weights of a run trained that long from the
    /// start (refused for IQL's cosine learning-rate schedule when it anneals over the total,
    /// i.e. without iql.actor_lr_schedule_steps).
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of every random draw [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Train the configuration once for each of these seeds (comma-separated), side by side in
    /// this process, as many at once as there are cores; each run goes into OUT/s<SEED> with
    /// --out, else into its default directory, and gets exactly the weights and logs it gets
    /// alone. Running the same command again skips finished seeds and resumes stopped ones.
    #[arg(long, value_delimiter = ',', num_args = 1.., conflicts_with_all = ["seed", "search_peers_only"])]
    seeds: Vec<u64>,
    /// A TOML preset (see presets/); without one and without --dataset, the embedded
    /// lineworld-hard preset.
    #[arg(long)]
    preset: Option<PathBuf>,
    /// The state space of the peer search: raw, norm, pca or embed (sets pic.metric)
    /// [default: the preset's, else raw].
    #[arg(long)]
    peer_metric: Option<String>,
    /// Override any setting, e.g. --set pic.delta=2 (repeatable; applied last).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Run directory for logs, checkpoints and summary [default: runs/<algo>-<dataset>-s<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Write a checkpoint every this many steps [default: the preset's, else 50000].
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Keep only the newest this many checkpoints, 0 for all [default: the preset's, else 5].
    #[arg(long)]
    keep_checkpoints: Option<usize>,
    /// Continue the run in this directory from its newest valid checkpoint, with its own
    /// config.toml, to its configured steps (bit-identical to an uninterrupted run), or with
    /// --steps N to N steps: a finished run is extended, its logs kept and continued.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "algo", "dataset", "seed", "seeds", "preset", "overrides", "out",
        "checkpoint_every", "keep_checkpoints", "peer_metric",
    ])]
    resume: Option<PathBuf>,
    /// No progress on stderr (a bar in a terminal, else a line per evaluation and minute).
    #[arg(long)]
    quiet: bool,
    /// Keep PIC's peer lists in this directory and reuse them: later runs over the same
    /// dataset (any seed, any K up to the one kept) skip the peer search.
    #[arg(long, value_name = "DIR")]
    peer_cache: Option<PathBuf>,
    /// Search this run's peer lists into --peer-cache, on every core, and train nothing; runs
    /// started afterwards with the same cache read them.
    #[arg(long, requires = "peer_cache", conflicts_with_all = ["resume", "out"])]
    search_peers_only: bool,
}

pub fn run(args: TrainArgs) -> Result<()> {
    if let Some(run_dir) = &args.resume {
        return resume_run(&args, run_dir);
    }
    let preset = match &args.preset {
        Some(path) => Some(Preset::read(path)?),
        None if args.dataset.is_none() => {
            Some(Preset::parse(EMBEDDED_DEFAULT, "embedded default")?)
        }
        None => None,
    };
    let mut settings = FlagSettings::default();
    settings.parsed::<AlgoName>("algo", args.algo.as_deref())?;
    settings.text("dataset", args.dataset.as_deref());
    settings.number("steps", args.steps);
    settings.number("seed", args.seed);
    settings.number("checkpoint_every", args.checkpoint_every);
    settings.number("keep_checkpoints", args.keep_checkpoints);
    settings.parsed::<PeerMetric>("pic.metric", args.peer_metric.as_deref())?;
    let overrides = settings.then(&args.overrides);
    let config = TrainConfig::resolve(preset.as_ref(), &overrides)?;
    let given_preset = preset.as_ref().filter(|_| args.preset.is_some());
    warn_unread(
        config.algo,
        &config.unread_settings(given_preset, &overrides),
    );
    if args.search_peers_only {
        return search_peers(&args, &config);
    }
    if !args.seeds.is_empty() {
        return train_seeds(&args, &config);
    }
    let out = args.out.clone().unwrap_or_else(|| config.default_run_dir());
    eprintln!(
        "training {} on {} for {} steps (seed {}) into {}",
        config.algo,
        config.dataset,
        config.steps,
        config.seed,
        out.display()
    );
    let loaded = datasets::load_with(&config.dataset, config.seed, config.episode_ends)
        .with_context(|| format!("training into {}", out.display()))?;
    warn_about_reading(&config.dataset, &loaded.warnings);
    let run = Resumable::install("train", args.peer_cache.as_deref(), args.quiet)?;
    let summary = run
        .unless_stopped(
            train_on(&config, loaded, &out, &run.options(config.algo.as_str())),
            &out,
        )
        .with_context(|| format!("training into {}", out.display()))?;
    print_summary(&summary);
    Ok(())
}

/// Trains `config` at each of `--seeds`, side by side: a sweep of one configuration, its runs
/// kept where `--out` or their defaults say, without a manifest.
fn train_seeds(args: &TrainArgs, config: &TrainConfig) -> Result<()> {
    let out = args.out.clone().unwrap_or_else(|| PathBuf::from("runs"));
    let manifest = SweepManifest::of_seeds(config, &args.seeds, &out, |seeded| match &args.out {
        Some(out) => out.join(format!("s{}", seeded.seed)),
        None => seeded.default_run_dir(),
    })?;
    sweep::refuse_changed_runs(&manifest)?;
    let total = manifest.runs.len();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let parallel = total.min(cores);
    eprintln!(
        "training {} on {} for {} steps, seeds {}, {parallel} at a time",
        config.algo,
        config.dataset,
        config.steps,
        args.seeds
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    let describe_run = |run: &SweepRun| format!("[s{}]", run.seed);
    let signals = Signals::install()?;
    let options_for = |run: &SweepRun| TrainOptions {
        progress: if args.quiet {
            ProgressSink::default()
        } else {
            progress::lines(&describe_run(run))
        },
        stop: signals.stop(),
        peer_cache: args.peer_cache.clone(),
    };
    let outcome = sweep::run_sweep_with(
        &manifest,
        parallel,
        cores / parallel,
        &options_for,
        &|event| report_event(event, &describe_run),
    );
    let resume: Vec<String> = std::env::args().skip(1).collect();
    report_outcome(&manifest.name, total, &outcome, &signals, &resume)
}

/// Continues the run in `run_dir` from its newest valid checkpoint, extended to `--steps`.
fn resume_run(args: &TrainArgs, run_dir: &Path) -> Result<()> {
    let mut point =
        find_resume_point(run_dir).with_context(|| format!("resuming {}", run_dir.display()))?;
    for skipped in &point.skipped {
        eprintln!("warning: skipping an unreadable checkpoint: {skipped}");
    }
    if let Some(steps) = args.steps.filter(|&s| s != point.config.steps) {
        let configured = point.config.steps;
        point
            .extend_to(steps)
            .with_context(|| format!("extending {}", run_dir.display()))?;
        eprintln!(
            "extending {} from {configured} to {steps} steps",
            run_dir.display()
        );
    }
    eprintln!(
        "resuming {} on {} at step {} of {} (seed {}) in {}",
        point.config.algo,
        point.config.dataset,
        point.checkpoint.sidecar.step,
        point.config.steps,
        point.config.seed,
        run_dir.display()
    );
    let run = Resumable::install("train", args.peer_cache.as_deref(), args.quiet)?;
    let options = run.options(point.config.algo.as_str());
    let summary = run
        .unless_stopped(resume(point, &options), run_dir)
        .with_context(|| format!("resuming {}", run_dir.display()))?;
    print_summary(&summary);
    Ok(())
}

/// Searches the peer lists of the run `config` describes into `--peer-cache`, training nothing.
fn search_peers(args: &TrainArgs, config: &TrainConfig) -> Result<()> {
    let cache = args.peer_cache.as_deref().unwrap_or(Path::new(""));
    eprintln!(
        "searching the K = {} peer lists of {} into {}",
        config.pic.k,
        config.dataset,
        cache.display()
    );
    let options = TrainOptions {
        progress: progress::shown(config.algo.as_str(), args.quiet),
        peer_cache: args.peer_cache.clone(),
        ..TrainOptions::default()
    };
    let search = fill_peer_cache(config, &options)
        .with_context(|| format!("filling the peer cache {}", cache.display()))?;
    println!(
        "{} distinct states, K = {}: {} in {:.1} s",
        search.distinct_states,
        search.k,
        if search.searched {
            "searched"
        } else {
            "already in the cache"
        },
        search.seconds
    );
    Ok(())
}

fn print_summary(summary: &TrainSummary) {
    println!(
        "{} on {}: {} steps in {:.1} s ({:.0} steps/s)",
        summary.algo, summary.dataset, summary.steps, summary.seconds, summary.steps_per_second
    );
    if let (Some(seconds), Some(candidates)) = (summary.peer_index_seconds, summary.mean_candidates)
    {
        println!("peer index: {seconds:.2} s, mean |A'| {candidates:.2}");
    }
    match &summary.final_eval {
        Some(eval) => println!(
            "final evaluation over {} episodes: {}",
            eval.returns.len(),
            describe(eval)
        ),
        None => println!("no evaluation: the dataset names no environment (pass --set env=NAME)"),
    }
    println!("checkpoint: {}", summary.checkpoint.display());
}
