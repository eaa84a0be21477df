//! Tables over finished runs: the final evaluation of each run directory, grouped by dataset and
//! algorithm, as mean ± std over seeds. Run directories without a summary yet (still running, or
//! stopped and waiting for `--resume`) are listed apart rather than failing the report.
//! [`summarize_at_step`] tabulates the evaluation each run logged at one step instead, so runs of
//! different lengths compare at equal steps. A sweep's report ([`summarize_sweep`]) reads its
//! manifest instead and adds the IQM, training curves with bands and the time each run took.
//!
//! Only runs that differ in nothing but their seed are pooled: every resolved setting of a
//! run's `config.toml` (the steps it ran included) is a grouping key, and a row whose runs'
//! settings differ from those of another row of its dataset and algorithm names the settings
//! that set it apart (`td3-bc (td3.alpha=2.5)`). Two runs of one row with the same seed are an
//! error that names both directories, since a row counts each seed once. A sweep's cells are
//! split the same way should their runs differ in more than the seed.
//!
//! A report counts the evaluation each run logged while it trained, or, with
//! [`Evaluation::Saved`], the one `peerrl eval --save` kept for the checkpoint at that step (the
//! paper's protocol evaluates each final policy again over 100 episodes). Every score of a task
//! the paper reports on is shown beside the paper's own ([`super::paper`]). Run directories
//! made apart are laid out as a sweep's table through [`SweepManifest::of_runs`].

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use super::paper::paper_score;
use super::sweep::{SweepManifest, SweepRun, dataset_name};
use crate::plots::{Curve, plot_curves};
use crate::run::RunError;
use crate::run::rollout::EvalResult;
use crate::run::saved_eval::read_saved_evaluation;
use crate::run::train::TrainSummary;

/// Which evaluation of each run a report counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Evaluation {
    /// The one the run logged while it trained (its last, or the one at the step asked for).
    Training,
    /// The one over this many episodes that `peerrl eval --save` kept for the checkpoint at
    /// that step.
    Saved(usize),
}

impl Evaluation {
    /// The evaluation of the run in `dir` at `step` that this counts: the one the run logged
    /// there, or the one kept for its checkpoint there; `Ok(None)` when there is none.
    fn at(self, dir: &Path, step: u64) -> Result<Option<EvalResult>, RunError> {
        match self {
            Evaluation::Training => logged_evaluation(dir, step),
            Evaluation::Saved(episodes) => {
                Ok(read_saved_evaluation(dir, step, episodes)?.map(|saved| saved.result))
            }
        }
    }

    /// What a table's scores are, for its footnote: the final ones, or those at `at_step`.
    fn describe(self, at_step: Option<u64>) -> String {
        match (self, at_step) {
            (Evaluation::Training, None) => {
                "the last evaluation of each run while it trained".to_string()
            }
            (Evaluation::Training, Some(step)) => {
                format!("the evaluation each run logged at step {step}")
            }
            (Evaluation::Saved(episodes), None) => {
                format!("each run's final policy evaluated again over {episodes} episodes")
            }
            (Evaluation::Saved(episodes), Some(step)) => {
                format!("each run's policy at step {step} evaluated again over {episodes} episodes")
            }
        }
    }
}

/// The evaluation the run in `dir` logged at `step` (its `eval.csv` row), if it logged one
/// there; the episodes' own returns are not logged, so `returns` is empty.
fn logged_evaluation(dir: &Path, step: u64) -> Result<Option<EvalResult>, RunError> {
    let path = dir.join("eval.csv");
    if !path.exists() {
        return Ok(None);
    }
    let (columns, rows) = crate::run::run_dir::read_csv(&path)?;
    let column = |name: &str| columns.iter().position(|c| c == name);
    let at = column("step").and_then(|c| rows.iter().find(|r| r[c] == step as f64));
    let (Some(row), Some(ret), Some(success)) = (at, column("mean_return"), column("success_rate"))
    else {
        return Ok(None);
    };
    let value = |name: &str| column(name).map_or(f64::NAN, |c| row[c]);
    Ok(Some(EvalResult {
        mean_return: row[ret],
        std_return: value("std_return"),
        success_rate: row[success],
        mean_length: value("mean_length"),
        returns: Vec::new(),
        normalized_score: column("normalized_score")
            .map(|c| row[c])
            .filter(|v| v.is_finite()),
    }))
}

/// One (dataset, algorithm, settings) cell over its seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportRow {
    /// The dataset.
    pub dataset: String,
    /// The algorithm.
    pub algo: String,
    /// The settings, as `(dotted key, value)` in key order, that differ between this row's runs
    /// and those of another row of the same dataset and algorithm; empty when no other row has
    /// them.
    pub settings: Vec<(String, String)>,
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
    /// The paper's score for this algorithm on this task, if its tables give one.
    pub paper: Option<f64>,
}

/// The rows of a report and the run directories that have not finished.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// One row per (dataset, algorithm, settings).
    pub rows: Vec<ReportRow>,
    /// Run directories with a `config.toml` but no `summary.json` yet (or, at a step, that have
    /// not evaluated there).
    pub unfinished: Vec<PathBuf>,
    /// Run directories with no saved evaluation of the kind asked for.
    pub unevaluated: Vec<PathBuf>,
}

/// Mean and population standard deviation.
fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

impl ReportRow {
    /// The algorithm and the settings that set the row apart: `td3-bc (td3.alpha=2.5)`.
    pub fn label(&self) -> String {
        with_settings(&self.algo, &self.settings)
    }
}

/// `name (key=value, ...)`, or `name` alone for no settings.
fn with_settings(name: &str, settings: &[(String, String)]) -> String {
    if settings.is_empty() {
        return name.to_string();
    }
    let named: Vec<String> = settings.iter().map(|(k, v)| format!("{k}={v}")).collect();
    format!("{name} ({})", named.join(", "))
}

/// Settings as `(dotted key, value)` pairs, in key order.
type NamedSettings = Vec<(String, String)>;

/// `items` in groups of equal settings, in the order each group's settings first appear.
fn split_by_settings<T>(
    items: impl IntoIterator<Item = (NamedSettings, T)>,
) -> Vec<(NamedSettings, Vec<T>)> {
    let mut groups: Vec<(NamedSettings, Vec<T>)> = Vec::new();
    for (settings, item) in items {
        match groups.iter_mut().find(|(named, _)| *named == settings) {
            Some((_, members)) => members.push(item),
            None => groups.push((settings, vec![item])),
        }
    }
    groups
}

/// A run's resolved settings by dotted key (`td3.alpha`), values as TOML writes them (strings
/// unquoted), its seed left out: what must agree for two runs to be pooled.
type Settings = BTreeMap<String, String>;

/// The settings of a TOML table, flattened to dotted keys, without `seed`.
fn settings_of(table: &toml::Table) -> Settings {
    fn flatten(prefix: &str, table: &toml::Table, out: &mut Settings) {
        for (key, value) in table {
            let key = format!("{prefix}{key}");
            match value {
                toml::Value::Table(inner) => flatten(&format!("{key}."), inner, out),
                toml::Value::String(text) => {
                    out.insert(key, text.clone());
                }
                other => {
                    out.insert(key, other.to_string());
                }
            }
        }
    }
    let mut settings = Settings::new();
    flatten("", table, &mut settings);
    settings.remove("seed");
    settings
}

