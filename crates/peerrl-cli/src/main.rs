//! The `peerrl` command-line tool: train (offline or online), evaluate, make and collect
//! datasets, benchmark and plot.
//!
//! Each subcommand parses its flags and calls one function of `peerrl::run`; the numbers it
//! prints come from there.

#[macro_use]
mod output;
mod progress;
mod signals;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};

use peerrl::algos::AlgoName;
use peerrl::data::{EpisodeEnds, ReadWarning};
use peerrl::envs::BUILTIN_DATASETS;
use peerrl::peers::PeerMetric;
use peerrl::run::bench::{BenchConfig, SyntheticStates, bench};
use peerrl::run::collect::{CollectConfig, DatasetKind, collect};
use peerrl::run::config::UnreadSetting;
use peerrl::run::coupling::{self, CouplingConfig};
use peerrl::run::evaluate::EvalResult;
use peerrl::run::finetune::{self, FinetuneConfig};
use peerrl::run::in_distribution::{self, ActionSet, InDistributionConfig};
use peerrl::run::online::{resume_online, train_online};
use peerrl::run::stop::StopSignal;
use peerrl::run::sweep::{self, SlurmOptions, SweepEvent, SweepManifest, SweepPlan};
use peerrl::run::train::{
    TrainOptions, TrainSummary, fill_peer_cache, find_resume_point, resume, train_on,
};
use peerrl::run::{OnlineConfig, Preset, TrainConfig, analysis, datasets, report};

use signals::{Signals, StoppedBySignal};

/// The preset `peerrl train` runs when given no dataset and no preset: PIC-TD3 on lineworld-hard.
const EMBEDDED_DEFAULT: &str = include_str!("../../../presets/lineworld-hard.toml");

/// Offline reinforcement learning with the Peer-Influenced Constraint (PIC, EPIC) and baselines.
#[derive(Parser)]
#[command(name = "peerrl", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent offline; with no flags, PIC-TD3 on lineworld-hard (about a minute).
    Train(TrainArgs),
    /// Train an agent online in an environment, with a replay buffer.
    Online(OnlineArgs),
    /// Evaluate a checkpoint (a step_*.json sidecar or a run directory) in its environment.
    Eval(EvalArgs),
    /// Make, list or inspect datasets.
    Datasets {
        #[command(subcommand)]
        command: DatasetsCommand,
    },
    /// Time update steps of each algorithm on a synthetic HalfCheetah-sized dataset.
    Bench(BenchArgs),
    /// Draw a run's training curves and what its agent learned into RUN_DIR/plots/.
    Plot(PlotArgs),
    /// Print, for a lineworld run, min-over-critics Q of both moves and π(s) in every cell.
    Inspect {
        /// A run directory or checkpoint sidecar.
        run: PathBuf,
    },
    /// Tabulate the final evaluations of finished runs, mean over seeds per dataset and algorithm;
    /// given a sweep directory, its Table-1 layout with IQM and its training-curve plots.
    Report {
        /// Run directories (each with a summary.json), or one sweep directory.
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Tabulate the evaluations logged at this step instead (eval.csv), finished or not.
        #[arg(long, value_name = "STEP")]
        at_step: Option<u64>,
        /// For a sweep: also the training time of each cell (the paper's Fig. 11).
        #[arg(long)]
        timing: bool,
    },
    /// Run a sweep plan (algorithms × datasets × seeds × settings), resumable, here or as a
    /// Slurm job array.
    Sweep(SweepArgs),
    /// Fine-tune an offline-trained agent online, its dataset in the replay buffer (CORL's
    /// offline-to-online protocol; the paper's Table 10).
    Finetune(FinetuneArgs),
    /// The paper's analyses of trained agents.
    Analyze {
        #[command(subcommand)]
        command: AnalyzeCommand,
    },
}

