//! The Adam optimiser over a flat parameter slice, step for step as `torch.optim.Adam`.
//!
//! Same arithmetic as PyTorch's single-tensor CPU path: L2 weight decay added to the gradient,
//! `m ← m + (1 − β1)(g − m)`, `v ← β2·v + (1 − β2)·g²`, bias corrections computed in f64 from the
//! step count, and `θ ← θ − (lr / (1 − β1ᵗ)) · m / (sqrt(v) / sqrt(1 − β2ᵗ) + ε)`, so ε is added
//! after the second-moment correction exactly as torch does. Long parameter vectors are
//! updated in chunks over rayon's threads; each element's arithmetic is the same either way.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::NnError;
use super::chunks::{CHUNK_LEN, split_over_threads};

/// Adam's hyper-parameters; `Default` is torch's defaults with a learning rate of 3e-4.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdamConfig {
    /// Learning rate.
    pub lr: f32,
    /// Decay rate β1 of the first-moment estimate.
    pub beta1: f32,
    /// Decay rate β2 of the second-moment estimate.
    pub beta2: f32,
    /// ε added to the denominator for numerical stability.
    pub eps: f32,
    /// L2 penalty coefficient added to the gradient (torch's `weight_decay`, not AdamW's).
    pub weight_decay: f32,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

/// Adam state for one parameter vector.
#[derive(Clone, Debug)]
pub struct Adam {
    config: AdamConfig,
    first_moment: Vec<f32>,
    second_moment: Vec<f32>,
    step_count: u64,
}

impl Adam {
    /// Fresh state for `num_params` parameters with learning rate `lr` and the other settings
    /// at their defaults.
    pub fn with_lr(num_params: usize, lr: f32) -> Self {
        Self::new(
            num_params,
            AdamConfig {
                lr,
                ..AdamConfig::default()
            },
        )
    }

    /// Fresh state (zero moments, no steps taken) for `num_params` parameters.
    pub fn new(num_params: usize, config: AdamConfig) -> Self {
        Self {
            config,
            first_moment: vec![0.0; num_params],
            second_moment: vec![0.0; num_params],
            step_count: 0,
        }
    }