/// The settings of the run in `dir`, from its `config.toml`.
fn read_settings(dir: &Path) -> Result<Settings, RunError> {
    let path = dir.join("config.toml");
    let text = fs::read_to_string(&path).map_err(|e| RunError::io(&path, e))?;
    let table: toml::Table =
        toml::from_str(&text).map_err(|e| RunError::Config(format!("{}: {e}", path.display())))?;
    Ok(settings_of(&table))
}

/// The settings of a resolved configuration, as [`read_settings`] reads them from a file.
fn config_settings(config: &crate::run::TrainConfig) -> Result<Settings, RunError> {
    let text = config.to_toml()?;
    let table: toml::Table = toml::from_str(&text).map_err(|e| RunError::Config(e.to_string()))?;
    Ok(settings_of(&table))
}

/// The keys whose values are not the same in all of `runs` (a key some lack counts as
/// differing), in key order.
fn differing_keys<'a>(runs: impl Iterator<Item = &'a Settings> + Clone) -> Vec<String> {
    let mut keys: Vec<&String> = runs.clone().flat_map(|s| s.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|key| {
            let mut values = runs.clone().map(|s| s.get(*key));
            let first = values.next().flatten();
            values.any(|value| value != first)
        })
        .cloned()
        .collect()
}

/// `keys` with their values in `settings` (`(unset)` where it has none).
fn settings_named(keys: &[String], settings: &Settings) -> NamedSettings {
    keys.iter()
        .map(|key| {
            let value = settings.get(key).map_or("(unset)", String::as_str);
            (key.clone(), value.to_string())
        })
        .collect()
}

/// Orders two rows' settings value by value, numbers as numbers (500 before 2000).
fn compare_settings(a: &[(String, String)], b: &[(String, String)]) -> std::cmp::Ordering {
    for ((_, x), (_, y)) in a.iter().zip(b) {
        let order = match (x.parse::<f64>(), y.parse::<f64>()) {
            (Ok(x), Ok(y)) => x.total_cmp(&y),
            _ => x.cmp(y),
        };
        if order.is_ne() {
            return order;
        }
    }
    a.len().cmp(&b.len())
}

/// Refuses a group holding two runs with one seed, naming both directories.
fn refuse_repeated_seeds<'a>(
    runs: impl Iterator<Item = (u64, &'a Path)>,
    what: &str,
) -> Result<(), RunError> {
    let mut seen: BTreeMap<u64, &Path> = BTreeMap::new();
    for (seed, dir) in runs {
        if let Some(other) = seen.insert(seed, dir) {
            return Err(RunError::Config(format!(
                "{} and {} are runs of {what} with the same settings and the same seed {seed}; \
                 a row counts each seed once, so leave one of them out",
                other.display(),
                dir.display()
            )));
        }
    }
    Ok(())
}

/// One run's evaluation that a report counts.
struct Counted {
    dir: PathBuf,
    settings: Settings,
    dataset: String,
    algo: String,
    seed: u64,
    steps: u64,
    success_rate: f64,
    mean_return: f64,
    normalized_score: Option<f64>,
}

/// Reads `summary.json` and `config.toml` of every run directory and groups them. A directory
/// that is not a run directory at all (neither `summary.json` nor `config.toml`), or a finished
/// one without the `config.toml` its settings are compared by, is an error.
pub fn summarize(run_dirs: &[PathBuf], evaluation: Evaluation) -> Result<Report, RunError> {
    let mut counted = Vec::new();
    let mut unfinished = Vec::new();
    let mut unevaluated = Vec::new();
    for dir in run_dirs {
        if !dir.join("summary.json").exists() && dir.join("config.toml").exists() {
            unfinished.push(dir.clone());
            continue;
        }
        let summary = read_summary(dir)?;
        let eval = match evaluation {
            Evaluation::Training => summary.final_eval.clone(),
            Evaluation::Saved(_) => {
                let saved = evaluation.at(dir, summary.steps)?;
                if saved.is_none() {
                    unevaluated.push(dir.clone());
                }
                saved
            }
        };
        if let Some(eval) = &eval {
            let mut settings = read_settings(dir)?;
            // What the run did, should its configured steps have been changed since.
            settings.insert("steps".into(), summary.steps.to_string());
            counted.push(Counted {
                dir: dir.clone(),
                settings,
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
        rows: group(counted)?,
        unfinished,
        unevaluated,
    })
}

/// As [`summarize`], over the evaluation each run logged at `step` (`eval.csv`), or the one
/// saved for its checkpoint at `step`, finished or not; runs that have not evaluated there are
/// the report's `unfinished` (`unevaluated`, for saved evaluations).
pub fn summarize_at_step(
    run_dirs: &[PathBuf],
    step: u64,
    evaluation: Evaluation,
) -> Result<Report, RunError> {
    let mut counted = Vec::new();
    let mut unfinished = Vec::new();
    let mut unevaluated = Vec::new();
    for dir in run_dirs {
        let config = crate::run::TrainConfig::of_run(dir)?;
        let settings = read_settings(dir)?;
        let Some(eval) = evaluation.at(dir, step)? else {
            match evaluation {
                Evaluation::Training => unfinished.push(dir.clone()),
                Evaluation::Saved(_) => unevaluated.push(dir.clone()),
            }
            continue;
        };
        counted.push(Counted {
            dir: dir.clone(),
            settings,
            dataset: config.dataset.clone(),
            algo: config.algo.to_string(),
            seed: config.seed,
            steps: step,
            success_rate: eval.success_rate,
            mean_return: eval.mean_return,
            normalized_score: eval.normalized_score,
        });
    }
    Ok(Report {
        rows: group(counted)?,
        unfinished,
        unevaluated,
    })
}

/// One row per (dataset, algorithm, settings), seeds in order; a (dataset, algorithm)'s rows
/// ordered by the settings that tell them apart.
fn group(counted: Vec<Counted>) -> Result<Vec<ReportRow>, RunError> {
    let mut by_task: BTreeMap<(String, String), Vec<Counted>> = BTreeMap::new();
    for run in counted {
        by_task
            .entry((run.dataset.clone(), run.algo.clone()))
            .or_default()
            .push(run);
    }
    let mut rows = Vec::new();
    for ((dataset, algo), task_runs) in by_task {
        let keys: Vec<String> = differing_keys(task_runs.iter().map(|r| &r.settings))
            .into_iter()
            .filter(|key| key != "algo" && key != "dataset")
            .collect();
        let mut groups = split_by_settings(
            task_runs
                .into_iter()
                .map(|run| (settings_named(&keys, &run.settings), run)),
        );
        groups.sort_by(|(a, _), (b, _)| compare_settings(a, b));
        for (settings, mut runs) in groups {
            runs.sort_by_key(|r| r.seed);
            let label = with_settings(&format!("{algo} on {dataset}"), &settings);
            refuse_repeated_seeds(runs.iter().map(|r| (r.seed, r.dir.as_path())), &label)?;
            let successes: Vec<f64> = runs.iter().map(|r| r.success_rate).collect();
            let returns: Vec<f64> = runs.iter().map(|r| r.mean_return).collect();
            let scores: Vec<f64> = runs.iter().filter_map(|r| r.normalized_score).collect();
            let (return_mean, return_std) = mean_std(&returns);
            rows.push(ReportRow {
                dataset: dataset.clone(),
                algo: algo.clone(),
                settings,
                seeds: runs.iter().map(|r| r.seed).collect(),
                steps: runs.iter().map(|r| r.steps).max().unwrap_or(0),
                success_mean: mean_std(&successes).0,
                successes,
                return_mean,
                return_std,
                normalized_score: (!scores.is_empty()).then(|| mean_std(&scores)),
                paper: paper_score(&dataset_name(&dataset), &algo),
            });
        }
    }
    Ok(rows)
}

/// The rows as a markdown table; `paper` is the paper's score for the same algorithm and task
/// (on D4RL's dataset of that name, after 1M steps, over 5 seeds), `—` where it gives none.
pub fn to_markdown(rows: &[ReportRow]) -> String {
    let mut out = String::from(
        "| dataset | algorithm | steps | seeds | success rate (mean) | success per seed | return (mean ± std) | normalised score (mean ± std) | paper |\n|---|---|---:|---:|---:|---|---:|---:|---:|\n",
    );
    for r in rows {
        let per_seed: Vec<String> = r.successes.iter().map(|s| format!("{s:.2}")).collect();
        let score = r
            .normalized_score
            .map_or("—".to_string(), |(m, s)| format!("{m:.1} ± {s:.1}"));
        let paper = r.paper.map_or("—".to_string(), |p| format!("{p:.1}"));
        out += &format!(
            "| {} | {} | {} | {} | {:.2} | {} | {:.2} ± {:.2} | {score} | {paper} |\n",
            r.dataset,
            r.label(),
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

/// Which number a sweep table shows for a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScoreKind {
    /// The D4RL-normalised score (every run of the dataset has one).
    Normalized,
    /// The mean evaluation return (the dataset's task has no reference returns).
    Return,
}

impl ScoreKind {
    /// The `eval.csv` column holding it.
    fn column(self) -> &'static str {
        match self {
            ScoreKind::Normalized => "normalized_score",
            ScoreKind::Return => "mean_return",
        }
    }

    /// Its name in tables and plots.
    pub fn label(self) -> &'static str {
        match self {
            ScoreKind::Normalized => "normalised score",
            ScoreKind::Return => "return",
        }
    }
}

/// One cell of a sweep's table: a dataset and an algorithm (with its variant and grid point),
/// over the seeds that finished.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepCell {
    /// The dataset's name.
    pub dataset: String,
    /// The algorithm, variant and grid point.
    pub cell: String,
    /// What `scores` are.
    pub kind: ScoreKind,
    /// The seeds that finished, in order.
    pub seeds: Vec<u64>,
    /// Gradient steps (the largest, if they differ).
    pub steps: u64,
    /// The final score of each finished seed, in seed order.
    pub scores: Vec<f64>,
    /// Mean over seeds.
    pub mean: f64,
    /// Population std over seeds.
    pub std: f64,
    /// Interquartile mean over seeds (see [`interquartile_mean`]).
    pub iqm: f64,
    /// Mean wall-clock seconds of a whole run.
    pub seconds: f64,
    /// Mean gradient steps per second.
    pub steps_per_second: f64,
    /// The CPUs its runs trained on, each once in first-seen order (see [`CellCpus`]).
    pub cpus: CellCpus,
    /// Mean seconds spent building the peer index, for PIC algorithms.
    pub peer_index_seconds: Option<f64>,
    /// The paper's score for this algorithm on this task, if its tables give one.
    pub paper: Option<f64>,
    /// Q against the data's returns at the last logged step of the cell's runs, where their
    /// `train.csv` logs them.
    pub q: QDiagnosis,
}

/// The CPUs a cell's runs trained on, from their summaries' `cpus`; timings compare only
/// within one CPU.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CellCpus {
    /// Each CPU recorded, once, in first-seen order.
    pub recorded: Vec<String>,
    /// Runs whose summaries predate the record and name none.
    pub unrecorded_runs: usize,
}

