//! Resume points of the loops that act in an environment (online training, fine-tuning). A
//! resume point is taken at an episode start, where the environment is a function of its reset
//! seed, so it holds everything else: the loop's own state (its generators, counters and log
//! window, as JSON), the algorithm's checkpoint and a replay buffer saved slot by slot, bit for
//! bit. Only the newest is kept; one whose files do not all read back is skipped for the one
//! before it.

use std::fs;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::RunError;
use super::checkpoint::{self, RunInfo};
use crate::algos::Algorithm;
use crate::data::{DatasetParts, ReplayBuffer, SimulatorStates, StateColumn};

/// A resume point read back: the loop state, the algorithm's checkpoint and the buffer.
pub(super) struct ResumePoint<S> {
    pub(super) state: S,
    pub(super) checkpoint_path: PathBuf,
    pub(super) checkpoint: checkpoint::Checkpoint,
    pub(super) buffer: ReplayBuffer,
}

/// The directory of a run's resume points.
pub const RESUME_DIR: &str = "resume";

/// Writes the resume point of `step` into `dir` — the replay buffer, the loop state, then the
/// algorithm's checkpoint, whose sidecar completes it — removes older ones, and returns that
/// sidecar's path.
pub(super) fn save<S: Serialize>(
    dir: &Path,
    step: u64,
    state: &S,
    algorithm: &dyn Algorithm,
    info: &RunInfo<'_>,
    buffer: &ReplayBuffer,
) -> Result<PathBuf, RunError> {
    fs::create_dir_all(dir).map_err(|e| RunError::io(dir, e))?;
    let stem = format!("step_{step:09}");
    checkpoint::write_atomically(
        &dir.join(format!("{stem}.replay.safetensors")),
        &encode_replay(buffer, dir)?,
    )?;
    let json = serde_json::to_vec(state).map_err(|e| RunError::Config(e.to_string()))?;
    checkpoint::write_atomically(&dir.join(format!("{stem}.loop.json")), &json)?;
    let sidecar = checkpoint::save(dir, step, algorithm, info, None)?;
    for entry in fs::read_dir(dir).map_err(|e| RunError::io(dir, e))? {
        let path = entry.map_err(|e| RunError::io(dir, e))?.path();
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default();
        if name.starts_with("step_") && !name.starts_with(&stem) {
            fs::remove_file(&path).map_err(|e| RunError::io(&path, e))?;
        }
    }
    Ok(sidecar)
}

/// Why a run has no resume point.
const NONE_WRITTEN: &str = "resume_every = 0, or the run stopped before its first";

/// The newest resume point in `dir` whose three files read back whole, and the newer ones
/// skipped.
pub(super) fn newest<S: DeserializeOwned>(
    dir: &Path,
) -> Result<(ResumePoint<S>, Vec<PathBuf>), RunError> {
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(RunError::Checkpoint {
                path: dir.to_path_buf(),
                reason: format!("no resume point was written: {NONE_WRITTEN}"),
            });
        }
        Err(e) => return Err(RunError::io(dir, e)),
    };
    let mut stems: Vec<String> = entries
        .filter_map(|entry| {
            let name = entry.ok()?.file_name().into_string().ok()?;
            name.strip_suffix(".loop.json").map(str::to_owned)
        })
        .collect();
    stems.sort_unstable_by(|a, b| b.cmp(a));
    let mut skipped = Vec::new();
    for stem in stems {
        let loop_path = dir.join(format!("{stem}.loop.json"));
        let read = || -> Result<ResumePoint<S>, RunError> {
            let text = fs::read(&loop_path).map_err(|e| RunError::io(&loop_path, e))?;
            let state: S = serde_json::from_slice(&text).map_err(|e| RunError::Checkpoint {
                path: loop_path.clone(),
                reason: format!("not a resume point's loop state: {e}"),
            })?;
            let (checkpoint_path, checkpoint) =
                checkpoint::load(&dir.join(format!("{stem}.json")))?;
            let buffer = decode_replay(&dir.join(format!("{stem}.replay.safetensors")))?;
            Ok(ResumePoint {
                state,
                checkpoint_path,
                checkpoint,
                buffer,
            })
        };
        match read() {
            Ok(point) => return Ok((point, skipped)),
            Err(_) => skipped.push(loop_path),
        }
    }
    Err(RunError::Checkpoint {
        path: dir.to_path_buf(),
        reason: format!(
            "no resume point reads back whole{}; the run cannot be resumed",
            if skipped.is_empty() {
                format!(" (none was written: {NONE_WRITTEN})")
            } else {
                String::new()
            }
        ),
    })
}