#[derive(Args)]
struct FinetuneArgs {
    /// The offline agent: a checkpoint sidecar or a run directory (its newest checkpoint).
    #[arg(required_unless_present = "resume")]
    checkpoint: Option<PathBuf>,
    /// The environment [default: the one the agent was trained for].
    #[arg(long)]
    env: Option<String>,
    /// Online environment steps, one update each.
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Evaluate every this many steps (and before the first and after the last).
    #[arg(long, default_value_t = 5_000)]
    eval_every: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 10, value_parser = at_least_one)]
    eval_episodes: usize,
    /// Write a checkpoint every this many steps (and after the last).
    #[arg(long, default_value_t = 50_000)]
    checkpoint_every: u64,
    /// Keep a resume point at the first episode start after every this many steps, 0 for none.
    #[arg(long, default_value_t = 50_000)]
    resume_every: u64,
    /// Mini-batch size [default: the offline run's].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Seed of the online phase [default: the offline run's].
    #[arg(long)]
    seed: Option<u64>,
    /// Run directory [default: runs/finetune-<algo>-<env>-s<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the fine-tuning run in this directory from its newest resume point, with its
    /// own finetune.toml, to its configured steps (bit-identical to an uninterrupted run).
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "checkpoint", "env", "steps", "eval_every", "eval_episodes", "checkpoint_every",
        "resume_every", "batch_size", "seed", "out",
    ])]
    resume: Option<PathBuf>,
    /// No progress on stderr (a bar in a terminal, else a line per evaluation and minute).
    #[arg(long)]
    quiet: bool,
    /// Keep PIC's peer lists in this directory and reuse them: later runs over the same
    /// dataset (any seed, any K up to the one kept) skip the peer search.
    #[arg(long, value_name = "DIR")]
    peer_cache: Option<PathBuf>,
}

#[derive(Subcommand)]
enum AnalyzeCommand {
    /// The share of a policy's actions within τ_a of the nearest dataset action, for every
    /// checkpoint of each run (Appendix F.1, Fig. 9).
    InDistribution(InDistributionArgs),
    /// Q_min, Q_std and Q_clip of trained ensembles over sampled state-action pairs, as CSV and
    /// N × δ heatmaps (§3.3, Fig. 3 c–d, Appendix F.1, Fig. 7–8).
    Coupling(CouplingArgs),
}

#[derive(Args)]
struct CouplingArgs {
    /// Run directories or sweep directories (every run of each).
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// A training step to analyse (repeatable; each run needs its checkpoint) [default: each
    /// run's newest].
    #[arg(long = "step", conflicts_with = "every_checkpoint")]
    steps: Vec<u64>,
    /// Analyse every checkpoint of each run (the metrics over training, Fig. 8).
    #[arg(long)]
    every_checkpoint: bool,
    /// State-action pairs per run.
    #[arg(long, default_value_t = 10_000)]
    pairs: usize,
    /// The pairs' actions: policy (π(s)), dataset, or uniform.
    #[arg(long, default_value = "policy")]
    actions: String,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where coupling.csv and the heatmaps go.
    #[arg(long, default_value = "runs/analysis")]
    out: PathBuf,
}

#[derive(Args)]
struct InDistributionArgs {
    /// Run directories (every checkpoint of each) or checkpoint sidecars.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// The dataset τ_a and the nearest actions come from [default: the first run's].
    #[arg(long)]
    dataset: Option<String>,
    /// The environment to roll out in [default: each checkpoint's].
    #[arg(long)]
    env: Option<String>,
    /// Policy states sampled per checkpoint.
    #[arg(long, default_value_t = 10_000)]
    states: usize,
    /// Nearest dataset states whose actions set τ_a.
    #[arg(long, default_value_t = 5)]
    neighbours: usize,
    /// Percentile of the per-state minimum action gaps that is τ_a.
    #[arg(long, default_value_t = 90.0)]
    percentile: f64,
    /// Seed of the rollouts and the sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The dataset actions a policy action is measured against: `all` (the paper's rule) or
    /// `neighbour-states` (those at the --neighbours dataset states nearest the visited state).
    #[arg(long, default_value = "all")]
    against: ActionSet,
    /// Where in_distribution.csv and in_distribution.png go.
    #[arg(long, default_value = "runs/analysis")]
    out: PathBuf,
}

#[derive(Args)]
struct SweepArgs {
    /// A plan (TOML, see presets/studies/), or a sweep's manifest.json or directory.
    plan: PathBuf,
    /// The sweep directory [default: the plan's `out`, else runs/sweeps/<name>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at once [default: the plan's `parallel`, else the number of cores].
    #[arg(long)]
    parallel: Option<usize>,
    /// A setting of every run, after the plan's own (repeatable), e.g. --set steps=20000;
    /// give such a sweep its own --out.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Replace a key of the plan itself (repeatable), e.g. --plan 'algos=["pic-td3"]'
    /// --plan 'seeds=[0]'; give such a sweep its own --out.
    #[arg(long = "plan", value_name = "KEY=VALUE")]
    plan_overrides: Vec<String>,
    /// Run only the run with this index of the manifest (what each Slurm array task does).
    #[arg(long, value_name = "INDEX", conflicts_with_all = ["emit", "dry_run"])]
    task: Option<usize>,
    /// Write the manifest and a job script for this engine instead of running (slurm).
    #[arg(long, value_name = "ENGINE")]
    emit: Option<String>,
    /// With --emit slurm: an extra #SBATCH option (repeatable), e.g. --sbatch=--time=04:00:00.
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    sbatch_options: Vec<String>,
    /// With --emit slurm: the peerrl binary the cluster runs [default: this one].
    #[arg(long)]
    binary: Option<PathBuf>,
    /// List the runs and where each stands, and run nothing.
    #[arg(long)]
    dry_run: bool,
}

