//! PRDC: TD3 whose actor is pulled toward the nearest dataset state-action pair.
//!
//! Ran et al., "Policy Regularization with Dataset Constraint for Offline Reinforcement
//! Learning", ICML 2023, arXiv:2306.06569; the authors' code is TD3+BC with the BC term
//! replaced. A KD-tree holds every dataset pair as the point [β·s, a] (s normalised as the
//! actor sees it). At each actor step the key [β·s, π(s)] of every batch state is searched for
//! its single nearest point, whose action a_nn is a constant target (the search is not
//! differentiated). Actor loss −λ·E[Q1(s, π(s))] + E[(π(s) − a_nn)²] with λ = α / E|Q1(s, π(s))|
//! detached, as TD3+BC; the MSE is the mean over batch and action dimensions (`F.mse_loss`).
//! Everything else is TD3 as in [`super::td3_bc`]: twin critics on the clipped double-Q target
//! with target policy smoothing, the critic loss the sum of per-critic batch means, and a delayed
//! actor and target update every d critic steps, after that step's critic update.
//! The critic half is TD3's own (`common::Td3Critics`).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::bc::mse_and_gradient;
use super::common::{
    ActorPolicy, Td3Critics, Td3Networks, Td3Scratch, Td3Shape, Td3Targets, fill_state_actions,
    validate_hidden,
};
use super::{AlgoError, Algorithm, Metrics, NamedTensor, Policy, explore_with_gaussian_noise};
use crate::data::{Batch, Dataset};
use crate::peers::{NearestPoints, PeerError};
use crate::rng::Rng;

/// TD3 keeps two critics; the target takes their minimum.
const NUM_CRITICS: usize = 2;

/// Batch rows searched per parallel task: below this a batch is searched on one thread.
const QUERIES_PER_TASK: usize = 64;

/// Every knob of PRDC, with the authors' defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PrdcConfig {
    /// Hidden layer sizes of actor and critics (authors: 256, 256 as TD3+BC).
    pub hidden: Vec<usize>,
    /// Actor learning rate (authors: 3e-4).
    pub actor_lr: f32,
    /// Critic learning rate (authors: 3e-4).
    pub critic_lr: f32,
    /// γ, the discount (authors: 0.99).
    pub discount: f32,
    /// τ, the target network update rate (authors: 5e-3).
    pub tau: f32,
    /// d, the actor and target update frequency in critic steps (authors: 2).
    pub policy_delay: u64,
    /// σ of the target policy smoothing noise (authors: 0.2).
    pub target_noise: f32,
    /// Clip of the target policy smoothing noise (authors: 0.5).
    pub target_noise_clip: f32,
    /// α in λ = α / E|Q| (authors: 2.5).
    pub alpha: f32,
    /// β, the weight of the state in the searched points [β·s, a] (authors: 2; the paper's
    /// Gym-MuJoCo setting).
    pub beta: f32,
    /// σ of the Gaussian noise added to π(s) when the policy collects data (Table 4: 0.1).
    pub exploration_noise: f32,
}

impl Default for PrdcConfig {
    fn default() -> Self {
        Self {
            hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            discount: 0.99,
            tau: 5e-3,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            alpha: 2.5,
            beta: 2.0,
            exploration_noise: 0.1,
        }
    }
}

impl PrdcConfig {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(AlgoError::InvalidConfig { field, value, rule })
        };
        validate_hidden(&self.hidden)?;
        if !(self.actor_lr > 0.0 && self.actor_lr.is_finite()) {
            return bad("prdc.actor_lr", self.actor_lr.to_string(), "> 0");
        }
        if !(self.critic_lr > 0.0 && self.critic_lr.is_finite()) {
            return bad("prdc.critic_lr", self.critic_lr.to_string(), "> 0");
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("prdc.discount", self.discount.to_string(), "in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("prdc.tau", self.tau.to_string(), "in (0, 1]");
        }
        if self.policy_delay == 0 {
            return bad("prdc.policy_delay", "0".into(), ">= 1");
        }
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return bad(
                "prdc.target_noise",
                format!("{} / clip {}", self.target_noise, self.target_noise_clip),
                ">= 0",
            );
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return bad("prdc.alpha", self.alpha.to_string(), ">= 0");
        }
        if !(self.beta >= 0.0 && self.beta.is_finite()) {
            return bad("prdc.beta", self.beta.to_string(), ">= 0");
        }
        Ok(())
    }
}

