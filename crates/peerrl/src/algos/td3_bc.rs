//! TD3+BC, PIC-TD3 and plain TD3: one TD3 core whose actor constraint is behaviour cloning, PIC
//! or nothing (online runs).
//!
//! TD3+BC: Fujimoto & Gu, "A Minimalist Approach to Offline Reinforcement Learning", NeurIPS
//! 2021, arXiv:2106.06860 (reference code: github.com/sfujim/TD3_BC). Actor loss
//! −λ·E[Q1(s, π(s))] + E[(π(s) − a)²] with λ = α / E|Q1(s, π(s))| (detached).
//!
//! PIC-TD3: "Efficient Offline RL via Peer-Influenced Constraint", Eq. 9 and Algorithm 2.
//! Actor loss −β·E[Q1(s, π(s))] + δ·E‖π(s) − a*‖ with a* from [`super::pic`] and β computed as
//! TD3+BC computes λ.
//!
//! Both share TD3 (Fujimoto et al., 2018, arXiv:1802.09477): M critics trained on the clipped
//! double-Q target with target-policy smoothing, and a delayed actor and target update every d
//! steps. Where the reference code and the paper differ we follow the reference code: the BC
//! term is the mean over batch *and* action dimensions (`F.mse_loss`); the critic loss is the sum
//! over critics of per-critic batch means. a* is chosen on the steps that update the actor,
//! from the critics as they stand before that step's critic update (Algorithm 2 selects a* before
//! updating θ).
//!
//! TD3 itself (Fujimoto et al., 2018) is the same core with no constraint and the actor loss
//! −E[Q1(s, π(s))] (λ = 1); it explores with clip(π(s) + N(0, σ²), −1, 1), σ = 0.1.

use serde::{Deserialize, Serialize};
use std::sync::Arc;

use super::common::{
    AStarSelection, ActorPolicy, Td3Networks, Td3Scratch, Td3Shape, Td3Target, Td3Targets,
    critic_values, fill_state_actions,
};
use super::pic::{CandidateActions, PicConfig, PicWorkspace, every_critic_scoring, pic_term};
use super::{
    AlgoError, Algorithm, Metrics, NamedTensor, PhaseClock, Policy, add_clipped_gaussian_noise,
};
use crate::data::Batch;
use crate::nn::MlpWorkspace;
use crate::rng::Rng;

/// How the actor is kept near the data.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Constraint {
    /// Behaviour cloning toward the batch action (TD3+BC, Eq. 4).
    #[default]
    Bc,
    /// The Peer-Influenced Constraint toward a* (PIC-TD3, Eq. 9).
    Pic,
    /// No constraint: the actor maximises Q1 alone (TD3, Fujimoto et al. 2018), for online runs.
    None,
}

/// Every knob of TD3+BC and PIC-TD3, with the paper's defaults (Table 4, Table 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Td3Config {
    /// The actor constraint, set by the algorithm's name (`td3-bc` or `pic-td3`), not by presets.
    #[serde(skip)]
    pub constraint: Constraint,
    /// Hidden layer sizes of actor and critics (Table 4: 256, two layers as TD3+BC).
    pub hidden: Vec<usize>,
    /// Actor learning rate (Table 4: 3e-4).
    pub actor_lr: f32,
    /// Critic learning rate (Table 4: 3e-4).
    pub critic_lr: f32,
    /// γ, the discount (Table 4: 0.99).
    pub discount: f32,
    /// τ, the target network update rate (Table 4: 5e-3).
    pub tau: f32,
    /// d, the policy and target update frequency in critic steps (Table 4: 2).
    pub policy_delay: u64,
    /// σ of the target policy smoothing noise (Table 4: N(0, 0.2)).
    pub target_noise: f32,
    /// Clip c of the target policy smoothing noise (Table 4: clip at ±0.5).
    pub target_noise_clip: f32,
    /// α in λ = α / E|Q| (TD3+BC) and in β (PIC-TD3, Eq. 9) (Table 4: 2.5).
    pub alpha: f32,
    /// M, the number of critics; the target takes their minimum (Table 4: 2).
    pub num_critics: usize,
    /// σ of the Gaussian noise added to π(s) when acting online (Table 4: action noise
    /// N(0, 0.1), as in TD3); offline training never acts, so never uses it.
    pub exploration_noise: f32,
    /// The Peer-Influenced Constraint (δ, K), used when `constraint = "pic"`; presets set it in
    /// the run's shared `[pic]` section.
    #[serde(skip)]
    pub pic: PicConfig,
}

