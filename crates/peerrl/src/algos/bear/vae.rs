//! BEAR's behaviour model: the conditional VAE of BCQ (Fujimoto, Meger & Precup, 2019,
//! arXiv:1812.02900) as BEAR's reference code builds and trains it.
//!
//! The encoder maps `[s, a]` to the mean and log σ (clipped to `[vae_log_std_min,
//! vae_log_std_max]`, the reference's `[−4, 15]`) of a latent of size `2·act_dim`; the decoder
//! maps `[s, z]` to `tanh(raw)`. Loss: `F.mse_loss` of the reconstruction plus `kl_weight·KL`
//! (0.5), the KL term `−½·mean(1 + log σ² − μ² − σ²)` averaged over batch *and* latent
//! dimensions. The backward pass is written out by hand: the clip passes gradient only inside
//! its closed interval, as `torch.clamp`. Its samples for the MMD are the decoder's *pre-tanh*
//! outputs of given latents (see [`super`]).

use super::BearConfig;
use crate::algos::common::{CheckpointReader, adam_counter, layer_sizes};
use crate::algos::{AlgoError, NamedTensor};
use crate::nn::{Adam, Mlp, MlpWorkspace, OutputActivation, concat_columns};
use crate::rng::Rng;

/// The encoder and decoder, their Adams and the buffers of their passes; checkpointed as
/// `vae_encoder`, `vae_decoder` and their `_adam_{m,v,t}`.
pub(super) struct BehaviourVae {
    obs_dim: usize,
    act_dim: usize,
    latent_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
    kl_weight: f32,
    pub(super) encoder: Mlp,
    pub(super) decoder: Mlp,
    encoder_optimizer: Adam,
    decoder_optimizer: Adam,
    encoder_ws: MlpWorkspace,
    decoder_ws: MlpWorkspace,
    /// `[s, a]` rows of the batch.
    state_actions: Vec<f32>,
    /// The encoder's output `[μ | raw log σ]`, `[B, 2·latent]`.
    encoder_output: Vec<f32>,
    /// Decoder input `[s, z]`, `[rows, obs + latent]`.
    decoder_input: Vec<f32>,
    /// dL/d(decoder raw output), `[B, act]`.
    d_decoder_output: Vec<f32>,
    /// dL/d(decoder input), `[B, obs + latent]`.
    d_decoder_input: Vec<f32>,
    /// dL/d(encoder output), `[B, 2·latent]`.
    d_encoder_output: Vec<f32>,
    encoder_grads: Vec<f32>,
    decoder_grads: Vec<f32>,
}

impl BehaviourVae {
    /// The encoder, then the decoder, with fresh weights from `rng` (PyTorch's default layers).
    pub(super) fn new(
        config: &BearConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        let latent_dim = 2 * act_dim;
        let encoder = Mlp::new(
            &layer_sizes(obs_dim + act_dim, &config.vae_hidden, 2 * latent_dim),
            OutputActivation::Identity,
            rng,
        )?;
        let decoder = Mlp::new(
            &layer_sizes(obs_dim + latent_dim, &config.vae_hidden, act_dim),
            OutputActivation::Identity,
            rng,
        )?;
        Ok(Self {
            obs_dim,
            act_dim,
            latent_dim,
            log_std_min: config.vae_log_std_min,
            log_std_max: config.vae_log_std_max,
            kl_weight: config.kl_weight,
            encoder_optimizer: Adam::with_lr(encoder.num_params(), config.vae_lr),
            decoder_optimizer: Adam::with_lr(decoder.num_params(), config.vae_lr),
            encoder_ws: encoder.workspace(1),
            decoder_ws: decoder.workspace(1),
            encoder,
            decoder,
            state_actions: Vec::new(),
            encoder_output: Vec::new(),
            decoder_input: Vec::new(),
            d_decoder_output: Vec::new(),
            d_decoder_input: Vec::new(),
            d_encoder_output: Vec::new(),
            encoder_grads: Vec::new(),
            decoder_grads: Vec::new(),
        })
    }

