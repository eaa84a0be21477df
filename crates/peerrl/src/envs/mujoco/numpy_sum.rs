//! Sums in NumPy's order, so that costs summed here round exactly as `np.sum` rounds them.
//!
//! `np.sum` of a contiguous float array is a pairwise sum: below 8 elements a plain running sum
//! from zero; up to 128 elements eight interleaved running sums combined as a tree, then the
//! remainder added in turn; above that, the two halves (split at a multiple of 8) summed
//! recursively. The accumulator has the array's own type, so an f32 array sums in f32.
//!
//! `np.dot` and `np.linalg.norm` of float64 vectors go to BLAS instead, and the OpenBLAS inside
//! NumPy's wheels picks its `ddot` kernel at run time from the CPU (or from `OPENBLAS_CORETYPE`),
//! so the order of that sum depends on the machine: [`DotKernel::running`] makes the same choice
//! and [`blas_dot`] follows the chosen kernel's order, fused multiply-adds included.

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

/// The `ddot` kernels of the OpenBLAS in NumPy's wheels whose summation order is reproduced.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DotKernel {
    /// AVX-512 machines (OpenBLAS's SkylakeX, Cooperlake and SapphireRapids cores).
    SkylakeX,
    /// AVX2 machines without AVX-512 (OpenBLAS's Haswell and Zen cores).
    Haswell,
    /// AVX machines without AVX2 (OpenBLAS's Sandybridge core, and the AMD cores it stands for).
    SandyBridge,
}

impl DotKernel {
    /// The kernel NumPy's OpenBLAS runs in this process: the core `OPENBLAS_CORETYPE` names when
    /// set, otherwise (as OpenBLAS does for a name it does not know) the one its dispatch picks
    /// from the CPU's features. The cores older than Sandybridge, which OpenBLAS picks on its
    /// own only on CPUs without AVX, are not reproduced: naming one gives this CPU's order.
    pub fn running() -> DotKernel {
        static RUNNING: std::sync::OnceLock<DotKernel> = std::sync::OnceLock::new();
        *RUNNING.get_or_init(|| {
            std::env::var("OPENBLAS_CORETYPE")
                .ok()
                .and_then(|name| DotKernel::for_core_name(&name))
                .unwrap_or_else(DotKernel::for_this_cpu)
        })
    }

    /// The kernel of the core OpenBLAS calls `name` (its spelling, any case), as the wheels'
    /// build maps every core onto the five it carries; `None` for the pre-AVX cores and for
    /// names OpenBLAS does not know.
    pub fn for_core_name(name: &str) -> Option<DotKernel> {
        let name = name.trim().to_ascii_lowercase();
        match name.as_str() {
            "skylakex" | "cooperlake" | "sapphirerapids" => Some(DotKernel::SkylakeX),
            "haswell" | "zen" => Some(DotKernel::Haswell),
            "sandybridge" | "bulldozer" | "piledriver" | "steamroller" | "excavator" => {
                Some(DotKernel::SandyBridge)
            }
            _ => None,
        }
    }

    /// The kernel OpenBLAS's dispatch picks from the CPU's features: AVX-512 (with the VL
    /// extension and the operating system's support for its registers), else AVX2, else AVX.
    pub fn for_this_cpu() -> DotKernel {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx512f")
                && std::arch::is_x86_feature_detected!("avx512vl")
            {
                return DotKernel::SkylakeX;
            }
            if !std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("avx")
            {
                return DotKernel::SandyBridge;
            }
        }
        DotKernel::Haswell
    }

    /// OpenBLAS's name for the core whose kernel this is (what `openblas_get_corename` says).
    pub fn core_name(self) -> &'static str {
        match self {
            DotKernel::SkylakeX => "SkylakeX",
            DotKernel::Haswell => "Haswell",
            DotKernel::SandyBridge => "Sandybridge",
        }
    }
}

/// `np.dot(x, y)` of two float64 vectors of one length, in the order of the kernel NumPy's
/// OpenBLAS runs on this machine ([`DotKernel::running`]).
pub(super) fn blas_dot(x: &[f64], y: &[f64]) -> f64 {
    dot_with(DotKernel::running(), x, y)
}

/// `np.linalg.norm(v)` of a float64 vector: the square root of [`blas_dot`]`(v, v)`.
pub(super) fn blas_norm(v: &[f64]) -> f64 {
    blas_dot(v, v).sqrt()
}

/// `ddot` of `x` and `y` in the order of `kernel`.
pub fn dot_with(kernel: DotKernel, x: &[f64], y: &[f64]) -> f64 {
    assert_eq!(x.len(), y.len(), "a dot product of vectors of two lengths");
    match kernel {
        DotKernel::SkylakeX => skylakex_dot(x, y),
        DotKernel::Haswell => avx_dot(x, y, f64::mul_add),
        DotKernel::SandyBridge => avx_dot(x, y, |a, b, acc| acc + a * b),
    }
}

