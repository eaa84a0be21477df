//! Pieces the algorithms of this module share: the layer list of a network, the check of
//! `hidden`, `[s, a]` critic inputs, the min over a list of critics, the evaluation policies of
//! deterministic and tanh-Gaussian actors, and reading a checkpoint back (a missing tensor or
//! counter becomes [`AlgoError::MissingTensor`], an Adam's state lives under
//! `{prefix}_adam_m`, `{prefix}_adam_v` and `{prefix}_adam_t`).

use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::pic::CriticAggregation;
use super::{AlgoError, NamedTensor, Policy};
use crate::data::Batch;
use crate::nn::{
    Adam, EnsembleMlp, Mlp, MlpWorkspace, OutputActivation, TanhGaussianPolicy, concat_columns,
    min_over_members, right_columns, soft_update,
};
use crate::rng::Rng;

/// `[input, hidden.., output]`.
pub(crate) fn layer_sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    std::iter::once(input)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(output))
        .collect()
}

/// Rejects an empty hidden-layer list or a zero size.
pub(crate) fn validate_hidden(hidden: &[usize]) -> Result<(), AlgoError> {
    if hidden.is_empty() || hidden.contains(&0) {
        return Err(AlgoError::InvalidConfig {
            field: "hidden",
            value: format!("{hidden:?}"),
            rule: "non-empty, no zero size",
        });
    }
    Ok(())
}

/// Resizes `out` to `[rows, obs_dim + act_dim]` and fills each row with `[s, a]`.
pub(crate) fn fill_state_actions(
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    rows: usize,
    out: &mut Vec<f32>,
) {
    out.resize(rows * (obs_dim + act_dim), 0.0);
    concat_columns(observations, obs_dim, actions, act_dim, rows, out);
}

/// The `[s, a]` rows of `rows` pairs, `[rows, obs_dim + act_dim]`.
pub(crate) fn state_action_rows(
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    rows: usize,
) -> Vec<f32> {
    let mut inputs = Vec::new();
    fill_state_actions(observations, obs_dim, actions, act_dim, rows, &mut inputs);
    inputs
}

/// Every critic's Q(s, a) for `rows` pairs, critic-major `[critics, rows]`: the
/// `Algorithm::critic_values` of every algorithm whose critics are separate networks.
pub(crate) fn critic_values(
    critics: &[Mlp],
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    rows: usize,
) -> Vec<f32> {
    let inputs = state_action_rows(observations, obs_dim, actions, act_dim, rows);
    let mut values = Vec::with_capacity(critics.len() * rows);
    for critic in critics {
        let mut ws = critic.workspace(rows);
        values.extend_from_slice(critic.forward(&inputs, rows, &mut ws));
    }
    values
}

/// min over `critics` of Q(s, a) for `rows` pairs, into `out[..rows]`: the `Algorithm::min_q`
/// of every algorithm whose critics are separate networks.
pub(crate) fn critics_min_q(
    critics: &[Mlp],
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    rows: usize,
    out: &mut [f32],
) {
    let inputs = state_action_rows(observations, obs_dim, actions, act_dim, rows);
    let mut workspaces: Vec<MlpWorkspace> = critics.iter().map(|c| c.workspace(rows)).collect();
    min_over_critics(critics, &mut workspaces, &inputs, rows, out);
}

/// Every critic's Q for `n` rows `inputs`, the critics in parallel, each on its own workspace.
fn critic_outputs<'w>(
    critics: &[Mlp],
    workspaces: &'w mut [MlpWorkspace],
    inputs: &[f32],
    n: usize,
) -> Vec<&'w [f32]> {
    critics
        .par_iter()
        .zip(workspaces.par_iter_mut())
        .map(|(critic, ws)| critic.forward(inputs, n, ws))
        .collect()
}

/// min over `critics` of Q for `n` rows `inputs` (`[n, obs_dim + act_dim]`), into `out[..n]`.
/// The critics run in parallel, each on its own workspace, and are combined in critic order.
pub(crate) fn min_over_critics(
    critics: &[Mlp],
    workspaces: &mut [MlpWorkspace],
    inputs: &[f32],
    n: usize,
    out: &mut [f32],
) {
    let outputs = critic_outputs(critics, workspaces, inputs, n);
    out[..n].fill(f32::INFINITY);
    for q in outputs {
        for (o, &qi) in out[..n].iter_mut().zip(q) {
            *o = o.min(qi);
        }
    }
}

