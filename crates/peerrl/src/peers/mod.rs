//! The peer index of the Peer-Influenced Constraint (§3.1 of the paper, Eq. 7).
//!
//! For every dataset state s, [`PeerIndex`] finds its K nearest *other* distinct states (its
//! peers ŝ_1..ŝ_K, nearest first) and holds the candidate action set A' that PIC chooses a* from:
//! the distinct dataset actions of s itself and of its K peers (the peer lists themselves only
//! on request, [`PeerConfig::keep_peer_lists`]). It is built once before training
//! (§3.1.1: precomputed, so training only reads it) and queried each step by batch row index.
//!
//! - **Distinct states.** Rows whose observations are exactly equal (f32 bit patterns, `-0.0`
//!   taken as `+0.0`) form one group, one distinct state; a state may carry several dataset
//!   actions, which is why |A'| may exceed K + 1. Groups are numbered by their first row.
//! - **Peers.** The K nearest distinct states by squared Euclidean distance on the raw
//!   observation values. The state itself is excluded by identity, never by distance, so exact
//!   duplicates can never be peers while a different state at distance 0 still can. When states
//!   tie at the K-th distance, the smaller group numbers win, so a build is a function of its
//!   input alone. Search: an exact KD-tree split along the widest coordinate (`kdtree.rs`), for
//!   observations of any size.
//! - **Candidates.** Distinct actions (exact equality, same `-0.0` rule) of the own group first,
//!   then of the peers, nearest first, each stored as the dataset row of its first occurrence.
//!   At most [`PeerConfig::max_candidates`] are kept: own-group actions first and a sample,
//!   seeded by [`PeerConfig::seed`] and the group number, of the peer actions.
//! - **Storage.** Flat arrays (CSR for group rows and candidates), no per-state allocation.
//! - **Build.** [`PeerIndex::build`] finds the peers and draws the candidates chunk by chunk,
//!   in parallel with rayon; a progress callback receives the number of dataset rows whose peers
//!   were just found. The peers depend on the states alone, so [`PeerLists::search`] can also
//!   keep them, for every seed, candidate cap and K up to its own (the run layer keeps them on
//!   disk between runs), and [`PeerIndex::from_peer_lists`] draws the candidates from them.
//!
//! ```
//! use peerrl::peers::{PeerConfig, PeerIndex};
//!
//! // lineworld-like: cells 0..=9 as one-float states, each with action +1.
//! let observations: Vec<f32> = (0..10).map(|cell| cell as f32).collect();
//! let actions = vec![1.0f32; 10];
//! let config = PeerConfig { k: 2, keep_peer_lists: true, ..PeerConfig::default() };
//! let index = PeerIndex::build(&observations, 1, &actions, 1, &config, &|_| {}).unwrap();
//! let mut peers = index.peer_groups(index.group_of(5)).unwrap().to_vec();
//! peers.sort();
//! assert_eq!(peers, vec![4, 6]);
//! assert_eq!(index.candidates(5), &[5]); // all three states share one action
//! ```

mod candidates;
mod grouping;
mod kdtree;
mod metric;
mod nearest;
mod search;

pub use metric::{MetricConfig, PeerMetric, peer_keys, symmetric_eigen};
pub use nearest::{Nearest, NearestPoints};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use candidates::{CandidateRule, CandidateScratch};
use grouping::{Grouping, group_equal_rows};
use search::{DistinctStates, nearest_peers};

/// Settings of the peer index.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct PeerConfig {
    /// K, the number of peer states per state (Eq. 7; Table 5: 10 for Gym-MuJoCo and Adroit,
    /// 20 for AntMaze). Must be at least 1; "no peers" is plain behaviour cloning.
    pub k: usize,
    /// Most candidate actions kept in A' per state (ours; the paper keeps all). Above it, the
    /// own state's actions are kept first and the rest is a seeded sample of the peers' actions.
    pub max_candidates: usize,
    /// Seed of that sampling.
    pub seed: u64,
    /// Keep each state's K peer groups in the index ([`PeerIndex::peer_groups`]), for
    /// inspecting the search. Training reads only A', and the lists cost 4·K bytes a state
    /// (80 MB for 2M states at K = 10), so they are dropped by default.
    pub keep_peer_lists: bool,
}

