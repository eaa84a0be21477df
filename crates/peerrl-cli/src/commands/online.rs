//! `peerrl online`: train an agent online in an environment, or resume such a run.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use peerrl::algos::AlgoName;
use peerrl::run::OnlineConfig;
use peerrl::run::online::{OnlineSummary, resume_online, train_online};

use super::common::{FlagSettings, Resumable, describe, warn_skipped, warn_unread};

#[derive(Args)]
pub struct OnlineArgs {
    /// The environment to act in: lineworld, gridworld, Hopper-v5, …, AntGoal,
    /// AdroitHandPen-v1, … (an unknown name lists them all).
    #[arg(long, required_unless_present = "resume")]
    env: Option<String>,
    /// Algorithm [default: sac].
    #[arg(long)]
    algo: Option<String>,
    /// Environment steps [default: 1000000]. With --resume, the run's new total: a finished
    /// run continues to this many steps, as a run of that many steps from the start.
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
    /// run), or with --steps N to N steps: a finished run is extended.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = [
        "env", "algo", "seed", "overrides", "out",
    ])]
    resume: Option<PathBuf>,
    /// No progress on stderr (a bar in a terminal, else a line per evaluation and minute).
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: OnlineArgs) -> Result<()> {
    let run = Resumable::install("online", None, args.quiet)?;
    if let Some(run_dir) = &args.resume {
        eprintln!("resuming the online run in {}", run_dir.display());
        let (summary, skipped) = run
            .unless_stopped(
                resume_online(run_dir, args.steps, &run.options("online")),
                run_dir,
            )
            .with_context(|| format!("resuming {}", run_dir.display()))?;
        warn_skipped(&skipped);
        print_summary(&summary);
        return Ok(());
    }
    let mut settings = FlagSettings::default();
    settings.text("env", args.env.as_deref());
    settings.parsed::<AlgoName>("algo", args.algo.as_deref())?;
    settings.number("steps", args.steps);
    settings.number("seed", args.seed);
    let overrides = settings.then(&args.overrides);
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
    let summary = run
        .unless_stopped(
            train_online(&config, &out, &run.options(config.algo.as_str())),
            &out,
        )
        .with_context(|| format!("training online into {}", out.display()))?;
    print_summary(&summary);
    Ok(())
}

fn print_summary(summary: &OnlineSummary) {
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
