//! Sums in NumPy's order, so that costs summed here round exactly as `np.sum` rounds them.
//!
//! `np.sum` of a contiguous float array is a pairwise sum: below 8 elements a plain running sum
//! from zero; up to 128 elements eight interleaved running sums combined as a tree, then the
//! remainder added in turn; above that, the two halves (split at a multiple of 8) summed
//! recursively. The accumulator has the array's own type, so an f32 array sums in f32.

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
}
