//! Metric sinks of a run: `train.csv` and `eval.csv` for spreadsheets and plots, and
//! `metrics.jsonl` with every record for programs.

use std::fs::File;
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