/// The buffer's slots, bit for bit, as safetensors; its counters in the metadata.
fn encode_replay(buffer: &ReplayBuffer, dir: &Path) -> Result<Vec<u8>, RunError> {
    let state = buffer.state();
    let rows = state.rows;
    let f32_bytes = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let f64_bytes = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let flags = |v: &[bool]| v.iter().map(|&b| u8::from(b)).collect::<Vec<u8>>();
    let mut tensors: Vec<(&str, Dtype, Vec<u8>, usize)> = vec![
        (
            "observations",
            Dtype::F32,
            f32_bytes(&rows.observations),
            rows.observations.len(),
        ),
        (
            "actions",
            Dtype::F32,
            f32_bytes(&rows.actions),
            rows.actions.len(),
        ),
        (
            "rewards",
            Dtype::F32,
            f32_bytes(&rows.rewards),
            rows.rewards.len(),
        ),
        (
            "next_observations",
            Dtype::F32,
            f32_bytes(&rows.next_observations),
            rows.next_observations.len(),
        ),
        (
            "terminals",
            Dtype::U8,
            flags(&rows.terminals),
            rows.terminals.len(),
        ),
        (
            "timeouts",
            Dtype::U8,
            flags(&rows.timeouts),
            rows.timeouts.len(),
        ),
    ];
    let extra_names: Vec<String> = state
        .physics
        .map(|p| {
            p.extras
                .iter()
                .map(|c| format!("extra:{}", c.name))
                .collect()
        })
        .unwrap_or_default();
    if let Some(physics) = state.physics {
        tensors.push((
            "qpos",
            Dtype::F64,
            f64_bytes(&physics.qpos),
            physics.qpos.len(),
        ));
        tensors.push((
            "qvel",
            Dtype::F64,
            f64_bytes(&physics.qvel),
            physics.qvel.len(),
        ));
        for (column, name) in physics.extras.iter().zip(&extra_names) {
            tensors.push((
                name,
                Dtype::F64,
                f64_bytes(&column.values),
                column.values.len(),
            ));
        }
    }
    let mut metadata = std::collections::HashMap::new();
    for (key, value) in [
        ("capacity", state.capacity as u64),
        ("next", state.next as u64),
        ("pushed", state.pushed),
        ("obs_dim", rows.obs_dim as u64),
        ("act_dim", rows.act_dim as u64),
        ("nq", state.physics.map_or(0, |p| p.nq as u64)),
        ("nv", state.physics.map_or(0, |p| p.nv as u64)),
    ] {
        metadata.insert(key.to_string(), value.to_string());
    }
    let columns: Vec<String> = state
        .physics
        .map(|p| {
            p.extras
                .iter()
                .map(|c| format!("{}:{}", c.name, c.width))
                .collect()
        })
        .unwrap_or_default();
    metadata.insert("extras".to_string(), columns.join(","));
    let bad = |e: safetensors::SafeTensorError| RunError::Checkpoint {
        path: dir.to_path_buf(),
        reason: format!("encoding the replay buffer: {e}"),
    };
    let views = tensors
        .iter()
        .map(|(name, dtype, bytes, len)| {
            TensorView::new(*dtype, vec![*len], bytes).map(|view| (name.to_string(), view))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(bad)?;
    safetensors::tensor::serialize(views, Some(metadata)).map_err(bad)
}

/// The buffer [`encode_replay`] wrote to `path`.
fn decode_replay(path: &Path) -> Result<ReplayBuffer, RunError> {
    let bytes = fs::read(path).map_err(|e| RunError::io(path, e))?;
    let bad = |reason: String| RunError::Checkpoint {
        path: path.to_path_buf(),
        reason,
    };
    let (_, header) =
        SafeTensors::read_metadata(&bytes).map_err(|e| bad(format!("not a saved buffer: {e}")))?;
    let tensors =
        SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("not a saved buffer: {e}")))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let number = |key: &str| -> Result<usize, RunError> {
        metadata
            .get(key)
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| bad(format!("no `{key}` in its metadata")))
    };
    let raw = |name: &str| -> Result<Vec<u8>, RunError> {
        tensors
            .tensor(name)
            .map(|t| t.data().to_vec())
            .map_err(|e| bad(format!("tensor `{name}`: {e}")))
    };
    let f32s = |name: &str| -> Result<Vec<f32>, RunError> {
        Ok(raw(name)?
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    };
    let f64s = |name: &str| -> Result<Vec<f64>, RunError> {
        Ok(raw(name)?
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect())
    };
    let flags = |name: &str| -> Result<Vec<bool>, RunError> {
        Ok(raw(name)?.into_iter().map(|b| b != 0).collect())
    };
    let rows = DatasetParts {
        obs_dim: number("obs_dim")?,
        act_dim: number("act_dim")?,
        observations: f32s("observations")?,
        actions: f32s("actions")?,
        rewards: f32s("rewards")?,
        next_observations: f32s("next_observations")?,
        terminals: flags("terminals")?,
        timeouts: flags("timeouts")?,
    };
    let (nq, nv) = (number("nq")?, number("nv")?);
    let physics = if nq + nv > 0 {
        let mut extras = Vec::new();
        let listed = metadata.get("extras").map_or("", String::as_str);
        for entry in listed.split(',').filter(|e| !e.is_empty()) {
            let (name, width) = entry
                .rsplit_once(':')
                .and_then(|(n, w)| Some((n, w.parse().ok()?)))
                .ok_or_else(|| bad(format!("malformed `extras` entry `{entry}`")))?;
            extras.push(StateColumn {
                name: name.to_string(),
                width,
                values: f64s(&format!("extra:{name}"))?,
            });
        }
        Some(SimulatorStates {
            nq,
            nv,
            qpos: f64s("qpos")?,
            qvel: f64s("qvel")?,
            extras,
        })
    } else {
        None
    };
    ReplayBuffer::from_state(
        number("capacity")?,
        number("next")?,
        number("pushed")? as u64,
        rows,
        physics,
    )
    .map_err(|e| bad(e.to_string()))
}

