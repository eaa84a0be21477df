//! Making D4RL-style datasets: acting in an environment with a policy's behaviour
//! ([`Algorithm::explore`]), or converting the replay buffers and files that online runs wrote.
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
//! terminates and truncates is a terminal only. Files go through [`write_collected`] alone.

#[cfg(feature = "mujoco")]
pub mod ant_maze;

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use crate::algos::{AlgoName, Algorithm};
use crate::data::{
    D4rlMetadata, Dataset, DatasetParts, Normalizer, ReplayBuffer, SimulatorStates, Transition,
    read_d4rl, read_d4rl_metadata, read_d4rl_states, write_d4rl_with_states,
};
use crate::envs::{self, Env, PhysicsState};
use crate::rng::{self, Rng};

use crate::analyses::views::{load_agent, make_env_for_agent};
use crate::run::RunError;
use crate::run::config::OnlineConfig;
use crate::run::train::build_algorithm;

/// The random stream of the actions taken: warm-up draws and `explore` noise.
pub(crate) const STREAM_ACTIONS: u64 = 3;
/// The random stream of the seeds episodes reset with.
pub(crate) const STREAM_RESETS: u64 = 4;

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

/// A dataset ready to be written: transitions, simulator states when the environment has
/// them, and the file's metadata.
#[derive(Clone, Debug)]
pub struct CollectedDataset {
    /// The transitions.
    pub dataset: Dataset,
    /// `infos/qpos` and `infos/qvel`, one row per transition.
    pub physics: Option<SimulatorStates>,
    /// Environment, kind, policy, seed and peerrl version.
    pub metadata: D4rlMetadata,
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
    crate::run::run_dir::refuse_to_replace(out, config.replace)?;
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

/// Writes `collected` to `path` in the D4RL layout: its simulator states as `infos/qpos` and
/// `infos/qvel` when it has them, its metadata in the `metadata` group.
pub fn write_collected(collected: &CollectedDataset, path: &Path) -> Result<(), RunError> {
    write_d4rl_with_states(
        &collected.dataset,
        collected.physics.as_ref(),
        path,
        &collected.metadata,
    )?;
    Ok(())
}

/// The replay buffer's transitions, oldest first, with its last episode closed, as a dataset
/// with `metadata`.
pub fn replay_dataset(
    buffer: &ReplayBuffer,
    metadata: D4rlMetadata,
) -> Result<CollectedDataset, RunError> {
    let (mut parts, physics) = buffer.to_parts();
    close_last_episode(&mut parts);
    Ok(CollectedDataset {
        dataset: Dataset::new(parts)?,
        physics,
        metadata,
    })
}

/// Flags the last row as a timeout when it ends no episode, so the episode cut by the end of
/// collection is not joined to whatever follows it.
pub fn close_last_episode(parts: &mut DatasetParts) {
    let last = parts.len().checked_sub(1);
    if let Some(last) = last
        && !parts.terminals[last]
    {
        parts.timeouts[last] = true;
    }
}

/// How an episode that just ended went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EpisodeEnd {
    /// Undiscounted return.
    pub episode_return: f64,
    /// Steps.
    pub length: usize,
    /// Whether the task's success criterion held on some step.
    pub success: bool,
}

/// An environment being acted in: its current observation and simulator state, and the
/// episode in progress. Resets itself (seeded from its own stream) after every episode end.
pub struct EnvRunner {
    env: Box<dyn Env>,
    resets: Rng,
    /// The seed the episode in progress was reset with.
    episode_seed: u64,
    observation: Vec<f32>,
    physics: Option<PhysicsState>,
    episode_return: f64,
    episode_length: usize,
    episode_success: bool,
    steps: u64,
}

impl EnvRunner {
    /// Starts the first episode of `env`, its reset seeds drawn from `seed`'s reset stream.
    pub fn new(env: Box<dyn Env>, seed: u64) -> Self {
        let mut resets = rng::stream(seed, STREAM_RESETS);
        let episode_seed = resets.random();
        Self::restore(env, resets, episode_seed, 0)
    }

