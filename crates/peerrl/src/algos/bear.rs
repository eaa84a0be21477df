//! BEAR: Q-learning whose stochastic actor is held to the support of the data by an MMD
//! constraint against a learnt behaviour model.
//!
//! Kumar, Fu, Tucker & Levine, "Stabilizing Off-Policy Q-Learning via Bootstrapping Error
//! Reduction", NeurIPS 2019, arXiv:1906.00949. Defaults and every detail the paper leaves open
//! follow the authors' reference implementation (`BEAR` in their `algos.py`) with the settings
//! of its README's Hopper command (`mode=auto`, `num_samples_match=5`, `mmd_sigma=10`,
//! `kernel_type=laplacian`, `lamda=0`, `version=0`, `eval_freq=1000`). One update, in the
//! reference code's order:
//!
//! 1. **Behaviour model.** A conditional VAE (`bear/vae.rs`): the encoder maps `[s, a]` to the
//!    mean and log σ (clipped to `[−4, 15]`) of a latent of size `2·act_dim`; the decoder maps
//!    `[s, z]` to `tanh(raw)`. Loss: `F.mse_loss` of the reconstruction plus `0.5·KL`, the KL
//!    term `−½·mean(1 + log σ² − μ² − σ²)` averaged over batch *and* latent dimensions.
//! 2. **Critics.** An ensemble of Q networks on the target
//!    `y = r + γ·(1 − d)·max_j [λ·min_i Q'_i(s', a'_j) + (1 − λ)·max_i Q'_i(s', a'_j)]` with
//!    `a'_j` drawn from the *target actor* (`num_samples` per next state, λ = 0.75); loss: the
//!    sum over members of per-member batch means of squared errors.
//! 3. **Actor.** `num_samples_match` samples of the actor, `u = μ + σ·clip(ε, ±0.5)`, and as
//!    many of the VAE, decoded from `clip(z ~ N(0, I), ±0.5)`; the MMD between the two sets
//!    ([`mmd_and_gradient`], `bear/mmd.rs`) is taken on the *pre-tanh* values (the reference
//!    code does so to keep gradients alive at saturation). Loss:
//!    `mean_s[−min_i mean_j Q_i(s, tanh(u_j)) + α·MMD(s)]`; for the first `warmup_steps`
//!    updates only `mean_s[α·MMD(s)]`.
//! 4. **Lagrange multiplier.** `log α` takes one Adam step of dual ascent on
//!    `α·(mean MMD − ε)` and is clipped to `[−5, 10]`.
//! 5. Polyak updates of the target critics and the target actor.
//!
//! The actor's update samples with [`TanhGaussianPolicy::sample_per_state_with_noise`] and
//! takes its gradient back with [`TanhGaussianPolicy::backward_pre_tanh`] rather than through
//! `sample`/`backward_sample`: the MMD is a function of the pre-tanh sample, whose gradient
//! must not pass through `1 − tanh²`, and the μ and σ of a state are computed once for all of
//! its samples.
//!
//! Evaluation (the reference `select_action`): among `eval_samples` actions drawn from the
//! actor, the one with the highest Q of the first critic; the draws are a fixed set of
//! standard-normal vectors made at construction and kept in checkpoints, so the policy is a
//! deterministic function of the state. `eval = "mean"` acts with `tanh(μ(s))` instead.
//!
//! Left out, as the README's settings leave them off: the ensemble-variance term of the actor
//! loss (`use_ensemble_variance=False`, `lamda=0`), bootstrap masks, and the KL variant of the
//! constraint. The actor's log σ is clipped to `[log_std_min, log_std_max]`; the reference
//! actor leaves it unclipped.

mod mmd;
mod vae;

use rand::Rng as _;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use self::vae::BehaviourVae;
use super::common::{
    CheckpointReader, GaussianActor, adam_counter, ensemble_min_q, fill_normal, layer_sizes, mean,
};
use super::{AlgoError, Algorithm, Metrics, NamedTensor, Policy, PolicyStructure};
use crate::data::Batch;
use crate::nn::{
    Adam, EnsembleMlp, EnsembleWorkspace, PolicyWorkspace, TanhGaussianPolicy, concat_columns,
    repeat_rows, soft_update_params,
};
use crate::rng::Rng;

pub use self::mmd::{MMD_EPS, MmdKernel, mmd_and_gradient};

/// How the actor's loss combines the critics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum QReduction {
    /// The minimum over members (reference `version=0`).
    #[default]
    Min,
    /// The mean over members (`version=2`).
    Mean,
    /// The maximum over members (`version=1`).
    Max,
}

/// How the evaluated policy acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum EvalMode {
    /// The action of highest first-critic Q among `eval_samples` actor samples (reference
    /// `select_action`).
    #[default]
    BestOfSamples,
    /// `tanh(μ(s))`.
    Mean,
}

