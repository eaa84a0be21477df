//! Nearest-neighbour search over the distinct states, and the choice of K peers (Eq. 7).
//!
//! Distances are squared Euclidean on the raw observation values, computed in f64 from the f32
//! observations (the widening is exact, so two different f32 states essentially never round to
//! distance 0). The search is the exact KD-tree of `kdtree.rs`, for observations of any size.

use super::kdtree::{Found, KdTree};

/// Distinct states as rows of the observation matrix: group `g` is row `representatives[g]`.
#[derive(Clone, Copy)]
pub(crate) struct DistinctStates<'a> {
    pub(crate) observations: &'a [f32],
    pub(crate) obs_dim: usize,
    pub(crate) representatives: &'a [u32],
}

impl DistinctStates<'_> {
    pub(crate) fn state(&self, group: u32) -> &[f32] {
        let row = self.representatives[group as usize] as usize;
        &self.observations[row * self.obs_dim..(row + 1) * self.obs_dim]
    }

    fn len(&self) -> usize {
        self.representatives.len()
    }

    /// A KD-tree over the distinct states whose items are their group numbers.
    pub(crate) fn tree(&self) -> KdTree {
        KdTree::build(self.obs_dim, self.len(), |group, out| {
            out.copy_from_slice(self.state(group));
        })
    }
}

/// Writes the `k` peers of `group` into `peers`, nearest first (Eq. 7).
///
/// The state itself is excluded by group identity, never by distance: another distinct state at
/// distance 0 is still a peer. Equal distances are ordered by group number, so that when more
/// states tie at the K-th distance than fit, the ones with the smaller group numbers are kept.
/// `k + 1` must not exceed the number of distinct states.
pub(crate) fn nearest_peers(
    tree: &KdTree,
    states: &DistinctStates<'_>,
    group: u32,
    k: usize,
    found: &mut Vec<Found>,
    peers: &mut Vec<u32>,
) {
    // The K + 1 first in (distance, group) order hold the state itself or exceed K others by one.
    tree.nearest(states.state(group), k + 1, found);
    peers.clear();
    peers.extend(found.iter().map(|f| f.1).filter(|&g| g != group).take(k));
}