impl Default for Td3Config {
    fn default() -> Self {
        Self {
            constraint: Constraint::Bc,
            hidden: vec![256, 256],
            actor_lr: 3e-4,
            critic_lr: 3e-4,
            discount: 0.99,
            tau: 5e-3,
            policy_delay: 2,
            target_noise: 0.2,
            target_noise_clip: 0.5,
            alpha: 2.5,
            num_critics: 2,
            exploration_noise: 0.1,
            pic: PicConfig::default(),
        }
    }
}

impl Td3Config {
    /// Rejects values no run can use, before training starts.
    pub fn validate(&self) -> Result<(), AlgoError> {
        let bad = |field: &'static str, value: String, rule: &'static str| {
            Err(AlgoError::InvalidConfig { field, value, rule })
        };
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(
                "hidden",
                format!("{:?}", self.hidden),
                "non-empty, no zero size",
            );
        }
        if !(self.actor_lr > 0.0 && self.actor_lr.is_finite()) {
            return bad("actor_lr", self.actor_lr.to_string(), "> 0");
        }
        if !(self.critic_lr > 0.0 && self.critic_lr.is_finite()) {
            return bad("critic_lr", self.critic_lr.to_string(), "> 0");
        }
        if !(0.0..=1.0).contains(&self.discount) {
            return bad("discount", self.discount.to_string(), "in [0, 1]");
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad("tau", self.tau.to_string(), "in (0, 1]");
        }
        if self.policy_delay == 0 {
            return bad("policy_delay", "0".into(), ">= 1");
        }
        if !(self.target_noise >= 0.0 && self.target_noise_clip >= 0.0) {
            return bad(
                "target_noise",
                format!("{} / clip {}", self.target_noise, self.target_noise_clip),
                ">= 0",
            );
        }
        if !(self.alpha >= 0.0 && self.alpha.is_finite()) {
            return bad("alpha", self.alpha.to_string(), ">= 0");
        }
        if self.num_critics == 0 {
            return bad("num_critics", "0".into(), ">= 1");
        }
        if !(self.exploration_noise >= 0.0 && self.exploration_noise.is_finite()) {
            return bad(
                "exploration_noise",
                self.exploration_noise.to_string(),
                ">= 0",
            );
        }
        if self.constraint == Constraint::Pic {
            self.pic.validate()?;
        }
        Ok(())
    }
}

/// Buffers reused by every update, sized for one batch.
struct Scratch {
    td3: Td3Scratch,
    /// The actor's forward pass when acting online, apart from the update's.
    explore: MlpWorkspace,
    pic: PicWorkspace,
    /// The critics that score PIC candidates this step (see `pic.aggregation`).
    scoring_critics: Vec<usize>,
}

/// TD3 with a behaviour-cloning or peer-influenced actor constraint.
pub struct Td3 {
    config: Td3Config,
    nets: Td3Networks,
    candidates: Option<Arc<CandidateActions>>,
    scratch: Scratch,
    clock: PhaseClock,
}