    /// The runner [`EnvRunner::reset_state`] described, `steps` steps into its life, at the
    /// start of the episode `episode_seed` resets (every environment's reset is a function of
    /// its seed, so this is the same episode).
    pub fn restore(mut env: Box<dyn Env>, resets: Rng, episode_seed: u64, steps: u64) -> Self {
        let observation = env.reset(episode_seed);
        let physics = env.physics_state();
        Self {
            env,
            resets,
            episode_seed,
            observation,
            physics,
            episode_return: 0.0,
            episode_length: 0,
            episode_success: false,
            steps,
        }
    }

    /// Whether the episode in progress has taken no step yet.
    pub fn at_episode_start(&self) -> bool {
        self.episode_length == 0
    }

    /// The reset generator and the current episode's seed (see [`EnvRunner::restore`]).
    pub fn reset_state(&self) -> (Rng, u64) {
        (self.resets.clone(), self.episode_seed)
    }

    /// Steps taken since the runner was made.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Components per observation.
    pub fn obs_dim(&self) -> usize {
        self.env.obs_dim()
    }

    /// Components per action.
    pub fn act_dim(&self) -> usize {
        self.env.act_dim()
    }

    /// The observation the next action answers.
    pub fn observation(&self) -> &[f32] {
        &self.observation
    }

    /// An empty replay buffer for this environment's transitions, keeping simulator states
    /// when the environment has them.
    pub fn new_buffer(&self, capacity: usize) -> Result<ReplayBuffer, RunError> {
        let buffer = ReplayBuffer::new(self.obs_dim(), self.act_dim(), capacity)?;
        Ok(match &self.physics {
            Some(state) => buffer.with_physics(state.columns()),
            None => buffer,
        })
    }

    /// Takes `action`, stores the transition in `buffer`, and resets after an episode end,
    /// which it returns.
    ///
    /// # Errors
    /// [`RunError::Diverged`] for a non-finite action (the policy produced NaN).
    ///
    /// # Panics
    /// If `buffer` was not made by [`EnvRunner::new_buffer`] of an environment like this one.
    pub fn step(
        &mut self,
        action: &[f32],
        buffer: &mut ReplayBuffer,
    ) -> Result<Option<EpisodeEnd>, RunError> {
        self.steps += 1;
        if let Some(&bad) = action.iter().find(|a| !a.is_finite()) {
            return Err(RunError::Diverged {
                step: self.steps,
                term: "the policy's action".to_string(),
                value: f64::from(bad),
            });
        }
        let step = self.env.step(action);
        buffer.push(&Transition {
            observation: &self.observation,
            action,
            reward: step.reward,
            next_observation: &step.observation,
            terminal: step.terminated,
            timeout: step.truncated && !step.terminated,
            physics: self.physics.as_ref().map(PhysicsState::row),
        });
        self.episode_return += f64::from(step.reward);
        self.episode_length += 1;
        self.episode_success |= step.success;
        if !(step.terminated || step.truncated) {
            self.observation = step.observation;
            self.physics = self.env.physics_state();
            return Ok(None);
        }
        let end = EpisodeEnd {
            episode_return: self.episode_return,
            length: self.episode_length,
            success: self.episode_success,
        };
        self.episode_seed = self.resets.random();
        self.observation = self.env.reset(self.episode_seed);
        self.physics = self.env.physics_state();
        self.episode_return = 0.0;
        self.episode_length = 0;
        self.episode_success = false;
        Ok(Some(end))
    }
}