impl Default for PeerConfig {
    fn default() -> Self {
        Self {
            k: 10,
            max_candidates: 64,
            seed: 0,
            keep_peer_lists: false,
        }
    }
}

impl PeerConfig {
    /// Checks the settings that do not depend on the data.
    pub fn validate(&self) -> Result<(), PeerError> {
        if self.k == 0 {
            return Err(PeerError::ZeroK);
        }
        if self.max_candidates == 0 {
            return Err(PeerError::ZeroMaxCandidates);
        }
        Ok(())
    }
}

/// Why a peer index cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeerError {
    /// K = 0.
    #[error("pic.k is 0, but PIC needs at least one peer state; use BC for no peers")]
    ZeroK,
    /// `max_candidates` = 0.
    #[error("pic.max_candidates is 0; A' must hold at least the state's own action")]
    ZeroMaxCandidates,
    /// An observation or action dimension of 0.
    #[error("{field} is 0; states and actions need at least one value")]
    ZeroDimension {
        /// `"obs_dim"` or `"act_dim"`.
        field: &'static str,
    },
    /// No dataset rows.
    #[error("the dataset has no rows, so there are no states to find peers for")]
    EmptyDataset,
    /// Observations that do not split into rows of `obs_dim` values.
    #[error("observations hold {len} values, not a multiple of obs_dim {obs_dim}")]
    ObservationLength {
        /// Number of observation values.
        len: usize,
        /// Values per observation.
        obs_dim: usize,
    },
    /// Actions that do not give one action per observation row.
    #[error(
        "actions hold {len} values, but {rows} rows of act_dim {act_dim} need {}",
        rows * act_dim
    )]
    ActionLength {
        /// Number of action values.
        len: usize,
        /// Number of observation rows.
        rows: usize,
        /// Values per action.
        act_dim: usize,
    },
    /// A peer metric name that is not one of raw, norm, pca, embed.
    #[error("unknown peer metric `{0}`; use raw, norm, pca or embed")]
    UnknownMetric(String),
    /// A setting of the peer metric that cannot be used.
    #[error("{0}")]
    BadMetricSetting(String),
    /// More rows than 32-bit row numbers can hold.
    #[error("the dataset has {rows} rows; the peer index supports fewer than 2^32 - 1")]
    TooManyRows {
        /// Number of rows.
        rows: usize,
    },
    /// An observation value that a distance cannot be taken of.
    #[error("observation row {row}, column {column} is {value}; peer search needs finite values")]
    UnusableObservation {
        /// Dataset row.
        row: usize,
        /// Index within the observation.
        column: usize,
        /// The value.
        value: f32,
    },
    /// K is not below the number of distinct states.
    #[error(
        "pic.k = {k} needs at least {} distinct states, but the dataset has only {distinct}; \
         lower pic.k to at most {}",
        k + 1,
        distinct.saturating_sub(1)
    )]
    TooFewDistinctStates {
        /// K asked for.
        k: usize,
        /// Distinct states in the dataset.
        distinct: usize,
    },
    /// Peer lists that were not searched over these observations or with too few peers.
    #[error("the peer lists do not belong to these observations: {0}")]
    PeerListsMismatch(String),
    /// Bytes that are not peer lists.
    #[error("malformed peer lists: {0}")]
    MalformedPeerLists(String),
    /// Points that do not split into rows of `dim` values ([`NearestPoints`]).
    #[error("points hold {len} values, not a multiple of dim {dim}")]
    PointLength {
        /// Number of point values.
        len: usize,
        /// Values per point.
        dim: usize,
    },
    /// A point value that a distance cannot be taken of ([`NearestPoints`]).
    #[error(
        "point row {row}, column {column} is {value}; nearest-neighbour search needs \
         finite values"
    )]
    UnusablePoint {
        /// Row of the point.
        row: usize,
        /// Index within the point.
        column: usize,
        /// The value.
        value: f32,
    },
}

/// Distinct states processed per parallel task and per progress report.
const STATES_PER_CHUNK: usize = 1024;

/// The K nearest peers of every distinct state, nearest first: the search half of the index.
///
/// It depends on the states alone, not on the actions, the candidate cap or the seed, so one
/// search serves every run over the same states and every K up to its own; it converts to and
/// from bytes so that it can be kept between runs ([`PeerLists::to_bytes`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PeerLists {
    k: usize,
    /// K peer groups of each group: `[groups * k]`.
    peers: Vec<u32>,
}

