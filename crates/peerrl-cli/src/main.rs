//! The `peerrl` command-line tool: train (offline or online), evaluate, export policies, make
//! and collect datasets, benchmark and plot.
//!
//! This file parses the command line and hands each subcommand to its module in
//! [`commands`], which holds its flags, calls the library and prints what comes back.

// First, so that the panic-free `print!`, `println!` and `eprintln!` shadow the standard ones
// in every module declared after it.
#[macro_use]
mod output;

mod commands;
mod progress;
mod signals;

use std::path::Path;

use anyhow::Result;
use clap::{Parser, Subcommand};

use peerrl::run::checkpoint::on_unverified_load;

use commands::{
    analyze, bench, datasets, eval, export, finetune, inspect, online, plot, report, sweep, train,
};
use signals::StoppedBySignal;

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
    Train(train::TrainArgs),
    /// Train an agent online in an environment, with a replay buffer.
    Online(online::OnlineArgs),
    /// Evaluate a checkpoint (a step_*.json sidecar or a run directory) in its environment.
    Eval(eval::EvalArgs),
    /// Export a checkpoint's policy, its normaliser folded in, as ONNX or for PyTorch.
    Export(export::ExportArgs),
    /// Make, list or inspect datasets.
    Datasets {
        #[command(subcommand)]
        command: datasets::DatasetsCommand,
    },
    /// Time update steps of each algorithm on a synthetic HalfCheetah-sized dataset or a real
    /// one, or of a run from its checkpoint.
    Bench(bench::BenchArgs),
    /// Draw a run's training curves and what its agent learned into RUN_DIR/plots/.
    Plot(plot::PlotArgs),
    /// Print, for a lineworld run, min-over-critics Q of both moves and π(s) in every cell.
    Inspect(inspect::InspectArgs),
    /// Tabulate the final evaluations of finished runs, mean over seeds per dataset and algorithm;
    /// given a sweep directory, its Table-1 layout with IQM and its training-curve plots.
    Report(report::ReportArgs),
    /// Run a sweep plan (algorithms × datasets × seeds × settings), resumable, here or as a
    /// Slurm job array.
    Sweep(sweep::SweepArgs),
    /// Fine-tune an offline-trained agent online, its dataset in the replay buffer (CORL's
    /// offline-to-online protocol; the paper's Table 10).
    Finetune(finetune::FinetuneArgs),
    /// The paper's analyses of trained agents.
    Analyze {
        #[command(subcommand)]
        command: analyze::AnalyzeCommand,
    },
}

fn main() {
    on_unverified_load(warn_unverified);
    let cli = Cli::parse();
    if let Err(error) = peerrl::run::on_compute_thread(|| run(cli)) {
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

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Train(args) => train::run(args),
        Command::Online(args) => online::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Export(args) => export::run(args),
        Command::Datasets { command } => datasets::run(command),
        Command::Bench(args) => bench::run(args),
        Command::Plot(args) => plot::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Report(args) => report::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::Finetune(args) => finetune::run(args),
        Command::Analyze { command } => analyze::run(command),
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
