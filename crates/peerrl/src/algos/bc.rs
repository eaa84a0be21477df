//! BC: behaviour cloning, a deterministic actor regressed onto the dataset actions.
//!
//! As CORL's `any_percent_bc` with its whole dataset (top fraction 1.0; no return filtering,
//! which needs whole episodes): an MLP actor with ReLU hidden layers and a tanh output, trained
//! with Adam on E[(π(s) − a)²], the mean over batch and action dimensions (`F.mse_loss`). BC
//! has no critic, so [`Algorithm::min_q`] writes NaN and [`Algorithm::has_critic`] is false.

use serde::{Deserialize, Serialize};

use super::common::{ActorPolicy, CheckpointReader, layer_sizes, validate_hidden};
use super::{AlgoError, Algorithm, Metrics, NamedTensor, Policy, explore_with_gaussian_noise};
use crate::data::Batch;
use crate::nn::{Adam, Mlp, MlpWorkspace, OutputActivation};
use crate::rng::Rng;

/// Every knob of BC, with CORL's `any_percent_bc` defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BcConfig {
    /// Hidden layer sizes of the actor (CORL: 256, 256).
    pub hidden: Vec<usize>,
    /// Actor learning rate (CORL: 3e-4).
    pub lr: f32,
    /// σ of the Gaussian noise added to π(s) when the policy collects data (Table 4: 0.1).
    pub exploration_noise: f32,
}

impl Default for BcConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            lr: 3e-4,
            exploration_noise: 0.1,
        }
    }
}

impl BcConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        validate_hidden(&self.hidden)?;
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(AlgoError::InvalidConfig {
                field: "bc.lr",
                value: self.lr.to_string(),
                rule: "> 0",
            });
        }
        Ok(())
    }
}

/// Behaviour cloning.
pub struct Bc {
    config: BcConfig,
    actor: Mlp,
    optimizer: Adam,
    /// Updates so far.
    iterations: u64,
    workspace: MlpWorkspace,
    /// dL/dπ(s), `[batch, act_dim]`.
    d_actions: Vec<f32>,
    grads: Vec<f32>,
}