/// What the resume tests of each loop share.
#[cfg(test)]
pub(super) mod testing {
    use std::fs;
    use std::path::{Path, PathBuf};

    use crate::run::tensorboard;

    /// Stops the finished run `cut` — a copy of `whole`, whose last checkpoint is
    /// `final_checkpoint` — by removing its summary and final weights, resumes it with `resume`
    /// (which returns the resume points it skipped), and checks that it redid the rest exactly:
    /// the same logs (CSVs and TensorBoard's) and the same final weights as `whole`.
    pub(in crate::run) fn assert_resume_redoes_the_run(
        whole: &Path,
        cut: &Path,
        final_checkpoint: &Path,
        resume: impl FnOnce() -> Vec<PathBuf>,
    ) {
        fs::remove_file(cut.join("summary.json")).unwrap();
        let final_weights = final_checkpoint.with_extension("safetensors");
        let cut_weights = cut.join(final_weights.strip_prefix(whole).unwrap());
        fs::remove_file(&cut_weights).unwrap();
        assert!(resume().is_empty(), "no resume point skipped");
        for file in ["train.csv", "eval.csv"] {
            let read = |d: &Path| fs::read_to_string(d.join(file)).unwrap();
            assert_eq!(read(cut), read(whole), "{file} of {}", cut.display());
        }
        tensorboard::testing::assert_tensorboard_holds_the_csvs(cut);
        assert_eq!(
            tensorboard::testing::read_scalars(cut),
            tensorboard::testing::read_scalars(whole),
            "TensorBoard scalars of {}",
            cut.display()
        );
        assert_eq!(
            fs::read(&cut_weights).unwrap(),
            fs::read(&final_weights).unwrap(),
            "final weights of {}",
            cut.display()
        );
    }
}
