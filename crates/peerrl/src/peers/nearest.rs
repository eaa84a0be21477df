//! Exact nearest-neighbour queries among a fixed set of points of any dimension, for arbitrary
//! query points (PRDC's dataset constraint searches `[β·s, a]` this way, the in-distribution
//! analysis the states nearest a visited one).
//!
//! Points that are exactly equal (same rule as the distinct states: f32 bit patterns, `-0.0`
//! taken as `+0.0`) are stored once, answered by the first row holding them and remembering every
//! row that does, so datasets with many repeated rows build small trees. Distances are squared Euclidean, accumulated in f64 from
//! the f32 values. The search is the exact KD-tree of the peer index (`kdtree.rs`).

use rayon::prelude::*;

use super::PeerError;
use super::grouping::{Grouping, group_equal_rows};
use super::kdtree::{Found, KdTree};

/// The answer to one nearest-neighbour query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Nearest {
    /// The first row of the point set holding the nearest point.
    pub row: usize,
    /// Its squared Euclidean distance to the query.
    pub squared_distance: f64,
}

/// A nearest-neighbour index over the rows of a point matrix.
pub struct NearestPoints {
    dim: usize,
    rows: usize,
    /// The rows of each distinct point, by distinct-point number.
    grouping: Grouping,
    tree: KdTree,
}

impl std::fmt::Debug for NearestPoints {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NearestPoints")
            .field("dim", &self.dim)
            .field("rows", &self.rows)
            .field("distinct", &self.grouping.len())
            .finish()
    }
}

impl NearestPoints {
    /// Indexes the `points.len() / dim` rows of `points` (row-major, `dim` values a row).
    ///
    /// Rejects a zero `dim`, no rows, a length that is not a multiple of `dim`, 2^32 − 1 rows or
    /// more, and values that are not finite.
    pub fn build(points: &[f32], dim: usize) -> Result<Self, PeerError> {
        if dim == 0 {
            return Err(PeerError::ZeroDimension { field: "dim" });
        }
        if points.is_empty() {
            return Err(PeerError::EmptyDataset);
        }
        if !points.len().is_multiple_of(dim) {
            return Err(PeerError::PointLength {
                len: points.len(),
                dim,
            });
        }
        let rows = points.len() / dim;
        if rows >= u32::MAX as usize {
            return Err(PeerError::TooManyRows { rows });
        }
        if let Some(at) = points.par_iter().position_first(|v| !v.is_finite()) {
            return Err(PeerError::UnusablePoint {
                row: at / dim,
                column: at % dim,
                value: points[at],
            });
        }
        let grouping = group_equal_rows(points, dim);
        let tree = KdTree::build(dim, grouping.len(), |n, out| {
            let row = grouping.representative(n as usize) as usize;
            out.copy_from_slice(&points[row * dim..(row + 1) * dim]);
        });
        Ok(Self {
            dim,
            rows,
            grouping,
            tree,
        })
    }

    /// Values per point.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of rows indexed.
    pub fn len(&self) -> usize {
        self.rows
    }

    /// Whether no rows are indexed (never, since `build` refuses that).
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// Number of distinct points among the rows.
    pub fn num_distinct(&self) -> usize {
        self.grouping.len()
    }

    /// The indexed point nearest to `query`. Among equally near distinct points, the one whose
    /// first row comes first.
    ///
    /// # Panics
    /// Panics if `query.len() != dim()`.
    pub fn nearest(&self, query: &[f32]) -> Nearest {
        let mut found = Vec::with_capacity(1);
        self.search(query, 1, &mut found);
        self.answer(found[0])
    }

    /// The `n` distinct indexed points nearest to `query`, nearest first (ties by first row);
    /// fewer when there are fewer distinct points.
    ///
    /// # Panics
    /// Panics if `query.len() != dim()`.
    pub fn nearest_n(&self, query: &[f32], n: usize) -> Vec<Nearest> {
        let mut found = Vec::with_capacity(n);
        self.search(query, n, &mut found);
        found.into_iter().map(|f| self.answer(f)).collect()
    }

