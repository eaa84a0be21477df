//! Acting in an environment with a policy. Evaluation: episodes of the deterministic policy, in
//! parallel, with the training normaliser ([`evaluate`], and [`evaluate_agent`] for an agent
//! read back from a checkpoint). Behaviour: an [`EnvRunner`] steps an environment with the
//! actions of a behaviour policy (`Algorithm::explore`) into a replay buffer, as online
//! training, fine-tuning and dataset collection do; the buffer's transitions are then written
//! out as a D4RL file ([`write_collected`]).

use std::path::Path;

use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::algos::Policy;
use crate::data::{
    D4rlMetadata, Dataset, DatasetParts, Normalizer, ReplayBuffer, SimulatorStates, Transition,
    write_d4rl_with_states,
};
use crate::envs::{self, Env, PhysicsState};
use crate::rng::{self, Rng};

use super::RunError;
use super::checkpoint::{LoadedAgent, make_env_for_agent};

/// The outcome of one evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalResult {
    /// Mean undiscounted episode return.
    pub mean_return: f64,
    /// Population standard deviation of the returns.
    pub std_return: f64,
    /// Share of episodes that met the task's success criterion.
    pub success_rate: f64,
    /// Mean episode length in steps.
    pub mean_length: f64,
    /// Every episode's return, in episode order.
    pub returns: Vec<f64>,
    /// The mean return on D4RL's normalised scale (0 = random, 100 = expert), for tasks with
    /// reference returns (see [`envs::scores`]).
    #[serde(default)]
    pub normalized_score: Option<f64>,
}

impl EvalResult {
    /// The row `eval.csv` records for an evaluation at `step`; the normalised score is a column
    /// only for tasks that have one, so every row of a run has the same columns.
    pub fn log_row(&self, step: u64) -> Vec<(String, f64)> {
        let mut row = vec![
            ("step".to_string(), step as f64),
            ("mean_return".to_string(), self.mean_return),
            ("std_return".to_string(), self.std_return),
            ("success_rate".to_string(), self.success_rate),
            ("mean_length".to_string(), self.mean_length),
        ];
        if let Some(score) = self.normalized_score {
            row.push(("normalized_score".to_string(), score));
        }
        row
    }
}

/// One episode's trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Observations visited, the first after reset, `[steps + 1, obs_dim]` (raw, not normalised).
    pub observations: Vec<f32>,
    /// The undiscounted return.
    pub episode_return: f64,
    /// Steps taken.
    pub length: usize,
    /// Whether it ended in success.
    pub success: bool,
}

/// Runs one episode of `policy` in `env` from `reset(seed)`.
pub fn run_episode(
    policy: &dyn Policy,
    normalizer: &Normalizer,
    env: &mut dyn Env,
    seed: u64,
) -> Episode {
    let obs_dim = env.obs_dim();
    let mut observation = env.reset(seed);
    let mut observations = observation.clone();
    let mut normalized = vec![0.0; obs_dim];
    let mut action = vec![0.0; env.act_dim()];
    let mut episode_return = 0.0;
    let mut length = 0;
    let mut success = false;
    loop {
        normalizer.normalize(&observation, &mut normalized);
        policy.act(&normalized, 1, &mut action);
        let step = env.step(&action);
        episode_return += f64::from(step.reward);
        length += 1;
        success |= step.success;
        observations.extend_from_slice(&step.observation);
        observation = step.observation;
        if step.terminated || step.truncated {
            break;
        }
    }
    Episode {
        observations,
        episode_return,
        length,
        success,
    }
}

/// Runs `episodes` episodes of `policy` in the environment `env_name`, episode `i` seeded with
/// `seed + i`, on all cores.
pub fn episodes(
    policy: &dyn Policy,
    normalizer: &Normalizer,
    env_name: &str,
    episodes: usize,
    seed: u64,
) -> Result<Vec<Episode>, RunError> {
    // Fail on a bad name once, before the threads start.
    envs::make_env(env_name)?;
    (0..episodes)
        .into_par_iter()
        .map(|i| {
            let mut env = envs::make_env(env_name)?;
            Ok(run_episode(
                policy,
                normalizer,
                env.as_mut(),
                seed + i as u64,
            ))
        })
        .collect()
}

