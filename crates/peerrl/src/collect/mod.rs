//! Making D4RL-style datasets: acting in an environment with a policy's behaviour
//! ([`Algorithm::explore`]), or converting the replay buffers and files that online runs wrote;
//! and writing peerrl's built-in datasets to files ([`write_builtin`]).
//!
//! Built on [`crate::run`]: policies are built or restored from checkpoints there, and its
//! [`EnvRunner`](crate::run::rollout::EnvRunner) steps the environment; only the command-line
//! tool calls it.
//!
//! The kinds follow D4RL's recipe (Fu et al., 2020, arXiv:2004.07219, §5):
//! - `random`: a randomly initialised policy (fresh weights from the seed) acting as its
//!   `explore` says — D4RL sampled a randomly initialised SAC policy;
//! - `medium`, `expert`: a trained policy's behaviour (`explore`: D4RL sampled its SAC
//!   policies, it did not take their means), from a checkpoint — the online run's
//!   `return-<threshold>` checkpoint at about a third of expert return for medium, the final one
//!   for expert;
//! - `medium-replay`, `full-replay`: an online run's replay buffer, saved beside the medium
//!   checkpoint or at the end of the run;
//! - `medium-expert`: a medium file followed by an expert file;
//! - `goal`, `play`, `diverse` (AntMaze): a goal-reaching policy steered through the maze by
//!   waypoints ([`ant_maze`]).
//!
//! Every episode in a written file ends with a flag: `terminals` where the task ended,
//! `timeouts` where the time limit cut it, and `timeouts` on the last row when collection
//! stopped mid-episode (a cut, not an end, so bootstrapping is unaffected). A step that both
//! terminates and truncates is a terminal only. Collected files go through [`write_collected`]
//! alone. No dataset, collected or built-in, is written over an existing file unless asked to
//! (`--force`).

#[cfg(feature = "mujoco")]
pub mod ant_maze;

use std::fmt;
use std::fs;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::algos::{AlgoName, Algorithm};
use crate::data::{
    D4rlMetadata, Dataset, DatasetParts, Normalizer, SimulatorStates, read_d4rl,
    read_d4rl_metadata, read_d4rl_states, write_d4rl,
};
use crate::envs;
use crate::rng;
use crate::run::RunError;
use crate::run::checkpoint::{LoadedAgent, load_agent, make_env_for_agent};
use crate::run::config::{OnlineConfig, build_algorithm};
use crate::run::datasets::make_builtin;
use crate::run::rollout::{
    CollectedDataset, STREAM_ACTIONS, close_last_episode, roll_out, write_collected,
};

/// Transitions a `random`, `medium` or `expert` dataset holds unless told otherwise (D4RL: 10^6).
pub const DEFAULT_TRANSITIONS: usize = 1_000_000;

/// The D4RL dataset kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// A randomly initialised policy.
    Random,
    /// A policy at about a third of expert return.
    Medium,
    /// A fully trained policy.
    Expert,
    /// The replay buffer of an online run until it reached medium.
    MediumReplay,
    /// A medium dataset followed by an expert one.
    MediumExpert,
    /// The replay buffer of an online run until it reached expert.
    FullReplay,
    /// AntMaze: from the start cell to the evaluation goal (D4RL's antmaze-umaze-v2).
    Goal,
    /// AntMaze: between dead ends in turn (D4RL's antmaze-*-play-v2).
    Play,
    /// AntMaze: between random open cells (D4RL's antmaze-*-diverse-v2).
    Diverse,
}

impl DatasetKind {
    /// Every kind, in the order help texts list them.
    pub const ALL: [DatasetKind; 9] = [
        DatasetKind::Random,
        DatasetKind::Medium,
        DatasetKind::Expert,
        DatasetKind::MediumReplay,
        DatasetKind::MediumExpert,
        DatasetKind::FullReplay,
        DatasetKind::Goal,
        DatasetKind::Play,
        DatasetKind::Diverse,
    ];

