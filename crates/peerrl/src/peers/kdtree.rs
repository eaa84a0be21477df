//! An exact KD-tree over f32 points of any dimension, for the peer index and PRDC's search.
//!
//! **Exactness.** Distances are squared Euclidean, accumulated in f64 in dimension order from the
//! f32 values ([`squared_distance`]), and a query returns the `n` points that come first in the
//! order (distance, item number): the same answer a brute-force scan sorting by that pair gives,
//! ties included. The search itself works with f32 estimates summed in vectorised lanes, turned
//! into lower bounds of the f64 distance by a rounding-error slack ([`Slack`]): a point is
//! discarded, or a subtree skipped (by the distance to its bounding box), only when that lower
//! bound exceeds the current n-th distance, and only the points that survive get their exact
//! f64 distance. So no candidate is ever lost to rounding, and the f64 sums, the slow part, are
//! taken for few points.
//!
//! **Shape.** Each node splits its points at the median of the coordinate with the widest
//! spread, so locomotion states, whose velocity coordinates span a hundred times the range of
//! their joint angles, are cut along the directions that separate them. (Trees that split
//! dimensions cyclically waste half their levels on narrow coordinates, and their queries then
//! scan hundreds of leaves.) Points are stored in tree order, so a leaf scan reads contiguous
//! memory.

/// Squared Euclidean distance accumulated in f64 in dimension order.
pub(crate) fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    let mut sum = 0.0;
    for (&x, &y) in a.iter().zip(b) {
        let d = f64::from(x) - f64::from(y);
        sum += d * d;
    }
    sum
}

/// Values summed by one accumulator lane of [`approximate_squared_distance`].
const LANES: usize = 8;

/// The squared distance in f32, summed in [`LANES`] independent lanes so that it vectorises: a
/// fast estimate, turned into a bound by [`Slack::lower_bound`].
fn approximate_squared_distance(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let (a_rest, b_rest) = (a_chunks.remainder(), b_chunks.remainder());
    for (a, b) in a_chunks.zip(b_chunks) {
        for lane in 0..LANES {
            let d = a[lane] - b[lane];
            lanes[lane] += d * d;
        }
    }
    for (lane, (&x, &y)) in a_rest.iter().zip(b_rest).enumerate() {
        let d = x - y;
        lanes[lane] += d * d;
    }
    lanes.iter().sum()
}

/// How far an f32 estimate of a squared distance in `dim` coordinates may lie above the f64 sum
/// of [`squared_distance`] for the same pair.
///
/// Each difference, square and addition rounds once, so for `dim` non-negative terms the f32
/// sum lies within a relative 2^-24·(dim + 1) of the real sum, plus under 2^-149 a term where
/// squares fall below the normal range; the f64 sum lies within 2^-53·(dim + 1) of the real
/// sum. The slack below doubles the relative part and takes 2^-126 a term, so that
/// `lower_bound` never exceeds the f64 sum. An estimate that overflowed bounds nothing.
#[derive(Clone, Copy, Debug)]
struct Slack {
    relative: f64,
    absolute: f64,
}

impl Slack {
    fn new(dim: usize) -> Self {
        let terms = dim as f64 + 2.0;
        Self {
            relative: 2.0 * terms * (f64::from(f32::EPSILON) / 2.0 + f64::EPSILON / 2.0),
            absolute: terms * f64::from(f32::MIN_POSITIVE),
        }
    }

    /// A value at most the f64 squared distance of the pair whose f32 estimate is `estimate`.
    fn lower_bound(self, estimate: f32) -> f64 {
        if estimate.is_finite() {
            f64::from(estimate) * (1.0 - self.relative) - self.absolute
        } else {
            f64::NEG_INFINITY
        }
    }
}

/// Points per leaf at most (fewer only where a node's points are all equal).
const LEAF_SIZE: usize = 16;

/// Sentinel child of a leaf.
const NO_CHILD: u32 = u32::MAX;