impl CellCpus {
    /// Gathers the CPUs of `summaries`.
    pub fn of(summaries: &[&TrainSummary]) -> Self {
        let named = summaries
            .iter()
            .flat_map(|s| s.cpus.iter().map(String::as_str));
        Self {
            recorded: first_seen(named).into_iter().map(String::from).collect(),
            unrecorded_runs: summaries.iter().filter(|s| s.cpus.is_empty()).count(),
        }
    }

    /// Whether timings of the two cells are known to come from different CPUs: each names some,
    /// and they are not the one same CPU.
    pub fn differ_from(&self, other: &Self) -> bool {
        let unknown = self.recorded.is_empty() || other.recorded.is_empty();
        let one_same = self.recorded.len() == 1 && self.recorded == other.recorded;
        !unknown && !one_same
    }

    /// The CPUs as a table cell: "AMD EPYC, AVX-512", several joined by "; ", and how many runs
    /// name none.
    pub fn describe(&self) -> String {
        let mut parts = self.recorded.clone();
        if self.unrecorded_runs > 0 {
            parts.push(if parts.is_empty() {
                "not recorded".to_string()
            } else {
                let runs = if self.unrecorded_runs == 1 {
                    "run"
                } else {
                    "runs"
                };
                format!("{} {runs} not recorded", self.unrecorded_runs)
            });
        }
        parts.join("; ")
    }
}

/// Whether the critics overestimate, from the last row of each run's `train.csv`: mean ± std
/// over the runs of Q on the dataset actions (`q_data`), of PIC's Q(s, a*) (`q_a_star`), and the
/// mean of the data's discounted Monte-Carlo return from the same batch states (`mc_return`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QDiagnosis {
    /// The step of the rows read (the earliest, if the runs' last rows differ).
    pub step: Option<u64>,
    /// Q on the dataset actions.
    pub q_data: Option<(f64, f64)>,
    /// PIC's Q(s, a*).
    pub q_a_star: Option<(f64, f64)>,
    /// The data's discounted return to go from the batch states.
    pub mc_return: Option<f64>,
}

impl QDiagnosis {
    /// Reads the row at `at_step` (or the last row) of `train.csv` of each of `run_dirs`; a
    /// column some runs lack is left out, and so is everything when a run has no such row.
    fn read(run_dirs: &[&Path], at_step: Option<u64>) -> Result<Self, RunError> {
        let mut last_rows = Vec::new();
        for dir in run_dirs {
            let path = dir.join("train.csv");
            if !path.exists() {
                return Ok(Self::default());
            }
            let (columns, rows) = crate::run::run_dir::read_csv(&path)?;
            let step_column = columns.iter().position(|c| c == "step");
            let row = match (at_step, step_column) {
                (None, _) => rows.last(),
                (Some(step), Some(c)) => rows.iter().find(|r| r[c] == step as f64),
                (Some(_), None) => None,
            };
            let Some(row) = row else {
                return Ok(Self::default());
            };
            last_rows.push((columns, row.clone()));
        }
        let column = |name: &str| -> Option<Vec<f64>> {
            last_rows
                .iter()
                .map(|(columns, row)| {
                    let at = columns.iter().position(|c| c == name)?;
                    Some(row[at]).filter(|v| v.is_finite())
                })
                .collect()
        };
        Ok(Self {
            step: column("step").and_then(|steps| steps.into_iter().map(|s| s as u64).min()),
            // SAC-N, EDAC and EPIC runs logged it as `q_mean` before it took the others' name.
            q_data: column("q_data")
                .or_else(|| column("q_mean"))
                .map(|v| mean_std(&v)),
            q_a_star: column("q_a_star").map(|v| mean_std(&v)),
            mc_return: column("mc_return").map(|v| mean_std(&v).0),
        })
    }
}

