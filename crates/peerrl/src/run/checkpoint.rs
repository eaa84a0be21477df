//! Checkpoints: an algorithm's tensors in safetensors, beside a JSON sidecar holding what is
//! needed to rebuild it (algorithm, resolved configuration, normaliser, step, seed, counters);
//! and a checkpoint read back as an agent ([`load_agent`]), checked against the environment it
//! is sent to act in ([`make_env_for_agent`]).
//!
//! Both files are written to a temporary name in the same directory, synced, and renamed into
//! place, so a run killed mid-write never leaves a half-written checkpoint under the final name.
//! A checkpoint of an offline run also carries what resuming needs beyond the algorithm: the
//! random generators' states and the metric window not yet logged ([`ResumeState`]).
//!
//! The sidecar records the SHA-256 of the tensor file, and [`load`] — the one function every
//! reader of a checkpoint goes through — refuses a tensor file whose bytes no longer hash to it,
//! naming the file: a damaged disk or copy, or another file put in its place, even of the same
//! size, is never taken for the weights that were written. SHA-256 rather than a CRC: any
//! `sha256sum` checks it by hand too, and no change to the tensor file keeps its hash, where a
//! CRC can be matched by a change made to match it. A sidecar from before the checksum was
//! recorded loads unverified; [`on_unverified_load`] lets the caller warn about it.

use std::collections::BTreeMap;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::algos::Algorithm;
use crate::data::Normalizer;
use crate::envs::{self, Env};
use crate::hex::lower_hex;
use crate::rng::Rng;

use super::config::build_algorithm;
use super::{RunError, TrainConfig};

/// The version tag of the sidecar format.
pub const FORMAT: &str = "peerrl-checkpoint-1";

/// The JSON sidecar of a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sidecar {
    /// Always [`FORMAT`].
    pub format: String,
    /// The algorithm's name.
    pub algorithm: String,
    /// Gradient steps done when it was written.
    pub step: u64,
    /// The run's seed.
    pub seed: u64,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The environment evaluations ran in.
    pub env: Option<String>,
    /// The state normaliser, applied to observations before the policy sees them.
    pub normalizer: Normalizer,
    /// The resolved configuration.
    pub config: TrainConfig,
    /// Integer counters of the training state.
    pub counters: BTreeMap<String, u64>,
    /// The safetensors file beside this sidecar.
    pub tensors: String,
    /// The SHA-256 of that file, in lowercase hex as `sha256sum` prints it; `None` in sidecars
    /// written before it was recorded, whose tensors load unverified.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tensors_sha256: Option<String>,
    /// What an offline run needs to continue exactly where it stopped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub resume: Option<ResumeState>,
}

/// The training loop's own state at a checkpoint, beside the algorithm's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ResumeState {
    /// The generator that draws the mini-batches.
    pub batch_rng: Rng,
    /// The generator of the noise the updates draw.
    pub noise_rng: Rng,
    /// Sum and count of each metric since the last logged row.
    pub log_window: Vec<WindowSum>,
    /// Seconds spent in updates so far (for the run's steps/s).
    pub update_seconds: f64,
    /// Wall-clock seconds of the run so far, over every process that trained it (0 in
    /// checkpoints written before it was kept, whose runs then count only their last process).
    #[serde(default)]
    pub seconds: f64,
    /// The CPUs of the processes that trained the run so far ([`super::machine::cpu`]), each
    /// once, in the order they came (empty in checkpoints written before they were kept).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub cpus: Vec<String>,
    /// Whether the run wrote this checkpoint off its schedule because it was asked to stop
    /// (`control.rs`); the resumed run removes it once it has written a newer one.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub stopped_early: bool,
    /// PIC's a* for the probe states at the last log row (`a_star_probe.rs`); empty without
    /// PIC.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub a_star_probe: Vec<u32>,
}

/// The running sum of one metric over the steps since the last log row.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowSum {
    /// The metric.
    pub name: String,
    /// Sum of its values.
    pub sum: f64,
    /// Number of values summed.
    pub count: u64,
}