/// Every knob of BEAR, with the defaults of the authors' code and its README's MuJoCo command.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BearConfig {
    /// Hidden layer sizes of the actor and of each critic (reference: 400, 300).
    pub hidden: Vec<usize>,
    /// Hidden layer sizes of the VAE's encoder and decoder (reference: 750, 750).
    pub vae_hidden: Vec<usize>,
    /// Actor learning rate (reference: torch's Adam default, 1e-3).
    pub actor_lr: f32,
    /// Critic learning rate (reference: 1e-3).
    pub critic_lr: f32,
    /// VAE learning rate (reference: 1e-3).
    pub vae_lr: f32,
    /// γ, the discount (reference: 0.99).
    pub discount: f32,
    /// τ of the Polyak updates of target critics and target actor (reference: 0.005).
    pub tau: f32,
    /// Number of critics in the ensemble (reference: 2).
    pub num_critics: usize,
    /// λ of the target's `λ·min + (1 − λ)·max` over critics (reference: 0.75).
    pub target_lambda: f32,
    /// Target-actor samples per next state; the target takes the best of them (reference: 10).
    pub num_samples: usize,
    /// Actor and VAE samples per state in the MMD (README: 5; the script's default is 10).
    pub num_samples_match: usize,
    /// The MMD kernel (README: laplacian for Hopper and HalfCheetah).
    pub kernel: MmdKernel,
    /// The kernel bandwidth σ (README: 10 with the Laplacian kernel, 20 with the Gaussian).
    pub mmd_sigma: f32,
    /// ε, the MMD threshold of the Lagrangian (reference: 0.05, fixed in the code).
    pub mmd_threshold: f32,
    /// Learn α by dual ascent (reference `mode=auto`); otherwise α = `fixed_lagrange`.
    pub auto_lagrange: bool,
    /// α when `auto_lagrange` is off (reference `mode=hardcoded`: 100).
    pub fixed_lagrange: f32,
    /// Adam learning rate of log α (reference: 1e-3).
    pub lagrange_lr: f32,
    /// Initial log α; unset draws it from N(0, 1) as the reference `torch.randn(())` does.
    pub initial_log_lagrange: Option<f32>,
    /// Lower clip of log α (reference: −5).
    pub log_lagrange_min: f32,
    /// Upper clip of log α (reference `lagrange_thresh`: 10).
    pub log_lagrange_max: f32,
    /// Updates at the start whose actor loss is the MMD term alone (reference: 20 epochs of
    /// the README's `eval_freq=1000` steps; the script's default `eval_freq` makes it 100 000).
    pub warmup_steps: u64,
    /// How the actor loss combines the critics (reference `version=0`: min).
    pub actor_q: QReduction,
    /// Clip of the standard-normal draws of the actor's MMD samples (reference: 0.5).
    pub actor_noise_clip: f32,
    /// Clip of the prior latent draws decoded for the MMD (reference: 0.5, as BCQ).
    pub latent_clip: f32,
    /// Weight of the KL term in the VAE loss (reference: 0.5).
    pub kl_weight: f32,
    /// Lower clip of the encoder's log σ (reference: −4).
    pub vae_log_std_min: f32,
    /// Upper clip of the encoder's log σ (reference: 15).
    pub vae_log_std_max: f32,
    /// Lower clip of the actor's log σ (the reference leaves it unclipped; SAC's −5 here).
    pub log_std_min: f32,
    /// Upper clip of the actor's log σ (SAC's 2).
    pub log_std_max: f32,
    /// How the evaluated policy acts (reference: best of samples).
    pub eval: EvalMode,
    /// Actor samples scored per state by `eval = "best_of_samples"` (reference: 10).
    pub eval_samples: usize,
}

impl Default for BearConfig {
    fn default() -> Self {
        Self {
            hidden: vec![400, 300],
            vae_hidden: vec![750, 750],
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            vae_lr: 1e-3,
            discount: 0.99,
            tau: 5e-3,
            num_critics: 2,
            target_lambda: 0.75,
            num_samples: 10,
            num_samples_match: 5,
            kernel: MmdKernel::Laplacian,
            mmd_sigma: 10.0,
            mmd_threshold: 0.05,
            auto_lagrange: true,
            fixed_lagrange: 100.0,
            lagrange_lr: 1e-3,
            initial_log_lagrange: None,
            log_lagrange_min: -5.0,
            log_lagrange_max: 10.0,
            warmup_steps: 20_000,
            actor_q: QReduction::Min,
            actor_noise_clip: 0.5,
            latent_clip: 0.5,
            kl_weight: 0.5,
            vae_log_std_min: -4.0,
            vae_log_std_max: 15.0,
            log_std_min: -5.0,
            log_std_max: 2.0,
            eval: EvalMode::BestOfSamples,
            eval_samples: 10,
        }
    }
}

impl BearConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(AlgoError::InvalidConfig { field, value, rule })
        };
        for (field, sizes) in [
            ("bear.hidden", &self.hidden),
            ("bear.vae_hidden", &self.vae_hidden),
        ] {
            if sizes.is_empty() || sizes.contains(&0) {
                return bad(field, format!("{sizes:?}"), "non-empty, no zero size");
            }
        }
        for (field, lr) in [
            ("bear.actor_lr", self.actor_lr),
            ("bear.critic_lr", self.critic_lr),
            ("bear.vae_lr", self.vae_lr),
            ("bear.lagrange_lr", self.lagrange_lr),
            ("bear.mmd_sigma", self.mmd_sigma),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(field, lr.to_string(), "> 0");
            }
        }
        for (field, value) in [
            ("bear.discount", self.discount),
            ("bear.target_lambda", self.target_lambda),
        ] {
            if !(0.0..=1.0).contains(&value) {
                return bad(field, value.to_string(), "in [0, 1]");
            }
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("bear.tau", self.tau.to_string(), "in (0, 1]");
        }
        for (field, count) in [
            ("bear.num_critics", self.num_critics),
            ("bear.num_samples", self.num_samples),
            ("bear.num_samples_match", self.num_samples_match),
            ("bear.eval_samples", self.eval_samples),
        ] {
            if count == 0 {
                return bad(field, "0".into(), ">= 1");
            }
        }
        for (field, value) in [
            ("bear.mmd_threshold", self.mmd_threshold),
            ("bear.fixed_lagrange", self.fixed_lagrange),
            ("bear.actor_noise_clip", self.actor_noise_clip),
            ("bear.latent_clip", self.latent_clip),
            ("bear.kl_weight", self.kl_weight),
        ] {
            if !(value >= 0.0 && value.is_finite()) {
                return bad(field, value.to_string(), ">= 0");
            }
        }
        for (field, min, max) in [
            (
                "bear.log_lagrange_min",
                self.log_lagrange_min,
                self.log_lagrange_max,
            ),
            (
                "bear.vae_log_std_min",
                self.vae_log_std_min,
                self.vae_log_std_max,
            ),
            ("bear.log_std_min", self.log_std_min, self.log_std_max),
        ] {
            if !(min.is_finite() && max.is_finite() && min < max) {
                return bad(
                    field,
                    format!("[{min}, {max}]"),
                    "below its max, both finite",
                );
            }
        }
        if let Some(initial) = self.initial_log_lagrange
            && !initial.is_finite()
        {
            return bad("bear.initial_log_lagrange", initial.to_string(), "finite");
        }
        Ok(())
    }
}