    /// The size of the latent, `2·act_dim`.
    pub(super) fn latent_dim(&self) -> usize {
        self.latent_dim
    }

    /// The loss on `rows` pairs `(observations, actions)` with the standard-normal latent draws
    /// `latent_noise` (`[rows, latent]`), as `(reconstruction, KL)`; leaves dL/dparams of
    /// encoder and decoder in `encoder_grads` and `decoder_grads`.
    pub(super) fn loss_and_gradients(
        &mut self,
        observations: &[f32],
        actions: &[f32],
        rows: usize,
        latent_noise: &[f32],
    ) -> (f64, f64) {
        let (b, obs, act, latent) = (rows, self.obs_dim, self.act_dim, self.latent_dim);
        self.state_actions.resize(b * (obs + act), 0.0);
        concat_columns(observations, obs, actions, act, b, &mut self.state_actions);
        let encoded = self
            .encoder
            .forward(&self.state_actions, b, &mut self.encoder_ws);
        self.encoder_output.clear();
        self.encoder_output.extend_from_slice(encoded);

        let (min, max) = (self.log_std_min, self.log_std_max);
        self.decoder_input.resize(b * (obs + latent), 0.0);
        let mut kl_sum = 0.0f64;
        for row in 0..b {
            let out = &self.encoder_output[row * 2 * latent..(row + 1) * 2 * latent];
            let input = &mut self.decoder_input[row * (obs + latent)..(row + 1) * (obs + latent)];
            input[..obs].copy_from_slice(&observations[row * obs..(row + 1) * obs]);
            for l in 0..latent {
                let (mean, log_std) = (out[l], out[latent + l].clamp(min, max));
                let std = log_std.exp();
                input[obs + l] = mean + std * latent_noise[row * latent + l];
                kl_sum += f64::from(1.0 + 2.0 * log_std - mean * mean - std * std);
            }
        }
        let kl = -0.5 * kl_sum / (b * latent) as f64;

        let raw = self
            .decoder
            .forward(&self.decoder_input, b, &mut self.decoder_ws);
        let n = (b * act) as f32;
        self.d_decoder_output.resize(b * act, 0.0);
        let mut recon_sum = 0.0f64;
        for ((d, &raw), &target) in self.d_decoder_output.iter_mut().zip(raw).zip(actions) {
            let reconstructed = raw.tanh();
            let error = reconstructed - target;
            recon_sum += f64::from(error * error);
            *d = 2.0 * error / n * (1.0 - reconstructed * reconstructed);
        }
        self.decoder_grads.resize(self.decoder.num_params(), 0.0);
        self.d_decoder_input.resize(b * (obs + latent), 0.0);
        self.decoder.backward(
            &mut self.decoder_ws,
            &self.d_decoder_output,
            &mut self.decoder_grads,
            Some(&mut self.d_decoder_input),
        );

        let weight = self.kl_weight / (b * latent) as f32;
        self.d_encoder_output.resize(b * 2 * latent, 0.0);
        for row in 0..b {
            for l in 0..latent {
                let out = row * 2 * latent;
                let (mean, raw_log_std) = (
                    self.encoder_output[out + l],
                    self.encoder_output[out + latent + l],
                );
                let std = raw_log_std.clamp(min, max).exp();
                let d_z = self.d_decoder_input[row * (obs + latent) + obs + l];
                self.d_encoder_output[out + l] = d_z + weight * mean;
                self.d_encoder_output[out + latent + l] = if (min..=max).contains(&raw_log_std) {
                    d_z * std * latent_noise[row * latent + l] + weight * (std * std - 1.0)
                } else {
                    0.0
                };
            }
        }
        self.encoder_grads.resize(self.encoder.num_params(), 0.0);
        self.encoder.backward(
            &mut self.encoder_ws,
            &self.d_encoder_output,
            &mut self.encoder_grads,
            None,
        );
        (recon_sum / f64::from(n), kl)
    }

