//! The validated transition dataset: a structure of arrays with one row per transition.

use sha2::{Digest, Sha256};

use super::DataError;
use super::normalize::Normalizer;
use super::rewards::RewardNormalizer;
use crate::hex::lower_hex;

/// The raw arrays of a dataset, before validation or after [`Dataset::into_parts`].
///
/// Row `i` of every field describes transition `i`: `observations[i*obs_dim..(i+1)*obs_dim]`,
/// `actions[i*act_dim..(i+1)*act_dim]`, `rewards[i]`, and so on.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct DatasetParts {
    /// Components per observation.
    pub obs_dim: usize,
    /// Components per action.
    pub act_dim: usize,
    /// Row-major `[n, obs_dim]` states.
    pub observations: Vec<f32>,
    /// Row-major `[n, act_dim]` actions, each component in `[-1, 1]`.
    pub actions: Vec<f32>,
    /// `[n]` rewards.
    pub rewards: Vec<f32>,
    /// Row-major `[n, obs_dim]` successor states.
    pub next_observations: Vec<f32>,
    /// `[n]`: the episode terminated (a true end, no bootstrapping) after this transition.
    pub terminals: Vec<bool>,
    /// `[n]`: the episode was truncated (time limit) after this transition; not a terminal.
    pub timeouts: Vec<bool>,
}

impl DatasetParts {
    /// No transitions yet, with the given dimensions; fill with [`DatasetParts::push`].
    pub fn empty(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            ..Self::default()
        }
    }

    /// Number of transitions (the length of `rewards`).
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are no transitions.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Appends one transition.
    ///
    /// # Panics
    /// If a slice's length differs from `obs_dim` or `act_dim`: generators build each transition
    /// from their environment's own dimensions, so a mismatch is a bug.
    pub fn push(
        &mut self,
        observation: &[f32],
        action: &[f32],
        reward: f32,
        next_observation: &[f32],
        terminal: bool,
        timeout: bool,
    ) {
        assert_eq!(observation.len(), self.obs_dim, "observation length");
        assert_eq!(action.len(), self.act_dim, "action length");
        assert_eq!(
            next_observation.len(),
            self.obs_dim,
            "next observation length"
        );
        self.observations.extend_from_slice(observation);
        self.actions.extend_from_slice(action);
        self.rewards.push(reward);
        self.next_observations.extend_from_slice(next_observation);
        self.terminals.push(terminal);
        self.timeouts.push(timeout);
    }

    /// State of transition `i`.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn observation(&self, i: usize) -> &[f32] {
        &self.observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// Action of transition `i`.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// Successor state of transition `i`.
    ///
    /// # Panics
    /// If `i >= self.len()`.
    pub fn next_observation(&self, i: usize) -> &[f32] {
        &self.next_observations[i * self.obs_dim..(i + 1) * self.obs_dim]
    }
}

/// A validated set of transitions `(s, a, r, s', terminal, timeout)`.
///
/// Built only through [`Dataset::new`], so every instance has at least one transition, non-zero
/// dimensions, agreeing lengths, finite values and actions in `[-1, 1]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    parts: DatasetParts,
}

/// A dataset reads as its validated parts (`len`, `observation(i)`, ... and the fields), but only
/// [`Dataset::new`] makes one, so the parts cannot be changed without validating again.
impl std::ops::Deref for Dataset {
    type Target = DatasetParts;

    fn deref(&self) -> &DatasetParts {
        &self.parts
    }
}

