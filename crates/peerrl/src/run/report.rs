//! Tables over finished runs: the final evaluation of each run directory, grouped by dataset and
//! algorithm, as mean ± std over seeds. Run directories without a summary yet (still running, or
//! stopped and waiting for `--resume`) are listed apart rather than failing the report.
//! [`summarize_at_step`] tabulates the evaluation each run logged at one step instead, so runs of
//! different lengths compare at equal steps.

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

/// One run's evaluation that a report counts.
struct Counted {
    dataset: String,
    algo: String,
    seed: u64,
    steps: u64,
    success_rate: f64,
    mean_return: f64,
    normalized_score: Option<f64>,
}

/// Reads `summary.json` of every run directory and groups them. A directory that is not a run
/// directory at all (neither `summary.json` nor `config.toml`) is an error.
pub fn summarize(run_dirs: &[PathBuf]) -> Result<Report, RunError> {
    let mut counted = Vec::new();
    let mut unfinished = Vec::new();
    for dir in run_dirs {
        if !dir.join("summary.json").exists() && dir.join("config.toml").exists() {
            unfinished.push(dir.clone());
            continue;
        }
        let summary = read_summary(dir)?;
        if let Some(eval) = &summary.final_eval {
            counted.push(Counted {
                dataset: summary.dataset.clone(),
                algo: summary.algo.clone(),
                seed: summary.seed,
                steps: summary.steps,
                success_rate: eval.success_rate,
                mean_return: eval.mean_return,
                normalized_score: eval.normalized_score,
            });
        }
    }
    Ok(Report {
        rows: group(counted),
        unfinished,
    })
}

/// As [`summarize`], over the evaluation each run logged at `step` (`eval.csv`), finished or
/// not; runs that have not reached it are the report's `unfinished`.
pub fn summarize_at_step(run_dirs: &[PathBuf], step: u64) -> Result<Report, RunError> {
    let mut counted = Vec::new();
    let mut unfinished = Vec::new();
    for dir in run_dirs {
        let config_path = dir.join("config.toml");
        let text =
            std::fs::read_to_string(&config_path).map_err(|e| RunError::io(&config_path, e))?;
        let config: super::TrainConfig = toml::from_str(&text)
            .map_err(|e| RunError::Config(format!("{}: {e}", config_path.display())))?;
        let eval_path = dir.join("eval.csv");
        let (columns, rows) = if eval_path.exists() {
            super::metrics_log::read_csv(&eval_path)?
        } else {
            (Vec::new(), Vec::new())
        };
        let column = |name: &str| columns.iter().position(|c| c == name);
        let at = column("step").and_then(|c| rows.iter().find(|r| r[c] == step as f64));
        let (Some(row), Some(ret), Some(success)) =
            (at, column("mean_return"), column("success_rate"))
        else {
            unfinished.push(dir.clone());
            continue;
        };
        counted.push(Counted {
            dataset: config.dataset.clone(),
            algo: config.algo.to_string(),
            seed: config.seed,
            steps: step,
            success_rate: row[success],
            mean_return: row[ret],
            normalized_score: column("normalized_score")
                .map(|c| row[c])
                .filter(|v| v.is_finite()),
        });
    }
    Ok(Report {
        rows: group(counted),
        unfinished,
    })
}

/// One row per (dataset, algorithm), seeds in order.
fn group(counted: Vec<Counted>) -> Vec<ReportRow> {
    let mut groups: BTreeMap<(String, String), Vec<Counted>> = BTreeMap::new();
    for run in counted {
        groups
            .entry((run.dataset.clone(), run.algo.clone()))
            .or_default()
            .push(run);
    }
    groups
        .into_iter()
        .map(|((dataset, algo), mut runs)| {
            runs.sort_by_key(|r| r.seed);
            let successes: Vec<f64> = runs.iter().map(|r| r.success_rate).collect();
            let returns: Vec<f64> = runs.iter().map(|r| r.mean_return).collect();
            let scores: Vec<f64> = runs.iter().filter_map(|r| r.normalized_score).collect();
            let (return_mean, return_std) = mean_std(&returns);
            ReportRow {
                dataset,
                algo,
                seeds: runs.iter().map(|r| r.seed).collect(),
                steps: runs.iter().map(|r| r.steps).max().unwrap_or(0),
                success_mean: mean_std(&successes).0,
                successes,
                return_mean,
                return_std,
                normalized_score: (!scores.is_empty()).then(|| mean_std(&scores)),
            }
        })
        .collect()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::TrainConfig;
    use crate::run::train::{TrainOptions, train};

    fn run(dir: &Path, algo: &str, seed: u64) -> PathBuf {
        let config = TrainConfig::resolve(
            None,
            &[
                format!("algo=\"{algo}\""),
                format!("seed={seed}"),
                "dataset=\"lineworld-easy\"".to_string(),
                "steps=60".to_string(),
                "batch_size=16".to_string(),
                "eval_every=30".to_string(),
                "eval_episodes=1".to_string(),
                "td3.hidden=[8,8]".to_string(),
            ],
        )
        .unwrap();
        let out = dir.join(format!("{algo}-s{seed}"));
        train(&config, &out, &TrainOptions { progress: false }).unwrap();
        out
    }

    #[test]
    fn final_and_at_step_reports_group_seeds_and_set_aside_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        let runs = vec![
            run(dir.path(), "td3-bc", 1),
            run(dir.path(), "td3-bc", 0),
            run(dir.path(), "pic-td3", 0),
        ];
        std::fs::remove_file(runs[2].join("summary.json")).unwrap();

        let last = summarize(&runs).unwrap();
        assert_eq!(last.unfinished, [runs[2].clone()]);
        assert_eq!(last.rows.len(), 1);
        let row = &last.rows[0];
        assert_eq!(
            (row.algo.as_str(), row.seeds.as_slice(), row.steps),
            ("td3-bc", &[0, 1][..], 60)
        );

        let halfway = summarize_at_step(&runs, 30).unwrap();
        assert!(halfway.unfinished.is_empty(), "every run evaluated at 30");
        assert_eq!(halfway.rows.len(), 2);
        let (columns, rows) =
            super::super::metrics_log::read_csv(&runs[1].join("eval.csv")).unwrap();
        let ret = columns.iter().position(|c| c == "mean_return").unwrap();
        let td3_bc = halfway.rows.iter().find(|r| r.algo == "td3-bc").unwrap();
        assert_eq!(td3_bc.steps, 30);
        let seed1 = super::super::metrics_log::read_csv(&runs[0].join("eval.csv"))
            .unwrap()
            .1;
        assert_eq!(td3_bc.return_mean, (rows[0][ret] + seed1[0][ret]) / 2.0);

        let beyond = summarize_at_step(&runs, 45).unwrap();
        assert_eq!((beyond.rows.len(), beyond.unfinished.len()), (0, 3));
    }
}
