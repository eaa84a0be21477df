//! Tables over finished runs: the final evaluation of each run directory, grouped by dataset and
//! algorithm, as mean ± std over seeds. Run directories without a summary yet (still running, or
//! stopped and waiting for `--resume`) are listed apart rather than failing the report.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::RunError;
use super::train::TrainSummary;

/// One (dataset, algorithm) cell over its seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportRow {
    /// The dataset.
    pub dataset: String,
    /// The algorithm.
    pub algo: String,
    /// The seeds found, in order.
    pub seeds: Vec<u64>,
    /// Gradient steps of the runs (the largest, if they differ).
    pub steps: u64,
    /// Mean over seeds of the final success rate.
    pub success_mean: f64,
    /// Final success rate per seed, in seed order.
    pub successes: Vec<f64>,
    /// Mean over seeds of the final mean return.
    pub return_mean: f64,
    /// Population std over seeds of the final mean return.
    pub return_std: f64,
    /// Mean and population std over seeds of the D4RL-normalised score, on tasks that have one.
    pub normalized_score: Option<(f64, f64)>,
}

/// The rows of a report and the run directories that have not finished.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// One row per (dataset, algorithm).
    pub rows: Vec<ReportRow>,
    /// Run directories with a `config.toml` but no `summary.json` yet.
    pub unfinished: Vec<PathBuf>,
}

/// Mean and population standard deviation.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Reads `summary.json` of every run directory and groups them. A directory that is not a run
/// directory at all (neither `summary.json` nor `config.toml`) is an error.
pub fn summarize(run_dirs: &[PathBuf]) -> Result<Report, RunError> {
    let mut groups: BTreeMap<(String, String), Vec<TrainSummary>> = BTreeMap::new();
    let mut unfinished = Vec::new();
    for dir in run_dirs {
        if !dir.join("summary.json").exists() && dir.join("config.toml").exists() {
            unfinished.push(dir.clone());
            continue;
        }
        let summary = read_summary(dir)?;
        groups
            .entry((summary.dataset.clone(), summary.algo.clone()))
            .or_default()
            .push(summary);
    }
    let mut rows = Vec::new();
    for ((dataset, algo), mut runs) in groups {
        runs.sort_by_key(|r| r.seed);
        let evals: Vec<_> = runs.iter().filter_map(|r| r.final_eval.as_ref()).collect();
        let successes: Vec<f64> = evals.iter().map(|e| e.success_rate).collect();
        let returns: Vec<f64> = evals.iter().map(|e| e.mean_return).collect();
        let scores: Vec<f64> = evals.iter().filter_map(|e| e.normalized_score).collect();
        let (return_mean, return_std) = mean_std(&returns);
        rows.push(ReportRow {
            dataset,
            algo,
            seeds: runs.iter().map(|r| r.seed).collect(),
            steps: runs.iter().map(|r| r.steps).max().unwrap_or(0),
            success_mean: mean_std(&successes).0,
            successes,
            return_mean,
            return_std,
            normalized_score: (!scores.is_empty()).then(|| mean_std(&scores)),
        });
    }
    Ok(Report { rows, unfinished })
}

/// The rows as a markdown table.
pub fn to_markdown(rows: &[ReportRow]) -> String {
    let mut out = String::from(
        "| dataset | algorithm | steps | seeds | success rate (mean) | success per seed | return (mean ± std) | normalised score (mean ± std) |\n|---|---|---:|---:|---:|---|---:|---:|\n",
    );
    for r in rows {
        let per_seed: Vec<String> = r.successes.iter().map(|s| format!("{s:.2}")).collect();
        let score = r
            .normalized_score
            .map_or("—".to_string(), |(m, s)| format!("{m:.1} ± {s:.1}"));
        out += &format!(
            "| {} | {} | {} | {} | {:.2} | {} | {:.2} ± {:.2} | {score} |\n",
            r.dataset,
            r.algo,
            r.steps,
            r.seeds.len(),
            r.success_mean,
            per_seed.join(" "),
            r.return_mean,
            r.return_std
        );
    }
    out
}

fn read_summary(dir: &Path) -> Result<TrainSummary, RunError> {
    let path = dir.join("summary.json");
    let text = std::fs::read(&path).map_err(|e| RunError::io(&path, e))?;
    serde_json::from_slice(&text).map_err(|e| RunError::Config(format!("{}: {e}", path.display())))
}