impl Dataset {
    /// Validates `parts` and wraps them.
    ///
    /// # Errors
    /// [`DataError::Empty`] for no rewards, [`DataError::ZeroDimension`] for a zero `obs_dim` or
    /// `act_dim`, [`DataError::LengthMismatch`] when a field's length is not `rewards.len()` times
    /// its row width, [`DataError::NonFinite`] for the first NaN or infinity (field, row, column),
    /// [`DataError::ActionOutOfBounds`] for the first action component outside `[-1, 1]`.
    ///
    /// ```
    /// use peerrl::data::{Dataset, DatasetParts};
    /// let dataset = Dataset::new(DatasetParts {
    ///     obs_dim: 1,
    ///     act_dim: 1,
    ///     observations: vec![0.0, 1.0],
    ///     actions: vec![1.0, -1.0],
    ///     rewards: vec![0.0, 5.0],
    ///     next_observations: vec![1.0, 0.0],
    ///     terminals: vec![false, true],
    ///     timeouts: vec![false, false],
    /// })?;
    /// assert_eq!(dataset.len(), 2);
    /// assert_eq!(dataset.episode_returns(), vec![5.0]);
    /// # Ok::<(), peerrl::data::DataError>(())
    /// ```
    pub fn new(parts: DatasetParts) -> Result<Dataset, DataError> {
        let rows = parts.rewards.len();
        if rows == 0 {
            return Err(DataError::Empty);
        }
        if parts.obs_dim == 0 {
            return Err(DataError::ZeroDimension { field: "obs_dim" });
        }
        if parts.act_dim == 0 {
            return Err(DataError::ZeroDimension { field: "act_dim" });
        }
        check_length(
            "observations",
            parts.observations.len(),
            rows,
            parts.obs_dim,
        )?;
        check_length("actions", parts.actions.len(), rows, parts.act_dim)?;
        check_length(
            "next_observations",
            parts.next_observations.len(),
            rows,
            parts.obs_dim,
        )?;
        check_length("terminals", parts.terminals.len(), rows, 1)?;
        check_length("timeouts", parts.timeouts.len(), rows, 1)?;
        check_finite("observations", &parts.observations, parts.obs_dim)?;
        check_finite("actions", &parts.actions, parts.act_dim)?;
        check_finite("rewards", &parts.rewards, 1)?;
        check_finite("next_observations", &parts.next_observations, parts.obs_dim)?;
        if let Some(position) = parts.actions.iter().position(|a| !(-1.0..=1.0).contains(a)) {
            return Err(DataError::ActionOutOfBounds {
                row: position / parts.act_dim,
                column: position % parts.act_dim,
                value: parts.actions[position],
            });
        }
        Ok(Dataset { parts })
    }

    /// Components per observation.
    pub fn obs_dim(&self) -> usize {
        self.parts.obs_dim
    }

    /// Components per action.
    pub fn act_dim(&self) -> usize {
        self.parts.act_dim
    }

    /// All states, row-major `[len, obs_dim]`.
    pub fn observations(&self) -> &[f32] {
        &self.parts.observations
    }

    /// All actions, row-major `[len, act_dim]`.
    pub fn actions(&self) -> &[f32] {
        &self.parts.actions
    }

    /// All rewards, `[len]`.
    pub fn rewards(&self) -> &[f32] {
        &self.parts.rewards
    }

    /// All successor states, row-major `[len, obs_dim]`.
    pub fn next_observations(&self) -> &[f32] {
        &self.parts.next_observations
    }

    /// Terminal flags, `[len]`.
    pub fn terminals(&self) -> &[bool] {
        &self.parts.terminals
    }

    /// Time-limit truncation flags, `[len]`.
    pub fn timeouts(&self) -> &[bool] {
        &self.parts.timeouts
    }

    /// Gives the arrays back, e.g. to edit them and validate again with [`Dataset::new`].
    pub fn into_parts(self) -> DatasetParts {
        self.parts
    }

    /// The dataset with its observations and next observations standardised by `normalizer`,
    /// in place (a 1M-transition dataset's observations are a hundred megabytes; clone first to
    /// keep the raw ones).
    ///
    /// # Panics
    /// If `normalizer.dim() != self.obs_dim()`.
    pub fn with_normalized_observations(mut self, normalizer: &Normalizer) -> Dataset {
        assert_eq!(
            normalizer.dim(),
            self.parts.obs_dim,
            "normalizer dimension must equal the dataset's obs_dim"
        );
        normalizer.normalize_in_place(&mut self.parts.observations);
        normalizer.normalize_in_place(&mut self.parts.next_observations);
        self
    }

