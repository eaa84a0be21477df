//! Minibatches of transitions, drawn into reusable buffers.
//!
//! Training draws one batch per step, so [`Dataset::sample_into`] (and
//! [`ReplayBuffer::sample_into`](super::ReplayBuffer::sample_into), through the same code) fills
//! a [`Batch`] allocated once before the loop. Sampling is uniform with replacement, as in the
//! TD3+BC reference code.

use rand::Rng as _;

use super::dataset::Dataset;
use crate::rng::Rng;

/// A minibatch of transitions, row-major like [`Dataset`].
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Number of transitions.
    pub size: usize,
    /// Components per observation.
    pub obs_dim: usize,
    /// Components per action.
    pub act_dim: usize,
    /// Dataset row of each transition, `[size]`.
    pub indices: Vec<usize>,
    /// `[size, obs_dim]` states.
    pub observations: Vec<f32>,
    /// `[size, act_dim]` actions.
    pub actions: Vec<f32>,
    /// `[size]` rewards.
    pub rewards: Vec<f32>,
    /// `[size, obs_dim]` successor states.
    pub next_observations: Vec<f32>,
    /// `[size]` bootstrap mask `1 - terminal`; a timeout is not terminal and keeps 1.
    pub not_done: Vec<f32>,
}

impl Batch {
    /// A zero-filled batch of `size` transitions.
    pub fn new(size: usize, obs_dim: usize, act_dim: usize) -> Batch {
        Batch {
            size,
            obs_dim,
            act_dim,
            indices: vec![0; size],
            observations: vec![0.0; size * obs_dim],
            actions: vec![0.0; size * act_dim],
            rewards: vec![0.0; size],
            next_observations: vec![0.0; size * obs_dim],
            not_done: vec![0.0; size],
        }
    }

    fn resize(&mut self, size: usize) {
        self.size = size;
        self.indices.resize(size, 0);
        self.observations.resize(size * self.obs_dim, 0.0);
        self.actions.resize(size * self.act_dim, 0.0);
        self.rewards.resize(size, 0.0);
        self.next_observations.resize(size * self.obs_dim, 0.0);
        self.not_done.resize(size, 0.0);
    }
}

/// Row access that batch sampling needs, so [`Dataset`] and the replay buffer share one sampler.
pub(super) trait TransitionRows {
    /// Rows available to sample.
    fn row_count(&self) -> usize;
    /// `(obs_dim, act_dim)`.
    fn dims(&self) -> (usize, usize);
    /// State of row `i`.
    fn observation_row(&self, i: usize) -> &[f32];
    /// Action of row `i`.
    fn action_row(&self, i: usize) -> &[f32];
    /// Successor state of row `i`.
    fn next_observation_row(&self, i: usize) -> &[f32];
    /// Reward of row `i`.
    fn reward_at(&self, i: usize) -> f32;
    /// Whether row `i` ends its episode in a terminal state.
    fn terminal_at(&self, i: usize) -> bool;
}

/// Fills `batch` with `batch.size` rows of `source` drawn uniformly with replacement.
///
/// # Panics
/// As [`Dataset::sample_into`]; also if `source` has no rows.
pub(super) fn sample_rows_into(source: &impl TransitionRows, rng: &mut Rng, batch: &mut Batch) {
    assert_eq!(
        batch.indices.len(),
        batch.size,
        "batch buffers do not match its size"
    );
    for index in batch.indices.iter_mut() {
        *index = rng.random_range(0..source.row_count());
    }
    copy_rows(source, batch);
}

fn copy_rows(source: &impl TransitionRows, batch: &mut Batch) {
    let (obs_dim, act_dim) = source.dims();
    assert_eq!(
        batch.obs_dim, obs_dim,
        "batch obs_dim differs from the dataset's"
    );
    assert_eq!(
        batch.act_dim, act_dim,
        "batch act_dim differs from the dataset's"
    );
    for (slot, &row) in batch.indices.iter().enumerate() {
        batch.observations[slot * obs_dim..(slot + 1) * obs_dim]
            .copy_from_slice(source.observation_row(row));
        batch.next_observations[slot * obs_dim..(slot + 1) * obs_dim]
            .copy_from_slice(source.next_observation_row(row));
        batch.actions[slot * act_dim..(slot + 1) * act_dim].copy_from_slice(source.action_row(row));
        batch.rewards[slot] = source.reward_at(row);
        batch.not_done[slot] = if source.terminal_at(row) { 0.0 } else { 1.0 };
    }
}

impl TransitionRows for Dataset {
    fn row_count(&self) -> usize {
        self.len()
    }