/// A checkpoint read back from disk.
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// Its sidecar.
    pub sidecar: Sidecar,
    /// Its tensors by name.
    pub tensors: BTreeMap<String, Vec<f32>>,
}

impl Checkpoint {
    /// Restores `algorithm` from these tensors and counters.
    ///
    /// Every tensor `algorithm` has must be present with its size: a checkpoint of another
    /// algorithm or of other network sizes is refused, naming the first tensor that differs.
    pub fn restore_into(&self, algorithm: &mut dyn Algorithm, path: &Path) -> Result<(), RunError> {
        let bad = |reason: String| RunError::Checkpoint {
            path: path.to_path_buf(),
            reason,
        };
        let expected = algorithm.tensors();
        if let Some(missing) = expected
            .iter()
            .find(|t| !self.tensors.contains_key(&t.name))
        {
            return Err(bad(format!(
                "has no tensor `{}`, which {} needs; was it written by another algorithm?",
                missing.name,
                algorithm.name()
            )));
        }
        for tensor in &expected {
            let found = self.tensors[&tensor.name].len();
            if found != tensor.values.len() {
                return Err(bad(format!(
                    "tensor `{}` holds {found} values, but the configured network needs {}; was \
                     it written with other network sizes or dimensions?",
                    tensor.name,
                    tensor.values.len()
                )));
            }
        }
        algorithm
            .load(&|name| self.tensors.get(name).cloned(), &|name| {
                self.sidecar.counters.get(name).copied()
            })
            .map_err(|e| bad(e.to_string()))
    }
}

/// What a run knows about itself besides the algorithm's state.
pub struct RunInfo<'a> {
    /// The resolved configuration.
    pub config: &'a TrainConfig,
    /// The normaliser.
    pub normalizer: &'a Normalizer,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The evaluation environment.
    pub env: Option<&'a str>,
}

