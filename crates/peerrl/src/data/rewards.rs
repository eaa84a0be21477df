//! Reward normalisation as CORL applies it before training (its `normalize_reward: true`).
//!
//! CORL's `modify_reward` (in `iql.py`, `td3_bc.py`, `cql.py`, `sac_n.py`, `edac.py`) rescales
//! the rewards of halfcheetah, hopper and walker2d datasets to r · 1000 / (max − min), max and
//! min being the largest and smallest episode return of the dataset, so that the spread of
//! returns is 1000 whatever the task ([`RewardNormalization::ReturnRange`]). On AntMaze it
//! shifts the sparse 0/1 rewards to r − 1, which is the training configuration's
//! `reward_shift = -1` (CQL applies its `reward_scale` and `reward_bias` after either rule,
//! which are `reward_scale` and `reward_shift` there too). CORL picks the rule from the task's
//! name; here a preset names it.
//!
//! Episodes are counted as CORL's `return_reward_range` counts them, which is not by the
//! dataset's `timeouts`: walking the rows in order, an episode ends at a row flagged terminal
//! or once it holds `max_episode_steps` = 1000 rows, and rows after the last end (an unfinished
//! episode) count toward no return. CORL walks the rows of `d4rl.qlearning_dataset`, which drops
//! each time-limit row, so on a D4RL file read without `next_observations` (whose rows are
//! those, see [`read_d4rl`](super::read_d4rl)) the range is CORL's to the bit; on a file with
//! `next_observations` the time-limit rows are kept, a 1000-step episode is 1000 rows rather
//! than 999, and the chunks CORL would sum drift by one row per such episode.
//!
//! The arithmetic is CORL's: returns are summed in f64, and each f32 reward is divided by the
//! range (as f32) and then multiplied by 1000, as NumPy does on a float32 array.

use serde::{Deserialize, Serialize};

use super::{DataError, Dataset};

/// CORL's `max_episode_steps`: the return range's longest episode and the spread it rescales to.
const CORL_MAX_EPISODE_STEPS: usize = 1000;

/// Which of CORL's reward normalisations a run trains with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RewardNormalization {
    /// The dataset's own rewards (CORL's `normalize_reward: false`).
    #[default]
    None,
    /// r · 1000 / (max − min episode return): CORL's `normalize_reward: true` on halfcheetah,
    /// hopper and walker2d.
    ReturnRange,
}

impl RewardNormalization {
    /// Whether rewards are left as they are (the default).
    pub fn is_none(&self) -> bool {
        *self == Self::None
    }

    /// The normalisation fitted to `dataset`'s rewards.
    ///
    /// # Errors
    /// [`DataError::ReturnRange`] for [`RewardNormalization::ReturnRange`] when the dataset holds
    /// no complete episode, or when all its complete episodes return the same.
    pub fn fit(self, dataset: &Dataset) -> Result<RewardNormalizer, DataError> {
        Ok(match self {
            Self::None => RewardNormalizer::Identity,
            Self::ReturnRange => {
                let returns = corl_episode_returns(
                    dataset.rewards(),
                    dataset.terminals(),
                    CORL_MAX_EPISODE_STEPS,
                );
                let (min, max) = returns
                    .iter()
                    .fold(None, |range: Option<(f64, f64)>, &g| {
                        Some(range.map_or((g, g), |(lo, hi)| (lo.min(g), hi.max(g))))
                    })
                    .ok_or_else(|| DataError::ReturnRange {
                        reason: format!(
                            "the dataset holds no complete episode (none ends in a terminal \
                             or reaches {CORL_MAX_EPISODE_STEPS} rows)"
                        ),
                    })?;
                let range = max - min;
                if !(range > 0.0 && range.is_finite()) {
                    return Err(DataError::ReturnRange {
                        reason: format!(
                            "its {} complete episodes all return {min}, so max − min is 0",
                            returns.len()
                        ),
                    });
                }
                let normalizer = RewardNormalizer::ReturnRange {
                    range: range as f32,
                    spread: CORL_MAX_EPISODE_STEPS as f32,
                };
                if let Some(&reward) = dataset
                    .rewards()
                    .iter()
                    .find(|&&r| !normalizer.apply(r).is_finite())
                {
                    return Err(DataError::ReturnRange {
                        reason: format!(
                            "reward {reward} / {range} · {CORL_MAX_EPISODE_STEPS} is not a \
                             finite number"
                        ),
                    });
                }
                normalizer
            }
        })
    }
}

/// A [`RewardNormalization`] fitted to one dataset: the map applied to each of its rewards, and
/// to the rewards an online phase collects on top of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RewardNormalizer {
    /// r.
    Identity,
    /// r / range · spread, with range = max − min of the episode returns.
    ReturnRange {
        /// max − min of the dataset's episode returns, as CORL counts episodes.
        range: f32,
        /// The spread the returns are rescaled to (CORL's `max_episode_steps`, 1000).
        spread: f32,
    },
}

impl RewardNormalizer {
    /// The normalised reward.
    pub fn apply(&self, reward: f32) -> f32 {
        match *self {
            Self::Identity => reward,
            Self::ReturnRange { range, spread } => reward / range * spread,
        }
    }
}

