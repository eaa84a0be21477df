//! Export of a trained policy to other frameworks: the deterministic actor that `peerrl eval`
//! acts with, on raw observations (the normaliser folded into its first layer), as an ONNX
//! model or as a safetensors file for a PyTorch `nn.Sequential`.
//!
//! Built on [`crate::run`], whose checkpoints it reads: [`export`] loads a run's newest
//! checkpoint (or a given sidecar) as [`crate::run::checkpoint::load_agent`] does for
//! evaluation, asks its policy what it computes ([`crate::algos::PolicyStructure`]), turns that
//! into layers on raw observations ([`graph`]) and writes them in the chosen format.
//! `docs/export.md` shows how to run the files; `docs/checkpoints.md` lays out the checkpoints
//! themselves.
//!
//! peerrl's actions lie in `[-1, 1]` in every environment, so the action scale (CORL's
//! `max_action`) is 1 and the exported graph ends at its `tanh`; the files record it.

pub mod graph;
mod onnx;
mod torch;

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use thiserror::Error;

use crate::run::RunError;
use crate::run::checkpoint::{LoadedAgent, load_agent, write_atomically};

use self::graph::ActorGraph;

pub use self::onnx::OPSET as ONNX_OPSET;

/// Errors of exporting a policy.
#[derive(Debug, Error)]
pub enum ExportError {
    /// The checkpoint could not be read, or the file written.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A format nobody knows.
    #[error("unknown export format `{0}`; known: {known}", known = ExportFormat::ALL.map(ExportFormat::as_str).join(", "))]
    UnknownFormat(String),
    /// A policy that the format cannot express.
    #[error(
        "{algorithm} with `bear.eval = \"best_of_samples\"` picks among actor samples scored by \
         its critic, which no nn.Sequential computes; export it with --format onnx, or train it \
         with bear.eval=\"mean\""
    )]
    NotSequential {
        /// The algorithm.
        algorithm: String,
    },
    /// The tensors could not be laid out as safetensors.
    #[error("{}: {reason}", .path.display())]
    Encode {
        /// The file being written.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// The file formats a policy exports to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExportFormat {
    /// An ONNX model (opset [`ONNX_OPSET`]), `obs` in, `action` out.
    Onnx,
    /// A safetensors file of an `nn.Sequential`'s `state_dict` under `net.`.
    Torch,
}

impl ExportFormat {
    /// Every format.
    pub const ALL: [ExportFormat; 2] = [ExportFormat::Onnx, ExportFormat::Torch];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            ExportFormat::Onnx => "onnx",
            ExportFormat::Torch => "torch",
        }
    }
}

impl fmt::Display for ExportFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for ExportFormat {
    type Err = ExportError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|f| f.as_str() == s)
            .ok_or_else(|| ExportError::UnknownFormat(s.to_string()))
    }
}

/// What [`export`] wrote.
#[derive(Clone, Debug)]
pub struct Exported {
    /// The checkpoint sidecar it read.
    pub checkpoint: PathBuf,
    /// The file it wrote.
    pub path: PathBuf,
    /// The algorithm.
    pub algorithm: String,
    /// The checkpoint's step.
    pub step: u64,
    /// The policy it wrote, in words: the `nn.Sequential`, or BEAR's scoring.
    pub description: String,
}

/// Writes the policy of `run` (a run directory, its newest checkpoint, or a `step_*.json`
/// sidecar) to `out` in `format`, creating `out`'s folder if needed.
pub fn export(run: &Path, format: ExportFormat, out: &Path) -> Result<Exported, ExportError> {
    let agent = load_agent(run)?;
    let (bytes, description) = encode(&agent, format, out)?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| RunError::io(parent, e))?;
    }
    write_atomically(out, &bytes)?;
    Ok(Exported {
        checkpoint: agent.path,
        path: out.to_path_buf(),
        algorithm: agent.sidecar.algorithm,
        step: agent.sidecar.step,
        description,
    })
}

/// The policy of `agent` as the ActorGraph both formats write.
pub fn actor_graph(agent: &LoadedAgent) -> ActorGraph {
    ActorGraph::new(agent.algorithm.policy().structure(), agent.normalizer())
}

/// The bytes of `agent`'s policy in `format` and its description; `out` names the file in
/// errors.
fn encode(
    agent: &LoadedAgent,
    format: ExportFormat,
    out: &Path,
) -> Result<(Vec<u8>, String), ExportError> {
    let graph = actor_graph(agent);
    let description = match &graph {
        ActorGraph::Sequential(layers) => torch::sequential_description(layers),
        ActorGraph::BestOfSamples(best) => format!(
            "the best of {} actor samples tanh(mean + std * eval_noise) under the first critic",
            best.samples
        ),
    };
    let mut metadata = describe_source(agent, &graph);
    match format {
        ExportFormat::Onnx => {
            metadata.push(("policy".to_string(), description.clone()));
            let doc = format!(
                "peerrl {} policy at step {}: {description}; raw observations in, actions in \
                 [-1, 1] out",
                agent.sidecar.algorithm, agent.sidecar.step
            );
            Ok((onnx::encode(&graph, &metadata, &doc), description))
        }
        ExportFormat::Torch => {
            let ActorGraph::Sequential(layers) = &graph else {
                return Err(ExportError::NotSequential {
                    algorithm: agent.sidecar.algorithm.clone(),
                });
            };
            metadata.extend(torch::sequential_metadata(layers));
            let bytes = torch::encode(layers, &metadata).map_err(|e| ExportError::Encode {
                path: out.to_path_buf(),
                reason: e.to_string(),
            })?;
            Ok((bytes, description))
        }
    }
}