/// Writes `algorithm` at `step` into `dir` as `step_<step>.safetensors` + `step_<step>.json` and
/// returns the sidecar's path.
///
/// A tensor holding NaN or an infinity is refused as [`RunError::Diverged`] before anything is
/// written, so the checkpoints already on disk stay the last good ones.
pub fn save(
    dir: &Path,
    step: u64,
    algorithm: &dyn Algorithm,
    info: &RunInfo,
    resume: Option<ResumeState>,
) -> Result<PathBuf, RunError> {
    let tensors = algorithm.tensors();
    for tensor in &tensors {
        if let Some(&value) = tensor.values.iter().find(|v| !v.is_finite()) {
            return Err(RunError::Diverged {
                step,
                term: format!("weight tensor `{}`", tensor.name),
                value: f64::from(value),
            });
        }
    }
    fs::create_dir_all(dir).map_err(|e| RunError::io(dir, e))?;
    let stem = format!("step_{step:09}");
    let tensors_name = format!("{stem}.safetensors");
    let bytes: Vec<(String, Vec<u8>, usize)> = tensors
        .iter()
        .map(|t| {
            let raw = t.values.iter().flat_map(|v| v.to_le_bytes()).collect();
            (t.name.clone(), raw, t.values.len())
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(name, raw, len)| {
            TensorView::new(Dtype::F32, vec![*len], raw)
                .map(|view| (name.clone(), view))
                .map_err(|e| RunError::Checkpoint {
                    path: dir.join(&tensors_name),
                    reason: e.to_string(),
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let encoded =
        safetensors::tensor::serialize(views, None).map_err(|e| RunError::Checkpoint {
            path: dir.join(&tensors_name),
            reason: e.to_string(),
        })?;
    write_atomically(&dir.join(&tensors_name), &encoded)?;
    let tensors_sha256 = Some(sha256_hex(&encoded));

    let sidecar = Sidecar {
        format: FORMAT.to_string(),
        algorithm: algorithm.name().to_string(),
        step,
        seed: info.config.seed,
        obs_dim: info.obs_dim,
        act_dim: info.act_dim,
        env: info.env.map(str::to_string),
        normalizer: info.normalizer.clone(),
        config: info.config.clone(),
        counters: algorithm.counters().into_iter().collect(),
        tensors: tensors_name,
        tensors_sha256,
        resume,
    };
    let sidecar_path = dir.join(format!("{stem}.json"));
    let json = serde_json::to_vec_pretty(&sidecar).map_err(|e| RunError::Checkpoint {
        path: sidecar_path.clone(),
        reason: e.to_string(),
    })?;
    write_atomically(&sidecar_path, &json)?;
    Ok(sidecar_path)
}

/// Reads a checkpoint from its sidecar path, or from a run directory (its newest checkpoint).
///
/// The tensor file must hash to the sidecar's `tensors_sha256`; one that does not is refused
/// as [`RunError::Checkpoint`] naming it. A sidecar without a checksum loads unverified, and
/// the hook set with [`on_unverified_load`] hears of its tensor file.
pub fn load(path: &Path) -> Result<(PathBuf, Checkpoint), RunError> {
    let sidecar_path = if path.is_dir() {
        newest(path)?
    } else {
        path.to_path_buf()
    };
    let bad = |reason: String| RunError::Checkpoint {
        path: sidecar_path.clone(),
        reason,
    };
    let text = fs::read(&sidecar_path).map_err(|e| RunError::io(&sidecar_path, e))?;
    let sidecar: Sidecar = serde_json::from_slice(&text)
        .map_err(|e| bad(format!("not a peerrl checkpoint sidecar: {e}")))?;
    if sidecar.format != FORMAT {
        return Err(bad(format!(
            "format `{}`, expected `{FORMAT}`",
            sidecar.format
        )));
    }
    let tensors_path = sidecar_path.with_file_name(&sidecar.tensors);
    let raw = fs::read(&tensors_path).map_err(|e| RunError::io(&tensors_path, e))?;
    match &sidecar.tensors_sha256 {
        Some(recorded) => {
            let found = sha256_hex(&raw);
            if found != *recorded {
                return Err(RunError::Checkpoint {
                    path: tensors_path,
                    reason: format!(
                        "its SHA-256 is {found}, not the {recorded} that {} recorded: the \
                         file has changed since it was written (a damaged disk or copy, or \
                         another file put in its place)",
                        sidecar_path.display()
                    ),
                });
            }
        }
        None => report_unverified(&tensors_path),
    }
    let file = SafeTensors::deserialize(&raw).map_err(|e| RunError::Checkpoint {
        path: tensors_path.clone(),
        reason: e.to_string(),
    })?;
    let mut tensors = BTreeMap::new();
    for (name, view) in file.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(RunError::Checkpoint {
                path: tensors_path,
                reason: format!("tensor `{name}` is {:?}, expected F32", view.dtype()),
            });
        }
        let values = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        tensors.insert(name, values);
    }
    Ok((sidecar_path, Checkpoint { sidecar, tensors }))
}

/// `bytes`' SHA-256 in lowercase hex.
fn sha256_hex(bytes: &[u8]) -> String {
    lower_hex(&Sha256::digest(bytes))
}

/// What hears of checkpoints loaded without a checksum to verify.
static UNVERIFIED_HOOK: OnceLock<fn(&Path)> = OnceLock::new();
/// The tensor files the hook has heard of, so that it hears of each once.
static UNVERIFIED_SEEN: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// Sets the function that hears, once per file, of each tensor file [`load`] reads without a
/// checksum to verify it against (a sidecar written before checksums were recorded); the CLI
/// warns. The first hook set stays; without one, such files load silently.
pub fn on_unverified_load(hook: fn(&Path)) {
    let _ = UNVERIFIED_HOOK.set(hook);
}

fn report_unverified(tensors_path: &Path) {
    let Some(hook) = UNVERIFIED_HOOK.get() else {
        return;
    };
    let mut seen = UNVERIFIED_SEEN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if !seen.iter().any(|p| p == tensors_path) {
        seen.push(tensors_path.to_path_buf());
        hook(tensors_path);
    }
}

/// The folder holding a run's checkpoints: `dir/checkpoints` when it exists, else `dir`.
fn checkpoint_folder(dir: &Path) -> PathBuf {
    if dir.join("checkpoints").is_dir() {
        dir.join("checkpoints")
    } else {
        dir.to_path_buf()
    }
}

/// The checkpoint sidecars (`step_*.json`) directly in `folder`, oldest step first.
fn sidecars(folder: &Path) -> Result<Vec<PathBuf>, RunError> {
    let entries = fs::read_dir(folder).map_err(|e| RunError::io(folder, e))?;
    let mut found: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "json")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step_"))
        })
        .collect();
    // The step is zero-padded, so name order is step order.
    found.sort();
    Ok(found)
}

