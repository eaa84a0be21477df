//! IQL and PIC-IQL: implicit Q-learning with an advantage-weighted actor, optionally pulled
//! toward the Peer-Influenced Constraint's a*.
//!
//! IQL: Kostrikov, Nair & Levine, "Offline Reinforcement Learning with Implicit Q-Learning",
//! ICLR 2022, arXiv:2110.06169 (reference code: CORL's `algorithms/offline/iql.py`). Three
//! losses, each on dataset pairs (s, a) only:
//!
//! - L_V = E[L₂^τ(Q̂(s, a) − V(s))] with L₂^τ(u) = |τ − 1(u < 0)|·u² and Q̂ = min(Q̂1, Q̂2),
//!   the Polyak target critics (Eq. 5);
//! - L_Q = E[(r + γ·(1 − done)·V(s′) − Q_i(s, a))²] for each of the twin critics (Eq. 6);
//! - L_π = E[w · bc(s, a)], w = min(exp(β·(Q̂(s, a) − V(s))), 100) (Eq. 7), where bc is
//!   −log π(a|s) of a Gaussian actor or ‖π(s) − a‖² (summed over action dimensions) of a
//!   deterministic one.
//!
//! PIC-IQL: "Efficient Offline RL via Peer-Influenced Constraint", Appendix F.3 — IQL with
//! δ·E‖μ(s) − a*‖ added to L_π, μ(s) being the actor's mean action and
//! a* = argmax over the PIC candidates of min(Q̂1, Q̂2)(s, a) (Eq. 6 of that paper). The paper
//! does not say which critics choose a*; we use the target critics Q̂, because they are the
//! critics IQL extracts its policy with (the advantage in w uses Q̂, not Q), so the actor is
//! pulled toward the candidate its own objective values most; TD3-based PIC-TD3 follows the same
//! rule with the critic its actor maximises. a* is chosen at the start of each step, from the
//! same snapshot of Q̂ as the advantage.
//!
//! As in CORL, one step runs: V(s′) for the TD target with V before its update; the V step
//! (its advantage Q̂ − V, with V before the step, is kept for the actor); the Q step on the mean
//! of the two critics' MSE; the Polyak update of Q̂; the actor step, whose learning rate follows
//! a cosine annealing over the run's total steps, or over a fixed length as CORL's over its
//! `max_timesteps` (`actor_lr_schedule_steps`). The Gaussian actor is CORL's and the IQL
//! authors': mean = tanh(MLP(s)), one learnable, state-independent log σ per action dimension,
//! no tanh squashing of samples; evaluation acts with the mean. Where the two references differ
//! we take the IQL authors' log σ range [−5, 2] (CORL clamps at −20). The deterministic actor is
//! CORL's `DeterministicPolicy` (`iql_deterministic: true`): π(s) = tanh(MLP(s)) trained by
//! E[w·‖π(s) − a‖²], with no log σ. CORL's optional actor dropout (used on Adroit) is not
//! implemented.

use std::f64::consts::PI;
use std::sync::Arc;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::common::{
    AStarSelection, ActorPolicy, CheckpointReader, CriticSet, critic_values, critics_min_q,
    fill_state_actions, layer_sizes, load_critics, min_over_critics,
};
use super::pic::{CandidateActions, PicConfig, PicWorkspace, every_critic_scoring, pic_term};
use super::{
    AlgoError, Algorithm, Metrics, NamedTensor, PhaseClock, Policy, add_clipped_gaussian_noise,
};
use crate::data::Batch;
use crate::nn::{Adam, Mlp, MlpWorkspace, OutputActivation, soft_update};
use crate::rng::Rng;

/// The smallest log σ of the Gaussian actor (IQL authors' code).
const LOG_STD_MIN: f32 = -5.0;
/// The largest log σ of the Gaussian actor (IQL authors' code and CORL).
const LOG_STD_MAX: f32 = 2.0;

/// Which actor IQL extracts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum IqlActor {
    /// N(tanh(MLP(s)), σ) with a learnable state-independent σ; bc = −log π(a|s) (IQL's paper,
    /// CORL's default `iql_deterministic = False`).
    #[default]
    Gaussian,
    /// π(s) = tanh(MLP(s)); bc = ‖π(s) − a‖² (CORL's `iql_deterministic = True`).
    Deterministic,
}

/// How the actor's learning rate changes over the run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LrSchedule {
    /// lr·(1 + cos(π·t/T))/2 after t of T actor steps (T: `actor_lr_schedule_steps`, else the
    /// run's steps), as CORL's `CosineAnnealingLR`.
    #[default]
    Cosine,
    /// The learning rate stays `actor_lr`.
    Constant,
}

/// Every knob of IQL and PIC-IQL, with CORL's IQL defaults (its Gym-MuJoCo settings).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IqlConfig {
    /// The Peer-Influenced Constraint (δ, K): `Some` for `pic-iql`, set from the algorithm's name
    /// and the run's shared `[pic]` section, not by presets.
    #[serde(skip)]
    pub pic: Option<PicConfig>,
    /// T, the actor steps over which the cosine schedule anneals the actor's learning rate:
    /// `actor_lr_schedule_steps` where set, else the run's `steps`; filled in by the run.
    #[serde(skip)]
    pub total_steps: u64,
    /// Hidden layer sizes of actor, value and critics (CORL: 256, 256).
    pub hidden: Vec<usize>,
    /// Actor learning rate at the start of the run (CORL `actor_lr`: 3e-4).
    pub actor_lr: f32,
    /// Critic learning rate (CORL `qf_lr`: 3e-4).
    pub q_lr: f32,
    /// Value-function learning rate (CORL `vf_lr`: 3e-4).
    pub v_lr: f32,
    /// γ, the discount (CORL: 0.99).
    pub discount: f32,
    /// Polyak rate of the target critics (CORL `tau`: 5e-3).
    pub tau: f32,
    /// τ, the expectile of L₂^τ (IQL Eq. 5; CORL `iql_tau`: 0.7 for Gym-MuJoCo).
    pub expectile: f32,
    /// β, the inverse temperature of the advantage weights (IQL Eq. 7; CORL `beta`: 3.0).
    pub beta: f32,
    /// Upper clip of the weights exp(β·A) (CORL `EXP_ADV_MAX`: 100).
    pub max_weight: f32,
    /// Gaussian or deterministic actor (CORL default: Gaussian).
    pub actor: IqlActor,
    /// The actor's learning-rate schedule (CORL: cosine annealing over `total_steps`).
    pub actor_lr_schedule: LrSchedule,
    /// T of the cosine schedule, fixed whatever the run's length: CORL anneals over its
    /// `max_timesteps` (1M), so a shorter run stops part-way down the cosine. Unset (the
    /// default), T is the run's `steps`, and a finished run cannot be extended
    /// (`train --resume --steps`) without changing its schedule.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actor_lr_schedule_steps: Option<u64>,
    /// σ of the Gaussian noise added to the mean action when a deterministic actor collects
    /// data (Table 4: 0.1); a Gaussian actor samples from N(μ(s), σ(s)²) instead.
    pub exploration_noise: f32,
}

