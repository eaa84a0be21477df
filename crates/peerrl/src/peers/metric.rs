//! The space in which the peer search measures how near two states are (the paper's Table 8
//! compares four): the raw states; each dimension min–max normalised to [0, 1]; the principal
//! components of the standardised states that explain a given share of their variance; or a
//! learned embedding, the code of a two-layer MLP autoencoder trained on the standardised states
//! before the index is built. The peer index is built on the transformed rows; the candidate
//! actions stay the dataset's.

use std::borrow::Cow;

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use super::PeerError;
use crate::nn::{Adam, Mlp, OutputActivation};

/// Which state space the peer search measures distances in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum PeerMetric {
    /// The states as they are (the paper's method).
    #[default]
    Raw,
    /// Each dimension min–max normalised to [0, 1] over the dataset.
    Norm,
    /// The standardised states projected on the principal components that explain
    /// `pca_variance` of their variance.
    Pca,
    /// The `embed_dim`-dimensional code of an autoencoder trained on the standardised states.
    Embed,
}

impl std::str::FromStr for PeerMetric {
    type Err = PeerError;

    fn from_str(s: &str) -> Result<Self, PeerError> {
        match s {
            "raw" => Ok(PeerMetric::Raw),
            "norm" => Ok(PeerMetric::Norm),
            "pca" => Ok(PeerMetric::Pca),
            "embed" => Ok(PeerMetric::Embed),
            other => Err(PeerError::UnknownMetric(other.to_string())),
        }
    }
}

/// The metric and the settings of its transforms.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricConfig {
    /// The metric.
    pub metric: PeerMetric,
    /// Share of the variance the kept principal components explain (`pca`; the 0.99).
    pub pca_variance: f64,
    /// Width of the code (`embed`; 64).
    pub embed_dim: usize,
    /// Width of the hidden layer of the encoder and of the decoder (`embed`).
    pub embed_hidden: usize,
    /// Adam steps the autoencoder trains for (`embed`).
    pub embed_steps: usize,
    /// Its mini-batch size.
    pub embed_batch: usize,
    /// Its learning rate.
    pub embed_lr: f32,
    /// Seed of its initialisation and batches.
    pub seed: u64,
}

impl Default for MetricConfig {
    fn default() -> Self {
        Self {
            metric: PeerMetric::Raw,
            pca_variance: 0.99,
            embed_dim: 64,
            embed_hidden: 256,
            embed_steps: 5_000,
            embed_batch: 256,
            embed_lr: 1e-3,
            seed: 0,
        }
    }
}

/// The rows the peer search measures, `[rows, key_dim]`, and `key_dim`: the observations
/// themselves for `raw` (not copied), their transform otherwise.
pub fn peer_keys<'a>(
    observations: &'a [f32],
    obs_dim: usize,
    config: &MetricConfig,
) -> Result<(Cow<'a, [f32]>, usize), PeerError> {
    if obs_dim == 0 || observations.is_empty() || !observations.len().is_multiple_of(obs_dim) {
        return Err(PeerError::ObservationLength {
            len: observations.len(),
            obs_dim,
        });
    }
    match config.metric {
        PeerMetric::Raw => Ok((Cow::Borrowed(observations), obs_dim)),
        PeerMetric::Norm => Ok((Cow::Owned(min_max(observations, obs_dim)), obs_dim)),
        PeerMetric::Pca => {
            if !(config.pca_variance > 0.0 && config.pca_variance <= 1.0) {
                return Err(PeerError::BadMetricSetting(format!(
                    "pic.pca_variance is {}; it must be in (0, 1]",
                    config.pca_variance
                )));
            }
            let (keys, dim) = principal_components(observations, obs_dim, config.pca_variance);
            Ok((Cow::Owned(keys), dim))
        }
        PeerMetric::Embed => {
            if config.embed_dim == 0 || config.embed_hidden == 0 || config.embed_batch == 0 {
                return Err(PeerError::BadMetricSetting(
                    "pic.embed_dim, the embedding's hidden width and batch must be at least 1"
                        .to_string(),
                ));
            }
            let keys = embed(observations, obs_dim, config);
            Ok((Cow::Owned(keys), config.embed_dim))
        }
    }
}