#[derive(Args)]
struct TrainArgs {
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
        "algo", "dataset", "seed", "preset", "overrides", "out",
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

#[derive(Args)]
struct OnlineArgs {
    /// The environment to act in: lineworld, gridworld, Hopper-v5, …, AntGoal,
    /// AdroitHandPen-v1, … (an unknown name lists them all).
    #[arg(long, required_unless_present = "resume")]
    env: Option<String>,
    /// Algorithm [default: sac].
    #[arg(long)]
    algo: Option<String>,
    /// Environment steps [default: 1000000].
    #[arg(long)]
    steps: Option<u64>,
    /// Seed of every random draw [default: 0].
    #[arg(long)]
    seed: Option<u64>,
    /// Override any setting, e.g. --set checkpoint_returns=[1000] (repeatable; applied last).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    overrides: Vec<String>,
    /// Run directory [default: runs/online-<algo>-<env>-s<seed>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the run in this directory from its newest resume point (see `resume_every`),
    /// with its own config.toml, to its configured steps (bit-identical to an uninterrupted
    /// run).
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "env", "algo", "steps", "seed", "overrides", "out",
    ])]
    resume: Option<PathBuf>,
    /// No progress on stderr (a bar in a terminal, else a line per evaluation and minute).
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct CollectArgs {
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

#[derive(Args)]
struct EvalArgs {
    /// A checkpoint sidecar (step_*.json) or a run directory (its newest checkpoint).
    checkpoint: PathBuf,
    /// Episodes.
    #[arg(long, default_value_t = 10, value_parser = at_least_one)]
    episodes: usize,
    /// Environment [default: the one the checkpoint was trained for].
    #[arg(long)]
    env: Option<String>,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Subcommand)]
enum DatasetsCommand {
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
    /// Print a dataset's size, dimensions, episodes, return statistics and metadata.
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
struct BenchArgs {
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
}

#[derive(Args)]
struct PlotArgs {
    /// Run directories.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// With several lineworld runs: also draw their policies side by side (Fig. 12) into this PNG.
    #[arg(long)]
    compare: Option<PathBuf>,
}

fn main() {
    peerrl::run::checkpoint::on_unverified_load(warn_unverified);
    if let Err(error) = run(Cli::parse()) {
        if let Some(stopped) = error.downcast_ref::<StoppedBySignal>() {
            std::process::exit(stopped.status);
        }
        eprintln!("error: {}", error_message(&error));
        std::process::exit(1);
    }
    if let Some(error) = output::stdout_failure() {
        eprintln!("error: writing to stdout: {error}");
        std::process::exit(1);
    }
}

/// Reads a count that must be at least 1, such as a number of episodes.
fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("must be at least 1".to_string()),
        Ok(count) => Ok(count),
        Err(error) => Err(error.to_string()),
    }
}