/// The Lagrange multiplier α of the MMD constraint, learnt in log space.
#[derive(Clone, Debug)]
struct Lagrange {
    log_alpha: Vec<f32>,
    optimizer: Adam,
}

/// Reused buffers of one update; sized on the first update, never reallocated after.
#[derive(Default)]
struct Scratch {
    /// `[s, a]` rows of the batch.
    state_actions: Vec<f32>,
    /// ε of the VAE's reparameterised latent, `[B, latent]`.
    latent_noise: Vec<f32>,
    /// Standard-normal draws of the target actor's samples, `[B·num_samples, act]`.
    target_noise: Vec<f32>,
    /// Each next state repeated `num_samples` times.
    repeated_next_observations: Vec<f32>,
    /// `[s', a']` rows of the target.
    target_input: Vec<f32>,
    /// y of every batch row.
    target_q: Vec<f32>,
    /// dL/dQ, `[N, rows]`.
    d_q: Vec<f32>,
    critic_grads: Vec<f32>,
    /// Clipped prior latents decoded for the MMD, `[B·m, latent]`.
    prior_latent: Vec<f32>,
    /// Clipped standard-normal draws of the actor's MMD samples, `[B·m, act]`.
    policy_noise: Vec<f32>,
    /// Each state repeated `num_samples_match` times.
    repeated_observations: Vec<f32>,
    /// The VAE's pre-tanh samples, `[B·m, act]`.
    behaviour_raw: Vec<f32>,
    /// dMMD(s)/du, `[B·m, act]`.
    d_mmd: Vec<f32>,
    /// dL/du, `[B·m, act]`.
    d_policy_raw: Vec<f32>,
    /// dL/d[s, a] of the critics' input, `[B·m, obs + act]`.
    d_critic_input: Vec<f32>,
    /// mean over a state's samples of each member's Q, `[N, B]`.
    member_q: Vec<f32>,
    actor_grads: Vec<f32>,
}

/// What one actor loss evaluation reports.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ActorStats {
    loss: f64,
    mmd: f64,
    q_policy: f64,
}

/// BEAR.
pub struct Bear {
    config: BearConfig,
    obs_dim: usize,
    act_dim: usize,
    /// π_φ and its Adam.
    actor: GaussianActor,
    actor_target: TanhGaussianPolicy,
    critic: EnsembleMlp,
    critic_target: EnsembleMlp,
    critic_optimizer: Adam,
    /// The behaviour model.
    vae: BehaviourVae,
    lagrange: Lagrange,
    /// The standard-normal draws of the evaluated policy, `[eval_samples, act]`.
    eval_noise: Vec<f32>,
    /// Updates so far.
    iterations: u64,
    /// The actor's samples for the MMD, `[B·m, act]`.
    actor_ws: PolicyWorkspace,
    /// The target actor's samples, `[B·num_samples, act]`.
    actor_target_ws: PolicyWorkspace,
    critic_ws: EnsembleWorkspace,
    critic_target_ws: EnsembleWorkspace,
    scratch: Scratch,
}

