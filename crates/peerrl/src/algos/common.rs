//! Pieces the algorithms of this module share: the layer list of a network, the check of
//! `hidden`, `[s, a]` critic inputs, noise draws and batch means, the min over a
//! list of critics, the evaluation policies of deterministic and tanh-Gaussian actors, the
//! tanh-Gaussian actor of SAC-N, CQL and BEAR (its Adam, its exploration, and the
//! reparameterised samples scored by an ensemble critic that their actor losses and soft TD
//! targets are built from), and reading a checkpoint back (a missing tensor or counter becomes
//! [`AlgoError::MissingTensor`], an Adam's state lives under `{prefix}_adam_m`,
//! `{prefix}_adam_v` and `{prefix}_adam_t`).

use rand::Rng as _;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;

use super::pic::{
    CandidateActions, CandidateScoring, CriticAggregation, PicWorkspace, best_candidates,
};
use super::{AlgoError, NamedTensor, Policy, PolicyStructure};
use crate::data::Batch;
use crate::nn::{
    Adam, EnsembleMlp, EnsembleWorkspace, Mlp, MlpWorkspace, OutputActivation, PolicyWorkspace,
    TanhGaussianPolicy, Temperature, argmin_over_members, concat_columns, min_over_members,
    right_columns, soft_update,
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

/// Fills `buffer` with `len` standard-normal draws from `rng`, in order, each clipped to
/// `±clip` if given.
pub(crate) fn fill_normal(buffer: &mut Vec<f32>, len: usize, clip: Option<f32>, rng: &mut Rng) {
    buffer.resize(len, 0.0);
    for x in buffer.iter_mut() {
        let draw: f32 = rng.sample(StandardNormal);
        *x = match clip {
            Some(c) => draw.clamp(-c, c),
            None => draw,
        };
    }
}

/// The mean of `values`, summed in f64.
pub(crate) fn mean(values: &[f32]) -> f64 {
    values.iter().map(|&v| f64::from(v)).sum::<f64>() / values.len() as f64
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

/// The [`CriticScores`](super::pic::CriticScores) of critics kept as separate networks: critic
/// `named[j]`'s Q of the `n` rows `inputs` into `out[j * n..(j + 1) * n]`, the named critics
/// running in parallel, each on its own workspace.
pub(crate) fn named_critic_scores(
    critics: &[Mlp],
    workspaces: &mut [MlpWorkspace],
    named: &[usize],
    inputs: &[f32],
    n: usize,
    out: &mut [f32],
) {
    let outputs: Vec<(usize, &[f32])> = critics
        .par_iter()
        .zip(workspaces.par_iter_mut())
        .enumerate()
        .filter(|(i, _)| named.contains(i))
        .map(|(i, (critic, ws))| (i, critic.forward(inputs, n, ws)))
        .collect();
    for (j, &i) in named.iter().enumerate() {
        let (_, q) = outputs
            .iter()
            .find(|(k, _)| *k == i)
            .expect("a named critic exists");
        out[j * n..(j + 1) * n].copy_from_slice(&q[..n]);
    }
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

    fn structure(&self) -> PolicyStructure<'_> {
        PolicyStructure::Network(&self.actor)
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

    fn structure(&self) -> PolicyStructure<'_> {
        PolicyStructure::TanhMean(&self.actor)
    }
}

/// A tanh-Gaussian actor π_φ with its Adam, as SAC-N, CQL and BEAR train it.
pub(crate) struct GaussianActor {
    pub(crate) policy: TanhGaussianPolicy,
    pub(crate) optimizer: Adam,
    /// The buffers of exploration's samples.
    explore: PolicyWorkspace,
}

impl GaussianActor {
    /// `policy` with an Adam of learning rate `lr` and otherwise default settings.
    pub(crate) fn new(policy: TanhGaussianPolicy, lr: f32) -> Self {
        Self {
            optimizer: Adam::with_lr(policy.num_params(), lr),
            explore: policy.workspace(1),
            policy,
        }
    }

    /// One Adam step on φ along `grads`.
    pub(crate) fn step(&mut self, grads: &[f32]) {
        self.optimizer.step(self.policy.params_mut(), grads);
    }

    /// A sample a = tanh(μ(s) + σ(s)·ε) for each of `rows` observations, ε ~ N(0, I) drawn from
    /// `rng`: the `Algorithm::explore` of a stochastic actor.
    pub(crate) fn explore(
        &mut self,
        observations: &[f32],
        rows: usize,
        rng: &mut Rng,
        actions: &mut [f32],
    ) {
        let (sampled, _) = self
            .policy
            .sample(observations, rows, rng, &mut self.explore);
        actions.copy_from_slice(sampled);
    }

    /// tanh(μ(s)), the evaluated policy.
    pub(crate) fn mean_policy(&self) -> Box<dyn Policy> {
        Box::new(TanhMeanPolicy {
            actor: self.policy.clone(),
        })
    }

    /// `actor` and `actor_adam_{m,v}`; the step count is `adam_counter("actor", ..)`.
    pub(crate) fn tensors(&self) -> [NamedTensor; 3] {
        [
            NamedTensor::new("actor", self.policy.params()),
            NamedTensor::new("actor_adam_m", self.optimizer.first_moment()),
            NamedTensor::new("actor_adam_v", self.optimizer.second_moment()),
        ]
    }

    /// Restores φ and its Adam from `actor` and `actor_adam_{m,v,t}`.
    pub(crate) fn load(&mut self, checkpoint: &CheckpointReader<'_>) -> Result<(), AlgoError> {
        self.policy
            .network_mut()
            .set_params(&checkpoint.tensor("actor")?)?;
        checkpoint.restore_adam("actor", &mut self.optimizer)
    }
}

/// `log_alpha` and `log_alpha_adam_{m,v}` of an entropy temperature; its step count is
/// `adam_counter("log_alpha", ..)`.
pub(crate) fn temperature_tensors(temperature: &Temperature) -> [NamedTensor; 3] {
    [
        NamedTensor::new("log_alpha", &[temperature.log_alpha()]),
        NamedTensor::new("log_alpha_adam_m", temperature.adam().first_moment()),
        NamedTensor::new("log_alpha_adam_v", temperature.adam().second_moment()),
    ]
}

/// `({prefix}_adam_t, steps taken)`, the counter of an Adam that
/// [`CheckpointReader::restore_adam`] reads back.
pub(crate) fn adam_counter(prefix: &str, adam: &Adam) -> (String, u64) {
    (format!("{prefix}_adam_t"), adam.step_count())
}

/// Reparameterised samples ã = tanh(μ(s) + σ(s)·ε) of a tanh-Gaussian actor for given ε with
/// their log π(ã|s), optionally scored by the minimum over the members of an ensemble critic,
/// and the way back to the actor's parameters. They make the actor loss
/// E[α·log π(ã|s) − β·min_i Q_i(s, ã)] of SAC-N, EDAC, EPIC and CQL, and the
/// min_i Q′_i(s′, ã′) − α·log π(ã′|s′) of their soft TD targets.
pub(crate) struct PolicySamples {
    obs_dim: usize,
    act_dim: usize,
    policy: PolicyWorkspace,
    critics: EnsembleWorkspace,
    /// The number of states of the last draw.
    rows: usize,
    /// ã, `[rows, act_dim]`.
    pub(crate) actions: Vec<f32>,
    /// log π(ã|s), `[rows]`.
    pub(crate) log_probs: Vec<f32>,
    /// `[s, ã]`, `[rows, obs_dim + act_dim]`.
    state_actions: Vec<f32>,
    /// min_i Q_i(s, ã), `[rows]`.
    pub(crate) q_min: Vec<f32>,
    /// argmin_i Q_i(s, ã), `[rows]`.
    min_member: Vec<usize>,
    /// dL/dQ_i, `[N, rows]`.
    d_q: Vec<f32>,
    /// dL/d[s, ã], `[rows, obs_dim + act_dim]`.
    d_state_actions: Vec<f32>,
    /// dL/dã, `[rows, act_dim]`: the Q term's after [`Self::min_q_gradient`], to which a loss
    /// adds its other terms.
    pub(crate) d_actions: Vec<f32>,
    /// dL/d log π, `[rows]`.
    d_log_probs: Vec<f32>,
    /// dL/dφ after [`Self::backward`].
    pub(crate) grads: Vec<f32>,
}

impl PolicySamples {
    /// Empty buffers for `actor` and `critics`, grown on the first draw.
    pub(crate) fn new(actor: &TanhGaussianPolicy, critics: &EnsembleMlp) -> Self {
        Self {
            obs_dim: actor.obs_dim(),
            act_dim: actor.act_dim(),
            policy: actor.workspace(1),
            critics: critics.workspace(1),
            rows: 0,
            actions: Vec::new(),
            log_probs: Vec::new(),
            state_actions: Vec::new(),
            q_min: Vec::new(),
            min_member: Vec::new(),
            d_q: Vec::new(),
            d_state_actions: Vec::new(),
            d_actions: Vec::new(),
            d_log_probs: Vec::new(),
            grads: vec![0.0; actor.num_params()],
        }
    }

    /// ã ~ π(·|s) and log π(ã|s) for `rows` states `observations` with the standard-normal
    /// draws `noise` (`[rows, act_dim]`).
    pub(crate) fn sample(
        &mut self,
        actor: &TanhGaussianPolicy,
        observations: &[f32],
        rows: usize,
        noise: &[f32],
    ) {
        let (actions, log_probs) =
            actor.sample_with_noise(observations, rows, noise, &mut self.policy);
        self.actions.clear();
        self.actions.extend_from_slice(actions);
        self.log_probs.clear();
        self.log_probs.extend_from_slice(log_probs);
        self.rows = rows;
    }

    /// As [`Self::sample`], then min_i Q_i(s, ã) over the members of `critics` and the member
    /// that attains it, row by row.
    pub(crate) fn sample_and_score(
        &mut self,
        actor: &TanhGaussianPolicy,
        critics: &EnsembleMlp,
        observations: &[f32],
        rows: usize,
        noise: &[f32],
    ) {
        self.sample(actor, observations, rows, noise);
        fill_state_actions(
            observations,
            self.obs_dim,
            &self.actions,
            self.act_dim,
            rows,
            &mut self.state_actions,
        );
        let q = critics.forward(&self.state_actions, rows, &mut self.critics); // [N, rows]
        self.q_min.resize(rows, 0.0);
        min_over_members(q, critics.num_members(), &mut self.q_min);
        self.min_member.resize(rows, 0);
        argmin_over_members(q, critics.num_members(), &mut self.min_member);
    }

    /// `d_actions` = dL/dã of L = −β·mean_b min_i Q_i(s_b, ã_b) for the last
    /// [`Self::sample_and_score`] with the same `critics`: dL/dQ_i is −β/B on the member that
    /// attains the minimum of each row, 0 elsewhere.
    pub(crate) fn min_q_gradient(&mut self, critics: &EnsembleMlp, beta: f32) {
        let (b, obs_dim, act_dim) = (self.rows, self.obs_dim, self.act_dim);
        self.d_q.clear();
        self.d_q.resize(critics.num_members() * b, 0.0);
        for (row, &member) in self.min_member.iter().enumerate() {
            self.d_q[member * b + row] = -beta / b as f32;
        }
        self.d_state_actions.resize(b * (obs_dim + act_dim), 0.0);
        critics.grad_input(&mut self.critics, &self.d_q, &mut self.d_state_actions);
        self.d_actions.resize(b * act_dim, 0.0);
        right_columns(
            &self.d_state_actions,
            obs_dim + act_dim,
            obs_dim,
            b,
            &mut self.d_actions,
        );
    }

    /// `d_actions` = 0: a loss with no term in ã but its entropy.
    pub(crate) fn zero_action_gradient(&mut self) {
        self.d_actions.clear();
        self.d_actions.resize(self.rows * self.act_dim, 0.0);
    }

    /// `grads` = dL/dφ of the loss whose dL/dã is `d_actions`, plus α·mean_b log π(ã_b|s_b),
    /// through the reparameterisation of the last draw with ε fixed.
    pub(crate) fn backward(&mut self, actor: &TanhGaussianPolicy, alpha: f32) {
        let b = self.rows;
        self.d_log_probs.clear();
        self.d_log_probs.resize(b, alpha / b as f32);
        actor.backward_sample(
            &mut self.policy,
            &self.d_actions,
            &self.d_log_probs,
            &mut self.grads,
        );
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

    /// The one value of the tensor called `name`.
    pub(crate) fn scalar(&self, name: &str) -> Result<f32, AlgoError> {
        self.tensor(name)?
            .first()
            .copied()
            .ok_or_else(|| AlgoError::MissingTensor(name.to_string()))
    }

    /// Restores an entropy temperature from `log_alpha` and `log_alpha_adam_{m,v,t}`.
    pub(crate) fn restore_temperature(
        &self,
        temperature: &mut Temperature,
    ) -> Result<(), AlgoError> {
        temperature.restore(
            self.scalar("log_alpha")?,
            &self.tensor("log_alpha_adam_m")?,
            &self.tensor("log_alpha_adam_v")?,
            self.counter("log_alpha_adam_t")?,
        )?;
        Ok(())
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
            counters.push(adam_counter(&format!("critic_{i}"), optimizer));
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
            adam_counter("actor", &self.actor_optimizer),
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

/// PIC's a* selection by critics kept as separate networks (PIC-TD3's critics, PIC-IQL's
/// target critics): the critics, their workspaces, the scoring rule and PIC's buffers.
pub(crate) struct AStarSelection<'a> {
    pub(crate) critics: &'a [Mlp],
    pub(crate) critic_ws: &'a mut [MlpWorkspace],
    pub(crate) aggregation: CriticAggregation,
    pub(crate) scoring_critics: &'a [usize],
    pub(crate) obs_dim: usize,
    pub(crate) pic: &'a mut PicWorkspace,
}

impl AStarSelection<'_> {
    /// a* for the batch (Eq. 6, without gradient) into PIC's buffers.
    pub(crate) fn select(self, batch: &Batch, candidates: &CandidateActions) {
        let (critics, critic_ws) = (self.critics, self.critic_ws);
        let mut score = |named: &[usize], inputs: &[f32], n: usize, out: &mut [f32]| {
            named_critic_scores(critics, critic_ws, named, inputs, n, out);
        };
        let scoring = CandidateScoring {
            aggregation: self.aggregation,
            critics: self.scoring_critics,
            score: &mut score,
        };
        best_candidates(
            &batch.observations,
            self.obs_dim,
            &batch.indices,
            candidates,
            scoring,
            self.pic,
        );
    }
}

/// TD3's target smoothing and discount, the settings of [`Td3Target`] that are not networks.
pub(crate) struct Td3Targets {
    pub(crate) discount: f32,
    pub(crate) target_noise: f32,
    pub(crate) target_noise_clip: f32,
}

impl Td3Networks {
    /// The critics with their workspaces, and the critic target ([`Td3Target`]), borrowed
    /// apart for one step.
    pub(crate) fn critics_and_target<'a>(
        &'a self,
        targets: &Td3Targets,
        scratch: &'a mut Td3Scratch,
    ) -> (&'a [Mlp], &'a mut [MlpWorkspace], Td3Target<'a>) {
        let target = Td3Target {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            discount: targets.discount,
            target_noise: targets.target_noise,
            target_noise_clip: targets.target_noise_clip,
            actor_target: &self.actor_target,
            critic_targets: &self.critic_targets,
            actor_target_ws: &mut scratch.actor_target,
            critic_target_ws: &mut scratch.critic_targets,
            actions: &mut scratch.actions,
            state_actions: &mut scratch.state_actions,
            q_target: &mut scratch.q_target,
        };
        (&self.critics, &mut scratch.critics, target)
    }

    /// y into `scratch.q_target` ([`Td3Target::compute`]), when nothing runs beside it.
    pub(crate) fn compute_q_target(
        &self,
        targets: &Td3Targets,
        scratch: &mut Td3Scratch,
        batch: &Batch,
        rng: &mut Rng,
    ) {
        let (_, _, target) = self.critics_and_target(targets, scratch);
        target.compute(batch, rng);
    }

    /// TD3's critic half: the critics, their optimisers and `scratch`, borrowed for one step
    /// once its target is in `scratch.q_target` ([`Td3Networks::critics_and_target`]).
    pub(crate) fn critic_half<'a>(&'a mut self, scratch: &'a mut Td3Scratch) -> Td3Critics<'a> {
        Td3Critics {
            obs_dim: self.obs_dim,
            act_dim: self.act_dim,
            critics: &mut self.critics,
            critic_optimizers: &mut self.critic_optimizers,
            critic_ws: &mut scratch.critics,
            state_actions: &mut scratch.state_actions,
            q_target: &scratch.q_target,
            d_q: &mut scratch.critic_d_q,
            critic_grads: &mut scratch.critic_grads,
        }
    }
}

/// TD3's critic target: the target networks and the buffers it writes, borrowed apart from the
/// critics, so that work reading the critics (PIC-TD3's a* selection) can run beside it.
pub(crate) struct Td3Target<'a> {
    obs_dim: usize,
    act_dim: usize,
    discount: f32,
    target_noise: f32,
    target_noise_clip: f32,
    actor_target: &'a Mlp,
    critic_targets: &'a [Mlp],
    actor_target_ws: &'a mut MlpWorkspace,
    critic_target_ws: &'a mut [MlpWorkspace],
    actions: &'a mut Vec<f32>,
    state_actions: &'a mut Vec<f32>,
    q_target: &'a mut Vec<f32>,
}

