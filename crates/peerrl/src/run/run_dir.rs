//! Where a command may write without losing what a user made: a dataset is never written over
//! an existing file unless asked to (`--force`), and a new run or sweep starts only in a
//! directory that is missing, empty, or one peerrl made for it.
//!
//! A *peerrl run directory* of `train` (of `online`) is one whose `config.toml` reads as a
//! `peerrl train` (`peerrl online`) configuration and whose every other entry is one a run
//! writes into its directory ([`RUN_ENTRIES`], or one of those with the `.tmp` or `.partial`
//! suffix of a write cut short). What happens in such a directory is the run's own rule
//! (`train::refuse_a_run_made_already`, applied once the run holds the directory's lock): a
//! finished or checkpointed run is refused, one stopped before its first checkpoint starts
//! again; a directory holding a `summary.json` or checkpoints is left to that rule. A fine-tuning run starts only in a new or empty
//! directory. Any other non-empty directory — `--out .` in a project, a folder holding a
//! user's own `config.toml` or `train.csv` — is refused before anything is written into it.
//! A *peerrl sweep directory* is one holding a `manifest.json` that reads as a sweep manifest.

use std::fs;
use std::io::ErrorKind;
use std::path::Path;

use super::RunError;
use super::config::{OnlineConfig, TrainConfig};
use super::lock::LOCK_FILE;
use crate::experiments::sweep::{MANIFEST_FILE, SweepManifest};

/// The files and folders a run writes directly into its directory.
const RUN_ENTRIES: [&str; 10] = [
    "config.toml",
    "train.csv",
    "eval.csv",
    "metrics.jsonl",
    "summary.json",
    "checkpoints",
    "resume",
    "plots",
    "replay.hdf5",
    LOCK_FILE,
];

/// Suffixes of files written under a temporary name and renamed into place once complete
/// (`checkpoint::write_atomically`, the HDF5 writer); a kill mid-write leaves them behind.
const PARTIAL_SUFFIXES: [&str; 2] = [".tmp", ".partial"];

/// The command that starts a run, whose directory rules [`refuse_foreign_run_dir`] applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum RunCommand {
    /// `peerrl train` (and a sweep's runs).
    Train,
    /// `peerrl online`.
    Online,
    /// `peerrl finetune`.
    Finetune,
}

impl RunCommand {
    fn name(self) -> &'static str {
        match self {
            RunCommand::Train => "train",
            RunCommand::Online => "online",
            RunCommand::Finetune => "finetune",
        }
    }

    /// Whether `text` is this command's configuration as `config.toml` holds it.
    fn reads_config(self, text: &str) -> bool {
        match self {
            RunCommand::Train => toml::from_str::<TrainConfig>(text).is_ok(),
            RunCommand::Online => toml::from_str::<OnlineConfig>(text).is_ok(),
            RunCommand::Finetune => false,
        }
    }
}

/// Refuses to write a dataset to `path` when something is there already, unless `replace`.
/// A directory is refused either way: `--out` names the file to write.
pub(crate) fn refuse_to_replace(path: &Path, replace: bool) -> Result<(), RunError> {
    if path.is_dir() {
        return Err(RunError::Config(format!(
            "{} is a directory; --out names the dataset file to write",
            path.display()
        )));
    }
    // `symlink_metadata`, so that a link, even a dangling one, counts as there.
    if !replace && fs::symlink_metadata(path).is_ok() {
        return Err(RunError::Config(format!(
            "{} exists already; peerrl does not write over a file: pass --force to replace it, \
             or give another --out",
            path.display()
        )));
    }
    Ok(())
}

/// Refuses to start a new run of `command` in `dir` unless it is missing, empty (but for a
/// stale `run.lock`) or a peerrl run directory of that command that the run's own rule accepts
/// (see the module's doc).
pub(super) fn refuse_foreign_run_dir(dir: &Path, command: RunCommand) -> Result<(), RunError> {
    let Some(mut names) = entry_names(dir)? else {
        return Ok(());
    };
    names.retain(|name| name != LOCK_FILE);
    if names.is_empty() {
        return Ok(());
    }
    let shown = dir.display();
    if command == RunCommand::Finetune {
        return Err(RunError::Config(format!(
            "{shown} is not empty (it holds {}); a fine-tuning run starts in a new or empty \
             directory, so that it overwrites nothing: give another --out",
            quote_some(&names)
        )));
    }
    // Refused by the run's own rule once it holds the lock, whose message says what is there.
    let made_already = dir.join("summary.json").exists()
        || fs::read_dir(dir.join("checkpoints")).is_ok_and(|mut entries| entries.next().is_some());
    if made_already {
        return Ok(());
    }
    let foreign: Vec<String> = names
        .iter()
        .filter(|name| !is_run_entry(name))
        .cloned()
        .collect();
    let config_path = dir.join("config.toml");
    let why = if !foreign.is_empty() {
        format!("it holds {}", quote_some(&foreign))
    } else if !config_path.exists() {
        "it has no config.toml".to_string()
    } else {
        let text = fs::read_to_string(&config_path).map_err(|e| RunError::io(&config_path, e))?;
        if command.reads_config(&text) {
            return Ok(());
        }
        format!(
            "its config.toml is not a `peerrl {}` configuration",
            command.name()
        )
    };
    Err(RunError::Config(format!(
        "{shown} is not empty and is not a peerrl {} run directory ({why}); a run writes \
         config.toml, train.csv, eval.csv and more into its directory and would overwrite what \
         is there: give a new or empty --out",
        command.name()
    )))
}