impl Bear {
    /// Builds every network with fresh weights from `rng` (actor, critics, encoder, decoder,
    /// then the initial log α if unset, then the evaluation draws); the targets start as copies.
    pub fn new(
        config: BearConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let actor = TanhGaussianPolicy::new(obs_dim, &config.hidden, act_dim, rng)?
            .with_log_std_bounds(config.log_std_min, config.log_std_max)?;
        let critic = EnsembleMlp::new(
            config.num_critics,
            &layer_sizes(obs_dim + act_dim, &config.hidden, 1),
            rng,
        )?;
        let vae = BehaviourVae::new(&config, obs_dim, act_dim, rng)?;
        let initial_log_alpha = match config.initial_log_lagrange {
            Some(value) => value,
            None => rng.sample(StandardNormal),
        };
        let eval_noise = (0..config.eval_samples * act_dim)
            .map(|_| rng.sample(StandardNormal))
            .collect();
        Ok(Self {
            critic_optimizer: Adam::with_lr(critic.num_params(), config.critic_lr),
            lagrange: Lagrange {
                log_alpha: vec![
                    initial_log_alpha.clamp(config.log_lagrange_min, config.log_lagrange_max),
                ],
                optimizer: Adam::with_lr(1, config.lagrange_lr),
            },
            actor_ws: actor.workspace(1),
            actor_target_ws: actor.workspace(1),
            critic_ws: critic.workspace(1),
            critic_target_ws: critic.workspace(1),
            actor_target: actor.clone(),
            critic_target: critic.clone(),
            actor: GaussianActor::new(actor, config.actor_lr),
            critic,
            vae,
            eval_noise,
            iterations: 0,
            scratch: Scratch::default(),
            obs_dim,
            act_dim,
            config,
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &BearConfig {
        &self.config
    }

    /// α, the current weight of the MMD term.
    pub fn lagrange_multiplier(&self) -> f32 {
        if self.config.auto_lagrange {
            self.lagrange.log_alpha[0].exp()
        } else {
            self.config.fixed_lagrange
        }
    }

    /// Fills `scratch.target_q` with y for every batch row, the target actor's samples drawn
    /// with the standard-normal values in `scratch.target_noise`.
    fn compute_critic_target(&mut self, batch: &Batch) {
        let (b, obs, act, n) = (
            batch.size,
            self.obs_dim,
            self.act_dim,
            self.config.num_samples,
        );
        let rows = b * n;
        let s = &mut self.scratch;
        repeat_rows(
            &batch.next_observations,
            obs,
            n,
            &mut s.repeated_next_observations,
        );
        let (actions, _) = self.actor_target.sample_with_noise(
            &s.repeated_next_observations,
            rows,
            &s.target_noise,
            &mut self.actor_target_ws,
        );
        s.target_input.resize(rows * (obs + act), 0.0);
        concat_columns(
            &s.repeated_next_observations,
            obs,
            actions,
            act,
            rows,
            &mut s.target_input,
        );
        let q = self
            .critic_target
            .forward(&s.target_input, rows, &mut self.critic_target_ws);
        let lambda = self.config.target_lambda;
        let members = self.config.num_critics;
        s.target_q.resize(b, 0.0);
        for (row, y) in s.target_q.iter_mut().enumerate() {
            let mut best = f32::NEG_INFINITY;
            for sample in row * n..(row + 1) * n {
                let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                for member in 0..members {
                    let value = q[member * rows + sample];
                    lo = lo.min(value);
                    hi = hi.max(value);
                }
                best = best.max(lambda * lo + (1.0 - lambda) * hi);
            }
            *y = batch.rewards[row] + batch.not_done[row] * self.config.discount * best;
        }
    }

    /// One Adam step of the critics on `Σ_i mean_b (Q_i(s, a) − y)²` with y in
    /// `scratch.target_q`; returns (loss, mean Q over members and batch).
    fn update_critics(&mut self, batch: &Batch) -> (f64, f64) {
        let (b, obs, act) = (batch.size, self.obs_dim, self.act_dim);
        let s = &mut self.scratch;
        s.state_actions.resize(b * (obs + act), 0.0);
        concat_columns(
            &batch.observations,
            obs,
            &batch.actions,
            act,
            b,
            &mut s.state_actions,
        );
        let q = self
            .critic
            .forward(&s.state_actions, b, &mut self.critic_ws);
        s.d_q.resize(q.len(), 0.0);
        let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
        for (k, (d, &value)) in s.d_q.iter_mut().zip(q).enumerate() {
            let error = value - s.target_q[k % b];
            loss += f64::from(error * error);
            q_sum += f64::from(value);
            *d = 2.0 * error / b as f32;
        }
        s.critic_grads.resize(self.critic.num_params(), 0.0);
        self.critic
            .backward(&mut self.critic_ws, &s.d_q, &mut s.critic_grads);
        self.critic_optimizer
            .step(self.critic.params_mut(), &s.critic_grads);
        let mean_q = q_sum / s.d_q.len() as f64;
        (loss / b as f64, mean_q)
    }

    /// The actor loss on `batch` with the clipped draws in `scratch.prior_latent` and
    /// `scratch.policy_noise`; leaves dL/dparams of the actor in `scratch.actor_grads`.
    fn actor_loss_and_gradient(&mut self, batch: &Batch) -> ActorStats {
        let (b, obs, act) = (batch.size, self.obs_dim, self.act_dim);
        let m = self.config.num_samples_match;
        let rows = b * m;
        let alpha = self.lagrange_multiplier();
        let maximise_q = self.iterations > self.config.warmup_steps;
        let s = &mut self.scratch;

        // Samples of the behaviour model: pre-tanh decodings of clipped prior latents.
        repeat_rows(&batch.observations, obs, m, &mut s.repeated_observations);
        let raw = self
            .vae
            .decode_raw(&s.repeated_observations, &s.prior_latent, rows);
        s.behaviour_raw.clear();
        s.behaviour_raw.extend_from_slice(raw);

        // Samples of the actor, u = μ + σ·ε with the clipped ε.
        let (policy_raw, policy_actions) = self.actor.policy.sample_per_state_with_noise(
            &batch.observations,
            b,
            m,
            &s.policy_noise,
            &mut self.actor_ws,
        );

        let mut mmd_sum = 0.0f64;
        s.d_mmd.resize(rows * act, 0.0);
        for row in 0..b {
            let span = row * m * act..(row + 1) * m * act;
            mmd_sum += f64::from(mmd_and_gradient(
                self.config.kernel,
                self.config.mmd_sigma,
                &s.behaviour_raw[span.clone()],
                &policy_raw[span.clone()],
                act,
                &mut s.d_mmd[span],
            ));
        }
        let mmd = mmd_sum / b as f64;

        // Q of the actor's samples: each member's mean over a state's samples, then reduced.
        s.state_actions.resize(rows * (obs + act), 0.0);
        concat_columns(
            &s.repeated_observations,
            obs,
            policy_actions,
            act,
            rows,
            &mut s.state_actions,
        );
        let members = self.config.num_critics;
        let q = self
            .critic
            .forward(&s.state_actions, rows, &mut self.critic_ws);
        s.member_q.resize(members * b, 0.0);
        for member in 0..members {
            for row in 0..b {
                let samples = &q[member * rows + row * m..member * rows + (row + 1) * m];
                s.member_q[member * b + row] = samples.iter().sum::<f32>() / m as f32;
            }
        }
        s.d_q.resize(members * rows, 0.0);
        s.d_q.fill(0.0);
        let mut q_policy_sum = 0.0f64;
        let per_sample = -1.0 / rows as f32;
        for row in 0..b {
            let q_of = |member: usize| s.member_q[member * b + row];
            let pick = |better: fn(f32, f32) -> bool| {
                (1..members).fold(
                    0,
                    |best, i| if better(q_of(i), q_of(best)) { i } else { best },
                )
            };
            let chosen = match self.config.actor_q {
                QReduction::Mean => None,
                QReduction::Min => Some(pick(|a, b| a < b)),
                QReduction::Max => Some(pick(|a, b| a > b)),
            };
            let value = match chosen {
                Some(member) => q_of(member),
                None => (0..members).map(q_of).sum::<f32>() / members as f32,
            };
            q_policy_sum += f64::from(value);
            if maximise_q {
                for member in 0..members {
                    let share = match chosen {
                        Some(c) if c == member => 1.0,
                        Some(_) => 0.0,
                        None => 1.0 / members as f32,
                    };
                    let start = member * rows + row * m;
                    s.d_q[start..start + m].fill(share * per_sample);
                }
            }
        }
        let q_policy = q_policy_sum / b as f64;

        s.d_critic_input.resize(rows * (obs + act), 0.0);
        self.critic
            .grad_input(&mut self.critic_ws, &s.d_q, &mut s.d_critic_input);
        s.d_policy_raw.resize(rows * act, 0.0);
        let mmd_weight = alpha / b as f32;
        for (k, &a) in policy_actions.iter().enumerate() {
            let (sample, d) = (k / act, k % act);
            let d_action = s.d_critic_input[sample * (obs + act) + obs + d];
            s.d_policy_raw[k] = d_action * (1.0 - a * a) + mmd_weight * s.d_mmd[k];
        }

        // Back through u = μ + exp(clip(raw log σ))·ε to the actor's parameters.
        s.actor_grads.resize(self.actor.policy.num_params(), 0.0);
        self.actor.policy.backward_pre_tanh(
            &mut self.actor_ws,
            &s.d_policy_raw,
            &mut s.actor_grads,
        );
        let q_term = if maximise_q { -q_policy } else { 0.0 };
        ActorStats {
            loss: q_term + f64::from(alpha) * mmd,
            mmd,
            q_policy,
        }
    }

    /// One step of dual ascent on log α for the batch's mean MMD, then the clip.
    fn update_lagrange(&mut self, mean_mmd: f64) {
        if !self.config.auto_lagrange {
            return;
        }
        let alpha = self.lagrange.log_alpha[0].exp();
        // The gradient of −α·(MMD − ε) w.r.t. log α: descending it raises α while MMD > ε.
        let gradient = -alpha * (mean_mmd as f32 - self.config.mmd_threshold);
        self.lagrange
            .optimizer
            .step(&mut self.lagrange.log_alpha, &[gradient]);
        self.lagrange.log_alpha[0] = self.lagrange.log_alpha[0]
            .clamp(self.config.log_lagrange_min, self.config.log_lagrange_max);
    }
}

impl Algorithm for Bear {
    fn name(&self) -> &'static str {
        "bear"
    }

    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError> {
        self.iterations += 1;
        let (b, act) = (batch.size, self.act_dim);
        let mut metrics = Metrics::default();

        // 1. The behaviour model.
        let latent_noise = &mut self.scratch.latent_noise;
        fill_normal(latent_noise, b * self.vae.latent_dim(), None, rng);
        let (recon, kl) =
            self.vae
                .loss_and_gradients(&batch.observations, &batch.actions, b, latent_noise);
        self.vae.step();

        // 2. The critics on the soft clipped double-Q target.
        fill_normal(
            &mut self.scratch.target_noise,
            b * self.config.num_samples * act,
            None,
            rng,
        );
        self.compute_critic_target(batch);
        let (critic_loss, q_data) = self.update_critics(batch);
        let mean_target = mean(&self.scratch.target_q);

        // 3. The actor under the MMD constraint.
        let m = self.config.num_samples_match;
        fill_normal(
            &mut self.scratch.prior_latent,
            b * m * self.vae.latent_dim(),
            Some(self.config.latent_clip),
            rng,
        );
        fill_normal(
            &mut self.scratch.policy_noise,
            b * m * act,
            Some(self.config.actor_noise_clip),
            rng,
        );
        let actor = self.actor_loss_and_gradient(batch);
        self.actor.step(&self.scratch.actor_grads);
        let alpha = self.lagrange_multiplier();

        // 4. Dual ascent on α; 5. the targets.
        self.update_lagrange(actor.mmd);
        soft_update_params(
            self.critic_target.params_mut(),
            self.critic.params(),
            self.config.tau,
        );
        soft_update_params(
            self.actor_target.params_mut(),
            self.actor.policy.params(),
            self.config.tau,
        );

        metrics.push("critic_loss", critic_loss);
        metrics.push("q_data", q_data);
        metrics.push("target_q", mean_target);
        metrics.push("actor_loss", actor.loss);
        metrics.push("q_policy", actor.q_policy);
        metrics.push("mmd", actor.mmd);
        metrics.push("lagrange", f64::from(alpha));
        metrics.push("vae_loss", recon + f64::from(self.config.kl_weight) * kl);
        metrics.push("recon_loss", recon);
        metrics.push("kl_loss", kl);
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(BearPolicy {
            actor: self.actor.policy.clone(),
            critic: self.critic.clone(),
            mode: self.config.eval,
            noise: self.eval_noise.clone(),
        })
    }

    /// A sample of the actor, as the reference code's online `RegularActor` acts.
    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        self.actor.explore(observations, rows, rng, actions);
    }

    fn min_q(&self, observations: &[f32], actions: &[f32], rows: usize, out: &mut [f32]) {
        ensemble_min_q(
            &self.critic,
            observations,
            self.obs_dim,
            actions,
            self.act_dim,
            rows,
            out,
        );
    }

    fn tensors(&self) -> Vec<NamedTensor> {
        let actor = &self.actor.optimizer;
        let mut tensors = vec![
            NamedTensor::new("actor", self.actor.policy.params()),
            NamedTensor::new("actor_target", self.actor_target.params()),
            NamedTensor::new("actor_adam_m", actor.first_moment()),
            NamedTensor::new("actor_adam_v", actor.second_moment()),
            NamedTensor::new("critic", self.critic.params()),
            NamedTensor::new("critic_target", self.critic_target.params()),
            NamedTensor::new("critic_adam_m", self.critic_optimizer.first_moment()),
            NamedTensor::new("critic_adam_v", self.critic_optimizer.second_moment()),
        ];
        self.vae.push_tensors(&mut tensors);
        tensors.extend([
            NamedTensor::new("log_lagrange", &self.lagrange.log_alpha),
            NamedTensor::new(
                "log_lagrange_adam_m",
                self.lagrange.optimizer.first_moment(),
            ),
            NamedTensor::new(
                "log_lagrange_adam_v",
                self.lagrange.optimizer.second_moment(),
            ),
            NamedTensor::new("eval_noise", &self.eval_noise),
        ]);
        tensors
    }

    fn counters(&self) -> Vec<(String, u64)> {
        let mut counters = vec![
            ("iterations".to_string(), self.iterations),
            adam_counter("actor", &self.actor.optimizer),
            adam_counter("critic", &self.critic_optimizer),
        ];
        self.vae.push_counters(&mut counters);
        counters.push(adam_counter("log_lagrange", &self.lagrange.optimizer));
        counters
    }

    fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError> {
        let checkpoint = CheckpointReader::new(tensor, counter);
        self.actor
            .policy
            .network_mut()
            .set_params(&checkpoint.tensor("actor")?)?;
        self.actor_target
            .network_mut()
            .set_params(&checkpoint.tensor("actor_target")?)?;
        checkpoint.restore_adam("actor", &mut self.actor.optimizer)?;
        self.critic.set_params(&checkpoint.tensor("critic")?)?;
        self.critic_target
            .set_params(&checkpoint.tensor("critic_target")?)?;
        checkpoint.restore_adam("critic", &mut self.critic_optimizer)?;
        self.vae.load(&checkpoint)?;
        let log_alpha = checkpoint.tensor("log_lagrange")?;
        if log_alpha.len() != 1 {
            return Err(AlgoError::InvalidConfig {
                field: "log_lagrange",
                value: format!("{} values", log_alpha.len()),
                rule: "one value",
            });
        }
        checkpoint.restore_adam("log_lagrange", &mut self.lagrange.optimizer)?;
        self.lagrange.log_alpha = log_alpha;
        let eval_noise = checkpoint.tensor("eval_noise")?;
        if eval_noise.len() != self.eval_noise.len() {
            return Err(AlgoError::InvalidConfig {
                field: "bear.eval_samples",
                value: format!("{} draws in the checkpoint", eval_noise.len()),
                rule: "eval_samples × act_dim as the checkpoint was trained with",
            });
        }
        self.eval_noise = eval_noise;
        self.iterations = checkpoint.counter("iterations")?;
        Ok(())
    }
}

/// BEAR's evaluated policy (see the module documentation).
struct BearPolicy {
    actor: TanhGaussianPolicy,
    critic: EnsembleMlp,
    mode: EvalMode,
    /// `[eval_samples, act]` standard-normal draws, the same for every state.
    noise: Vec<f32>,
}

impl Policy for BearPolicy {
    fn act(&self, observations: &[f32], rows: usize, actions: &mut [f32]) {
        let act = self.actor.act_dim();
        let obs = self.actor.obs_dim();
        if self.mode == EvalMode::Mean {
            let mut ws = self.actor.workspace(rows);
            actions.copy_from_slice(self.actor.deterministic_action(observations, rows, &mut ws));
            return;
        }
        let k = self.noise.len() / act;
        let samples = rows * k;
        let mut repeated = Vec::new();
        repeat_rows(observations, obs, k, &mut repeated);
        let noise = self.noise.repeat(rows);
        let mut ws = self.actor.workspace(samples);
        let (sampled, _) = self
            .actor
            .sample_with_noise(&repeated, samples, &noise, &mut ws);
        let mut input = vec![0.0; samples * (obs + act)];
        concat_columns(&repeated, obs, sampled, act, samples, &mut input);
        let mut critic_ws = self.critic.workspace(samples);
        // The first member's Q, as the reference `select_action` scores with `critic.q1`.
        let q_first = &self.critic.forward(&input, samples, &mut critic_ws)[..samples];
        for row in 0..rows {
            let scores = &q_first[row * k..(row + 1) * k];
            let mut best = 0;
            for (j, &q) in scores.iter().enumerate() {
                if q > scores[best] {
                    best = j;
                }
            }
            let chosen = (row * k + best) * act;
            actions[row * act..(row + 1) * act].copy_from_slice(&sampled[chosen..chosen + act]);
        }
    }