/// PIC's score of `n` rows `[s, a]`: `aggregation` over the critics `chosen`, into `out[..n]`.
pub(crate) fn score_over_critics(
    critics: &[Mlp],
    workspaces: &mut [MlpWorkspace],
    inputs: &[f32],
    n: usize,
    aggregation: CriticAggregation,
    chosen: &[usize],
    out: &mut [f32],
) {
    let outputs = critic_outputs(critics, workspaces, inputs, n);
    aggregation.aggregate(chosen, |i| outputs[i], &mut out[..n]);
}

/// min over the members of an ensemble critic of Q(s, a) for `rows` pairs, into `out[..rows]`:
/// the `Algorithm::min_q` of every algorithm whose critics are one [`EnsembleMlp`].
pub(crate) fn ensemble_min_q(
    critics: &EnsembleMlp,
    observations: &[f32],
    obs_dim: usize,
    actions: &[f32],
    act_dim: usize,
    rows: usize,
    out: &mut [f32],
) {
    let inputs = state_action_rows(observations, obs_dim, actions, act_dim, rows);
    let mut ws = critics.workspace(rows);
    let q = critics.forward(&inputs, rows, &mut ws);
    min_over_members(q, critics.num_members(), &mut out[..rows]);
}

/// π(s) of a deterministic actor network, as used at evaluation.
pub(crate) struct ActorPolicy {
    pub(crate) actor: Mlp,
}

impl Policy for ActorPolicy {
    fn act(&self, observations: &[f32], rows: usize, actions: &mut [f32]) {
        let mut ws = self.actor.workspace(rows);
        actions.copy_from_slice(self.actor.forward(observations, rows, &mut ws));
    }
}

/// tanh(μ(s)) of a tanh-Gaussian actor, the deterministic action used at evaluation.
pub(crate) struct TanhMeanPolicy {
    pub(crate) actor: TanhGaussianPolicy,
}

impl Policy for TanhMeanPolicy {
    fn act(&self, observations: &[f32], rows: usize, actions: &mut [f32]) {
        let mut ws = self.actor.workspace(rows);
        actions.copy_from_slice(self.actor.deterministic_action(observations, rows, &mut ws));
    }
}

/// The lookups [`super::Algorithm::load`] is handed, answering a missing name with
/// [`AlgoError::MissingTensor`].
pub(crate) struct CheckpointReader<'a> {
    tensor: &'a dyn Fn(&str) -> Option<Vec<f32>>,
    counter: &'a dyn Fn(&str) -> Option<u64>,
}

impl<'a> CheckpointReader<'a> {
    /// Wraps the tensor and counter lookups of a checkpoint.
    pub(crate) fn new(
        tensor: &'a dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &'a dyn Fn(&str) -> Option<u64>,
    ) -> Self {
        Self { tensor, counter }
    }

    /// The tensor called `name`.
    pub(crate) fn tensor(&self, name: &str) -> Result<Vec<f32>, AlgoError> {
        (self.tensor)(name).ok_or_else(|| AlgoError::MissingTensor(name.to_string()))
    }

    /// The counter called `name`.
    pub(crate) fn counter(&self, name: &str) -> Result<u64, AlgoError> {
        (self.counter)(name).ok_or_else(|| AlgoError::MissingTensor(name.to_string()))
    }

    /// Restores `adam` from `{prefix}_adam_m`, `{prefix}_adam_v` and `{prefix}_adam_t`.
    pub(crate) fn restore_adam(&self, prefix: &str, adam: &mut Adam) -> Result<(), AlgoError> {
        adam.restore(
            &self.tensor(&format!("{prefix}_adam_m"))?,
            &self.tensor(&format!("{prefix}_adam_v"))?,
            self.counter(&format!("{prefix}_adam_t"))?,
        )?;
        Ok(())
    }
}

