//! Policy evaluation: episodes in the environment, in parallel, with the training normaliser.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::algos::Policy;
use crate::data::Normalizer;
use crate::envs::{self, Env};

use super::RunError;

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