/// The first bytes of [`PeerLists::to_bytes`], a format version at the end.
const PEER_LISTS_MAGIC: &[u8; 16] = b"peerrl-peers\0\0\0\x01";

impl PeerLists {
    /// Finds the `k` peers of every distinct state of `observations` (row-major, `obs_dim`
    /// values a row), with the rules of the module documentation.
    ///
    /// `progress` is called from the worker threads with the number of dataset rows whose
    /// peers were just found; the calls add up to the row count.
    pub fn search(
        observations: &[f32],
        obs_dim: usize,
        k: usize,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<PeerLists, PeerError> {
        if k == 0 {
            return Err(PeerError::ZeroK);
        }
        check_observation_shape(observations, obs_dim)?;
        let states = distinct_states(observations, obs_dim, k)?;
        let chunks = peers_by_chunk(observations, obs_dim, &states, k, progress, |_, peers| {
            peers.to_vec()
        });
        Ok(PeerLists {
            k,
            peers: chunks.concat(),
        })
    }

    /// Peers per state.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Number of distinct states.
    pub fn num_distinct_states(&self) -> usize {
        self.peers.len() / self.k
    }

    /// The peer groups of `group`, nearest first.
    ///
    /// # Panics
    /// If `group >= self.num_distinct_states()`.
    pub fn peers_of(&self, group: usize) -> &[u32] {
        &self.peers[group * self.k..(group + 1) * self.k]
    }

    /// The lists as bytes: a magic string with the format version, K and the number of states
    /// as little-endian u64, then the peer groups as little-endian u32.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = Vec::with_capacity(32 + 4 * self.peers.len());
        bytes.extend_from_slice(PEER_LISTS_MAGIC);
        bytes.extend_from_slice(&(self.k as u64).to_le_bytes());
        bytes.extend_from_slice(&(self.num_distinct_states() as u64).to_le_bytes());
        for peer in &self.peers {
            bytes.extend_from_slice(&peer.to_le_bytes());
        }
        bytes
    }

    /// Reads what [`PeerLists::to_bytes`] wrote, refusing anything else: another format, a
    /// wrong length, a peer number out of range or a state listed as its own peer.
    pub fn from_bytes(bytes: &[u8]) -> Result<PeerLists, PeerError> {
        let bad = |why: &str| PeerError::MalformedPeerLists(why.to_owned());
        let header = bytes
            .get(..32)
            .ok_or_else(|| bad("shorter than its header"))?;
        if &header[..16] != PEER_LISTS_MAGIC {
            return Err(bad("not peer lists of this format version"));
        }
        let number = |at: usize| {
            let mut word = [0u8; 8];
            word.copy_from_slice(&header[at..at + 8]);
            usize::try_from(u64::from_le_bytes(word)).map_err(|_| bad("a size beyond memory"))
        };
        let (k, distinct) = (number(16)?, number(24)?);
        if k == 0 || distinct <= k {
            return Err(bad("K is 0 or not below the number of states"));
        }
        let body = &bytes[32..];
        if Some(body.len()) != k.checked_mul(distinct).and_then(|n| n.checked_mul(4)) {
            return Err(bad("its length does not match its K and number of states"));
        }
        let peers: Vec<u32> = body
            .chunks_exact(4)
            .map(|word| u32::from_le_bytes([word[0], word[1], word[2], word[3]]))
            .collect();
        for (group, list) in peers.chunks_exact(k).enumerate() {
            if list
                .iter()
                .any(|&peer| peer as usize >= distinct || peer as usize == group)
            {
                return Err(bad("a peer out of range or a state its own peer"));
            }
        }
        Ok(PeerLists { k, peers })
    }
}

/// Peers and candidate actions of every dataset state (see the module documentation).
#[derive(Clone, PartialEq)]
pub struct PeerIndex {
    k: usize,
    /// Distinct-state group of each dataset row.
    group_of_row: Vec<u32>,
    /// CSR offsets of `group_rows`, one more than there are groups.
    group_offsets: Vec<usize>,
    /// Dataset rows of each group, ascending.
    group_rows: Vec<u32>,
    /// K peer groups of each group, nearest first: `[groups * k]`, or empty when the build
    /// did not keep them.
    peers: Vec<u32>,
    /// CSR offsets of `candidate_rows`, one more than there are groups.
    candidate_offsets: Vec<usize>,
    /// Candidate rows (A') of each group, own actions first.
    candidate_rows: Vec<u32>,
    max_candidates_per_state: usize,
}

