//! Strided f32 matrix views and the one safe entry point to `gemm`.
//!
//! Everything else in `nn` hands this module plain slices plus shapes; only here do slices become
//! raw pointers with row and column strides. A view checks once, when it is made, that every
//! element it can address lies inside its slice, which is what makes the `unsafe` call to
//! `gemm::gemm` sound. Views may have any strides (a transpose is a stride swap, a column block is
//! an offset plus the parent's row stride, one member of a stacked ensemble is an offset), so a
//! batched call over equally strided members is a loop of [`matmul`] calls on offset views.
//!
//! Large products are split over rayon's threads by `gemm` itself, which hands each thread whole
//! tiles of the output and keeps every element's sum over `k` in the same order and the same
//! `k` blocks as on one thread, so a product is bit for bit the same at any thread count (a
//! test compares the bits over many shapes and strides).
//!
//! While [`count_multiply_adds`] is on, every product adds its `m·n·k` to a process-wide tally
//! ([`multiply_adds_counted`]), which is how a profile reports the FLOP rate of a phase; while it
//! is off a product pays one relaxed load for it.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static COUNTING: AtomicBool = AtomicBool::new(false);
static MULTIPLY_ADDS: AtomicU64 = AtomicU64::new(0);

/// Starts or stops adding every matrix product's multiply-adds to the process-wide tally.
/// Products on every thread count, so the tally means one thing only while one computation runs.
pub fn count_multiply_adds(on: bool) {
    COUNTING.store(on, Ordering::Relaxed);
}

/// The multiply-adds of all matrix products while counting was on, since the process started.
pub fn multiply_adds_counted() -> u64 {
    MULTIPLY_ADDS.load(Ordering::Relaxed)
}

/// A read-only `rows × cols` matrix inside a slice: element `(i, j)` is
/// `data[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MatRef<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

/// A writable row-major `rows × cols` matrix inside a slice: element `(i, j)` is
/// `data[i * row_stride + j]`, with `row_stride >= cols` so no two elements share memory.
#[derive(Debug)]
pub(crate) struct MatMut<'a> {
    data: &'a mut [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
}

/// The largest index a `rows × cols` view with these strides touches, or `None` if it is empty.
///
/// # Panics
/// Panics if the index overflows `usize` or a stride cannot be passed to `gemm` as `isize`.
/// Panics unless a `rows × cols` view with these strides addresses only elements below `len`.
fn assert_view_fits(len: usize, rows: usize, cols: usize, row_stride: usize, col_stride: usize) {
    if let Some(last) = last_index(rows, cols, row_stride, col_stride) {
        assert!(
            last < len,
            "matrix view {rows}x{cols} with strides ({row_stride}, {col_stride}) needs {} \
             elements, slice has {len}",
            last + 1
        );
    }
}

fn last_index(rows: usize, cols: usize, row_stride: usize, col_stride: usize) -> Option<usize> {
    assert!(
        isize::try_from(row_stride).is_ok() && isize::try_from(col_stride).is_ok(),
        "matrix strides ({row_stride}, {col_stride}) exceed isize::MAX"
    );
    if rows == 0 || cols == 0 {
        return None;
    }
    let index = (rows - 1).checked_mul(row_stride).and_then(|r| {
        (cols - 1)
            .checked_mul(col_stride)
            .and_then(|c| r.checked_add(c))
    });
    assert!(index.is_some(), "matrix view {rows}x{cols} overflows usize");
    index
}

impl<'a> MatRef<'a> {
    /// A view with explicit strides.
    ///
    /// # Panics
    /// Panics if the view addresses an element outside `data`.
    pub(crate) fn strided(
        data: &'a [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
        col_stride: usize,
    ) -> Self {
        assert_view_fits(data.len(), rows, cols, row_stride, col_stride);
        Self {
            data,
            rows,
            cols,
            row_stride,
            col_stride,
        }
    }

    /// A dense row-major `rows × cols` view of the start of `data`.
    ///
    /// # Panics
    /// Panics if `data` holds fewer than `rows * cols` elements.
    pub(crate) fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols, 1)
    }

    /// The transpose, sharing the same memory.
    pub(crate) fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }
}