/// Separate critics with their own targets and optimisers (TD3, IQL, PRDC), checkpointed as
/// `critic_{i}`, `critic_target_{i}` and `critic_{i}_adam_{m,v,t}`.
pub(crate) struct CriticSet<'a> {
    pub(crate) critics: &'a [Mlp],
    pub(crate) targets: &'a [Mlp],
    pub(crate) optimizers: &'a [Adam],
}

impl CriticSet<'_> {
    /// Appends every critic's parameters, target and Adam moments to `tensors`.
    pub(crate) fn push_tensors(&self, tensors: &mut Vec<NamedTensor>) {
        let members = self.critics.iter().zip(self.targets).zip(self.optimizers);
        for (i, ((critic, target), optimizer)) in members.enumerate() {
            tensors.push(NamedTensor::new(format!("critic_{i}"), critic.params()));
            tensors.push(NamedTensor::new(
                format!("critic_target_{i}"),
                target.params(),
            ));
            tensors.push(NamedTensor::new(
                format!("critic_{i}_adam_m"),
                optimizer.first_moment(),
            ));
            tensors.push(NamedTensor::new(
                format!("critic_{i}_adam_v"),
                optimizer.second_moment(),
            ));
        }
    }

    /// Appends every critic optimiser's step count to `counters`.
    pub(crate) fn push_counters(&self, counters: &mut Vec<(String, u64)>) {
        for (i, optimizer) in self.optimizers.iter().enumerate() {
            counters.push((format!("critic_{i}_adam_t"), optimizer.step_count()));
        }
    }
}

/// Restores what [`CriticSet::push_tensors`] and [`CriticSet::push_counters`] saved.
pub(crate) fn load_critics(
    checkpoint: &CheckpointReader<'_>,
    critics: &mut [Mlp],
    targets: &mut [Mlp],
    optimizers: &mut [Adam],
) -> Result<(), AlgoError> {
    let members = critics.iter_mut().zip(targets).zip(optimizers);
    for (i, ((critic, target), optimizer)) in members.enumerate() {
        critic.set_params(&checkpoint.tensor(&format!("critic_{i}"))?)?;
        target.set_params(&checkpoint.tensor(&format!("critic_target_{i}"))?)?;
        checkpoint.restore_adam(&format!("critic_{i}"), optimizer)?;
    }
    Ok(())
}

/// The networks of a TD3-style agent (TD3+BC / PIC-TD3, PRDC): a deterministic tanh actor with
/// its target and Adam, the critics with their targets and Adams, and the update count. A
/// checkpoint holds them as `actor`, `actor_target`, `actor_adam_{m,v,t}`, the tensors of a
/// [`CriticSet`], and `iterations`.
pub(crate) struct Td3Networks {
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) actor: Mlp,
    pub(crate) actor_target: Mlp,
    pub(crate) actor_optimizer: Adam,
    pub(crate) critics: Vec<Mlp>,
    pub(crate) critic_targets: Vec<Mlp>,
    pub(crate) critic_optimizers: Vec<Adam>,
    /// Critic updates so far (TD3's `total_it`).
    pub(crate) iterations: u64,
}

/// The shape and learning rates of [`Td3Networks`].
pub(crate) struct Td3Shape<'a> {
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) hidden: &'a [usize],
    pub(crate) num_critics: usize,
    pub(crate) actor_lr: f32,
    pub(crate) critic_lr: f32,
}

impl Td3Networks {
    /// Fresh weights from `rng` (actor first, then each critic); targets start as copies.
    pub(crate) fn new(shape: &Td3Shape<'_>, rng: &mut Rng) -> Result<Self, AlgoError> {
        let (obs_dim, act_dim) = (shape.obs_dim, shape.act_dim);
        let actor = Mlp::new(
            &layer_sizes(obs_dim, shape.hidden, act_dim),
            OutputActivation::Tanh,
            rng,
        )?;
        let critic_sizes = layer_sizes(obs_dim + act_dim, shape.hidden, 1);
        let critics = (0..shape.num_critics)
            .map(|_| Mlp::new(&critic_sizes, OutputActivation::Identity, rng))
            .collect::<Result<Vec<_>, _>>()?;
        let adam = |lr: f32, n: usize| Adam::with_lr(n, lr);
        Ok(Self {
            obs_dim,
            act_dim,
            actor_optimizer: adam(shape.actor_lr, actor.num_params()),
            critic_optimizers: critics
                .iter()
                .map(|c| adam(shape.critic_lr, c.num_params()))
                .collect(),
            actor_target: actor.clone(),
            critic_targets: critics.clone(),
            actor,
            critics,
            iterations: 0,
        })
    }