    fn search(&self, query: &[f32], n: usize, found: &mut Vec<Found>) {
        assert_eq!(
            query.len(),
            self.dim,
            "query has {} values, the points have {}",
            query.len(),
            self.dim
        );
        self.tree.nearest(query, n, found);
    }

    fn answer(&self, (squared_distance, point): Found) -> Nearest {
        Nearest {
            row: self.grouping.representative(point as usize) as usize,
            squared_distance,
        }
    }

    /// Every row holding the same point as `row`, ascending.
    ///
    /// # Panics
    /// Panics if `row >= len()`.
    pub fn rows_like(&self, row: usize) -> &[u32] {
        self.grouping
            .rows_of(self.grouping.group_of_row[row] as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::peers::kdtree::squared_distance;
    use rand::Rng as _;

    fn random_points(rows: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = crate::rng::seeded(seed);
        (0..rows * dim)
            .map(|_| rng.random_range(-2.0..2.0))
            .collect()
    }

    fn brute_force(points: &[f32], dim: usize, query: &[f32]) -> (usize, f64) {
        points
            .chunks_exact(dim)
            .enumerate()
            .map(|(row, p)| (row, squared_distance(query, p)))
            .fold((0, f64::INFINITY), |best, found| {
                if found.1 < best.1 { found } else { best }
            })
    }

    #[test]
    fn nearest_point_equals_brute_force() {
        for dim in [1, 2, 5, 14, 70] {
            let points = random_points(500, dim, dim as u64);
            let index = NearestPoints::build(&points, dim).expect("builds");
            let queries = random_points(100, dim, 1000 + dim as u64);
            for query in queries.chunks_exact(dim) {
                let found = index.nearest(query);
                let (row, distance) = brute_force(&points, dim, query);
                assert_eq!(found.row, row, "dim {dim}");
                assert!((found.squared_distance - distance).abs() <= 1e-9 * distance.max(1.0));
            }
        }
    }

    #[test]
    fn repeated_points_are_stored_once_and_answer_with_their_first_row() {
        let points = [0.0, 0.0, 1.0, 1.0, 0.0, -0.0, 1.0, 1.0, 5.0, 5.0];
        let index = NearestPoints::build(&points, 2).expect("builds");
        assert_eq!(index.len(), 5);
        assert_eq!(index.num_distinct(), 3);
        assert_eq!(index.nearest(&[0.9, 1.2]).row, 1);
        assert_eq!(index.nearest(&[0.1, 0.0]).row, 0);
        let far = index.nearest(&[5.0, 6.0]);
        assert_eq!(far.row, 4);
        assert_eq!(far.squared_distance, 1.0);
        assert_eq!(index.rows_like(3), [1, 3]);
        assert_eq!(index.rows_like(2), [0, 2]);
        assert_eq!(index.rows_like(4), [4]);
    }

    #[test]
    fn the_n_nearest_points_equal_brute_force_in_order() {
        let dim = 3;
        let points = random_points(400, dim, 7);
        let index = NearestPoints::build(&points, dim).expect("builds");
        for query in random_points(50, dim, 8).chunks_exact(dim) {
            let mut expected: Vec<(f64, usize)> = points
                .chunks_exact(dim)
                .enumerate()
                .map(|(row, p)| (squared_distance(query, p), row))
                .collect();
            expected.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            let found: Vec<usize> = index.nearest_n(query, 6).iter().map(|n| n.row).collect();
            let rows: Vec<usize> = expected[..6].iter().map(|&(_, row)| row).collect();
            assert_eq!(found, rows);
        }
        assert_eq!(index.nearest_n(&[0.0; 3], 1000).len(), 400);
    }

    #[test]
    fn unusable_points_are_rejected_with_their_position() {
        let err = NearestPoints::build(&[0.0, 1.0, f32::NAN, 2.0], 2).unwrap_err();
        assert!(
            matches!(err, PeerError::UnusablePoint { row: 1, column: 0, value } if value.is_nan()),
            "{err}"
        );
        assert!(NearestPoints::build(&[0.0, 1.0, 2.0], 2).is_err());
        assert!(NearestPoints::build(&[], 2).is_err());
        assert!(NearestPoints::build(&[1.0], 0).is_err());
    }
}