/// The dataset constraint: the pairs [β·s, a] of a dataset, searched for the one nearest to
/// [β·s, π(s)].
#[derive(Debug)]
pub struct DatasetConstraint {
    obs_dim: usize,
    act_dim: usize,
    beta: f32,
    points: NearestPoints,
    /// The dataset actions, `[rows, act_dim]`.
    actions: Vec<f32>,
}

impl DatasetConstraint {
    /// Indexes the pairs of `observations` (`[rows, obs_dim]`, as the actor sees them) and
    /// `actions` (`[rows, act_dim]`).
    pub fn new(
        observations: &[f32],
        obs_dim: usize,
        actions: &[f32],
        act_dim: usize,
        beta: f32,
    ) -> Result<Self, AlgoError> {
        if obs_dim == 0 {
            return Err(PeerError::ZeroDimension { field: "obs_dim" }.into());
        }
        if act_dim == 0 {
            return Err(PeerError::ZeroDimension { field: "act_dim" }.into());
        }
        let rows = observations.len() / obs_dim;
        if !observations.len().is_multiple_of(obs_dim) {
            return Err(PeerError::ObservationLength {
                len: observations.len(),
                obs_dim,
            }
            .into());
        }
        if actions.len() != rows * act_dim {
            return Err(PeerError::ActionLength {
                len: actions.len(),
                rows,
                act_dim,
            }
            .into());
        }
        let mut keys = vec![0.0; rows * (obs_dim + act_dim)];
        fill_keys(observations, actions, obs_dim, act_dim, beta, &mut keys);
        let points = NearestPoints::build(&keys, obs_dim + act_dim)?;
        Ok(Self {
            obs_dim,
            act_dim,
            beta,
            points,
            actions: actions.to_vec(),
        })
    }

    /// The action of the dataset pair nearest to [β·s, π(s)] for each of the `rows` states
    /// `observations` with actor actions `pi`, into `a_nn` (`[rows, act_dim]`); returns the
    /// mean squared distance to those pairs. Large batches are searched in parallel.
    pub fn nearest_actions(
        &self,
        observations: &[f32],
        pi: &[f32],
        rows: usize,
        a_nn: &mut [f32],
    ) -> f64 {
        let (obs_dim, act_dim) = (self.obs_dim, self.act_dim);
        let search = |first_row: usize, out: &mut [f32]| {
            let mut key = vec![0.0; obs_dim + act_dim];
            let mut distance = 0.0;
            for (i, target) in out.chunks_exact_mut(act_dim).enumerate() {
                let row = first_row + i;
                fill_keys(
                    &observations[row * obs_dim..(row + 1) * obs_dim],
                    &pi[row * act_dim..(row + 1) * act_dim],
                    obs_dim,
                    act_dim,
                    self.beta,
                    &mut key,
                );
                let found = self.points.nearest(&key);
                target.copy_from_slice(&self.actions[found.row * act_dim..][..act_dim]);
                distance += found.squared_distance;
            }
            distance
        };
        let a_nn = &mut a_nn[..rows * act_dim];
        let total = if rows < 2 * QUERIES_PER_TASK {
            search(0, a_nn)
        } else {
            a_nn.par_chunks_mut(QUERIES_PER_TASK * act_dim)
                .enumerate()
                .map(|(task, out)| search(task * QUERIES_PER_TASK, out))
                .collect::<Vec<f64>>()
                .iter()
                .sum()
        };
        total / rows.max(1) as f64
    }
}