    fn critic_set(&self) -> CriticSet<'_> {
        CriticSet {
            critics: &self.critics,
            targets: &self.critic_targets,
            optimizers: &self.critic_optimizers,
        }
    }

    /// The `Algorithm::tensors` of the agent.
    pub(crate) fn tensors(&self) -> Vec<NamedTensor> {
        let mut tensors = vec![
            NamedTensor::new("actor", self.actor.params()),
            NamedTensor::new("actor_target", self.actor_target.params()),
            NamedTensor::new("actor_adam_m", self.actor_optimizer.first_moment()),
            NamedTensor::new("actor_adam_v", self.actor_optimizer.second_moment()),
        ];
        self.critic_set().push_tensors(&mut tensors);
        tensors
    }

    /// The `Algorithm::counters` of the agent.
    pub(crate) fn counters(&self) -> Vec<(String, u64)> {
        let mut counters = vec![
            ("iterations".to_string(), self.iterations),
            (
                "actor_adam_t".to_string(),
                self.actor_optimizer.step_count(),
            ),
        ];
        self.critic_set().push_counters(&mut counters);
        counters
    }

    /// The `Algorithm::load` of the agent: restores what [`Self::tensors`] and
    /// [`Self::counters`] saved.
    pub(crate) fn load(
        &mut self,
        tensor: &dyn Fn(&str) -> Option<Vec<f32>>,
        counter: &dyn Fn(&str) -> Option<u64>,
    ) -> Result<(), AlgoError> {
        let checkpoint = CheckpointReader::new(tensor, counter);
        self.actor.set_params(&checkpoint.tensor("actor")?)?;
        self.actor_target
            .set_params(&checkpoint.tensor("actor_target")?)?;
        checkpoint.restore_adam("actor", &mut self.actor_optimizer)?;
        load_critics(
            &checkpoint,
            &mut self.critics,
            &mut self.critic_targets,
            &mut self.critic_optimizers,
        )?;
        self.iterations = checkpoint.counter("iterations")?;
        Ok(())
    }

    /// The `Algorithm::min_q` of the agent.
    pub(crate) fn min_q(
        &self,
        observations: &[f32],
        actions: &[f32],
        rows: usize,
        out: &mut [f32],
    ) {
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

    /// dL/dφ of L = −λ·mean_b Q1(s_b, π(s_b)) plus a constraint whose dL/dπ is already in
    /// `scratch.d_constraint`, into `scratch.actor_grads`. Needs this batch's forward passes of
    /// the actor (`scratch.actor`) and of critic 0 on [s, π(s)] (`scratch.critics[0]`).
    pub(crate) fn actor_gradient(&self, scratch: &mut Td3Scratch, lambda: f32, batch: usize) {
        let (obs_dim, act_dim) = (self.obs_dim, self.act_dim);
        let s = scratch;
        s.d_q.clear();
        s.d_q.resize(batch, -lambda / batch as f32);
        s.d_state_actions.resize(batch * (obs_dim + act_dim), 0.0);
        self.critics[0].grad_input(&mut s.critics[0], &s.d_q, &mut s.d_state_actions);
        s.d_actions.resize(batch * act_dim, 0.0);
        right_columns(
            &s.d_state_actions,
            obs_dim + act_dim,
            obs_dim,
            batch,
            &mut s.d_actions,
        );
        for (d, c) in s.d_actions.iter_mut().zip(&s.d_constraint) {
            *d += c;
        }
        self.actor
            .backward(&mut s.actor, &s.d_actions, &mut s.actor_grads, None);
    }

    /// θ′_i ← τθ_i + (1 − τ)θ′_i, φ′ ← τφ + (1 − τ)φ′ (Algorithm 2's target update).
    pub(crate) fn soft_update_targets(&mut self, tau: f32) {
        for (target, critic) in self.critic_targets.iter_mut().zip(&self.critics) {
            soft_update(target, critic, tau);
        }
        soft_update(&mut self.actor_target, &self.actor, tau);
    }
}

