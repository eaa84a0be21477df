//! The candidate action set A' of one distinct state (§3.1): the distinct actions of its own
//! group and of its K peer groups, each given by the dataset row of its first occurrence.
//!
//! Own-group actions come first, in row order, then the peers' actions, nearest peer first.
//! When there are more than the cap, the own-group actions are kept (a seeded sample of them if
//! they alone exceed the cap) and the remaining places go to a seeded sample of the peer
//! actions; sampled actions keep their relative order.

use rand::seq::index;
use std::collections::HashSet;

use super::grouping::Grouping;
use crate::rng;

/// Mixed into the user seed so the sampling streams of this module are not the streams that
/// other parts of a run derive from the same seed.
const CANDIDATE_SAMPLING_DOMAIN: u64 = u64::from_le_bytes(*b"peerscap");

/// Reusable buffers for [`push_candidates`].
#[derive(Default)]
pub(crate) struct CandidateScratch {
    seen_actions: HashSet<u32>,
    own: Vec<u32>,
    from_peers: Vec<u32>,
}

/// How one group's candidates are drawn.
pub(crate) struct CandidateRule<'a> {
    /// Distinct-state groups of the dataset rows.
    pub(crate) states: &'a Grouping,
    /// Distinct-action number of every dataset row.
    pub(crate) action_of_row: &'a [u32],
    /// Most candidates kept per state.
    pub(crate) max_candidates: usize,
    /// Seed of the sampling when over `max_candidates`.
    pub(crate) seed: u64,
}

impl CandidateRule<'_> {
    /// Appends the candidate rows of `group`, whose peers are `peers`, to `out`.
    pub(crate) fn push_candidates(
        &self,
        group: usize,
        peers: &[u32],
        scratch: &mut CandidateScratch,
        out: &mut Vec<u32>,
    ) {
        scratch.seen_actions.clear();
        scratch.own.clear();
        scratch.from_peers.clear();
        for &row in self.states.rows_of(group) {
            if scratch
                .seen_actions
                .insert(self.action_of_row[row as usize])
            {
                scratch.own.push(row);
            }
        }
        for &peer in peers {
            for &row in self.states.rows_of(peer as usize) {
                if scratch
                    .seen_actions
                    .insert(self.action_of_row[row as usize])
                {
                    scratch.from_peers.push(row);
                }
            }
        }

        let cap = self.max_candidates;
        if scratch.own.len() + scratch.from_peers.len() <= cap {
            out.extend_from_slice(&scratch.own);
            out.extend_from_slice(&scratch.from_peers);
            return;
        }
        let mut rng = rng::stream(self.seed ^ CANDIDATE_SAMPLING_DOMAIN, group as u64);
        if scratch.own.len() >= cap {
            push_sample(&mut rng, &scratch.own, cap, out);
        } else {
            out.extend_from_slice(&scratch.own);
            push_sample(&mut rng, &scratch.from_peers, cap - scratch.own.len(), out);
        }
    }
}

/// Appends `amount` of `rows`, drawn without replacement, in their order in `rows`.
fn push_sample(rng: &mut rng::Rng, rows: &[u32], amount: usize, out: &mut Vec<u32>) {
    let mut picked = index::sample(rng, rows.len(), amount).into_vec();
    picked.sort_unstable();
    out.extend(picked.into_iter().map(|i| rows[i]));
}