    /// One update of `params` with their gradient `grads`.
    ///
    /// # Panics
    /// Panics if `params` or `grads` differ in length from the state.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32]) {
        let n = self.first_moment.len();
        assert!(
            params.len() == n && grads.len() == n,
            "Adam holds {n} parameters, step got {} parameters and {} gradients",
            params.len(),
            grads.len()
        );
        self.step_count += 1;
        let AdamConfig {
            lr,
            beta1,
            beta2,
            eps,
            weight_decay,
        } = self.config;
        let t = self.step_count as f64;
        let bias_correction1 = 1.0 - f64::from(beta1).powf(t);
        let bias_correction2_sqrt = ((1.0 - f64::from(beta2).powf(t)).sqrt()) as f32;
        let neg_step_size = (-f64::from(lr) / bias_correction1) as f32;
        let (one_minus_beta1, one_minus_beta2) = (1.0 - beta1, 1.0 - beta2);
        let update = |params: &mut [f32], grads: &[f32], first: &mut [f32], second: &mut [f32]| {
            for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(first).zip(second) {
                let g = if weight_decay == 0.0 {
                    g
                } else {
                    g + weight_decay * *p
                };
                *m += one_minus_beta1 * (g - *m);
                *v = *v * beta2 + one_minus_beta2 * g * g;
                let denom = v.sqrt() / bias_correction2_sqrt + eps;
                *p += neg_step_size * *m / denom;
            }
        };
        if split_over_threads(n) {
            params
                .par_chunks_mut(CHUNK_LEN)
                .zip(grads.par_chunks(CHUNK_LEN))
                .zip(self.first_moment.par_chunks_mut(CHUNK_LEN))
                .zip(self.second_moment.par_chunks_mut(CHUNK_LEN))
                .for_each(|(((p, g), m), v)| update(p, g, m, v));
        } else {
            update(
                params,
                grads,
                &mut self.first_moment,
                &mut self.second_moment,
            );
        }
    }

    /// The hyper-parameters in use.
    pub fn config(&self) -> AdamConfig {
        self.config
    }

    /// Changes the learning rate for the following steps (schedules).
    pub fn set_lr(&mut self, lr: f32) {
        self.config.lr = lr;
    }

    /// The first-moment estimate `m`, one value per parameter.
    pub fn first_moment(&self) -> &[f32] {
        &self.first_moment
    }

    /// The second-moment estimate `v`, one value per parameter.
    pub fn second_moment(&self) -> &[f32] {
        &self.second_moment
    }

    /// Steps taken so far (`t` in the bias corrections).
    pub fn step_count(&self) -> u64 {
        self.step_count
    }

    /// Restores state saved from [`Adam::first_moment`], [`Adam::second_moment`] and
    /// [`Adam::step_count`].
    ///
    /// # Errors
    /// [`NnError::AdamStateLength`] if `m` or `v` does not hold one value per parameter; the
    /// state is left unchanged then.
    pub fn restore(&mut self, m: &[f32], v: &[f32], t: u64) -> Result<(), NnError> {
        let expected = self.first_moment.len();
        for (field, got) in [("first_moment", m.len()), ("second_moment", v.len())] {
            if got != expected {
                return Err(NnError::AdamStateLength {
                    field,
                    expected,
                    got,
                });
            }
        }
        self.first_moment.copy_from_slice(m);
        self.second_moment.copy_from_slice(v);
        self.step_count = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two steps of torch's Adam written out in f64 for one parameter.
    fn reference_two_steps(p0: f64, g: [f64; 2], c: AdamConfig) -> [f64; 2] {
        let (lr, b1, b2, eps, wd) = (
            f64::from(c.lr),
            f64::from(c.beta1),
            f64::from(c.beta2),
            f64::from(c.eps),
            f64::from(c.weight_decay),
        );
        let (mut p, mut m, mut v) = (p0, 0.0, 0.0);
        let mut out = [0.0; 2];
        for (t, g) in g.into_iter().enumerate() {
            let t = (t + 1) as f64;
            let g = g + wd * p;
            m = b1 * m + (1.0 - b1) * g;
            v = b2 * v + (1.0 - b2) * g * g;
            let m_hat = m / (1.0 - b1.powf(t));
            let v_hat_sqrt = v.sqrt() / (1.0 - b2.powf(t)).sqrt();
            p -= lr * m_hat / (v_hat_sqrt + eps);
            out[t as usize - 1] = p;
        }
        out
    }

    #[test]
    fn adam_matches_reference_step() {
        let config = AdamConfig {
            lr: 0.01,
            weight_decay: 0.1,
            ..AdamConfig::default()
        };
        let params0 = [0.5_f32, -1.0, 2.0];
        let grads = [[0.2_f32, -0.4], [1.5, 1.5], [-3.0, 0.001]];
        let mut params = params0;
        let mut adam = Adam::new(3, config);
        let mut after = [[0.0_f32; 3]; 2];
        for (step, after_step) in after.iter_mut().enumerate() {
            let g: Vec<f32> = grads.iter().map(|g| g[step]).collect();
            adam.step(&mut params, &g);
            *after_step = params;
        }
        for i in 0..3 {
            let expected = reference_two_steps(
                f64::from(params0[i]),
                [f64::from(grads[i][0]), f64::from(grads[i][1])],
                config,
            );
            for step in 0..2 {
                let got = f64::from(after[step][i]);
                assert!(
                    (got - expected[step]).abs() < 1e-6,
                    "param {i} step {step}: got {got}, expected {}",
                    expected[step]
                );
            }
        }
        assert_eq!(adam.step_count(), 2);
    }

    #[test]
    fn adam_first_step_moves_each_param_by_lr_against_gradient_sign() {
        // With zero initial moments, m_hat/sqrt(v_hat) = sign(g) on step one (for |g| >> eps).
        let mut adam = Adam::new(2, AdamConfig::default());
        let mut params = [1.0_f32, 1.0];
        adam.step(&mut params, &[4.0, -0.25]);
        assert!((params[0] - (1.0 - 3e-4)).abs() < 1e-7);
        assert!((params[1] - (1.0 + 3e-4)).abs() < 1e-7);
    }

    #[test]
    fn adam_restore_rejects_wrong_length_and_resumes_identically() {
        let mut adam = Adam::new(2, AdamConfig::default());
        let mut params = [0.3_f32, -0.7];
        adam.step(&mut params, &[0.1, 0.2]);
        let err = adam.restore(&[0.0; 3], &[0.0; 2], 1).unwrap_err();
        assert!(err.to_string().contains("first_moment"));

        let mut resumed = Adam::new(2, AdamConfig::default());
        resumed
            .restore(adam.first_moment(), adam.second_moment(), adam.step_count())
            .unwrap();
        let mut params_resumed = params;
        adam.step(&mut params, &[-0.3, 0.5]);
        resumed.step(&mut params_resumed, &[-0.3, 0.5]);
        assert_eq!(params, params_resumed);
    }
}
