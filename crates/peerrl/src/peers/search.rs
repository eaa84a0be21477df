//! Nearest-neighbour search over the distinct states, and the choice of K peers (Eq. 7).
//!
//! Distances are squared Euclidean on the raw observation values, computed in f64 from the f32
//! observations (the widening is exact, so two different f32 states essentially never round to
//! distance 0).
//!
//! **Dimension plan.** kiddo's trees are const-generic in the dimension, so every supported
//! dimension is a separate monomorphised tree, and each costs about 1.5 s of release compile
//! time on two cores. The list in `kd_tree_dims!` is therefore short: 1, 2, 3, 4, 6, 8, 11
//! (hopper), 17 (halfcheetah, walker2d), 24, 32 (ant, antmaze), 48 (adroit) and 64.
//! Observations are searched with a kiddo [`ImmutableKdTree`] of the smallest listed dimension
//! that holds them, the extra coordinates zero for tree points and queries alike, so padding adds
//! exactly 0 to every distance. It costs only speed: the padded coordinates are scanned in the
//! leaves, and kiddo splits dimensions cyclically by depth, so a padded dimension reached at a
//! depth above the real dimension cannot split and leaves there grow (a tree over n points is
//! about log2(n / 32) levels deep). Adding a dimension to the list removes its padding.
//! Above 64 values a KD-tree prunes little; such observations are searched by an exact
//! brute-force scan with the same results (the queries still run in parallel). No dimension is
//! refused.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::num::NonZeroUsize;

use super::PeerError;

/// A distinct state found by a search: its squared distance to the query and its group.
pub(crate) type Found = (f64, u32);

/// Exact nearest-neighbour queries among the distinct states, each given by its group number.
pub(crate) trait StateSearch: Sync {
    /// The `n` distinct states nearest to the state of `group` (itself included, at distance
    /// 0), in any order. `n` does not exceed the number of distinct states.
    fn nearest(&self, group: u32, n: NonZeroUsize) -> Vec<Found>;

    /// Every distinct state at squared distance at most `radius` from the state of `group`.
    fn within(&self, group: u32, radius: f64) -> Vec<Found>;
}

/// Distinct states as rows of the observation matrix: group `g` is row `representatives[g]`.
#[derive(Clone, Copy)]
pub(crate) struct DistinctStates<'a> {
    pub(crate) observations: &'a [f32],
    pub(crate) obs_dim: usize,
    pub(crate) representatives: &'a [u32],
}

impl DistinctStates<'_> {
    fn state(&self, group: u32) -> &[f32] {
        let row = self.representatives[group as usize] as usize;
        &self.observations[row * self.obs_dim..(row + 1) * self.obs_dim]
    }

    fn len(&self) -> usize {
        self.representatives.len()
    }
}

/// Squared Euclidean distance accumulated in f64 in dimension order.
pub(crate) fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = f64::from(x) - f64::from(y);
            d * d
        })
        .sum()
}

macro_rules! kd_tree_dims {
    ($($dim:literal),+) => {
        /// A KD-tree search of the smallest compiled dimension holding the observations, or
        /// `None` above the largest.
        fn kd_tree_search<'a>(
            states: DistinctStates<'a>,
        ) -> Option<Result<Box<dyn StateSearch + 'a>, PeerError>> {
            $(
                if states.obs_dim <= $dim {
                    return Some(KdTreeSearch::<$dim>::build(states).map(|s| Box::new(s) as _));
                }
            )+
            None
        }
    };
}

/// Invokes `$callback!` with the tree dimensions compiled in, ascending; a point is zero-padded
/// to the next one. Every KD-tree search of the crate dispatches on this one list, so each
/// dimension is monomorphised once.
macro_rules! with_kd_tree_dims {
    ($callback:ident) => {
        $callback!(1, 2, 3, 4, 6, 8, 11, 17, 24, 32, 48, 64);
    };
}
pub(crate) use with_kd_tree_dims;

with_kd_tree_dims!(kd_tree_dims);

/// The search used for `states`: a KD-tree up to 64, brute force above.
pub(crate) fn search_for<'a>(
    states: DistinctStates<'a>,
) -> Result<Box<dyn StateSearch + 'a>, PeerError> {
    kd_tree_search(states).unwrap_or_else(|| Ok(Box::new(BruteForceSearch { states })))
}

/// kiddo tree over the distinct states, zero-padded to `D` coordinates.
struct KdTreeSearch<'a, const D: usize> {
    tree: ImmutableKdTree<f64, D>,
    states: DistinctStates<'a>,
}

