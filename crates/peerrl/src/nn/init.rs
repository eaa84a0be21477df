//! Weight initialisers beyond [`super::Mlp::new`]'s PyTorch default, as `torch.nn.init` draws
//! them, for algorithms whose reference code initialises its layers so (CQL's CORL networks).
//!
//! Each fills one weight matrix `[fan_in, fan_out]` (row-major, the layout of a layer's weight
//! in [`super::Mlp::params`]) from `rng`; biases are the caller's.

use rand::Rng as _;
use rand_distr::StandardNormal;

use crate::rng::Rng;

/// `U(−b, b)` with `b = gain·√(6 / (fan_in + fan_out))` (`torch.nn.init.xavier_uniform_`).
pub fn xavier_uniform(weight: &mut [f32], fan_in: usize, fan_out: usize, gain: f64, rng: &mut Rng) {
    let bound = (gain * (6.0 / (fan_in + fan_out) as f64).sqrt()) as f32;
    weight
        .iter_mut()
        .for_each(|w| *w = rng.random_range(-bound..=bound));
}

/// A random `[fan_in, fan_out]` (row-major) matrix whose vectors along its smaller dimension
/// are orthonormal, times `gain`: the Gram–Schmidt orthonormalisation of Gaussian vectors,
/// which is the Q of a QR decomposition with positive diagonal, as
/// `torch.nn.init.orthogonal_` draws it (Haar-distributed).
pub fn orthogonal(weight: &mut [f32], fan_in: usize, fan_out: usize, gain: f64, rng: &mut Rng) {
    let (count, len) = (fan_in.min(fan_out), fan_in.max(fan_out));
    let mut basis = vec![0.0f64; count * len];
    for v in 0..count {
        let (done, rest) = basis.split_at_mut(v * len);
        let vector = &mut rest[..len];
        loop {
            vector
                .iter_mut()
                .for_each(|x| *x = rng.sample::<f64, _>(StandardNormal));
            for u in done.chunks_exact(len) {
                let dot: f64 = vector.iter().zip(u).map(|(x, y)| x * y).sum();
                vector.iter_mut().zip(u).for_each(|(x, y)| *x -= dot * y);
            }
            let norm = vector.iter().map(|x| x * x).sum::<f64>().sqrt();
            if norm > 1e-6 {
                vector.iter_mut().for_each(|x| *x /= norm);
                break;
            }
        }
    }
    for i in 0..fan_in {
        for j in 0..fan_out {
            let value = if fan_out <= fan_in {
                basis[j * len + i]
            } else {
                basis[i * len + j]
            };
            weight[i * fan_out + j] = (gain * value) as f32;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::seeded;

    /// Inner products of the vectors along the smaller dimension of `weight`.
    fn gram(weight: &[f32], fan_in: usize, fan_out: usize) -> Vec<Vec<f64>> {
        let (count, len) = (fan_in.min(fan_out), fan_in.max(fan_out));
        let at = |v: usize, e: usize| {
            let (i, j) = if fan_out <= fan_in { (e, v) } else { (v, e) };
            f64::from(weight[i * fan_out + j])
        };
        (0..count)
            .map(|u| {
                (0..count)
                    .map(|v| (0..len).map(|e| at(u, e) * at(v, e)).sum())
                    .collect()
            })
            .collect()
    }

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal_times_the_gain() {
        for (fan_in, fan_out) in [(7, 3), (3, 7), (5, 5)] {
            let mut weight = vec![0.0; fan_in * fan_out];
            orthogonal(&mut weight, fan_in, fan_out, 2.0, &mut seeded(1));
            for (u, row) in gram(&weight, fan_in, fan_out).iter().enumerate() {
                for (v, &dot) in row.iter().enumerate() {
                    let expected = if u == v { 4.0 } else { 0.0 };
                    assert!(
                        (dot - expected).abs() < 1e-5,
                        "{fan_in}x{fan_out}: <{u}, {v}> = {dot}"
                    );
                }
            }
        }
    }

    #[test]
    fn xavier_uniform_stays_inside_its_bound_and_spreads_over_it() {
        let (fan_in, fan_out) = (40, 10);
        let mut weight = vec![0.0; fan_in * fan_out];
        xavier_uniform(&mut weight, fan_in, fan_out, 0.5, &mut seeded(2));
        let bound = (0.5 * (6.0f64 / 50.0).sqrt()) as f32;
        assert!(weight.iter().all(|w| w.abs() <= bound));
        let largest = weight.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        assert!(
            largest > 0.9 * bound,
            "largest |w| {largest} of bound {bound}"
        );
    }

    #[test]
    fn initialisers_are_reproducible_from_the_seed() {
        let draw = |seed: u64| {
            let mut rng = seeded(seed);
            let mut weight = vec![0.0; 12];
            orthogonal(&mut weight, 4, 3, 1.0, &mut rng);
            let mut more = vec![0.0; 12];
            xavier_uniform(&mut more, 4, 3, 1.0, &mut rng);
            weight.extend(more);
            weight
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
    }
}