/// Every checkpoint sidecar of a run directory (or its `checkpoints/` folder), oldest step
/// first; a sidecar path names just itself.
pub fn all(path: &Path) -> Result<Vec<PathBuf>, RunError> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let folder = checkpoint_folder(path);
    let found = sidecars(&folder)?;
    if found.is_empty() {
        return Err(RunError::Checkpoint {
            path: folder,
            reason: "no checkpoint (step_*.json) in this directory".to_string(),
        });
    }
    Ok(found)
}

/// The step a checkpoint sidecar's name (`step_000030000.json`) gives.
pub fn step_of(sidecar: &Path) -> Option<u64> {
    sidecar
        .file_stem()?
        .to_str()?
        .strip_prefix("step_")?
        .parse()
        .ok()
}

/// The newest checkpoint sidecar in a run directory (or its `checkpoints/` folder).
pub fn newest(dir: &Path) -> Result<PathBuf, RunError> {
    let folder = checkpoint_folder(dir);
    sidecars(&folder)?
        .pop()
        .ok_or_else(|| RunError::Checkpoint {
            path: folder,
            reason: "no checkpoint (step_*.json) in this directory".to_string(),
        })
}

/// The newest checkpoint of a run directory that reads back whole, and why each newer one was
/// passed over (a truncated or garbled file, e.g. from a machine that lost power mid-write).
pub fn newest_valid(dir: &Path) -> Result<(PathBuf, Checkpoint, Vec<RunError>), RunError> {
    let folder = checkpoint_folder(dir);
    let mut skipped = Vec::new();
    for sidecar in sidecars(&folder)?.into_iter().rev() {
        match load(&sidecar) {
            Ok((path, checkpoint)) => return Ok((path, checkpoint, skipped)),
            Err(e) => skipped.push(e),
        }
    }
    Err(RunError::Checkpoint {
        path: folder,
        reason: match skipped.first() {
            Some(newest) => format!("no checkpoint reads back whole; the newest: {newest}"),
            None => "no checkpoint (step_*.json) in this directory".to_string(),
        },
    })
}

/// Deletes all but the newest `keep` checkpoints in `folder` (none when `keep` is 0).
pub fn prune(folder: &Path, keep: usize) -> Result<(), RunError> {
    if keep == 0 {
        return Ok(());
    }
    let all = sidecars(folder)?;
    for sidecar in &all[..all.len().saturating_sub(keep)] {
        remove(sidecar)?;
    }
    Ok(())
}

/// Deletes the checkpoint of `sidecar`: the sidecar and its tensors (either may be gone).
pub fn remove(sidecar: &Path) -> Result<(), RunError> {
    let tensors = sidecar.with_extension("safetensors");
    for file in [sidecar, &tensors] {
        match fs::remove_file(file) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(RunError::io(file, e));
            }
            _ => {}
        }
    }
    Ok(())
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomically(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    write_atomically_through(&path.with_file_name(tmp_name), path, bytes)
}

