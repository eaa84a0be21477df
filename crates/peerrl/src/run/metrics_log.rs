//! Metric sinks of a run: `train.csv` and `eval.csv` for spreadsheets and plots, and
//! `metrics.jsonl` with every record for programs.

use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::RunError;

/// One CSV file whose columns are fixed by its first row.
struct CsvSink {
    path: PathBuf,
    writer: BufWriter<File>,
    columns: Option<Vec<String>>,
}

impl CsvSink {
    fn create(path: PathBuf) -> Result<Self, RunError> {
        let file = File::create(&path).map_err(|e| RunError::io(&path, e))?;
        Ok(Self {
            path,
            writer: BufWriter::new(file),
            columns: None,
        })
    }

    /// Reopens a sink written by an earlier run for appending, keeping only its rows whose step
    /// (first column) is at most `up_to_step`.
    fn reopen(path: PathBuf, up_to_step: u64) -> Result<Self, RunError> {
        let (writer, header) = keep_lines(&path, |index, line| {
            if index == 0 {
                !line.is_empty()
            } else {
                step_of_csv_row(line).is_some_and(|s| s <= up_to_step)
            }
        })?;
        let columns = header
            .filter(|h| !h.is_empty())
            .map(|h| h.split(',').map(str::to_string).collect());
        Ok(Self {
            path,
            writer,
            columns,
        })
    }

    fn write(&mut self, row: &[(String, f64)]) -> Result<(), RunError> {
        let io = |path: &Path, e| RunError::io(path, e);
        if self.columns.is_none() {
            let names: Vec<String> = row.iter().map(|(n, _)| n.clone()).collect();
            writeln!(self.writer, "{}", names.join(",")).map_err(|e| io(&self.path, e))?;
            self.columns = Some(names);
        }
        let columns = self.columns.as_deref().unwrap_or_default();
        let cells: Vec<String> = columns
            .iter()
            .map(|c| {
                row.iter()
                    .find(|(n, _)| n == c)
                    .map(|(_, v)| v.to_string())
                    .unwrap_or_default()
            })
            .collect();
        writeln!(self.writer, "{}", cells.join(",")).map_err(|e| io(&self.path, e))?;
        self.writer.flush().map_err(|e| io(&self.path, e))
    }
}

/// The metric files of one run directory.
pub struct MetricsLog {
    train: CsvSink,
    eval: CsvSink,
    jsonl_path: PathBuf,
    jsonl: BufWriter<File>,
}

impl MetricsLog {
    /// Creates `train.csv`, `eval.csv` and `metrics.jsonl` in `dir` (replacing old ones).
    pub fn create(dir: &Path) -> Result<Self, RunError> {
        let jsonl_path = dir.join("metrics.jsonl");
        let jsonl = File::create(&jsonl_path).map_err(|e| RunError::io(&jsonl_path, e))?;
        Ok(Self {
            train: CsvSink::create(dir.join("train.csv"))?,
            eval: CsvSink::create(dir.join("eval.csv"))?,
            jsonl_path,
            jsonl: BufWriter::new(jsonl),
        })
    }

    /// Reopens the metric files of `dir` to continue a run from `up_to_step`: records of later
    /// steps, written after the checkpoint being resumed, are dropped.
    pub fn reopen(dir: &Path, up_to_step: u64) -> Result<Self, RunError> {
        let jsonl_path = dir.join("metrics.jsonl");
        let (jsonl, _) = keep_lines(&jsonl_path, |_, line| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v.get("step").and_then(serde_json::Value::as_f64))
                .is_some_and(|s| s <= up_to_step as f64)
        })?;
        Ok(Self {
            train: CsvSink::reopen(dir.join("train.csv"), up_to_step)?,
            eval: CsvSink::reopen(dir.join("eval.csv"), up_to_step)?,
            jsonl_path,
            jsonl,
        })
    }

    /// Appends a training record (`step` first).
    pub fn train(&mut self, row: &[(String, f64)]) -> Result<(), RunError> {
        self.json("train", row)?;
        self.train.write(row)
    }

    /// Appends an evaluation record (`step` first).
    pub fn eval(&mut self, row: &[(String, f64)]) -> Result<(), RunError> {
        self.json("eval", row)?;
        self.eval.write(row)
    }

    fn json(&mut self, kind: &str, row: &[(String, f64)]) -> Result<(), RunError> {
        let mut object = serde_json::Map::new();
        object.insert("kind".into(), kind.into());
        for (name, value) in row {
            object.insert(name.clone(), serde_json::json!(value));
        }
        let line = serde_json::Value::Object(object).to_string();
        writeln!(self.jsonl, "{line}").map_err(|e| RunError::io(&self.jsonl_path, e))?;
        self.jsonl
            .flush()
            .map_err(|e| RunError::io(&self.jsonl_path, e))
    }
}

/// Rewrites `path` with only the lines `keep(index, line)` accepts and opens it for appending;
/// also returns the file's first line as it was.
fn keep_lines(
    path: &Path,
    keep: impl Fn(usize, &str) -> bool,
) -> Result<(BufWriter<File>, Option<String>), RunError> {
    let text = fs::read_to_string(path).map_err(|e| RunError::io(path, e))?;
    let mut kept = String::new();
    for (index, line) in text.lines().enumerate() {
        if keep(index, line) {
            kept.push_str(line);
            kept.push('\n');
        }
    }
    super::checkpoint::write_atomically(path, kept.as_bytes())?;
    let file = OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| RunError::io(path, e))?;
    Ok((
        BufWriter::new(file),
        text.lines().next().map(str::to_string),
    ))
}

/// The step in the first cell of a CSV row, if it parses.
fn step_of_csv_row(line: &str) -> Option<u64> {
    line.split(',')
        .next()?
        .parse::<f64>()
        .ok()
        .map(|s| s as u64)
}

/// Reads a CSV written by [`MetricsLog`] back as (columns, rows).
pub fn read_csv(path: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>), RunError> {
    let text = std::fs::read_to_string(path).map_err(|e| RunError::io(path, e))?;
    let mut lines = text.lines();
    let columns = lines
        .next()
        .map(|h| h.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    let rows = lines
        .map(|l| {
            l.split(',')
                .map(|c| c.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    Ok((columns, rows))
}