    /// The dataset with every reward r replaced by `scale · r + shift`, in place: the reward
    /// conventions of offline-RL papers (IQL's and CORL's `r − 1` on AntMaze).
    pub fn with_transformed_rewards(mut self, scale: f32, shift: f32) -> Dataset {
        if (scale, shift) != (1.0, 0.0) {
            for r in &mut self.parts.rewards {
                *r = scale * *r + shift;
            }
        }
        self
    }

    /// The dataset with every reward r replaced by `normalizer.apply(r)`, in place (see
    /// [`RewardNormalization::fit`](super::RewardNormalization::fit), which checks that the
    /// results are finite).
    pub fn with_normalized_rewards(mut self, normalizer: &RewardNormalizer) -> Dataset {
        if *normalizer != RewardNormalizer::Identity {
            for r in &mut self.parts.rewards {
                *r = normalizer.apply(*r);
            }
        }
        self
    }

    /// The SHA-256, in lowercase hex, of the transitions themselves: what tells two files, made
    /// on two machines or with other metadata, apart only where their contents differ. It hashes
    /// the tag `peerrl-dataset-v1`, `obs_dim`, `act_dim` and the row count as little-endian
    /// `u64`s, then observations, actions, rewards and next observations as little-endian `f32`
    /// bytes, then terminals and timeouts as one byte (0 or 1) per row.
    pub fn content_sha256(&self) -> String {
        let mut hasher = Sha256::new();
        hasher.update(b"peerrl-dataset-v1");
        for size in [self.obs_dim, self.act_dim, self.len()] {
            hasher.update((size as u64).to_le_bytes());
        }
        for field in [
            &self.observations,
            &self.actions,
            &self.rewards,
            &self.next_observations,
        ] {
            for value in field.iter() {
                hasher.update(value.to_le_bytes());
            }
        }
        for flags in [&self.terminals, &self.timeouts] {
            let bytes: Vec<u8> = flags.iter().map(|&flag| u8::from(flag)).collect();
            hasher.update(&bytes);
        }
        lower_hex(&hasher.finalize())
    }

    /// The discounted Monte-Carlo return of every row's own trajectory from that row on,
    /// Σ_k γ^k r_{t+k}, to the end of its episode (a transition flagged terminal or timeout, or
    /// the last row). A timeout cuts the sum where the episode was cut, so these returns are the
    /// ones the data can show, not the value of the states beyond it.
    pub fn returns_to_go(&self, discount: f32) -> Vec<f32> {
        let mut returns = vec![0.0f32; self.len()];
        let mut next = 0.0f64;
        for i in (0..self.len()).rev() {
            if self.terminals[i] || self.timeouts[i] {
                next = 0.0;
            }
            next = f64::from(self.rewards[i]) + f64::from(discount) * next;
            returns[i] = next as f32;
        }
        returns
    }

    /// The undiscounted return of every episode, in dataset order.
    ///
    /// An episode ends after a transition flagged terminal or timeout; rows after the last such
    /// flag form a final, unfinished episode that is counted too.
    pub fn episode_returns(&self) -> Vec<f32> {
        let mut returns = Vec::new();
        let mut current = 0.0f64;
        let mut open = false;
        for i in 0..self.len() {
            current += f64::from(self.rewards[i]);
            open = true;
            if self.terminals[i] || self.timeouts[i] {
                returns.push(current as f32);
                current = 0.0;
                open = false;
            }
        }
        if open {
            returns.push(current as f32);
        }
        returns
    }
}

fn check_length(
    field: &'static str,
    found: usize,
    rows: usize,
    width: usize,
) -> Result<(), DataError> {
    let expected = rows * width;
    if found == expected {
        Ok(())
    } else {
        Err(DataError::LengthMismatch {
            field,
            rows,
            width,
            expected,
            found,
        })
    }
}