/// Warns that a checkpoint's tensors were loaded without a checksum to verify them against.
fn warn_unverified(tensors: &Path) {
    eprintln!(
        "warning: {} is loaded unverified: its sidecar records no SHA-256 (written by a peerrl \
         from before checksums)",
        tensors.display()
    );
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message already
/// holds (library errors often quote their source).
fn error_message(error: &anyhow::Error) -> String {
    let mut message = String::new();
    for cause in error.chain() {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    message
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(args) => train_command(args),
        Command::Online(args) => online_command(args),
        Command::Eval(args) => eval_command(args),
        Command::Datasets { command } => datasets_command(command),
        Command::Bench(args) => bench_command(args),
        Command::Plot(args) => plot_command(args),
        Command::Inspect { run } => inspect_command(&run),
        Command::Sweep(args) => sweep_command(args),
        Command::Finetune(args) => finetune_command(args),
        Command::Analyze { command } => match command {
            AnalyzeCommand::InDistribution(args) => in_distribution_command(args),
            AnalyzeCommand::Coupling(args) => coupling_command(args),
        },
        Command::Report {
            runs,
            at_step,
            timing,
        } => {
            if let [dir] = runs.as_slice()
                && dir.join(sweep::MANIFEST_FILE).exists()
            {
                if at_step.is_some() {
                    bail!("--at-step tabulates run directories, not a sweep directory");
                }
                return sweep_report_command(dir, timing);
            }
            if timing {
                bail!("--timing reads a sweep directory (one with a manifest.json)");
            }
            let summary = match at_step {
                Some(step) => report::summarize_at_step(&runs, step)?,
                None => report::summarize(&runs)?,
            };
            print!("{}", report::to_markdown(&summary.rows));
            let why = match at_step {
                Some(step) => format!("no evaluation at step {step}"),
                None => "no summary.json".to_string(),
            };
            for dir in &summary.unfinished {
                eprintln!("not counted ({why}): {}", dir.display());
            }
            Ok(())
        }
    }
}

fn train_command(args: TrainArgs) -> Result<()> {
    let options = |label: &str, stop: StopSignal| TrainOptions {
        progress: progress::shown(label, args.quiet),
        stop,
        peer_cache: args.peer_cache.clone(),
    };
    if let Some(run_dir) = &args.resume {
        let mut point = find_resume_point(run_dir)
            .with_context(|| format!("resuming {}", run_dir.display()))?;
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
        let signals = Signals::install()?;
        let options = options(point.config.algo.as_str(), signals.stop());
        let summary = signals
            .unless_stopped(resume(point, &options), &train_resume_args(&args, run_dir))
            .with_context(|| format!("resuming {}", run_dir.display()))?;
        print_summary(&summary);
        return Ok(());
    }
    let preset = match &args.preset {
        Some(path) => Some(Preset::read(path)?),
        None if args.dataset.is_none() => {
            Some(Preset::parse(EMBEDDED_DEFAULT, "embedded default")?)
        }
        None => None,
    };
    let mut overrides = Vec::new();
    if let Some(algo) = &args.algo {
        algo.parse::<AlgoName>()?;
        overrides.push(format!("algo=\"{algo}\""));
    }
    if let Some(dataset) = &args.dataset {
        overrides.push(format!("dataset={}", toml_string(dataset)));
    }
    if let Some(steps) = args.steps {
        overrides.push(format!("steps={steps}"));
    }
    if let Some(seed) = args.seed {
        overrides.push(format!("seed={seed}"));
    }
    if let Some(every) = args.checkpoint_every {
        overrides.push(format!("checkpoint_every={every}"));
    }
    if let Some(keep) = args.keep_checkpoints {
        overrides.push(format!("keep_checkpoints={keep}"));
    }
    if let Some(metric) = &args.peer_metric {
        metric.parse::<PeerMetric>()?;
        overrides.push(format!("pic.metric=\"{metric}\""));
    }
    overrides.extend(args.overrides.iter().cloned());
    let config = TrainConfig::resolve(preset.as_ref(), &overrides)?;
    let given_preset = preset.as_ref().filter(|_| args.preset.is_some());
    warn_unread(
        config.algo,
        &config.unread_settings(given_preset, &overrides),
    );
    if args.search_peers_only {
        let cache = args.peer_cache.as_deref().unwrap_or(Path::new(""));
        eprintln!(
            "searching the K = {} peer lists of {} into {}",
            config.pic.k,
            config.dataset,
            cache.display()
        );
        let options = options(config.algo.as_str(), StopSignal::default());
        let search = fill_peer_cache(&config, &options)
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
        return Ok(());
    }
    let out = args.out.clone().unwrap_or_else(|| {
        let dataset = Path::new(&config.dataset)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| config.dataset.clone());
        PathBuf::from("runs").join(format!("{}-{dataset}-s{}", config.algo, config.seed))
    });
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
    let signals = Signals::install()?;
    let options = options(config.algo.as_str(), signals.stop());
    let summary = signals
        .unless_stopped(
            train_on(&config, loaded, &out, &options),
            &train_resume_args(&args, &out),
        )
        .with_context(|| format!("training into {}", out.display()))?;
    print_summary(&summary);
    Ok(())
}

/// The arguments of `peerrl train` that continue the run in `run_dir` as `args` ran it.
fn train_resume_args(args: &TrainArgs, run_dir: &Path) -> Vec<String> {
    resume_args("train", run_dir, args.peer_cache.as_deref(), args.quiet)
}