impl Td3 {
    /// Builds the networks with fresh weights from `rng`. PIC-TD3 needs `candidates` to train;
    /// without them it can still act and be restored from a checkpoint.
    pub fn new(
        config: Td3Config,
        obs_dim: usize,
        act_dim: usize,
        candidates: Option<Arc<CandidateActions>>,
        rng: &mut Rng,
    ) -> Result<Self, AlgoError> {
        config.validate()?;
        let nets = Td3Networks::new(
            &Td3Shape {
                obs_dim,
                act_dim,
                hidden: &config.hidden,
                num_critics: config.num_critics,
                actor_lr: config.actor_lr,
                critic_lr: config.critic_lr,
            },
            rng,
        )?;
        let scratch = Scratch {
            td3: Td3Scratch::new(&nets),
            explore: nets.actor.workspace(1),
            pic: PicWorkspace::default(),
            scoring_critics: (0..nets.critics.len()).collect(),
        };
        Ok(Self {
            nets,
            candidates,
            scratch,
            config,
            clock: PhaseClock::default(),
        })
    }

    /// The configuration this agent was built with.
    pub fn config(&self) -> &Td3Config {
        &self.config
    }

    /// TD3's target smoothing and discount, from the configuration.
    fn targets(&self) -> Td3Targets {
        Td3Targets {
            discount: self.config.discount,
            target_noise: self.config.target_noise,
            target_noise_clip: self.config.target_noise_clip,
        }
    }

    /// PIC's a* selection from the current critics, and TD3's critic target, borrowed apart:
    /// the one reads the critics, the other only the target networks.
    fn a_star_and_target<'a>(
        &'a mut self,
        targets: &Td3Targets,
    ) -> (AStarSelection<'a>, Td3Target<'a>) {
        let (critics, critic_ws, target) =
            self.nets.critics_and_target(targets, &mut self.scratch.td3);
        let selection = AStarSelection {
            critics,
            critic_ws,
            aggregation: self.config.pic.aggregation,
            scoring_critics: &self.scratch.scoring_critics,
            obs_dim: self.nets.obs_dim,
            pic: &mut self.scratch.pic,
        };
        (selection, target)
    }

    /// a* for the batch from the current critics (Eq. 6, without gradient).
    fn select_a_star(&mut self, batch: &Batch, candidates: &CandidateActions) {
        let targets = self.targets();
        self.a_star_and_target(&targets).0.select(batch, candidates);
    }

    /// TD3+BC: −λ E[Q1(s, π(s))] + E[(π(s) − a)²];
    /// PIC-TD3: −β E[Q1(s, π(s))] + δ E‖π(s) − a*‖ (Eq. 9). One Adam step on φ.
    fn update_actor(&mut self, batch: &Batch, metrics: &mut Metrics) {
        let b = batch.size;
        let (obs_dim, act_dim) = (self.nets.obs_dim, self.nets.act_dim);
        let s = &mut self.scratch;
        let pi = self
            .nets
            .actor
            .forward(&batch.observations, b, &mut s.td3.actor);
        s.td3.actions.clear();
        s.td3.actions.extend_from_slice(pi);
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
        // λ (β in Eq. 9) is detached: a plain number computed from this batch's Q. TD3 without a
        // constraint has no term to balance, so its actor loss is −E[Q1] itself.
        let lambda = match self.config.constraint {
            Constraint::None => 1.0,
            Constraint::Bc | Constraint::Pic => {
                (f64::from(self.config.alpha) / q_abs_mean.max(1e-12)) as f32
            }
        };

        s.td3.d_constraint.resize(b * act_dim, 0.0);
        let constraint_loss = match self.config.constraint {
            Constraint::Bc => {
                let n = (b * act_dim) as f32;
                let mut total = 0.0f64;
                for ((g, p), a) in s
                    .td3
                    .d_constraint
                    .iter_mut()
                    .zip(&s.td3.actions)
                    .zip(&batch.actions)
                {
                    total += f64::from((p - a) * (p - a));
                    *g = 2.0 * (p - a) / n;
                }
                metrics.push("bc_loss", total / f64::from(n));
                (total / f64::from(n)) as f32
            }
            Constraint::Pic => {
                let distance = pic_term(
                    &s.td3.actions,
                    s.pic.a_star(),
                    act_dim,
                    &self.config.pic,
                    &mut s.td3.d_constraint,
                );
                metrics.push("pic_loss", f64::from(distance));
                s.pic.push_metrics(metrics);
                distance
            }
            Constraint::None => {
                s.td3.d_constraint.fill(0.0);
                0.0
            }
        };

        // dL/dπ = −λ/B · ∂Q1/∂a + d(constraint)/dπ.
        self.nets.actor_gradient(&mut s.td3, lambda, b);
        self.clock.lap("actor");
        self.nets
            .actor_optimizer
            .step(self.nets.actor.params_mut(), &s.td3.actor_grads);

        let actor_loss = -lambda * q_mean as f32 + constraint_loss;
        metrics.push("actor_loss", f64::from(actor_loss));
        metrics.push("lambda", f64::from(lambda));
        metrics.push("q_policy", q_mean);
    }
}