impl Bc {
    /// Builds the actor with fresh weights from `rng`.
    pub fn new(
        config: BcConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let actor = Mlp::new(
            &layer_sizes(obs_dim, &config.hidden, act_dim),
            OutputActivation::Tanh,
            rng,
        )?;
        let optimizer = Adam::with_lr(actor.num_params(), config.lr);
        Ok(Self {
            workspace: actor.workspace(1),
            d_actions: Vec::new(),
            grads: vec![0.0; actor.num_params()],
            actor,
            optimizer,
            iterations: 0,
            config,
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &BcConfig {
        &self.config
    }

    /// Computes E[(π(s) − a)²] on `batch` and leaves dL/dparams in `self.grads`.
    fn bc_loss_and_gradient(&mut self, batch: &Batch) -> f64 {
        let b = batch.size;
        let pi = self
            .actor
            .forward(&batch.observations, b, &mut self.workspace);
        let loss = mse_and_gradient(pi, &batch.actions, &mut self.d_actions);
        self.actor
            .backward(&mut self.workspace, &self.d_actions, &mut self.grads, None);
        loss
    }
}

impl Algorithm for Bc {
    fn name(&self) -> &'static str {
        "bc"
    }

    fn update(&mut self, batch: &Batch, _rng: &mut Rng) -> Result<Metrics, AlgoError> {
        self.iterations += 1;
        let loss = self.bc_loss_and_gradient(batch);
        self.optimizer.step(self.actor.params_mut(), &self.grads);
        let mut metrics = Metrics::default();
        metrics.push("bc_loss", loss);
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(ActorPolicy {
            actor: self.actor.clone(),
        })
    }

    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        let sigma = self.config.exploration_noise;
        explore_with_gaussian_noise(&self.actor, observations, rows, sigma, rng, actions);
    }

    /// BC has no critic: every value written is NaN.
    fn min_q(&self, _observations: &[f32], _actions: &[f32], rows: usize, out: &mut [f32]) {
        out[..rows].fill(f32::NAN);
    }

    fn has_critic(&self) -> bool {
        false
    }

    fn tensors(&self) -> Vec<NamedTensor> {
        vec![
            NamedTensor::new("actor", self.actor.params()),
            NamedTensor::new("actor_adam_m", self.optimizer.first_moment()),
            NamedTensor::new("actor_adam_v", self.optimizer.second_moment()),
        ]
    }

    fn counters(&self) -> Vec<(String, u64)> {
        vec![
            ("iterations".to_string(), self.iterations),
            ("actor_adam_t".to_string(), self.optimizer.step_count()),
        ]
    }

    fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError> {
        let checkpoint = CheckpointReader::new(tensor, counter);
        self.actor.set_params(&checkpoint.tensor("actor")?)?;
        checkpoint.restore_adam("actor", &mut self.optimizer)?;
        self.iterations = checkpoint.counter("iterations")?;
        Ok(())
    }
}

/// The mean over all values of (p − t)² (`F.mse_loss`); writes its gradient 2(p − t)/n w.r.t.
/// `predicted` into `gradient`.
pub(crate) fn mse_and_gradient(predicted: &[f32], target: &[f32], gradient: &mut Vec<f32>) -> f64 {
    let n = predicted.len() as f32;
    gradient.resize(predicted.len(), 0.0);
    let mut total = 0.0f64;
    for ((g, p), t) in gradient.iter_mut().zip(predicted).zip(target) {
        let error = p - t;
        total += f64::from(error * error);
        *g = 2.0 * error / n;
    }
    total / f64::from(n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng as _;

    const OBS: usize = 3;
    const ACT: usize = 2;

    fn small_bc(seed: u64) -> Bc {
        let config = BcConfig {
            hidden: vec![8, 8],
            lr: 1e-3,
            ..BcConfig::default()
        };
        Bc::new(config, OBS, ACT, &mut crate::rng::seeded(seed)).expect("builds")
    }

    fn random_batch(rows: usize, seed: u64) -> Batch {
        let mut rng = crate::rng::seeded(seed);
        let mut batch = Batch::new(rows, OBS, ACT);
        batch
            .observations
            .iter_mut()
            .for_each(|x| *x = rng.random_range(-1.0..1.0));
        batch
            .actions
            .iter_mut()
            .for_each(|x| *x = rng.random_range(-0.9..0.9));
        batch
    }

    #[test]
    fn bc_loss_and_gradient_match_a_hand_computation_on_a_one_layer_net() {
        // π(s) = tanh(w·relu(v·s + c) + d) with one hidden unit, one state and one action.
        let mut bc = Bc::new(
            BcConfig {
                hidden: vec![1],
                lr: 1e-3,
                ..BcConfig::default()
            },
            1,
            1,
            &mut crate::rng::seeded(0),
        )
        .expect("builds");
        // Parameter layout: [v, c, w, d] (weight then bias per layer).
        let (v, c, w, d) = (0.5f32, 0.1f32, -0.8f32, 0.2f32);
        bc.actor.set_params(&[v, c, w, d]).expect("set");
        let mut batch = Batch::new(1, 1, 1);
        batch.observations[0] = 2.0;
        batch.actions[0] = 0.3;
        let loss = bc.bc_loss_and_gradient(&batch);

        let h = (v * 2.0 + c).max(0.0);
        let pi = (w * h + d).tanh();
        assert!((loss - f64::from((pi - 0.3).powi(2))).abs() < 1e-6);
        let d_pre = 2.0 * (pi - 0.3) * (1.0 - pi * pi);
        let expected = [d_pre * w * 2.0, d_pre * w, d_pre * h, d_pre];
        for (g, e) in bc.grads.iter().zip(expected) {
            assert!((g - e).abs() < 1e-6, "{:?} vs {expected:?}", bc.grads);
        }
    }

    #[test]
    fn bc_gradient_matches_finite_differences() {
        let mut bc = small_bc(1);
        let batch = random_batch(16, 2);
        bc.bc_loss_and_gradient(&batch);
        let grads = bc.grads.clone();
        let params = bc.actor.params().to_vec();
        let eps = 1e-3;
        for i in (0..params.len()).step_by(5) {
            let mut loss_at = |delta: f32| {
                let mut p = params.clone();
                p[i] += delta;
                bc.actor.set_params(&p).expect("set");
                bc.bc_loss_and_gradient(&batch)
            };
            let numeric = (loss_at(eps) - loss_at(-eps)) / (2.0 * f64::from(eps));
            let analytic = f64::from(grads[i]);
            assert!(
                (numeric - analytic).abs() <= 1e-3 + 2e-2 * analytic.abs(),
                "parameter {i}: numeric {numeric}, analytic {analytic}"
            );
        }
    }

    #[test]
    fn bc_loss_goes_down_on_a_fixed_batch() {
        let mut bc = small_bc(3);
        let mut batch = random_batch(64, 4);
        // Actions a smooth function of the state, so the small actor can fit them.
        for i in 0..batch.size {
            let s = &batch.observations[i * OBS..(i + 1) * OBS];
            let (a0, a1) = (0.7 * s[0], 0.3 * s[2] - 0.5 * s[1]);
            batch.actions[i * ACT] = a0;
            batch.actions[i * ACT + 1] = a1;
        }
        let mut rng = crate::rng::seeded(0);
        let first = bc.update(&batch, &mut rng).expect("update");
        let mut last = first.clone();
        for _ in 0..500 {
            last = bc.update(&batch, &mut rng).expect("update");
        }
        let (first, last) = (
            first.get("bc_loss").expect("loss"),
            last.get("bc_loss").expect("loss"),
        );
        assert!(last < 0.3 * first, "bc_loss {first} -> {last}");
    }

    #[test]
    fn updates_are_deterministic_under_seed() {
        let (mut a, mut b) = (small_bc(5), small_bc(5));
        let batch = random_batch(32, 6);
        let mut rng = crate::rng::seeded(0);
        for _ in 0..5 {
            assert_eq!(
                a.update(&batch, &mut rng).expect("update"),
                b.update(&batch, &mut rng).expect("update")
            );
        }
        assert_eq!(a.actor.params(), b.actor.params());
    }

    #[test]
    fn save_then_load_gives_identical_actions_and_training() {
        let mut trained = small_bc(7);
        let batch = random_batch(32, 8);
        let mut rng = crate::rng::seeded(0);
        for _ in 0..10 {
            trained.update(&batch, &mut rng).expect("update");
        }
        let tensors = trained.tensors();
        let counters = trained.counters();
        let mut restored = small_bc(99);
        restored
            .load(
                &|name| {
                    tensors
                        .iter()
                        .find(|t| t.name == name)
                        .map(|t| t.values.clone())
                },
                &|name| counters.iter().find(|c| c.0 == name).map(|c| c.1),
            )
            .expect("loads");
        let mut a = vec![0.0; batch.size * ACT];
        let mut b = vec![0.0; batch.size * ACT];
        trained
            .policy()
            .act(&batch.observations, batch.size, &mut a);
        restored
            .policy()
            .act(&batch.observations, batch.size, &mut b);
        assert_eq!(a, b);
        assert_eq!(
            trained.update(&batch, &mut rng).expect("update"),
            restored.update(&batch, &mut rng).expect("update"),
            "the optimiser state came back too"
        );
    }

    #[test]
    fn bc_reports_no_critic() {
        let bc = small_bc(0);
        let mut q = [0.0; 2];
        bc.min_q(&[0.0; 2 * OBS], &[0.0; 2 * ACT], 2, &mut q);
        assert!(!bc.has_critic());
        assert!(q.iter().all(|q| q.is_nan()));
    }

    #[test]
    fn bad_config_is_rejected() {
        let bad_lr = BcConfig {
            lr: 0.0,
            ..BcConfig::default()
        };
        assert!(bad_lr.validate().is_err());
        let bad_hidden = BcConfig {
            hidden: vec![],
            ..BcConfig::default()
        };
        assert!(bad_hidden.validate().is_err());
    }
}
