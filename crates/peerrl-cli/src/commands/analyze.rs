//! `peerrl analyze`: the paper's analyses of trained agents, the in-distribution ratio of their
//! actions and the coupling of their critic ensembles, as tables, CSV files and plots.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};

use peerrl::analyses::coupling::{CouplingConfig, analyze_coupling};
use peerrl::analyses::in_distribution::{ActionSet, InDistributionConfig, analyze_in_distribution};

#[derive(Subcommand)]
pub enum AnalyzeCommand {
    /// The share of a policy's actions within τ_a of the nearest dataset action, for every
    /// checkpoint of each run (Appendix F.1, Fig. 9).
    InDistribution(InDistributionArgs),
    /// Q_min, Q_std and Q_clip of trained ensembles over sampled state-action pairs, as CSV and
    /// N × δ heatmaps (§3.3, Fig. 3 c–d, Appendix F.1, Fig. 7–8).
    Coupling(CouplingArgs),
}

#[derive(Args)]
pub struct InDistributionArgs {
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
pub struct CouplingArgs {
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

pub fn run(command: AnalyzeCommand) -> Result<()> {
    match command {
        AnalyzeCommand::InDistribution(args) => in_distribution(args),
        AnalyzeCommand::Coupling(args) => coupling(args),
    }
}

fn in_distribution(args: InDistributionArgs) -> Result<()> {
    let config = InDistributionConfig {
        neighbours: args.neighbours,
        percentile: args.percentile,
        states: args.states,
        seed: args.seed,
        against: args.against,
    };
    let report = analyze_in_distribution(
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

fn coupling(args: CouplingArgs) -> Result<()> {
    let config = CouplingConfig {
        pairs: args.pairs,
        actions: args.actions.parse()?,
        steps: args.steps,
        every_checkpoint: args.every_checkpoint,
        seed: args.seed,
    };
    let report = analyze_coupling(&args.runs, &config)?;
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

/// Writes `text` to `dir/name`, creating `dir`, and returns the file's path.
fn write_into(dir: &Path, name: &str, text: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}