/// A sweep's cells, in the manifest's order, and its runs not finished yet.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepReport {
    /// The sweep's name.
    pub name: String,
    /// One per (dataset, cell) with at least one finished run.
    pub cells: Vec<SweepCell>,
    /// The evaluation the cells' scores are.
    pub evaluation: Evaluation,
    /// The step the scores were taken at, if not each run's last.
    pub at_step: Option<u64>,
    /// Run directories without a `summary.json` yet.
    pub unfinished: Vec<PathBuf>,
    /// Finished run directories with no saved evaluation of the kind asked for.
    pub unevaluated: Vec<PathBuf>,
}

/// The interquartile mean of rliable (Agarwal et al. 2021): the mean of what remains after
/// ⌊n/4⌋ values are cut from each end of the sorted values (SciPy's `trim_mean(x, 0.25)`), so
/// 3 seeds give their mean and 5 seeds the mean of the middle three.
pub fn interquartile_mean(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    mean_std(&sorted[cut..sorted.len() - cut]).0
}

/// The runs of one cell of a sweep's table.
struct CellRuns<'a> {
    dataset: String,
    /// The cell's label: the manifest's cell, and the settings that set it apart if any.
    label: String,
    runs: Vec<&'a SweepRun>,
}

/// A sweep's runs by dataset and cell, in the manifest's order. Runs of one cell normally
/// differ in their seed only; a cell whose runs differ in another setting (a hand-edited
/// manifest, two variants of one name) is split, each part's label naming the settings that
/// set it apart, so no cell pools runs that differ. Two runs of one part with the same seed
/// are an error.
fn sweep_cells(manifest: &SweepManifest) -> Result<Vec<CellRuns<'_>>, RunError> {
    let mut order: Vec<(&str, &str)> = Vec::new();
    for run in &manifest.runs {
        let key = (run.dataset.as_str(), run.cell.as_str());
        if !order.contains(&key) {
            order.push(key);
        }
    }
    let mut cells = Vec::new();
    for (dataset, cell) in order {
        let runs: Vec<&SweepRun> = manifest
            .runs
            .iter()
            .filter(|r| r.dataset == dataset && r.cell == cell)
            .collect();
        let settings = runs
            .iter()
            .map(|run| config_settings(&run.config))
            .collect::<Result<Vec<_>, _>>()?;
        let keys = differing_keys(settings.iter());
        let parts = split_by_settings(
            runs.into_iter()
                .zip(&settings)
                .map(|(run, settings)| (settings_named(&keys, settings), run)),
        );
        for (named, runs) in parts {
            let label = with_settings(cell, &named);
            refuse_repeated_seeds(
                runs.iter().map(|r| (r.seed, r.dir.as_path())),
                &format!("{label} on {dataset}"),
            )?;
            cells.push(CellRuns {
                dataset: dataset.to_string(),
                label,
                runs,
            });
        }
    }
    Ok(cells)
}

/// The final evaluation of every finished run of a sweep (its last while it trained, or the
/// one saved for its final checkpoint), grouped into cells as `sweep_cells` groups them; with
/// `at_step`, the evaluation every run made at that step instead, finished or not (a cell's
/// training time is then unknown: NaN).
pub fn summarize_sweep(
    manifest: &SweepManifest,
    evaluation: Evaluation,
    at_step: Option<u64>,
) -> Result<SweepReport, RunError> {
    let mut finished: Vec<(&SweepRun, TrainSummary)> = Vec::new();
    let mut unfinished = Vec::new();
    let mut unevaluated = Vec::new();
    for run in &manifest.runs {
        if let Some(step) = at_step {
            match evaluation.at(&run.dir, step)? {
                Some(eval) => finished.push((run, summary_at_step(run, step, eval))),
                None => match evaluation {
                    Evaluation::Training => unfinished.push(run.dir.clone()),
                    Evaluation::Saved(_) => unevaluated.push(run.dir.clone()),
                },
            }
            continue;
        }
        if run.dir.join("summary.json").exists() {
            let mut summary = read_summary(&run.dir)?;
            if let Evaluation::Saved(_) = evaluation {
                summary.final_eval = evaluation.at(&run.dir, summary.steps)?;
                if summary.final_eval.is_none() {
                    unevaluated.push(run.dir.clone());
                }
            }
            finished.push((run, summary));
        } else {
            unfinished.push(run.dir.clone());
        }
    }
    let kind_of = |dataset: &str| {
        let mut evals = finished
            .iter()
            .filter(|(run, _)| run.dataset == dataset)
            .filter_map(|(_, summary)| summary.final_eval.as_ref());
        if evals.all(|eval| eval.normalized_score.is_some()) {
            ScoreKind::Normalized
        } else {
            ScoreKind::Return
        }
    };
    let mut cells = Vec::new();
    for members in sweep_cells(manifest)? {
        let (dataset, cell) = (members.dataset, members.label);
        let kind = kind_of(&dataset);
        let mut runs: Vec<&(&SweepRun, TrainSummary)> = finished
            .iter()
            .filter(|(run, s)| {
                members.runs.iter().any(|m| m.index == run.index) && s.final_eval.is_some()
            })
            .collect();
        if runs.is_empty() {
            continue;
        }
        runs.sort_by_key(|(run, _)| run.seed);
        let scores: Vec<f64> = runs
            .iter()
            .filter_map(|(_, s)| s.final_eval.as_ref())
            .map(|eval| match kind {
                ScoreKind::Normalized => eval.normalized_score.unwrap_or(f64::NAN),
                ScoreKind::Return => eval.mean_return,
            })
            .collect();
        let (mean, std) = mean_std(&scores);
        let summaries: Vec<&TrainSummary> = runs.iter().map(|(_, s)| s).collect();
        let average = |f: &dyn Fn(&TrainSummary) -> f64| {
            mean_std(&summaries.iter().map(|s| f(s)).collect::<Vec<_>>()).0
        };
        let peer: Vec<f64> = summaries
            .iter()
            .filter_map(|s| s.peer_index_seconds)
            .collect();
        cells.push(SweepCell {
            cell,
            kind,
            seeds: runs.iter().map(|(run, _)| run.seed).collect(),
            steps: summaries.iter().map(|s| s.steps).max().unwrap_or(0),
            iqm: interquartile_mean(&scores),
            scores,
            mean,
            std,
            seconds: average(&|s| s.seconds),
            steps_per_second: average(&|s| s.steps_per_second),
            cpus: CellCpus::of(&summaries),
            peer_index_seconds: (!peer.is_empty()).then(|| mean_std(&peer).0),
            paper: match kind {
                ScoreKind::Normalized => paper_score(&dataset, &summaries[0].algo),
                ScoreKind::Return => None,
            },
            q: QDiagnosis::read(
                &runs
                    .iter()
                    .map(|(run, _)| run.dir.as_path())
                    .collect::<Vec<_>>(),
                at_step,
            )?,
            dataset,
        });
    }
    Ok(SweepReport {
        name: manifest.name.clone(),
        cells,
        evaluation,
        at_step,
        unfinished,
        unevaluated,
    })
}

/// What a report needs of a run at `step`, finished or not: that step's evaluation, and no
/// timing (the run's own is known only once it has finished).
fn summary_at_step(run: &SweepRun, step: u64, eval: EvalResult) -> TrainSummary {
    TrainSummary {
        algo: run.config.algo.as_str().to_string(),
        dataset: run.config.dataset.clone(),
        env: run.config.env.clone(),
        seed: run.seed,
        steps: step,
        seconds: f64::NAN,
        steps_per_second: f64::NAN,
        cpus: Vec::new(),
        peer_index_seconds: None,
        mean_candidates: None,
        final_eval: Some(eval),
        checkpoint: PathBuf::new(),
        resumed_at_step: None,
    }
}