#[derive(Clone, Copy, Debug)]
struct Node {
    /// Range of this node's points in tree order.
    start: u32,
    end: u32,
    /// Children, or [`NO_CHILD`] for a leaf.
    left: u32,
    right: u32,
    /// Coordinate and value of the split: the left child's points have coordinate ≤ `value`,
    /// the right child's ≥ `value`.
    split_dim: u32,
    split_value: f32,
}

/// A found point: its squared distance to the query and its item number.
pub(crate) type Found = (f64, u32);

/// KD-tree over a fixed set of points, each carrying an item number.
#[derive(Clone, Debug)]
pub(crate) struct KdTree {
    dim: usize,
    /// Points in tree order, row-major.
    points: Vec<f32>,
    /// Item number of each point in tree order.
    items: Vec<u32>,
    nodes: Vec<Node>,
    /// Bounding box of each node: `dim` minima then `dim` maxima.
    boxes: Vec<f32>,
    slack: Slack,
}

impl KdTree {
    /// Builds the tree over the items `0..count`; `point(item, out)` writes the `dim`
    /// coordinates of an item into `out`. The caller guarantees finite values, `dim > 0` and
    /// fewer than `u32::MAX` items.
    pub(crate) fn build(dim: usize, count: usize, point: impl Fn(u32, &mut [f32])) -> Self {
        let mut coordinates = vec![0.0f32; count * dim];
        for (item, out) in coordinates.chunks_exact_mut(dim).enumerate() {
            point(item as u32, out);
        }
        let mut order: Vec<u32> = (0..count as u32).collect();
        let mut tree = Self {
            dim,
            points: Vec::new(),
            items: Vec::new(),
            nodes: Vec::with_capacity(2 * count.div_ceil(LEAF_SIZE)),
            boxes: Vec::new(),
            slack: Slack::new(dim),
        };
        if count > 0 {
            tree.split(&coordinates, &mut order, 0);
        }
        gather_rows_in_place(&mut coordinates, dim, &order);
        tree.points = coordinates;
        tree.items = order;
        tree
    }

