//! The kernel MMD of BEAR's support constraint and its gradient, as the authors' reference code
//! computes it (`mmd_loss_laplacian`, `mmd_loss_gaussian` in their `algos.py`).

use serde::{Deserialize, Serialize};

/// The kernel of the MMD estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum MmdKernel {
    /// `k(x, y) = exp(−‖x − y‖₁ / (2σ))`.
    #[default]
    Laplacian,
    /// `k(x, y) = exp(−‖x − y‖² / (2σ))` (σ, not σ², as the reference code writes it).
    Gaussian,
}

/// Added under the square root of the MMD, as the reference code does, so its gradient stays
/// finite when the two sample sets coincide.
pub const MMD_EPS: f64 = 1e-6;

/// `sqrt(MMD² + 1e-6)` between `behaviour` (`[n_x, dim]`) and `policy` (`[n_y, dim]`) sample
/// rows under `kernel` with bandwidth `sigma`, the biased (V-statistic) estimate
/// `mean k(x, x') + mean k(y, y') − 2·mean k(x, y)` of the reference code; writes its
/// gradient w.r.t. every `policy` value into `d_policy` (`[n_y, dim]`). The Laplacian's `|·|`
/// has slope 0 at 0, as torch's.
///
/// # Panics
/// Panics if `dim == 0`, a sample set is empty or `d_policy` does not match `policy`.
pub fn mmd_and_gradient(
    kernel: MmdKernel,
    sigma: f32,
    behaviour: &[f32],
    policy: &[f32],
    dim: usize,
    d_policy: &mut [f32],
) -> f32 {
    assert!(dim > 0 && !behaviour.is_empty() && !policy.is_empty());
    assert_eq!(d_policy.len(), policy.len(), "d_policy must match policy");
    let scale = 1.0 / (2.0 * f64::from(sigma));
    let distance = |p: &[f32], q: &[f32]| -> f64 {
        p.iter()
            .zip(q)
            .map(|(&a, &b)| {
                let d = f64::from(a - b);
                match kernel {
                    MmdKernel::Laplacian => d.abs(),
                    MmdKernel::Gaussian => d * d,
                }
            })
            .sum()
    };
    let slope = |d: f64| -> f64 {
        match kernel {
            MmdKernel::Laplacian if d > 0.0 => 1.0,
            MmdKernel::Laplacian if d < 0.0 => -1.0,
            MmdKernel::Laplacian => 0.0,
            MmdKernel::Gaussian => 2.0 * d,
        }
    };
    let k = |p: &[f32], q: &[f32]| (-scale * distance(p, q)).exp();
    let mean_kernel = |a: &[f32], b: &[f32]| -> f64 {
        let mut total = 0.0;
        for p in a.chunks_exact(dim) {
            for q in b.chunks_exact(dim) {
                total += k(p, q);
            }
        }
        total / ((a.len() / dim) * (b.len() / dim)) as f64
    };
    let k_xx = mean_kernel(behaviour, behaviour);
    let k_yy = mean_kernel(policy, policy);
    let k_xy = mean_kernel(behaviour, policy);
    let mmd = (k_xx + k_yy - 2.0 * k_xy + MMD_EPS).sqrt();

    let (n_x, n_y) = ((behaviour.len() / dim) as f64, (policy.len() / dim) as f64);
    let outer = 1.0 / (2.0 * mmd);
    // d k(p, q)/dp = −scale·k(p, q)·slope(p − q); k_yy counts each pair twice.
    for (j, y_j) in policy.chunks_exact(dim).enumerate() {
        let d_row = &mut d_policy[j * dim..(j + 1) * dim];
        d_row.fill(0.0);
        for y_k in policy.chunks_exact(dim) {
            let weight = -2.0 / (n_y * n_y) * scale * k(y_j, y_k) * outer;
            for (g, (&a, &b)) in d_row.iter_mut().zip(y_j.iter().zip(y_k)) {
                *g += (weight * slope(f64::from(a - b))) as f32;
            }
        }
        for x in behaviour.chunks_exact(dim) {
            let weight = 2.0 / (n_x * n_y) * scale * k(x, y_j) * outer;
            for (g, (&a, &b)) in d_row.iter_mut().zip(y_j.iter().zip(x)) {
                *g += (weight * slope(f64::from(a - b))) as f32;
            }
        }
    }
    mmd as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::common::fill_normal;

    fn normals(len: usize, seed: u64) -> Vec<f32> {
        let mut buffer = Vec::new();
        fill_normal(&mut buffer, len, None, &mut crate::rng::seeded(seed));
        buffer
    }

    #[test]
    fn mmd_matches_a_hand_computation_for_both_kernels() {
        // Behaviour samples {0, 1}, one policy sample 0.25, σ = 1, one dimension.
        let (x, y) = ([0.0f32, 1.0], [0.25f32]);
        let e = |v: f64| v.exp();
        let cases = [
            (
                MmdKernel::Laplacian,
                (2.0 + 2.0 * e(-0.5)) / 4.0,
                (e(-0.125) + e(-0.375)) / 2.0,
                // d k_xy/dy = ½·Σ_j −½·k(x_j, y)·sign(y − x_j)
                0.5 * (-0.5 * e(-0.125) + 0.5 * e(-0.375)),
            ),
            (
                MmdKernel::Gaussian,
                (2.0 + 2.0 * e(-0.5)) / 4.0,
                (e(-0.25f64.powi(2) / 2.0) + e(-0.75f64.powi(2) / 2.0)) / 2.0,
                // d k_xy/dy = ½·Σ_j −½·k(x_j, y)·2(y − x_j)
                0.5 * (-e(-0.25f64.powi(2) / 2.0) * 0.25 + e(-0.75f64.powi(2) / 2.0) * 0.75),
            ),
        ];
        for (kernel, k_xx, k_xy, d_k_xy) in cases {
            let mut grad = [0.0f32];
            let mmd = mmd_and_gradient(kernel, 1.0, &x, &y, 1, &mut grad);
            let expected = (k_xx + 1.0 - 2.0 * k_xy + MMD_EPS).sqrt();
            assert!(
                (f64::from(mmd) - expected).abs() < 1e-6,
                "{kernel:?}: {mmd} vs {expected}"
            );
            let expected_grad = -2.0 * d_k_xy / (2.0 * expected);
            assert!(
                (f64::from(grad[0]) - expected_grad).abs() < 1e-6,
                "{kernel:?}: gradient {} vs {expected_grad}",
                grad[0]
            );
        }
    }

    #[test]
    fn mmd_gradient_matches_finite_differences() {
        let (n, dim) = (5, 3);
        let behaviour = normals(n * dim, 1);
        let policy: Vec<f32> = normals(n * dim, 2).iter().map(|v| v + 0.7).collect();
        for (kernel, sigma) in [(MmdKernel::Laplacian, 2.0), (MmdKernel::Gaussian, 1.5)] {
            let mut grad = vec![0.0; n * dim];
            mmd_and_gradient(kernel, sigma, &behaviour, &policy, dim, &mut grad);
            let mut scratch = vec![0.0; n * dim];
            let eps = 1e-3f32;
            for i in 0..n * dim {
                let mut at = |delta: f32| {
                    let mut p = policy.clone();
                    p[i] += delta;
                    f64::from(mmd_and_gradient(
                        kernel,
                        sigma,
                        &behaviour,
                        &p,
                        dim,
                        &mut scratch,
                    ))
                };
                let numeric = (at(eps) - at(-eps)) / (2.0 * f64::from(eps));
                let analytic = f64::from(grad[i]);
                assert!(
                    (numeric - analytic).abs() <= 1e-4 + 1e-2 * analytic.abs(),
                    "{kernel:?} value {i}: numeric {numeric}, analytic {analytic}"
                );
            }
        }
    }
}