/// Distinct values in first-seen order.
fn first_seen<'a>(values: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut seen: Vec<&str> = Vec::new();
    for value in values {
        if !seen.contains(&value) {
            seen.push(value);
        }
    }
    seen
}

/// A sweep's final scores in the layout of the paper's Table 1: one row per dataset, one
/// column per algorithm (with variant and grid point), `mean ± std` over seeds with the IQM in
/// brackets and the paper's score for the algorithm and task where it gives one; a cell no run
/// of which finished is `—`.
pub fn sweep_to_markdown(report: &SweepReport) -> String {
    let datasets = first_seen(report.cells.iter().map(|c| c.dataset.as_str()));
    let columns = first_seen(report.cells.iter().map(|c| c.cell.as_str()));
    let mut out = format!("| dataset (score) | {} |\n|---|", columns.join(" | "));
    out += &"---:|".repeat(columns.len());
    out.push('\n');
    for dataset in datasets {
        let kind = report
            .cells
            .iter()
            .find(|c| c.dataset == dataset)
            .map_or(ScoreKind::Return, |c| c.kind);
        out += &format!("| {dataset} ({}) |", kind.label());
        for column in &columns {
            let entry = report
                .cells
                .iter()
                .find(|c| c.dataset == dataset && c.cell == *column)
                .map_or("—".to_string(), |c| {
                    let paper = c.paper.map_or(String::new(), |p| format!("; paper {p:.1}"));
                    format!(
                        "{:.1} ± {:.1} [{:.1}] ({}{paper})",
                        c.mean,
                        c.std,
                        c.iqm,
                        seed_count(c.seeds.len())
                    )
                });
            out += &format!(" {entry} |");
        }
        out.push('\n');
    }
    out += &format!(
        "\nmean ± std over seeds [IQM] of {}; steps: ",
        report.evaluation.describe(report.at_step)
    );
    let steps: Vec<String> = report.cells.iter().map(|c| c.steps.to_string()).collect();
    out += &first_seen(steps.iter().map(String::as_str)).join(", ");
    out.push('\n');
    if report.cells.iter().any(|c| c.paper.is_some()) {
        out += "paper: the paper's Tables 1–3 and 6 (D4RL's dataset of the task's name, 1M steps, 5 seeds)\n";
    }
    out
}

/// Each cell's Q against the data's returns at its runs' last logged step ([`QDiagnosis`]):
/// Q above the discounted return of the data's own trajectories is overestimation, since the
/// policy should not be credited with more than the data earned where it acts like the data.
pub fn q_to_markdown(report: &SweepReport) -> String {
    let mut out = String::from(
        "| dataset | algorithm | runs | step | Q on data actions | Q(s, a*) | data's MC return | Q on data / MC return |\n|---|---|---:|---:|---:|---:|---:|---:|\n",
    );
    let pair =
        |v: Option<(f64, f64)>| v.map_or("—".to_string(), |(m, s)| format!("{m:.1} ± {s:.1}"));
    for c in &report.cells {
        let q = &c.q;
        let ratio = match (q.q_data, q.mc_return) {
            (Some((data, _)), Some(mc)) if mc != 0.0 => format!("{:.2}", data / mc),
            _ => "—".to_string(),
        };
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {ratio} |\n",
            c.dataset,
            c.cell,
            c.seeds.len(),
            q.step.map_or("—".to_string(), |s| s.to_string()),
            pair(q.q_data),
            pair(q.q_a_star),
            q.mc_return.map_or("—".to_string(), |m| format!("{m:.1}")),
        );
    }
    out
}

/// Training time per cell beside its score (the paper's Fig. 11), from the runs' own summaries,
/// with the CPUs they ran on; "× TD3+BC" is the time per gradient step over that of the
/// dataset's `td3-bc` cell, if the sweep has one and the two did not run on different CPUs.
pub fn timing_to_markdown(report: &SweepReport) -> String {
    let mut out = String::from(
        "| dataset | algorithm | runs | steps | wall-clock per run (s) | steps/s | × TD3+BC per step | peer index (s) | score | CPU |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---|\n",
    );
    let mut mixed = false;
    for c in &report.cells {
        let peer = c
            .peer_index_seconds
            .map_or("—".to_string(), |s| format!("{s:.2}"));
        let relative = match report
            .cells
            .iter()
            .find(|r| r.dataset == c.dataset && r.cell == "td3-bc")
        {
            Some(r) if r.cpus.differ_from(&c.cpus) => {
                mixed = true;
                "—".to_string()
            }
            Some(r) => format!("{:.2}", r.steps_per_second / c.steps_per_second),
            None => "—".to_string(),
        };
        out += &format!(
            "| {} | {} | {} | {} | {:.1} | {:.0} | {relative} | {peer} | {:.1} | {} |\n",
            c.dataset,
            c.cell,
            c.seeds.len(),
            c.steps,
            c.seconds,
            c.steps_per_second,
            c.mean,
            c.cpus.describe()
        );
    }
    if mixed {
        out += "\n× TD3+BC is left out where the two cells ran on different CPUs\n";
    }
    out
}

/// Draws each dataset's training curves, one line per cell with a mean ± std band over its
/// seeds (the paper's Fig. 16), into `PLOTS/<dataset>.png` (a sweep's are in
/// `SWEEP_DIR/plots`), and, where the runs log Q on the dataset actions, each cell's Q beside
/// the data's discounted Monte-Carlo return into `PLOTS/<dataset>-q.png`. A cell's curve is, at
/// each step, the mean over the runs that logged it, so a run still going counts up to where it
/// is, and the legend says where the count falls ("2 seeds to 15000, then 1").
pub fn plot_sweep_curves(
    manifest: &SweepManifest,
    report: &SweepReport,
    plots: &Path,
) -> Result<Vec<PathBuf>, RunError> {
    let cells = sweep_cells(manifest)?;
    fs::create_dir_all(plots).map_err(|e| RunError::io(plots, e))?;
    let mut written = Vec::new();
    for dataset in first_seen(manifest.runs.iter().map(|r| r.dataset.as_str())) {
        let kind = report
            .cells
            .iter()
            .find(|c| c.dataset == dataset)
            .map_or(ScoreKind::Return, |c| c.kind);
        let members: Vec<&CellRuns> = cells.iter().filter(|c| c.dataset == dataset).collect();
        let mut scores = Vec::new();
        let mut q = Vec::new();
        let mut mc_return = None;
        for cell in &members {
            scores.extend(cell_curve(cell, "eval.csv", &[kind.column()], &cell.label)?);
            q.extend(cell_curve(
                cell,
                "train.csv",
                &["q_data", "q_mean"],
                &cell.label,
            )?);
            // The data's return is the same whichever cell's batches measured it: the longest
            // curve of it is drawn.
            let mc = cell_curve(cell, "train.csv", &["mc_return"], "data's MC return")?;
            if mc.as_ref().map(|c| c.points.len())
                > mc_return.as_ref().map(|c: &Curve| c.points.len())
            {
                mc_return = mc;
            }
        }
        if !scores.is_empty() {
            let path = plots.join(format!("{dataset}.png"));
            plot_curves(
                &path,
                &format!("{} on {dataset}: mean ± std over seeds", report.name),
                "gradient step",
                kind.label(),
                &scores,
            )?;
            written.push(path);
        }
        if !q.is_empty() {
            // The runs measure one quantity of the data, so their number is not its legend's.
            q.extend(mc_return.map(|curve| Curve {
                label: "data's MC return".to_string(),
                ..curve
            }));
            let path = plots.join(format!("{dataset}-q.png"));
            plot_curves(
                &path,
                &format!("Q on the dataset actions on {dataset}: mean ± std over seeds"),
                "gradient step",
                "value",
                &q,
            )?;
            written.push(path);
        }
    }
    Ok(written)
}