impl<'a> MatMut<'a> {
    /// A row-major view whose rows start `row_stride` elements apart (a column block of a wider
    /// matrix when `row_stride > cols`).
    ///
    /// # Panics
    /// Panics if `row_stride < cols` or the view addresses an element outside `data`.
    pub(crate) fn strided(
        data: &'a mut [f32],
        rows: usize,
        cols: usize,
        row_stride: usize,
    ) -> Self {
        assert!(
            row_stride >= cols || rows <= 1,
            "writable matrix row stride {row_stride} is below its {cols} columns"
        );
        assert_view_fits(data.len(), rows, cols, row_stride, 1);
        Self {
            data,
            rows,
            cols,
            row_stride,
        }
    }

    /// A dense row-major `rows × cols` view of the start of `data`.
    ///
    /// # Panics
    /// Panics if `data` holds fewer than `rows * cols` elements.
    pub(crate) fn row_major(data: &'a mut [f32], rows: usize, cols: usize) -> Self {
        Self::strided(data, rows, cols, cols)
    }
}

/// Below this many multiply-adds a product stays on the calling thread: handing half of it to
/// another thread costs more than the half takes (a 256-row batch through a 23-wide input layer,
/// 1.5M multiply-adds, is about the smallest product that gains).
pub(crate) const PARALLEL_MIN_MULTIPLY_ADDS: usize = 1 << 20;

/// `dst = beta_dst * dst + alpha * a · b`, on all of rayon's threads when the product is large
/// enough to gain from it, with the same bits either way.
///
/// With `beta_dst == 0` the old contents of `dst` are never read, so they may be anything
/// (NaN included).
///
/// # Panics
/// Panics if the shapes do not agree: `a` is `m × k`, `b` is `k × n`, `dst` is `m × n`.
pub(crate) fn matmul(dst: MatMut<'_>, beta_dst: f32, alpha: f32, a: MatRef<'_>, b: MatRef<'_>) {
    let multiply_adds = dst.rows.saturating_mul(dst.cols).saturating_mul(a.cols);
    if COUNTING.load(Ordering::Relaxed) {
        MULTIPLY_ADDS.fetch_add(multiply_adds as u64, Ordering::Relaxed);
    }
    let parallelism =
        if multiply_adds >= PARALLEL_MIN_MULTIPLY_ADDS && rayon::current_num_threads() > 1 {
            gemm::Parallelism::Rayon(0)
        } else {
            gemm::Parallelism::None
        };
    matmul_with(dst, beta_dst, alpha, a, b, parallelism);
}