/// The seed of the evaluation a run of seed `run_seed` does at `step`: a function of both, so
/// an evaluation repeated (after a resume) plays the same episodes.
pub fn evaluation_seed(run_seed: u64, step: u64) -> u64 {
    run_seed.wrapping_mul(1_000_003).wrapping_add(step)
}

/// Evaluates `policy` over `count` episodes.
pub fn evaluate(
    policy: &dyn Policy,
    normalizer: &Normalizer,
    env_name: &str,
    count: usize,
    seed: u64,
) -> Result<EvalResult, RunError> {
    let runs = episodes(policy, normalizer, env_name, count, seed)?;
    let n = runs.len().max(1) as f64;
    let returns: Vec<f64> = runs.iter().map(|e| e.episode_return).collect();
    let mean_return = returns.iter().sum::<f64>() / n;
    let variance = returns
        .iter()
        .map(|r| (r - mean_return).powi(2))
        .sum::<f64>()
        / n;
    Ok(EvalResult {
        mean_return,
        std_return: variance.sqrt(),
        success_rate: runs.iter().filter(|e| e.success).count() as f64 / n,
        mean_length: runs.iter().map(|e| e.length as f64).sum::<f64>() / n,
        returns,
        normalized_score: envs::scores::normalized_score(env_name, mean_return),
    })
}

/// Evaluates a loaded agent in `env` (default: the environment it was trained for).
pub fn evaluate_agent(
    agent: &LoadedAgent,
    env: Option<&str>,
    count: usize,
    seed: u64,
) -> Result<EvalResult, RunError> {
    let env = env
        .map(str::to_string)
        .or_else(|| agent.sidecar.env.clone())
        .ok_or_else(|| {
            RunError::Config("the checkpoint names no environment; pass --env".to_string())
        })?;
    make_env_for_agent(&agent.path, &agent.sidecar, &env)?;
    let policy = agent.algorithm.policy();
    evaluate(policy.as_ref(), agent.normalizer(), &env, count, seed)
}

/// The random stream of the actions taken: warm-up draws and `explore` noise.
pub(crate) const STREAM_ACTIONS: u64 = 3;
/// The random stream of the seeds episodes reset with.
pub(crate) const STREAM_RESETS: u64 = 4;

/// The first `count` seeds the episodes of an [`EnvRunner`] made with `seed` reset with, in
/// order: those of `peerrl datasets collect --seed S` (random, medium, expert) and of an online
/// run of seed S, so that another program can play the same episodes.
pub fn episode_seeds(seed: u64, count: usize) -> Vec<u64> {
    let mut resets = rng::stream(seed, STREAM_RESETS);
    (0..count).map(|_| resets.random()).collect()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::Step;
    use crate::envs::lineworld::{LINEWORLD_GOAL_REWARD, LINEWORLD_MAX_EPISODE_STEPS};

    #[test]
    fn episode_seeds_are_the_seeds_a_runner_resets_with() {
        let mut runner = EnvRunner::new(envs::make_env("lineworld").unwrap(), 7);
        let mut buffer = runner.new_buffer(3 * LINEWORLD_MAX_EPISODE_STEPS).unwrap();
        let mut seeds = vec![runner.reset_state().1];
        while seeds.len() < 3 {
            if runner.step(&[-1.0], &mut buffer).unwrap().is_some() {
                seeds.push(runner.reset_state().1);
            }
        }
        assert_eq!(episode_seeds(7, 3), seeds);
        assert_ne!(seeds[0], seeds[1]);
        assert_ne!(episode_seeds(8, 1)[0], seeds[0]);
    }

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
}
