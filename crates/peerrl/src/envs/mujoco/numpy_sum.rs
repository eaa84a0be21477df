//! Sums in NumPy's order, so that costs summed here round exactly as `np.sum` rounds them.
//!
//! `np.sum` of a contiguous float array is a pairwise sum: below 8 elements a plain running sum
//! from zero; up to 128 elements eight interleaved running sums combined as a tree, then the
//! remainder added in turn; above that, the two halves (split at a multiple of 8) summed
//! recursively. The accumulator has the array's own type, so an f32 array sums in f32.
//!
//! `np.dot` and `np.linalg.norm` of float64 vectors go to BLAS instead: [`blas_dot`] follows
//! the `ddot` of the OpenBLAS inside NumPy's wheels as it runs on AVX-512 machines (its SkylakeX
//! kernel), fused multiply-adds included.

use std::ops::Add;

/// The block size below which NumPy stops splitting.
const BLOCK: usize = 128;

/// `np.sum(values)` for a contiguous 1-D array of f32 or f64.
pub(super) fn pairwise_sum<T: Copy + Add<Output = T> + Default>(values: &[T]) -> T {
    let n = values.len();
    if n < 8 {
        values.iter().fold(T::default(), |sum, &x| sum + x)
    } else if n <= BLOCK {
        let mut r: [T; 8] = std::array::from_fn(|j| values[j]);
        let whole = n - n % 8;
        for chunk in values[8..whole].chunks_exact(8) {
            for (acc, &x) in r.iter_mut().zip(chunk) {
                *acc = *acc + x;
            }
        }
        let tree = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        values[whole..].iter().fold(tree, |sum, &x| sum + x)
    } else {
        let half = n / 2;
        let split = half - half % 8;
        pairwise_sum(&values[..split]) + pairwise_sum(&values[split..])
    }
}

/// `np.sum(np.square(values))` for a contiguous f32 array: squares and sum in f32.
pub(super) fn sum_of_squares_f32(values: &[f32]) -> f32 {
    let squares: Vec<f32> = values.iter().map(|x| x * x).collect();
    pairwise_sum(&squares)
}

/// `np.dot(x, y)` of two float64 vectors of one length: blocks of 32 products accumulated by
/// fused multiply-add in four 8-lane accumulators, folded to four 4-lane ones, then blocks of 16
/// into those, the lanes reduced (accumulators in turn, then halves, then the pair), and the
/// last `len % 16` products added one by one by fused multiply-add.
pub(super) fn blas_dot(x: &[f64], y: &[f64]) -> f64 {
    debug_assert_eq!(x.len(), y.len());
    let n = x.len();
    let in_blocks = n & !15;
    let mut wide = [[0.0f64; 8]; 4];
    let mut i = 0;
    while i + 32 <= in_blocks {
        for (k, acc) in wide.iter_mut().enumerate() {
            for (l, lane) in acc.iter_mut().enumerate() {
                let at = i + 8 * k + l;
                *lane = x[at].mul_add(y[at], *lane);
            }
        }
        i += 32;
    }
    let mut narrow: [[f64; 4]; 4] =
        std::array::from_fn(|k| std::array::from_fn(|l| wide[k][l] + wide[k][l + 4]));
    while i < in_blocks {
        for (k, acc) in narrow.iter_mut().enumerate() {
            for (l, lane) in acc.iter_mut().enumerate() {
                let at = i + 4 * k + l;
                *lane = x[at].mul_add(y[at], *lane);
            }
        }
        i += 16;
    }
    let lanes: [f64; 4] =
        std::array::from_fn(|l| ((narrow[0][l] + narrow[1][l]) + narrow[2][l]) + narrow[3][l]);
    let mut dot = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
    for at in i..n {
        dot = y[at].mul_add(x[at], dot);
    }
    dot
}

/// `np.linalg.norm(v)` of a float64 vector: the square root of [`blas_dot`]`(v, v)`.
pub(super) fn blas_norm(v: &[f64]) -> f64 {
    blas_dot(v, v).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_sums_run_left_to_right() {
        let values = [1e8_f32, 1.0, -1e8, 1.0];
        assert_eq!(pairwise_sum(&values), ((1e8_f32 + 1.0) + -1e8) + 1.0);
    }

    #[test]
    fn eight_values_sum_as_a_tree() {
        let values = [1e8_f32, 1.0, 1.0, 1.0, -1e8, 1.0, 1.0, 1.0];
        // Left to right the 1s vanish into 1e8; as a tree (1e8 + 1) + (1 + 1) keeps 2 of them.
        let tree = ((1e8_f32 + 1.0) + (1.0 + 1.0)) + ((-1e8 + 1.0) + (1.0 + 1.0));
        assert_eq!(pairwise_sum(&values), tree);
        assert_ne!(tree, values.iter().sum::<f32>());
    }

    #[test]
    fn remainder_after_blocks_is_added_in_turn() {
        let values: Vec<f64> = (0..11).map(|i| 0.1 * f64::from(i)).collect();
        let r: Vec<f64> = (0..8).map(|j| values[j]).collect();
        let tree = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        assert_eq!(
            pairwise_sum(&values),
            ((tree + values[8]) + values[9]) + values[10]
        );
    }

    #[test]
    fn long_sums_split_at_a_multiple_of_eight() {
        let values: Vec<f64> = (0..300).map(|i| (f64::from(i) * 0.37).sin()).collect();
        let expected = pairwise_sum(&values[..144]) + pairwise_sum(&values[144..]);
        assert_eq!(pairwise_sum(&values), expected);
    }

    #[test]
    fn short_dots_are_a_chain_of_fused_multiply_adds() {
        let (x, y) = ([0.1, 0.2, 0.3], [0.7, -0.3, 1.1]);
        let chain = 0.3f64.mul_add(1.1, (-0.3f64).mul_add(0.2, 0.1 * 0.7));
        assert_eq!(blas_dot(&x, &y), chain);
    }

    #[test]
    fn long_dots_fold_their_lanes_before_the_tail() {
        let x: Vec<f64> = (0..33).map(|i| (f64::from(i) * 0.61).cos()).collect();
        let y: Vec<f64> = (0..33).map(|i| (f64::from(i) * 0.37).sin()).collect();
        let mut wide = [0.0f64; 32];
        for at in 0..32 {
            wide[at] = x[at] * y[at];
        }
        let lane = |l: usize| {
            let half = |k: usize| wide[8 * k + l] + wide[8 * k + l + 4];
            ((half(0) + half(1)) + half(2)) + half(3)
        };
        let folded = (lane(0) + lane(2)) + (lane(1) + lane(3));
        assert_eq!(blas_dot(&x, &y), y[32].mul_add(x[32], folded));
    }
}