impl<'a, const D: usize> KdTreeSearch<'a, D> {
    fn build(states: DistinctStates<'a>) -> Result<Self, PeerError> {
        let groups: Vec<u32> = (0..states.len() as u32).collect();
        let tree = ImmutableKdTree::<f64, D>::new_from_source(
            &groups,
            |&group, d| states.state(group).get(d).map_or(0.0, |&v| f64::from(v)),
            |_, &group| group,
        )
        .map_err(|e| PeerError::KdTree {
            reason: e.to_string(),
        })?;
        Ok(Self { tree, states })
    }

    fn padded(&self, group: u32) -> [f64; D] {
        let mut point = [0.0; D];
        for (p, &v) in point.iter_mut().zip(self.states.state(group)) {
            *p = f64::from(v);
        }
        point
    }
}

impl<const D: usize> StateSearch for KdTreeSearch<'_, D> {
    fn nearest(&self, group: u32, n: NonZeroUsize) -> Vec<Found> {
        let query = self.padded(group);
        self.tree
            .query(&query)
            .nearest_n::<SquaredEuclidean<f64>>(n)
            .execute()
            .into_iter()
            .map(|found| (found.distance, found.item))
            .collect()
    }

    fn within(&self, group: u32, radius: f64) -> Vec<Found> {
        let query = self.padded(group);
        self.tree
            .query(&query)
            .within::<SquaredEuclidean<f64>>(radius)
            .execute()
            .into_iter()
            .map(|found| (found.distance, found.item))
            .collect()
    }
}

/// Exact scan over all distinct states, for dimensions above 64.
struct BruteForceSearch<'a> {
    states: DistinctStates<'a>,
}

impl StateSearch for BruteForceSearch<'_> {
    fn nearest(&self, group: u32, n: NonZeroUsize) -> Vec<Found> {
        let query = self.states.state(group);
        let mut best: Vec<Found> = Vec::with_capacity(n.get() + 1);
        for other in 0..self.states.len() as u32 {
            let found = (squared_distance(query, self.states.state(other)), other);
            if best.len() == n.get() && !by_distance_then_group(&found, &best[n.get() - 1]).is_lt()
            {
                continue;
            }
            let at = best.partition_point(|b| by_distance_then_group(b, &found).is_lt());
            best.insert(at, found);
            best.truncate(n.get());
        }
        best
    }

    fn within(&self, group: u32, radius: f64) -> Vec<Found> {
        let query = self.states.state(group);
        (0..self.states.len() as u32)
            .map(|other| (squared_distance(query, self.states.state(other)), other))
            .filter(|&(distance, _)| distance <= radius)
            .collect()
    }
}

fn by_distance_then_group(a: &Found, b: &Found) -> std::cmp::Ordering {
    a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))
}

/// Writes the `k` peers of `group` into `peers`, nearest first (Eq. 7).
///
/// The state itself is excluded by group identity, never by distance: another distinct state at
/// distance 0 is still a peer. Equal distances are ordered by group number, so that when more
/// states tie at the K-th distance than fit, the ones with the smaller group numbers are kept,
/// whatever order the search returns them in. `k + 1` must not exceed the number of distinct
/// states.
pub(crate) fn nearest_peers(
    search: &dyn StateSearch,
    num_states: usize,
    group: u32,
    k: usize,
    peers: &mut Vec<u32>,
) {
    // One beyond K + 1 shows whether the K-th peer's distance is shared by states not returned.
    let n = (k + 2).min(num_states);
    // n >= 2, since k >= 1 and num_states > k.
    let found = search.nearest(group, NonZeroUsize::new(n).unwrap_or(NonZeroUsize::MIN));
    let mut others: Vec<Found> = found.iter().copied().filter(|f| f.1 != group).collect();
    others.sort_unstable_by(by_distance_then_group);

    if n < num_states && others.len() >= k {
        let kth_distance = others[k - 1].0;
        let farthest = found.iter().map(|f| f.0).fold(f64::MIN, f64::max);
        if farthest <= kth_distance {
            others.extend(
                search
                    .within(group, kth_distance)
                    .into_iter()
                    .filter(|f| f.1 != group),
            );
            others.sort_unstable_by_key(|f| f.1);
            others.dedup_by_key(|f| f.1);
            others.sort_unstable_by(by_distance_then_group);
        }
    }
    peers.clear();
    peers.extend(others.iter().take(k).map(|f| f.1));
}