    /// The command-line name.
    pub fn as_str(self) -> &'static str {
        match self {
            DatasetKind::Random => "random",
            DatasetKind::Medium => "medium",
            DatasetKind::Expert => "expert",
            DatasetKind::MediumReplay => "medium-replay",
            DatasetKind::MediumExpert => "medium-expert",
            DatasetKind::FullReplay => "full-replay",
            DatasetKind::Goal => "goal",
            DatasetKind::Play => "play",
            DatasetKind::Diverse => "diverse",
        }
    }

    /// Whether the kind is an AntMaze one, steered by waypoints.
    pub fn is_ant_maze(self) -> bool {
        matches!(
            self,
            DatasetKind::Goal | DatasetKind::Play | DatasetKind::Diverse
        )
    }
}

impl fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for DatasetKind {
    type Err = RunError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.as_str() == s)
            .ok_or_else(|| {
                RunError::Config(format!(
                    "unknown dataset kind `{s}`; known: {}",
                    Self::ALL.map(DatasetKind::as_str).join(", ")
                ))
            })
    }
}

/// What `peerrl datasets collect` was asked for.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectConfig {
    /// The environment.
    pub env: String,
    /// The kind of dataset.
    pub kind: DatasetKind,
    /// Transitions to collect (`random`, `medium`, `expert`); [`DEFAULT_TRANSITIONS`] if unset.
    pub transitions: Option<usize>,
    /// The checkpoint whose policy acts (`medium`, `expert`).
    pub policy: Option<PathBuf>,
    /// The replay file an online run saved (`medium-replay`, `full-replay`).
    pub replay: Option<PathBuf>,
    /// The medium file and the expert file, in that order (`medium-expert`).
    pub from: Vec<PathBuf>,
    /// Seed of the random policy's weights, the resets and the action noise.
    pub seed: u64,
    /// The algorithm whose fresh policy acts (`random`).
    pub algo: AlgoName,
    /// Write over a file already at the output path (`--force`); without it, one is refused
    /// before anything is collected.
    pub replace: bool,
}

impl CollectConfig {
    /// A request for `kind` in `env` with every optional input unset, seed 0, and the online
    /// default algorithm.
    pub fn new(env: impl Into<String>, kind: DatasetKind) -> Self {
        Self {
            env: env.into(),
            kind,
            transitions: None,
            policy: None,
            replay: None,
            from: Vec::new(),
            seed: 0,
            algo: OnlineConfig::default().algo,
            replace: false,
        }
    }

    /// Rejects inputs the kind does not take and demands those it needs.
    pub fn validate(&self) -> Result<(), RunError> {
        let kind = self.kind;
        let refuse = |given: bool, flag: &str| {
            if given {
                Err(RunError::Config(format!("--kind {kind} takes no {flag}")))
            } else {
                Ok(())
            }
        };
        let rolls_out = kind.is_ant_maze()
            || matches!(
                kind,
                DatasetKind::Random | DatasetKind::Medium | DatasetKind::Expert
            );
        refuse(!rolls_out && self.transitions.is_some(), "--transitions")?;
        if self.transitions == Some(0) {
            return Err(RunError::Config("--transitions must be at least 1".into()));
        }
        let wants_policy =
            kind.is_ant_maze() || matches!(kind, DatasetKind::Medium | DatasetKind::Expert);
        let wants_replay = matches!(kind, DatasetKind::MediumReplay | DatasetKind::FullReplay);
        let wants_from = kind == DatasetKind::MediumExpert;
        refuse(!wants_policy && self.policy.is_some(), "--policy")?;
        refuse(!wants_replay && self.replay.is_some(), "--replay")?;
        refuse(!wants_from && !self.from.is_empty(), "--from")?;
        if wants_policy && self.policy.is_none() {
            let trained_on = if kind.is_ant_maze() {
                ", of a policy trained with `peerrl online --env AntGoal`"
            } else {
                ""
            };
            return Err(RunError::Config(format!(
                "--kind {kind} needs --policy CHECKPOINT (a checkpoint sidecar or run \
                 directory{trained_on})"
            )));
        }
        if kind.is_ant_maze() != self.env.starts_with("antmaze-") {
            return Err(RunError::Config(format!(
                "--kind {kind} {} environment `{}`; the AntMaze kinds (goal, play, diverse) \
                 are for antmaze-umaze, antmaze-medium and antmaze-large",
                if kind.is_ant_maze() {
                    "is not for"
                } else {
                    "does not fit"
                },
                self.env
            )));
        }
        if wants_replay && self.replay.is_none() {
            return Err(RunError::Config(format!(
                "--kind {kind} needs --replay FILE (the replay.hdf5 an online run saved)"
            )));
        }
        if wants_from && self.from.len() != 2 {
            return Err(RunError::Config(format!(
                "--kind medium-expert needs exactly two --from files (medium, then expert), got {}",
                self.from.len()
            )));
        }
        envs::make_env(&self.env)?;
        Ok(())
    }
}

