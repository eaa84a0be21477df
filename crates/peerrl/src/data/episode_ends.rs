//! Where the episodes of a D4RL file end when the file has no `timeouts`, so that no reader
//! ever invents a boundary or joins two episodes.
//!
//! - With `next_observations`, a row whose stored successor is not the next row's
//!   observation (compared exactly, bit for bit, as read) ends its episode: it is flagged as a
//!   timeout unless it is a terminal, and the reader reports how many it found
//!   ([`ReadWarning::InferredEpisodeEnds`]).
//! - With neither key, nothing in the file tells one episode's last state from the next one's
//!   first: building successors from consecutive rows would make transitions across episode
//!   boundaries. The reader refuses ([`super::DataError::NoEpisodeEnds`]) unless the caller
//!   chooses an [`EpisodeEnds`] setting.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use super::DataError;
use super::dataset::Dataset;

/// How the episodes of a D4RL file with neither `timeouts` nor `next_observations` end, chosen
/// by the user (setting `episode_ends` of a run, `--episode-ends` of `peerrl datasets info`).
///
/// Written `terminals-only` or `time-limit=N`.
///
/// ```
/// use peerrl::data::EpisodeEnds;
/// assert_eq!("time-limit=1000".parse::<EpisodeEnds>()?, EpisodeEnds::TimeLimit(1000));
/// assert_eq!(EpisodeEnds::TerminalsOnly.to_string(), "terminals-only");
/// assert!("time-limit=0".parse::<EpisodeEnds>().is_err());
/// # Ok::<(), peerrl::data::DataError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum EpisodeEnds {
    /// Episodes end only at `terminals`: the rows between two terminals form one episode and
    /// each row's successor is the next row (the last row has none and is dropped).
    TerminalsOnly,
    /// An episode also ends at its `N`-th row, as if the file had a timeout there (D4RL's
    /// `max_episode_steps`): that row is dropped, since its successor is the next episode's
    /// first state, and the row before it becomes a timeout. Counting starts again after each
    /// terminal and each such time limit.
    TimeLimit(u64),
}

const TERMINALS_ONLY: &str = "terminals-only";
const TIME_LIMIT_PREFIX: &str = "time-limit=";

impl fmt::Display for EpisodeEnds {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EpisodeEnds::TerminalsOnly => f.write_str(TERMINALS_ONLY),
            EpisodeEnds::TimeLimit(steps) => write!(f, "{TIME_LIMIT_PREFIX}{steps}"),
        }
    }
}

impl FromStr for EpisodeEnds {
    type Err = DataError;

    fn from_str(text: &str) -> Result<Self, DataError> {
        let invalid = || DataError::InvalidEpisodeEnds {
            value: text.to_string(),
        };
        if text == TERMINALS_ONLY {
            return Ok(EpisodeEnds::TerminalsOnly);
        }
        let steps: u64 = text
            .strip_prefix(TIME_LIMIT_PREFIX)
            .and_then(|steps| steps.parse().ok())
            .ok_or_else(invalid)?;
        if steps == 0 {
            return Err(invalid());
        }
        Ok(EpisodeEnds::TimeLimit(steps))
    }
}

impl TryFrom<String> for EpisodeEnds {
    type Error = DataError;

    fn try_from(text: String) -> Result<Self, DataError> {
        text.parse()
    }
}

impl From<EpisodeEnds> for String {
    fn from(setting: EpisodeEnds) -> String {
        setting.to_string()
    }
}

/// Something a reader did that its caller should tell the user; the library never prints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ReadWarning {
    /// A file without `timeouts`: episode ends were found where `next_observations[t]`
    /// differs from `observations[t + 1]`.
    InferredEpisodeEnds {
        /// Rows flagged as timeouts that way.
        count: usize,
    },
    /// An [`EpisodeEnds`] setting given for a dataset that says where its episodes end.
    UnusedEpisodeEnds {
        /// The setting.
        setting: EpisodeEnds,
        /// Why the dataset does not need it.
        reason: &'static str,
    },
}