impl Default for IqlConfig {
    fn default() -> Self {
        Self {
            pic: None,
            total_steps: 1_000_000,
            hidden: vec![256, 256],
            actor_lr: 3e-4,
            q_lr: 3e-4,
            v_lr: 3e-4,
            discount: 0.99,
            tau: 5e-3,
            expectile: 0.7,
            beta: 3.0,
            max_weight: 100.0,
            actor: IqlActor::Gaussian,
            actor_lr_schedule: LrSchedule::Cosine,
            actor_lr_schedule_steps: None,
            exploration_noise: 0.1,
        }
    }
}

impl IqlConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(AlgoError::InvalidConfig { field, value, rule })
        };
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(
                "iql.hidden",
                format!("{:?}", self.hidden),
                "non-empty, no zero size",
            );
        }
        for (field, lr) in [
            ("iql.actor_lr", self.actor_lr),
            ("iql.q_lr", self.q_lr),
            ("iql.v_lr", self.v_lr),
        ] {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(field, lr.to_string(), "> 0");
            }
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("iql.discount", self.discount.to_string(), "in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("iql.tau", self.tau.to_string(), "in (0, 1]");
        }
        if !(self.expectile > 0.0 && self.expectile < 1.0) {
            return bad("iql.expectile", self.expectile.to_string(), "in (0, 1)");
        }
        if !(self.beta >= 0.0 && self.beta.is_finite()) {
            return bad("iql.beta", self.beta.to_string(), ">= 0");
        }
        if !(self.max_weight > 0.0 && self.max_weight.is_finite()) {
            return bad("iql.max_weight", self.max_weight.to_string(), "> 0");
        }
        if self.actor_lr_schedule_steps == Some(0) {
            return bad("iql.actor_lr_schedule_steps", "0".into(), ">= 1");
        }
        if self.total_steps == 0 {
            return bad("steps", "0".into(), ">= 1");
        }
        if let Some(pic) = &self.pic {
            pic.validate()?;
        }
        Ok(())
    }
}

/// Buffers reused by every update, sized for one batch.
struct Scratch {
    actor: MlpWorkspace,
    value: MlpWorkspace,
    critics: Vec<MlpWorkspace>,
    critic_targets: Vec<MlpWorkspace>,
    pic: PicWorkspace,
    /// The critics that score PIC candidates this step (see `pic.aggregation`).
    scoring_critics: Vec<usize>,
    /// `[s, a]` rows of the batch, `[batch, obs_dim + act_dim]`.
    state_actions: Vec<f32>,
    /// y = r + γ·(1 − done)·V(s′), `[batch]`.
    q_target: Vec<f32>,
    /// Q̂(s, a) − V(s), V before its step, `[batch]`.
    advantage: Vec<f32>,
    /// w = min(exp(β·A), max_weight), `[batch]`.
    weights: Vec<f32>,
    /// dL/dV(s), `[batch]`.
    d_output: Vec<f32>,
    /// Q_i(s, a) of each critic, `[critics][batch]`.
    critic_q: Vec<Vec<f32>>,
    /// dL/dQ_i of each critic, `[critics][batch]`.
    critic_d_output: Vec<Vec<f32>>,
    /// μ(s), the actor's mean action, `[batch, act_dim]`.
    mean: Vec<f32>,
    /// dL/dμ(s), `[batch, act_dim]`.
    d_mean: Vec<f32>,
    /// dL/dμ(s) of the PIC term alone.
    d_pic: Vec<f32>,
    /// dL/d(log σ parameter), `[act_dim]`.
    d_log_std: Vec<f32>,
    actor_grads: Vec<f32>,
    value_grads: Vec<f32>,
    /// dL/dθ_i of each critic.
    critic_grads: Vec<Vec<f32>>,
}

/// The Gaussian actor's learnable log σ (before clamping) and its optimiser.
struct LogStd {
    values: Vec<f32>,
    optimizer: Adam,
}

/// IQL with an optional Peer-Influenced Constraint on the actor.
pub struct Iql {
    config: IqlConfig,
    obs_dim: usize,
    act_dim: usize,
    /// μ(s) = tanh(MLP(s)): the deterministic actor, or the Gaussian actor's mean.
    actor: Mlp,
    /// `Some` for the Gaussian actor.
    log_std: Option<LogStd>,
    value: Mlp,
    /// Q1, Q2.
    critics: Vec<Mlp>,
    /// Q̂1, Q̂2.
    critic_targets: Vec<Mlp>,
    actor_optimizer: Adam,
    value_optimizer: Adam,
    critic_optimizers: Vec<Adam>,
    candidates: Option<Arc<CandidateActions>>,
    /// Updates so far (CORL's `total_it`).
    iterations: u64,
    scratch: Scratch,
    clock: PhaseClock,
}