/// The buffers of a TD3-style update, kept between steps so that a step allocates nothing.
pub(crate) struct Td3Scratch {
    pub(crate) actor: MlpWorkspace,
    pub(crate) actor_target: MlpWorkspace,
    pub(crate) critics: Vec<MlpWorkspace>,
    pub(crate) critic_targets: Vec<MlpWorkspace>,
    /// π(s) or a′, `[batch, act_dim]`.
    pub(crate) actions: Vec<f32>,
    /// `[s, a]` rows for the critics, `[batch, obs_dim + act_dim]`.
    pub(crate) state_actions: Vec<f32>,
    /// y, the TD target, `[batch]`.
    pub(crate) q_target: Vec<f32>,
    /// dL/dQ, `[batch]`.
    pub(crate) d_q: Vec<f32>,
    /// dL/d[s, a], `[batch, obs_dim + act_dim]`.
    pub(crate) d_state_actions: Vec<f32>,
    /// dL/dπ(s), `[batch, act_dim]`.
    pub(crate) d_actions: Vec<f32>,
    /// dL/dπ(s) of the constraint term alone.
    pub(crate) d_constraint: Vec<f32>,
    pub(crate) actor_grads: Vec<f32>,
    /// dL/dQ_i of each critic's own loss, `[critics][batch]`.
    pub(crate) critic_d_q: Vec<Vec<f32>>,
    /// dL/dθ_i of each critic.
    pub(crate) critic_grads: Vec<Vec<f32>>,
}

impl Td3Scratch {
    /// Empty buffers sized for `nets`' parameters.
    pub(crate) fn new(nets: &Td3Networks) -> Self {
        let critics = &nets.critics;
        Self {
            actor: nets.actor.workspace(1),
            actor_target: nets.actor.workspace(1),
            critics: critics.iter().map(|c| c.workspace(1)).collect(),
            critic_targets: critics.iter().map(|c| c.workspace(1)).collect(),
            actions: Vec::new(),
            state_actions: Vec::new(),
            q_target: Vec::new(),
            d_q: Vec::new(),
            d_state_actions: Vec::new(),
            d_actions: Vec::new(),
            d_constraint: Vec::new(),
            actor_grads: vec![0.0; nets.actor.num_params()],
            critic_d_q: vec![Vec::new(); critics.len()],
            critic_grads: critics.iter().map(|c| vec![0.0; c.num_params()]).collect(),
        }
    }
}

/// TD3's target smoothing and discount, the settings of [`Td3Critics`] that are not networks.
pub(crate) struct Td3Targets {
    pub(crate) discount: f32,
    pub(crate) target_noise: f32,
    pub(crate) target_noise_clip: f32,
}

impl Td3Networks {
    /// TD3's critic half: the networks and `scratch`, borrowed for one step.
    pub(crate) fn critic_half<'a>(
        &'a mut self,
        targets: &Td3Targets,
        scratch: &'a mut Td3Scratch,
    ) -> Td3Critics<'a> {
        Td3Critics {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            discount: targets.discount,
            target_noise: targets.target_noise,
            target_noise_clip: targets.target_noise_clip,
            actor_target: &self.actor_target,
            critics: &mut self.critics,
            critic_targets: &self.critic_targets,
            critic_optimizers: &mut self.critic_optimizers,
            actor_target_ws: &mut scratch.actor_target,
            critic_ws: &mut scratch.critics,
            critic_target_ws: &mut scratch.critic_targets,
            actions: &mut scratch.actions,
            state_actions: &mut scratch.state_actions,
            q_target: &mut scratch.q_target,
            d_q: &mut scratch.critic_d_q,
            critic_grads: &mut scratch.critic_grads,
        }
    }
}