/// What a collection wrote.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CollectSummary {
    /// The kind.
    pub kind: DatasetKind,
    /// The environment.
    pub env: String,
    /// Transitions written.
    pub transitions: usize,
    /// Episodes (finished or cut) in the file.
    pub episodes: usize,
    /// Mean undiscounted return of those episodes.
    pub mean_return: f64,
    /// Whether simulator states were collected (see [`write_collected`]).
    pub physics: bool,
    /// The file.
    pub out: PathBuf,
}

/// Makes the dataset `config` asks for and writes it to `out` (a file there already is refused
/// first, unless `config.replace`).
pub fn collect(config: &CollectConfig, out: &Path) -> Result<CollectSummary, RunError> {
    config.validate()?;
    refuse_to_replace(out, config.replace)?;
    let collected = match config.kind {
        DatasetKind::Random => collect_random(config)?,
        DatasetKind::Medium | DatasetKind::Expert => collect_with_policy(config)?,
        DatasetKind::MediumReplay | DatasetKind::FullReplay => convert_replay(config)?,
        DatasetKind::MediumExpert => concatenate(config)?,
        DatasetKind::Goal | DatasetKind::Play | DatasetKind::Diverse => collect_ant_maze(config)?,
    };
    write_collected(&collected, out)?;
    let returns = collected.dataset.episode_returns();
    Ok(CollectSummary {
        kind: config.kind,
        env: config.env.clone(),
        transitions: collected.dataset.len(),
        episodes: returns.len(),
        mean_return: returns.iter().map(|&r| f64::from(r)).sum::<f64>()
            / returns.len().max(1) as f64,
        physics: collected.physics.is_some(),
        out: out.to_path_buf(),
    })
}

