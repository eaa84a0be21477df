//! `peerrl finetune`: fine-tune an offline-trained agent online, its dataset in the replay
//! buffer, or resume such a run.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use peerrl::run::checkpoint::load_agent;
use peerrl::run::finetune::{FinetuneConfig, FinetuneSummary, finetune, resume_finetune};

use super::common::{Resumable, at_least_one, describe, warn_skipped};

#[derive(Args)]
pub struct FinetuneArgs {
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

pub fn run(args: FinetuneArgs) -> Result<()> {
    let run = Resumable::install("finetune", args.peer_cache.as_deref(), args.quiet)?;
    let options = run.options("finetune");
    if let Some(run_dir) = &args.resume {
        eprintln!("resuming the fine-tuning run in {}", run_dir.display());
        let (summary, skipped) = run
            .unless_stopped(resume_finetune(run_dir, &options), run_dir)
            .with_context(|| format!("resuming {}", run_dir.display()))?;
        warn_skipped(&skipped);
        print_summary(&summary);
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
            let agent = load_agent(&checkpoint)?;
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
    let summary = run
        .unless_stopped(finetune(&checkpoint, &config, &out, &options), &out)
        .with_context(|| format!("fine-tuning into {}", out.display()))?;
    print_summary(&summary);
    Ok(())
}

fn print_summary(summary: &FinetuneSummary) {
    println!(
        "{} in {}: {} offline steps, then {} online steps in {:.1} s",
        summary.algo, summary.env, summary.offline_steps, summary.online_steps, summary.seconds
    );
    println!("offline: {}", describe(&summary.offline_eval));
    println!("online:  {}", describe(&summary.final_eval));
    println!("checkpoint: {}", summary.checkpoint.display());
}