/// [`matmul`] with the thread split chosen by the caller.
fn matmul_with(
    dst: MatMut<'_>,
    beta_dst: f32,
    alpha: f32,
    a: MatRef<'_>,
    b: MatRef<'_>,
    parallelism: gemm::Parallelism,
) {
    assert!(
        a.rows == dst.rows && b.cols == dst.cols && a.cols == b.rows,
        "matmul shapes disagree: dst {}x{}, a {}x{}, b {}x{}",
        dst.rows,
        dst.cols,
        a.rows,
        a.cols,
        b.rows,
        b.cols
    );
    let (m, n, k) = (dst.rows, dst.cols, a.cols);
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: each view checked at construction that every element it addresses is inside its
    // slice and that its strides fit in isize; `dst` is borrowed mutably, so it aliases neither
    // input, and its row stride is at least its width, so gemm never writes one element twice.
    // gemm reads `dst` only when `read_dst` is true.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.data.as_mut_ptr(),
            1,
            dst.row_stride as isize,
            beta_dst != 0.0,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            beta_dst,
            alpha,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `dst[i] = Σ_j a[i, j] · w[j]` for every row `i` of the row-major `a` (`[dst.len(), w.len()]`).
///
/// Each row is summed in one fixed order (sixteen interleaved partial sums, then a fixed
/// pairwise reduction), so a row's value does not depend on how many rows share the call. `gemm`'s
/// matrix-vector path blocks by the number of rows, which moves the last bit; a layer with one
/// output uses this instead, so that scoring a subset of rows reproduces their values in the
/// whole batch exactly.
///
/// # Panics
/// Panics if `a` does not hold `dst.len()` rows of `w.len()` values.
pub(crate) fn row_dots(dst: &mut [f32], a: &[f32], w: &[f32]) {
    assert_eq!(
        a.len(),
        dst.len() * w.len(),
        "row_dots: {} values do not make {} rows of {}",
        a.len(),
        dst.len(),
        w.len()
    );
    if w.is_empty() {
        dst.fill(0.0);
        return;
    }
    for (y, row) in dst.iter_mut().zip(a.chunks_exact(w.len())) {
        *y = lane_dot(row, w);
    }
}

fn lane_dot(x: &[f32], w: &[f32]) -> f32 {
    const LANES: usize = 16;
    let mut lanes = [0.0f32; LANES];
    let (x_blocks, w_blocks) = (x.chunks_exact(LANES), w.chunks_exact(LANES));
    let tail: f32 = x_blocks
        .remainder()
        .iter()
        .zip(w_blocks.remainder())
        .map(|(a, b)| a * b)
        .sum();
    for (xs, ws) in x_blocks.zip(w_blocks) {
        let (xs, ws): (&[f32; LANES], &[f32; LANES]) = (
            xs.try_into().expect("a whole block"),
            ws.try_into().expect("a whole block"),
        );
        for l in 0..LANES {
            lanes[l] += xs[l] * ws[l];
        }
    }
    // A fixed pairwise reduction: halves added lane by lane until one value is left.
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for l in 0..width {
            lanes[l] += lanes[l + width];
        }
    }
    lanes[0] + tail
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut out = vec![0.0; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn matmul_matches_naive_product_with_transposes_and_accumulate() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|x| (x as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|x| (x as f32 * 0.91).cos()).collect();
        let expected = naive(&a, &b, m, k, n);

        let mut dst = vec![f32::NAN; m * n];
        matmul(
            MatMut::row_major(&mut dst, m, n),
            0.0,
            1.0,
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
        );
        for (x, y) in dst.iter().zip(&expected) {
            assert!((x - y).abs() < 1e-5);
        }

        // aᵀ stored as k × m, bᵀ stored as n × k; accumulate onto dst: 2·dst + 0.5·a·b.
        let mut a_t = vec![0.0; k * m];
        let mut b_t = vec![0.0; n * k];
        for i in 0..m {
            for p in 0..k {
                a_t[p * m + i] = a[i * k + p];
            }
        }
        for p in 0..k {
            for j in 0..n {
                b_t[j * k + p] = b[p * n + j];
            }
        }
        matmul(
            MatMut::row_major(&mut dst, m, n),
            2.0,
            0.5,
            MatRef::row_major(&a_t, k, m).t(),
            MatRef::row_major(&b_t, n, k).t(),
        );
        for (x, y) in dst.iter().zip(&expected) {
            assert!((x - 2.5 * y).abs() < 1e-5);
        }
    }

    #[test]
    fn matmul_writes_a_column_block_only() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [1.0, 0.0, 0.0, 1.0];
        let mut dst = vec![9.0; 2 * 3];
        matmul(
            MatMut::strided(&mut dst[1..], 2, 2, 3),
            0.0,
            1.0,
            MatRef::row_major(&a, 2, 2),
            MatRef::row_major(&b, 2, 2),
        );
        assert_eq!(dst, [9.0, 1.0, 2.0, 9.0, 3.0, 4.0]);
    }

    /// Products on one thread and split over two give the same bits, for square, thin, odd and
    /// large shapes, with the transposed and column-block views the backward passes use, and
    /// with accumulation onto the destination.
    #[test]
    fn a_product_split_over_two_threads_has_the_bits_of_one_thread() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        // Odd sizes, gemm's register-tile edges (its tiles are multiples of 8 and 16 rows wide),
        // the networks' 17 + 6 = 23 inputs and 256 widths, and depths beyond gemm's k block.
        let sizes = [1, 2, 3, 5, 7, 17, 23, 31, 64, 65, 127, 256, 257, 300, 600];
        let (mut checked, mut split) = (0, 0);
        let shapes: Vec<(usize, usize, usize)> = sizes
            .iter()
            .flat_map(|&m| sizes.iter().flat_map(move |&n| sizes.map(|k| (m, n, k))))
            .collect();
        for (case, &(m, n, k)) in shapes.iter().enumerate() {
            // Every small shape; of those above gemm's own threading threshold (48·48·256
            // multiply-adds), where it does split, every fifth.
            let large = m * n * k >= 48 * 48 * 256;
            if large && case % 5 != 0 {
                continue;
            }
            let a: Vec<f32> = (0..m * k)
                .map(|x| ((x * 7919 % 1013) as f32).sin())
                .collect();
            let b: Vec<f32> = (0..k * n)
                .map(|x| ((x * 104_729 % 997) as f32).cos())
                .collect();
            let start: Vec<f32> = (0..m * (n + 3)).map(|x| (x as f32 * 0.01).tan()).collect();
            let layouts = [
                // a · b, both row-major.
                (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n)),
                // aᵀ · bᵀ read from the same memory (a weight gradient's Xᵀ·Δ, a Δ·Wᵀ).
                (
                    MatRef::row_major(&a, k, m).t(),
                    MatRef::row_major(&b, n, k).t(),
                ),
                (MatRef::row_major(&a, m, k), MatRef::row_major(&b, n, k).t()),
            ];
            for (a_view, b_view) in layouts {
                for (beta_dst, alpha) in [(0.0, 1.0), (1.0, 0.5)] {
                    let run = |parallelism| {
                        let mut dst = start.clone();
                        // A column block of a wider destination, as an ensemble's rows are.
                        matmul_with(
                            MatMut::strided(&mut dst[1..], m, n, n + 3),
                            beta_dst,
                            alpha,
                            a_view,
                            b_view,
                            parallelism,
                        );
                        dst
                    };
                    let one = run(gemm::Parallelism::None);
                    let two = pool.install(|| run(gemm::Parallelism::Rayon(2)));
                    let (one, two): (Vec<u32>, Vec<u32>) = (
                        one.iter().map(|x| x.to_bits()).collect(),
                        two.iter().map(|x| x.to_bits()).collect(),
                    );
                    assert_eq!(one, two, "{m}x{k} · {k}x{n}, beta {beta_dst}");
                    checked += 1;
                    split += usize::from(large);
                }
            }
        }
        assert!(
            checked > 1000 && split > 500,
            "only {checked} products compared, {split} of them split"
        );
    }

    #[test]
    fn row_dots_give_each_row_the_same_bits_whatever_the_row_count() {
        let (rows, cols) = (300, 37);
        let a: Vec<f32> = (0..rows * cols).map(|x| (x as f32 * 0.37).sin()).collect();
        let w: Vec<f32> = (0..cols).map(|x| (x as f32 * 0.91).cos()).collect();
        let mut all = vec![0.0; rows];
        row_dots(&mut all, &a, &w);
        for (i, y) in all.iter().enumerate() {
            let naive: f32 = (0..cols).map(|j| a[i * cols + j] * w[j]).sum();
            assert!((y - naive).abs() < 1e-4, "row {i}: {y} vs {naive}");
        }
        for (start, count) in [(0, 1), (5, 2), (17, 3), (100, 64), (299, 1)] {
            let mut some = vec![0.0; count];
            row_dots(&mut some, &a[start * cols..(start + count) * cols], &w);
            for (k, y) in some.iter().enumerate() {
                assert_eq!(y.to_bits(), all[start + k].to_bits(), "row {}", start + k);
            }
        }
    }

    #[test]
    #[should_panic(expected = "needs 7 elements")]
    fn view_rejects_a_slice_that_is_too_short() {
        let data = [0.0; 6];
        let _ = MatRef::strided(&data, 2, 2, 5, 1);
    }
}
