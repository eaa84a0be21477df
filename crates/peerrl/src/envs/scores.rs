//! D4RL's reference returns and the normalised score computed from them.
//!
//! The normalised score of a return R is `100 · (R − R_random) / (R_expert − R_random)`: 0 is a
//! random policy, 100 an expert (Fu et al. 2020, "D4RL: Datasets for Deep Data-Driven
//! Reinforcement Learning", arXiv:2004.07219). The reference returns are D4RL's
//! `REF_MIN_SCORE` / `REF_MAX_SCORE`, the numbers every paper on these benchmarks normalises by.

/// The returns that score 0 and 100 on one task.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReferenceReturns {
    /// The return of a random policy (score 0).
    pub random: f64,
    /// The return of an expert policy (score 100).
    pub expert: f64,
}

/// The tasks with reference returns, by the robot or task word that names them.
const REFERENCES: &[(&str, ReferenceReturns)] = &[
    ("hopper", refs(-20.272305, 3234.3)),
    ("halfcheetah", refs(-280.178953, 12135.0)),
    ("walker2d", refs(1.629008, 4592.3)),
    ("ant", refs(-325.6, 3879.7)),
    ("antmaze", refs(0.0, 1.0)),
    ("pen", refs(96.262799, 3076.8331017826877)),
    ("door", refs(-56.512833, 2880.5693087298737)),
    ("hammer", refs(-274.856578, 12794.134825156867)),
    ("relocate", refs(-6.425911, 4233.877797728884)),
];

const fn refs(random: f64, expert: f64) -> ReferenceReturns {
    ReferenceReturns { random, expert }
}

/// The reference returns for an environment id or dataset name (`Hopper-v5`,
/// `hopper-medium-v2`, `antmaze-umaze-v2`, `mujoco/walker2d/expert-v0`, `AdroitHandPen-v1`),
/// matched case-insensitively on its words, or `None` for a task D4RL does not score.
///
/// ```
/// use peerrl::envs::scores::reference_returns;
/// assert_eq!(reference_returns("Hopper-v5").map(|r| r.expert), Some(3234.3));
/// assert_eq!(reference_returns("lineworld"), None);
/// ```
pub fn reference_returns(name: &str) -> Option<ReferenceReturns> {
    let lower = name.to_ascii_lowercase();
    lower
        .split(|c: char| !c.is_ascii_alphanumeric())
        .map(|word| word.strip_prefix("adroithand").unwrap_or(word))
        .find_map(|word| {
            REFERENCES
                .iter()
                .find(|(key, _)| *key == word)
                .map(|&(_, r)| r)
        })
}

/// D4RL's normalised score of `raw_return` on the task named by `name` (see
/// [`reference_returns`]), or `None` for a task without reference returns.
///
/// ```
/// use peerrl::envs::scores::normalized_score;
/// assert_eq!(normalized_score("hopper-medium-v2", -20.272305), Some(0.0));
/// assert_eq!(normalized_score("lineworld", 1.0), None);
/// ```
pub fn normalized_score(name: &str, raw_return: f64) -> Option<f64> {
    reference_returns(name).map(|r| 100.0 * (raw_return - r.random) / (r.expert - r.random))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expert_return_scores_one_hundred_on_every_task() {
        for &(key, r) in REFERENCES {
            let score = normalized_score(key, r.expert).unwrap();
            assert!((score - 100.0).abs() < 1e-9, "{key}: {score}");
            assert_eq!(normalized_score(key, r.random), Some(0.0), "{key}");
        }
    }

    #[test]
    fn env_ids_and_dataset_names_find_the_same_task() {
        let hopper = reference_returns("hopper").unwrap();
        for name in [
            "Hopper-v5",
            "hopper-medium-replay-v2",
            "mujoco/hopper/expert-v0",
        ] {
            assert_eq!(reference_returns(name), Some(hopper), "{name}");
        }
        let cheetah = reference_returns("halfcheetah").unwrap();
        assert_eq!(reference_returns("HalfCheetah-v5"), Some(cheetah));
        assert_eq!(
            reference_returns("runs/halfcheetah_medium.hdf5"),
            Some(cheetah)
        );
        assert_eq!(
            reference_returns("AdroitHandPen-v1"),
            reference_returns("pen")
        );
    }

    #[test]
    fn antmaze_is_not_ant_and_open_is_not_pen() {
        assert_eq!(
            reference_returns("antmaze-large-diverse-v2").map(|r| r.expert),
            Some(1.0)
        );
        assert_eq!(reference_returns("Ant-v5").map(|r| r.expert), Some(3879.7));
        assert_eq!(reference_returns("open-door"), reference_returns("door"));
        assert_eq!(reference_returns("opened"), None);
    }

    #[test]
    fn score_is_linear_in_the_return() {
        let r = reference_returns("walker2d").unwrap();
        let midway = 0.5 * (r.random + r.expert);
        let score = normalized_score("Walker2d-v5", midway).unwrap();
        assert!((score - 50.0).abs() < 1e-9, "{score}");
    }
}