/// Refuses to write a sweep into `dir` unless it is missing, empty or a peerrl sweep
/// directory (one whose `manifest.json` reads as a sweep manifest).
pub(crate) fn refuse_foreign_sweep_dir(dir: &Path) -> Result<(), RunError> {
    let Some(names) = entry_names(dir)? else {
        return Ok(());
    };
    if names.is_empty() {
        return Ok(());
    }
    let shown = dir.display();
    if !names.iter().any(|name| name == MANIFEST_FILE) {
        return Err(RunError::Config(format!(
            "{shown} is not empty (it holds {}) and is not a peerrl sweep directory (it has no \
             {MANIFEST_FILE}); a sweep writes its manifest and run directories there: give a \
             new or empty --out",
            quote_some(&names)
        )));
    }
    SweepManifest::read(dir).map(drop).map_err(|e| {
        let why = match e {
            RunError::Config(message) => message,
            other => other.to_string(),
        };
        RunError::Config(format!(
            "{shown} is not a peerrl sweep directory ({why}); give a new or empty --out"
        ))
    })
}

/// The names of `dir`'s entries, sorted; `None` when it does not exist.
fn entry_names(dir: &Path) -> Result<Option<Vec<String>>, RunError> {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(RunError::io(dir, e)),
    };
    let mut names = entries
        .map(|entry| {
            entry
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .map_err(|e| RunError::io(dir, e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    names.sort();
    Ok(Some(names))
}

/// Whether `name` is one a run writes into its directory.
fn is_run_entry(name: &str) -> bool {
    let stem = PARTIAL_SUFFIXES
        .iter()
        .find_map(|suffix| name.strip_suffix(suffix))
        .unwrap_or(name);
    RUN_ENTRIES.contains(&stem)
}

/// The first few of `names`, quoted, for a message.
fn quote_some(names: &[String]) -> String {
    const SHOWN: usize = 3;
    let mut text = names
        .iter()
        .take(SHOWN)
        .map(|name| format!("`{name}`"))
        .collect::<Vec<_>>()
        .join(", ");
    if names.len() > SHOWN {
        text += &format!(" and {} more", names.len() - SHOWN);
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_or_empty_directory_takes_any_run() {
        let root = tempfile::tempdir().expect("temp dir");
        let empty = root.path().join("empty");
        fs::create_dir(&empty).expect("mkdir");
        fs::write(empty.join(LOCK_FILE), "1 host\n").expect("a stale lock");
        for command in [RunCommand::Train, RunCommand::Online, RunCommand::Finetune] {
            refuse_foreign_run_dir(&root.path().join("missing"), command).expect("missing");
            refuse_foreign_run_dir(&empty, command).expect("empty but for a lock");
        }
    }

    #[test]
    fn a_directory_with_a_users_files_is_not_a_run_directory() {
        let root = tempfile::tempdir().expect("temp dir");
        let dir = root.path();
        fs::write(dir.join("train.csv"), "my,data\n").expect("writes");
        let message = refuse_foreign_run_dir(dir, RunCommand::Train)
            .unwrap_err()
            .to_string();
        assert!(message.contains("it has no config.toml"), "{message}");

        fs::write(dir.join("config.toml"), "[tool]\nname = \"mine\"\n").expect("writes");
        let message = refuse_foreign_run_dir(dir, RunCommand::Train)
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("its config.toml is not a `peerrl train` configuration"),
            "{message}"
        );

        let peerrl_config = TrainConfig::default().to_toml().expect("TOML");
        fs::write(dir.join("config.toml"), &peerrl_config).expect("writes");
        refuse_foreign_run_dir(dir, RunCommand::Train)
            .expect("a run stopped before its first checkpoint");
        let message = refuse_foreign_run_dir(dir, RunCommand::Online)
            .unwrap_err()
            .to_string();
        assert!(message.contains("`peerrl online`"), "{message}");

        fs::write(dir.join("config.toml.tmp"), &peerrl_config).expect("writes");
        refuse_foreign_run_dir(dir, RunCommand::Train).expect("a write cut short is a run's");
        fs::write(dir.join("notes.md"), "mine").expect("writes");
        let message = refuse_foreign_run_dir(dir, RunCommand::Train)
            .unwrap_err()
            .to_string();
        assert!(message.contains("it holds `notes.md`"), "{message}");
        assert!(message.contains("give a new or empty --out"), "{message}");
    }

    #[test]
    fn a_file_is_replaced_only_when_asked() {
        let root = tempfile::tempdir().expect("temp dir");
        let file = root.path().join("data.hdf5");
        refuse_to_replace(&file, false).expect("nothing there");
        fs::write(&file, "mine").expect("writes");
        let message = refuse_to_replace(&file, false).unwrap_err().to_string();
        assert!(message.contains("--force"), "{message}");
        refuse_to_replace(&file, true).expect("asked to replace");
        let message = refuse_to_replace(root.path(), true)
            .unwrap_err()
            .to_string();
        assert!(message.contains("is a directory"), "{message}");
    }
}