impl Algorithm for Td3 {
    fn name(&self) -> &'static str {
        match self.config.constraint {
            Constraint::Bc => "td3-bc",
            Constraint::Pic => "pic-td3",
            Constraint::None => "td3",
        }
    }

    /// One iteration of Algorithm 2 (PIC-TD3) or of TD3+BC.
    fn update(&mut self, batch: &Batch, rng: &mut Rng) -> Result<Metrics, AlgoError> {
        self.nets.iterations += 1;
        let mut metrics = Metrics::default();
        let actor_step = self
            .nets
            .iterations
            .is_multiple_of(self.config.policy_delay);
        self.clock.start();

        // Algorithm 2: find peer states, build A', pick a* (only needed when φ is updated),
        // beside the target of L(θ_i): a* reads the critics before their step, the target only
        // the target networks, so neither waits on the other.
        let targets = self.targets();
        if actor_step && self.config.constraint == Constraint::Pic {
            let candidates = self.candidates.clone().ok_or(AlgoError::MissingPeerIndex)?;
            let chosen = &mut self.scratch.scoring_critics;
            self.config
                .pic
                .aggregation
                .scoring_critics(self.nets.critics.len(), rng, chosen);
            let (selection, target) = self.a_star_and_target(&targets);
            rayon::join(
                || selection.select(batch, &candidates),
                || target.compute(batch, rng),
            );
            self.clock.lap("a* selection and target");
        } else {
            self.nets
                .compute_q_target(&targets, &mut self.scratch.td3, batch, rng);
            self.clock.lap("target");
        }

        // Algorithm 2: update θ_i by minimising L(θ_i).
        let mut critics = self.nets.critic_half(&mut self.scratch.td3);
        let (critic_loss, q_data) = critics.critic_gradients(batch);
        self.clock.lap("critics");
        critics.step_critics();
        self.clock.lap("Adam");
        metrics.push("critic_loss", f64::from(critic_loss));
        metrics.push("q_data", f64::from(q_data));

        // Algorithm 2: if t mod d, update φ with L_PT(φ) and the target networks.
        if actor_step {
            self.update_actor(batch, &mut metrics);
            self.clock.lap("Adam");
            self.nets.soft_update_targets(self.config.tau);
            self.clock.lap("soft update");
        }
        Ok(metrics)
    }

    fn policy(&self) -> Box<dyn Policy> {
        Box::new(ActorPolicy {
            actor: self.nets.actor.clone(),
        })
    }

    /// clip(π(s) + ε, −1, 1), ε ~ N(0, σ²) per component, σ = `exploration_noise` (TD3's
    /// exploration; also how TD3+BC and PIC-TD3 agents act when collecting data).
    fn explore(&mut self, observations: &[f32], rows: usize, rng: &mut Rng, actions: &mut [f32]) {
        let pi = self
            .nets
            .actor
            .forward(observations, rows, &mut self.scratch.explore);
        actions.copy_from_slice(pi);
        add_clipped_gaussian_noise(actions, self.config.exploration_noise, rng);
    }

    fn a_star_rows(&mut self, batch: &Batch) -> Option<Vec<u32>> {
        if self.config.constraint != Constraint::Pic {
            return None;
        }
        let candidates = self.candidates.clone()?;
        let drawn =
            every_critic_scoring(&mut self.scratch.scoring_critics, self.nets.critics.len());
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
            &self.nets.critics,
            observations,
            self.nets.obs_dim,
            actions,
            self.nets.act_dim,
            rows,
        ))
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

    fn phase_clock(&mut self) -> Option<&mut PhaseClock> {
        Some(&mut self.clock)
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

    const OBS: usize = 3;
    const ACT: usize = 2;

    fn small_config(constraint: Constraint) -> Td3Config {
        Td3Config {
            constraint,
            hidden: vec![16, 16],
            pic: PicConfig {
                k: 3,
                ..PicConfig::default()
            },
            ..Td3Config::default()
        }
    }

    /// A random dataset of `n` rows, as (observations, actions).
    fn random_rows(n: usize, seed: u64) -> (Vec<f32>, Vec<f32>) {
        fixtures::random_rows(n, OBS, ACT, 1.0, seed)
    }

    fn candidates(n: usize) -> Arc<CandidateActions> {
        fixtures::candidates(&random_rows(n, 1), OBS, ACT, 3)
    }

    /// The batch of dataset rows `rows` of the `random_rows(n, 1)` dataset.
    fn batch(rows: &[usize], n: usize) -> Batch {
        fixtures::batch_of_rows(
            &random_rows(n, 1),
            OBS,
            ACT,
            rows,
            |x| -x,
            |r| (r % 3) as f32,
        )
    }

    fn agent(constraint: Constraint, seed: u64) -> Td3 {
        Td3::new(
            small_config(constraint),
            OBS,
            ACT,
            Some(candidates(40)),
            &mut crate::rng::seeded(seed),
        )
        .expect("agent builds")
    }

    #[test]
    fn update_is_deterministic_under_seed() {
        for constraint in [Constraint::Bc, Constraint::Pic] {
            let mut a = agent(constraint, 3);
            let mut b = agent(constraint, 3);
            let (mut rng_a, mut rng_b) = (crate::rng::seeded(9), crate::rng::seeded(9));
            let rows: Vec<usize> = (0..16).collect();
            for _ in 0..6 {
                let ma = a.update(&batch(&rows, 40), &mut rng_a).expect("update");
                let mb = b.update(&batch(&rows, 40), &mut rng_b).expect("update");
                assert_eq!(ma, mb);
            }
            assert_eq!(a.nets.actor.params(), b.nets.actor.params());
            assert_eq!(a.nets.critics[1].params(), b.nets.critics[1].params());
        }
    }

    #[test]
    fn actor_and_targets_update_every_policy_delay_steps() {
        let mut td3 = agent(Constraint::Bc, 0);
        let before = td3.nets.actor.params().to_vec();
        let target_before = td3.nets.critic_targets[0].params().to_vec();
        let rows: Vec<usize> = (0..8).collect();
        let mut rng = crate::rng::seeded(0);
        let first = td3.update(&batch(&rows, 40), &mut rng).expect("update");
        assert_eq!(
            td3.nets.actor.params(),
            &before[..],
            "step 1 updates only the critics"
        );
        assert_eq!(td3.nets.critic_targets[0].params(), &target_before[..]);
        assert!(first.get("actor_loss").is_none());
        let second = td3.update(&batch(&rows, 40), &mut rng).expect("update");
        assert_ne!(
            td3.nets.actor.params(),
            &before[..],
            "step 2 updates the actor"
        );
        assert_ne!(td3.nets.critic_targets[0].params(), &target_before[..]);
        assert!(second.get("actor_loss").is_some());
    }

    #[test]
    fn pic_td3_needs_its_peer_index_to_train() {
        let mut td3 = Td3::new(
            small_config(Constraint::Pic),
            OBS,
            ACT,
            None,
            &mut crate::rng::seeded(0),
        )
        .expect("builds without peers");
        let rows: Vec<usize> = (0..4).collect();
        let mut rng = crate::rng::seeded(0);
        td3.update(&batch(&rows, 40), &mut rng)
            .expect("a critic-only step needs no peers");
        let err = td3.update(&batch(&rows, 40), &mut rng).unwrap_err();
        assert!(matches!(err, AlgoError::MissingPeerIndex));
    }

    /// The actor loss of Eq. 9 (or TD3+BC's) at the current parameters with λ held fixed.
    fn actor_loss(td3: &Td3, batch: &Batch, lambda: f32, a_star: &[f32]) -> f64 {
        let b = batch.size;
        let mut ws = td3.nets.actor.workspace(b);
        let pi = td3
            .nets
            .actor
            .forward(&batch.observations, b, &mut ws)
            .to_vec();
        let mut inputs = Vec::new();
        fill_state_actions(&batch.observations, OBS, &pi, ACT, b, &mut inputs);
        let mut cws = td3.nets.critics[0].workspace(b);
        let q = td3.nets.critics[0].forward(&inputs, b, &mut cws);
        let q_term = -f64::from(lambda) * q.iter().map(|&x| f64::from(x)).sum::<f64>() / b as f64;
        let constraint = match td3.config.constraint {
            Constraint::Bc => {
                pi.iter()
                    .zip(&batch.actions)
                    .map(|(p, a)| f64::from((p - a) * (p - a)))
                    .sum::<f64>()
                    / (b * ACT) as f64
            }
            Constraint::Pic => {
                let mut scratch = vec![0.0; b * ACT];
                f64::from(pic_term(&pi, a_star, ACT, &td3.config.pic, &mut scratch))
            }
            Constraint::None => 0.0,
        };
        q_term + constraint
    }

    #[test]
    fn actor_gradient_matches_finite_difference_of_the_actor_loss() {
        for constraint in [Constraint::Bc, Constraint::Pic] {
            let mut td3 = agent(constraint, 5);
            let rows: Vec<usize> = (0..12).collect();
            let batch = batch(&rows, 40);
            let params = td3.nets.actor.params().to_vec();
            if constraint == Constraint::Pic {
                let candidates = td3.candidates.clone().expect("candidates");
                td3.select_a_star(&batch, &candidates);
            }
            let a_star = td3.scratch.pic.a_star().to_vec();
            let mut metrics = Metrics::default();
            td3.update_actor(&batch, &mut metrics);
            let lambda = metrics.get("lambda").expect("lambda") as f32;
            let grads = td3.scratch.td3.actor_grads.clone();
            td3.nets.actor.set_params(&params).expect("restore");

            let eps = 1e-3;
            let mut checked = 0;
            for i in (0..params.len()).step_by(7) {
                let mut plus = params.clone();
                let mut minus = params.clone();
                plus[i] += eps;
                minus[i] -= eps;
                td3.nets.actor.set_params(&plus).expect("set");
                let up = actor_loss(&td3, &batch, lambda, &a_star);
                td3.nets.actor.set_params(&minus).expect("set");
                let down = actor_loss(&td3, &batch, lambda, &a_star);
                let numeric = (up - down) / (2.0 * f64::from(eps));
                let analytic = f64::from(grads[i]);
                assert!(
                    (numeric - analytic).abs() <= 2e-3 + 5e-2 * analytic.abs(),
                    "{constraint:?} parameter {i}: numeric {numeric}, analytic {analytic}"
                );
                checked += 1;
            }
            assert!(checked > 20);
        }
    }

    #[test]
    fn critics_learn_a_one_step_reward() {
        // Terminal transitions whose reward is a smooth function of the action: Q must fit it.
        let mut td3 = agent(Constraint::Bc, 2);
        let mut rng = crate::rng::seeded(4);
        let rows: Vec<usize> = (0..40).collect();
        let mut b = batch(&rows, 40);
        b.not_done.fill(0.0);
        for i in 0..b.size {
            b.rewards[i] = 0.5 + 0.5 * b.actions[i * ACT];
        }
        for _ in 0..1500 {
            td3.update(&b, &mut rng).expect("update");
        }
        let mut q = vec![0.0; b.size];
        td3.min_q(&b.observations, &b.actions, b.size, &mut q);
        for (i, (q, r)) in q.iter().zip(&b.rewards).enumerate() {
            assert!((q - r).abs() < 0.1, "row {i}: Q {q} vs reward {r}");
        }
    }

    #[test]
    fn unconstrained_actor_gradient_is_that_of_minus_mean_q1() {
        let mut td3 = agent(Constraint::None, 6);
        let rows: Vec<usize> = (0..12).collect();
        let batch = batch(&rows, 40);
        let params = td3.nets.actor.params().to_vec();
        let mut metrics = Metrics::default();
        td3.update_actor(&batch, &mut metrics);
        assert_eq!(metrics.get("lambda"), Some(1.0));
        let q_policy = metrics.get("q_policy").expect("q_policy");
        let loss = metrics.get("actor_loss").expect("actor_loss");
        assert!((loss + q_policy).abs() < 1e-6, "{loss} vs -{q_policy}");
        let grads = td3.scratch.td3.actor_grads.clone();

        let eps = 1e-3;
        for i in (0..params.len()).step_by(11) {
            let mut plus = params.clone();
            let mut minus = params.clone();
            plus[i] += eps;
            minus[i] -= eps;
            td3.nets.actor.set_params(&plus).expect("set");
            let up = actor_loss(&td3, &batch, 1.0, &[]);
            td3.nets.actor.set_params(&minus).expect("set");
            let down = actor_loss(&td3, &batch, 1.0, &[]);
            let numeric = (up - down) / (2.0 * f64::from(eps));
            let analytic = f64::from(grads[i]);
            assert!(
                (numeric - analytic).abs() <= 2e-3 + 5e-2 * analytic.abs(),
                "parameter {i}: numeric {numeric}, analytic {analytic}"
            );
        }
    }

    #[test]
    fn explore_is_pi_plus_clipped_gaussian_noise() {
        let mut td3 = agent(Constraint::None, 1);
        let (obs, _) = random_rows(500, 8);
        let mut pi = vec![0.0; 500 * ACT];
        td3.policy().act(&obs, 500, &mut pi);

        td3.config.exploration_noise = 0.0;
        let mut actions = vec![0.0; 500 * ACT];
        td3.explore(&obs, 500, &mut crate::rng::seeded(2), &mut actions);
        assert_eq!(
            actions, pi,
            "without noise explore is the deterministic policy"
        );

        td3.config.exploration_noise = 0.1;
        td3.explore(&obs, 500, &mut crate::rng::seeded(2), &mut actions);
        let mut again = vec![0.0; 500 * ACT];
        td3.explore(&obs, 500, &mut crate::rng::seeded(2), &mut again);
        assert_eq!(actions, again, "the noise comes from the rng alone");
        assert!(actions.iter().all(|a| (-1.0..=1.0).contains(a)));
        let unclipped: Vec<f64> = actions
            .iter()
            .zip(&pi)
            .filter(|(a, _)| a.abs() < 1.0)
            .map(|(a, p)| f64::from(a - p))
            .collect();
        let n = unclipped.len() as f64;
        let mean = unclipped.iter().sum::<f64>() / n;
        let std = (unclipped.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(
            n > 500.0,
            "most of the 1000 components stay inside the bounds"
        );
        assert!(
            mean.abs() < 0.02 && (std - 0.1).abs() < 0.02,
            "mean {mean}, std {std}"
        );
    }
}