/// The arguments of `peerrl COMMAND --resume RUN_DIR`, with the flags of the interrupted
/// command that a resume takes again.
fn resume_args(
    command: &str,
    run_dir: &Path,
    peer_cache: Option<&Path>,
    quiet: bool,
) -> Vec<String> {
    let mut words = vec![
        command.to_string(),
        "--resume".to_string(),
        run_dir.display().to_string(),
    ];
    if let Some(cache) = peer_cache {
        words.extend(["--peer-cache".to_string(), cache.display().to_string()]);
    }
    if quiet {
        words.push("--quiet".to_string());
    }
    words
}

/// Passes on what a dataset's reader reported, one `warning:` line each.
fn warn_about_reading(dataset: &str, warnings: &[ReadWarning]) {
    for warning in warnings {
        eprintln!("warning: {dataset}: {warning}");
    }
}

fn sweep_command(args: SweepArgs) -> Result<()> {
    if let Some(engine) = args.emit.as_deref().filter(|e| *e != "slurm") {
        bail!("--emit knows one engine, slurm, not `{engine}`");
    }
    let from_plan = args.plan.extension().is_some_and(|e| e == "toml");
    let manifest = if from_plan {
        let mut plan = SweepPlan::read_with(&args.plan, &args.plan_overrides)?;
        plan.set.extend(args.overrides.iter().cloned());
        let manifest = plan.expand(args.out.as_deref())?;
        if args.task.is_none() {
            sweep::refuse_changed_runs(&manifest)?;
            let written = manifest.write()?;
            eprintln!(
                "sweep {}: {} runs, manifest {}",
                manifest.name,
                manifest.runs.len(),
                written.display()
            );
        }
        manifest
    } else {
        if args.out.is_some() || !args.overrides.is_empty() || !args.plan_overrides.is_empty() {
            bail!(
                "--out, --set and --plan apply to a plan; a manifest's runs are already resolved"
            );
        }
        SweepManifest::read(&args.plan)?
    };
    let total = manifest.runs.len();
    let describe_run = |run: &sweep::SweepRun| {
        format!(
            "[{}/{total}] {} / {} / s{}",
            run.index + 1,
            run.dataset,
            run.cell,
            run.seed
        )
    };
    let on_event = |event: SweepEvent| match event {
        SweepEvent::Skipped(run) => eprintln!("{} finished already", describe_run(run)),
        SweepEvent::Started { run, resumed } => eprintln!(
            "{} {} in {}",
            describe_run(run),
            if resumed { "resuming" } else { "starting" },
            run.dir.display()
        ),
        SweepEvent::Finished(run, summary) => eprintln!(
            "{} done in {:.0} s: {}",
            describe_run(run),
            summary.seconds,
            summary
                .final_eval
                .as_ref()
                .map_or("no evaluation".to_string(), describe)
        ),
        SweepEvent::Failed(run, error) => eprintln!("{} failed: {error}", describe_run(run)),
        SweepEvent::Stopped { run, step } => eprintln!(
            "{} stopped after step {step}, its checkpoint in {}",
            describe_run(run),
            run.dir.display()
        ),
    };
    if let Some(index) = args.task {
        let run = manifest.run(index)?;
        let signals = Signals::install()?;
        let options = TrainOptions {
            progress: progress::shown(&describe_run(run), false),
            stop: signals.stop(),
            ..manifest.run_options()
        };
        let resume = [
            "sweep".to_string(),
            args.plan.display().to_string(),
            "--task".to_string(),
            index.to_string(),
        ];
        signals
            .unless_stopped(sweep::run_one(run, &options, &on_event), &resume)
            .with_context(|| {
                format!(
                    "run {index} of sweep {} ({})",
                    manifest.name,
                    run.dir.display()
                )
            })?;
        return Ok(());
    }
    if args.dry_run {
        for run in &manifest.runs {
            let state = match sweep::run_state(run) {
                Ok(state) => format!("{state:?}").to_lowercase(),
                Err(error) => format!("refused: {error}"),
            };
            println!("{}\t{}\t{state}", describe_run(run), run.dir.display());
        }
        return Ok(());
    }
    let parallel = args.parallel.or(manifest.parallel);
    if parallel == Some(0) {
        bail!("--parallel must be at least 1");
    }
    if args.emit.is_some() {
        let binary = match args.binary {
            Some(path) => path,
            None => {
                std::env::current_exe().context("finding this peerrl binary for the job script")?
            }
        };
        let options = SlurmOptions {
            binary,
            workdir: std::env::current_dir().context("reading the working directory")?,
            parallel,
            sbatch_options: args.sbatch_options,
        };
        let script = sweep::emit_slurm(&manifest, &options)?;
        println!("{}", script.display());
        eprintln!("submit with: sbatch {}", script.display());
        return Ok(());
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let parallel = parallel.unwrap_or(cores);
    let signals = Signals::install()?;
    let options_for = |run: &sweep::SweepRun| TrainOptions {
        progress: progress::lines(&describe_run(run)),
        stop: signals.stop(),
        ..manifest.run_options()
    };
    let outcome = sweep::run_sweep_with(
        &manifest,
        parallel,
        cores / parallel,
        &options_for,
        &on_event,
    );
    println!(
        "sweep {}: {} runs finished now, {} finished before, {} failed",
        manifest.name,
        outcome.finished,
        outcome.skipped,
        outcome.failed.len()
    );
    let accounted = outcome.finished + outcome.skipped + outcome.failed.len();
    if signals.received_one() && accounted < total {
        eprintln!(
            "sweep {} stopped: {} runs stopped at a checkpoint, {} not started",
            manifest.name,
            outcome.stopped.len(),
            total - accounted - outcome.stopped.len()
        );
        let mut resume = vec!["sweep".to_string(), manifest.out.display().to_string()];
        if let Some(parallel) = args.parallel {
            resume.extend(["--parallel".to_string(), parallel.to_string()]);
        }
        return Err(signals.stopped(&resume).into());
    }
    if !outcome.failed.is_empty() {
        let indices: Vec<String> = outcome.failed.iter().map(|(i, _)| i.to_string()).collect();
        bail!(
            "runs {} failed (see above); run the sweep again to retry them",
            indices.join(", ")
        );
    }
    Ok(())
}

/// Writes `text` to `dir/name`, creating `dir`, and returns the file's path.
fn write_into(dir: &Path, name: &str, text: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

fn in_distribution_command(args: InDistributionArgs) -> Result<()> {
    let config = InDistributionConfig {
        neighbours: args.neighbours,
        percentile: args.percentile,
        states: args.states,
        seed: args.seed,
        against: args.against,
    };
    let report = in_distribution::analyze_in_distribution(
        &args.runs,
        args.dataset.as_deref(),
        args.env.as_deref(),
        &config,
    )?;
    println!(
        "τ_a = {:.6} on {}, policy actions against {} dataset actions",
        report.tau,
        report.dataset,
        match report.against {
            ActionSet::All => "all",
            ActionSet::NeighbourStates => "the nearest states'",
        }
    );
    println!(
        "| checkpoint | run | step | in-distribution ratio | mean distance | return |\n|---|---|---:|---:|---:|---:|"
    );
    for p in &report.points {
        println!(
            "| {} | {} | {} | {:.3} | {:.4} | {:.2} |",
            p.label,
            p.run().display(),
            p.step,
            p.ratio,
            p.mean_distance,
            p.mean_return
        );
    }
    let csv = write_into(&args.out, "in_distribution.csv", &report.to_csv())?;
    let png = args.out.join("in_distribution.png");
    report.plot(&png)?;
    eprintln!("wrote {} and {}", csv.display(), png.display());
    Ok(())
}

fn finetune_command(args: FinetuneArgs) -> Result<()> {
    let signals = Signals::install()?;
    let options = TrainOptions {
        progress: progress::shown("finetune", args.quiet),
        stop: signals.stop(),
        peer_cache: args.peer_cache.clone(),
    };
    let resume_args =
        |run_dir: &Path| resume_args("finetune", run_dir, args.peer_cache.as_deref(), args.quiet);
    if let Some(run_dir) = &args.resume {
        eprintln!("resuming the fine-tuning run in {}", run_dir.display());
        let (summary, skipped) = signals
            .unless_stopped(
                finetune::resume_finetune(run_dir, &options),
                &resume_args(run_dir),
            )
            .with_context(|| format!("resuming {}", run_dir.display()))?;
        warn_skipped(&skipped);
        print_finetune_summary(&summary);
        return Ok(());
    }
    let checkpoint = args.checkpoint.unwrap_or_default();
    let config = FinetuneConfig {
        env: args.env,
        online_steps: args.steps,
        eval_every: args.eval_every,
        eval_episodes: args.eval_episodes,
        checkpoint_every: args.checkpoint_every,
        resume_every: args.resume_every,
        batch_size: args.batch_size,
        seed: args.seed,
        ..FinetuneConfig::default()
    };
    let out = match args.out {
        Some(out) => out,
        None => {
            let agent = analysis::load_agent(&checkpoint)?;
            let env = config
                .env
                .clone()
                .or(agent.sidecar.env.clone())
                .unwrap_or_else(|| "env".to_string());
            let seed = config.seed.unwrap_or(agent.sidecar.seed);
            PathBuf::from("runs").join(format!(
                "finetune-{}-{env}-s{seed}",
                agent.sidecar.algorithm
            ))
        }
    };
    eprintln!(
        "fine-tuning {} online for {} steps into {}",
        checkpoint.display(),
        config.online_steps,
        out.display()
    );
    let summary = signals
        .unless_stopped(
            finetune::finetune(&checkpoint, &config, &out, &options),
            &resume_args(&out),
        )
        .with_context(|| format!("fine-tuning into {}", out.display()))?;
    print_finetune_summary(&summary);
    Ok(())
}

/// Names the settings `algo` never reads: they change nothing, which the user may not expect.
fn warn_unread(algo: AlgoName, unread: &[UnreadSetting]) {
    for setting in unread {
        let source = match &setting.preset {
            Some(preset) => format!(" (set in {preset})"),
            None => String::new(),
        };
        eprintln!(
            "warning: {algo} does not read `{}`{source}; the setting has no effect",
            setting.key
        );
    }
}

/// Names the resume points a resume passed over because they did not read back.
fn warn_skipped(skipped: &[PathBuf]) {
    for path in skipped {
        eprintln!(
            "warning: skipped an unreadable resume point: {}",
            path.display()
        );
    }
}

fn print_finetune_summary(summary: &finetune::FinetuneSummary) {
    println!(
        "{} in {}: {} offline steps, then {} online steps in {:.1} s",
        summary.algo, summary.env, summary.offline_steps, summary.online_steps, summary.seconds
    );
    println!("offline: {}", describe(&summary.offline_eval));
    println!("online:  {}", describe(&summary.final_eval));
    println!("checkpoint: {}", summary.checkpoint.display());
}

fn coupling_command(args: CouplingArgs) -> Result<()> {
    let config = CouplingConfig {
        pairs: args.pairs,
        actions: args.actions.parse()?,
        steps: args.steps,
        every_checkpoint: args.every_checkpoint,
        seed: args.seed,
    };
    let report = coupling::analyze_coupling(&args.runs, &config)?;
    println!(
        "| algorithm | N | δ | seed | step | Q_min | Q_std | Q_clip |\n|---|---:|---:|---:|---:|---:|---:|---:|"
    );
    for p in &report.points {
        println!(
            "| {} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} |",
            p.algorithm, p.num_critics, p.delta, p.seed, p.step, p.q_min, p.q_std, p.q_clip
        );
    }
    let csv = write_into(&args.out, "coupling.csv", &report.to_csv())?;
    eprintln!("wrote {}", csv.display());
    for path in report
        .plot_heatmaps(&args.out)?
        .into_iter()
        .chain(report.plot_over_steps(&args.out)?)
    {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

fn sweep_report_command(dir: &Path, timing: bool) -> Result<()> {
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

fn online_command(args: OnlineArgs) -> Result<()> {
    let signals = Signals::install()?;
    let options = |label: &str| TrainOptions {
        progress: progress::shown(label, args.quiet),
        stop: signals.stop(),
        peer_cache: None,
    };
    let resume_args = |run_dir: &Path| resume_args("online", run_dir, None, args.quiet);
    if let Some(run_dir) = &args.resume {
        eprintln!("resuming the online run in {}", run_dir.display());
        let (summary, skipped) = signals
            .unless_stopped(
                resume_online(run_dir, &options("online")),
                &resume_args(run_dir),
            )
            .with_context(|| format!("resuming {}", run_dir.display()))?;
        warn_skipped(&skipped);
        print_online_summary(&summary);
        return Ok(());
    }
    let env = args.env.as_deref().unwrap_or_default();
    let mut overrides = vec![format!("env={}", toml_string(env))];
    if let Some(algo) = &args.algo {
        algo.parse::<AlgoName>()?;
        overrides.push(format!("algo=\"{algo}\""));
    }
    if let Some(steps) = args.steps {
        overrides.push(format!("steps={steps}"));
    }
    if let Some(seed) = args.seed {
        overrides.push(format!("seed={seed}"));
    }
    overrides.extend(args.overrides.iter().cloned());
    let config = OnlineConfig::resolve(&overrides)?;
    warn_unread(config.algo, &config.unread_settings(&overrides));
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "online-{}-{}-s{}",
            config.algo, config.env, config.seed
        ))
    });
    eprintln!(
        "training {} online in {} for {} steps (seed {}) into {}",
        config.algo,
        config.env,
        config.steps,
        config.seed,
        out.display()
    );
    let summary = signals
        .unless_stopped(
            train_online(&config, &out, &options(config.algo.as_str())),
            &resume_args(&out),
        )
        .with_context(|| format!("training online into {}", out.display()))?;
    print_online_summary(&summary);
    Ok(())
}

fn print_online_summary(summary: &peerrl::run::online::OnlineSummary) {
    println!(
        "{} in {}: {} env steps, {} updates, {} episodes in {:.1} s ({:.0} steps/s)",
        summary.algo,
        summary.env,
        summary.steps,
        summary.updates,
        summary.episodes,
        summary.seconds,
        summary.steps_per_second
    );
    if let Some(eval) = &summary.final_eval {
        println!(
            "final evaluation over {} episodes: {}",
            eval.returns.len(),
            describe(eval)
        );
    }
    for reached in &summary.return_checkpoints {
        println!(
            "return {} reached at step {} (mean {:.2}): {}",
            reached.threshold,
            reached.step,
            reached.mean_return,
            reached.checkpoint.display()
        );
    }
    println!("checkpoint: {}", summary.checkpoint.display());
    if let Some(replay) = &summary.replay {
        println!("replay buffer: {}", replay.display());
    }
}

fn collect_command(args: CollectArgs) -> Result<()> {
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

fn eval_command(args: EvalArgs) -> Result<()> {
    let agent = analysis::load_agent(&args.checkpoint)?;
    let result = analysis::evaluate_agent(&agent, args.env.as_deref(), args.episodes, args.seed)?;
    println!(
        "{} at step {}: {} over {} episodes",
        agent.sidecar.algorithm,
        agent.sidecar.step,
        describe(&result),
        result.returns.len()
    );
    Ok(())
}

/// One evaluation in words: return, success rate, length and, where the task has reference
/// returns, the D4RL-normalised score.
fn describe(eval: &EvalResult) -> String {
    let mut text = format!(
        "return {:.2} ± {:.2}, success rate {:.2}, length {:.1}",
        eval.mean_return, eval.std_return, eval.success_rate, eval.mean_length
    );
    if let Some(score) = eval.normalized_score {
        text += &format!(", normalised score {score:.1}");
    }
    text
}

fn datasets_command(command: DatasetsCommand) -> Result<()> {
    match command {
        DatasetsCommand::Make {
            name,
            out,
            seed,
            force,
        } => {
            let dataset = datasets::write_builtin(&name, seed, &out, force)
                .with_context(|| format!("making {name} into {}", out.display()))?;
            println!(
                "wrote {} transitions (obs {}, act {}) to {}",
                dataset.len(),
                dataset.obs_dim(),
                dataset.act_dim(),
                out.display()
            );
        }
        DatasetsCommand::Collect(args) => collect_command(args)?,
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

fn bench_command(args: BenchArgs) -> Result<()> {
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

fn plot_command(args: PlotArgs) -> Result<()> {
    for run in &args.runs {
        let written =
            analysis::plot_run(run).with_context(|| format!("plotting {}", run.display()))?;
        for path in written {
            println!("{}", path.display());
        }
    }
    if let Some(out) = &args.compare {
        let agents = args
            .runs
            .iter()
            .map(|run| analysis::load_agent(run))
            .collect::<Result<Vec<_>, _>>()?;
        if agents
            .iter()
            .any(|a| a.sidecar.env.as_deref() != Some("lineworld"))
        {
            bail!("--compare draws lineworld policies; every run must be a lineworld run");
        }
        analysis::plot_lineworld(&agents, out)?;
        println!("{}", out.display());
    }
    Ok(())
}

fn inspect_command(run: &Path) -> Result<()> {
    let agent = analysis::load_agent(run)?;
    if agent.sidecar.env.as_deref() != Some("lineworld") {
        bail!("inspect reads lineworld runs; {} is not one", run.display());
    }
    println!("{} at step {}", agent.label(), agent.sidecar.step);
    println!("cell  Q(s,-1)   Q(s,+1)   pi(s)");
    for c in analysis::lineworld_table(&agent) {
        println!(
            "{:4} {:9.3} {:9.3} {:7.3}",
            c.cell, c.q_left, c.q_right, c.action
        );
    }
    Ok(())
}

/// `value` as a TOML string literal.
fn toml_string(value: &str) -> String {
    toml::Value::String(value.to_string()).to_string()
}