/// One cell's curve of the first of `columns` its runs' `file` logs: at each step all of them
/// logged, the mean with a ± std band over the runs; `None` when no run logged it.
fn cell_curve(
    cell: &CellRuns<'_>,
    file: &str,
    columns: &[&str],
    label: &str,
) -> Result<Option<Curve>, RunError> {
    let mut per_run: Vec<BTreeMap<u64, f64>> = Vec::new();
    for run in &cell.runs {
        let path = run.dir.join(file);
        if !path.exists() {
            continue;
        }
        let (names, rows) = crate::run::run_dir::read_csv(&path)?;
        let position = |name: &str| names.iter().position(|c| c == name);
        let (Some(step), Some(value)) = (
            position("step"),
            columns.iter().find_map(|column| position(column)),
        ) else {
            continue;
        };
        per_run.push(rows.iter().map(|r| (r[step] as u64, r[value])).collect());
    }
    let steps: BTreeSet<u64> = per_run.iter().flat_map(|run| run.keys().copied()).collect();
    let mut points = Vec::new();
    let mut band = Vec::new();
    for step in steps {
        let values: Vec<f64> = per_run
            .iter()
            .filter_map(|run| run.get(&step).copied())
            .collect();
        if values.iter().all(|x| x.is_finite()) {
            let (mean, std) = mean_std(&values);
            points.push((step as f64, mean));
            band.push((step as f64, mean - std, mean + std));
        }
    }
    Ok((!points.is_empty()).then(|| Curve {
        label: format!("{label} ({})", seeds_along(&per_run)),
        points,
        band: Some(band),
    }))
}

/// How many runs a curve averages, and where that falls as runs still going end: "3 seeds",
/// or "2 seeds to 15000, then 1".
fn seeds_along(per_run: &[BTreeMap<u64, f64>]) -> String {
    let mut ends: Vec<u64> = per_run
        .iter()
        .filter_map(|run| run.keys().next_back().copied())
        .collect();
    ends.sort_unstable();
    let mut parts = Vec::new();
    let mut counted = 0;
    while counted < ends.len() {
        let end = ends[counted];
        let left = ends.len() - counted;
        counted += ends[counted..].iter().take_while(|&&e| e == end).count();
        parts.push(if counted < ends.len() {
            format!("{} to {end}", seed_count(left))
        } else if parts.is_empty() {
            seed_count(left)
        } else {
            format!("then {left}")
        });
    }
    parts.join(", ")
}

pub(super) fn read_summary(dir: &Path) -> Result<TrainSummary, RunError> {
    let path = dir.join("summary.json");
    let text = std::fs::read(&path).map_err(|e| RunError::io(&path, e))?;
    serde_json::from_slice(&text).map_err(|e| RunError::Config(format!("{}: {e}", path.display())))
}

