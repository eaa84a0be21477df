//! Summary statistics of a [`Dataset`]: size, dimensions, episodes and their returns, the
//! ranges of rewards and actions, as `peerrl datasets info` prints them.

use serde::Serialize;

use super::dataset::Dataset;

/// Mean, standard deviation (population, NumPy's default `ddof = 0`), minimum and maximum of
/// a set of numbers, computed in `f64`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// Arithmetic mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest value.
    pub min: f64,
    /// Largest value.
    pub max: f64,
}

impl Summary {
    /// The summary of `values`.
    ///
    /// # Panics
    /// If `values` is empty: a [`Dataset`] always has a transition and an episode.
    pub fn of(values: &[f64]) -> Summary {
        assert!(!values.is_empty(), "a summary needs at least one value");
        let count = values.len() as f64;
        let mean = values.iter().sum::<f64>() / count;
        let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / count;
        Summary {
            mean,
            std: variance.sqrt(),
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// What a dataset holds, at a glance.
///
/// Episodes are split as [`Dataset::episode_returns`] splits them: an episode ends after a
/// transition flagged terminal or timeout, and rows after the last flag form one more,
/// unfinished episode.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetStats {
    /// Number of transitions.
    pub transitions: usize,
    /// Components per observation.
    pub obs_dim: usize,
    /// Components per action.
    pub act_dim: usize,
    /// Number of episodes, the unfinished trailing one included.
    pub episodes: usize,
    /// Transitions flagged terminal.
    pub terminals: usize,
    /// Transitions flagged timeout.
    pub timeouts: usize,
    /// Undiscounted return per episode.
    pub episode_returns: Summary,
    /// Transitions per episode.
    pub episode_lengths: Summary,
    /// Reward per transition.
    pub rewards: Summary,
    /// Smallest action component.
    pub action_min: f32,
    /// Largest action component.
    pub action_max: f32,
}

impl DatasetStats {
    /// The statistics of `dataset`.
    ///
    /// ```
    /// use peerrl::data::{Dataset, DatasetParts, DatasetStats};
    /// let dataset = Dataset::new(DatasetParts {
    ///     obs_dim: 1,
    ///     act_dim: 1,
    ///     observations: vec![0.0, 1.0, 2.0],
    ///     actions: vec![0.5, -1.0, 0.25],
    ///     rewards: vec![1.0, 2.0, 4.0],
    ///     next_observations: vec![1.0, 2.0, 3.0],
    ///     terminals: vec![false, true, false],
    ///     timeouts: vec![false, false, false],
    /// })?;
    /// let stats = DatasetStats::of(&dataset);
    /// assert_eq!((stats.episodes, stats.terminals, stats.timeouts), (2, 1, 0));
    /// assert_eq!((stats.episode_returns.min, stats.episode_returns.max), (3.0, 4.0));
    /// assert_eq!((stats.action_min, stats.action_max), (-1.0, 0.5));
    /// # Ok::<(), peerrl::data::DataError>(())
    /// ```
    pub fn of(dataset: &Dataset) -> DatasetStats {
        let mut returns = Vec::new();
        let mut lengths = Vec::new();
        let (mut current_return, mut current_length) = (0.0f64, 0usize);
        for i in 0..dataset.len() {
            current_return += f64::from(dataset.rewards()[i]);
            current_length += 1;
            if dataset.terminals()[i] || dataset.timeouts()[i] {
                returns.push(current_return);
                lengths.push(current_length as f64);
                (current_return, current_length) = (0.0, 0);
            }
        }
        if current_length > 0 {
            returns.push(current_return);
            lengths.push(current_length as f64);
        }
        let rewards: Vec<f64> = dataset.rewards().iter().map(|&r| f64::from(r)).collect();
        let count = |flags: &[bool]| flags.iter().filter(|&&flag| flag).count();
        DatasetStats {
            transitions: dataset.len(),
            obs_dim: dataset.obs_dim(),
            act_dim: dataset.act_dim(),
            episodes: returns.len(),
            terminals: count(dataset.terminals()),
            timeouts: count(dataset.timeouts()),
            episode_returns: Summary::of(&returns),
            episode_lengths: Summary::of(&lengths),
            rewards: Summary::of(&rewards),
            action_min: dataset
                .actions()
                .iter()
                .copied()
                .fold(f32::INFINITY, f32::min),
            action_max: dataset
                .actions()
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max),
        }
    }
}

/// One `name: value` line per statistic.
impl std::fmt::Display for DatasetStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let summary = |s: &Summary| {
            format!(
                "mean {:.3}, std {:.3}, min {:.3}, max {:.3}",
                s.mean, s.std, s.min, s.max
            )
        };
        writeln!(f, "transitions: {}", self.transitions)?;
        writeln!(f, "obs_dim: {}", self.obs_dim)?;
        writeln!(f, "act_dim: {}", self.act_dim)?;
        writeln!(
            f,
            "episodes: {} ({} terminals, {} timeouts)",
            self.episodes, self.terminals, self.timeouts
        )?;
        writeln!(f, "episode returns: {}", summary(&self.episode_returns))?;
        writeln!(f, "episode lengths: {}", summary(&self.episode_lengths))?;
        writeln!(f, "rewards: {}", summary(&self.rewards))?;
        writeln!(
            f,
            "actions: min {}, max {}",
            self.action_min, self.action_max
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetParts;

    #[test]
    fn summary_uses_the_population_standard_deviation() {
        let summary = Summary::of(&[1.0, 3.0]);
        assert_eq!(
            summary,
            Summary {
                mean: 2.0,
                std: 1.0,
                min: 1.0,
                max: 3.0
            }
        );
    }

    #[test]
    fn stats_count_episodes_ended_by_terminals_timeouts_and_the_trailing_rows() {
        let rows = 6;
        let dataset = Dataset::new(DatasetParts {
            obs_dim: 1,
            act_dim: 2,
            observations: vec![0.0; rows],
            actions: vec![0.0, 0.5, -0.25, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            rewards: vec![1.0, 1.0, -2.0, 3.0, 0.5, 0.5],
            next_observations: vec![0.0; rows],
            terminals: vec![false, true, false, false, false, false],
            timeouts: vec![false, false, false, true, false, false],
        })
        .unwrap();
        let stats = DatasetStats::of(&dataset);
        assert_eq!(stats.episodes, 3);
        assert_eq!((stats.terminals, stats.timeouts), (1, 1));
        assert_eq!(stats.episode_returns.min, 1.0);
        assert_eq!(stats.episode_returns.max, 2.0);
        assert_eq!(stats.episode_lengths.mean, 2.0);
        assert_eq!((stats.rewards.min, stats.rewards.max), (-2.0, 3.0));
        assert_eq!((stats.action_min, stats.action_max), (-0.25, 1.0));
        assert!(
            stats
                .to_string()
                .contains("episodes: 3 (1 terminals, 1 timeouts)")
        );
    }
}