/// Episode returns as CORL's `return_reward_range` counts them: an episode ends at a terminal
/// row or once it holds `max_episode_steps` rows; the rows after the last end give no return.
fn corl_episode_returns(rewards: &[f32], terminals: &[bool], max_episode_steps: usize) -> Vec<f64> {
    let mut returns = Vec::new();
    let (mut episode_return, mut length) = (0.0f64, 0usize);
    for (&reward, &terminal) in rewards.iter().zip(terminals) {
        episode_return += f64::from(reward);
        length += 1;
        if terminal || length == max_episode_steps {
            returns.push(episode_return);
            (episode_return, length) = (0.0, 0);
        }
    }
    returns
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::DatasetParts;

    /// A dataset of one-dimensional rows with these rewards and terminal flags; every row is a
    /// timeout where `timeouts` says so.
    fn dataset(rewards: &[f32], terminals: &[bool], timeouts: &[bool]) -> Dataset {
        let mut parts = DatasetParts::empty(1, 1);
        for ((&r, &terminal), &timeout) in rewards.iter().zip(terminals).zip(timeouts) {
            parts.push(&[0.0], &[0.0], r, &[0.0], terminal, timeout);
        }
        Dataset::new(parts).expect("valid")
    }

    #[test]
    fn episodes_end_at_terminals_or_after_max_episode_steps_rows_and_the_rest_is_dropped() {
        let rewards = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let terminals = [false, true, false, false, false, false, true, false];
        // Rows 0–1 end at a terminal, rows 2–4 at the 3-row limit, rows 5–6 at a terminal;
        // row 7 is unfinished.
        assert_eq!(
            corl_episode_returns(&rewards, &terminals, 3),
            vec![3.0, 12.0, 13.0]
        );
    }

    #[test]
    fn timeouts_do_not_end_episodes_of_the_return_range() {
        let rewards = vec![1.0f32; 1500];
        let terminals = vec![false; 1500];
        let mut timeouts = vec![false; 1500];
        timeouts[499] = true;
        let returns = corl_episode_returns(&rewards, &terminals, CORL_MAX_EPISODE_STEPS);
        assert_eq!(
            returns,
            vec![1000.0],
            "one 1000-row episode, 500 rows unfinished"
        );
        let data = dataset(&rewards, &terminals, &timeouts);
        assert_eq!(
            data.episode_returns(),
            vec![500.0, 1000.0],
            "the dataset's own episodes end at the timeout"
        );
    }

    #[test]
    fn return_range_rescales_the_spread_of_returns_to_1000() {
        // Episodes return 3 (rows 0–1), 10 (rows 2–3) and 1 (row 4); row 5 is unfinished.
        let rewards = [1.0, 2.0, 4.0, 6.0, 1.0, 50.0];
        let terminals = [false, true, false, true, true, false];
        let data = dataset(&rewards, &terminals, &[false; 6]);
        let normalizer = RewardNormalization::ReturnRange.fit(&data).expect("fits");
        assert_eq!(
            normalizer,
            RewardNormalizer::ReturnRange {
                range: 9.0,
                spread: 1000.0
            }
        );
        let normalized = data.with_normalized_rewards(&normalizer);
        let expected: Vec<f32> = rewards.iter().map(|r| r / 9.0 * 1000.0).collect();
        assert_eq!(normalized.rewards(), expected.as_slice());
        assert!((normalized.rewards()[3] - 666.6667).abs() < 1e-3);
    }

    #[test]
    fn no_normalization_changes_nothing() {
        let data = dataset(&[-0.0, 1.0], &[false, true], &[false, false]);
        let identity = RewardNormalization::None.fit(&data).expect("fits");
        assert_eq!(identity, RewardNormalizer::Identity);
        let same = data.clone().with_normalized_rewards(&identity);
        assert_eq!(same, data);
        assert!(
            same.rewards()[0].is_sign_negative(),
            "not even the sign of a zero"
        );
    }

    #[test]
    fn return_range_refuses_datasets_it_cannot_rescale() {
        let unfinished = dataset(&[1.0, 2.0], &[false, false], &[false, true]);
        let error = RewardNormalization::ReturnRange
            .fit(&unfinished)
            .unwrap_err()
            .to_string();
        assert!(error.contains("no complete episode"), "{error}");
        let flat = dataset(&[1.0, 2.0, 3.0], &[false, true, true], &[false; 3]);
        let error = RewardNormalization::ReturnRange
            .fit(&flat)
            .unwrap_err()
            .to_string();
        assert!(error.contains("all return 3"), "{error}");
        assert!(
            error.starts_with("reward_normalization = \"return_range\""),
            "{error}"
        );
    }

    #[test]
    fn settings_are_named_in_snake_case() {
        #[derive(Deserialize)]
        struct Setting {
            value: RewardNormalization,
        }
        for (text, expected) in [
            ("none", RewardNormalization::None),
            ("return_range", RewardNormalization::ReturnRange),
        ] {
            let setting: Setting = toml::from_str(&format!("value = \"{text}\"")).unwrap();
            assert_eq!(setting.value, expected);
        }
        assert!(RewardNormalization::default().is_none());
    }
}