/// TD3's critic half (clipped double-Q target with target policy smoothing, then one Adam step
/// per critic), shared by TD3+BC / PIC-TD3 and PRDC: their networks and buffers, borrowed for
/// one update. The critics are independent within a step, so each runs on its own rayon task;
/// their results are combined in critic order, so the outcome does not depend on the threads.
pub(crate) struct Td3Critics<'a> {
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) discount: f32,
    pub(crate) target_noise: f32,
    pub(crate) target_noise_clip: f32,
    pub(crate) actor_target: &'a Mlp,
    pub(crate) critics: &'a mut [Mlp],
    pub(crate) critic_targets: &'a [Mlp],
    pub(crate) critic_optimizers: &'a mut [Adam],
    pub(crate) actor_target_ws: &'a mut MlpWorkspace,
    pub(crate) critic_ws: &'a mut [MlpWorkspace],
    pub(crate) critic_target_ws: &'a mut [MlpWorkspace],
    pub(crate) actions: &'a mut Vec<f32>,
    pub(crate) state_actions: &'a mut Vec<f32>,
    pub(crate) q_target: &'a mut Vec<f32>,
    /// One dL/dQ buffer per critic.
    pub(crate) d_q: &'a mut [Vec<f32>],
    /// One gradient buffer per critic.
    pub(crate) critic_grads: &'a mut [Vec<f32>],
}

impl Td3Critics<'_> {
    /// y = r + γ · not_done · min_i Q′_i(s′, a′), a′ = clip(π′(s′) + clip(ε, −c, c), −1, 1),
    /// ε ~ N(0, σ²) (TD3's target policy smoothing; Algorithm 2's target of L(θ_i)).
    pub(crate) fn compute_q_target(&mut self, batch: &Batch, rng: &mut Rng) {
        let b = batch.size;
        let next_actions =
            self.actor_target
                .forward(&batch.next_observations, b, self.actor_target_ws);
        self.actions.clear();
        self.actions.extend_from_slice(next_actions);
        let clip = self.target_noise_clip;
        for a in self.actions.iter_mut() {
            let noise: f32 = StandardNormal.sample(rng);
            *a = (*a + (noise * self.target_noise).clamp(-clip, clip)).clamp(-1.0, 1.0);
        }
        fill_state_actions(
            &batch.next_observations,
            self.obs_dim,
            self.actions,
            self.act_dim,
            b,
            self.state_actions,
        );
        self.q_target.resize(b, 0.0);
        min_over_critics(
            self.critic_targets,
            self.critic_target_ws,
            self.state_actions,
            b,
            self.q_target,
        );
        for i in 0..b {
            self.q_target[i] =
                batch.rewards[i] + batch.not_done[i] * self.discount * self.q_target[i];
        }
    }

    /// L(θ_i) = E[(y − Q_θi(s, a))²] for every critic, one Adam step each (Algorithm 2).
    pub(crate) fn update_critics(&mut self, batch: &Batch) -> (f32, f32) {
        let b = batch.size;
        fill_state_actions(
            &batch.observations,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            b,
            self.state_actions,
        );
        let (state_actions, q_target) = (&*self.state_actions, &*self.q_target);
        let per_critic: Vec<(f64, f64)> = self
            .critics
            .par_iter_mut()
            .zip(self.critic_ws.par_iter_mut())
            .zip(self.critic_optimizers.par_iter_mut())
            .zip(self.d_q.par_iter_mut())
            .zip(self.critic_grads.par_iter_mut())
            .map(|((((critic, ws), optimizer), d_q), grads)| {
                d_q.resize(b, 0.0);
                let (mut loss, mut q_sum) = (0.0f64, 0.0f64);
                let q = critic.forward(state_actions, b, ws);
                for ((d_q, &qi), &y) in d_q.iter_mut().zip(q).zip(q_target) {
                    let error = qi - y;
                    loss += f64::from(error * error) / b as f64;
                    q_sum += f64::from(qi);
                    *d_q = 2.0 * error / b as f32;
                }
                critic.backward(ws, d_q, grads, None);
                optimizer.step(critic.params_mut(), grads);
                (loss, q_sum)
            })
            .collect();
        let loss: f64 = per_critic.iter().map(|p| p.0).sum();
        let q_sum: f64 = per_critic.iter().map(|p| p.1).sum();
        let q_mean = q_sum / (b * self.critics.len()) as f64;
        (loss as f32, q_mean as f32)
    }
}
