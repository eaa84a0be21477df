//! Exact nearest-neighbour queries among a fixed set of points of any dimension, for arbitrary
//! query points (PRDC's dataset constraint searches `[β·s, a]` this way).
//!
//! Points that are exactly equal (same rule as the distinct states: f32 bit patterns, `-0.0`
//! taken as `+0.0`) are stored once, as the first row holding them, so datasets with many
//! repeated rows build small trees. Distances are squared Euclidean, accumulated in f64 from
//! the f32 values. The search is the one of the peer index (see `search.rs` for the dimension
//! plan): a kiddo KD-tree of the smallest compiled dimension that holds the points, zero-padded,
//! up to 64 values; an exact scan above.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::PeerError;
use super::grouping::group_equal_rows;
use super::search::{squared_distance, with_kd_tree_dims};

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
    /// First row of each distinct point, by distinct-point number.
    representatives: Vec<u32>,
    search: Box<dyn PointSearch>,
}

impl std::fmt::Debug for NearestPoints {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NearestPoints")
            .field("dim", &self.dim)
            .field("rows", &self.rows)
            .field("distinct", &self.representatives.len())
            .finish()
    }
}

impl NearestPoints {
    /// Indexes the `points.len() / dim` rows of `points` (row-major, `dim` values a row).
    ///
    /// Rejects a zero `dim`, no rows, a length that is not a multiple of `dim`, 2^32 − 1 rows or
    /// more, and values that are not finite or are ±`f32::MAX` (kiddo's sentinel).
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
        if let Some(at) = points
            .par_iter()
            .position_first(|v| !v.is_finite() || v.abs() == f32::MAX)
        {
            return Err(PeerError::UnusablePoint {
                row: at / dim,
                column: at % dim,
                value: points[at],
            });
        }
        let grouping = group_equal_rows(points, dim);
        let representatives: Vec<u32> = (0..grouping.len())
            .map(|g| grouping.representative(g))
            .collect();
        let distinct: Vec<f32> = representatives
            .iter()
            .flat_map(|&r| &points[r as usize * dim..(r as usize + 1) * dim])
            .copied()
            .collect();
        let search = point_search(distinct, dim)?;
        Ok(Self {
            dim,
            rows,
            representatives,
            search,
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
        self.representatives.len()
    }

    /// The indexed point nearest to `query`. Among equally near distinct points any one may be
    /// returned, the same one for the same index and query.
    ///
    /// # Panics
    /// Panics if `query.len() != dim()`.
    pub fn nearest(&self, query: &[f32]) -> Nearest {
        assert_eq!(
            query.len(),
            self.dim,
            "query has {} values, the points have {}",
            query.len(),
            self.dim
        );
        let (squared_distance, point) = self.search.nearest(query);
        Nearest {
            row: self.representatives[point as usize] as usize,
            squared_distance,
        }
    }
}

/// Nearest distinct point (squared distance, distinct-point number) to a query of `dim` values.
trait PointSearch: Send + Sync {
    fn nearest(&self, query: &[f32]) -> (f64, u32);
}

macro_rules! point_search_dims {
    ($($dim:literal),+) => {
        /// A KD-tree of the smallest compiled dimension holding the points, or an exact scan
        /// above the largest.
        fn point_search(points: Vec<f32>, dim: usize) -> Result<Box<dyn PointSearch>, PeerError> {
            $(
                if dim <= $dim {
                    return Ok(Box::new(KdTreePoints::<$dim>::build(&points, dim)?));
                }
            )+
            Ok(Box::new(BruteForcePoints { points, dim }))
        }
    };
}

with_kd_tree_dims!(point_search_dims);

/// kiddo tree over the distinct points, zero-padded to `D` coordinates.
struct KdTreePoints<const D: usize> {
    tree: ImmutableKdTree<f64, D>,
}

impl<const D: usize> KdTreePoints<D> {
    fn build(points: &[f32], dim: usize) -> Result<Self, PeerError> {
        let numbers: Vec<u32> = (0..(points.len() / dim) as u32).collect();
        let tree = ImmutableKdTree::<f64, D>::new_from_source(
            &numbers,
            |&n, d| {
                if d < dim {
                    f64::from(points[n as usize * dim + d])
                } else {
                    0.0
                }
            },
            |_, &n| n,
        )
        .map_err(|e| PeerError::KdTree {
            reason: e.to_string(),
        })?;
        Ok(Self { tree })
    }
}

impl<const D: usize> PointSearch for KdTreePoints<D> {
    fn nearest(&self, query: &[f32]) -> (f64, u32) {
        let mut padded = [0.0; D];
        for (p, &v) in padded.iter_mut().zip(query) {
            *p = f64::from(v);
        }
        let found = self
            .tree
            .query(&padded)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        (found.distance, found.item)
    }
}

/// Exact scan over all distinct points, for dimensions above 64.
struct BruteForcePoints {
    points: Vec<f32>,
    dim: usize,
}

impl PointSearch for BruteForcePoints {
    fn nearest(&self, query: &[f32]) -> (f64, u32) {
        self.points
            .chunks_exact(self.dim)
            .enumerate()
            .map(|(i, point)| (squared_distance(query, point), i as u32))
            .fold((f64::INFINITY, 0), |best, found| {
                if found.0 < best.0 { found } else { best }
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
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
    fn nearest_point_equals_brute_force_in_tree_and_scan_dimensions() {
        // 5 and 14 are padded trees, 70 is above the largest tree and scanned.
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
