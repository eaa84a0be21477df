//! CQL: conservative Q-learning on a SAC core, for continuous actions.
//!
//! Kumar, Zhou, Tucker & Levine, "Conservative Q-Learning for Offline Reinforcement Learning",
//! NeurIPS 2020, arXiv:2006.04779; the CQL(H) variant as CORL's `algorithms/offline/cql.py`
//! writes it. Twin critics, a tanh-Gaussian actor and SAC's automatic entropy temperature; each
//! critic's loss is its TD error plus α_CQL times the regulariser
//!
//! `E_s[ T·log Σ_j exp(x_j / T) − Q(s, a_data) ]`,
//!
//! where, with importance sampling (the default), the `3·n` logits `x_j` are `Q(s, a) − log μ(a)`
//! for `n` actions drawn uniformly in `[−1, 1]^d` (`log μ = d·log ½`), `n` actions of the current
//! policy at `s` and `n` of the current policy at `s′` (all scored at `s`, with their detached
//! log-probabilities). Without importance sampling the logits are the raw Q values of those
//! `3·n` actions and of the data action. The sampled actions are data for the critic loss: its
//! gradient reaches the critics only. All `n·3 + 1` rows of a state are scored in one forward
//! pass of the two-member critic ensemble.
//!
//! One update runs CORL's `train` step, every quantity from the parameters as they stand at the
//! start of the step: the actor loss `E[α·log π(ã|s) − min_i Q_i(s, ã)]` (or, during the first
//! `bc_steps` updates, `E[α·log π(ã|s) − log π(a_data|s)]`), the temperature loss
//! `−log α·(log π + H̄)`, the TD target `r + γ·(1 − done)·min_i Q̂_i(s′, a′)` (optionally minus
//! `α·log π(a′|s′)`, optionally maximised over `n` samples of `a′`), the critic loss above; then
//! Adam steps for α, the actor and the critics, and the Polyak update of the target critics.
//! With `lagrange`, α_CQL is scaled by a learned `α′ = exp(log α′)` (from `log α′ = 1`) that
//! rises while the regulariser exceeds `target_action_gap`.
//!
//! Networks as CORL builds them: actor and critics have three 256-wide ReLU layers; the
//! critics' layers are orthogonal (gain √2, last layer gain 1e-2, zero biases); the actor keeps
//! PyTorch's default layers except the last, Xavier-uniform with gain 1e-2. CORL's actor adds
//! two learnable scalars to its log σ (`log σ = m·raw + o`, `m = 1`, `o = −1` at the start); we
//! fold the offset into the initial bias of the log σ outputs (−1) and keep no multiplier, which
//! gives the same initial policy and a reparameterisation of the same family. log σ is clipped
//! to `[−20, 2]` and the tanh correction is exact, as torch's `TanhTransform`. CORL's
//! `cql_clip_diff_min/max` (±∞ by default, i.e. off) are not implemented. Evaluation acts with
//! `tanh(μ(s))`; exploration samples the policy.

use rand::Rng as _;
use serde::{Deserialize, Serialize};

use super::common::{
    CheckpointReader, GaussianActor, PolicySamples, adam_counter, ensemble_min_q, fill_normal,
    layer_sizes, mean, temperature_tensors, validate_hidden,
};
use super::{AlgoError, Algorithm, Metrics, NamedTensor, PhaseClock, Policy};
use crate::data::Batch;
use crate::nn::{
    Adam, AdamConfig, EnsembleMlp, EnsembleWorkspace, PolicyWorkspace, TanhGaussianPolicy,
    Temperature, concat_columns, orthogonal, repeat_rows, soft_update_ensemble, xavier_uniform,
};
use crate::rng::Rng;

/// CQL's twin critics.
const NUM_CRITICS: usize = 2;
/// Lower clip of the actor's log σ (CORL's `ReparameterizedTanhGaussian`).
const LOG_STD_MIN: f32 = -20.0;
/// Upper clip of the actor's log σ.
const LOG_STD_MAX: f32 = 2.0;
/// CORL's initial `log_std_offset`, folded into the initial log σ bias.
const LOG_STD_OFFSET: f32 = -1.0;
/// Gain of the last layer's initialisation, actor and critics (CORL's `init_module_weights`).
const LAST_LAYER_GAIN: f64 = 1e-2;
/// `log α′` at the start of a Lagrange run (CORL: `Scalar(1.0)`).
const INITIAL_LOG_ALPHA_PRIME: f32 = 1.0;
/// `α′` is clamped to `[0, ALPHA_PRIME_MAX]`.
const ALPHA_PRIME_MAX: f32 = 1e6;

/// Every knob of CQL, with CORL's defaults unless stated.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CqlConfig {
    /// Hidden layer sizes of actor and critics (CORL: 256, 256, 256).
    pub hidden: Vec<usize>,
    /// Actor learning rate, also the temperature's (CORL: `policy_lr` = 3e-5).
    pub policy_lr: f32,
    /// Critic learning rate, also α′'s (CORL: `qf_lr` = 3e-4).
    pub critic_lr: f32,
    /// γ, the discount (0.99).
    pub discount: f32,
    /// τ, the target critics' Polyak rate (CORL: `soft_target_update_rate` = 5e-3).
    pub tau: f32,
    /// Update the target critics every this many steps (CORL: 1).
    pub target_update_period: u64,
    /// n, actions sampled per state and per kind (uniform, π at s, π at s′) (CORL: 10).
    pub num_sampled_actions: usize,
    /// T of the logsumexp (CORL: `cql_temp` = 1.0).
    pub cql_temperature: f32,
    /// α_CQL, the regulariser's weight (`min_q_weight` of the CQL authors' code: 5.0 on
    /// Gym-MuJoCo; CORL's class default is 5.0, its script default 10.0).
    pub min_q_weight: f32,
    /// Subtract each sampled action's log density from its Q (CORL: `cql_importance_sample` =
    /// true); false takes the logsumexp of the raw Q values, the data action's included.
    pub importance_sample: bool,
    /// Learn the regulariser's scale α′ by dual gradient descent (CORL: false).
    pub lagrange: bool,
    /// The gap the Lagrange version holds the regulariser to (CORL: `cql_target_action_gap` =
    /// −1.0).
    pub target_action_gap: f32,
    /// Subtract α·log π(a′|s′) in the TD target (CORL: false).
    pub backup_entropy: bool,
    /// Take the TD target's max over n sampled a′ of min_i Q̂_i (CORL: false).
    pub max_target_backup: bool,
    /// Updates at the start whose actor loss clones the data, E[α·log π − log π(a|s)] (CORL's
    /// script: 0; its class default 1e5, used on AntMaze).
    pub bc_steps: u64,
    /// Learn the entropy temperature α (CORL: true); false keeps α = `alpha_multiplier`.
    pub automatic_entropy_tuning: bool,
    /// Factor on α everywhere it is used (CORL: 1.0).
    pub alpha_multiplier: f32,
    /// Orthogonal critic initialisation (CORL: true); false keeps PyTorch's default layers and
    /// a Xavier-uniform last layer of gain 1e-2.
    pub orthogonal_init: bool,
}