    /// One Adam step of the encoder, then of the decoder, along the last gradients.
    pub(super) fn step(&mut self) {
        self.encoder_optimizer
            .step(self.encoder.params_mut(), &self.encoder_grads);
        self.decoder_optimizer
            .step(self.decoder.params_mut(), &self.decoder_grads);
    }

    /// The decoder's pre-tanh outputs of `[s, z]` for `rows` states `observations` and latents
    /// `latents` (`[rows, latent]`), `[rows, act]`.
    pub(super) fn decode_raw(
        &mut self,
        observations: &[f32],
        latents: &[f32],
        rows: usize,
    ) -> &[f32] {
        let (obs, latent) = (self.obs_dim, self.latent_dim);
        self.decoder_input.resize(rows * (obs + latent), 0.0);
        concat_columns(
            observations,
            obs,
            latents,
            latent,
            rows,
            &mut self.decoder_input,
        );
        self.decoder
            .forward(&self.decoder_input, rows, &mut self.decoder_ws)
    }

    /// Appends the encoder's and the decoder's parameters and Adam moments to `tensors`.
    pub(super) fn push_tensors(&self, tensors: &mut Vec<NamedTensor>) {
        let (encoder, decoder) = (&self.encoder_optimizer, &self.decoder_optimizer);
        tensors.extend([
            NamedTensor::new("vae_encoder", self.encoder.params()),
            NamedTensor::new("vae_encoder_adam_m", encoder.first_moment()),
            NamedTensor::new("vae_encoder_adam_v", encoder.second_moment()),
            NamedTensor::new("vae_decoder", self.decoder.params()),
            NamedTensor::new("vae_decoder_adam_m", decoder.first_moment()),
            NamedTensor::new("vae_decoder_adam_v", decoder.second_moment()),
        ]);
    }

    /// Appends the two Adams' step counts to `counters`.
    pub(super) fn push_counters(&self, counters: &mut Vec<(String, u64)>) {
        counters.extend([
            adam_counter("vae_encoder", &self.encoder_optimizer),
            adam_counter("vae_decoder", &self.decoder_optimizer),
        ]);
    }