impl fmt::Display for ReadWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReadWarning::InferredEpisodeEnds { count } => write!(
                f,
                "no 'timeouts' key: {count} episode ends inferred where next_observations[t] \
                 differs from observations[t + 1]"
            ),
            ReadWarning::UnusedEpisodeEnds { setting, reason } => {
                write!(f, "episode_ends = {setting} is not used: {reason}")
            }
        }
    }
}

/// A dataset as a reader built it, and what the caller should tell the user about it.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetRead {
    /// The transitions.
    pub dataset: Dataset,
    /// Warnings, in the order they arose.
    pub warnings: Vec<ReadWarning>,
}

/// The timeouts of rows whose stored successor is not the next row's observation (bit for
/// bit), terminals aside, and how many there are. The last row has no next row; its episode
/// is the unfinished trailing one.
pub(super) fn infer_timeouts(
    observations: &[f32],
    next_observations: &[f32],
    obs_dim: usize,
    terminals: &[bool],
) -> (Vec<bool>, usize) {
    let rows = terminals.len();
    let mut timeouts = vec![false; rows];
    let mut count = 0;
    for t in 0..rows.saturating_sub(1) {
        let successor = &next_observations[t * obs_dim..(t + 1) * obs_dim];
        let next_row = &observations[(t + 1) * obs_dim..(t + 2) * obs_dim];
        let same = successor
            .iter()
            .zip(next_row)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        if !terminals[t] && !same {
            timeouts[t] = true;
            count += 1;
        }
    }
    (timeouts, count)
}

/// The timeouts [`EpisodeEnds::TimeLimit`] puts in a file's rows: at the `limit`-th row of
/// every episode, counted from the start and after each terminal or time limit.
pub(super) fn time_limit_timeouts(terminals: &[bool], limit: u64) -> Vec<bool> {
    let mut steps = 0;
    terminals
        .iter()
        .map(|&terminal| {
            steps += 1;
            let timeout = !terminal && steps == limit;
            if terminal || timeout {
                steps = 0;
            }
            timeout
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_parse_and_print_as_written() {
        for text in ["terminals-only", "time-limit=1", "time-limit=1000"] {
            assert_eq!(text.parse::<EpisodeEnds>().unwrap().to_string(), text);
        }
        for text in [
            "",
            "terminals",
            "time-limit=",
            "time-limit=0",
            "time-limit=-3",
        ] {
            let error = text.parse::<EpisodeEnds>().unwrap_err();
            assert_eq!(
                error.to_string(),
                format!(
                    "`{text}` is not an episode_ends setting: give terminals-only or \
                     time-limit=N with N at least 1"
                )
            );
        }
    }

    #[test]
    fn an_episode_ends_where_the_stored_successor_is_not_the_next_row() {
        let observations = [0.0, 1.0, 2.0, 10.0, 11.0, 20.0];
        let next_observations = [1.0, 2.0, 3.0, 11.0, 12.0, 21.0];
        let terminals = [false, false, false, false, true, false];
        let (timeouts, count) = infer_timeouts(&observations, &next_observations, 1, &terminals);
        assert_eq!(timeouts, [false, false, true, false, false, false]);
        assert_eq!(count, 1, "row 4 is a terminal, row 5 the trailing episode");
    }

    #[test]
    fn negative_zero_is_another_stored_value() {
        let (timeouts, count) = infer_timeouts(&[0.0, 0.0], &[-0.0, 5.0], 1, &[false, false]);
        assert_eq!((timeouts, count), (vec![true, false], 1));
    }

    #[test]
    fn time_limits_count_again_after_terminals_and_limits() {
        let terminals = [false, true, false, false, false, false, false, false];
        assert_eq!(
            time_limit_timeouts(&terminals, 3),
            [false, false, false, false, true, false, false, true]
        );
        assert_eq!(time_limit_timeouts(&[false; 3], 1), [true; 3]);
    }
}