impl Iql {
    /// Builds the networks with fresh weights from `rng` (log σ starts at 0, as in CORL).
    /// PIC-IQL needs `candidates` to train; without them it can still act and be restored.
    pub fn new(
        config: IqlConfig,
        obs_dim: usize,
        act_dim: usize,
        candidates: Option<Arc<CandidateActions>>,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let actor = Mlp::new(
            &layer_sizes(obs_dim, &config.hidden, act_dim),
            OutputActivation::Tanh,
            rng,
        )?;
        let value = Mlp::new(
            &layer_sizes(obs_dim, &config.hidden, 1),
            OutputActivation::Identity,
            rng,
        )?;
        let critic_sizes = layer_sizes(obs_dim + act_dim, &config.hidden, 1);
        let critics = (0..2)
            .map(|_| Mlp::new(&critic_sizes, OutputActivation::Identity, rng))
            .collect::<Result<Vec<_>, _>>()?;
        let adam = |lr: f32, n: usize| Adam::with_lr(n, lr);
        let log_std = match config.actor {
            IqlActor::Gaussian => Some(LogStd {
                values: vec![0.0; act_dim],
                optimizer: adam(config.actor_lr, act_dim),
            }),
            IqlActor::Deterministic => None,
        };
        let scratch = Scratch {
            actor: actor.workspace(1),
            value: value.workspace(1),
            critics: critics.iter().map(|c| c.workspace(1)).collect(),
            critic_targets: critics.iter().map(|c| c.workspace(1)).collect(),
            pic: PicWorkspace::default(),
            scoring_critics: (0..critics.len()).collect(),
            state_actions: Vec::new(),
            q_target: Vec::new(),
            advantage: Vec::new(),
            weights: Vec::new(),
            d_output: Vec::new(),
            mean: Vec::new(),
            d_mean: Vec::new(),
            d_pic: Vec::new(),
            d_log_std: vec![0.0; act_dim],
            actor_grads: vec![0.0; actor.num_params()],
            value_grads: vec![0.0; value.num_params()],
            critic_q: vec![Vec::new(); critics.len()],
            critic_d_output: vec![Vec::new(); critics.len()],
            critic_grads: critics.iter().map(|c| vec![0.0; c.num_params()]).collect(),
        };
        Ok(Self {
            obs_dim,
            act_dim,
            actor_optimizer: adam(config.actor_lr, actor.num_params()),
            value_optimizer: adam(config.v_lr, value.num_params()),
            critic_optimizers: critics
                .iter()
                .map(|c| adam(config.q_lr, c.num_params()))
                .collect(),
            critic_targets: critics.clone(),
            actor,
            log_std,
            value,
            critics,
            candidates,
            iterations: 0,
            scratch,
            config,
            clock: PhaseClock::default(),
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &IqlConfig {
        &self.config
    }

    /// a* = argmax over A′(s) of min(Q̂1, Q̂2)(s, a), without gradient (PIC paper Eq. 6, with
    /// the target critics IQL extracts its policy with).
    fn select_a_star(&mut self, batch: &Batch, candidates: &CandidateActions) {
        let aggregation = self
            .config
            .pic
            .as_ref()
            .map_or_else(Default::default, |p| p.aggregation);
        AStarSelection {
            critics: &self.critic_targets,
            critic_ws: &mut self.scratch.critic_targets,
            aggregation,
            scoring_critics: &self.scratch.scoring_critics,
            obs_dim: self.obs_dim,
            pic: &mut self.scratch.pic,
        }
        .select(batch, candidates);
    }

    /// y = r + γ·(1 − done)·V(s′) with V as it stands before this step's V update (Eq. 6).
    fn compute_q_target(&mut self, batch: &Batch) {
        let s = &mut self.scratch;
        let v_next = self
            .value
            .forward(&batch.next_observations, batch.size, &mut s.value);
        s.q_target.clear();
        s.q_target.extend(
            v_next
                .iter()
                .zip(&batch.rewards)
                .zip(&batch.not_done)
                .map(|((&v, &r), &not_done)| r + self.config.discount * not_done * v),
        );
    }

    /// One Adam step on V with the expectile loss toward Q̂(s, a) (Eq. 5), and one on each
    /// critic for L_Q = mean over the two critics of their MSE to y (Eq. 6; CORL averages the
    /// two MSEs). Neither waits on the other: y holds V(s′) from before V's step, and L_V reads
    /// the target critics alone, so V's update runs beside the critics' gradients, each on its
    /// own buffers. Keeps the advantage Q̂(s, a) − V(s), with V before its step, for the actor.
    /// Returns ((L_V, mean V(s)), (L_Q, mean Q(s, a))), the loss summed in critic order.
    fn update_value_and_critics(&mut self, batch: &Batch) -> ((f64, f64), (f64, f64)) {
        let b = batch.size;
        let Scratch {
            state_actions,
            q_target,
            advantage,
            d_output,
            value: value_ws,
            value_grads,
            critic_targets: target_ws,
            critics: critic_ws,
            critic_q,
            critic_d_output,
            critic_grads,
            ..
        } = &mut self.scratch;
        fill_state_actions(
            &batch.observations,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            b,
            state_actions,
        );
        let (value, value_optimizer) = (&mut self.value, &mut self.value_optimizer);
        let (critics, critic_targets) = (&mut self.critics, &self.critic_targets);
        let (state_actions, q_target) = (&*state_actions, &*q_target);
        let expectile = self.config.expectile;
        let num_critics = critics.len();
        let (value_step, ()) = rayon::join(
            || {
                advantage.resize(b, 0.0);
                min_over_critics(critic_targets, target_ws, state_actions, b, advantage);
                let v = value.forward(&batch.observations, b, value_ws);
                let v_mean = v.iter().map(|&x| f64::from(x)).sum::<f64>() / b as f64;
                for (u, &vi) in advantage.iter_mut().zip(v) {
                    *u -= vi;
                }
                d_output.resize(b, 0.0);
                let loss = expectile_loss(advantage, expectile, d_output);
                // u = Q̂ − V, so dL/dV = −dL/du.
                for d in d_output.iter_mut() {
                    *d = -*d;
                }
                value.backward(value_ws, d_output, value_grads, None);
                value_optimizer.step(value.params_mut(), value_grads);
                (loss, v_mean)
            },
            || {
                critics
                    .par_iter_mut()
                    .zip(critic_ws.par_iter_mut())
                    .zip(critic_q.par_iter_mut())
                    .zip(critic_d_output.par_iter_mut())
                    .zip(critic_grads.par_iter_mut())
                    .for_each(|((((critic, ws), q_values), d_output), grads)| {
                        let q = critic.forward(state_actions, b, ws);
                        q_values.clear();
                        q_values.extend_from_slice(q);
                        d_output.clear();
                        d_output.extend(
                            q.iter()
                                .zip(q_target)
                                .map(|(&qi, &y)| 2.0 * (qi - y) / (b * num_critics) as f32),
                        );
                        critic.backward(ws, d_output, grads, None);
                    });
            },
        );
        self.clock.lap("value and critics");
        let mut loss = 0.0f64;
        let mut q_sum = 0.0f64;
        for q in critic_q.iter() {
            for (&qi, &y) in q.iter().zip(q_target) {
                let error = qi - y;
                loss += f64::from(error * error) / (b * num_critics) as f64;
                q_sum += f64::from(qi);
            }
        }
        for ((critic, optimizer), grads) in critics
            .iter_mut()
            .zip(self.critic_optimizers.iter_mut())
            .zip(critic_grads.iter())
        {
            optimizer.step(critic.params_mut(), grads);
        }
        self.clock.lap("Adam");
        (value_step, (loss, q_sum / (b * num_critics) as f64))
    }

    /// Q̂_i ← τ·Q_i + (1 − τ)·Q̂_i.
    fn soft_update_targets(&mut self) {
        for (target, critic) in self.critic_targets.iter_mut().zip(&self.critics) {
            soft_update(target, critic, self.config.tau);
        }
    }

    /// The actor's learning rate for its next step.
    fn actor_lr(&self) -> f32 {
        match self.config.actor_lr_schedule {
            LrSchedule::Constant => self.config.actor_lr,
            LrSchedule::Cosine => cosine_lr(
                self.config.actor_lr,
                self.actor_optimizer.step_count(),
                self.config.total_steps,
            ),
        }
    }

    /// L_π = E[w·bc(s, a)] (Eq. 7), plus δ·E‖μ(s) − a*‖ for PIC-IQL; one Adam step on the actor
    /// (and log σ) at the scheduled learning rate.
    fn update_actor(&mut self, batch: &Batch, metrics: &mut Metrics) {
        let lr = self.actor_lr();
        let (weighted_bc, pic_loss) = self.actor_loss_and_gradients(batch);
        self.clock.lap("actor");
        self.actor_optimizer.set_lr(lr);
        self.actor_optimizer
            .step(self.actor.params_mut(), &self.scratch.actor_grads);
        if let Some(log_std) = &mut self.log_std {
            log_std.optimizer.set_lr(lr);
            log_std
                .optimizer
                .step(&mut log_std.values, &self.scratch.d_log_std);
            let mean_log_std = log_std
                .values
                .iter()
                .map(|&l| f64::from(l.clamp(LOG_STD_MIN, LOG_STD_MAX)))
                .sum::<f64>()
                / self.act_dim as f64;
            metrics.push("log_std", mean_log_std);
        }
        self.clock.lap("Adam");
        let s = &self.scratch;
        let b = batch.size as f64;
        metrics.push("actor_loss", weighted_bc + pic_loss.unwrap_or(0.0));
        metrics.push("bc_loss", weighted_bc);
        metrics.push(
            "weight_mean",
            s.weights.iter().map(|&w| f64::from(w)).sum::<f64>() / b,
        );
        metrics.push(
            "weight_clipped_share",
            s.weights
                .iter()
                .filter(|&&w| w >= self.config.max_weight)
                .count() as f64
                / b,
        );
        metrics.push("actor_lr", f64::from(lr));
        if let Some(pic_loss) = pic_loss {
            metrics.push("pic_loss", pic_loss);
            s.pic.push_metrics(metrics);
        }
    }

    /// The actor loss at the current parameters from the advantage in the scratch (and a*
    /// for PIC-IQL); leaves dL/dθ_actor in `actor_grads` and dL/d(log σ) in `d_log_std`.
    /// Returns (E[w·bc], the PIC term if PIC is on).
    fn actor_loss_and_gradients(&mut self, batch: &Batch) -> (f64, Option<f64>) {
        let (b, act_dim) = (batch.size, self.act_dim);
        let s = &mut self.scratch;
        s.weights.resize(b, 0.0);
        advantage_weights(
            &s.advantage,
            self.config.beta,
            self.config.max_weight,
            &mut s.weights,
        );
        let mean = self.actor.forward(&batch.observations, b, &mut s.actor);
        s.mean.clear();
        s.mean.extend_from_slice(mean);
        s.d_mean.resize(b * act_dim, 0.0);
        let weighted_bc = match &self.log_std {
            Some(log_std) => gaussian_nll(
                &s.mean,
                &batch.actions,
                &log_std.values,
                &s.weights,
                &mut s.d_mean,
                &mut s.d_log_std,
            ),
            None => squared_error(&s.mean, &batch.actions, act_dim, &s.weights, &mut s.d_mean),
        };
        let pic_loss = self.config.pic.as_ref().map(|pic| {
            s.d_pic.resize(b * act_dim, 0.0);
            let term = pic_term(&s.mean, s.pic.a_star(), act_dim, pic, &mut s.d_pic);
            for (d, p) in s.d_mean.iter_mut().zip(&s.d_pic) {
                *d += p;
            }
            f64::from(term)
        });
        self.actor
            .backward(&mut s.actor, &s.d_mean, &mut s.actor_grads, None);
        (weighted_bc, pic_loss)
    }
}

impl Iql {
    fn critic_set(&self) -> CriticSet<'_> {
        CriticSet {
            critics: &self.critics,
            targets: &self.critic_targets,
            optimizers: &self.critic_optimizers,
        }
    }
}

impl Algorithm for Iql {
    fn name(&self) -> &'static str {
        if self.config.pic.is_some() {
            "pic-iql"
        } else {
            "iql"
        }
    }

    /// One IQL step in CORL's order (V, Q, target, actor), with a* chosen first for PIC-IQL.
    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError> {
        self.iterations += 1;
        let mut metrics = Metrics::default();
        self.clock.start();

        // PIC: candidates from peer states, a* by min(Q̂1, Q̂2), before the critics move.
        if let Some(pic) = &self.config.pic {
            let candidates = self.candidates.clone().ok_or(AlgoError::MissingPeerIndex)?;
            let chosen = &mut self.scratch.scoring_critics;
            pic.aggregation
                .scoring_critics(self.critic_targets.len(), rng, chosen);
            self.select_a_star(batch, &candidates);
            self.clock.lap("a* selection");
        }

        // y = r + γ(1 − done)V(s′), from V before its step (CORL's `next_v`).
        self.compute_q_target(batch);
        self.clock.lap("target");

        // L_V: expectile regression of V toward Q̂(s, a), keeping A = Q̂ − V for the actor;
        // L_Q: both critics toward y; then Q̂ ← τQ + (1 − τ)Q̂.
        let ((value_loss, v_mean), (q_loss, q_mean)) = self.update_value_and_critics(batch);
        metrics.push("value_loss", value_loss);
        metrics.push("v_data", v_mean);
        let advantage = &self.scratch.advantage;
        metrics.push(
            "advantage",
            advantage.iter().map(|&a| f64::from(a)).sum::<f64>() / batch.size as f64,
        );
        metrics.push("q_loss", q_loss);
        metrics.push("q_data", q_mean);
        self.soft_update_targets();
        self.clock.lap("soft update");

        // L_π: advantage-weighted behaviour cloning (+ δ·E‖μ(s) − a*‖ for PIC-IQL).
        self.update_actor(batch, &mut metrics);
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(ActorPolicy {
            actor: self.actor.clone(),
        })
    }

    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        let mut workspace = self.actor.workspace(rows);
        actions.copy_from_slice(self.actor.forward(observations, rows, &mut workspace));
        match &self.log_std {
            Some(log_std) => {
                for row in actions.chunks_exact_mut(self.act_dim) {
                    for (a, &raw) in row.iter_mut().zip(&log_std.values) {
                        let sigma = raw.clamp(LOG_STD_MIN, LOG_STD_MAX).exp();
                        add_clipped_gaussian_noise(std::slice::from_mut(a), sigma, rng);
                    }
                }
            }
            None => add_clipped_gaussian_noise(actions, self.config.exploration_noise, rng),
        }
    }