/// Writes `bytes` to `path` through the temporary file `tmp`, in the same directory, and a
/// rename.
pub(crate) fn write_atomically_through(
    tmp: &Path,
    path: &Path,
    bytes: &[u8],
) -> Result<(), RunError> {
    let mut file = fs::File::create(tmp).map_err(|e| RunError::io(tmp, e))?;
    file.write_all(bytes).map_err(|e| RunError::io(tmp, e))?;
    file.sync_all().map_err(|e| RunError::io(tmp, e))?;
    fs::rename(tmp, path).map_err(|e| RunError::io(path, e))?;
    // The rename is durable only once the directory entry is.
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::File::open(parent)
            .and_then(|d| d.sync_all())
            .map_err(|e| RunError::io(parent, e))?;
    }
    Ok(())
}

/// A trained agent read back from a checkpoint.
pub struct LoadedAgent {
    /// The sidecar path it was read from.
    pub path: PathBuf,
    /// Its sidecar.
    pub sidecar: Sidecar,
    /// The restored algorithm.
    pub algorithm: Box<dyn Algorithm>,
}

impl LoadedAgent {
    /// The normaliser the agent was trained with.
    pub fn normalizer(&self) -> &Normalizer {
        &self.sidecar.normalizer
    }

    /// The agent's label in pictures: algorithm and seed.
    pub fn label(&self) -> String {
        format!("{} (seed {})", self.sidecar.algorithm, self.sidecar.seed)
    }
}

/// Loads a checkpoint sidecar, or the newest checkpoint of a run directory.
pub fn load_agent(path: &Path) -> Result<LoadedAgent, RunError> {
    let (path, checkpoint) = load(path)?;
    let sidecar = checkpoint.sidecar.clone();
    let mut algorithm = build_algorithm(
        &sidecar.config,
        sidecar.obs_dim,
        sidecar.act_dim,
        None,
        None,
    )?;
    checkpoint.restore_into(algorithm.as_mut(), &path)?;
    Ok(LoadedAgent {
        path,
        sidecar,
        algorithm,
    })
}