    fn dims(&self) -> (usize, usize) {
        (self.obs_dim(), self.act_dim())
    }

    fn observation_row(&self, i: usize) -> &[f32] {
        self.observation(i)
    }

    fn action_row(&self, i: usize) -> &[f32] {
        self.action(i)
    }

    fn next_observation_row(&self, i: usize) -> &[f32] {
        self.next_observation(i)
    }

    fn reward_at(&self, i: usize) -> f32 {
        self.rewards()[i]
    }

    fn terminal_at(&self, i: usize) -> bool {
        self.terminals()[i]
    }
}

impl Dataset {
    /// Fills `batch` with `batch.size` rows drawn uniformly with replacement; allocates nothing.
    ///
    /// # Panics
    /// If the batch's `obs_dim`/`act_dim` differ from the dataset's, or its buffers are not
    /// sized for `batch.size` (as [`Batch::new`] sizes them).
    pub fn sample_into(&self, rng: &mut Rng, batch: &mut Batch) {
        sample_rows_into(self, rng, batch);
    }

    /// Fills `batch` with the given rows, in order; the batch takes `indices.len()` as its size
    /// and reuses its buffers (allocating only to grow them).
    ///
    /// # Panics
    /// If an index is out of range, or the batch's `obs_dim`/`act_dim` differ from the dataset's.
    pub fn gather_into(&self, indices: &[usize], batch: &mut Batch) {
        batch.resize(indices.len());
        batch.indices.copy_from_slice(indices);
        copy_rows(self, batch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::dataset::tests::small_parts;
    use crate::rng::seeded;

    fn dataset_with_rows(rows: usize) -> Dataset {
        Dataset::new(crate::data::DatasetParts {
            obs_dim: 2,
            act_dim: 1,
            observations: (0..rows * 2).map(|v| v as f32).collect(),
            actions: (0..rows)
                .map(|i| if i % 2 == 0 { -1.0 } else { 1.0 })
                .collect(),
            rewards: (0..rows).map(|i| i as f32).collect(),
            next_observations: (0..rows * 2).map(|v| v as f32 + 0.5).collect(),
            terminals: (0..rows).map(|i| i % 3 == 0).collect(),
            timeouts: (0..rows).map(|i| i % 3 == 1).collect(),
        })
        .unwrap()
    }

    #[test]
    fn sampler_is_reproducible_under_seed() {
        let dataset = dataset_with_rows(100);
        let mut first = Batch::new(64, 2, 1);
        let mut second = Batch::new(64, 2, 1);
        dataset.sample_into(&mut seeded(11), &mut first);
        dataset.sample_into(&mut seeded(11), &mut second);
        assert_eq!(first, second);
        let mut other_seed = Batch::new(64, 2, 1);
        dataset.sample_into(&mut seeded(12), &mut other_seed);
        assert_ne!(first.indices, other_seed.indices);
    }

    #[test]
    fn sampler_draws_only_valid_rows() {
        let dataset = dataset_with_rows(7);
        let mut batch = Batch::new(256, 2, 1);
        let mut rng = seeded(3);
        let mut seen = [false; 7];
        for _ in 0..4 {
            dataset.sample_into(&mut rng, &mut batch);
            for (slot, &row) in batch.indices.iter().enumerate() {
                assert!(row < dataset.len());
                seen[row] = true;
                assert_eq!(
                    &batch.observations[slot * 2..slot * 2 + 2],
                    dataset.observation(row)
                );
                assert_eq!(
                    &batch.next_observations[slot * 2..slot * 2 + 2],
                    dataset.next_observation(row)
                );
                assert_eq!(batch.actions[slot], dataset.action(row)[0]);
                assert_eq!(batch.rewards[slot], dataset.rewards()[row]);
            }
        }
        assert!(
            seen.iter().all(|&s| s),
            "1024 uniform draws over 7 rows hit every row"
        );
    }

    #[test]
    fn not_done_is_zero_only_at_terminals_not_at_timeouts() {
        let mut parts = small_parts();
        parts.timeouts = vec![true, false, false];
        let dataset = Dataset::new(parts).unwrap();
        let mut batch = Batch::new(0, 2, 1);
        dataset.gather_into(&[0, 1, 2, 1], &mut batch);
        assert_eq!(batch.size, 4);
        assert_eq!(batch.indices, vec![0, 1, 2, 1]);
        assert_eq!(batch.not_done, vec![1.0, 0.0, 1.0, 0.0]);
        assert_eq!(
            batch.observations,
            vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 2.0, 3.0]
        );
        assert_eq!(batch.rewards, vec![1.0, 2.0, 4.0, 2.0]);
    }
}
