//! SAC's automatic entropy temperature: `α = exp(log α)` tuned so the policy's entropy tracks a
//! target.
//!
//! The loss is the one of SAC v2 (Haarnoja et al., 2018, arXiv:1812.05905) as the CORL SAC-N and
//! EDAC code writes it, `J(log α) = −log α · mean(log π + H̄)` with `log π` detached and
//! `H̄ = −act_dim`; its gradient w.r.t. `log α` is `−(mean(log π) + H̄)`, applied by Adam.

use super::NnError;
use super::adam::{Adam, AdamConfig};

/// The learnable entropy temperature and its optimiser.
#[derive(Clone, Debug)]
pub struct Temperature {
    log_alpha: f32,
    target_entropy: f32,
    adam: Adam,
}

impl Temperature {
    /// Starts at `log α = initial_log_alpha` (SAC-N / EDAC: 0, i.e. `α = 1`) with target
    /// entropy `−act_dim`.
    pub fn new(act_dim: usize, initial_log_alpha: f32, config: AdamConfig) -> Self {
        Self::with_target_entropy(-(act_dim as f32), initial_log_alpha, config)
    }

    /// As [`Temperature::new`] with an explicit target entropy `H̄`.
    pub fn with_target_entropy(
        target_entropy: f32,
        initial_log_alpha: f32,
        config: AdamConfig,
    ) -> Self {
        Self {
            log_alpha: initial_log_alpha,
            target_entropy,
            adam: Adam::new(1, config),
        }
    }

    /// `α = exp(log α)`, the weight of the entropy term.
    pub fn alpha(&self) -> f32 {
        self.log_alpha.exp()
    }

    /// `log α`, the learned parameter.
    pub fn log_alpha(&self) -> f32 {
        self.log_alpha
    }

    /// The target entropy `H̄`.
    pub fn target_entropy(&self) -> f32 {
        self.target_entropy
    }

    /// The loss `−log α · (mean_log_pi + H̄)` at the current `log α`, without updating.
    pub fn loss(&self, mean_log_pi: f32) -> f32 {
        -self.log_alpha * (mean_log_pi + self.target_entropy)
    }

    /// One Adam step on the loss given the batch mean of `log π` of fresh policy samples;
    /// returns the loss before the step.
    pub fn update(&mut self, mean_log_pi: f32) -> f32 {
        let loss = self.loss(mean_log_pi);
        let grad = -(mean_log_pi + self.target_entropy);
        let mut param = [self.log_alpha];
        self.adam.step(&mut param, &[grad]);
        self.log_alpha = param[0];
        loss
    }

    /// The optimiser, whose moments and step count are checkpoint state.
    pub fn adam(&self) -> &Adam {
        &self.adam
    }

    /// Restores `log α` and the optimiser state saved from [`Temperature::log_alpha`] and
    /// [`Temperature::adam`].
    ///
    /// # Errors
    /// [`NnError::AdamStateLength`] if a moment vector does not hold exactly one value; nothing
    /// changes then.
    pub fn restore(&mut self, log_alpha: f32, m: &[f32], v: &[f32], t: u64) -> Result<(), NnError> {
        self.adam.restore(m, v, t)?;
        self.log_alpha = log_alpha;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperature_rises_when_entropy_is_below_target() {
        // mean log π = 2 > −H̄ = 1 means entropy −2 below the target −1, so α must grow.
        let mut temperature = Temperature::new(1, 0.0, AdamConfig::default());
        let loss = temperature.update(2.0);
        assert_eq!(loss, 0.0);
        assert!(temperature.alpha() > 1.0);
        // Adam's first step moves the parameter by lr against the gradient's sign.
        assert!((temperature.log_alpha() - 3e-4).abs() < 1e-7);
    }

    #[test]
    fn temperature_loss_is_minus_log_alpha_times_log_pi_plus_target() {
        let temperature = Temperature::new(6, 0.5f32.ln(), AdamConfig::default());
        assert_eq!(temperature.target_entropy(), -6.0);
        let expected = -(0.5f32.ln()) * (4.0 - 6.0);
        assert!((temperature.loss(4.0) - expected).abs() < 1e-7);
        assert!((temperature.alpha() - 0.5).abs() < 1e-7);
    }

    #[test]
    fn temperature_restore_resumes_identically() {
        let mut temperature = Temperature::new(3, 0.0, AdamConfig::default());
        temperature.update(-1.0);
        temperature.update(-5.0);
        let mut resumed = Temperature::new(3, 0.0, AdamConfig::default());
        let adam = temperature.adam();
        resumed
            .restore(
                temperature.log_alpha(),
                adam.first_moment(),
                adam.second_moment(),
                adam.step_count(),
            )
            .unwrap();
        temperature.update(0.7);
        resumed.update(0.7);
        assert_eq!(temperature.log_alpha(), resumed.log_alpha());
        assert!(resumed.restore(0.0, &[0.0; 2], &[0.0], 1).is_err());
    }
}