impl std::fmt::Debug for PeerIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PeerIndex")
            .field("rows", &self.len())
            .field("distinct_states", &self.num_distinct_states())
            .field("k", &self.k)
            .field("max_candidates_per_state", &self.max_candidates_per_state)
            .field(
                "mean_candidates_per_state",
                &self.mean_candidates_per_state(),
            )
            .finish()
    }
}

impl PeerIndex {
    /// Builds the index over a dataset of `observations` (row-major, `obs_dim` values a row) and
    /// the `actions` taken there (`act_dim` values a row): the index that
    /// [`PeerIndex::from_peer_lists`] makes of [`PeerLists::search`]'s lists, without ever holding
    /// all the lists at once.
    ///
    /// `progress` is called from the worker threads with the number of dataset rows whose
    /// peers were just found, in chunks; the calls add up to the row count.
    pub fn build(
        observations: &[f32],
        obs_dim: usize,
        actions: &[f32],
        act_dim: usize,
        config: &PeerConfig,
        progress: &(dyn Fn(usize) + Sync),
    ) -> Result<PeerIndex, PeerError> {
        config.validate()?;
        check_shapes(observations, obs_dim, actions, act_dim)?;
        let states = distinct_states(observations, obs_dim, config.k)?;
        let action_of_row = group_equal_rows(actions, act_dim).group_of_row;
        let rule = candidate_rule(&states, &action_of_row, config);
        // Candidates are drawn chunk by chunk as the peers are found, so that the peer lists of
        // all states, which training never reads, are never held at once.
        let chunks = peers_by_chunk(
            observations,
            obs_dim,
            &states,
            config.k,
            progress,
            |groups, peers| {
                let kept = if config.keep_peer_lists {
                    peers.to_vec()
                } else {
                    Vec::new()
                };
                let first = groups.start;
                (
                    kept,
                    draw_candidates(&rule, groups, |group| {
                        let at = (group - first) * config.k;
                        &peers[at..at + config.k]
                    }),
                )
            },
        );
        let (peers, candidates): (Vec<Vec<u32>>, Vec<_>) = chunks.into_iter().unzip();
        Ok(PeerIndex::assemble(
            config.k,
            states,
            peers.concat(),
            candidates,
        ))
    }

    /// The index whose peers are the first `config.k` of each list in `lists`, which must have
    /// been searched over these same `observations` (a list of K' ≥ K peers begins with the K
    /// peers, so one search serves every K up to its own).
    pub fn from_peer_lists(
        observations: &[f32],
        obs_dim: usize,
        actions: &[f32],
        act_dim: usize,
        lists: &PeerLists,
        config: &PeerConfig,
    ) -> Result<PeerIndex, PeerError> {
        config.validate()?;
        check_shapes(observations, obs_dim, actions, act_dim)?;
        let states = group_equal_rows(observations, obs_dim);
        let distinct = states.len();
        if distinct <= config.k {
            return Err(PeerError::TooFewDistinctStates {
                k: config.k,
                distinct,
            });
        }
        if lists.num_distinct_states() != distinct {
            return Err(PeerError::PeerListsMismatch(format!(
                "they hold {} distinct states, the observations {distinct}",
                lists.num_distinct_states()
            )));
        }
        if lists.k() < config.k {
            return Err(PeerError::PeerListsMismatch(format!(
                "they hold {} peers a state, fewer than pic.k = {}",
                lists.k(),
                config.k
            )));
        }
        let action_of_row = group_equal_rows(actions, act_dim).group_of_row;
        let rule = candidate_rule(&states, &action_of_row, config);
        let k = config.k;
        let candidates: Vec<ChunkCandidates> = (0..distinct.div_ceil(STATES_PER_CHUNK))
            .into_par_iter()
            .map(|chunk| {
                let groups =
                    chunk * STATES_PER_CHUNK..((chunk + 1) * STATES_PER_CHUNK).min(distinct);
                draw_candidates(&rule, groups, |group| &lists.peers_of(group)[..k])
            })
            .collect();
        let peers = if config.keep_peer_lists {
            (0..distinct)
                .flat_map(|group| &lists.peers_of(group)[..k])
                .copied()
                .collect()
        } else {
            Vec::new()
        };
        Ok(PeerIndex::assemble(k, states, peers, candidates))
    }