    fn structure(&self) -> PolicyStructure<'_> {
        match self.mode {
            EvalMode::Mean => PolicyStructure::TanhMean(&self.actor),
            EvalMode::BestOfSamples => PolicyStructure::BestOfSamples {
                actor: &self.actor,
                critic: &self.critic,
                member: 0,
                noise: &self.noise,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::fixtures::assert_matches_finite_differences;

    const OBS: usize = 3;
    const ACT: usize = 2;

    fn small_config() -> BearConfig {
        BearConfig {
            hidden: vec![16, 16],
            vae_hidden: vec![16, 16],
            num_samples: 4,
            num_samples_match: 3,
            eval_samples: 5,
            warmup_steps: 0,
            ..BearConfig::default()
        }
    }

    fn agent(config: BearConfig, seed: u64) -> Bear {
        Bear::new(config, OBS, ACT, &mut crate::rng::seeded(seed)).expect("builds")
    }

    fn random_batch(rows: usize, seed: u64) -> Batch {
        let mut rng = crate::rng::seeded(seed);
        let mut batch = Batch::new(rows, OBS, ACT);
        for x in batch
            .observations
            .iter_mut()
            .chain(batch.next_observations.iter_mut())
        {
            *x = rng.random_range(-1.0..1.0);
        }
        for a in &mut batch.actions {
            *a = rng.random_range(-0.9..0.9);
        }
        for (i, (r, d)) in batch
            .rewards
            .iter_mut()
            .zip(&mut batch.not_done)
            .enumerate()
        {
            *r = rng.random_range(0.0..1.0);
            *d = if i % 4 == 0 { 0.0 } else { 1.0 };
        }
        batch
    }

    fn normals(len: usize, clip: Option<f32>, seed: u64) -> Vec<f32> {
        let mut buffer = Vec::new();
        fill_normal(&mut buffer, len, clip, &mut crate::rng::seeded(seed));
        buffer
    }

    #[test]
    fn critic_target_is_the_lambda_mix_of_min_and_max_maximised_over_samples() {
        // Obs 1, act 1, two critics with one hidden unit: q_i = v_i·relu(p_i·s + q_i·a + c_i) + d_i.
        let config = BearConfig {
            hidden: vec![1],
            vae_hidden: vec![1],
            num_samples: 3,
            ..BearConfig::default()
        };
        let mut bear = Bear::new(config, 1, 1, &mut crate::rng::seeded(4)).expect("builds");
        let members = [[0.5f32, 2.0, 0.3, 1.0, 0.1], [-0.4, -1.5, 0.6, 0.8, -0.2]];
        bear.critic_target
            .set_params(&members.concat())
            .expect("critic target");
        let mut batch = Batch::new(2, 1, 1);
        batch.next_observations = vec![0.4, -0.7];
        batch.rewards = vec![1.0, -0.5];
        batch.not_done = vec![1.0, 0.0];
        let noise = [0.3f32, -1.2, 0.9, 0.0, 1.7, -0.4];
        bear.scratch.target_noise = noise.to_vec();
        bear.compute_critic_target(&batch);

        let mut ws = bear.actor_target.workspace(6);
        let repeated = [0.4f32, 0.4, 0.4, -0.7, -0.7, -0.7];
        let (actions, _) = bear
            .actor_target
            .sample_with_noise(&repeated, 6, &noise, &mut ws);
        let q = |m: &[f32; 5], s: f32, a: f32| m[3] * (m[0] * s + m[1] * a + m[2]).max(0.0) + m[4];
        for row in 0..2 {
            let best = (0..3)
                .map(|j| {
                    let (s, a) = (repeated[row * 3 + j], actions[row * 3 + j]);
                    let (q1, q2) = (q(&members[0], s, a), q(&members[1], s, a));
                    0.75 * q1.min(q2) + 0.25 * q1.max(q2)
                })
                .fold(f32::NEG_INFINITY, f32::max);
            let expected = batch.rewards[row] + batch.not_done[row] * 0.99 * best;
            let got = bear.scratch.target_q[row];
            assert!(
                (got - expected).abs() < 1e-5,
                "row {row}: {got} vs {expected}"
            );
        }
        assert_eq!(
            bear.scratch.target_q[1], -0.5,
            "a terminal row is its reward"
        );
    }

    #[test]
    fn lagrange_multiplier_rises_while_mmd_exceeds_the_threshold_and_stays_clipped() {
        let mut bear = agent(
            BearConfig {
                initial_log_lagrange: Some(0.0),
                ..small_config()
            },
            0,
        );
        let before = bear.lagrange_multiplier();
        bear.update_lagrange(0.5);
        let risen = bear.lagrange_multiplier();
        assert!(risen > before, "MMD 0.5 > ε 0.05: α {before} -> {risen}");
        let mut below = agent(
            BearConfig {
                initial_log_lagrange: Some(0.0),
                ..small_config()
            },
            0,
        );
        below.update_lagrange(0.01);
        assert!(
            below.lagrange_multiplier() < before,
            "MMD 0.01 < ε 0.05 lowers α"
        );

        bear.lagrange.log_alpha[0] = 9.9995;
        for _ in 0..5 {
            bear.update_lagrange(10.0);
        }
        assert_eq!(
            bear.lagrange.log_alpha[0], 10.0,
            "clipped at log_lagrange_max"
        );

        let mut fixed = agent(
            BearConfig {
                auto_lagrange: false,
                ..small_config()
            },
            0,
        );
        fixed.update_lagrange(1.0);
        assert_eq!(
            fixed.lagrange_multiplier(),
            100.0,
            "the fixed weight never moves"
        );
    }

    #[test]
    fn log_lagrange_starts_from_a_standard_normal_draw_unless_set() {
        let drawn: Vec<f32> = (0..20)
            .map(|seed| agent(small_config(), seed).lagrange.log_alpha[0])
            .collect();
        let mean = drawn.iter().sum::<f32>() / 20.0;
        assert!(drawn.iter().any(|&v| v != drawn[0]), "{drawn:?}");
        assert!(mean.abs() < 0.8, "mean of 20 N(0, 1) draws: {mean}");
        let set = BearConfig {
            initial_log_lagrange: Some(1.5),
            ..small_config()
        };
        assert_eq!(agent(set, 3).lagrange.log_alpha[0], 1.5);
    }

    /// The actor loss at the actor's current parameters with the draws in the scratch fixed.
    fn actor_loss(bear: &mut Bear, batch: &Batch, params: &[f32]) -> f64 {
        bear.actor
            .policy
            .network_mut()
            .set_params(params)
            .expect("set");
        bear.actor_loss_and_gradient(batch).loss
    }

    #[test]
    fn actor_gradient_matches_finite_differences_for_every_reduction_and_phase() {
        for (actor_q, warmup_steps, kernel) in [
            (QReduction::Min, 0, MmdKernel::Laplacian),
            (QReduction::Mean, 0, MmdKernel::Gaussian),
            (QReduction::Max, 0, MmdKernel::Laplacian),
            (QReduction::Min, 10, MmdKernel::Laplacian),
        ] {
            let config = BearConfig {
                actor_q,
                warmup_steps,
                kernel,
                mmd_sigma: 1.0,
                initial_log_lagrange: Some(0.5),
                ..small_config()
            };
            let mut bear = agent(config, 7);
            bear.iterations = 1;
            let batch = random_batch(5, 8);
            let m = bear.config.num_samples_match;
            bear.scratch.prior_latent = normals(5 * m * 2 * ACT, Some(0.5), 9);
            bear.scratch.policy_noise = normals(5 * m * ACT, Some(0.5), 10);
            let stats = bear.actor_loss_and_gradient(&batch);
            let alpha = f64::from(bear.lagrange_multiplier());
            if warmup_steps > 0 {
                assert!(
                    (stats.loss - alpha * stats.mmd).abs() < 1e-9,
                    "warm-up: the MMD term alone"
                );
            } else {
                assert!((stats.loss - (-stats.q_policy + alpha * stats.mmd)).abs() < 1e-6);
            }
            let grads = bear.scratch.actor_grads.clone();
            let params = bear.actor.policy.params().to_vec();
            assert_matches_finite_differences(
                &params,
                &grads,
                5,
                |p| actor_loss(&mut bear, &batch, p),
                &format!("{actor_q:?}, warm-up {warmup_steps}"),
            );
        }
    }

    #[test]
    fn update_is_deterministic_under_seed() {
        let (mut a, mut b) = (agent(small_config(), 3), agent(small_config(), 3));
        let (mut rng_a, mut rng_b) = (crate::rng::seeded(9), crate::rng::seeded(9));
        let batch = random_batch(16, 1);
        for _ in 0..4 {
            assert_eq!(
                a.update(&batch, &mut rng_a).expect("update"),
                b.update(&batch, &mut rng_b).expect("update")
            );
        }
        assert_eq!(a.actor.policy.params(), b.actor.policy.params());
        assert_eq!(a.critic.params(), b.critic.params());
        assert_eq!(a.vae.decoder.params(), b.vae.decoder.params());
        assert_eq!(a.lagrange.log_alpha, b.lagrange.log_alpha);
    }

    #[test]
    fn save_then_load_gives_identical_actions_and_training() {
        let mut trained = agent(small_config(), 5);
        let batch = random_batch(16, 2);
        let mut rng = crate::rng::seeded(0);
        for _ in 0..5 {
            trained.update(&batch, &mut rng).expect("update");
        }
        let tensors = trained.tensors();
        let counters = trained.counters();
        let mut restored = agent(small_config(), 99);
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
        let (mut a, mut b) = (vec![0.0; 16 * ACT], vec![0.0; 16 * ACT]);
        trained.policy().act(&batch.observations, 16, &mut a);
        restored.policy().act(&batch.observations, 16, &mut b);
        assert_eq!(a, b);
        let (mut q_a, mut q_b) = (vec![0.0; 16], vec![0.0; 16]);
        trained.min_q(&batch.observations, &batch.actions, 16, &mut q_a);
        restored.min_q(&batch.observations, &batch.actions, 16, &mut q_b);
        assert_eq!(q_a, q_b);
        let mut rng_b = rng.clone();
        assert_eq!(
            trained.update(&batch, &mut rng).expect("update"),
            restored.update(&batch, &mut rng_b).expect("update"),
            "optimiser moments, multiplier and counters came back too"
        );
    }

    #[test]
    fn best_of_samples_acts_with_the_sample_of_highest_first_critic_q() {
        let bear = agent(small_config(), 11);
        let batch = random_batch(4, 3);
        let mut chosen = vec![0.0; 4 * ACT];
        bear.policy().act(&batch.observations, 4, &mut chosen);
        let k = bear.config.eval_samples;
        for row in 0..4 {
            let obs = &batch.observations[row * OBS..(row + 1) * OBS];
            let repeated = obs.repeat(k);
            let mut ws = bear.actor.policy.workspace(k);
            let (samples, _) =
                bear.actor
                    .policy
                    .sample_with_noise(&repeated, k, &bear.eval_noise, &mut ws);
            let mut input = vec![0.0; k * (OBS + ACT)];
            concat_columns(&repeated, OBS, samples, ACT, k, &mut input);
            let mut cws = bear.critic.workspace(k);
            let q1 = bear.critic.forward(&input, k, &mut cws)[..k].to_vec();
            let best = (0..k)
                .max_by(|&i, &j| q1[i].total_cmp(&q1[j]))
                .expect("samples");
            assert_eq!(
                &chosen[row * ACT..(row + 1) * ACT],
                &samples[best * ACT..(best + 1) * ACT],
                "row {row}"
            );
        }

        let mean = agent(
            BearConfig {
                eval: EvalMode::Mean,
                ..small_config()
            },
            11,
        );
        let mut actions = vec![0.0; 4 * ACT];
        mean.policy().act(&batch.observations, 4, &mut actions);
        let mut ws = mean.actor.policy.workspace(4);
        assert_eq!(
            actions,
            mean.actor
                .policy
                .deterministic_action(&batch.observations, 4, &mut ws)
        );
    }

    #[test]
    fn vae_and_critic_losses_go_down_on_synthetic_data() {
        let config = BearConfig {
            warmup_steps: 100,
            ..small_config()
        };
        let mut bear = agent(config, 2);
        let mut batch = random_batch(64, 6);
        // Actions a smooth function of the state, rewards of the action, so both can be fitted.
        for i in 0..batch.size {
            let s = &batch.observations[i * OBS..(i + 1) * OBS];
            batch.actions[i * ACT] = 0.6 * s[0];
            batch.actions[i * ACT + 1] = 0.4 * s[1] - 0.3 * s[2];
            batch.rewards[i] = 0.5 * batch.actions[i * ACT];
        }
        let mut rng = crate::rng::seeded(1);
        let mut history = Vec::new();
        for _ in 0..400 {
            history.push(bear.update(&batch, &mut rng).expect("update"));
        }
        let mean_of = |rows: &[Metrics], name: &str| {
            rows.iter().map(|m| m.get(name).expect(name)).sum::<f64>() / rows.len() as f64
        };
        for name in ["vae_loss", "recon_loss", "critic_loss"] {
            let (first, last) = (
                mean_of(&history[..20], name),
                mean_of(&history[380..], name),
            );
            assert!(last < 0.5 * first, "{name}: {first} -> {last}");
        }
        assert!(
            history
                .iter()
                .all(|m| m.values().iter().all(|(_, v)| v.is_finite()))
        );
    }

    #[test]
    fn explore_samples_the_actor_within_bounds() {
        let mut bear = agent(small_config(), 4);
        let batch = random_batch(8, 1);
        let mut a = vec![0.0; 8 * ACT];
        let mut b = vec![0.0; 8 * ACT];
        bear.explore(&batch.observations, 8, &mut crate::rng::seeded(1), &mut a);
        bear.explore(&batch.observations, 8, &mut crate::rng::seeded(1), &mut b);
        assert_eq!(a, b);
        bear.explore(&batch.observations, 8, &mut crate::rng::seeded(2), &mut b);
        assert_ne!(a, b, "a stochastic actor explores by sampling");
        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)));
    }

    #[test]
    fn bad_config_is_rejected_with_its_field() {
        let cases = [
            BearConfig {
                vae_hidden: vec![],
                ..BearConfig::default()
            },
            BearConfig {
                num_samples_match: 0,
                ..BearConfig::default()
            },
            BearConfig {
                target_lambda: 1.5,
                ..BearConfig::default()
            },
            BearConfig {
                log_lagrange_min: 11.0,
                ..BearConfig::default()
            },
        ];
        let fields = [
            "bear.vae_hidden",
            "bear.num_samples_match",
            "bear.target_lambda",
            "bear.log_lagrange_min",
        ];
        for (config, field) in cases.iter().zip(fields) {
            let err = config.validate().unwrap_err();
            assert!(err.to_string().contains(field), "{err}");
        }
        assert!(BearConfig::default().validate().is_ok());
    }
}
