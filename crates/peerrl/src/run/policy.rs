//! A trained policy read back from a checkpoint, as a user acts with it: raw observations in,
//! the deterministic actions `peerrl eval` takes out, the training normaliser applied between.
//!
//! [`Policy::load`] reads a checkpoint sidecar (`step_*.json`) or a run directory (its newest
//! checkpoint), as `peerrl eval` does. [`Policy::act`] acts on a batch; each row is acted on
//! alone, one row at a time as an evaluation episode steps, because the matrix products of a
//! batch of one and of many rows may round differently in the last bit, and the actions must be
//! exactly those of an evaluation. Rows are spread over the cores.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::algos;
use crate::data::Normalizer;

use super::RunError;
use super::checkpoint::{LoadedAgent, Sidecar, load_agent};

/// The deterministic policy of a checkpoint with the normaliser it was trained with.
pub struct Policy {
    path: PathBuf,
    sidecar: Sidecar,
    actor: Box<dyn algos::Policy>,
}

impl Policy {
    /// Reads the policy of a checkpoint sidecar, or of the newest checkpoint of a run directory.
    pub fn load(path: &Path) -> Result<Self, RunError> {
        Ok(Self::from_agent(&load_agent(path)?))
    }

    /// The deterministic policy of an agent already read back.
    pub fn from_agent(agent: &LoadedAgent) -> Self {
        Self {
            path: agent.path.clone(),
            sidecar: agent.sidecar.clone(),
            actor: agent.algorithm.policy(),
        }
    }

    /// The sidecar it was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Its checkpoint's sidecar: algorithm, step, environment, configuration.
    pub fn sidecar(&self) -> &Sidecar {
        &self.sidecar
    }

    /// The normaliser applied to observations before the actor sees them.
    pub fn normalizer(&self) -> &Normalizer {
        &self.sidecar.normalizer
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.sidecar.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.sidecar.act_dim
    }

    /// The deterministic actions (`[rows, act_dim]`, row-major) for the raw observations
    /// `observations` (`[rows, obs_dim]`, row-major, as the environment returns them).
    ///
    /// `observations` must hold a whole number of rows; anything else is refused as
    /// [`RunError::Config`] naming both sizes.
    pub fn act(&self, observations: &[f32]) -> Result<Vec<f32>, RunError> {
        let (obs_dim, act_dim) = (self.obs_dim(), self.act_dim());
        if !observations.len().is_multiple_of(obs_dim) {
            return Err(RunError::Config(format!(
                "{} observation values are not a whole number of rows of obs_dim {obs_dim} \
                 (the policy of {})",
                observations.len(),
                self.path.display()
            )));
        }
        let mut actions = vec![0.0; observations.len() / obs_dim * act_dim];
        observations
            .par_chunks_exact(obs_dim)
            .zip(actions.par_chunks_exact_mut(act_dim))
            .for_each_init(
                || vec![0.0; obs_dim],
                |normalized, (observation, action)| {
                    self.normalizer().normalize(observation, normalized);
                    self.actor.act(normalized, 1, action);
                },
            );
        Ok(actions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::make_env;
    use crate::run::TrainConfig;
    use crate::run::checkpoint::{RunInfo, save};
    use crate::run::config::build_algorithm;
    use crate::run::rollout::run_episode;

    /// Saves a fresh agent of `algo` (obs_dim 2, act_dim 2, for gridworld) with a normaliser
    /// far from the identity into `dir`; returns the sidecar path.
    fn save_agent(dir: &Path, algo: &str, step: u64) -> PathBuf {
        let config = TrainConfig::resolve(None, &[format!("algo=\"{algo}\"")]).expect("valid");
        let algorithm = build_algorithm(&config, 2, 2, None, None).expect("builds");
        let normalizer = Normalizer::from_observations(&[0.0, 1.0, 4.0, 8.0, 2.0, 3.0], 2, 1e-3);
        let info = RunInfo {
            config: &config,
            normalizer: &normalizer,
            obs_dim: 2,
            act_dim: 2,
            env: Some("gridworld"),
        };
        save(dir, step, algorithm.as_ref(), &info, None).expect("saves")
    }

    fn observations() -> Vec<f32> {
        (0..40).map(|i| (i as f32 * 0.37).sin() * 8.0).collect()
    }

    #[test]
    fn act_equals_the_agents_action_on_observations_normalised_by_hand() {
        for algo in ["td3-bc", "sac-n", "iql", "bc"] {
            let dir = tempfile::tempdir().expect("temp dir");
            let sidecar = save_agent(dir.path(), algo, 5);
            let agent = load_agent(&sidecar).expect("loads");
            let policy = Policy::load(&sidecar).expect("loads");
            let raw = observations();
            let actions = policy.act(&raw).expect("acts");
            assert_eq!(actions.len(), raw.len());
            let (mean, std) = (agent.normalizer().mean(), agent.normalizer().std());
            let actor = agent.algorithm.policy();
            for (observation, action) in raw.chunks(2).zip(actions.chunks(2)) {
                let normalized: Vec<f32> = (0..2)
                    .map(|j| (observation[j] - mean[j]) / std[j])
                    .collect();
                let mut expected = [0.0; 2];
                actor.act(&normalized, 1, &mut expected);
                assert_eq!(action, expected, "{algo}");
            }
            assert_ne!(
                mean,
                [0.0, 0.0],
                "the normaliser is not the identity, so the test sees it applied"
            );
        }
    }

    #[test]
    fn act_gives_the_actions_of_an_evaluation_episode() {
        let dir = tempfile::tempdir().expect("temp dir");
        let sidecar = save_agent(dir.path(), "td3-bc", 5);
        let agent = load_agent(&sidecar).expect("loads");
        let policy = Policy::from_agent(&agent);
        let mut env = make_env("gridworld").expect("an env");
        let episode = run_episode(
            agent.algorithm.policy().as_ref(),
            agent.normalizer(),
            env.as_mut(),
            3,
        );
        let visited = &episode.observations[..episode.length * 2];
        let actions = policy.act(visited).expect("acts");
        let mut replay = make_env("gridworld").expect("an env");
        let mut observation = replay.reset(3);
        for (t, action) in actions.chunks(2).enumerate() {
            assert_eq!(observation, &visited[t * 2..t * 2 + 2]);
            observation = replay.step(action).observation;
        }
        assert_eq!(observation, &episode.observations[episode.length * 2..]);
    }

    #[test]
    fn a_run_directory_gives_its_newest_checkpoints_policy() {
        let dir = tempfile::tempdir().expect("temp dir");
        save_agent(dir.path(), "td3-bc", 5);
        let newest = save_agent(dir.path(), "bc", 9);
        let policy = Policy::load(dir.path()).expect("loads");
        assert_eq!(policy.path(), newest);
        assert_eq!(policy.sidecar().step, 9);
        assert_eq!(policy.sidecar().algorithm, "bc");
        assert_eq!((policy.obs_dim(), policy.act_dim()), (2, 2));
    }

    #[test]
    fn observations_not_a_whole_number_of_rows_are_refused() {
        let dir = tempfile::tempdir().expect("temp dir");
        let policy = Policy::load(&save_agent(dir.path(), "bc", 1)).expect("loads");
        let message = policy.act(&[1.0, 2.0, 3.0]).unwrap_err().to_string();
        assert!(message.contains("3 observation values"), "{message}");
        assert!(message.contains("obs_dim 2"), "{message}");
        assert!(policy.act(&[]).expect("no rows").is_empty());
    }
}
