//! `peerrl sweep`: run a sweep plan's runs here, one of them as a Slurm array task, list where
//! each stands, or write the Slurm job script.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use peerrl::experiments::sweep::{
    self, SlurmOptions, SweepEvent, SweepManifest, SweepOutcome, SweepPlan, SweepRun,
};
use peerrl::run::train::TrainOptions;

use super::common::describe;
use crate::progress;
use crate::signals::Signals;

#[derive(Args)]
pub struct SweepArgs {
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

pub fn run(args: SweepArgs) -> Result<()> {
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
    let describe_run = |run: &SweepRun| {
        format!(
            "[{}/{total}] {} / {} / s{}",
            run.index + 1,
            run.dataset,
            run.cell,
            run.seed
        )
    };
    let on_event = |event: SweepEvent| report_event(event, &describe_run);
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
    let options_for = |run: &SweepRun| TrainOptions {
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
    let mut resume = vec!["sweep".to_string(), manifest.out.display().to_string()];
    if let Some(parallel) = args.parallel {
        resume.extend(["--parallel".to_string(), parallel.to_string()]);
    }
    let label = format!("sweep {}", manifest.name);
    report_outcome(&label, total, &outcome, &signals, &resume)
}

/// Tells one event of a sweep's run on stderr, the run as `describe_run` names it.
pub(crate) fn report_event(event: SweepEvent, describe_run: &dyn Fn(&SweepRun) -> String) {
    match event {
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
    }
}

/// Prints what became of the `total` runs called `label`, and fails if a signal stopped some of
/// them (naming `resume`, the arguments that continue them) or if any failed.
pub(crate) fn report_outcome(
    label: &str,
    total: usize,
    outcome: &SweepOutcome,
    signals: &Signals,
    resume: &[String],
) -> Result<()> {
    println!(
        "{label}: {} runs finished now, {} finished before, {} failed",
        outcome.finished,
        outcome.skipped,
        outcome.failed.len()
    );
    let accounted = outcome.finished + outcome.skipped + outcome.failed.len();
    if signals.received_one() && accounted < total {
        eprintln!(
            "{label} stopped: {} runs stopped at a checkpoint, {} not started",
            outcome.stopped.len(),
            total - accounted - outcome.stopped.len()
        );
        return Err(signals.stopped(resume).into());
    }
    if !outcome.failed.is_empty() {
        let indices: Vec<String> = outcome.failed.iter().map(|(i, _)| i.to_string()).collect();
        bail!(
            "runs {} failed (see above); run the same command again to retry them",
            indices.join(", ")
        );
    }
    Ok(())
}