/// Writes the built-in dataset `name` made with `seed` to `out` in the D4RL layout; a file
/// already at `out` is refused unless `replace`.
pub fn write_builtin(
    name: &str,
    seed: u64,
    out: &Path,
    replace: bool,
) -> Result<Dataset, RunError> {
    refuse_to_replace(out, replace)?;
    let loaded = make_builtin(name, seed)?;
    let metadata = D4rlMetadata {
        env_name: loaded.env.clone(),
        source: format!("peerrl datasets make {name} --seed {seed}"),
        ..D4rlMetadata::default()
    };
    write_d4rl(&loaded.dataset, out, &metadata)?;
    Ok(loaded.dataset)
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

/// Rolls `algorithm`'s `explore` out for the configured number of transitions, observations
/// normalised by `normalizer` before the policy sees them (stored raw).
fn roll_out_policy(
    config: &CollectConfig,
    algorithm: &mut dyn Algorithm,
    normalizer: &Normalizer,
    attributes: Vec<(&str, String)>,
) -> Result<CollectedDataset, RunError> {
    let env = envs::make_env(&config.env)?;
    let mut noise = rng::stream(config.seed, STREAM_ACTIONS);
    let mut normalized = vec![0.0; env.obs_dim()];
    let transitions = config.transitions.unwrap_or(DEFAULT_TRANSITIONS);
    let (parts, physics) = roll_out(env, config.seed, transitions, &mut |observation, action| {
        normalizer.normalize(observation, &mut normalized);
        algorithm.explore(&normalized, 1, &mut noise, action);
    })?;
    Ok(CollectedDataset {
        dataset: Dataset::new(parts)?,
        physics,
        metadata: metadata(config, attributes),
    })
}

fn collect_random(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    let env = envs::make_env(&config.env)?;
    let online = OnlineConfig {
        algo: config.algo,
        env: config.env.clone(),
        seed: config.seed,
        ..OnlineConfig::default()
    };
    let mut algorithm = build_algorithm(
        &online.train_config(),
        env.obs_dim(),
        env.act_dim(),
        None,
        None,
    )?;
    roll_out_policy(
        config,
        algorithm.as_mut(),
        &Normalizer::identity(env.obs_dim()),
        vec![("algorithm", config.algo.to_string())],
    )
}

/// Metadata attributes of a collected file: name, value.
type Attributes = Vec<(&'static str, String)>;

/// The `--policy` checkpoint, which must act in `env` (its observation and action sizes), and
/// the metadata attributes naming it.
fn load_policy(config: &CollectConfig, env: &str) -> Result<(LoadedAgent, Attributes), RunError> {
    let path = config
        .policy
        .as_deref()
        .ok_or_else(|| RunError::Config("no --policy".into()))?;
    let agent = load_agent(path)?;
    make_env_for_agent(&agent.path, &agent.sidecar, env).map_err(|error| match error {
        RunError::Checkpoint { path, reason } if env != config.env => RunError::Checkpoint {
            path,
            reason: format!(
                "{reason} (--kind {} steers a policy trained there)",
                config.kind
            ),
        },
        other => other,
    })?;
    let attributes = vec![
        ("policy", agent.path.display().to_string()),
        ("algorithm", agent.sidecar.algorithm.clone()),
        ("policy_step", agent.sidecar.step.to_string()),
    ];
    Ok((agent, attributes))
}

fn collect_with_policy(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    let (mut agent, attributes) = load_policy(config, &config.env)?;
    let normalizer = agent.sidecar.normalizer.clone();
    roll_out_policy(config, agent.algorithm.as_mut(), &normalizer, attributes)
}

#[cfg(feature = "mujoco")]
fn collect_ant_maze(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    use crate::collect::ant_maze::{self, Commands};
    let (mut agent, attributes) = load_policy(config, envs::ANT_GOAL_ENV)?;
    let commands = match config.kind {
        DatasetKind::Goal => Commands::Goal,
        DatasetKind::Play => Commands::Play,
        _ => Commands::Diverse,
    };
    let normalizer = agent.sidecar.normalizer.clone();
    let buffer = ant_maze::collect(
        &config.env,
        commands,
        agent.algorithm.as_mut(),
        &normalizer,
        config.transitions.unwrap_or(DEFAULT_TRANSITIONS),
        config.seed,
    )?;
    let (parts, physics) = buffer.to_parts();
    Ok(CollectedDataset {
        dataset: Dataset::new(parts)?,
        physics,
        metadata: metadata(config, attributes),
    })
}

#[cfg(not(feature = "mujoco"))]
fn collect_ant_maze(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    Err(envs::EnvError::MujocoNotBuilt {
        name: config.env.clone(),
    }
    .into())
}

fn convert_replay(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    let path = config
        .replay
        .as_deref()
        .ok_or_else(|| RunError::Config("no --replay".into()))?;
    let (parts, physics) = read_source(config, path)?;
    Ok(CollectedDataset {
        dataset: Dataset::new(parts)?,
        physics,
        metadata: metadata(config, vec![("replay", path.display().to_string())]),
    })
}

fn concatenate(config: &CollectConfig) -> Result<CollectedDataset, RunError> {
    let mut joined: Option<(DatasetParts, Option<SimulatorStates>)> = None;
    for path in &config.from {
        let (parts, physics) = read_source(config, path)?;
        match &mut joined {
            None => joined = Some((parts, physics)),
            Some((all, all_physics)) => {
                all.observations.extend(parts.observations);
                all.actions.extend(parts.actions);
                all.rewards.extend(parts.rewards);
                all.next_observations.extend(parts.next_observations);
                all.terminals.extend(parts.terminals);
                all.timeouts.extend(parts.timeouts);
                // The joined file keeps simulator states only if every part has them alike.
                *all_physics = match (all_physics.take(), physics) {
                    (Some(a), Some(b)) => a.append(b),
                    _ => None,
                };
            }
        }
    }
    let (parts, physics) = joined.ok_or_else(|| RunError::Config("no --from files".into()))?;
    let sources = config
        .from
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    Ok(CollectedDataset {
        dataset: Dataset::new(parts)?,
        physics,
        metadata: metadata(config, vec![("from", sources)]),
    })
}

/// Reads a D4RL file made in `config.env` (by its metadata and dimensions), last episode
/// closed, with its simulator states when the file has them for every row.
fn read_source(
    config: &CollectConfig,
    path: &Path,
) -> Result<(DatasetParts, Option<SimulatorStates>), RunError> {
    let dataset = read_d4rl(path)?;
    let physics = read_d4rl_states(path)?.filter(|states| states.len() == dataset.len());
    let file_env = read_d4rl_metadata(path)?.env_name;
    let env = envs::make_env(&config.env)?;
    let mismatch = |reason: String| {
        Err(RunError::Config(format!(
            "{}: {reason}, not for environment `{}`",
            path.display(),
            config.env
        )))
    };
    if let Some(file_env) = file_env.filter(|e| *e != config.env) {
        return mismatch(format!("collected in `{file_env}`"));
    }
    if (dataset.obs_dim(), dataset.act_dim()) != (env.obs_dim(), env.act_dim()) {
        return mismatch(format!(
            "obs_dim {} and act_dim {}",
            dataset.obs_dim(),
            dataset.act_dim()
        ));
    }
    let mut parts = dataset.into_parts();
    close_last_episode(&mut parts);
    Ok((parts, physics))
}

fn metadata(config: &CollectConfig, extra: Vec<(&str, String)>) -> D4rlMetadata {
    let mut attributes = std::collections::BTreeMap::new();
    attributes.insert("kind".to_string(), config.kind.to_string());
    attributes.insert("seed".to_string(), config.seed.to_string());
    attributes.insert(
        "peerrl_version".to_string(),
        env!("CARGO_PKG_VERSION").to_string(),
    );
    let mut source = format!(
        "peerrl datasets collect --env {} --kind {} --seed {}",
        config.env, config.kind, config.seed
    );
    for (name, value) in extra {
        source.push_str(&format!(", {name} {value}"));
        attributes.insert(name.to_string(), value);
    }
    D4rlMetadata {
        env_name: Some(config.env.clone()),
        source,
        attributes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn kinds_parse_by_name_and_bad_ones_are_named() {
        for kind in DatasetKind::ALL {
            assert_eq!(kind.as_str().parse::<DatasetKind>().unwrap(), kind);
        }
        let err = "medium_expert"
            .parse::<DatasetKind>()
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("`medium_expert`") && err.contains("full-replay"),
            "{err}"
        );
    }

    #[test]
    fn each_kind_demands_its_own_inputs() {
        let check = |config: CollectConfig, needle: &str| {
            let err = config.validate().unwrap_err().to_string();
            assert!(err.contains(needle), "{err}");
        };
        check(
            CollectConfig::new("lineworld", DatasetKind::Medium),
            "needs --policy",
        );
        check(
            CollectConfig::new("lineworld", DatasetKind::FullReplay),
            "needs --replay",
        );
        let mut one_file = CollectConfig::new("lineworld", DatasetKind::MediumExpert);
        one_file.from = vec!["a.hdf5".into()];
        check(one_file, "exactly two --from");
        let mut replay_with_count = CollectConfig::new("lineworld", DatasetKind::MediumReplay);
        replay_with_count.replay = Some("r.hdf5".into());
        replay_with_count.transitions = Some(10);
        check(replay_with_count, "takes no --transitions");
        check(
            CollectConfig::new("halfcheetah", DatasetKind::Random),
            "unknown environment",
        );
        assert!(
            CollectConfig::new("gridworld", DatasetKind::Random)
                .validate()
                .is_ok()
        );
    }

    #[test]
    fn random_collection_is_reproducible_and_written_with_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let mut config = CollectConfig::new("gridworld", DatasetKind::Random);
        config.transitions = Some(300);
        config.seed = 3;
        let first = dir.path().join("a.hdf5");
        let second = dir.path().join("b.hdf5");
        let summary = collect(&config, &first).unwrap();
        collect(&config, &second).unwrap();
        assert_eq!(summary.transitions, 300);
        assert_eq!(read_d4rl(&first).unwrap(), read_d4rl(&second).unwrap());
        let metadata = read_d4rl_metadata(&first).unwrap();
        assert_eq!(metadata.env_name.as_deref(), Some("gridworld"));
        assert_eq!(metadata.attributes["kind"], "random");
        assert_eq!(metadata.attributes["seed"], "3");
        assert_eq!(metadata.attributes["algorithm"], "sac");
        assert_eq!(
            metadata.attributes["peerrl_version"],
            env!("CARGO_PKG_VERSION")
        );
    }
}
