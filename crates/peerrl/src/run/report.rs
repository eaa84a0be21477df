//! Tables over finished runs: the final evaluation of each run directory, grouped by dataset and
//! algorithm, as mean ± std over seeds.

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
}

/// Reads `summary.json` of every run directory and groups them.
pub fn summarize(run_dirs: &[PathBuf]) -> Result<Vec<ReportRow>, RunError> {
    let mut groups: BTreeMap<(String, String), Vec<TrainSummary>> = BTreeMap::new();
    for dir in run_dirs {
        let summary = read_summary(dir)?;
        groups
            .entry((summary.dataset.clone(), summary.algo.clone()))
            .or_default()
            .push(summary);
    }
    let mut rows = Vec::new();
    for ((dataset, algo), mut runs) in groups {
        runs.sort_by_key(|r| r.seed);
        let finals: Vec<(f64, f64)> = runs
            .iter()
            .filter_map(|r| {
                r.final_eval
                    .as_ref()
                    .map(|e| (e.success_rate, e.mean_return))
            })
            .collect();
        let n = finals.len().max(1) as f64;
        let return_mean = finals.iter().map(|f| f.1).sum::<f64>() / n;
        let return_var = finals
            .iter()
            .map(|f| (f.1 - return_mean).powi(2))
            .sum::<f64>()
            / n;
        rows.push(ReportRow {
            dataset,
            algo,
            seeds: runs.iter().map(|r| r.seed).collect(),
            steps: runs.iter().map(|r| r.steps).max().unwrap_or(0),
            success_mean: finals.iter().map(|f| f.0).sum::<f64>() / n,
            successes: finals.iter().map(|f| f.0).collect(),
            return_mean,
            return_std: return_var.sqrt(),
        });
    }
    Ok(rows)
}

/// The rows as a markdown table.
pub fn to_markdown(rows: &[ReportRow]) -> String {
    let mut out = String::from(
        "| dataset | algorithm | steps | seeds | success rate (mean) | success per seed | return (mean ± std) |\n|---|---|---:|---:|---:|---|---:|\n",
    );
    for r in rows {
        let per_seed: Vec<String> = r.successes.iter().map(|s| format!("{s:.2}")).collect();
        out += &format!(
            "| {} | {} | {} | {} | {:.2} | {} | {:.2} ± {:.2} |\n",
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