/// Writes the rows [β·s, a] of `observations` and `actions` into `keys`.
fn fill_keys(
    observations: &[f32],
    actions: &[f32],
    obs_dim: usize,
    act_dim: usize,
    beta: f32,
    keys: &mut [f32],
) {
    for ((key, s), a) in keys
        .chunks_exact_mut(obs_dim + act_dim)
        .zip(observations.chunks_exact(obs_dim))
        .zip(actions.chunks_exact(act_dim))
    {
        for (k, &x) in key[..obs_dim].iter_mut().zip(s) {
            *k = beta * x;
        }
        key[obs_dim..].copy_from_slice(a);
    }
}

/// Buffers reused by every update, sized for one batch.
struct Scratch {
    td3: Td3Scratch,
    /// a_nn, `[batch, act_dim]`.
    nearest_actions: Vec<f32>,
}

/// PRDC.
pub struct Prdc {
    config: PrdcConfig,
    nets: Td3Networks,
    /// The searched dataset; `None` for an agent restored only to act.
    constraint: Option<DatasetConstraint>,
    scratch: Scratch,
}

impl Prdc {
    /// Builds the networks with fresh weights from `rng` and, given the (normalised) training
    /// dataset, the dataset constraint. Without a dataset the agent can act and be restored
    /// from a checkpoint, but not train.
    pub fn new(
        config: PrdcConfig,
        obs_dim: usize,
        act_dim: usize,
        dataset: Option<&Dataset>,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let constraint = dataset
            .map(|d| {
                DatasetConstraint::new(
                    d.observations(),
                    d.obs_dim(),
                    d.actions(),
                    d.act_dim(),
                    config.beta,
                )
            })
            .transpose()?;
        let nets = Td3Networks::new(
            &Td3Shape {
                obs_dim,
                act_dim,
                hidden: &config.hidden,
                num_critics: NUM_CRITICS,
                actor_lr: config.actor_lr,
                critic_lr: config.critic_lr,
            },
            rng,
        )?;
        let scratch = Scratch {
            td3: Td3Scratch::new(&nets),
            nearest_actions: Vec::new(),
        };
        Ok(Self {
            nets,
            constraint,
            scratch,
            config,
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &PrdcConfig {
        &self.config
    }

    /// TD3's critic half for one step: its target y, then the critics' networks and buffers.
    fn td3_critics(&mut self, batch: &Batch, rng: &mut Rng) -> Td3Critics<'_> {
        let targets = Td3Targets {
            discount: self.config.discount,
            target_noise: self.config.target_noise,
            target_noise_clip: self.config.target_noise_clip,
        };
        self.nets
            .compute_q_target(&targets, &mut self.scratch.td3, batch, rng);
        self.nets.critic_half(&mut self.scratch.td3)
    }

    /// −λ E[Q1(s, π(s))] + E[(π(s) − a_nn)²], a_nn the action of the dataset pair nearest to
    /// [β·s, π(s)]. Leaves dL/dφ in `scratch.td3.actor_grads` and returns the metrics; takes no
    /// optimiser step.
    fn actor_loss_and_gradient(
        &mut self,
        batch: &Batch,
        constraint: &DatasetConstraint,
        metrics: &mut Metrics,
    ) {
        let b = batch.size;
        let (obs_dim, act_dim) = (self.nets.obs_dim, self.nets.act_dim);
        let s = &mut self.scratch;
        let pi = self
            .nets
            .actor
            .forward(&batch.observations, b, &mut s.td3.actor);
        s.td3.actions.clear();
        s.td3.actions.extend_from_slice(pi);

        // PRDC: the nearest dataset pair to [β·s, π(s)], searched without gradient.
        s.nearest_actions.resize(b * act_dim, 0.0);
        let nn_distance = constraint.nearest_actions(
            &batch.observations,
            &s.td3.actions,
            b,
            &mut s.nearest_actions,
        );
        let dc_loss = mse_and_gradient(&s.td3.actions, &s.nearest_actions, &mut s.td3.d_constraint);

        fill_state_actions(
            &batch.observations,
            obs_dim,
            &s.td3.actions,
            act_dim,
            b,
            &mut s.td3.state_actions,
        );
        let q1 = self.nets.critics[0].forward(&s.td3.state_actions, b, &mut s.td3.critics[0]);
        let q_abs_mean = q1.iter().map(|q| f64::from(q.abs())).sum::<f64>() / b as f64;
        let q_mean = q1.iter().map(|&q| f64::from(q)).sum::<f64>() / b as f64;
        // λ is detached: a plain number computed from this batch's Q.
        let lambda = (f64::from(self.config.alpha) / q_abs_mean.max(1e-12)) as f32;

        // dL/dπ = −λ/B · ∂Q1/∂a + 2(π − a_nn)/(B·A).
        self.nets.actor_gradient(&mut s.td3, lambda, b);

        metrics.push("actor_loss", -f64::from(lambda) * q_mean + dc_loss);
        metrics.push("dc_loss", dc_loss);
        metrics.push("nn_distance", nn_distance);
        metrics.push("lambda", f64::from(lambda));
        metrics.push("q_policy", q_mean);
    }
}

impl Algorithm for Prdc {
    fn name(&self) -> &'static str {
        "prdc"
    }

    /// One TD3 iteration with PRDC's actor loss.
    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError> {
        let constraint = self.constraint.take().ok_or(AlgoError::MissingDataset)?;
        self.nets.iterations += 1;
        let mut metrics = Metrics::default();

        let mut critics = self.td3_critics(batch, rng);
        let (critic_loss, q_data) = critics.critic_gradients(batch);
        critics.step_critics();
        metrics.push("critic_loss", f64::from(critic_loss));
        metrics.push("q_data", f64::from(q_data));

        if self
            .nets
            .iterations
            .is_multiple_of(self.config.policy_delay)
        {
            self.actor_loss_and_gradient(batch, &constraint, &mut metrics);
            self.nets
                .actor_optimizer
                .step(self.nets.actor.params_mut(), &self.scratch.td3.actor_grads);
            self.nets.soft_update_targets(self.config.tau);
        }
        self.constraint = Some(constraint);
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(ActorPolicy {
            actor: self.nets.actor.clone(),
        })
    }

    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        let sigma = self.config.exploration_noise;
        explore_with_gaussian_noise(&self.nets.actor, observations, rows, sigma, rng, actions);
    }