impl Default for CqlConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256, 256],
            policy_lr: 3e-5,
            critic_lr: 3e-4,
            discount: 0.99,
            tau: 5e-3,
            target_update_period: 1,
            num_sampled_actions: 10,
            cql_temperature: 1.0,
            min_q_weight: 5.0,
            importance_sample: true,
            lagrange: false,
            target_action_gap: -1.0,
            backup_entropy: false,
            max_target_backup: false,
            bc_steps: 0,
            automatic_entropy_tuning: true,
            alpha_multiplier: 1.0,
            orthogonal_init: true,
        }
    }
}

impl CqlConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(AlgoError::InvalidConfig { field, value, rule })
        };
        validate_hidden(&self.hidden)?;
        for (field, lr) in [
            ("cql.policy_lr", self.policy_lr),
            ("cql.critic_lr", self.critic_lr),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(field, lr.to_string(), "> 0");
            }
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("cql.discount", self.discount.to_string(), "in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("cql.tau", self.tau.to_string(), "in (0, 1]");
        }
        if self.target_update_period == 0 {
            return bad("cql.target_update_period", "0".into(), ">= 1");
        }
        if self.num_sampled_actions == 0 {
            return bad("cql.num_sampled_actions", "0".into(), ">= 1");
        }
        if !(self.cql_temperature > 0.0 && self.cql_temperature.is_finite()) {
            return bad(
                "cql.cql_temperature",
                self.cql_temperature.to_string(),
                "> 0",
            );
        }
        if !(self.min_q_weight >= 0.0 && self.min_q_weight.is_finite()) {
            return bad("cql.min_q_weight", self.min_q_weight.to_string(), ">= 0");
        }
        if !self.target_action_gap.is_finite() {
            return bad(
                "cql.target_action_gap",
                self.target_action_gap.to_string(),
                "finite",
            );
        }
        if !(self.alpha_multiplier >= 0.0 && self.alpha_multiplier.is_finite()) {
            return bad(
                "cql.alpha_multiplier",
                self.alpha_multiplier.to_string(),
                ">= 0",
            );
        }
        Ok(())
    }
}

/// CQL(H) with twin critics.
pub struct Cql {
    config: CqlConfig,
    obs_dim: usize,
    act_dim: usize,
    /// π_φ and its Adam.
    actor: GaussianActor,
    /// Q_1 and Q_2 as one two-member ensemble.
    critics: EnsembleMlp,
    critic_targets: EnsembleMlp,
    /// One Adam over both critics' parameters: Adam is elementwise, so this is two Adams.
    critic_optimizer: Adam,
    temperature: Temperature,
    /// log α′ of the Lagrange version.
    log_alpha_prime: f32,
    alpha_prime_optimizer: Adam,
    /// Updates so far.
    iterations: u64,
    scratch: Scratch,
    clock: PhaseClock,
}

/// Buffers reused by every update; row counts follow the batch size B and n.
struct Scratch {
    /// ε of the actor's sample at s, `[B, act]`.
    actor_noise: Vec<f32>,
    /// ε of a′ at s′, `[B·m, act]` (m = n with the max backup, else 1).
    next_noise: Vec<f32>,
    /// The uniform actions, `[B·n, act]`.
    random_actions: Vec<f32>,
    /// ε of the policy actions at s, `[B·n, act]`.
    current_noise: Vec<f32>,
    /// ε of the policy actions at s′, `[B·n, act]`.
    next_cql_noise: Vec<f32>,
    /// Each state repeated n times, `[B·n, obs]`.
    repeated_obs: Vec<f32>,
    /// Each next state repeated n times, `[B·n, obs]`.
    repeated_next_obs: Vec<f32>,
    /// The policy's actions at s and their log π, `[B·n, act]`, `[B·n]`.
    current: PolicySamples,
    /// The policy's actions at s′ and their log π, `[B·n, act]`, `[B·n]`.
    next_cql: PolicySamples,
    /// ã ~ π(·|s) of the actor loss, scored by the critics, `[B, act]`.
    actor: PolicySamples,
    /// a′ ~ π(·|s′) of the TD target, scored by the target critics, `[B·m, act]`.
    next: PolicySamples,
    bc_ws: PolicyWorkspace,
    critic_ws: EnsembleWorkspace,
    /// dL/d log π(a_data|s) of the cloning loss, `[B]`.
    d_data_log_probs: Vec<f32>,
    bc_grads: Vec<f32>,
    /// y, `[B]`.
    td_target: Vec<f32>,
    /// All critic rows `[B·(1 + 3n), obs + act]`: data actions, then uniform, π at s′, π at s.
    critic_input: Vec<f32>,
    /// Q of those rows, `[2, B·(1 + 3n)]`, and dL/dQ.
    q: Vec<f32>,
    d_q: Vec<f32>,
    /// One state's logits of the logsumexp, `[3n + 1]`.
    logits: Vec<f64>,
    critic_grads: Vec<f32>,
}

impl Scratch {
    fn new(actor: &TanhGaussianPolicy, critics: &EnsembleMlp) -> Self {
        Self {
            actor_noise: Vec::new(),
            next_noise: Vec::new(),
            random_actions: Vec::new(),
            current_noise: Vec::new(),
            next_cql_noise: Vec::new(),
            repeated_obs: Vec::new(),
            repeated_next_obs: Vec::new(),
            current: PolicySamples::new(actor, critics),
            next_cql: PolicySamples::new(actor, critics),
            actor: PolicySamples::new(actor, critics),
            next: PolicySamples::new(actor, critics),
            bc_ws: actor.workspace(1),
            critic_ws: critics.workspace(1),
            d_data_log_probs: Vec::new(),
            bc_grads: vec![0.0; actor.num_params()],
            td_target: Vec::new(),
            critic_input: Vec::new(),
            q: Vec::new(),
            d_q: Vec::new(),
            logits: Vec::new(),
            critic_grads: vec![0.0; critics.num_params()],
        }
    }
}

/// What the actor step computed.
struct ActorStep {
    loss: f64,
    mean_log_pi: f64,
    /// E[min_i Q_i(s, ã)].
    q_policy: f64,
}

/// What the critic step computed.
struct CriticStep {
    loss: f64,
    /// Mean over the two critics of their TD MSE.
    td_loss: f64,
    /// Each critic's regulariser E[logsumexp − Q(s, a_data)].
    cql_diff: [f64; NUM_CRITICS],
    /// E[Q_1(s, a_data)].
    q_data: f64,
    /// E[Q_1(s, a_uniform)].
    q_random: f64,
}