/// "1 seed", "3 seeds".
fn seed_count(n: usize) -> String {
    if n == 1 {
        "1 seed".to_string()
    } else {
        format!("{n} seeds")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::TrainConfig;
    use crate::run::train::{TrainOptions, train};

    /// A cell's curve averages, at each step, the runs that logged it: a run still going
    /// counts up to its last row, the finished ones on to theirs, and the legend says so.
    #[test]
    fn a_cell_curve_averages_the_runs_that_reached_each_step() {
        let dir = tempfile::tempdir().unwrap();
        let rows = [
            "step,normalized_score\n5000,10\n10000,20\n15000,30\n",
            "step,normalized_score\n5000,12\n10000,22\n",
            "step,normalized_score\n5000,14\n",
        ];
        let runs: Vec<SweepRun> = rows
            .iter()
            .enumerate()
            .map(|(seed, csv)| {
                let run_dir = dir.path().join(format!("s{seed}"));
                fs::create_dir_all(&run_dir).unwrap();
                fs::write(run_dir.join("eval.csv"), csv).unwrap();
                SweepRun {
                    index: seed,
                    dataset: "d".to_string(),
                    cell: "c".to_string(),
                    seed: seed as u64,
                    dir: run_dir,
                    config: TrainConfig::default(),
                }
            })
            .collect();
        let cell = CellRuns {
            dataset: "d".to_string(),
            label: "c".to_string(),
            runs: runs.iter().collect(),
        };
        let curve = cell_curve(&cell, "eval.csv", &["normalized_score"], "c")
            .unwrap()
            .unwrap();
        assert_eq!(
            curve.points,
            [(5000.0, 12.0), (10000.0, 21.0), (15000.0, 30.0)]
        );
        let band = curve.band.unwrap();
        assert_eq!(band[1], (10000.0, 20.0, 22.0));
        assert_eq!(band[2], (15000.0, 30.0, 30.0));
        assert_eq!(curve.label, "c (3 seeds to 5000, 2 seeds to 10000, then 1)");
    }

    #[test]
    fn seeds_along_names_where_the_count_falls() {
        let ending_at = |ends: &[u64]| -> Vec<BTreeMap<u64, f64>> {
            ends.iter()
                .map(|&e| BTreeMap::from([(0, 0.0), (e, 0.0)]))
                .collect()
        };
        assert_eq!(seeds_along(&ending_at(&[300, 300, 300])), "3 seeds");
        assert_eq!(seeds_along(&ending_at(&[300])), "1 seed");
        assert_eq!(seeds_along(&ending_at(&[300, 15])), "2 seeds to 15, then 1");
        assert_eq!(
            seeds_along(&ending_at(&[300, 15, 15, 300])),
            "4 seeds to 15, then 2"
        );
    }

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
        train(&config, &out, &TrainOptions::quiet()).unwrap();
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

        let last = summarize(&runs, Evaluation::Training).unwrap();
        assert_eq!(last.unfinished, [runs[2].clone()]);
        assert_eq!(last.rows.len(), 1);
        let row = &last.rows[0];
        assert_eq!(
            (row.algo.as_str(), row.seeds.as_slice(), row.steps),
            ("td3-bc", &[0, 1][..], 60)
        );

        let halfway = summarize_at_step(&runs, 30, Evaluation::Training).unwrap();
        assert!(halfway.unfinished.is_empty(), "every run evaluated at 30");
        assert_eq!(halfway.rows.len(), 2);
        let (columns, rows) = crate::run::run_dir::read_csv(&runs[1].join("eval.csv")).unwrap();
        let ret = columns.iter().position(|c| c == "mean_return").unwrap();
        let td3_bc = halfway.rows.iter().find(|r| r.algo == "td3-bc").unwrap();
        assert_eq!(td3_bc.steps, 30);
        let seed1 = crate::run::run_dir::read_csv(&runs[0].join("eval.csv"))
            .unwrap()
            .1;
        assert_eq!(td3_bc.return_mean, (rows[0][ret] + seed1[0][ret]) / 2.0);

        let beyond = summarize_at_step(&runs, 45, Evaluation::Training).unwrap();
        assert_eq!((beyond.rows.len(), beyond.unfinished.len()), (0, 3));
    }

    /// A counted run of td3-bc on lineworld-easy in `dir`, with `settings` over the common ones.
    fn counted(dir: &str, seed: u64, mean_return: f64, settings: &[(&str, &str)]) -> Counted {
        let mut all = Settings::from([
            ("algo".to_string(), "td3-bc".to_string()),
            ("dataset".to_string(), "lineworld-easy".to_string()),
            ("steps".to_string(), "500".to_string()),
            ("td3.alpha".to_string(), "2.5".to_string()),
        ]);
        for (key, value) in settings {
            all.insert(key.to_string(), value.to_string());
        }
        Counted {
            dir: PathBuf::from(dir),
            steps: all["steps"].parse().unwrap(),
            settings: all,
            dataset: "lineworld-easy".into(),
            algo: "td3-bc".into(),
            seed,
            success_rate: 0.0,
            mean_return,
            normalized_score: None,
        }
    }

    #[test]
    fn runs_that_differ_in_a_setting_are_rows_apart_that_name_it() {
        let rows = group(vec![
            counted("a", 0, 1.0, &[("steps", "2000")]),
            counted("b", 0, 2.0, &[]),
            counted("c", 1, 4.0, &[("steps", "2000")]),
            counted("d", 0, 8.0, &[("td3.alpha", "1.0")]),
        ])
        .unwrap();
        let found: Vec<(String, Vec<u64>, u64, f64)> = rows
            .iter()
            .map(|r| (r.label(), r.seeds.clone(), r.steps, r.return_mean))
            .collect();
        assert_eq!(
            found,
            [
                (
                    "td3-bc (steps=500, td3.alpha=1.0)".to_string(),
                    vec![0],
                    500,
                    8.0
                ),
                (
                    "td3-bc (steps=500, td3.alpha=2.5)".to_string(),
                    vec![0],
                    500,
                    2.0
                ),
                (
                    "td3-bc (steps=2000, td3.alpha=2.5)".to_string(),
                    vec![0, 1],
                    2000,
                    2.5
                ),
            ]
        );
        let table = to_markdown(&rows);
        assert!(
            table.contains("| lineworld-easy | td3-bc (steps=2000, td3.alpha=2.5) | 2000 | 2 |"),
            "{table}"
        );
    }

    #[test]
    fn runs_that_differ_only_in_their_seed_share_a_row_named_by_the_algorithm() {
        let rows = group(vec![counted("a", 3, 1.0, &[]), counted("b", 1, 3.0, &[])]).unwrap();
        assert_eq!(rows.len(), 1);
        assert_eq!(
            (rows[0].label(), rows[0].seeds.clone()),
            ("td3-bc".into(), vec![1, 3])
        );
        assert!(rows[0].settings.is_empty());
    }

    #[test]
    fn a_setting_one_run_lacks_sets_it_apart() {
        let rows = group(vec![
            counted("a", 0, 1.0, &[("env", "lineworld")]),
            counted("b", 0, 3.0, &[]),
        ])
        .unwrap();
        let labels: Vec<String> = rows.iter().map(ReportRow::label).collect();
        assert_eq!(labels, ["td3-bc (env=(unset))", "td3-bc (env=lineworld)"]);
    }

    #[test]
    fn two_runs_of_one_row_with_one_seed_are_an_error_naming_both() {
        let error = group(vec![
            counted("runs/first", 0, 1.0, &[]),
            counted("runs/other", 1, 1.0, &[("steps", "9")]),
            counted("runs/again", 0, 2.0, &[]),
        ])
        .unwrap_err();
        assert_eq!(
            error.to_string(),
            "configuration: runs/first and runs/again are runs of td3-bc on lineworld-easy (steps=500) with the \
             same settings and the same seed 0; a row counts each seed once, so leave one of \
             them out"
        );
    }

    #[test]
    fn a_sweep_cell_whose_runs_differ_is_split_and_a_repeated_seed_refused() {
        use crate::experiments::sweep::SweepPlan;
        let plan: SweepPlan = toml::from_str(
            r#"
            algos = ["td3-bc"]
            datasets = ["lineworld-easy"]
            seeds = [0, 1, 2]
            steps = 40
        "#,
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let mut manifest = plan.expand(Some(dir.path())).unwrap();
        let labels = |manifest: &SweepManifest| -> Vec<(String, Vec<u64>)> {
            sweep_cells(manifest)
                .unwrap()
                .into_iter()
                .map(|cell| (cell.label, cell.runs.iter().map(|r| r.seed).collect()))
                .collect()
        };
        assert_eq!(labels(&manifest), [("td3-bc".to_string(), vec![0, 1, 2])]);

        manifest.runs[1].config.steps = 20;
        assert_eq!(
            labels(&manifest),
            [
                ("td3-bc (steps=40)".to_string(), vec![0, 2]),
                ("td3-bc (steps=20)".to_string(), vec![1])
            ]
        );

        manifest.runs[2].seed = 0;
        manifest.runs[2].config.seed = 0;
        let error = summarize_sweep(&manifest, Evaluation::Training, None)
            .unwrap_err()
            .to_string();
        assert!(
            error.contains("are runs of td3-bc (steps=40) on lineworld-easy with the same settings and the same seed 0"),
            "{error}"
        );
        let dirs = [&manifest.runs[0].dir, &manifest.runs[2].dir];
        assert!(
            dirs.iter()
                .all(|d| error.contains(&d.display().to_string())),
            "{error}"
        );
    }

    #[test]
    fn the_paper_s_score_stands_beside_a_task_it_reports_on_and_a_dash_elsewhere() {
        let row = |dataset: &str, algo: &str| ReportRow {
            dataset: dataset.to_string(),
            algo: algo.to_string(),
            settings: Vec::new(),
            seeds: vec![0],
            steps: 10,
            success_mean: 0.0,
            successes: vec![0.0],
            return_mean: 1.0,
            return_std: 0.0,
            normalized_score: Some((50.0, 1.0)),
            paper: paper_score(&dataset_name(dataset), algo),
        };
        let rows = [
            row("runs/datasets/hopper-medium.hdf5", "pic-td3"),
            row("walker2d-medium-v2", "td3-bc"),
        ];
        let table = to_markdown(&rows);
        assert!(table.contains("| 50.0 ± 1.0 | 100.7 |\n"), "{table}");
        assert!(table.contains("| 50.0 ± 1.0 | — |\n"), "{table}");

        let cell = |dataset: &str, paper| SweepCell {
            dataset: dataset.to_string(),
            cell: "epic".to_string(),
            kind: ScoreKind::Normalized,
            seeds: vec![0, 1],
            steps: 10,
            scores: vec![60.0, 62.0],
            mean: 61.0,
            std: 1.0,
            iqm: 61.0,
            seconds: 1.0,
            steps_per_second: 10.0,
            cpus: CellCpus::default(),
            peer_index_seconds: None,
            paper,
            q: QDiagnosis::default(),
        };
        let report = SweepReport {
            name: "s".to_string(),
            cells: vec![
                cell(
                    "halfcheetah-medium",
                    paper_score("halfcheetah-medium", "epic"),
                ),
                cell("walker2d-medium", None),
            ],
            evaluation: Evaluation::Saved(100),
            at_step: None,
            unfinished: Vec::new(),
            unevaluated: Vec::new(),
        };
        let table = sweep_to_markdown(&report);
        assert!(
            table.contains("| halfcheetah-medium (normalised score) | 61.0 ± 1.0 [61.0] (2 seeds; paper 68.9) |"),
            "{table}"
        );
        assert!(
            table.contains("| walker2d-medium (normalised score) | 61.0 ± 1.0 [61.0] (2 seeds) |"),
            "{table}"
        );
        assert!(
            table.contains("each run's final policy evaluated again over 100 episodes"),
            "{table}"
        );
        assert!(
            table.contains("paper: the paper's Tables 1–3 and 6"),
            "{table}"
        );
    }

    #[test]
    fn interquartile_mean_cuts_a_quarter_of_the_seeds_from_each_end() {
        assert_eq!(interquartile_mean(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(interquartile_mean(&[100.0, 1.0, 2.0, 3.0, -50.0]), 2.0);
        assert_eq!(interquartile_mean(&[8.0, 1.0, 2.0, 4.0]), 3.0);
        assert_eq!(interquartile_mean(&[5.0]), 5.0);
    }

    #[test]
    fn timing_compares_a_cell_with_td3_bc_only_where_they_ran_on_one_cpu() {
        let cpus = |recorded: &[&str], unrecorded_runs| CellCpus {
            recorded: recorded.iter().map(|c| c.to_string()).collect(),
            unrecorded_runs,
        };
        let cell = |name: &str, steps_per_second, cpus| SweepCell {
            dataset: "halfcheetah-medium".to_string(),
            cell: name.to_string(),
            kind: ScoreKind::Normalized,
            seeds: vec![0],
            steps: 10,
            scores: vec![40.0],
            mean: 40.0,
            std: 0.0,
            iqm: 40.0,
            seconds: 1.0,
            steps_per_second,
            cpus,
            peer_index_seconds: None,
            paper: None,
            q: QDiagnosis::default(),
        };
        let report = |cells| SweepReport {
            name: "s".to_string(),
            cells,
            evaluation: Evaluation::Saved(100),
            at_step: None,
            unfinished: Vec::new(),
            unevaluated: Vec::new(),
        };
        let row = |timing: &str, name: &str| {
            timing
                .lines()
                .find(|l| l.starts_with(&format!("| halfcheetah-medium | {name} |")))
                .unwrap()
                .to_string()
        };
        let zen = "AMD EPYC, AVX-512";
        let timing = timing_to_markdown(&report(vec![
            cell("td3-bc", 200.0, cpus(&[zen], 0)),
            cell("edac", 20.0, cpus(&[zen], 0)),
            cell("iql", 100.0, cpus(&[], 3)),
        ]));
        assert!(
            row(&timing, "edac").ends_with("| 10.00 | — | 40.0 | AMD EPYC, AVX-512 |"),
            "{timing}"
        );
        assert!(
            row(&timing, "iql").ends_with("| 2.00 | — | 40.0 | not recorded |"),
            "{timing}"
        );
        assert!(!timing.contains("different CPUs"), "{timing}");

        let timing = timing_to_markdown(&report(vec![
            cell("td3-bc", 200.0, cpus(&[zen], 1)),
            cell("epic", 20.0, cpus(&["AMD EPYC, AVX2"], 0)),
            cell("pic-td3", 100.0, cpus(&["AMD EPYC, AVX2", zen], 0)),
        ]));
        assert!(
            row(&timing, "td3-bc")
                .ends_with("| 1.00 | — | 40.0 | AMD EPYC, AVX-512; 1 run not recorded |"),
            "{timing}"
        );
        assert!(row(&timing, "epic").contains("| 20 | — | — |"), "{timing}");
        assert!(
            row(&timing, "pic-td3")
                .ends_with("| — | — | 40.0 | AMD EPYC, AVX2; AMD EPYC, AVX-512 |"),
            "{timing}"
        );
        assert!(
            timing.ends_with("× TD3+BC is left out where the two cells ran on different CPUs\n"),
            "{timing}"
        );
    }

    #[test]
    fn seed_counts_read_as_english() {
        assert_eq!(seed_count(1), "1 seed");
        assert_eq!(seed_count(3), "3 seeds");
    }

    #[test]
    fn a_sweep_report_is_a_table_1_layout_with_iqm_timing_and_curves() {
        use crate::experiments::sweep::{SweepPlan, run_sweep};
        let dir = tempfile::tempdir().unwrap();
        let plan: SweepPlan = toml::from_str(
            r#"
            name = "tiny"
            algos = ["td3-bc", "pic-td3"]
            datasets = ["lineworld-easy", "lineworld-hard"]
            seeds = [0, 1]
            steps = 40
            set = ["batch_size=16", "eval_every=20", "eval_episodes=1", "td3.hidden=[8,8]"]
        "#,
        )
        .unwrap();
        let manifest = plan.expand(Some(dir.path())).unwrap();
        let mut partial = manifest.clone();
        partial
            .runs
            .retain(|r| !(r.dataset == "lineworld-hard" && r.cell == "pic-td3"));
        assert!(run_sweep(&partial, 2, 1, &|_| {}).failed.is_empty());

        let report = summarize_sweep(&manifest, Evaluation::Training, None).unwrap();
        assert_eq!(report.unfinished.len(), 2);
        let cells: Vec<(&str, &str)> = report
            .cells
            .iter()
            .map(|c| (c.dataset.as_str(), c.cell.as_str()))
            .collect();
        assert_eq!(
            cells,
            [
                ("lineworld-easy", "td3-bc"),
                ("lineworld-easy", "pic-td3"),
                ("lineworld-hard", "td3-bc")
            ]
        );
        let easy = &report.cells[1];
        assert_eq!(
            (easy.kind, easy.seeds.as_slice(), easy.steps),
            (ScoreKind::Return, &[0, 1][..], 40)
        );
        let returns: Vec<f64> = manifest.runs[2..4]
            .iter()
            .map(|r| {
                read_summary(&r.dir)
                    .unwrap()
                    .final_eval
                    .unwrap()
                    .mean_return
            })
            .collect();
        assert_eq!(easy.scores, returns);
        assert_eq!(easy.mean, (returns[0] + returns[1]) / 2.0);
        assert!(easy.peer_index_seconds.is_some() && report.cells[0].peer_index_seconds.is_none());

        let table = sweep_to_markdown(&report);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines[0], "| dataset (score) | td3-bc | pic-td3 |");
        assert!(
            lines[2].starts_with("| lineworld-easy (return) | "),
            "{table}"
        );
        assert!(lines[3].ends_with("(2 seeds) | — |"), "{table}");
        let timing = timing_to_markdown(&report);
        assert_eq!(timing.lines().count(), 2 + 3, "{timing}");
        let td3_bc_row = timing.lines().nth(2).unwrap();
        assert!(
            td3_bc_row.starts_with("| lineworld-easy | td3-bc | 2 | 40 |"),
            "{timing}"
        );
        assert!(td3_bc_row.contains("| 1.00 | — |"), "{timing}");
        assert!(
            td3_bc_row.ends_with(&format!("| {} |", crate::run::machine::cpu())),
            "{timing}"
        );
        assert!(!timing.contains("different CPUs"), "{timing}");

        let plots = plot_sweep_curves(&manifest, &report, &manifest.out.join("plots")).unwrap();
        assert_eq!(
            plots,
            [
                dir.path().join("plots/lineworld-easy.png"),
                dir.path().join("plots/lineworld-easy-q.png"),
                dir.path().join("plots/lineworld-hard.png"),
                dir.path().join("plots/lineworld-hard-q.png")
            ]
        );
        assert!(plots.iter().all(|p| fs::metadata(p).unwrap().len() > 1000));
    }
}