    fn min_q(&self, observations: &[f32], actions: &[f32], rows: usize, out: &mut [f32]) {
        self.nets.min_q(observations, actions, rows, out);
    }

    fn tensors(&self) -> Vec<NamedTensor> {
        self.nets.tensors()
    }

    fn counters(&self) -> Vec<(String, u64)> {
        self.nets.counters()
    }

    fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError> {
        self.nets.load(tensor, counter)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::fixtures;
    use rand::Rng as _;

    const OBS: usize = 3;
    const ACT: usize = 2;
    const ROWS: usize = 200;

    fn small_config() -> PrdcConfig {
        PrdcConfig {
            hidden: vec![16, 16],
            ..PrdcConfig::default()
        }
    }

    /// A random dataset of `n` rows, as (observations, actions).
    fn random_rows(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        fixtures::random_rows(n, OBS, ACT, 1.0, seed)
    }

    /// The batch of `rows` of the `random_rows(ROWS, 1)` dataset.
    fn batch(rows: &[usize]) -> Batch {
        fixtures::batch_of_rows(
            &random_rows(ROWS, 1),
            OBS,
            ACT,
            rows,
            |x| -x,
            |r| (r % 3) as f32,
        )
    }

    fn agent(seed: u64) -> Prdc {
        let (obs, act) = random_rows(ROWS, 1);
        let mut prdc = Prdc::new(
            small_config(),
            OBS,
            ACT,
            None,
            &mut crate::rng::seeded(seed),
        )
        .expect("builds");
        prdc.constraint = Some(
            DatasetConstraint::new(&obs, OBS, &act, ACT, prdc.config.beta).expect("constraint"),
        );
        prdc
    }

    /// Row of the dataset pair nearest to [β·s, a], by a scan.
    fn brute_force_row(obs: &[f32], act: &[f32], beta: f32, s: &[f32], a: &[f32]) -> usize {
        let distance = |row: usize| {
            let state: f64 = (0..OBS)
                .map(|d| f64::from(beta * s[d]) - f64::from(beta * obs[row * OBS + d]))
                .map(|x| x * x)
                .sum();
            let action: f64 = (0..ACT)
                .map(|d| f64::from(a[d]) - f64::from(act[row * ACT + d]))
                .map(|x| x * x)
                .sum();
            state + action
        };
        (0..obs.len() / OBS)
            .min_by(|&x, &y| distance(x).total_cmp(&distance(y)))
            .expect("rows")
    }

    #[test]
    fn nearest_pair_equals_brute_force_for_every_beta() {
        let (obs, act) = random_rows(ROWS, 1);
        let (queries, pi) = random_rows(300, 2);
        for beta in [0.0, 0.5, 2.0, 100.0] {
            let constraint = DatasetConstraint::new(&obs, OBS, &act, ACT, beta).expect("builds");
            let mut a_nn = vec![0.0; 300 * ACT];
            constraint.nearest_actions(&queries, &pi, 300, &mut a_nn);
            for q in 0..300 {
                let s = &queries[q * OBS..(q + 1) * OBS];
                let a = &pi[q * ACT..(q + 1) * ACT];
                let row = brute_force_row(&obs, &act, beta, s, a);
                assert_eq!(
                    &a_nn[q * ACT..(q + 1) * ACT],
                    &act[row * ACT..(row + 1) * ACT],
                    "beta {beta}, query {q}"
                );
            }
        }
    }

    #[test]
    fn beta_trades_state_closeness_against_action_closeness() {
        // Two dataset pairs: a far state with the query's action, and the query's state with
        // another action. β decides which one constrains the actor.
        let obs = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let act = [0.5, 0.5, -0.5, -0.5];
        let (s, pi) = ([1.0f32, 0.0, 0.0], [0.5f32, 0.5]);
        let nearest = |beta: f32| {
            let constraint = DatasetConstraint::new(&obs, OBS, &act, ACT, beta).expect("builds");
            let mut a_nn = [0.0; ACT];
            constraint.nearest_actions(&s, &pi, 1, &mut a_nn);
            a_nn
        };
        // ‖β·Δs‖² = β² against ‖Δa‖² = 2.
        assert_eq!(nearest(1.0), [0.5, 0.5]);
        assert_eq!(nearest(2.0), [-0.5, -0.5]);
    }

    /// −λ E[Q1(s, π(s))] + E[(π(s) − a_nn)²] at the current parameters, λ and a_nn given.
    fn actor_loss(prdc: &Prdc, batch: &Batch, lambda: f64, a_nn: &[f32]) -> f64 {
        let b = batch.size;
        let mut ws = prdc.nets.actor.workspace(b);
        let pi = prdc
            .nets
            .actor
            .forward(&batch.observations, b, &mut ws)
            .to_vec();
        let mut inputs = Vec::new();
        fill_state_actions(&batch.observations, OBS, &pi, ACT, b, &mut inputs);
        let mut cws = prdc.nets.critics[0].workspace(b);
        let q = prdc.nets.critics[0].forward(&inputs, b, &mut cws);
        let q_mean = q.iter().map(|&x| f64::from(x)).sum::<f64>() / b as f64;
        let mse = pi
            .iter()
            .zip(a_nn)
            .map(|(p, a)| f64::from((p - a) * (p - a)))
            .sum::<f64>()
            / (b * ACT) as f64;
        -lambda * q_mean + mse
    }

    /// a_nn of the current actor for `batch`, by brute force over the dataset.
    fn brute_force_targets(prdc: &Prdc, batch: &Batch) -> Vec<f32> {
        let (obs, act) = random_rows(ROWS, 1);
        let mut ws = prdc.nets.actor.workspace(batch.size);
        let pi = prdc
            .nets
            .actor
            .forward(&batch.observations, batch.size, &mut ws)
            .to_vec();
        (0..batch.size)
            .flat_map(|i| {
                let row = brute_force_row(
                    &obs,
                    &act,
                    prdc.config.beta,
                    &batch.observations[i * OBS..(i + 1) * OBS],
                    &pi[i * ACT..(i + 1) * ACT],
                );
                act[row * ACT..(row + 1) * ACT].to_vec()
            })
            .collect()
    }

    #[test]
    fn actor_loss_matches_a_hand_computation_with_the_nearest_pairs() {
        let mut prdc = agent(4);
        let batch = batch(&(0..32).collect::<Vec<_>>());
        let a_nn = brute_force_targets(&prdc, &batch);
        let constraint = prdc.constraint.take().expect("constraint");
        let mut metrics = Metrics::default();
        prdc.actor_loss_and_gradient(&batch, &constraint, &mut metrics);
        assert_eq!(prdc.scratch.nearest_actions, a_nn);

        let mut ws = prdc.nets.critics[0].workspace(32);
        let mut pi_ws = prdc.nets.actor.workspace(32);
        let pi = prdc
            .nets
            .actor
            .forward(&batch.observations, 32, &mut pi_ws)
            .to_vec();
        let mut inputs = Vec::new();
        fill_state_actions(&batch.observations, OBS, &pi, ACT, 32, &mut inputs);
        let q = prdc.nets.critics[0].forward(&inputs, 32, &mut ws);
        let q_abs = q.iter().map(|&x| f64::from(x.abs())).sum::<f64>() / 32.0;
        let lambda = 2.5 / q_abs;
        let expected = actor_loss(&prdc, &batch, lambda, &a_nn);
        let got = metrics.get("actor_loss").expect("actor_loss");
        assert!(
            (got - expected).abs() < 1e-4 * expected.abs().max(1.0),
            "{got} vs {expected}"
        );
        assert!((metrics.get("lambda").expect("lambda") - lambda).abs() < 1e-4 * lambda);
    }

    #[test]
    fn actor_gradient_matches_finite_difference_of_the_actor_loss() {
        let mut prdc = agent(5);
        let batch = batch(&(0..24).collect::<Vec<_>>());
        let constraint = prdc.constraint.take().expect("constraint");
        let mut metrics = Metrics::default();
        prdc.actor_loss_and_gradient(&batch, &constraint, &mut metrics);
        let lambda = metrics.get("lambda").expect("lambda");
        let a_nn = prdc.scratch.nearest_actions.clone();
        let grads = prdc.scratch.td3.actor_grads.clone();
        let params = prdc.nets.actor.params().to_vec();

        let eps = 1e-3;
        let mut checked = 0;
        for i in (0..params.len()).step_by(7) {
            let mut loss_at = |delta: f32| {
                let mut p = params.clone();
                p[i] += delta;
                prdc.nets.actor.set_params(&p).expect("set");
                actor_loss(&prdc, &batch, lambda, &a_nn)
            };
            let numeric = (loss_at(eps) - loss_at(-eps)) / (2.0 * f64::from(eps));
            let analytic = f64::from(grads[i]);
            assert!(
                (numeric - analytic).abs() <= 2e-3 + 5e-2 * analytic.abs(),
                "parameter {i}: numeric {numeric}, analytic {analytic}"
            );
            checked += 1;
        }
        assert!(checked > 20);
    }

    #[test]
    fn update_is_deterministic_under_seed() {
        let (mut a, mut b) = (agent(3), agent(3));
        let (mut rng_a, mut rng_b) = (crate::rng::seeded(9), crate::rng::seeded(9));
        let rows: Vec<usize> = (0..16).collect();
        for _ in 0..6 {
            let ma = a.update(&batch(&rows), &mut rng_a).expect("update");
            let mb = b.update(&batch(&rows), &mut rng_b).expect("update");
            assert_eq!(ma, mb);
        }
        assert_eq!(a.nets.actor.params(), b.nets.actor.params());
        assert_eq!(a.nets.critics[1].params(), b.nets.critics[1].params());
    }

    #[test]
    fn save_then_load_gives_identical_actions_and_training() {
        let mut trained = agent(6);
        let rows: Vec<usize> = (0..16).collect();
        let mut rng = crate::rng::seeded(1);
        for _ in 0..5 {
            trained.update(&batch(&rows), &mut rng).expect("update");
        }
        let tensors = trained.tensors();
        let counters = trained.counters();
        let mut restored = agent(77);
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
        let b = batch(&rows);
        let (mut x, mut y) = (vec![0.0; 16 * ACT], vec![0.0; 16 * ACT]);
        trained.policy().act(&b.observations, 16, &mut x);
        restored.policy().act(&b.observations, 16, &mut y);
        assert_eq!(x, y);
        let (mut rng_a, mut rng_b) = (crate::rng::seeded(2), crate::rng::seeded(2));
        assert_eq!(
            trained.update(&b, &mut rng_a).expect("update"),
            restored.update(&b, &mut rng_b).expect("update")
        );
        assert_eq!(
            trained.nets.critic_targets[0].params(),
            restored.nets.critic_targets[0].params()
        );
    }

    #[test]
    fn training_without_the_dataset_is_a_clear_error() {
        let mut prdc =
            Prdc::new(small_config(), OBS, ACT, None, &mut crate::rng::seeded(0)).expect("builds");
        let err = prdc
            .update(&batch(&[0, 1]), &mut crate::rng::seeded(0))
            .unwrap_err();
        assert!(matches!(err, AlgoError::MissingDataset), "{err}");
    }

    /// The reward of the smoke test: 1 − mean((a − f(s))²), best at f(s) far from the
    /// initial actor's near-zero actions: f(s) = (0.5 + 0.4 s₀, −0.5 + 0.4 s₁).
    fn smoke_reward(s: &[f32], a: &[f32]) -> f32 {
        let best = [0.5 + 0.4 * s[0], -0.5 + 0.4 * s[1]];
        1.0 - ((a[0] - best[0]).powi(2) + (a[1] - best[1]).powi(2)) / 2.0
    }

    fn mean_policy_reward(prdc: &Prdc, batch: &Batch) -> f32 {
        let mut pi = vec![0.0; batch.size * ACT];
        prdc.policy().act(&batch.observations, batch.size, &mut pi);
        (0..batch.size)
            .map(|i| {
                smoke_reward(
                    &batch.observations[i * OBS..(i + 1) * OBS],
                    &pi[i * ACT..(i + 1) * ACT],
                )
            })
            .sum::<f32>()
            / batch.size as f32
    }

    #[test]
    fn smoke_training_lowers_the_critic_loss_and_improves_the_policy() {
        // One-step episodes with random actions whose reward peaks at f(s): the critics fit the
        // reward and the actor moves toward the better dataset actions.
        let mut rng = crate::rng::seeded(11);
        let n = 256;
        let mut b = Batch::new(n, OBS, ACT);
        for x in b.observations.iter_mut().chain(b.actions.iter_mut()) {
            *x = rng.random_range(-1.0..1.0);
        }
        for i in 0..n {
            b.rewards[i] = smoke_reward(
                &b.observations[i * OBS..(i + 1) * OBS],
                &b.actions[i * ACT..(i + 1) * ACT],
            );
        }
        b.not_done.fill(0.0);
        b.next_observations.clone_from(&b.observations);
        let mut prdc =
            Prdc::new(small_config(), OBS, ACT, None, &mut crate::rng::seeded(0)).expect("builds");
        prdc.constraint = Some(
            DatasetConstraint::new(&b.observations, OBS, &b.actions, ACT, 2.0).expect("builds"),
        );
        let reward_before = mean_policy_reward(&prdc, &b);
        let mut history = Vec::new();
        for _ in 0..2000 {
            history.push(prdc.update(&b, &mut rng).expect("update"));
        }
        let mean = |range: std::ops::Range<usize>| {
            history[range.clone()]
                .iter()
                .filter_map(|m| m.get("critic_loss"))
                .sum::<f64>()
                / range.len() as f64
        };
        let (first, last) = (mean(0..50), mean(1950..2000));
        assert!(last < 0.2 * first, "critic loss {first} -> {last}");
        let reward_after = mean_policy_reward(&prdc, &b);
        assert!(
            reward_after > reward_before + 0.1,
            "policy reward {reward_before} -> {reward_after}"
        );
    }
}