/// The metadata both formats carry: where the policy comes from and what it takes and gives.
fn describe_source(agent: &LoadedAgent, graph: &ActorGraph) -> Vec<(String, String)> {
    let sidecar = &agent.sidecar;
    let checkpoint = agent
        .path
        .file_name()
        .map(|name| name.to_string_lossy().into_owned())
        .unwrap_or_default();
    vec![
        ("producer".to_string(), "peerrl".to_string()),
        ("algorithm".to_string(), sidecar.algorithm.clone()),
        ("checkpoint".to_string(), checkpoint),
        ("step".to_string(), sidecar.step.to_string()),
        ("seed".to_string(), sidecar.seed.to_string()),
        ("env".to_string(), sidecar.env.clone().unwrap_or_default()),
        ("obs_dim".to_string(), graph.obs_dim().to_string()),
        ("act_dim".to_string(), graph.act_dim().to_string()),
        ("max_action".to_string(), "1.0".to_string()),
        (
            "normalizer".to_string(),
            "folded into the first layer: the policy takes raw observations".to_string(),
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Normalizer;
    use crate::run::TrainConfig;
    use crate::run::checkpoint::{RunInfo, save};
    use crate::run::config::build_algorithm;

    /// Saves a fresh `algo` agent (obs 3, act 2, small networks) into `dir`.
    fn save_agent(dir: &Path, settings: &[&str]) -> PathBuf {
        let settings: Vec<String> = settings.iter().map(|s| s.to_string()).collect();
        let config = TrainConfig::resolve(None, &settings).expect("a valid config");
        let algorithm = build_algorithm(&config, 3, 2, None, None).expect("builds");
        let normalizer = Normalizer::from_observations(&[0.0, 1.0, 2.0, 4.0, 3.0, 2.0], 3, 1e-3);
        let info = RunInfo {
            config: &config,
            normalizer: &normalizer,
            obs_dim: 3,
            act_dim: 2,
            env: None,
        };
        save(dir, 7, algorithm.as_ref(), &info, None).expect("saves")
    }

    #[test]
    fn a_run_exports_to_both_formats_with_its_description() {
        let dir = tempfile::tempdir().expect("temp dir");
        save_agent(dir.path(), &["algo=\"td3-bc\"", "td3.hidden=[8]"]);
        let out = dir.path().join("exports/policy.onnx");
        let exported = export(dir.path(), ExportFormat::Onnx, &out).expect("exports");
        assert_eq!((exported.algorithm.as_str(), exported.step), ("td3-bc", 7));
        assert_eq!(
            exported.description,
            "Sequential(Linear(3, 8), ReLU(), Linear(8, 2), Tanh())"
        );
        assert!(exported.checkpoint.ends_with("step_000000007.json"));
        let model = <onnx::ModelProto as prost::Message>::decode(
            fs::read(&out).expect("written").as_slice(),
        )
        .expect("an ONNX model");
        let step = model.metadata_props.iter().find(|p| p.key == "step");
        assert_eq!(step.map(|p| p.value.as_str()), Some("7"));

        let out = dir.path().join("policy.safetensors");
        export(dir.path(), ExportFormat::Torch, &out).expect("exports");
        let bytes = fs::read(&out).expect("written");
        let file = safetensors::SafeTensors::deserialize(&bytes).expect("safetensors");
        let mut names = file.names();
        names.sort();
        assert_eq!(
            names,
            ["net.0.bias", "net.0.weight", "net.2.bias", "net.2.weight"]
        );
    }

    #[test]
    fn bears_scored_samples_export_to_onnx_but_not_as_a_sequential() {
        let dir = tempfile::tempdir().expect("temp dir");
        let bear = ["algo=\"bear\"", "bear.hidden=[8]", "bear.vae_hidden=[8]"];
        save_agent(dir.path(), &bear);
        let onnx = dir.path().join("bear.onnx");
        let exported = export(dir.path(), ExportFormat::Onnx, &onnx).expect("exports");
        assert!(exported.description.starts_with("the best of 10"));
        let torch = dir.path().join("bear.safetensors");
        let error = export(dir.path(), ExportFormat::Torch, &torch).unwrap_err();
        assert!(
            matches!(error, ExportError::NotSequential { .. }),
            "{error}"
        );
        assert!(error.to_string().contains("--format onnx"), "{error}");
        assert!(!torch.exists(), "nothing written");
    }

    #[test]
    fn formats_parse_by_name_and_an_unknown_one_is_named() {
        assert_eq!(
            "onnx".parse::<ExportFormat>().ok(),
            Some(ExportFormat::Onnx)
        );
        assert_eq!(
            "torch".parse::<ExportFormat>().ok(),
            Some(ExportFormat::Torch)
        );
        let error = "tflite".parse::<ExportFormat>().unwrap_err();
        assert_eq!(
            error.to_string(),
            "unknown export format `tflite`; known: onnx, torch"
        );
    }

    #[test]
    fn a_missing_run_is_an_error_naming_it() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("no-such-run");
        let error = export(&missing, ExportFormat::Onnx, &dir.path().join("a.onnx")).unwrap_err();
        assert!(
            error.to_string().contains(&missing.display().to_string()),
            "{error}"
        );
    }
}