/// `transitions` steps of `act` (observation → action) in `env`, the last episode closed.
pub fn roll_out(
    env: Box<dyn Env>,
    seed: u64,
    transitions: usize,
    act: &mut dyn FnMut(&[f32], &mut [f32]),
) -> Result<(DatasetParts, Option<SimulatorStates>), RunError> {
    let mut runner = EnvRunner::new(env, seed);
    let mut buffer = runner.new_buffer(transitions)?;
    let mut action = vec![0.0; runner.act_dim()];
    for _ in 0..transitions {
        act(runner.observation(), &mut action);
        runner.step(&action, &mut buffer)?;
    }
    let (mut parts, physics) = buffer.to_parts();
    close_last_episode(&mut parts);
    Ok((parts, physics))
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
fn load_policy(
    config: &CollectConfig,
    env: &str,
) -> Result<(crate::analyses::views::LoadedAgent, Attributes), RunError> {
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
    use crate::envs::Step;
    use crate::envs::lineworld::{LINEWORLD_GOAL_REWARD, LINEWORLD_MAX_EPISODE_STEPS};

    #[test]
    fn rollouts_flag_time_limits_as_timeouts_and_close_the_last_episode() {
        let env = envs::make_env("lineworld").unwrap();
        let (parts, physics) = roll_out(env, 0, 450, &mut |_, action| action[0] = -1.0).unwrap();
        assert!(physics.is_none(), "lineworld has no simulator state");
        assert_eq!(parts.len(), 450);
        let limit = LINEWORLD_MAX_EPISODE_STEPS;
        let timeouts: Vec<usize> = (0..450).filter(|&i| parts.timeouts[i]).collect();
        assert_eq!(timeouts, vec![limit - 1, 2 * limit - 1, 449]);
        assert!(parts.terminals.iter().all(|&t| !t));
        assert_eq!(
            parts.observation(limit),
            &[0.0],
            "a reset follows the timeout"
        );
    }

    #[test]
    fn reaching_the_goal_is_a_terminal_and_the_next_row_starts_over() {
        let env = envs::make_env("lineworld").unwrap();
        let (parts, _) = roll_out(env, 0, 150, &mut |_, action| action[0] = 1.0).unwrap();
        assert!(parts.terminals[98] && !parts.timeouts[98]);
        assert_eq!(parts.rewards[98], LINEWORLD_GOAL_REWARD);
        assert_eq!(parts.observation(99), &[0.0]);
        assert!(parts.timeouts[149], "cut mid-episode");
        assert_eq!(parts.terminals.iter().filter(|&&t| t).count(), 1);
    }

    /// A one-dimensional world with a simulator state: qpos = position, qvel = last move.
    struct Slider {
        position: f64,
        velocity: f64,
        steps: usize,
    }

    impl Env for Slider {
        fn obs_dim(&self) -> usize {
            1
        }
        fn act_dim(&self) -> usize {
            1
        }
        fn max_episode_steps(&self) -> usize {
            3
        }
        fn reset(&mut self, _seed: u64) -> Vec<f32> {
            (self.position, self.velocity, self.steps) = (0.0, 0.0, 0);
            vec![0.0]
        }
        fn step(&mut self, action: &[f32]) -> Step {
            self.velocity = f64::from(action[0]);
            self.position += self.velocity;
            self.steps += 1;
            Step {
                observation: vec![self.position as f32],
                reward: 1.0,
                terminated: false,
                truncated: self.steps >= 3,
                success: false,
            }
        }
        fn physics_state(&self) -> Option<PhysicsState> {
            Some(PhysicsState {
                qpos: vec![self.position, -self.position],
                qvel: vec![self.velocity],
                extras: Vec::new(),
            })
        }
    }

    #[test]
    fn simulator_states_are_those_behind_each_observation() {
        let env = Box::new(Slider {
            position: 0.0,
            velocity: 0.0,
            steps: 0,
        });
        let (parts, physics) = roll_out(env, 0, 5, &mut |_, action| action[0] = 0.5).unwrap();
        let physics = physics.expect("the slider has a simulator state");
        assert_eq!((physics.nq, physics.nv, physics.len()), (2, 1, 5));
        for i in 0..5 {
            assert_eq!(
                physics.qpos[2 * i],
                f64::from(parts.observation(i)[0]),
                "row {i}"
            );
        }
        assert_eq!(physics.qvel, vec![0.0, 0.5, 0.5, 0.0, 0.5]);
        assert_eq!(parts.timeouts, vec![false, false, true, false, true]);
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