/// Makes the environment `env` for the agent of the checkpoint `path` (its `sidecar`), after
/// checking that the agent acts in it: observations and actions of the sizes it was trained on.
pub fn make_env_for_agent(
    path: &Path,
    sidecar: &Sidecar,
    env: &str,
) -> Result<Box<dyn Env>, RunError> {
    let made = envs::make_env(env)?;
    let (obs_dim, act_dim) = (sidecar.obs_dim, sidecar.act_dim);
    if (obs_dim, act_dim) != (made.obs_dim(), made.act_dim()) {
        return Err(RunError::Checkpoint {
            path: path.to_path_buf(),
            reason: format!(
                "its policy has obs_dim {obs_dim} and act_dim {act_dim}, but environment `{env}` \
                 has obs_dim {} and act_dim {}",
                made.obs_dim(),
                made.act_dim()
            ),
        });
    }
    Ok(made)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Saves a small behaviour-cloning agent at step 3 into `dir`; returns the sidecar path.
    fn save_small_agent(dir: &Path) -> PathBuf {
        save_small_agent_with(dir, None)
    }

    /// [`save_small_agent`] with a resume state in the sidecar.
    fn save_small_agent_with(dir: &Path, resume: Option<ResumeState>) -> PathBuf {
        let config = TrainConfig::resolve(None, &["algo=\"bc\"".into(), "bc.hidden=[4]".into()])
            .expect("a valid config");
        let algorithm = build_algorithm(&config, 1, 1, None, None).expect("builds");
        let normalizer = Normalizer::identity(1);
        let info = RunInfo {
            config: &config,
            normalizer: &normalizer,
            obs_dim: 1,
            act_dim: 1,
            env: Some("lineworld"),
        };
        save(dir, 3, algorithm.as_ref(), &info, resume).expect("saves")
    }

    #[test]
    fn the_sidecar_records_the_tensor_files_sha256() {
        let dir = tempfile::tempdir().expect("temp dir");
        let sidecar_path = save_small_agent(dir.path());
        let (_, checkpoint) = load(&sidecar_path).expect("loads");
        let tensors = fs::read(dir.path().join(&checkpoint.sidecar.tensors)).expect("reads");
        let recorded = checkpoint.sidecar.tensors_sha256.expect("a checksum");
        assert_eq!(recorded, sha256_hex(&tensors));
        assert_eq!(recorded.len(), 64);
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad",
            "the FIPS 180-2 test vector"
        );
    }

    #[test]
    fn a_tensor_file_changed_in_place_is_refused_naming_it() {
        let dir = tempfile::tempdir().expect("temp dir");
        let sidecar_path = save_small_agent(dir.path());
        let tensors_path = dir.path().join("step_000000003.safetensors");
        let mut bytes = fs::read(&tensors_path).expect("reads");
        let size = bytes.len();
        // The last byte is a weight's, so the file still parses as safetensors.
        bytes[size - 1] ^= 0x01;
        fs::write(&tensors_path, &bytes).expect("writes");
        assert_eq!(
            fs::metadata(&tensors_path).expect("exists").len() as usize,
            size
        );
        let message = load(&sidecar_path).unwrap_err().to_string();
        assert!(
            message.starts_with(&format!("checkpoint {}: ", tensors_path.display())),
            "{message}"
        );
        assert!(message.contains("SHA-256"), "{message}");
        assert!(
            newest_valid(dir.path()).is_err(),
            "nothing else to fall back on"
        );
    }

    #[test]
    fn a_sidecar_without_a_checksum_loads_unverified() {
        let dir = tempfile::tempdir().expect("temp dir");
        let sidecar_path = save_small_agent(dir.path());
        let mut json: serde_json::Value =
            serde_json::from_slice(&fs::read(&sidecar_path).expect("reads")).expect("JSON");
        json.as_object_mut()
            .expect("an object")
            .remove("tensors_sha256")
            .expect("had a checksum");
        fs::write(&sidecar_path, json.to_string()).expect("writes");
        let (_, checkpoint) = load(&sidecar_path).expect("an old sidecar still loads");
        assert_eq!(checkpoint.sidecar.tensors_sha256, None);
        assert!(!checkpoint.tensors.is_empty());
    }

    /// docs/checkpoints.md, which lays out the files this module writes.
    const LAYOUT_DOC: &str = include_str!("../../../../docs/checkpoints.md");

    /// The rows `| `name` | cells.. |` of the doc's tables under each heading of `level`
    /// (`"##"`, `"###"`), keyed by the heading.
    fn doc_tables(level: &str) -> Vec<(String, Vec<Vec<String>>)> {
        let mut sections: Vec<(String, Vec<Vec<String>>)> = Vec::new();
        for line in LAYOUT_DOC.lines() {
            if let Some(heading) = line.strip_prefix(level).filter(|h| h.starts_with(' ')) {
                sections.push((heading.trim().to_string(), Vec::new()));
            } else if line.starts_with('#')
                && line.len() - line.trim_start_matches('#').len() < level.len()
            {
                sections.push((String::new(), Vec::new()));
            } else if let (Some(row), Some((_, rows))) =
                (line.strip_prefix("| `"), sections.last_mut())
            {
                let cells = std::iter::once(row.split('`').next().unwrap_or_default().to_string())
                    .chain(row.split('|').skip(1).map(|c| c.trim().to_string()))
                    .collect();
                rows.push(cells);
            }
        }
        sections
    }

    /// What a table row of the doc looks like for one tensor or counter.
    fn doc_row(name: &str, kind: &str, values: &str) -> String {
        format!("| `{name}` | {kind} | {values} |")
    }

    #[test]
    fn docs_checkpoints_md_lists_every_tensor_and_counter_of_every_algorithm() {
        use crate::algos::AlgoName;
        let (obs_dim, act_dim) = (11, 3);
        let sections = doc_tables("###");
        let mut documented = Vec::new();
        for (heading, rows) in &sections {
            let algorithms: Vec<AlgoName> = heading
                .split('`')
                .skip(1)
                .step_by(2)
                .filter_map(|name| name.parse().ok())
                .collect();
            for (position, &algo) in algorithms.iter().enumerate() {
                documented.push(algo);
                let config = TrainConfig::resolve(None, &[format!("algo=\"{algo}\"")])
                    .expect("the defaults resolve");
                let algorithm =
                    build_algorithm(&config, obs_dim, act_dim, None, None).expect("builds");
                let dir = tempfile::tempdir().expect("temp dir");
                let normalizer = Normalizer::identity(obs_dim);
                let info = RunInfo {
                    config: &config,
                    normalizer: &normalizer,
                    obs_dim,
                    act_dim,
                    env: Some("Hopper-v5"),
                };
                let path = save(dir.path(), 1, algorithm.as_ref(), &info, None).expect("saves");
                let (_, checkpoint) = load(&path).expect("reads back");
                // The layout as the doc would write it: sizes are checked for the first
                // algorithm of a heading, names for all.
                let size = |n: usize| {
                    if position == 0 {
                        n.to_string()
                    } else {
                        String::new()
                    }
                };
                let mut actual: Vec<String> = checkpoint
                    .tensors
                    .iter()
                    .map(|(name, values)| doc_row(name, "tensor", &size(values.len())))
                    .chain(
                        checkpoint
                            .sidecar
                            .counters
                            .keys()
                            .map(|name| doc_row(name, "counter", "")),
                    )
                    .collect();
                let mut written: Vec<String> = rows
                    .iter()
                    .map(|cells| {
                        let values = if cells[1] == "tensor" && position == 0 {
                            cells[2].as_str()
                        } else {
                            ""
                        };
                        doc_row(&cells[0], &cells[1], values)
                    })
                    .collect();
                actual.sort();
                written.sort();
                assert_eq!(
                    written,
                    actual,
                    "docs/checkpoints.md, section `{heading}`, differs from what {algo} \
                     saves; its rows should be (name, kind, values for Hopper):\n{}",
                    actual.join("\n")
                );
            }
        }
        for algo in AlgoName::ALL {
            assert!(
                documented.contains(&algo),
                "docs/checkpoints.md has no section naming `{algo}`"
            );
        }
    }

    #[test]
    fn docs_checkpoints_md_lists_every_field_of_the_sidecar() {
        let dir = tempfile::tempdir().expect("temp dir");
        let resume = ResumeState {
            batch_rng: crate::rng::seeded(1),
            noise_rng: crate::rng::seeded(2),
            log_window: vec![WindowSum {
                name: "actor_loss".to_string(),
                sum: 1.0,
                count: 1,
            }],
            update_seconds: 0.5,
            seconds: 0.75,
            cpus: vec!["AMD EPYC, AVX-512".to_string()],
            stopped_early: true,
            a_star_probe: vec![0, 2],
        };
        let path = save_small_agent_with(dir.path(), Some(resume));
        let json: serde_json::Value =
            serde_json::from_slice(&fs::read(path).expect("reads")).expect("JSON");
        let mut actual = Vec::new();
        for (key, value) in json.as_object().expect("an object") {
            actual.push(key.clone());
            if !matches!(key.as_str(), "config" | "counters")
                && let Some(fields) = value.as_object()
            {
                actual.extend(fields.keys().map(|field| format!("{key}.{field}")));
            }
        }
        let sections = doc_tables("##");
        let (_, rows) = sections
            .iter()
            .find(|(heading, _)| heading.starts_with("The sidecar"))
            .expect("a section `## The sidecar`");
        let mut written: Vec<String> = rows.iter().map(|cells| cells[0].clone()).collect();
        actual.sort();
        written.sort();
        assert_eq!(
            written, actual,
            "the sidecar's fields in docs/checkpoints.md"
        );
    }
}