    fn a_star_rows(&mut self, batch: &Batch) -> Option<Vec<u32>> {
        self.config.pic.as_ref()?;
        let candidates = self.candidates.clone()?;
        let drawn =
            every_critic_scoring(&mut self.scratch.scoring_critics, self.critic_targets.len());
        self.select_a_star(batch, &candidates);
        self.scratch.scoring_critics = drawn;
        Some(self.scratch.pic.a_star_rows().to_vec())
    }

    fn critic_values(
        &self,
        observations: &[f32],
        actions: &[f32],
        rows: usize,
    ) -> Option<Vec<f32>> {
        Some(critic_values(
            &self.critics,
            observations,
            self.obs_dim,
            actions,
            self.act_dim,
            rows,
        ))
    }

    fn min_q(&self, observations: &[f32], actions: &[f32], rows: usize, out: &mut [f32]) {
        critics_min_q(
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
        let mut tensors = vec![
            NamedTensor::new("actor", self.actor.params()),
            NamedTensor::new("actor_adam_m", self.actor_optimizer.first_moment()),
            NamedTensor::new("actor_adam_v", self.actor_optimizer.second_moment()),
            NamedTensor::new("value", self.value.params()),
            NamedTensor::new("value_adam_m", self.value_optimizer.first_moment()),
            NamedTensor::new("value_adam_v", self.value_optimizer.second_moment()),
        ];
        if let Some(log_std) = &self.log_std {
            tensors.push(NamedTensor::new("actor_log_std", &log_std.values));
            tensors.push(NamedTensor::new(
                "actor_log_std_adam_m",
                log_std.optimizer.first_moment(),
            ));
            tensors.push(NamedTensor::new(
                "actor_log_std_adam_v",
                log_std.optimizer.second_moment(),
            ));
        }
        self.critic_set().push_tensors(&mut tensors);
        tensors
    }

    fn counters(&self) -> Vec<(String, u64)> {
        let mut counters = vec![
            ("iterations".to_string(), self.iterations),
            (
                "actor_adam_t".to_string(),
                self.actor_optimizer.step_count(),
            ),
            (
                "value_adam_t".to_string(),
                self.value_optimizer.step_count(),
            ),
        ];
        if let Some(log_std) = &self.log_std {
            counters.push((
                "actor_log_std_adam_t".to_string(),
                log_std.optimizer.step_count(),
            ));
        }
        self.critic_set().push_counters(&mut counters);
        counters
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
        self.actor.set_params(&checkpoint.tensor("actor")?)?;
        checkpoint.restore_adam("actor", &mut self.actor_optimizer)?;
        self.value.set_params(&checkpoint.tensor("value")?)?;
        checkpoint.restore_adam("value", &mut self.value_optimizer)?;
        if let Some(log_std) = &mut self.log_std {
            let values = checkpoint.tensor("actor_log_std")?;
            if values.len() != log_std.values.len() {
                return Err(crate::nn::NnError::ParamLength {
                    expected: log_std.values.len(),
                    got: values.len(),
                }
                .into());
            }
            checkpoint.restore_adam("actor_log_std", &mut log_std.optimizer)?;
            log_std.values = values;
        }
        load_critics(
            &checkpoint,
            &mut self.critics,
            &mut self.critic_targets,
            &mut self.critic_optimizers,
        )?;
        self.iterations = checkpoint.counter("iterations")?;
        Ok(())
    }
}

/// mean over rows of L₂^τ(u) = |τ − 1(u < 0)|·u² (IQL Eq. 5); writes dL/du into `d_u`.
fn expectile_loss(u: &[f32], expectile: f32, d_u: &mut [f32]) -> f64 {
    let n = u.len() as f32;
    let mut total = 0.0f64;
    for (d, &ui) in d_u.iter_mut().zip(u) {
        let weight = if ui < 0.0 { 1.0 - expectile } else { expectile };
        total += f64::from(weight * ui * ui);
        *d = 2.0 * weight * ui / n;
    }
    total / f64::from(n)
}

/// w = min(exp(β·A), max_weight) (IQL Eq. 7 with CORL's clip), without gradient.
fn advantage_weights(advantage: &[f32], beta: f32, max_weight: f32, weights: &mut [f32]) {
    for (w, &a) in weights.iter_mut().zip(advantage) {
        *w = (beta * a).exp().min(max_weight);
    }
}

/// E_b[w_b·(−log N(a_b | μ_b, σ))] with log σ = clamp(`raw_log_std`, −5, 2), the log-density
/// summed over action dimensions. Writes dL/dμ (`[batch, act_dim]`, 1/batch included) and
/// dL/d(raw log σ) (`[act_dim]`, zero where the clamp is active).
fn gaussian_nll(
    mean: &[f32],
    actions: &[f32],
    raw_log_std: &[f32],
    weights: &[f32],
    d_mean: &mut [f32],
    d_log_std: &mut [f32],
) -> f64 {
    let act_dim = raw_log_std.len();
    let batch = weights.len();
    let half_log_two_pi = 0.5 * (2.0 * PI).ln();
    d_log_std.fill(0.0);
    let mut total = 0.0f64;
    for (row, &w) in weights.iter().enumerate() {
        let range = row * act_dim..(row + 1) * act_dim;
        let scale = w / batch as f32;
        for (j, ((d, &mu), &a)) in d_mean[range.clone()]
            .iter_mut()
            .zip(&mean[range.clone()])
            .zip(&actions[range])
            .enumerate()
        {
            let log_std = raw_log_std[j].clamp(LOG_STD_MIN, LOG_STD_MAX);
            let inv_var = (-2.0 * log_std).exp();
            let z2 = (a - mu) * (a - mu) * inv_var;
            total += f64::from(w) * (0.5 * f64::from(z2) + f64::from(log_std) + half_log_two_pi);
            *d = scale * (mu - a) * inv_var;
            d_log_std[j] += scale * (1.0 - z2);
        }
    }
    for (d, &raw) in d_log_std.iter_mut().zip(raw_log_std) {
        if !(LOG_STD_MIN..=LOG_STD_MAX).contains(&raw) {
            *d = 0.0;
        }
    }
    total / batch as f64
}

/// E_b[w_b·‖μ_b − a_b‖²], the squared error summed over action dimensions as CORL does;
/// writes dL/dμ (1/batch included).
fn squared_error(
    mean: &[f32],
    actions: &[f32],
    act_dim: usize,
    weights: &[f32],
    d_mean: &mut [f32],
) -> f64 {
    let batch = weights.len();
    let mut total = 0.0f64;
    for (row, &w) in weights.iter().enumerate() {
        let range = row * act_dim..(row + 1) * act_dim;
        let scale = w / batch as f32;
        for ((d, &mu), &a) in d_mean[range.clone()]
            .iter_mut()
            .zip(&mean[range.clone()])
            .zip(&actions[range])
        {
            total += f64::from(w * (mu - a) * (mu - a));
            *d = 2.0 * scale * (mu - a);
        }
    }
    total / batch as f64
}

/// lr·(1 + cos(π·t/T))/2, held at 0 once t reaches T (torch's closed form would rise again).
fn cosine_lr(lr: f32, step: u64, total_steps: u64) -> f32 {
    let progress = step.min(total_steps) as f64 / total_steps.max(1) as f64;
    (f64::from(lr) * 0.5 * (1.0 + (PI * progress).cos())) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::fixtures;
    use rand::Rng as _;

    const OBS: usize = 3;
    const ACT: usize = 2;
    const ROWS: usize = 40;

    fn small_config(actor: IqlActor, pic: bool) -> IqlConfig {
        IqlConfig {
            hidden: vec![16, 16],
            actor,
            pic: pic.then(|| PicConfig {
                k: 3,
                ..PicConfig::default()
            }),
            total_steps: 1000,
            ..IqlConfig::default()
        }
    }

    /// A random dataset of `n` rows, as (observations, actions).
    fn random_rows(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        fixtures::random_rows(n, OBS, ACT, 0.9, seed)
    }

    fn candidates() -> Arc<CandidateActions> {
        fixtures::candidates(&random_rows(ROWS, 1), OBS, ACT, 3)
    }

    /// The batch of rows `rows` of the `random_rows(ROWS, 1)` dataset; every fifth is terminal.
    fn batch(rows: &[usize]) -> Batch {
        fixtures::batch_of_rows(
            &random_rows(ROWS, 1),
            OBS,
            ACT,
            rows,
            |x| 0.5 - x,
            |r| (r % 3) as f32 * 0.5,
        )
    }

    fn agent(actor: IqlActor, pic: bool, seed: u64) -> Iql {
        Iql::new(
            small_config(actor, pic),
            OBS,
            ACT,
            Some(candidates()),
            &mut crate::rng::seeded(seed),
        )
        .expect("agent builds")
    }

    fn all_rows() -> Vec<usize> {
        (0..ROWS).collect()
    }

    #[test]
    fn expectile_loss_and_gradient_match_hand_computation() {
        let u = [1.0f32, -2.0, 0.5];
        let mut d_u = [0.0; 3];
        let loss = expectile_loss(&u, 0.7, &mut d_u);
        // |τ − 1(u<0)|·u²: 0.7·1, 0.3·4, 0.7·0.25; mean of 0.7 + 1.2 + 0.175.
        assert!((loss - 2.075 / 3.0).abs() < 1e-6, "{loss}");
        let expected = [
            2.0 * 0.7 / 3.0,
            2.0 * 0.3 * -2.0 / 3.0,
            2.0 * 0.7 * 0.5 / 3.0,
        ];
        for (d, e) in d_u.iter().zip(expected) {
            assert!((d - e).abs() < 1e-6, "{d_u:?}");
        }
    }

    /// L_V at the value network's current parameters, with Q̂ fixed.
    fn value_loss(iql: &Iql, batch: &Batch) -> f64 {
        let b = batch.size;
        let mut inputs = Vec::new();
        fill_state_actions(
            &batch.observations,
            OBS,
            &batch.actions,
            ACT,
            b,
            &mut inputs,
        );
        let mut ws: Vec<MlpWorkspace> = iql.critic_targets.iter().map(|c| c.workspace(b)).collect();
        let mut q_hat = vec![0.0; b];
        min_over_critics(&iql.critic_targets, &mut ws, &inputs, b, &mut q_hat);
        let mut vws = iql.value.workspace(b);
        let v = iql.value.forward(&batch.observations, b, &mut vws);
        q_hat
            .iter()
            .zip(v)
            .map(|(&q, &v)| {
                let u = f64::from(q - v);
                let weight = if u < 0.0 { 0.3 } else { 0.7 };
                weight * u * u
            })
            .sum::<f64>()
            / b as f64
    }

    #[test]
    fn value_gradient_matches_finite_difference_of_the_expectile_loss() {
        let mut iql = agent(IqlActor::Gaussian, false, 2);
        let batch = batch(&all_rows());
        // Move the critics off V's initial values so both signs of u occur.
        iql.critic_targets[0].params_mut()[0] += 0.5;
        let params = iql.value.params().to_vec();
        let before = value_loss(&iql, &batch);
        iql.compute_q_target(&batch);
        let ((loss, _), _) = iql.update_value_and_critics(&batch);
        assert!((loss - before).abs() < 1e-5, "{loss} vs {before}");
        let grads = iql.scratch.value_grads.clone();
        let eps = 1e-3;
        for i in (0..params.len()).step_by(5) {
            let mut plus = params.clone();
            let mut minus = params.clone();
            plus[i] += eps;
            minus[i] -= eps;
            iql.value.set_params(&plus).expect("set");
            let up = value_loss(&iql, &batch);
            iql.value.set_params(&minus).expect("set");
            let down = value_loss(&iql, &batch);
            let numeric = (up - down) / (2.0 * f64::from(eps));
            let analytic = f64::from(grads[i]);
            assert!(
                (numeric - analytic).abs() <= 1e-3 + 2e-2 * analytic.abs(),
                "parameter {i}: numeric {numeric}, analytic {analytic}"
            );
        }
    }

    #[test]
    fn advantage_weights_are_exp_beta_advantage_clipped_at_max_weight() {
        let advantage = [-1.0f32, 0.0, 0.5, 2.0, 10.0];
        let mut weights = [0.0; 5];
        advantage_weights(&advantage, 3.0, 100.0, &mut weights);
        let expected = [(-3.0f32).exp(), 1.0, 1.5f32.exp(), 100.0, 100.0];
        for (w, e) in weights.iter().zip(expected) {
            assert!((w - e).abs() <= 1e-5 * e, "{weights:?}");
        }
        assert!(6.0f32.exp() > 100.0, "a = 2 is above the clip");
    }

    #[test]
    fn gaussian_nll_is_minus_the_normal_log_density_summed_over_dimensions() {
        let mean = [0.2f32, -0.4];
        let actions = [0.5f32, -0.1];
        // The second log σ is below the clamp and counts as −5.
        let raw_log_std = [0.3f32, -7.0];
        let mut d_mean = [0.0; 2];
        let mut d_log_std = [0.0; 2];
        let nll = gaussian_nll(
            &mean,
            &actions,
            &raw_log_std,
            &[1.0],
            &mut d_mean,
            &mut d_log_std,
        );
        let log_density = |x: f64, mu: f64, log_std: f64| {
            let sigma = log_std.exp();
            -0.5 * ((x - mu) / sigma).powi(2) - log_std - 0.5 * (2.0 * PI).ln()
        };
        let expected = -(log_density(0.5, 0.2, 0.3) + log_density(-0.1, -0.4, -5.0));
        assert!(
            (nll - expected).abs() < 1e-3 * expected.abs(),
            "{nll} vs {expected}"
        );
        assert_eq!(d_log_std[1], 0.0, "no gradient through an active clamp");
    }

    #[test]
    fn gaussian_nll_gradients_match_finite_difference() {
        let mean = [0.2f32, -0.4, 0.7, 0.1];
        let actions = [0.5f32, -0.1, 0.6, -0.3];
        let raw_log_std = [0.3f32, -0.8];
        let weights = [2.0f32, 0.5];
        let mut d_mean = [0.0; 4];
        let mut d_log_std = [0.0; 2];
        gaussian_nll(
            &mean,
            &actions,
            &raw_log_std,
            &weights,
            &mut d_mean,
            &mut d_log_std,
        );
        let nll = |mean: &[f32], log_std: &[f32]| {
            gaussian_nll(
                mean,
                &actions,
                log_std,
                &weights,
                &mut [0.0; 4],
                &mut [0.0; 2],
            )
        };
        let eps = 1e-3;
        for i in 0..4 {
            let (mut plus, mut minus) = (mean, mean);
            plus[i] += eps;
            minus[i] -= eps;
            let numeric = (nll(&plus, &raw_log_std) - nll(&minus, &raw_log_std)) / (2.0 * 1e-3);
            assert!(
                (numeric - f64::from(d_mean[i])).abs() < 1e-2 * numeric.abs().max(1.0),
                "mean {i}: numeric {numeric}, analytic {}",
                d_mean[i]
            );
        }
        for j in 0..2 {
            let (mut plus, mut minus) = (raw_log_std, raw_log_std);
            plus[j] += eps;
            minus[j] -= eps;
            let numeric = (nll(&mean, &plus) - nll(&mean, &minus)) / (2.0 * 1e-3);
            assert!(
                (numeric - f64::from(d_log_std[j])).abs() < 1e-2 * numeric.abs().max(1.0),
                "log σ {j}: numeric {numeric}, analytic {}",
                d_log_std[j]
            );
        }
    }

    /// L_π at the actor's current parameters with log σ `raw_log_std` and the weights, a* and
    /// δ held fixed, written out directly in f64.
    fn actor_loss(iql: &Iql, batch: &Batch, raw_log_std: &[f32], a_star: &[f32]) -> f64 {
        let b = batch.size;
        let mut ws = iql.actor.workspace(b);
        let mean = iql.actor.forward(&batch.observations, b, &mut ws);
        let weights = &iql.scratch.weights;
        let mut total = 0.0;
        for row in 0..b {
            let mut bc = 0.0;
            for j in 0..ACT {
                let (mu, a) = (
                    f64::from(mean[row * ACT + j]),
                    f64::from(batch.actions[row * ACT + j]),
                );
                bc += match iql.config.actor {
                    IqlActor::Deterministic => (mu - a).powi(2),
                    IqlActor::Gaussian => {
                        let log_std = f64::from(raw_log_std[j]).clamp(-5.0, 2.0);
                        0.5 * ((a - mu) / log_std.exp()).powi(2) + log_std + 0.5 * (2.0 * PI).ln()
                    }
                };
            }
            total += f64::from(weights[row]) * bc;
            if let Some(pic) = &iql.config.pic {
                let distance = (0..ACT)
                    .map(|j| f64::from(mean[row * ACT + j] - a_star[row * ACT + j]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                total += f64::from(pic.delta) * distance;
            }
        }
        total / b as f64
    }

    /// Runs the parts of one update before the actor step, so the actor loss can be probed.
    fn prepare_actor_step(iql: &mut Iql, batch: &Batch) {
        if iql.config.pic.is_some() {
            let candidates = iql.candidates.clone().expect("candidates");
            iql.select_a_star(batch, &candidates);
        }
        iql.compute_q_target(batch);
        iql.update_value_and_critics(batch);
    }

    #[test]
    fn actor_gradient_matches_finite_difference_of_the_actor_loss() {
        for (actor, pic) in [
            (IqlActor::Gaussian, false),
            (IqlActor::Deterministic, false),
            (IqlActor::Gaussian, true),
        ] {
            let mut iql = agent(actor, pic, 5);
            let batch = batch(&all_rows());
            // Spread the advantages so the weights differ from row to row.
            iql.critic_targets[1].params_mut()[3] += 0.7;
            if let Some(log_std) = &mut iql.log_std {
                log_std.values = vec![-0.3, 0.4];
            }
            prepare_actor_step(&mut iql, &batch);
            let a_star = iql.scratch.pic.a_star().to_vec();
            let raw_log_std = iql
                .log_std
                .as_ref()
                .map_or(vec![0.0; ACT], |l| l.values.clone());
            let (weighted_bc, pic_loss) = iql.actor_loss_and_gradients(&batch);
            let direct = actor_loss(&iql, &batch, &raw_log_std, &a_star);
            let reported = weighted_bc + pic_loss.unwrap_or(0.0);
            assert!((reported - direct).abs() < 1e-4 * direct.abs().max(1.0));
            let grads = iql.scratch.actor_grads.clone();
            let params = iql.actor.params().to_vec();

            let eps = 1e-3;
            let mut checked = 0;
            for i in (0..params.len()).step_by(7) {
                let (mut plus, mut minus) = (params.clone(), params.clone());
                plus[i] += eps;
                minus[i] -= eps;
                iql.actor.set_params(&plus).expect("set");
                let up = actor_loss(&iql, &batch, &raw_log_std, &a_star);
                iql.actor.set_params(&minus).expect("set");
                let down = actor_loss(&iql, &batch, &raw_log_std, &a_star);
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let analytic = f64::from(grads[i]);
                assert!(
                    (numeric - analytic).abs() <= 2e-3 + 5e-2 * analytic.abs(),
                    "{actor:?} pic {pic} parameter {i}: numeric {numeric}, analytic {analytic}"
                );
                checked += 1;
            }
            assert!(checked > 20);
            iql.actor.set_params(&params).expect("restore");
            if actor == IqlActor::Gaussian {
                let d_log_std = iql.scratch.d_log_std.clone();
                for j in 0..ACT {
                    let (mut plus, mut minus) = (raw_log_std.clone(), raw_log_std.clone());
                    plus[j] += eps;
                    minus[j] -= eps;
                    let numeric = (actor_loss(&iql, &batch, &plus, &a_star)
                        - actor_loss(&iql, &batch, &minus, &a_star))
                        / (2.0 * f64::from(eps));
                    let analytic = f64::from(d_log_std[j]);
                    assert!(
                        (numeric - analytic).abs() <= 2e-3 + 2e-2 * analytic.abs(),
                        "log σ {j}: numeric {numeric}, analytic {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn q_target_uses_next_state_value_and_not_done() {
        let mut iql = agent(IqlActor::Gaussian, false, 1);
        let batch = batch(&all_rows());
        iql.compute_q_target(&batch);
        let mut ws = iql.value.workspace(batch.size);
        let v_next = iql
            .value
            .forward(&batch.next_observations, batch.size, &mut ws);
        let mut bootstrapped = 0;
        for (i, (&y, &v)) in iql.scratch.q_target.iter().zip(v_next).enumerate() {
            if batch.not_done[i] == 0.0 {
                assert_eq!(y, batch.rewards[i], "row {i} is terminal");
            } else {
                assert!((y - (batch.rewards[i] + 0.99 * v)).abs() < 1e-6);
                assert_ne!(v, 0.0);
                bootstrapped += 1;
            }
        }
        assert!(bootstrapped > 0 && bootstrapped < batch.size);
    }

    #[test]
    fn pic_iql_actor_loss_is_iqls_plus_delta_times_pic_distance() {
        let batch = batch(&all_rows());
        let mut iql = agent(IqlActor::Gaussian, false, 8);
        prepare_actor_step(&mut iql, &batch);
        let (iql_loss, none) = iql.actor_loss_and_gradients(&batch);
        assert!(none.is_none());
        let iql_grads = iql.scratch.actor_grads.clone();

        for delta in [0.0f32, 2.0] {
            let mut pic_iql = agent(IqlActor::Gaussian, true, 8);
            if let Some(pic) = &mut pic_iql.config.pic {
                pic.delta = delta;
            }
            prepare_actor_step(&mut pic_iql, &batch);
            let (bc, pic_loss) = pic_iql.actor_loss_and_gradients(&batch);
            let pic_loss = pic_loss.expect("PIC term");
            assert_eq!(
                bc, iql_loss,
                "same networks, same weighted behaviour cloning"
            );
            let mean = &pic_iql.scratch.mean;
            let a_star = pic_iql.scratch.pic.a_star();
            let distance = (0..batch.size)
                .map(|b| {
                    (0..ACT)
                        .map(|j| f64::from(mean[b * ACT + j] - a_star[b * ACT + j]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .sum::<f64>()
                / batch.size as f64;
            assert!((pic_loss - f64::from(delta) * distance).abs() < 1e-5);
            if delta == 0.0 {
                assert_eq!(pic_iql.scratch.actor_grads, iql_grads);
            } else {
                assert!(distance > 0.0);
                assert_ne!(pic_iql.scratch.actor_grads, iql_grads);
            }
        }
    }

    #[test]
    fn a_star_is_chosen_by_the_target_critics() {
        let batch = batch(&all_rows());
        let mut iql = agent(IqlActor::Gaussian, true, 4);
        // Make the current critics differ from the targets; a* must follow the targets.
        iql.critics[0]
            .params_mut()
            .iter_mut()
            .for_each(|p| *p = -*p);
        iql.select_a_star(&batch, &candidates());
        let q_star = iql.scratch.pic.q_star().to_vec();
        let mut q_hat = vec![0.0; batch.size];
        let mut inputs = Vec::new();
        let a_star = iql.scratch.pic.a_star().to_vec();
        fill_state_actions(
            &batch.observations,
            OBS,
            &a_star,
            ACT,
            batch.size,
            &mut inputs,
        );
        let mut ws: Vec<MlpWorkspace> = iql
            .critic_targets
            .iter()
            .map(|c| c.workspace(batch.size))
            .collect();
        min_over_critics(
            &iql.critic_targets,
            &mut ws,
            &inputs,
            batch.size,
            &mut q_hat,
        );
        for (a, b) in q_star.iter().zip(&q_hat) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn pic_iql_needs_its_peer_index_to_train() {
        let mut iql = Iql::new(
            small_config(IqlActor::Gaussian, true),
            OBS,
            ACT,
            None,
            &mut crate::rng::seeded(0),
        )
        .expect("builds without peers");
        let err = iql
            .update(&batch(&all_rows()), &mut crate::rng::seeded(0))
            .unwrap_err();
        assert!(matches!(err, AlgoError::MissingPeerIndex));
    }

    #[test]
    fn cosine_schedule_anneals_the_actor_lr_to_zero_over_total_steps() {
        assert_eq!(cosine_lr(3e-4, 0, 100), 3e-4);
        assert!((cosine_lr(3e-4, 50, 100) - 1.5e-4).abs() < 1e-9);
        assert!(cosine_lr(3e-4, 100, 100).abs() < 1e-12);
        assert!(
            cosine_lr(3e-4, 150, 100).abs() < 1e-12,
            "held at zero past T"
        );

        let mut iql = agent(IqlActor::Deterministic, false, 0);
        let mut rng = crate::rng::seeded(0);
        let b = batch(&all_rows());
        let first = iql.update(&b, &mut rng).expect("update");
        let second = iql.update(&b, &mut rng).expect("update");
        assert_eq!(first.get("actor_lr"), Some(f64::from(3e-4f32)));
        let expected = cosine_lr(3e-4, 1, 1000);
        assert_eq!(second.get("actor_lr"), Some(f64::from(expected)));
        assert!(expected < 3e-4);

        let mut constant = Iql::new(
            IqlConfig {
                actor_lr_schedule: LrSchedule::Constant,
                ..small_config(IqlActor::Gaussian, false)
            },
            OBS,
            ACT,
            None,
            &mut crate::rng::seeded(0),
        )
        .expect("builds");
        constant.update(&b, &mut rng).expect("update");
        let later = constant.update(&b, &mut rng).expect("update");
        assert_eq!(later.get("actor_lr"), Some(f64::from(3e-4f32)));
    }

    #[test]
    fn update_is_deterministic_under_seed() {
        for (actor, pic) in [(IqlActor::Gaussian, false), (IqlActor::Deterministic, true)] {
            let mut a = agent(actor, pic, 3);
            let mut b = agent(actor, pic, 3);
            let (mut rng_a, mut rng_b) = (crate::rng::seeded(9), crate::rng::seeded(9));
            let rows: Vec<usize> = (0..16).collect();
            for _ in 0..5 {
                let ma = a.update(&batch(&rows), &mut rng_a).expect("update");
                let mb = b.update(&batch(&rows), &mut rng_b).expect("update");
                assert_eq!(ma, mb);
            }
            assert_eq!(a.actor.params(), b.actor.params());
            assert_eq!(a.critic_targets[1].params(), b.critic_targets[1].params());
        }
    }

    #[test]
    fn save_then_load_gives_identical_actions_and_training() {
        for (actor, pic) in [(IqlActor::Gaussian, true), (IqlActor::Deterministic, false)] {
            let mut trained = agent(actor, pic, 6);
            let mut rng = crate::rng::seeded(1);
            let b = batch(&all_rows());
            for _ in 0..5 {
                trained.update(&b, &mut rng).expect("update");
            }
            let tensors = trained.tensors();
            let counters = trained.counters();
            let mut restored = agent(actor, pic, 99);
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
                .expect("loads");

            let mut acts_trained = vec![0.0; b.size * ACT];
            let mut acts_restored = vec![0.0; b.size * ACT];
            trained
                .policy()
                .act(&b.observations, b.size, &mut acts_trained);
            restored
                .policy()
                .act(&b.observations, b.size, &mut acts_restored);
            assert_eq!(acts_trained, acts_restored);
            let (mut q_trained, mut q_restored) = (vec![0.0; b.size], vec![0.0; b.size]);
            trained.min_q(&b.observations, &b.actions, b.size, &mut q_trained);
            restored.min_q(&b.observations, &b.actions, b.size, &mut q_restored);
            assert_eq!(q_trained, q_restored);
            let mut rng_a = crate::rng::seeded(2);
            let mut rng_b = crate::rng::seeded(2);
            assert_eq!(
                trained.update(&b, &mut rng_a).expect("update"),
                restored.update(&b, &mut rng_b).expect("update"),
                "the whole training state, optimisers and schedule included, was restored"
            );
        }
    }

    #[test]
    fn loading_a_td3_checkpoint_is_a_clear_error() {
        let mut iql = agent(IqlActor::Gaussian, false, 0);
        let err = iql
            .load(&|name| (name == "actor").then(Vec::new), &|_| Some(0))
            .unwrap_err();
        assert!(matches!(err, AlgoError::Network(_)), "{err}");
        let err = iql.load(&|_| None, &|_| None).unwrap_err();
        assert!(matches!(err, AlgoError::MissingTensor(_)), "{err}");
    }

    #[test]
    fn smoke_training_lowers_the_q_loss_and_fits_v_to_the_expectile_of_q() {
        // A random dataset whose reward depends on state and action; V and Q must fit it.
        let n = 256;
        let mut rng = crate::rng::seeded(11);
        let mut b = Batch::new(n, OBS, ACT);
        b.indices = (0..n).collect();
        b.observations = (0..n * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
        b.actions = (0..n * ACT).map(|_| rng.random_range(-1.0..1.0)).collect();
        b.next_observations = (0..n * OBS).map(|_| rng.random_range(-1.0..1.0)).collect();
        b.rewards = (0..n)
            .map(|i| 1.0 + b.observations[i * OBS] + 0.5 * b.actions[i * ACT])
            .collect();
        b.not_done = (0..n)
            .map(|i| if i % 10 == 0 { 0.0 } else { 1.0 })
            .collect();
        let mut iql = Iql::new(
            IqlConfig {
                hidden: vec![32, 32],
                discount: 0.5,
                total_steps: 3000,
                ..IqlConfig::default()
            },
            OBS,
            ACT,
            None,
            &mut crate::rng::seeded(3),
        )
        .expect("builds");
        let initial_value = iql.value.clone();
        let mut noise = crate::rng::seeded(0);
        let mut q_losses = Vec::new();
        for _ in 0..3000 {
            let m = iql.update(&b, &mut noise).expect("update");
            q_losses.push(m.get("q_loss").expect("q_loss"));
        }
        let q_start = q_losses[..100].iter().sum::<f64>() / 100.0;
        let q_end = q_losses[2900..].iter().sum::<f64>() / 100.0;
        assert!(q_end < 0.2 * q_start, "Q loss {q_start} -> {q_end}");
        // V's target Q̂ moves as Q learns (L_V starts near 0 with Q̂ ≈ V ≈ 0), so V is judged
        // against the final Q̂: the trained V must fit its expectile far better than the initial V.
        let trained = value_loss(&iql, &b);
        iql.value = initial_value;
        let untrained = value_loss(&iql, &b);
        assert!(
            trained < 0.2 * untrained,
            "L_V against the final Q̂: initial V {untrained}, trained V {trained}"
        );
    }

    #[test]
    fn config_rejects_values_no_run_can_use() {
        let bad = [
            IqlConfig {
                expectile: 1.0,
                ..IqlConfig::default()
            },
            IqlConfig {
                hidden: vec![],
                ..IqlConfig::default()
            },
            IqlConfig {
                tau: 0.0,
                ..IqlConfig::default()
            },
            IqlConfig {
                max_weight: 0.0,
                ..IqlConfig::default()
            },
            IqlConfig {
                pic: Some(PicConfig {
                    k: 0,
                    ..PicConfig::default()
                }),
                ..IqlConfig::default()
            },
        ];
        for config in bad {
            assert!(config.validate().is_err(), "{config:?}");
        }
        assert!(IqlConfig::default().validate().is_ok());
    }
}
