//! `peerrl report`: tabulate runs' evaluations, as rows or in a sweep's Table-1 layout with its
//! timing and training-curve plots, beside the paper's scores; or, with `--progress`, where each
//! run stands.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Args;

use peerrl::experiments::progress;
use peerrl::experiments::report::{self, Evaluation};
use peerrl::experiments::sweep::{MANIFEST_FILE, SweepManifest};

use super::common::at_least_one;

#[derive(Args)]
pub struct ReportArgs {
    /// Run directories (each with a summary.json), or one sweep directory.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Tabulate the evaluations logged at this step instead (eval.csv), finished or not; with a
    /// sweep or --table, lay those out.
    #[arg(long, value_name = "STEP")]
    at_step: Option<u64>,
    /// Count each run's evaluation over this many episodes that `peerrl eval --save` kept for
    /// its final checkpoint (or the one at --at-step), instead of its evaluations while it
    /// trained.
    #[arg(long, value_name = "EPISODES", value_parser = at_least_one)]
    eval_episodes: Option<usize>,
    /// Lay run directories out as a sweep is: the paper's Table 1 (a row per dataset, a column
    /// per algorithm), with training curves per dataset drawn into --plots.
    #[arg(long)]
    table: bool,
    /// Also the training time of each cell (the paper's Fig. 11) and the CPUs its runs trained
    /// on; with a sweep or --table, of finished runs.
    #[arg(long, conflicts_with = "at_step")]
    timing: bool,
    /// Also each cell's Q on the dataset actions (and PIC's Q(s, a*)) against the data's
    /// discounted Monte-Carlo return, at its runs' last logged step (or --at-step); with a sweep
    /// or --table.
    #[arg(long)]
    q: bool,
    /// Where the training curves go [default: a sweep's plots/ folder; with --table, none].
    #[arg(long, value_name = "DIR")]
    plots: Option<PathBuf>,
    /// Where each run stands instead, finished or not: the step it has logged and its newest
    /// checkpoint, its last evaluation, its recent steps/s, the time left at that speed, and
    /// whether it runs, has finished, or waits for `peerrl train --resume`.
    #[arg(long, conflicts_with_all = ["at_step", "eval_episodes", "table", "timing", "q", "plots"])]
    progress: bool,
}

impl ReportArgs {
    /// The evaluation of each run that the report counts.
    fn evaluation(&self) -> Evaluation {
        self.eval_episodes
            .map_or(Evaluation::Training, Evaluation::Saved)
    }
}

pub fn run(args: ReportArgs) -> Result<()> {
    if args.progress {
        return report_progress(&args.runs);
    }
    if let [dir] = args.runs.as_slice()
        && dir.join(MANIFEST_FILE).exists()
    {
        let manifest = SweepManifest::read(dir)?;
        let plots = args
            .plots
            .clone()
            .unwrap_or_else(|| manifest.out.join("plots"));
        return report_sweep(&manifest, &args, Some(&plots));
    }
    if args.table {
        let out = args.plots.clone().unwrap_or_default();
        let manifest = SweepManifest::of_runs(&args.runs, &out)?;
        return report_sweep(&manifest, &args, args.plots.as_deref());
    }
    if args.timing || args.q || args.plots.is_some() {
        bail!(
            "--timing, --q and --plots lay out a sweep directory, or run directories with --table"
        );
    }
    let summary = match args.at_step {
        Some(step) => report::summarize_at_step(&args.runs, step, args.evaluation())?,
        None => report::summarize(&args.runs, args.evaluation())?,
    };
    print!("{}", report::to_markdown(&summary.rows));
    let why = not_counted_because(args.at_step);
    for dir in &summary.unfinished {
        eprintln!("not counted ({why}): {}", dir.display());
    }
    report_unevaluated(&summary.unevaluated, args.eval_episodes, args.at_step);
    Ok(())
}

fn report_sweep(manifest: &SweepManifest, args: &ReportArgs, plots: Option<&Path>) -> Result<()> {
    let summary = report::summarize_sweep(manifest, args.evaluation(), args.at_step)?;
    print!("{}", report::sweep_to_markdown(&summary));
    if args.timing {
        println!();
        print!("{}", report::timing_to_markdown(&summary));
    }
    if args.q {
        println!();
        print!("{}", report::q_to_markdown(&summary));
    }
    if let Some(plots) = plots {
        for path in report::plot_sweep_curves(manifest, &summary, plots)? {
            eprintln!("curves: {}", path.display());
        }
    }
    let why = not_counted_because(args.at_step);
    for dir in &summary.unfinished {
        eprintln!("not counted ({why}): {}", dir.display());
    }
    report_unevaluated(&summary.unevaluated, args.eval_episodes, args.at_step);
    Ok(())
}

/// `--progress`: the runs given, or those of a sweep that have started.
fn report_progress(runs: &[PathBuf]) -> Result<()> {
    let (dirs, not_started) = match runs {
        [dir] if dir.join(MANIFEST_FILE).exists() => {
            let manifest = SweepManifest::read(dir)?;
            let (started, waiting): (Vec<PathBuf>, Vec<PathBuf>) = manifest
                .runs
                .into_iter()
                .map(|run| run.dir)
                .partition(|dir| dir.join("config.toml").exists());
            (started, waiting.len())
        }
        _ => (runs.to_vec(), 0),
    };
    print!(
        "{}",
        progress::progress_to_markdown(&progress::progress(&dirs)?)
    );
    if not_started > 0 {
        println!("not started: {not_started} run(s) of the sweep");
    }
    Ok(())
}

/// Why a run that has not evaluated where the report looks is left out.
fn not_counted_because(at_step: Option<u64>) -> String {
    match at_step {
        Some(step) => format!("no evaluation at step {step}"),
        None => "no summary.json".to_string(),
    }
}

/// Names the runs left out for want of a saved evaluation, each with the command that saves it.
fn report_unevaluated(dirs: &[PathBuf], episodes: Option<usize>, at_step: Option<u64>) {
    let Some(episodes) = episodes else {
        return;
    };
    for dir in dirs {
        let checkpoint = match at_step {
            Some(step) => dir.join(format!("checkpoints/step_{step:09}.json")),
            None => dir.clone(),
        };
        eprintln!(
            "not counted (no evaluation over {episodes} episodes saved; \
             `peerrl eval {} --episodes {episodes} --save`): {}",
            checkpoint.display(),
            dir.display()
        );
    }
}