    /// Joins the candidates of consecutive chunks of groups into the index's flat arrays.
    fn assemble(
        k: usize,
        states: Grouping,
        peers: Vec<u32>,
        chunks: Vec<ChunkCandidates>,
    ) -> PeerIndex {
        let total_candidates = chunks.iter().map(|chunk| chunk.rows.len()).sum();
        let mut candidate_offsets = Vec::with_capacity(states.len() + 1);
        let mut candidate_rows = Vec::with_capacity(total_candidates);
        candidate_offsets.push(0);
        for chunk in chunks {
            for length in chunk.lengths {
                candidate_offsets
                    .push(candidate_offsets[candidate_offsets.len() - 1] + length as usize);
            }
            candidate_rows.extend_from_slice(&chunk.rows);
        }
        let max_candidates_per_state = candidate_offsets
            .windows(2)
            .map(|w| w[1] - w[0])
            .max()
            .unwrap_or(0);
        PeerIndex {
            k,
            group_of_row: states.group_of_row,
            group_offsets: states.offsets,
            group_rows: states.rows,
            peers,
            candidate_offsets,
            candidate_rows,
            max_candidates_per_state,
        }
    }

    /// Number of dataset rows.
    pub fn len(&self) -> usize {
        self.group_of_row.len()
    }

    /// Whether the index has no rows (never true for a built index).
    pub fn is_empty(&self) -> bool {
        self.group_of_row.is_empty()
    }

    /// Number of distinct states (groups).
    pub fn num_distinct_states(&self) -> usize {
        self.group_offsets.len() - 1
    }

    /// K, the number of peers of every state.
    pub fn k(&self) -> usize {
        self.k
    }

    /// The distinct-state group of dataset row `row`.
    ///
    /// # Panics
    /// If `row >= self.len()`.
    pub fn group_of(&self, row: usize) -> usize {
        self.group_of_row[row] as usize
    }

    /// The K peer groups of `group`, nearest first; `None` unless the index was built with
    /// [`PeerConfig::keep_peer_lists`].
    ///
    /// # Panics
    /// If `group >= self.num_distinct_states()`.
    pub fn peer_groups(&self, group: usize) -> Option<&[u32]> {
        assert!(
            group < self.num_distinct_states(),
            "group {group} out of range"
        );
        (!self.peers.is_empty()).then(|| &self.peers[group * self.k..(group + 1) * self.k])
    }

    /// The dataset rows of `group`, ascending.
    ///
    /// # Panics
    /// If `group >= self.num_distinct_states()`.
    pub fn group_rows(&self, group: usize) -> &[u32] {
        &self.group_rows[self.group_offsets[group]..self.group_offsets[group + 1]]
    }

    /// Dataset rows whose actions form A' for the state of dataset row `row`: one row per
    /// distinct action, the state's own actions first, then its peers' (nearest first).
    ///
    /// # Panics
    /// If `row >= self.len()`.
    pub fn candidates(&self, row: usize) -> &[u32] {
        let group = self.group_of(row);
        &self.candidate_rows[self.candidate_offsets[group]..self.candidate_offsets[group + 1]]
    }

    /// Length of the longest candidate list, for sizing workspaces.
    pub fn max_candidates_per_state(&self) -> usize {
        self.max_candidates_per_state
    }

    /// Mean candidate-list length over the distinct states.
    pub fn mean_candidates_per_state(&self) -> f64 {
        self.candidate_rows.len() as f64 / self.num_distinct_states() as f64
    }
}

/// How the candidates of `states` are drawn under `config`, given each row's distinct action.
fn candidate_rule<'a>(
    states: &'a Grouping,
    action_of_row: &'a [u32],
    config: &PeerConfig,
) -> CandidateRule<'a> {
    CandidateRule {
        states,
        action_of_row,
        max_candidates: config.max_candidates,
        seed: config.seed,
    }
}

/// The candidates of a run of consecutive groups: each group's count, and the rows themselves.
struct ChunkCandidates {
    lengths: Vec<u32>,
    rows: Vec<u32>,
}