impl Td3Target<'_> {
    /// y = r + γ · not_done · min_i Q′_i(s′, a′), a′ = clip(π′(s′) + clip(ε, −c, c), −1, 1),
    /// ε ~ N(0, σ²) (TD3's target policy smoothing; Algorithm 2's target of L(θ_i)).
    pub(crate) fn compute(self, batch: &Batch, rng: &mut Rng) {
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
}

/// TD3's critic half (the loss against the clipped double-Q target, then one Adam step per
/// critic), shared by TD3+BC / PIC-TD3 and PRDC: their networks and buffers, borrowed for
/// one update. The critics are independent within a step, so each runs on its own rayon task;
/// their results are combined in critic order, so the outcome does not depend on the threads.
pub(crate) struct Td3Critics<'a> {
    pub(crate) obs_dim: usize,
    pub(crate) act_dim: usize,
    pub(crate) critics: &'a mut [Mlp],
    pub(crate) critic_optimizers: &'a mut [Adam],
    pub(crate) critic_ws: &'a mut [MlpWorkspace],
    pub(crate) state_actions: &'a mut Vec<f32>,
    /// y, computed by [`Td3Target::compute`].
    pub(crate) q_target: &'a [f32],
    /// One dL/dQ buffer per critic.
    pub(crate) d_q: &'a mut [Vec<f32>],
    /// One gradient buffer per critic.
    pub(crate) critic_grads: &'a mut [Vec<f32>],
}

