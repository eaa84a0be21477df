//! Grouping of dataset rows whose vectors are exactly equal.
//!
//! Two rows belong to one group when their vectors have the same f32 bit patterns after `-0.0` is
//! mapped to `+0.0` (so the two zeros, which compare equal as numbers, also group together). Rows
//! are sorted lexicographically by those bit patterns with a parallel stable sort; equal runs are
//! groups. Groups are numbered by their first row, so group 0 holds row 0, and the rows of each
//! group are listed in ascending order: the numbering depends on the data alone.

use rayon::prelude::*;
use std::cmp::Ordering;

/// Rows partitioned into groups of exactly equal vectors, stored as flat arrays.
#[derive(Clone, Debug)]
pub(crate) struct Grouping {
    /// Group of each row.
    pub(crate) group_of_row: Vec<u32>,
    /// CSR offsets into `rows`: group `g` holds `rows[offsets[g]..offsets[g + 1]]`.
    pub(crate) offsets: Vec<usize>,
    /// Rows of every group, group after group, each group in ascending row order.
    pub(crate) rows: Vec<u32>,
}

impl Grouping {
    /// Number of groups.
    pub(crate) fn len(&self) -> usize {
        self.offsets.len() - 1
    }

    /// Rows of `group`, ascending.
    pub(crate) fn rows_of(&self, group: usize) -> &[u32] {
        &self.rows[self.offsets[group]..self.offsets[group + 1]]
    }

    /// First (smallest) row of `group`, whose vector stands for the whole group.
    pub(crate) fn representative(&self, group: usize) -> u32 {
        self.rows[self.offsets[group]]
    }
}

/// The bit pattern that decides equality of one value: `-0.0` and `+0.0` share one pattern.
fn canonical_bits(value: f32) -> u32 {
    if value == 0.0 { 0 } else { value.to_bits() }
}

fn compare_rows(values: &[f32], dim: usize, a: u32, b: u32) -> Ordering {
    let row = |r: u32| &values[r as usize * dim..(r as usize + 1) * dim];
    row(a)
        .iter()
        .map(|&v| canonical_bits(v))
        .cmp(row(b).iter().map(|&v| canonical_bits(v)))
}

/// Groups the `values.len() / dim` rows of `values` (row-major, `dim` values a row).
///
/// The caller guarantees `dim > 0`, `values.len()` a multiple of `dim`, and fewer than
/// `u32::MAX` rows.
pub(crate) fn group_equal_rows(values: &[f32], dim: usize) -> Grouping {
    let num_rows = values.len() / dim;
    let mut sorted: Vec<u32> = (0..num_rows as u32).collect();
    // Stable, so rows within an equal run stay ascending and each run starts with its first row.
    sorted.par_sort_by(|&a, &b| compare_rows(values, dim, a, b));

    let mut run_starts: Vec<usize> = (0..num_rows)
        .filter(|&i| {
            i == 0 || compare_rows(values, dim, sorted[i - 1], sorted[i]) != Ordering::Equal
        })
        .collect();
    run_starts.push(num_rows);

    // Runs come in value order; renumber them by first row.
    let mut runs: Vec<(u32, usize, usize)> = run_starts
        .windows(2)
        .map(|w| (sorted[w[0]], w[0], w[1]))
        .collect();
    runs.sort_unstable_by_key(|&(first_row, _, _)| first_row);

    let mut group_of_row = vec![0u32; num_rows];
    let mut offsets = Vec::with_capacity(runs.len() + 1);
    let mut rows = Vec::with_capacity(num_rows);
    offsets.push(0);
    for (group, &(_, start, end)) in runs.iter().enumerate() {
        for &row in &sorted[start..end] {
            group_of_row[row as usize] = group as u32;
            rows.push(row);
        }
        offsets.push(rows.len());
    }
    Grouping {
        group_of_row,
        offsets,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_rows_share_a_group_numbered_by_first_row() {
        let values = [3.0, 1.0, 0.0, 2.0, 3.0, 1.0, -0.0, 2.0, 5.0, 5.0];
        let grouping = group_equal_rows(&values, 2);
        assert_eq!(grouping.group_of_row, vec![0, 1, 0, 1, 2]);
        assert_eq!(grouping.len(), 3);
        assert_eq!(grouping.rows_of(0), &[0, 2]);
        assert_eq!(grouping.rows_of(1), &[1, 3]);
        assert_eq!(grouping.rows_of(2), &[4]);
        assert_eq!(grouping.representative(1), 1);
    }
}