    /// Appends the node over `order[..]` (positions `offset..` in tree order) and its subtree;
    /// returns its number.
    fn split(&mut self, coordinates: &[f32], order: &mut [u32], offset: usize) -> u32 {
        let dim = self.dim;
        let number = self.nodes.len() as u32;
        let (mut lo, mut hi) = (vec![f32::INFINITY; dim], vec![f32::NEG_INFINITY; dim]);
        for &i in order.iter() {
            let p = &coordinates[i as usize * dim..(i as usize + 1) * dim];
            for d in 0..dim {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        self.boxes.extend_from_slice(&lo);
        self.boxes.extend_from_slice(&hi);
        let (split_dim, spread) =
            (0..dim)
                .map(|d| (d, hi[d] - lo[d]))
                .fold(
                    (0, f32::NEG_INFINITY),
                    |best, c| if c.1 > best.1 { c } else { best },
                );
        self.nodes.push(Node {
            start: offset as u32,
            end: (offset + order.len()) as u32,
            left: NO_CHILD,
            right: NO_CHILD,
            split_dim: split_dim as u32,
            split_value: 0.0,
        });
        if order.len() <= LEAF_SIZE || spread <= 0.0 {
            return number;
        }
        let mid = order.len() / 2;
        let coordinate = |i: u32| coordinates[i as usize * dim + split_dim];
        order.select_nth_unstable_by(mid, |&a, &b| coordinate(a).total_cmp(&coordinate(b)));
        let split_value = coordinate(order[mid]);
        let (left_order, right_order) = order.split_at_mut(mid);
        let left = self.split(coordinates, left_order, offset);
        let right = self.split(coordinates, right_order, offset + mid);
        let node = &mut self.nodes[number as usize];
        node.left = left;
        node.right = right;
        node.split_value = split_value;
        number
    }

    /// The `n` points first in (distance, item) order from `query`, in that order. Fewer when
    /// the tree holds fewer.
    pub(crate) fn nearest(&self, query: &[f32], n: usize, found: &mut Vec<Found>) {
        debug_assert_eq!(query.len(), self.dim);
        found.clear();
        if n == 0 || self.nodes.is_empty() {
            return;
        }
        let mut nearest_in_box = vec![0.0; self.dim];
        self.visit(0, query, n, found, &mut nearest_in_box);
    }

    fn visit(
        &self,
        node: u32,
        query: &[f32],
        n: usize,
        found: &mut Vec<Found>,
        nearest_in_box: &mut [f32],
    ) {
        let node = self.nodes[node as usize];
        if node.left == NO_CHILD {
            for at in node.start as usize..node.end as usize {
                let point = &self.points[at * self.dim..(at + 1) * self.dim];
                let estimate = approximate_squared_distance(query, point);
                if self.slack.lower_bound(estimate) <= worst(found, n) {
                    offer(found, n, (squared_distance(query, point), self.items[at]));
                }
            }
            return;
        }
        let (near, far) = if query[node.split_dim as usize] <= node.split_value {
            (node.left, node.right)
        } else {
            (node.right, node.left)
        };
        for child in [near, far] {
            if self.box_distance(child, query, nearest_in_box) <= worst(found, n) {
                self.visit(child, query, n, found, nearest_in_box);
            }
        }
    }

    /// A lower bound of the computed distance from `query` to every point in the bounding box
    /// of `node` (see the module documentation).
    fn box_distance(&self, node: u32, query: &[f32], nearest_in_box: &mut [f32]) -> f64 {
        let at = node as usize * 2 * self.dim;
        let (lo, hi) = self.boxes[at..at + 2 * self.dim].split_at(self.dim);
        for (((out, &q), &l), &h) in nearest_in_box.iter_mut().zip(query).zip(lo).zip(hi) {
            // Not `clamp`, whose checks of its bounds cost a branch a coordinate.
            *out = if q < l {
                l
            } else if q > h {
                h
            } else {
                q
            };
        }
        self.slack
            .lower_bound(approximate_squared_distance(query, nearest_in_box))
    }
}

/// Reorders the rows of `values` (`dim` values a row) so that row `t` becomes the old row
/// `order[t]`, following the permutation's cycles with one spare row: a second copy of a
/// million-state matrix would be the index build's largest temporary.
fn gather_rows_in_place(values: &mut [f32], dim: usize, order: &[u32]) {
    let mut placed = vec![false; order.len()];
    let mut spare = vec![0.0f32; dim];
    for start in 0..order.len() {
        if placed[start] {
            continue;
        }
        spare.copy_from_slice(&values[start * dim..(start + 1) * dim]);
        let mut at = start;
        loop {
            placed[at] = true;
            let from = order[at] as usize;
            if from == start {
                values[at * dim..(at + 1) * dim].copy_from_slice(&spare);
                break;
            }
            values.copy_within(from * dim..(from + 1) * dim, at * dim);
            at = from;
        }
    }
}

/// The distance a new point must not exceed to enter a full list of `n`.
fn worst(found: &[Found], n: usize) -> f64 {
    if found.len() < n {
        f64::INFINITY
    } else {
        found[n - 1].0
    }
}

/// Inserts `candidate` into the sorted list `found` if it is among the first `n`.
fn offer(found: &mut Vec<Found>, n: usize, candidate: Found) {
    let before = |a: &Found, b: &Found| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).is_lt();
    if found.len() == n && !before(&candidate, &found[n - 1]) {
        return;
    }
    let at = found.partition_point(|f| before(f, &candidate));
    found.insert(at, candidate);
    found.truncate(n);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    fn brute_force(points: &[f32], dim: usize, query: &[f32], n: usize) -> Vec<Found> {
        let mut all: Vec<Found> = points
            .chunks_exact(dim)
            .enumerate()
            .map(|(i, p)| (squared_distance(query, p), i as u32))
            .collect();
        all.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        all.truncate(n);
        all
    }

    fn tree_over(points: &[f32], dim: usize) -> KdTree {
        let rows = points.len() / dim;
        KdTree::build(dim, rows, |i, out| {
            out.copy_from_slice(&points[i as usize * dim..(i as usize + 1) * dim]);
        })
    }

    #[test]
    fn rows_gathered_in_place_equal_a_gathered_copy() {
        use rand::seq::SliceRandom as _;
        let mut rng = crate::rng::seeded(3);
        for (rows, dim) in [(1, 2), (2, 1), (257, 3), (1000, 5)] {
            let values: Vec<f32> = (0..rows * dim).map(|v| v as f32).collect();
            let mut order: Vec<u32> = (0..rows as u32).collect();
            order.shuffle(&mut rng);
            let copy: Vec<f32> = order
                .iter()
                .flat_map(|&r| &values[r as usize * dim..(r as usize + 1) * dim])
                .copied()
                .collect();
            let mut in_place = values.clone();
            gather_rows_in_place(&mut in_place, dim, &order);
            assert_eq!(in_place, copy, "{rows} rows of {dim}");
        }
    }

    #[test]
    fn nearest_equals_a_sorted_brute_force_scan() {
        let mut rng = crate::rng::seeded(7);
        for dim in [1, 3, 11, 70] {
            // Anisotropic, like locomotion states: coordinate d spans 10^(d mod 3).
            let points: Vec<f32> = (0..3000 * dim)
                .map(|i| rng.random_range(-1.0f32..1.0) * 10f32.powi((i % dim % 3) as i32))
                .collect();
            let tree = tree_over(&points, dim);
            let mut found = Vec::new();
            for q in 0..50 {
                let query: Vec<f32> = if q % 2 == 0 {
                    points[q * dim..(q + 1) * dim].to_vec()
                } else {
                    (0..dim).map(|_| rng.random_range(-20.0..20.0)).collect()
                };
                for n in [1, 12, 40] {
                    tree.nearest(&query, n, &mut found);
                    assert_eq!(
                        found,
                        brute_force(&points, dim, &query, n),
                        "dim {dim} n {n}"
                    );
                }
            }
        }
    }

    #[test]
    fn huge_and_subnormal_coordinates_are_answered_exactly() {
        // Differences that overflow f32 (their estimates bound nothing) and squares that fall
        // below its normal range (where the slack's absolute part matters), mixed with
        // ordinary values, in a width that leaves a remainder after the lanes.
        let mut rng = crate::rng::seeded(5);
        let dim = 11;
        let scales = [3.0e38f32, 1.0e-39, 1.0e-20, 1.0];
        let points: Vec<f32> = (0..2000 * dim)
            .map(|i| rng.random_range(-1.0f32..1.0) * scales[(i / dim + i % dim) % scales.len()])
            .collect();
        let tree = tree_over(&points, dim);
        let mut found = Vec::new();
        for q in 0..40 {
            let query = &points[q * 37 % 2000 * dim..][..dim];
            for n in [1, 9] {
                tree.nearest(query, n, &mut found);
                assert_eq!(
                    found,
                    brute_force(&points, dim, query, n),
                    "query {q} n {n}"
                );
            }
        }
    }

    #[test]
    fn ties_are_broken_by_item_number_and_equal_points_are_kept() {
        // A 1-D grid with repeats: many exact ties at every distance.
        let points: Vec<f32> = (0..400).map(|i| (i % 37) as f32).collect();
        let tree = tree_over(&points, 1);
        let mut found = Vec::new();
        for query in [0.0f32, 5.0, 18.5, 36.0, 100.0] {
            for n in [1, 5, 11, 23] {
                tree.nearest(&[query], n, &mut found);
                assert_eq!(
                    found,
                    brute_force(&points, 1, &[query], n),
                    "q {query} n {n}"
                );
            }
        }
    }

    #[test]
    fn small_and_empty_trees_answer_what_they_hold() {
        let tree = tree_over(&[1.0, 2.0, 3.0, 4.0], 2);
        let mut found = Vec::new();
        tree.nearest(&[0.0, 0.0], 5, &mut found);
        assert_eq!(found, vec![(5.0, 0), (25.0, 1)]);
        let empty = KdTree::build(2, 0, |_, _| {});
        empty.nearest(&[0.0, 0.0], 3, &mut found);
        assert!(found.is_empty());
    }
}
