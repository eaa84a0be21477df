//! Helpers on row-major batches: joining `[s, a]` rows, taking column blocks, repeating rows.

/// Writes the rows `[left_i, right_i]` into `out` (`[rows, left_cols + right_cols]`), e.g. a
/// critic's input `[s, a]` from a state batch and an action batch.
///
/// # Panics
/// Panics if a slice length does not match `rows` and its column count.
pub fn concat_columns(
    left: &[f32],
    left_cols: usize,
    right: &[f32],
    right_cols: usize,
    rows: usize,
    out: &mut [f32],
) {
    let cols = left_cols + right_cols;
    assert!(
        left.len() == rows * left_cols
            && right.len() == rows * right_cols
            && out.len() == rows * cols,
        "concat_columns: left {} values, right {} values, out {} values do not fit {rows} rows \
         of {left_cols} + {right_cols} columns",
        left.len(),
        right.len(),
        out.len()
    );
    if cols == 0 {
        return;
    }
    for (i, row) in out.chunks_exact_mut(cols).enumerate() {
        let (out_left, out_right) = row.split_at_mut(left_cols);
        out_left.copy_from_slice(&left[i * left_cols..(i + 1) * left_cols]);
        out_right.copy_from_slice(&right[i * right_cols..(i + 1) * right_cols]);
    }
}

/// Copies columns `from_col..total_cols` of `src` (`[rows, total_cols]`) into `out`
/// (`[rows, total_cols - from_col]`), e.g. dQ/da out of dQ/d[s, a].
///
/// # Panics
/// Panics if `from_col > total_cols` or a slice length does not match `rows`.
pub fn right_columns(
    src: &[f32],
    total_cols: usize,
    from_col: usize,
    rows: usize,
    out: &mut [f32],
) {
    assert!(
        from_col <= total_cols,
        "right_columns: from_col {from_col} is past total_cols {total_cols}"
    );
    let cols = total_cols - from_col;
    assert!(
        src.len() == rows * total_cols && out.len() == rows * cols,
        "right_columns: src {} values, out {} values do not fit {rows} rows of {total_cols} \
         columns from column {from_col}",
        src.len(),
        out.len()
    );
    if cols == 0 {
        return;
    }
    for (src_row, out_row) in src.chunks_exact(total_cols).zip(out.chunks_exact_mut(cols)) {
        out_row.copy_from_slice(&src_row[from_col..]);
    }
}

/// Each row of `src` (`[rows, width]`) `times` times in a row, into `out`
/// (`[rows·times, width]`), e.g. a state beside each of its sampled actions.
pub fn repeat_rows(src: &[f32], width: usize, times: usize, out: &mut Vec<f32>) {
    out.clear();
    for row in src.chunks_exact(width) {
        for _ in 0..times {
            out.extend_from_slice(row);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_columns_inverts_concat_columns() {
        let states = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let actions = [-1.0, -2.0];
        let mut joined = [0.0; 8];
        concat_columns(&states, 3, &actions, 1, 2, &mut joined);
        assert_eq!(joined, [1.0, 2.0, 3.0, -1.0, 4.0, 5.0, 6.0, -2.0]);
        let mut taken = [0.0; 2];
        right_columns(&joined, 4, 3, 2, &mut taken);
        assert_eq!(taken, actions);
    }

    #[test]
    fn repeat_rows_puts_each_rows_copies_side_by_side() {
        let mut out = vec![9.0; 3];
        repeat_rows(&[1.0, 2.0, 3.0, 4.0], 2, 3, &mut out);
        assert_eq!(
            out,
            [1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 3.0, 4.0, 3.0, 4.0, 3.0, 4.0]
        );
    }

    #[test]
    #[should_panic(expected = "do not fit")]
    fn concat_columns_rejects_a_short_output() {
        concat_columns(&[1.0, 2.0], 1, &[3.0, 4.0], 1, 2, &mut [0.0; 3]);
    }
}