impl Td3Critics<'_> {
    /// L(θ_i) = E[(y − Q_θi(s, a))²] for every critic (Algorithm 2): its gradient into the
    /// critic's buffer, for [`Td3Critics::step_critics`]. Returns the summed loss and mean Q.
    pub(crate) fn critic_gradients(&mut self, batch: &Batch) -> (f32, f32) {
        let b = batch.size;
        fill_state_actions(
            &batch.observations,
            self.obs_dim,
            &batch.actions,
            self.act_dim,
            b,
            self.state_actions,
        );
        let (state_actions, q_target) = (&*self.state_actions, self.q_target);
        let per_critic: Vec<(f64, f64)> = self
            .critics
            .par_iter_mut()
            .zip(self.critic_ws.par_iter_mut())
            .zip(self.d_q.par_iter_mut())
            .zip(self.critic_grads.par_iter_mut())
            .map(|(((critic, ws), d_q), grads)| {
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
                (loss, q_sum)
            })
            .collect();
        let loss: f64 = per_critic.iter().map(|p| p.0).sum();
        let q_sum: f64 = per_critic.iter().map(|p| p.1).sum();
        let q_mean = q_sum / (b * self.critics.len()) as f64;
        (loss as f32, q_mean as f32)
    }

    /// One Adam step on every critic with the gradients of [`Td3Critics::critic_gradients`].
    pub(crate) fn step_critics(&mut self) {
        for ((critic, optimizer), grads) in self
            .critics
            .iter_mut()
            .zip(self.critic_optimizers.iter_mut())
            .zip(self.critic_grads.iter())
        {
            optimizer.step(critic.params_mut(), grads);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::fixtures::{assert_matches_finite_differences, random_rows};

    /// E[α·log π(ã|s) − β·min_i Q_i(s, ã)] for the draws `noise`, from fresh buffers.
    fn soft_actor_loss(
        actor: &TanhGaussianPolicy,
        critics: &EnsembleMlp,
        observations: &[f32],
        noise: &[f32],
        (alpha, beta): (f32, f32),
    ) -> f64 {
        let rows = observations.len() / actor.obs_dim();
        let mut samples = PolicySamples::new(actor, critics);
        samples.sample_and_score(actor, critics, observations, rows, noise);
        let terms = samples.log_probs.iter().zip(&samples.q_min);
        terms
            .map(|(&log_pi, &q)| {
                f64::from(alpha) * f64::from(log_pi) - f64::from(beta) * f64::from(q)
            })
            .sum::<f64>()
            / rows as f64
    }

    #[test]
    fn policy_samples_gradient_matches_finite_difference_of_the_soft_actor_loss() {
        let (obs_dim, act_dim, rows) = (3, 2, 8);
        let mut rng = crate::rng::seeded(1);
        let actor = TanhGaussianPolicy::new(obs_dim, &[8], act_dim, &mut rng).expect("actor");
        let critic_sizes = layer_sizes(obs_dim + act_dim, &[8], 1);
        let critics = EnsembleMlp::new(3, &critic_sizes, &mut rng).expect("critics");
        let (observations, _) = random_rows(rows, obs_dim, act_dim, 1.0, 2);
        let mut noise = Vec::new();
        fill_normal(&mut noise, rows * act_dim, None, &mut rng);
        let weights = (0.3, 1.7);

        let mut samples = PolicySamples::new(&actor, &critics);
        samples.sample_and_score(&actor, &critics, &observations, rows, &noise);
        samples.min_q_gradient(&critics, weights.1);
        samples.backward(&actor, weights.0);
        let mut perturbed = actor.clone();
        assert_matches_finite_differences(
            actor.params(),
            &samples.grads,
            1,
            |p| {
                perturbed.params_mut().copy_from_slice(p);
                soft_actor_loss(&perturbed, &critics, &observations, &noise, weights)
            },
            "α·log π − β·min Q",
        );
    }

    #[test]
    fn without_a_q_term_only_the_entropy_term_reaches_the_actor() {
        let (obs_dim, act_dim, rows) = (2, 1, 5);
        let mut rng = crate::rng::seeded(3);
        let actor = TanhGaussianPolicy::new(obs_dim, &[4], act_dim, &mut rng).expect("actor");
        let critic_sizes = layer_sizes(obs_dim + act_dim, &[4], 1);
        let critics = EnsembleMlp::new(2, &critic_sizes, &mut rng).expect("critics");
        let (observations, _) = random_rows(rows, obs_dim, act_dim, 1.0, 4);
        let mut noise = Vec::new();
        fill_normal(&mut noise, rows * act_dim, None, &mut rng);

        let mut samples = PolicySamples::new(&actor, &critics);
        samples.sample_and_score(&actor, &critics, &observations, rows, &noise);
        samples.zero_action_gradient();
        samples.backward(&actor, 0.5);
        let entropy_only = samples.grads.clone();
        let mut ws = actor.workspace(rows);
        actor.sample_with_noise(&observations, rows, &noise, &mut ws);
        let mut expected = vec![0.0; actor.num_params()];
        let d_log_probs = vec![0.5 / rows as f32; rows];
        actor.backward_sample(
            &mut ws,
            &vec![0.0; rows * act_dim],
            &d_log_probs,
            &mut expected,
        );
        assert_eq!(entropy_only, expected);
        assert!(entropy_only.iter().any(|&g| g != 0.0));
    }
}