/// SkylakeX: blocks of 32 products accumulated by fused multiply-add in four 8-lane
/// accumulators, folded to four 4-lane ones, then blocks of 16 into those, the lanes reduced
/// (accumulators in turn, then halves, then the pair), and the last `len % 16` products added
/// one by one by fused multiply-add.
fn skylakex_dot(x: &[f64], y: &[f64]) -> f64 {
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
        accumulate_16(&mut narrow, &x[i..i + 16], &y[i..i + 16], f64::mul_add);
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

/// Haswell and Sandybridge: blocks of 16 products into four 4-lane accumulators (by fused
/// multiply-add on Haswell, by a rounded product then a sum on Sandybridge), each accumulator's
/// upper pair of lanes added to its lower pair, the four pairs summed as a tree, the pair's two
/// lanes added, and the last `len % 16` products, each rounded, added one by one.
fn avx_dot(x: &[f64], y: &[f64], multiply_add: fn(f64, f64, f64) -> f64) -> f64 {
    let n = x.len();
    let in_blocks = n & !15;
    let mut dot = 0.0;
    if in_blocks > 0 {
        let mut acc = [[0.0f64; 4]; 4];
        for (xs, ys) in x[..in_blocks]
            .chunks_exact(16)
            .zip(y[..in_blocks].chunks_exact(16))
        {
            accumulate_16(&mut acc, xs, ys, multiply_add);
        }
        let pair = |k: usize| [acc[k][2] + acc[k][0], acc[k][3] + acc[k][1]];
        let (p0, p1, p2, p3) = (pair(0), pair(1), pair(2), pair(3));
        let low = [p1[0] + p0[0], p1[1] + p0[1]];
        let high = [p3[0] + p2[0], p3[1] + p2[1]];
        let both = [high[0] + low[0], high[1] + low[1]];
        dot = both[0] + both[1];
    }
    for at in in_blocks..n {
        dot += y[at] * x[at];
    }
    dot
}

/// Adds 16 products into four 4-lane accumulators, lane `l` of accumulator `k` taking element
/// `4k + l`.
fn accumulate_16(
    acc: &mut [[f64; 4]; 4],
    x: &[f64],
    y: &[f64],
    multiply_add: fn(f64, f64, f64) -> f64,
) {
    for (k, lanes) in acc.iter_mut().enumerate() {
        for (l, lane) in lanes.iter_mut().enumerate() {
            let at = 4 * k + l;
            *lane = multiply_add(x[at], y[at], *lane);
        }
    }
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
    fn skylakex_short_dots_are_a_chain_of_fused_multiply_adds() {
        let (x, y) = ([0.1, 0.2, 0.3], [0.7, -0.3, 1.1]);
        let chain = 0.3f64.mul_add(1.1, (-0.3f64).mul_add(0.2, 0.1 * 0.7));
        assert_eq!(dot_with(DotKernel::SkylakeX, &x, &y), chain);
    }

    #[test]
    fn haswell_short_dots_round_every_product() {
        let (x, y) = ([0.1; 3], [0.7; 3]);
        let rounded = ((0.0 + 0.7 * 0.1) + 0.7 * 0.1) + 0.7 * 0.1;
        for kernel in [DotKernel::Haswell, DotKernel::SandyBridge] {
            assert_eq!(dot_with(kernel, &x, &y), rounded, "{kernel:?}");
        }
        assert_ne!(rounded, dot_with(DotKernel::SkylakeX, &x, &y));
    }

    #[test]
    fn skylakex_long_dots_fold_their_lanes_before_the_tail() {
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
        assert_eq!(
            dot_with(DotKernel::SkylakeX, &x, &y),
            y[32].mul_add(x[32], folded)
        );
    }

    #[test]
    fn core_names_map_onto_the_kernels_of_numpys_build() {
        for (name, kernel) in [
            ("SkylakeX", Some(DotKernel::SkylakeX)),
            ("COOPERLAKE", Some(DotKernel::SkylakeX)),
            ("haswell", Some(DotKernel::Haswell)),
            ("Zen", Some(DotKernel::Haswell)),
            ("Sandybridge", Some(DotKernel::SandyBridge)),
            ("Excavator", Some(DotKernel::SandyBridge)),
            ("Nehalem", None),
            ("Haswellx", None),
        ] {
            assert_eq!(DotKernel::for_core_name(name), kernel, "{name}");
        }
    }

    /// One case of `testdata/blas_dot.txt`: two vectors and each kernel's `ddot` of them.
    struct Case {
        x: Vec<f64>,
        y: Vec<f64>,
        dots: Vec<f64>,
    }

    fn parse_floats(line: &str, tag: &str) -> Vec<f64> {
        let rest = line.strip_prefix(tag).expect(tag);
        rest.split_whitespace()
            .map(|hex| f64::from_bits(u64::from_str_radix(hex, 16).expect(hex)))
            .collect()
    }

    #[test]
    fn every_kernel_reproduces_the_sums_numpys_openblas_computed_with_it() {
        let text = include_str!("testdata/blas_dot.txt");
        let mut lines = text.lines().filter(|line| !line.starts_with('#'));
        let header = lines.next().unwrap().strip_prefix("kernels ").unwrap();
        let kernels: Vec<DotKernel> = header
            .split_whitespace()
            .map(|name| DotKernel::for_core_name(name).expect(name))
            .collect();
        assert!(kernels.contains(&DotKernel::Haswell), "no Haswell column");
        let mut cases = Vec::new();
        while let Some(case) = lines.next() {
            let n: usize = case.strip_prefix("case ").unwrap().parse().unwrap();
            let x = parse_floats(lines.next().unwrap(), "x ");
            let y = parse_floats(lines.next().unwrap(), "y ");
            let dots = parse_floats(lines.next().unwrap(), "dot ");
            assert_eq!((x.len(), y.len(), dots.len()), (n, n, kernels.len()));
            cases.push(Case { x, y, dots });
        }
        assert!(cases.iter().any(|case| case.x.len() > 128), "no long case");
        for case in &cases {
            for (&kernel, &expected) in kernels.iter().zip(&case.dots) {
                assert_eq!(
                    dot_with(kernel, &case.x, &case.y).to_bits(),
                    expected.to_bits(),
                    "{kernel:?}, length {}",
                    case.x.len()
                );
            }
        }
        let orders_differ = cases.iter().any(|case| {
            dot_with(DotKernel::Haswell, &case.x, &case.y)
                != dot_with(DotKernel::SandyBridge, &case.x, &case.y)
        });
        assert!(orders_differ, "the fixture cannot tell the kernels apart");
    }
}