    /// Restores what [`Self::push_tensors`] and [`Self::push_counters`] saved.
    pub(super) fn load(&mut self, checkpoint: &CheckpointReader<'_>) -> Result<(), AlgoError> {
        self.encoder
            .set_params(&checkpoint.tensor("vae_encoder")?)?;
        checkpoint.restore_adam("vae_encoder", &mut self.encoder_optimizer)?;
        self.decoder
            .set_params(&checkpoint.tensor("vae_decoder")?)?;
        checkpoint.restore_adam("vae_decoder", &mut self.decoder_optimizer)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::common::fill_normal;
    use crate::algos::fixtures::{assert_matches_finite_differences, random_rows};

    #[test]
    fn vae_loss_matches_a_hand_computation() {
        // One state and action, latent 2, one hidden unit per network. The encoder's weights
        // are zero so its output is its last bias [μ1, μ2, raw log σ1, raw log σ2]; the second
        // raw log σ lies below the clip at −4.
        let config = BearConfig {
            vae_hidden: vec![1],
            ..BearConfig::default()
        };
        let mut vae = BehaviourVae::new(&config, 1, 1, &mut crate::rng::seeded(0)).expect("builds");
        let (mu, raw_log_std) = ([0.3f32, -0.2], [-0.5f32, -5.0]);
        let mut encoder = vec![0.0; 11];
        encoder[7..9].copy_from_slice(&mu);
        encoder[9..11].copy_from_slice(&raw_log_std);
        vae.encoder.set_params(&encoder).expect("encoder");
        // Decoder: h = relu(w_s·s + w_1·z1 + w_2·z2 + c), raw = v·h + e.
        let (w_s, w_1, w_2, c, v, e) = (0.4f32, 0.9, -0.6, 0.1, 1.5, -0.2);
        vae.decoder
            .set_params(&[w_s, w_1, w_2, c, v, e])
            .expect("decoder");
        let noise = [0.8f32, -1.1];
        let (recon, kl) = vae.loss_and_gradients(&[0.5], &[0.7], 1, &noise);

        let log_std = [-0.5f32, -4.0];
        let z: Vec<f32> = (0..2)
            .map(|l| mu[l] + log_std[l].exp() * noise[l])
            .collect();
        let h = (w_s * 0.5 + w_1 * z[0] + w_2 * z[1] + c).max(0.0);
        let reconstructed = (v * h + e).tanh();
        let expected_recon = f64::from((reconstructed - 0.7).powi(2));
        let expected_kl = -0.5
            * (0..2)
                .map(|l| {
                    f64::from(1.0 + 2.0 * log_std[l] - mu[l] * mu[l] - (2.0 * log_std[l]).exp())
                })
                .sum::<f64>()
            / 2.0;
        assert!(h > 0.0, "the hidden unit is active");
        assert!(
            (recon - expected_recon).abs() < 1e-6,
            "{recon} vs {expected_recon}"
        );
        assert!((kl - expected_kl).abs() < 1e-6, "{kl} vs {expected_kl}");
        // The clipped log σ passes no gradient back to its raw output.
        assert_eq!(vae.encoder_grads[10], 0.0);
        assert!(vae.encoder_grads[9] != 0.0);
        assert_eq!(config.kl_weight, 0.5, "the reference weight of the KL term");
    }

    #[test]
    fn vae_gradient_matches_finite_differences() {
        let (obs_dim, act_dim, rows) = (3, 2, 6);
        let config = BearConfig {
            vae_hidden: vec![16, 16],
            ..BearConfig::default()
        };
        let mut vae =
            BehaviourVae::new(&config, obs_dim, act_dim, &mut crate::rng::seeded(1)).expect("vae");
        let (observations, actions) = random_rows(rows, obs_dim, act_dim, 0.9, 2);
        let mut noise = Vec::new();
        fill_normal(
            &mut noise,
            rows * vae.latent_dim(),
            None,
            &mut crate::rng::seeded(3),
        );
        let weight = f64::from(config.kl_weight);
        vae.loss_and_gradients(&observations, &actions, rows, &noise);
        let (encoder_grads, decoder_grads) = (vae.encoder_grads.clone(), vae.decoder_grads.clone());
        let encoder = vae.encoder.params().to_vec();
        let decoder = vae.decoder.params().to_vec();
        assert_matches_finite_differences(
            &encoder,
            &encoder_grads,
            3,
            |p| {
                vae.encoder.set_params(p).expect("set");
                let (recon, kl) = vae.loss_and_gradients(&observations, &actions, rows, &noise);
                recon + weight * kl
            },
            "encoder",
        );
        vae.encoder.set_params(&encoder).expect("restore");
        assert_matches_finite_differences(
            &decoder,
            &decoder_grads,
            3,
            |p| {
                vae.decoder.set_params(p).expect("set");
                let (recon, kl) = vae.loss_and_gradients(&observations, &actions, rows, &noise);
                recon + weight * kl
            },
            "decoder",
        );
    }

    #[test]
    fn decoding_concatenates_each_state_with_its_latent() {
        let config = BearConfig {
            vae_hidden: vec![4],
            ..BearConfig::default()
        };
        let (obs_dim, act_dim) = (2, 1);
        let mut vae =
            BehaviourVae::new(&config, obs_dim, act_dim, &mut crate::rng::seeded(5)).expect("vae");
        let states = [0.1f32, -0.4, 0.7, 0.2];
        let latents = [0.3f32, -0.3, 0.5, 0.0];
        let both = vae.decode_raw(&states, &latents, 2).to_vec();
        let mut ws = vae.decoder.workspace(1);
        for row in 0..2 {
            let input = [
                states[2 * row],
                states[2 * row + 1],
                latents[2 * row],
                latents[2 * row + 1],
            ];
            let alone = vae.decoder.forward(&input, 1, &mut ws)[0];
            assert!(
                (alone - both[row]).abs() < 1e-6,
                "row {row}: {alone} vs {}",
                both[row]
            );
        }
    }
}