impl Cql {
    /// Builds actor and critics with fresh weights from `rng`, initialised as CORL does.
    pub fn new(
        config: CqlConfig,
        obs_dim: usize,
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let mut actor = TanhGaussianPolicy::new(obs_dim, &config.hidden, act_dim, rng)?
            .with_log_std_bounds(LOG_STD_MIN, LOG_STD_MAX)?;
        init_actor_output_layer(&mut actor, rng);
        let mut critics = EnsembleMlp::new(
            NUM_CRITICS,
            &layer_sizes(obs_dim + act_dim, &config.hidden, 1),
            rng,
        )?;
        init_critics(&mut critics, config.orthogonal_init, rng);
        let critic_targets = critics.clone();
        let temperature_adam = AdamConfig {
            lr: config.policy_lr,
            ..AdamConfig::default()
        };
        Ok(Self {
            critic_optimizer: Adam::with_lr(critics.num_params(), config.critic_lr),
            temperature: Temperature::new(act_dim, 0.0, temperature_adam),
            log_alpha_prime: INITIAL_LOG_ALPHA_PRIME,
            alpha_prime_optimizer: Adam::with_lr(1, config.critic_lr),
            scratch: Scratch::new(&actor, &critics),
            actor: GaussianActor::new(actor, config.policy_lr),
            critics,
            critic_targets,
            iterations: 0,
            obs_dim,
            act_dim,
            config,
            clock: PhaseClock::default(),
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &CqlConfig {
        &self.config
    }

    /// The entropy weight α of this step.
    fn alpha(&self) -> f32 {
        if self.config.automatic_entropy_tuning {
            self.temperature.alpha() * self.config.alpha_multiplier
        } else {
            self.config.alpha_multiplier
        }
    }

    /// The regulariser's scale: α′ with `lagrange`, else 1.
    fn alpha_prime(&self) -> f32 {
        if self.config.lagrange {
            self.log_alpha_prime.exp().clamp(0.0, ALPHA_PRIME_MAX)
        } else {
            1.0
        }
    }

    /// Rows of a′ per state in the TD target.
    fn next_samples_per_state(&self) -> usize {
        if self.config.max_target_backup {
            self.config.num_sampled_actions
        } else {
            1
        }
    }

    /// Draws every random number of one update, in a fixed order: the actor's ε, a′'s ε, the
    /// uniform actions, the ε of π at s, the ε of π at s′.
    fn draw_noise(&mut self, rows: usize, rng: &mut Rng) {
        let act = self.act_dim;
        let n = self.config.num_sampled_actions;
        let m = self.next_samples_per_state();
        let s = &mut self.scratch;
        fill_normal(&mut s.actor_noise, rows * act, None, rng);
        fill_normal(&mut s.next_noise, rows * m * act, None, rng);
        s.random_actions.resize(rows * n * act, 0.0);
        s.random_actions
            .iter_mut()
            .for_each(|a| *a = rng.random_range(-1.0..1.0));
        fill_normal(&mut s.current_noise, rows * n * act, None, rng);
        fill_normal(&mut s.next_cql_noise, rows * n * act, None, rng);
    }

    /// Fills the n-fold repeated states and next states of `batch`.
    fn repeat_states(&mut self, batch: &Batch) {
        let n = self.config.num_sampled_actions;
        let s = &mut self.scratch;
        repeat_rows(&batch.observations, self.obs_dim, n, &mut s.repeated_obs);
        repeat_rows(
            &batch.next_observations,
            self.obs_dim,
            n,
            &mut s.repeated_next_obs,
        );
    }

    /// The actor loss at the current parameters with the drawn ε, its gradient left in
    /// `scratch.actor_grads`: E[α·log π(ã|s) − min_i Q_i(s, ã)], or E[α·log π(ã|s) −
    /// log π(a|s)] during the first `bc_steps` updates.
    fn actor_loss_and_gradient(&mut self, batch: &Batch, alpha: f32) -> ActorStep {
        let b = batch.size;
        let actor = &self.actor.policy;
        let s = &mut self.scratch;
        let sampled = &mut s.actor;
        sampled.sample_and_score(actor, &self.critics, &batch.observations, b, &s.actor_noise);
        let mean_log_pi = mean(&sampled.log_probs);
        let q_policy = mean(&sampled.q_min);

        let cloning = self.iterations <= self.config.bc_steps;
        let loss = if cloning {
            let data_log_pis =
                actor.log_prob_of(&batch.observations, &batch.actions, b, &mut s.bc_ws);
            let mean_data_log_pi = mean(data_log_pis);
            s.d_data_log_probs.clear();
            s.d_data_log_probs.resize(b, -1.0 / b as f32);
            actor.backward_log_prob_of(&mut s.bc_ws, &s.d_data_log_probs, &mut s.bc_grads);
            sampled.zero_action_gradient();
            f64::from(alpha) * mean_log_pi - mean_data_log_pi
        } else {
            sampled.min_q_gradient(&self.critics, 1.0);
            f64::from(alpha) * mean_log_pi - q_policy
        };
        sampled.backward(actor, alpha);
        if cloning {
            for (g, bc) in sampled.grads.iter_mut().zip(&s.bc_grads) {
                *g += bc;
            }
        }
        ActorStep {
            loss,
            mean_log_pi,
            q_policy,
        }
    }

    /// y = r + γ·(1 − done)·V(s′) into `scratch.td_target`, with V(s′) = min_i Q̂_i(s′, a′)
    /// (the max of it over n draws of a′ with `max_target_backup`), minus α·log π(a′|s′) with
    /// `backup_entropy`; returns the mean V(s′).
    fn compute_td_target(&mut self, batch: &Batch, alpha: f32) -> f64 {
        let b = batch.size;
        let m = self.next_samples_per_state();
        let rows = b * m;
        let s = &mut self.scratch;
        let next_obs: &[f32] = if m == 1 {
            &batch.next_observations
        } else {
            &s.repeated_next_obs
        };
        let next = &mut s.next;
        next.sample_and_score(
            &self.actor.policy,
            &self.critic_targets,
            next_obs,
            rows,
            &s.next_noise,
        );
        s.td_target.resize(b, 0.0);
        let mut total = 0.0;
        for row in 0..b {
            let draws = &next.q_min[row * m..(row + 1) * m];
            let best = first_argmax(draws);
            let mut value = draws[best];
            if self.config.backup_entropy {
                value -= alpha * next.log_probs[row * m + best];
            }
            total += f64::from(value);
            s.td_target[row] =
                batch.rewards[row] + batch.not_done[row] * self.config.discount * value;
        }
        total / b as f64
    }

    /// The CQL sample actions of the current policy, at s and at s′, with their log π (data for
    /// the critic loss).
    fn sample_policy_actions(&mut self, rows: usize) {
        let (actor, s) = (&self.actor.policy, &mut self.scratch);
        s.current
            .sample(actor, &s.repeated_obs, rows, &s.current_noise);
        s.next_cql
            .sample(actor, &s.repeated_next_obs, rows, &s.next_cql_noise);
    }

    /// Fills `scratch.critic_input`: for each state its data action, then (group by group) the
    /// n uniform actions, the n policy actions at s′ and the n policy actions at s, all beside s.
    fn fill_critic_input(&mut self, batch: &Batch) {
        let (b, obs, act) = (batch.size, self.obs_dim, self.act_dim);
        let n = self.config.num_sampled_actions;
        let width = obs + act;
        let s = &mut self.scratch;
        s.critic_input.resize(b * (1 + 3 * n) * width, 0.0);
        let (data, sampled) = s.critic_input.split_at_mut(b * width);
        concat_columns(&batch.observations, obs, &batch.actions, act, b, data);
        let groups = [&s.random_actions, &s.next_cql.actions, &s.current.actions];
        for (group, actions) in sampled.chunks_exact_mut(b * n * width).zip(groups) {
            concat_columns(&s.repeated_obs, obs, actions, act, b * n, group);
        }
    }

    /// The critic loss Σ_i [E(Q_i(s, a) − y)² + α_CQL·α′·(E[logsumexp_i − Q_i(s, a)] − gap)]
    /// (the gap only with `lagrange`), for the TD target and sample actions already in
    /// `scratch`; its gradient is left in `scratch.critic_grads`.
    fn critic_loss_and_gradient(&mut self, batch: &Batch, alpha_prime: f32) -> CriticStep {
        let b = batch.size;
        let n = self.config.num_sampled_actions;
        let rows = b * (1 + 3 * n);
        self.fill_critic_input(batch);
        let s = &mut self.scratch;
        let q = self
            .critics
            .forward(&s.critic_input, rows, &mut s.critic_ws);
        s.q.clear();
        s.q.extend_from_slice(q);
        s.d_q.clear();
        s.d_q.resize(NUM_CRITICS * rows, 0.0);

        let temperature = f64::from(self.config.cql_temperature);
        let weight = f64::from(self.config.min_q_weight) * f64::from(alpha_prime);
        let log_uniform_density = self.act_dim as f64 * 0.5f64.ln();
        let importance_sample = self.config.importance_sample;
        let mut td_total = 0.0;
        let mut cql_diff = [0.0; NUM_CRITICS];
        for (critic, diff_mean) in cql_diff.iter_mut().enumerate() {
            let q = &s.q[critic * rows..(critic + 1) * rows];
            let d_q = &mut s.d_q[critic * rows..(critic + 1) * rows];
            let mut diff_total = 0.0;
            for row in 0..b {
                let q_data = f64::from(q[row]);
                let error = q_data - f64::from(s.td_target[row]);
                td_total += error * error / b as f64;
                s.logits.clear();
                for k in 0..n {
                    let i = row * n + k;
                    let (uniform, next, current) = (
                        f64::from(q[b + i]),
                        f64::from(q[b + b * n + i]),
                        f64::from(q[b + 2 * b * n + i]),
                    );
                    if importance_sample {
                        s.logits.extend([
                            uniform - log_uniform_density,
                            next - f64::from(s.next_cql.log_probs[i]),
                            current - f64::from(s.current.log_probs[i]),
                        ]);
                    } else {
                        s.logits.extend([uniform, next, current]);
                    }
                }
                if !importance_sample {
                    s.logits.push(q_data);
                }
                let logsumexp = tempered_logsumexp_and_softmax(&mut s.logits, temperature);
                diff_total += logsumexp - q_data;
                let scale = weight / b as f64;
                for k in 0..n {
                    let i = row * n + k;
                    d_q[b + i] = (scale * s.logits[3 * k]) as f32;
                    d_q[b + b * n + i] = (scale * s.logits[3 * k + 1]) as f32;
                    d_q[b + 2 * b * n + i] = (scale * s.logits[3 * k + 2]) as f32;
                }
                let data_softmax = if importance_sample {
                    0.0
                } else {
                    s.logits[3 * n]
                };
                d_q[row] = (2.0 * error / b as f64 + scale * (data_softmax - 1.0)) as f32;
            }
            *diff_mean = diff_total / b as f64;
        }
        self.critics
            .backward(&mut s.critic_ws, &s.d_q, &mut s.critic_grads);

        let gap = if self.config.lagrange {
            f64::from(self.config.target_action_gap)
        } else {
            0.0
        };
        let cql_loss: f64 = cql_diff.iter().map(|d| weight * (d - gap)).sum();
        CriticStep {
            loss: td_total + cql_loss,
            td_loss: td_total / NUM_CRITICS as f64,
            cql_diff,
            q_data: mean(&s.q[..b]),
            q_random: mean(&s.q[b..b + b * n]),
        }
    }

    /// One Adam step on α′'s loss −½·Σ_i α′·α_CQL·(diff_i − gap); returns the loss.
    fn update_alpha_prime(&mut self, cql_diff: &[f64; NUM_CRITICS]) -> f64 {
        let unclamped = self.log_alpha_prime.exp();
        let alpha_prime = f64::from(unclamped.clamp(0.0, ALPHA_PRIME_MAX));
        let gap = f64::from(self.config.target_action_gap);
        let excess: f64 = cql_diff.iter().map(|d| d - gap).sum();
        let weight = f64::from(self.config.min_q_weight);
        let loss = -0.5 * alpha_prime * weight * excess;
        let slope = if unclamped <= ALPHA_PRIME_MAX {
            loss as f32
        } else {
            0.0
        };
        let mut param = [self.log_alpha_prime];
        self.alpha_prime_optimizer.step(&mut param, &[slope]);
        self.log_alpha_prime = param[0];
        loss
    }
}

impl Algorithm for Cql {
    fn name(&self) -> &'static str {
        "cql"
    }

    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError> {
        self.iterations += 1;
        let b = batch.size;
        self.draw_noise(b, rng);
        self.clock.start();
        self.repeat_states(batch);
        let alpha = self.alpha();

        let actor = self.actor_loss_and_gradient(batch, alpha);
        self.clock.lap("actor");
        let target_q = self.compute_td_target(batch, alpha);
        self.clock.lap("target");
        self.sample_policy_actions(b * self.config.num_sampled_actions);
        self.clock.lap("sampled actions");
        let alpha_prime = self.alpha_prime();
        let critic = self.critic_loss_and_gradient(batch, alpha_prime);
        self.clock.lap("critics");

        let alpha_prime_loss = self
            .config
            .lagrange
            .then(|| self.update_alpha_prime(&critic.cql_diff));
        let alpha_loss = if self.config.automatic_entropy_tuning {
            f64::from(self.temperature.update(actor.mean_log_pi as f32))
        } else {
            0.0
        };
        self.clock.lap("temperature");
        self.actor.step(&self.scratch.actor.grads);
        self.critic_optimizer
            .step(self.critics.params_mut(), &self.scratch.critic_grads);
        self.clock.lap("Adam");
        if self
            .iterations
            .is_multiple_of(self.config.target_update_period)
        {
            soft_update_ensemble(&mut self.critic_targets, &self.critics, self.config.tau);
            self.clock.lap("soft update");
        }

        let mut metrics = Metrics::default();
        metrics.push("critic_loss", critic.loss);
        metrics.push("td_loss", critic.td_loss);
        metrics.push(
            "cql_diff",
            critic.cql_diff.iter().sum::<f64>() / NUM_CRITICS as f64,
        );
        metrics.push("q_data", critic.q_data);
        metrics.push("q_random", critic.q_random);
        metrics.push("target_q", target_q);
        metrics.push("actor_loss", actor.loss);
        metrics.push("q_policy", actor.q_policy);
        metrics.push("log_pi", actor.mean_log_pi);
        metrics.push("alpha", f64::from(alpha));
        metrics.push("alpha_loss", alpha_loss);
        if let Some(loss) = alpha_prime_loss {
            metrics.push("alpha_prime", f64::from(alpha_prime));
            metrics.push("alpha_prime_loss", loss);
        }
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        self.actor.mean_policy()
    }

    /// A sample of the tanh-Gaussian policy, its ε drawn from `rng`.
    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        self.actor.explore(observations, rows, rng, actions);
    }

    fn min_q(&self, observations: &[f32], actions: &[f32], rows: usize, out: &mut [f32]) {
        ensemble_min_q(
            &self.critics,
            observations,
            self.obs_dim,
            actions,
            self.act_dim,
            rows,
            out,
        );
    }

    fn tensors(&self) -> Vec<NamedTensor> {
        let critics = [
            NamedTensor::new("critics", self.critics.params()),
            NamedTensor::new("critics_target", self.critic_targets.params()),
            NamedTensor::new("critics_adam_m", self.critic_optimizer.first_moment()),
            NamedTensor::new("critics_adam_v", self.critic_optimizer.second_moment()),
        ];
        let temperature = temperature_tensors(&self.temperature);
        let adam = &self.alpha_prime_optimizer;
        let alpha_prime = [
            NamedTensor::new("log_alpha_prime", &[self.log_alpha_prime]),
            NamedTensor::new("log_alpha_prime_adam_m", adam.first_moment()),
            NamedTensor::new("log_alpha_prime_adam_v", adam.second_moment()),
        ];
        (self.actor.tensors().into_iter())
            .chain(critics)
            .chain(temperature)
            .chain(alpha_prime)
            .collect()
    }

    fn counters(&self) -> Vec<(String, u64)> {
        vec![
            ("iterations".to_string(), self.iterations),
            adam_counter("actor", &self.actor.optimizer),
            adam_counter("critics", &self.critic_optimizer),
            adam_counter("log_alpha", self.temperature.adam()),
            adam_counter("log_alpha_prime", &self.alpha_prime_optimizer),
        ]
    }

    fn phase_clock(&mut self) -> Option<&mut PhaseClock> {
        Some(&mut self.clock)
    }

    fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError> {
        let checkpoint = CheckpointReader::new(tensor, counter);
        self.actor.load(&checkpoint)?;
        self.critics.set_params(&checkpoint.tensor("critics")?)?;
        self.critic_targets
            .set_params(&checkpoint.tensor("critics_target")?)?;
        checkpoint.restore_adam("critics", &mut self.critic_optimizer)?;
        checkpoint.restore_temperature(&mut self.temperature)?;
        checkpoint.restore_adam("log_alpha_prime", &mut self.alpha_prime_optimizer)?;
        self.log_alpha_prime = checkpoint.scalar("log_alpha_prime")?;
        self.iterations = checkpoint.counter("iterations")?;
        Ok(())
    }
}

/// `T·log Σ_j exp(x_j / T)` of `logits`, which are overwritten by the softmax of `x / T`, the
/// derivative of that value w.r.t. each `x_j`.
fn tempered_logsumexp_and_softmax(logits: &mut [f64], temperature: f64) -> f64 {
    let max = logits
        .iter()
        .fold(f64::NEG_INFINITY, |m, &x| m.max(x / temperature));
    let mut sum = 0.0;
    for x in logits.iter_mut() {
        *x = (*x / temperature - max).exp();
        sum += *x;
    }
    logits.iter_mut().for_each(|x| *x /= sum);
    temperature * (max + sum.ln())
}

/// Index of the largest value, the first on ties (as `torch.max` on CPU).
fn first_argmax(values: &[f32]) -> usize {
    let mut best = 0;
    for (i, &v) in values.iter().enumerate().skip(1) {
        if v > values[best] {
            best = i;
        }
    }
    best
}

/// CORL's actor initialisation of the output layer: Xavier-uniform weights of gain 1e-2, zero
/// mean biases, and log σ biases at the folded `log_std_offset`.
fn init_actor_output_layer(actor: &mut TanhGaussianPolicy, rng: &mut Rng) {
    let act = actor.act_dim();
    let net = actor.network_mut();
    let last = net.num_layers() - 1;
    let (weight, bias) = net.layer_param_ranges(last);
    let fan_in = net.layer_sizes()[last];
    let params = net.params_mut();
    xavier_uniform(&mut params[weight], fan_in, 2 * act, LAST_LAYER_GAIN, rng);
    let bias = &mut params[bias];
    bias[..act].fill(0.0);
    bias[act..].fill(LOG_STD_OFFSET);
}

/// CORL's critic initialisation: with `orthogonal_init`, orthogonal hidden layers of gain √2
/// and an orthogonal last layer of gain 1e-2, biases zero; otherwise PyTorch's default hidden
/// layers and a Xavier-uniform last layer of gain 1e-2 with a zero bias.
fn init_critics(critics: &mut EnsembleMlp, orthogonal_init: bool, rng: &mut Rng) {
    let sizes = critics.layer_sizes().to_vec();
    let last = critics.num_layers() - 1;
    for member in 0..critics.num_members() {
        for layer in 0..=last {
            let (fan_in, fan_out) = (sizes[layer], sizes[layer + 1]);
            let (weight, bias) = critics.member_layer_param_ranges(member, layer);
            let params = critics.params_mut();
            let gain = if layer == last {
                LAST_LAYER_GAIN
            } else {
                std::f64::consts::SQRT_2
            };
            if orthogonal_init {
                orthogonal(&mut params[weight], fan_in, fan_out, gain, rng);
            } else if layer == last {
                xavier_uniform(&mut params[weight], fan_in, fan_out, gain, rng);
            } else {
                continue;
            }
            params[bias].fill(0.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OBS: usize = 3;
    const ACT: usize = 2;
    const N: usize = 3;

    fn small_config() -> CqlConfig {
        CqlConfig {
            hidden: vec![8, 8],
            num_sampled_actions: N,
            cql_temperature: 0.7,
            ..CqlConfig::default()
        }
    }

    fn agent(config: CqlConfig, seed: u64) -> Cql {
        Cql::new(config, OBS, ACT, &mut crate::rng::seeded(seed)).expect("agent builds")
    }

    fn random_batch(rows: usize, seed: u64) -> Batch {
        let mut rng = crate::rng::seeded(seed);
        let mut batch = Batch::new(rows, OBS, ACT);
        let mut fill = |values: &mut Vec<f32>, bound: f32| {
            values
                .iter_mut()
                .for_each(|x| *x = rng.random_range(-bound..bound));
        };
        fill(&mut batch.observations, 1.0);
        fill(&mut batch.actions, 0.9);
        fill(&mut batch.next_observations, 1.0);
        fill(&mut batch.rewards, 1.0);
        batch.not_done = (0..rows)
            .map(|r| if r % 4 == 0 { 0.0 } else { 1.0 })
            .collect();
        batch
    }

    fn row(values: &[f32], width: usize, i: usize) -> &[f32] {
        &values[i * width..(i + 1) * width]
    }

    /// Q of member `member` at `[s, a]`, by hand in f64 from the ensemble's parameters.
    fn member_q(critics: &EnsembleMlp, member: usize, s: &[f32], a: &[f32]) -> f64 {
        let mut x: Vec<f64> = s.iter().chain(a).map(|&v| f64::from(v)).collect();
        let sizes = critics.layer_sizes();
        let layers = critics.num_layers();
        for layer in 0..layers {
            let (weight, bias) = critics.member_layer_param_ranges(member, layer);
            let (weight, bias) = (&critics.params()[weight], &critics.params()[bias]);
            let out = sizes[layer + 1];
            let mut y: Vec<f64> = bias.iter().map(|&v| f64::from(v)).collect();
            for (i, xi) in x.iter().enumerate() {
                for (j, yj) in y.iter_mut().enumerate() {
                    *yj += xi * f64::from(weight[i * out + j]);
                }
            }
            if layer + 1 < layers {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            x = y;
        }
        x[0]
    }

    fn min_q_by_hand(critics: &EnsembleMlp, s: &[f32], a: &[f32]) -> f64 {
        member_q(critics, 0, s, a).min(member_q(critics, 1, s, a))
    }

    /// Draws one update's noise and computes its TD target and policy samples as `update`
    /// does, without stepping anything; returns α.
    fn prepare(cql: &mut Cql, batch: &Batch, seed: u64) -> f32 {
        cql.iterations += 1;
        cql.draw_noise(batch.size, &mut crate::rng::seeded(seed));
        cql.repeat_states(batch);
        let alpha = cql.alpha();
        cql.compute_td_target(batch, alpha);
        cql.sample_policy_actions(batch.size * cql.config.num_sampled_actions);
        alpha
    }

    /// The critic loss for the samples and TD target in `cql.scratch`, by hand.
    fn hand_critic_loss(cql: &Cql, batch: &Batch, alpha_prime: f64) -> f64 {
        let s = &cql.scratch;
        let b = batch.size;
        let n = cql.config.num_sampled_actions;
        let t = f64::from(cql.config.cql_temperature);
        let weight = f64::from(cql.config.min_q_weight) * alpha_prime;
        let gap = if cql.config.lagrange {
            f64::from(cql.config.target_action_gap)
        } else {
            0.0
        };
        let mut total = 0.0;
        for member in 0..NUM_CRITICS {
            for r in 0..b {
                let state = row(&batch.observations, OBS, r);
                let q = |a: &[f32]| member_q(&cql.critics, member, state, a);
                let q_data = q(row(&batch.actions, ACT, r));
                total += (q_data - f64::from(s.td_target[r])).powi(2) / b as f64;
                let mut logits = Vec::new();
                for k in 0..n {
                    let i = r * n + k;
                    let q_uniform = q(row(&s.random_actions, ACT, i));
                    let q_next = q(row(&s.next_cql.actions, ACT, i));
                    let q_current = q(row(&s.current.actions, ACT, i));
                    if cql.config.importance_sample {
                        logits.push(q_uniform - ACT as f64 * 0.5f64.ln());
                        logits.push(q_next - f64::from(s.next_cql.log_probs[i]));
                        logits.push(q_current - f64::from(s.current.log_probs[i]));
                    } else {
                        logits.extend([q_uniform, q_next, q_current]);
                    }
                }
                if !cql.config.importance_sample {
                    logits.push(q_data);
                }
                let logsumexp = t * logits.iter().map(|x| (x / t).exp()).sum::<f64>().ln();
                total += weight * (logsumexp - q_data) / b as f64;
            }
            total -= weight * gap;
        }
        total
    }

    /// The actor loss at the current parameters for the ε in `cql.scratch`, by hand.
    fn hand_actor_loss(cql: &Cql, batch: &Batch, alpha: f64, cloning: bool) -> f64 {
        let b = batch.size;
        let mut ws = cql.actor.policy.workspace(b);
        let (actions, log_pis) = cql.actor.policy.sample_with_noise(
            &batch.observations,
            b,
            &cql.scratch.actor_noise,
            &mut ws,
        );
        let (actions, log_pis) = (actions.to_vec(), log_pis.to_vec());
        let data_log_pis = cql
            .actor
            .policy
            .log_prob_of(&batch.observations, &batch.actions, b, &mut ws)
            .to_vec();
        (0..b)
            .map(|r| {
                let reward_term = if cloning {
                    f64::from(data_log_pis[r])
                } else {
                    let state = row(&batch.observations, OBS, r);
                    min_q_by_hand(&cql.critics, state, row(&actions, ACT, r))
                };
                alpha * f64::from(log_pis[r]) - reward_term
            })
            .sum::<f64>()
            / b as f64
    }

    fn assert_close(found: f64, expected: f64, tolerance: f64, what: &str) {
        assert!(
            (found - expected).abs() <= tolerance * (1.0 + expected.abs()),
            "{what}: found {found}, expected {expected}"
        );
    }

    #[test]
    fn tempered_logsumexp_is_t_log_sum_exp_and_leaves_its_softmax() {
        let mut logits = [1.0, 2.0, 3.0];
        let value = tempered_logsumexp_and_softmax(&mut logits, 0.5);
        let sum = 2f64.exp() + 4f64.exp() + 6f64.exp();
        assert!((value - 0.5 * sum.ln()).abs() < 1e-12);
        for (k, w) in logits.iter().enumerate() {
            let expected = (2.0 * (k + 1) as f64).exp() / sum;
            assert!(
                (w - expected).abs() < 1e-12,
                "softmax {k}: {w} vs {expected}"
            );
        }
        let mut large = [1000.0, 1000.0];
        let value = tempered_logsumexp_and_softmax(&mut large, 1.0);
        assert!((value - (1000.0 + 2f64.ln())).abs() < 1e-9, "no overflow");
    }

    #[test]
    fn policy_samples_repeat_each_state_n_times_in_a_row() {
        let mut cql = agent(small_config(), 1);
        let batch = random_batch(4, 2);
        prepare(&mut cql, &batch, 3);
        let s = &cql.scratch;
        let mut ws = cql.actor.policy.workspace(1);
        for r in 0..batch.size {
            for k in 0..N {
                let i = r * N + k;
                for (obs, noise, actions, log_pis) in [
                    (
                        &batch.observations,
                        &s.current_noise,
                        &s.current.actions,
                        &s.current.log_probs,
                    ),
                    (
                        &batch.next_observations,
                        &s.next_cql_noise,
                        &s.next_cql.actions,
                        &s.next_cql.log_probs,
                    ),
                ] {
                    let (a, lp) = cql.actor.policy.sample_with_noise(
                        row(obs, OBS, r),
                        1,
                        row(noise, ACT, i),
                        &mut ws,
                    );
                    assert_eq!(a, row(actions, ACT, i));
                    assert_eq!(lp[0], log_pis[i]);
                }
                assert!(
                    row(&s.random_actions, ACT, i)
                        .iter()
                        .all(|a| (-1.0..1.0).contains(a))
                );
            }
        }
    }

    #[test]
    fn critic_loss_matches_hand_computation_of_td_and_logsumexp_terms() {
        let cases = [
            (true, false, 1.0),
            (false, false, 1.0),
            (true, true, INITIAL_LOG_ALPHA_PRIME.exp()),
        ];
        for (importance_sample, lagrange, alpha_prime) in cases {
            let config = CqlConfig {
                importance_sample,
                lagrange,
                ..small_config()
            };
            let mut cql = agent(config, 4);
            let batch = random_batch(6, 5);
            prepare(&mut cql, &batch, 6);
            assert!((cql.alpha_prime() - alpha_prime).abs() < 1e-6);
            let step = cql.critic_loss_and_gradient(&batch, cql.alpha_prime());
            let expected = hand_critic_loss(&cql, &batch, f64::from(cql.alpha_prime()));
            assert_close(
                step.loss,
                expected,
                1e-5,
                &format!(
                    "critic loss, importance sampling {importance_sample}, lagrange {lagrange}"
                ),
            );
        }
    }

    #[test]
    fn critic_gradient_matches_finite_differences_with_fixed_samples() {
        for importance_sample in [true, false] {
            let config = CqlConfig {
                importance_sample,
                ..small_config()
            };
            let mut cql = agent(config, 7);
            let batch = random_batch(5, 8);
            prepare(&mut cql, &batch, 9);
            let alpha_prime = 1.7;
            cql.critic_loss_and_gradient(&batch, alpha_prime);
            let grads = cql.scratch.critic_grads.clone();
            let params = cql.critics.params().to_vec();
            // A small step, so that a ReLU of the 5 × (1 + 3n) rows rarely changes side; the
            // difference is divided by the step the f32 parameter really took.
            let eps = 1e-4f32;
            let mut checked = 0;
            for i in (0..params.len()).step_by(3) {
                let mut shifted = params.clone();
                shifted[i] = params[i] + eps;
                let hi = shifted[i];
                cql.critics.set_params(&shifted).expect("set");
                let up = hand_critic_loss(&cql, &batch, f64::from(alpha_prime));
                shifted[i] = params[i] - eps;
                let lo = shifted[i];
                cql.critics.set_params(&shifted).expect("set");
                let down = hand_critic_loss(&cql, &batch, f64::from(alpha_prime));
                let numeric = (up - down) / (f64::from(hi) - f64::from(lo));
                let analytic = f64::from(grads[i]);
                assert!(
                    (numeric - analytic).abs() <= 1e-6 + 1e-3 * analytic.abs(),
                    "importance sampling {importance_sample}, parameter {i}: numeric {numeric}, \
                     analytic {analytic}"
                );
                checked += 1;
            }
            cql.critics.set_params(&params).expect("restore");
            assert!(checked > 50);
        }
    }

    #[test]
    fn td_target_is_reward_plus_discounted_min_target_q_with_the_chosen_backup() {
        let cases = [(false, false), (true, false), (false, true), (true, true)];
        for (backup_entropy, max_target_backup) in cases {
            let config = CqlConfig {
                backup_entropy,
                max_target_backup,
                automatic_entropy_tuning: false,
                alpha_multiplier: 0.3,
                ..small_config()
            };
            let mut cql = agent(config, 10);
            // Targets unlike the critics, so the test sees which network the target uses.
            let scaled: Vec<f32> = cql.critics.params().iter().map(|w| 1.5 * w).collect();
            cql.critic_targets.set_params(&scaled).expect("set");
            let batch = random_batch(5, 11);
            let alpha = prepare(&mut cql, &batch, 12);
            assert_eq!(alpha, 0.3);
            let m = if max_target_backup { N } else { 1 };
            let s = &cql.scratch;
            let mut ws = cql.actor.policy.workspace(1);
            for r in 0..batch.size {
                let next_state = row(&batch.next_observations, OBS, r);
                let values: Vec<f64> = (0..m)
                    .map(|j| {
                        let noise = row(&s.next_noise, ACT, r * m + j);
                        let (a, lp) = cql
                            .actor
                            .policy
                            .sample_with_noise(next_state, 1, noise, &mut ws);
                        let v = min_q_by_hand(&cql.critic_targets, next_state, a);
                        let entropy = if backup_entropy {
                            f64::from(alpha) * f64::from(lp[0])
                        } else {
                            0.0
                        };
                        (v, entropy)
                    })
                    .map(|(v, entropy)| v - entropy)
                    .collect();
                let best = (0..m)
                    .map(|j| {
                        let a = row(&s.next.actions, ACT, r * m + j);
                        min_q_by_hand(&cql.critic_targets, next_state, a)
                    })
                    .enumerate()
                    .fold((0, f64::NEG_INFINITY), |(bi, bv), (j, v)| {
                        if v > bv { (j, v) } else { (bi, bv) }
                    })
                    .0;
                let expected = f64::from(batch.rewards[r])
                    + f64::from(batch.not_done[r]) * 0.99 * values[best];
                assert_close(
                    f64::from(s.td_target[r]),
                    expected,
                    1e-5,
                    &format!("row {r}, entropy {backup_entropy}, max {max_target_backup}"),
                );
            }
        }
    }

    #[test]
    fn actor_loss_and_gradient_match_hand_computation_and_finite_differences() {
        for cloning in [false, true] {
            let config = CqlConfig {
                bc_steps: if cloning { 5 } else { 0 },
                ..small_config()
            };
            let mut cql = agent(config, 13);
            // Critics with larger outputs than the 1e-2 initial last layer, so dQ/da matters.
            let scaled: Vec<f32> = cql.critics.params().iter().map(|w| 3.0 * w).collect();
            cql.critics.set_params(&scaled).expect("set");
            let batch = random_batch(6, 14);
            prepare(&mut cql, &batch, 15);
            let alpha = 0.4;
            let step = cql.actor_loss_and_gradient(&batch, alpha);
            let expected = hand_actor_loss(&cql, &batch, f64::from(alpha), cloning);
            assert_close(
                step.loss,
                expected,
                1e-5,
                &format!("actor loss, bc {cloning}"),
            );
            let grads = cql.scratch.actor.grads.clone();
            let params = cql.actor.policy.params().to_vec();
            let eps = 1e-3;
            for i in (0..params.len()).step_by(2) {
                let mut shifted = params.clone();
                shifted[i] = params[i] + eps;
                cql.actor.policy.params_mut().copy_from_slice(&shifted);
                let up = hand_actor_loss(&cql, &batch, f64::from(alpha), cloning);
                shifted[i] = params[i] - eps;
                cql.actor.policy.params_mut().copy_from_slice(&shifted);
                let down = hand_actor_loss(&cql, &batch, f64::from(alpha), cloning);
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let analytic = f64::from(grads[i]);
                assert!(
                    (numeric - analytic).abs() <= 2e-3 + 5e-2 * analytic.abs(),
                    "bc {cloning}, parameter {i}: numeric {numeric}, analytic {analytic}"
                );
            }
        }
    }

    #[test]
    fn lagrange_multiplier_rises_above_the_gap_and_falls_below_it() {
        for (gap, rises) in [(-1.0, true), (1e3, false)] {
            let config = CqlConfig {
                lagrange: true,
                target_action_gap: gap,
                ..small_config()
            };
            let mut cql = agent(config, 16);
            let metrics = cql
                .update(&random_batch(8, 17), &mut crate::rng::seeded(18))
                .expect("update");
            let alpha_prime = metrics.get("alpha_prime").expect("alpha_prime");
            assert!((alpha_prime - 1f64.exp()).abs() < 1e-5, "{alpha_prime}");
            let diff = metrics.get("cql_diff").expect("cql_diff");
            assert_eq!(diff > f64::from(gap), rises, "diff {diff}, gap {gap}");
            assert_eq!(cql.log_alpha_prime > INITIAL_LOG_ALPHA_PRIME, rises);
        }
        let mut plain = agent(small_config(), 16);
        let metrics = plain
            .update(&random_batch(8, 17), &mut crate::rng::seeded(18))
            .expect("update");
        assert!(metrics.get("alpha_prime").is_none());
        assert_eq!(plain.log_alpha_prime, INITIAL_LOG_ALPHA_PRIME);
    }

    #[test]
    fn initialisation_follows_corl() {
        let cql = agent(small_config(), 19);
        let critics = &cql.critics;
        let sizes = critics.layer_sizes().to_vec();
        for member in 0..NUM_CRITICS {
            for layer in 0..critics.num_layers() {
                let (weight, bias) = critics.member_layer_param_ranges(member, layer);
                assert!(critics.params()[bias].iter().all(|&b| b == 0.0));
                let (fan_in, fan_out) = (sizes[layer], sizes[layer + 1]);
                let w = &critics.params()[weight];
                let gain = if layer + 1 == critics.num_layers() {
                    LAST_LAYER_GAIN
                } else {
                    std::f64::consts::SQRT_2
                };
                // The vectors along the smaller dimension are orthogonal with norm `gain`.
                let (count, len) = (fan_in.min(fan_out), fan_in.max(fan_out));
                let at = |v: usize, e: usize| {
                    let (i, j) = if fan_out <= fan_in { (e, v) } else { (v, e) };
                    f64::from(w[i * fan_out + j])
                };
                for u in 0..count {
                    for v in 0..count {
                        let dot: f64 = (0..len).map(|e| at(u, e) * at(v, e)).sum();
                        let expected = if u == v { gain * gain } else { 0.0 };
                        assert!(
                            (dot - expected).abs() < 1e-5 * gain * gain,
                            "member {member} layer {layer}: <{u}, {v}> = {dot}"
                        );
                    }
                }
            }
        }
        assert_eq!(cql.critic_targets.params(), critics.params());

        let net = cql.actor.policy.network();
        let last = net.num_layers() - 1;
        let (weight, bias) = net.layer_param_ranges(last);
        let bound = (LAST_LAYER_GAIN * (6.0 / (8.0 + 2.0 * ACT as f64)).sqrt()) as f32;
        assert!(net.params()[weight].iter().all(|w| w.abs() <= bound));
        assert_eq!(
            &net.params()[bias],
            &[0.0, 0.0, LOG_STD_OFFSET, LOG_STD_OFFSET]
        );
        assert_eq!(
            cql.actor.policy.log_std_bounds(),
            (LOG_STD_MIN, LOG_STD_MAX)
        );
    }

    #[test]
    fn update_is_deterministic_under_seed() {
        let mut a = agent(small_config(), 20);
        let mut b = agent(small_config(), 20);
        let (mut rng_a, mut rng_b) = (crate::rng::seeded(21), crate::rng::seeded(21));
        for step in 0..4 {
            let batch = random_batch(8, 22 + step);
            let ma = a.update(&batch, &mut rng_a).expect("update");
            let mb = b.update(&batch, &mut rng_b).expect("update");
            assert_eq!(ma, mb);
        }
        assert_eq!(a.actor.policy.params(), b.actor.policy.params());
        assert_eq!(a.critics.params(), b.critics.params());
        assert_eq!(a.critic_targets.params(), b.critic_targets.params());
    }

    #[test]
    fn save_then_load_gives_identical_actions_and_training() {
        let config = CqlConfig {
            lagrange: true,
            ..small_config()
        };
        let mut trained = agent(config.clone(), 23);
        let mut rng = crate::rng::seeded(24);
        for step in 0..3 {
            trained
                .update(&random_batch(8, 25 + step), &mut rng)
                .expect("update");
        }
        let tensors = trained.tensors();
        let counters = trained.counters();
        let mut restored = agent(config, 99);
        restored
            .load(
                &|name| {
                    tensors
                        .iter()
                        .find(|t| t.name == name)
                        .map(|t| t.values.clone())
                },
                &|name| counters.iter().find(|(n, _)| n == name).map(|(_, v)| *v),
            )
            .expect("load");

        let obs = random_batch(10, 26).observations;
        let (mut a, mut b) = (vec![0.0; 10 * ACT], vec![0.0; 10 * ACT]);
        trained.policy().act(&obs, 10, &mut a);
        restored.policy().act(&obs, 10, &mut b);
        assert_eq!(a, b);
        let (mut qa, mut qb) = (vec![0.0; 10], vec![0.0; 10]);
        trained.min_q(&obs, &a, 10, &mut qa);
        restored.min_q(&obs, &b, 10, &mut qb);
        assert_eq!(qa, qb);

        let batch = random_batch(8, 27);
        let ma = trained
            .update(&batch, &mut crate::rng::seeded(28))
            .expect("update");
        let mb = restored
            .update(&batch, &mut crate::rng::seeded(28))
            .expect("update");
        assert_eq!(ma, mb);
        assert_eq!(trained.tensors(), restored.tensors());
        assert_eq!(trained.counters(), restored.counters());
    }

    #[test]
    fn loading_a_td3_checkpoint_is_a_clear_error() {
        let mut cql = agent(small_config(), 29);
        let err = cql
            .load(&|name| (name == "actor").then(Vec::new), &|_| Some(1))
            .unwrap_err();
        assert!(matches!(err, AlgoError::Network(_)), "{err}");
        let err = cql.load(&|_| None, &|_| Some(1)).unwrap_err();
        assert!(matches!(err, AlgoError::MissingTensor(ref n) if n == "actor"));
    }

    #[test]
    fn smoke_training_lowers_the_td_loss() {
        // Terminal transitions whose reward depends on the action: the critics can fit them.
        let config = CqlConfig {
            hidden: vec![32, 32],
            num_sampled_actions: 4,
            ..CqlConfig::default()
        };
        let mut cql = agent(config, 30);
        let mut batch = random_batch(64, 31);
        batch.not_done.fill(0.0);
        for r in 0..batch.size {
            batch.rewards[r] = 1.0 + batch.actions[r * ACT];
        }
        let mut rng = crate::rng::seeded(32);
        let mut td = Vec::new();
        for _ in 0..600 {
            let metrics = cql.update(&batch, &mut rng).expect("update");
            td.push(metrics.get("td_loss").expect("td_loss"));
            assert!(metrics.values().iter().all(|(_, v)| v.is_finite()));
        }
        let first: f64 = td[..20].iter().sum::<f64>() / 20.0;
        let last: f64 = td[td.len() - 20..].iter().sum::<f64>() / 20.0;
        assert!(last < 0.3 * first, "TD loss {first} -> {last}");
    }

    #[test]
    fn explore_samples_the_policy_from_the_rng() {
        let mut cql = agent(small_config(), 33);
        let obs = random_batch(50, 34).observations;
        let mut mean_action = vec![0.0; 50 * ACT];
        cql.policy().act(&obs, 50, &mut mean_action);
        let (mut a, mut b) = (vec![0.0; 50 * ACT], vec![0.0; 50 * ACT]);
        cql.explore(&obs, 50, &mut crate::rng::seeded(35), &mut a);
        cql.explore(&obs, 50, &mut crate::rng::seeded(35), &mut b);
        assert_eq!(a, b);
        assert_ne!(a, mean_action);
        assert!(a.iter().all(|x| x.abs() < 1.0));
    }

    #[test]
    fn config_rejects_values_no_run_can_use() {
        let bad = [
            CqlConfig {
                hidden: vec![],
                ..CqlConfig::default()
            },
            CqlConfig {
                policy_lr: 0.0,
                ..CqlConfig::default()
            },
            CqlConfig {
                num_sampled_actions: 0,
                ..CqlConfig::default()
            },
            CqlConfig {
                cql_temperature: 0.0,
                ..CqlConfig::default()
            },
            CqlConfig {
                min_q_weight: -1.0,
                ..CqlConfig::default()
            },
            CqlConfig {
                target_update_period: 0,
                ..CqlConfig::default()
            },
            CqlConfig {
                tau: 0.0,
                ..CqlConfig::default()
            },
        ];
        for config in bad {
            assert!(config.validate().is_err(), "{config:?}");
        }
        assert!(CqlConfig::default().validate().is_ok());
    }
}