/// Each column mapped to [0, 1] by its minimum and maximum; a constant column becomes 0.
fn min_max(observations: &[f32], obs_dim: usize) -> Vec<f32> {
    let mut low = vec![f32::INFINITY; obs_dim];
    let mut high = vec![f32::NEG_INFINITY; obs_dim];
    for row in observations.chunks_exact(obs_dim) {
        for (j, &v) in row.iter().enumerate() {
            low[j] = low[j].min(v);
            high[j] = high[j].max(v);
        }
    }
    let mut out = observations.to_vec();
    for row in out.chunks_exact_mut(obs_dim) {
        for (j, v) in row.iter_mut().enumerate() {
            let range = high[j] - low[j];
            *v = if range > 0.0 {
                (*v - low[j]) / range
            } else {
                0.0
            };
        }
    }
    out
}

/// Each column standardised by its mean and population std (a constant column becomes 0).
fn standardize(observations: &[f32], obs_dim: usize) -> Vec<f32> {
    let rows = observations.len() / obs_dim;
    let mut mean = vec![0.0f64; obs_dim];
    for row in observations.chunks_exact(obs_dim) {
        for (m, &v) in mean.iter_mut().zip(row) {
            *m += f64::from(v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows as f64);
    let mut var = vec![0.0f64; obs_dim];
    for row in observations.chunks_exact(obs_dim) {
        for ((s, &v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (f64::from(v) - m).powi(2);
        }
    }
    let std: Vec<f64> = var.iter().map(|s| (s / rows as f64).sqrt()).collect();
    observations
        .chunks_exact(obs_dim)
        .flat_map(|row| {
            row.iter()
                .zip(&mean)
                .zip(&std)
                .map(|((&v, m), s)| {
                    if *s > 0.0 {
                        ((f64::from(v) - m) / s) as f32
                    } else {
                        0.0
                    }
                })
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Eigenvalues and eigenvectors of the symmetric `n × n` matrix `a` (row-major) by cyclic Jacobi
/// rotations: (values, vectors as rows), sorted by descending value.
pub fn symmetric_eigen(a: &[f64], n: usize) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut m = a.to_vec();
    let mut v: Vec<f64> = (0..n * n)
        .map(|i| f64::from(u8::from(i / n == i % n)))
        .collect();
    for _sweep in 0..100 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| m[i * n + j].powi(2))
            .sum();
        let scale: f64 = (0..n)
            .map(|i| m[i * n + i].powi(2))
            .sum::<f64>()
            .max(1e-300);
        if off <= 1e-30 * scale {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (m[q * n + q] - m[p * n + p]) / (2.0 * apq);
                let sign = if theta >= 0.0 { 1.0 } else { -1.0 };
                let t = sign / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (mkp, mkq) = (m[k * n + p], m[k * n + q]);
                    m[k * n + p] = c * mkp - s * mkq;
                    m[k * n + q] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[p * n + k], m[q * n + k]);
                    m[p * n + k] = c * mpk - s * mqk;
                    m[q * n + k] = s * mpk + c * mqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| m[j * n + j].total_cmp(&m[i * n + i]));
    let values = order.iter().map(|&i| m[i * n + i]).collect();
    let vectors = order
        .iter()
        .map(|&i| (0..n).map(|k| v[k * n + i]).collect())
        .collect();
    (values, vectors)
}

/// The standardised states projected on the fewest principal components whose eigenvalues hold
/// `share` of the total variance (at least one; all of them for a share of 1).
fn principal_components(observations: &[f32], obs_dim: usize, share: f64) -> (Vec<f32>, usize) {
    let z = standardize(observations, obs_dim);
    let rows = z.len() / obs_dim;
    let mut cov = vec![0.0f64; obs_dim * obs_dim];
    for row in z.chunks_exact(obs_dim) {
        for i in 0..obs_dim {
            let ri = f64::from(row[i]);
            for j in i..obs_dim {
                cov[i * obs_dim + j] += ri * f64::from(row[j]);
            }
        }
    }
    for i in 0..obs_dim {
        for j in i..obs_dim {
            let c = cov[i * obs_dim + j] / rows as f64;
            cov[i * obs_dim + j] = c;
            cov[j * obs_dim + i] = c;
        }
    }
    let (values, vectors) = symmetric_eigen(&cov, obs_dim);
    let total: f64 = values.iter().map(|v| v.max(0.0)).sum();
    let mut kept = 0;
    let mut explained = 0.0;
    while kept < obs_dim && (kept == 0 || share >= 1.0 || explained < share * total) {
        explained += values[kept].max(0.0);
        kept += 1;
    }
    let mut keys = Vec::with_capacity(rows * kept);
    for row in z.chunks_exact(obs_dim) {
        for vector in &vectors[..kept] {
            let dot: f64 = row
                .iter()
                .zip(vector)
                .map(|(&x, &w)| f64::from(x) * w)
                .sum();
            keys.push(dot as f32);
        }
    }
    (keys, kept)
}

/// The autoencoder's code of every standardised state (see [`train_autoencoder`]).
fn embed(observations: &[f32], obs_dim: usize, config: &MetricConfig) -> Vec<f32> {
    let z = standardize(observations, obs_dim);
    let (encoder, _) = train_autoencoder(&z, obs_dim, config);
    let rows = z.len() / obs_dim;
    let chunk = 4096.min(rows);
    let mut ws = encoder.workspace(chunk);
    let mut keys = Vec::with_capacity(rows * config.embed_dim);
    for block in z.chunks(chunk * obs_dim) {
        keys.extend_from_slice(encoder.forward(block, block.len() / obs_dim, &mut ws));
    }
    keys
}

/// Encoder `[d, hidden, code]` and decoder `[code, hidden, d]` (ReLU hidden layers, linear
/// outputs), trained together on the mean squared reconstruction error of rows `z` with Adam.
fn train_autoencoder(z: &[f32], obs_dim: usize, config: &MetricConfig) -> (Mlp, Mlp) {
    let rows = z.len() / obs_dim;
    let (code, hidden) = (config.embed_dim, config.embed_hidden);
    let mut rng = crate::rng::seeded(config.seed);
    let new = |sizes: &[usize], rng: &mut crate::rng::Rng| {
        Mlp::new(sizes, OutputActivation::Identity, rng).expect("sizes are nonzero")
    };
    let mut encoder = new(&[obs_dim, hidden, code], &mut rng);
    let mut decoder = new(&[code, hidden, obs_dim], &mut rng);
    let adam = |n: usize| Adam::with_lr(n, config.embed_lr);
    let (mut encoder_adam, mut decoder_adam) =
        (adam(encoder.num_params()), adam(decoder.num_params()));
    let batch = config.embed_batch.min(rows);
    let (mut encoder_ws, mut decoder_ws) = (encoder.workspace(batch), decoder.workspace(batch));
    let mut encoder_grads = vec![0.0; encoder.num_params()];
    let mut decoder_grads = vec![0.0; decoder.num_params()];
    let mut inputs = vec![0.0; batch * obs_dim];
    let mut d_output = vec![0.0; batch * obs_dim];
    let mut d_code = vec![0.0; batch * code];
    for _ in 0..config.embed_steps {
        for row in inputs.chunks_exact_mut(obs_dim) {
            let i = rng.random_range(0..rows);
            row.copy_from_slice(&z[i * obs_dim..(i + 1) * obs_dim]);
        }
        let codes = encoder.forward(&inputs, batch, &mut encoder_ws).to_vec();
        let reconstruction = decoder.forward(&codes, batch, &mut decoder_ws);
        let scale = 2.0 / (batch * obs_dim) as f32;
        for ((d, &y), &x) in d_output.iter_mut().zip(reconstruction).zip(&inputs) {
            *d = scale * (y - x);
        }
        decoder.backward(
            &mut decoder_ws,
            &d_output,
            &mut decoder_grads,
            Some(&mut d_code),
        );
        encoder.backward(&mut encoder_ws, &d_code, &mut encoder_grads, None);
        decoder_adam.step(decoder.params_mut(), &decoder_grads);
        encoder_adam.step(encoder.params_mut(), &encoder_grads);
    }
    (encoder, decoder)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(metric: PeerMetric) -> MetricConfig {
        MetricConfig {
            metric,
            ..MetricConfig::default()
        }
    }

    #[test]
    fn raw_is_the_states_themselves_and_norm_maps_each_column_to_the_unit_interval() {
        let states = [
            0.0, 10.0, 5.0, 2.0, 1.0, 30.0, 5.0, 4.0, 0.5, 20.0, 5.0, 3.0,
        ];
        let (raw, dim) = peer_keys(&states, 4, &config(PeerMetric::Raw)).unwrap();
        assert!(matches!(raw, Cow::Borrowed(_)) && dim == 4);
        let (norm, _) = peer_keys(&states, 4, &config(PeerMetric::Norm)).unwrap();
        assert_eq!(
            &norm[..],
            &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.5, 0.5, 0.0, 0.5]
        );
        assert!(peer_keys(&states, 5, &config(PeerMetric::Norm)).is_err());
    }

    #[test]
    fn jacobi_finds_the_eigen_decomposition_of_a_symmetric_matrix() {
        let a = [4.0, 1.0, 0.0, 1.0, 3.0, 1.0, 0.0, 1.0, 2.0];
        let (values, vectors) = symmetric_eigen(&a, 3);
        assert!(values.windows(2).all(|w| w[0] >= w[1]));
        assert!(
            (values.iter().sum::<f64>() - 9.0).abs() < 1e-10,
            "the trace is kept"
        );
        for (value, vector) in values.iter().zip(&vectors) {
            for i in 0..3 {
                let av: f64 = (0..3).map(|j| a[i * 3 + j] * vector[j]).sum();
                assert!((av - value * vector[i]).abs() < 1e-10, "A v = λ v");
            }
            let norm: f64 = vector.iter().map(|x| x * x).sum();
            assert!((norm - 1.0).abs() < 1e-10);
        }
        assert!((values[0] - (3.0 + 3f64.sqrt())).abs() < 1e-10);
    }

    #[test]
    fn pca_keeps_the_components_that_carry_the_variance() {
        // Points on a plane through 5-D space (two free coordinates), plus a tiny wobble.
        let mut rng = crate::rng::seeded(1);
        let mut states = Vec::new();
        for _ in 0..500 {
            let (u, v): (f32, f32) = (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
            let wobble: f32 = rng.random_range(-1e-4..1e-4);
            states.extend([u, v, u + v, u - v, 2.0 * u + wobble]);
        }
        let (keys, dim) = peer_keys(&states, 5, &config(PeerMetric::Pca)).unwrap();
        assert_eq!(dim, 2);
        assert_eq!(keys.len(), 500 * 2);
        let all = MetricConfig {
            pca_variance: 1.0,
            ..config(PeerMetric::Pca)
        };
        let (full, full_dim) = peer_keys(&states, 5, &all).unwrap();
        assert_eq!(full_dim, 5);
        // All components: distances equal those between the standardised states.
        let z = standardize(&states, 5);
        let d = |v: &[f32], w: usize, i: usize, j: usize| -> f64 {
            (0..w)
                .map(|k| f64::from(v[i * w + k] - v[j * w + k]).powi(2))
                .sum::<f64>()
        };
        for (i, j) in [(0, 1), (3, 400), (17, 250)] {
            assert!(
                (d(&full, 5, i, j) - d(&z, 5, i, j)).abs() < 1e-3,
                "{i}, {j}"
            );
        }
        let bad = MetricConfig {
            pca_variance: 1.5,
            ..config(PeerMetric::Pca)
        };
        assert!(
            peer_keys(&states, 5, &bad)
                .unwrap_err()
                .to_string()
                .contains("pca_variance")
        );
    }

    #[test]
    fn the_embedding_is_its_width_deterministic_and_learns_to_reconstruct() {
        let mut rng = crate::rng::seeded(2);
        let states: Vec<f32> = (0..300 * 6).map(|_| rng.random_range(-2.0..2.0)).collect();
        let small = MetricConfig {
            embed_dim: 8,
            embed_hidden: 32,
            embed_steps: 300,
            embed_batch: 64,
            ..config(PeerMetric::Embed)
        };
        let (keys, dim) = peer_keys(&states, 6, &small).unwrap();
        assert_eq!((dim, keys.len()), (8, 300 * 8));
        assert_eq!(peer_keys(&states, 6, &small).unwrap().0, keys);
        let other = MetricConfig {
            seed: 5,
            ..small.clone()
        };
        assert_ne!(peer_keys(&states, 6, &other).unwrap().0, keys);

        let z = standardize(&states, 6);
        let error = |steps: usize| {
            let trained = MetricConfig {
                embed_steps: steps,
                ..small.clone()
            };
            let (encoder, decoder) = train_autoencoder(&z, 6, &trained);
            let (mut we, mut wd) = (encoder.workspace(300), decoder.workspace(300));
            let codes = encoder.forward(&z, 300, &mut we).to_vec();
            let back = decoder.forward(&codes, 300, &mut wd);
            back.iter()
                .zip(&z)
                .map(|(y, x)| f64::from(y - x).powi(2))
                .sum::<f64>()
                / z.len() as f64
        };
        let (before, after) = (error(0), error(300));
        assert!(
            after < 0.5 * before,
            "reconstruction error {before} -> {after}"
        );
    }

    #[test]
    fn a_rescaled_dimension_changes_the_peers_raw_finds_but_not_those_norm_finds() {
        use crate::peers::{PeerConfig, PeerIndex};
        let mut rng = crate::rng::seeded(3);
        let states: Vec<f32> = (0..400).map(|_| rng.random_range(0.0..1.0)).collect();
        let stretched: Vec<f32> = states
            .chunks_exact(2)
            .flat_map(|s| [s[0] * 1000.0, s[1]])
            .collect();
        let actions: Vec<f32> = (0..200).map(|i| (i as f32 / 200.0) * 2.0 - 1.0).collect();
        let peers = PeerConfig {
            k: 3,
            ..PeerConfig::default()
        };
        let index = |keys: &[f32]| PeerIndex::build(keys, 2, &actions, 1, &peers, &|_| {}).unwrap();
        let candidates = |index: &PeerIndex| -> Vec<Vec<u32>> {
            (0..200).map(|r| index.candidates(r).to_vec()).collect()
        };
        let (raw, raw_stretched) = (index(&states), index(&stretched));
        assert_ne!(
            candidates(&raw),
            candidates(&raw_stretched),
            "raw distances feel the scale"
        );
        let norm = |s: &[f32]| {
            peer_keys(s, 2, &config(PeerMetric::Norm))
                .unwrap()
                .0
                .into_owned()
        };
        let (norm_plain, norm_stretched) = (index(&norm(&states)), index(&norm(&stretched)));
        assert_eq!(candidates(&norm_plain), candidates(&norm_stretched));
    }
}