fn check_finite(field: &'static str, values: &[f32], width: usize) -> Result<(), DataError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(position) => Err(DataError::NonFinite {
            field,
            row: position / width,
            column: position % width,
            value: values[position],
        }),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Three transitions, obs_dim 2, act_dim 1: one terminated episode of two steps and one
    /// unfinished episode.
    pub(crate) fn small_parts() -> DatasetParts {
        DatasetParts {
            obs_dim: 2,
            act_dim: 1,
            observations: vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0],
            actions: vec![-1.0, 0.5, 1.0],
            rewards: vec![1.0, 2.0, 4.0],
            next_observations: vec![2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            terminals: vec![false, true, false],
            timeouts: vec![false, false, false],
        }
    }

    #[test]
    fn dataset_accepts_valid_parts_and_gives_them_back() {
        let dataset = Dataset::new(small_parts()).unwrap();
        assert_eq!(dataset.len(), 3);
        assert!(!dataset.is_empty());
        assert_eq!(dataset.observation(1), &[2.0, 3.0]);
        assert_eq!(dataset.next_observation(2), &[6.0, 7.0]);
        assert_eq!(dataset.action(1), &[0.5]);
        assert_eq!(dataset.into_parts(), small_parts());
    }

    #[test]
    fn dataset_rejects_empty() {
        let parts = DatasetParts {
            obs_dim: 2,
            act_dim: 1,
            ..DatasetParts::default()
        };
        assert!(matches!(Dataset::new(parts), Err(DataError::Empty)));
    }

    #[test]
    fn dataset_rejects_zero_obs_dim() {
        let parts = DatasetParts {
            obs_dim: 0,
            observations: vec![],
            next_observations: vec![],
            ..small_parts()
        };
        let error = Dataset::new(parts).unwrap_err();
        assert!(matches!(
            error,
            DataError::ZeroDimension { field: "obs_dim" }
        ));
        assert!(error.to_string().contains("obs_dim"));
    }

    #[test]
    fn dataset_rejects_zero_act_dim() {
        let parts = DatasetParts {
            act_dim: 0,
            actions: vec![],
            ..small_parts()
        };
        assert!(matches!(
            Dataset::new(parts),
            Err(DataError::ZeroDimension { field: "act_dim" })
        ));
    }

    #[test]
    fn dataset_rejects_lengths_that_disagree() {
        let mut parts = small_parts();
        parts.next_observations.pop();
        let error = Dataset::new(parts).unwrap_err();
        assert!(matches!(
            error,
            DataError::LengthMismatch {
                field: "next_observations",
                expected: 6,
                found: 5,
                ..
            }
        ));
        assert!(error.to_string().contains("next_observations has 5 values"));

        let mut parts = small_parts();
        parts.timeouts.push(true);
        assert!(matches!(
            Dataset::new(parts),
            Err(DataError::LengthMismatch {
                field: "timeouts",
                ..
            })
        ));
    }

    #[test]
    fn dataset_rejects_non_finite_values_naming_field_and_row() {
        let mut parts = small_parts();
        parts.next_observations[3] = f32::NAN;
        let error = Dataset::new(parts).unwrap_err();
        assert!(matches!(
            error,
            DataError::NonFinite {
                field: "next_observations",
                row: 1,
                column: 1,
                ..
            }
        ));
        assert_eq!(
            error.to_string(),
            "next_observations[1][1] is NaN, not a finite number"
        );

        let mut parts = small_parts();
        parts.rewards[2] = f32::INFINITY;
        assert!(matches!(
            Dataset::new(parts),
            Err(DataError::NonFinite {
                field: "rewards",
                row: 2,
                ..
            })
        ));
    }

    #[test]
    fn dataset_rejects_actions_outside_unit_bounds() {
        let mut parts = small_parts();
        parts.actions[2] = 1.5;
        let error = Dataset::new(parts).unwrap_err();
        assert!(matches!(
            error,
            DataError::ActionOutOfBounds {
                row: 2,
                column: 0,
                value
            } if value == 1.5
        ));
        assert!(error.to_string().contains("actions[2][0] is 1.5"));
    }

    #[test]
    fn episode_returns_split_at_terminals_and_timeouts_and_count_the_trailing_episode() {
        let mut parts = small_parts();
        assert_eq!(
            Dataset::new(parts.clone()).unwrap().episode_returns(),
            vec![3.0, 4.0]
        );
        parts.timeouts[0] = true;
        parts.terminals[1] = false;
        parts.terminals[2] = true;
        assert_eq!(
            Dataset::new(parts).unwrap().episode_returns(),
            vec![1.0, 6.0]
        );
    }

    #[test]
    fn returns_to_go_discount_each_rows_own_episode_from_it_to_its_end() {
        let mut parts = small_parts();
        // Rewards 1, 2 | 4: the first episode ends at row 1 (terminal), the last row is its own.
        assert_eq!(
            Dataset::new(parts.clone()).unwrap().returns_to_go(0.5),
            vec![1.0 + 0.5 * 2.0, 2.0, 4.0]
        );
        parts.terminals[1] = false;
        parts.timeouts[0] = true;
        assert_eq!(
            Dataset::new(parts).unwrap().returns_to_go(0.5),
            vec![1.0, 2.0 + 0.5 * 4.0, 4.0]
        );
    }

    #[test]
    fn normalized_dataset_standardises_both_observation_fields() {
        let dataset = Dataset::new(small_parts()).unwrap();
        let normalizer = Normalizer::from_observations(dataset.observations(), 2, 0.0);
        let normalized = dataset.clone().with_normalized_observations(&normalizer);
        let std = (8.0f32 / 3.0).sqrt();
        assert!((normalized.observation(0)[0] - (-2.0 / std)).abs() < 1e-6);
        assert!((normalized.next_observation(2)[1] - (4.0 / std)).abs() < 1e-6);
        assert_eq!(normalized.actions(), dataset.actions());
        assert_eq!(normalized.rewards(), dataset.rewards());
    }

    #[test]
    fn rewards_are_scaled_then_shifted() {
        let mut parts = DatasetParts::empty(1, 1);
        for (r, terminal) in [(0.0, false), (1.0, true)] {
            parts.push(&[r], &[0.0], r, &[r], terminal, false);
        }
        let dataset = Dataset::new(parts)
            .unwrap()
            .with_transformed_rewards(2.0, -1.0);
        assert_eq!(dataset.rewards(), &[-1.0, 1.0]);
    }

    #[test]
    fn content_sha256_hashes_the_documented_layout() {
        let parts = small_parts();
        let mut bytes = b"peerrl-dataset-v1".to_vec();
        for size in [2u64, 1, 3] {
            bytes.extend(size.to_le_bytes());
        }
        for field in [
            &parts.observations,
            &parts.actions,
            &parts.rewards,
            &parts.next_observations,
        ] {
            bytes.extend(field.iter().flat_map(|v| v.to_le_bytes()));
        }
        bytes.extend([0, 1, 0, 0, 0, 0]);
        let expected = lower_hex(&Sha256::digest(&bytes));
        assert_eq!(Dataset::new(parts).unwrap().content_sha256(), expected);
    }

    #[test]
    fn content_sha256_changes_with_one_bit_or_one_flag() {
        let digest = |parts: DatasetParts| Dataset::new(parts).unwrap().content_sha256();
        let original = digest(small_parts());
        assert_eq!(digest(small_parts()), original);
        let mut last_bit = small_parts();
        last_bit.rewards[2] = f32::from_bits(last_bit.rewards[2].to_bits() ^ 1);
        let mut moved_flag = small_parts();
        moved_flag.terminals = vec![false, false, true];
        let mut timeout_for_terminal = small_parts();
        timeout_for_terminal.terminals[1] = false;
        timeout_for_terminal.timeouts[1] = true;
        let digests = [
            digest(last_bit),
            digest(moved_flag),
            digest(timeout_for_terminal),
        ];
        for (i, changed) in digests.iter().enumerate() {
            assert_ne!(changed, &original, "change {i} left the digest alone");
        }
    }
}