/// Draws the candidates of `groups`, whose peers `peers_of` gives.
fn draw_candidates<'p>(
    rule: &CandidateRule<'_>,
    groups: std::ops::Range<usize>,
    peers_of: impl Fn(usize) -> &'p [u32],
) -> ChunkCandidates {
    let mut chunk = ChunkCandidates {
        lengths: Vec::with_capacity(groups.len()),
        rows: Vec::new(),
    };
    let mut scratch = CandidateScratch::default();
    for group in groups {
        let before = chunk.rows.len();
        rule.push_candidates(group, peers_of(group), &mut scratch, &mut chunk.rows);
        chunk.lengths.push((chunk.rows.len() - before) as u32);
    }
    chunk
}

/// Groups the observation rows into distinct states, refusing values without a distance and
/// too few states for `k` peers each.
fn distinct_states(observations: &[f32], obs_dim: usize, k: usize) -> Result<Grouping, PeerError> {
    check_observation_values(observations, obs_dim)?;
    let states = group_equal_rows(observations, obs_dim);
    let distinct = states.len();
    if distinct <= k {
        return Err(PeerError::TooFewDistinctStates { k, distinct });
    }
    Ok(states)
}

/// Finds the `k` peers of every distinct state in parallel chunks of consecutive groups and
/// returns, in group order, what `each_chunk` makes of a chunk's groups and their peers (`k` a
/// group, concatenated). The tree is freed before the results are returned.
fn peers_by_chunk<T: Send>(
    observations: &[f32],
    obs_dim: usize,
    states: &Grouping,
    k: usize,
    progress: &(dyn Fn(usize) + Sync),
    each_chunk: impl Fn(std::ops::Range<usize>, &[u32]) -> T + Sync,
) -> Vec<T> {
    let distinct = states.len();
    let representatives: Vec<u32> = (0..distinct).map(|g| states.representative(g)).collect();
    let distinct_states = DistinctStates {
        observations,
        obs_dim,
        representatives: &representatives,
    };
    let tree = distinct_states.tree();
    (0..distinct.div_ceil(STATES_PER_CHUNK))
        .into_par_iter()
        .map(|chunk| {
            let groups = chunk * STATES_PER_CHUNK..((chunk + 1) * STATES_PER_CHUNK).min(distinct);
            let mut peers = Vec::with_capacity(groups.len() * k);
            let mut group_peers = Vec::with_capacity(k);
            let mut found = Vec::with_capacity(k + 1);
            let mut rows_done = 0;
            for group in groups.clone() {
                nearest_peers(
                    &tree,
                    &distinct_states,
                    group as u32,
                    k,
                    &mut found,
                    &mut group_peers,
                );
                peers.extend_from_slice(&group_peers);
                rows_done += states.rows_of(group).len();
            }
            let made = each_chunk(groups, &peers);
            progress(rows_done);
            made
        })
        .collect()
}

/// Checks that observations and actions split into the same, representable number of rows.
fn check_shapes(
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
) -> Result<(), PeerError> {
    let rows = check_observation_shape(observations, obs_dim)?;
    if act_dim == 0 {
        return Err(PeerError::ZeroDimension { field: "act_dim" });
    }
    if actions.len() != rows * act_dim {
        return Err(PeerError::ActionLength {
            len: actions.len(),
            rows,
            act_dim,
        });
    }
    Ok(())
}

/// Checks that observations split into a representable, non-zero number of rows; returns it.
fn check_observation_shape(observations: &[f32], obs_dim: usize) -> Result<usize, PeerError> {
    if obs_dim == 0 {
        return Err(PeerError::ZeroDimension { field: "obs_dim" });
    }
    if observations.is_empty() {
        return Err(PeerError::EmptyDataset);
    }
    if !observations.len().is_multiple_of(obs_dim) {
        return Err(PeerError::ObservationLength {
            len: observations.len(),
            obs_dim,
        });
    }
    let rows = observations.len() / obs_dim;
    if rows >= u32::MAX as usize {
        return Err(PeerError::TooManyRows { rows });
    }
    Ok(rows)
}

/// Rejects NaN and infinities, which have no distance.
fn check_observation_values(observations: &[f32], obs_dim: usize) -> Result<(), PeerError> {
    match observations.par_iter().position_first(|v| !v.is_finite()) {
        Some(at) => Err(PeerError::UnusableObservation {
            row: at / obs_dim,
            column: at % obs_dim,
            value: observations[at],
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests;
