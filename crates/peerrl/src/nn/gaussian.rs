//! The tanh-squashed Gaussian policy of SAC and its offline descendants (SAC-N, EDAC, CQL, BEAR).
//!
//! One ReLU [`Mlp`] maps a state to `2·act_dim` values per row: the mean `μ` (first `act_dim`
//! columns) and the raw log standard deviation (last `act_dim` columns). This equals a trunk with
//! two linear heads, whose weights are the two column blocks of the last layer. The log std is
//! clamped to `[min, max]` (EDAC: `[−5, 2]`) with `torch.clamp`'s gradient: zero strictly
//! outside. Sampling is reparameterised, `u = μ + σ·ε`, `a = tanh(u)`, and
//! `log π(a|s) = Σ_j [log N(u_j; μ_j, σ_j) − log(1 − tanh(u_j)²)]`.
//!
//! The backward passes are written out by hand. Along a sampled action, `log N(u; μ, σ)` equals
//! `−ε²/2 − log σ − log(2π)/2` for fixed `ε`, so `∂/∂μ` reaches `log π` only through the tanh
//! correction, and `∂ log π/∂ log σ = −1 + (∂ correction/∂u)·σ·ε`.
//!
//! Besides one sample per state with its log-probability (SAC's actor loss and soft target), a
//! policy draws several pre-tanh samples per state from one pass of its network, for losses of
//! `u` itself such as BEAR's MMD; their gradient adds up on the state's `μ` and `σ` and does not
//! pass through `1 − tanh²`.

use rand::Rng as _;
use rand_distr::StandardNormal;

use super::NnError;
use super::mlp::{Mlp, MlpWorkspace, OutputActivation};
use crate::rng::Rng;

/// EDAC's lower clip of the log standard deviation.
pub const LOG_STD_MIN: f32 = -5.0;
/// EDAC's upper clip of the log standard deviation.
pub const LOG_STD_MAX: f32 = 2.0;

/// Given actions are clipped to `±ACTION_CLIP` before `atanh`, so `±1` stays finite.
const ACTION_CLIP: f32 = 1.0 - 1e-6;
/// The constant inside `log(1 − tanh(u)² + ε)` of [`TanhCorrection::Epsilon`].
const TANH_CORRECTION_EPS: f32 = 1e-6;
/// `log(2π) / 2`.
const HALF_LOG_TWO_PI: f32 = 0.918_938_5;

/// How `log(1 − tanh(u)²)` is evaluated in the log-probability.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TanhCorrection {
    /// The exact, stable `2·(log 2 − u − softplus(−2u))` (SAC's and torch's `TanhTransform`).
    #[default]
    Exact,
    /// `log(1 − tanh(u)² + 1e-6)`, as the SAC-N / EDAC actors of the CORL code base write it.
    Epsilon,
}

/// A tanh-Gaussian policy: a ReLU MLP giving mean and log std, squashed samples in `(−1, 1)`.
#[derive(Clone, Debug)]
pub struct TanhGaussianPolicy {
    net: Mlp,
    act_dim: usize,
    log_std_min: f32,
    log_std_max: f32,
    correction: TanhCorrection,
}

/// Which kind of pass last ran on a [`PolicyWorkspace`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pass {
    Sampled,
    /// That many pre-tanh samples per state, without log-probabilities.
    SampledPerState(usize),
    GivenActions,
    Deterministic,
}

/// Buffers for a policy's passes on batches of up to a capacity; made by
/// [`TanhGaussianPolicy::workspace`], grown on demand, otherwise never reallocated.
#[derive(Clone, Debug)]
pub struct PolicyWorkspace {
    net: MlpWorkspace,
    act_dim: usize,
    capacity: usize,
    /// Rows and kind of the last pass.
    last: Option<(usize, Pass)>,
    /// ε of the last sample, `[capacity, act]` (a state's draws in a row).
    noise: Vec<f32>,
    /// μ, `[capacity, act]`.
    means: Vec<f32>,
    /// The unclipped log std, `[capacity, act]`.
    raw_log_stds: Vec<f32>,
    /// u, `[capacity, act]`.
    pre_tanh: Vec<f32>,
    /// a = tanh(u), `[capacity, act]`.
    actions: Vec<f32>,
    /// log π, `[capacity]`.
    log_probs: Vec<f32>,
    /// dL/d(network output), `[capacity, 2·act]`.
    d_net_output: Vec<f32>,
}

impl TanhGaussianPolicy {
    /// A policy on `obs_dim` inputs with ReLU `hidden` layers and `act_dim` actions, log std
    /// clipped to `[LOG_STD_MIN, LOG_STD_MAX]`, exact tanh correction, and the network drawn
    /// like [`Mlp::new`] (PyTorch's `nn.Linear` default). Other initialisations go through
    /// [`TanhGaussianPolicy::network_mut`] and [`Mlp::layer_param_ranges`].
    ///
    /// # Errors
    /// [`NnError::ZeroActionDim`] if `act_dim == 0`; [`NnError::ZeroLayerSize`] if `obs_dim` or
    /// a hidden width is 0.
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        act_dim: usize,
        rng: &mut Rng,
    ) -> Result<Self, NnError> {
        if act_dim == 0 {
            return Err(NnError::ZeroActionDim);
        }
        let mut sizes = Vec::with_capacity(hidden.len() + 2);
        sizes.push(obs_dim);
        sizes.extend_from_slice(hidden);
        sizes.push(2 * act_dim);
        Ok(Self {
            net: Mlp::new(&sizes, OutputActivation::Identity, rng)?,
            act_dim,
            log_std_min: LOG_STD_MIN,
            log_std_max: LOG_STD_MAX,
            correction: TanhCorrection::Exact,
        })
    }

    /// The same policy with the log std clipped to `[min, max]` instead (e.g. `[−20, 2]`).
    ///
    /// # Errors
    /// [`NnError::LogStdBounds`] unless both are finite and `min < max`.
    pub fn with_log_std_bounds(mut self, min: f32, max: f32) -> Result<Self, NnError> {
        if !(min.is_finite() && max.is_finite() && min < max) {
            return Err(NnError::LogStdBounds {
                min: min.to_string(),
                max: max.to_string(),
            });
        }
        self.log_std_min = min;
        self.log_std_max = max;
        Ok(self)
    }

    /// The same policy with another evaluation of the tanh correction.
    pub fn with_tanh_correction(mut self, correction: TanhCorrection) -> Self {
        self.correction = correction;
        self
    }

    /// Width of the state rows.
    pub fn obs_dim(&self) -> usize {
        self.net.input_dim()
    }

    /// Number of action dimensions.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// `(min, max)` of the log std clip.
    pub fn log_std_bounds(&self) -> (f32, f32) {
        (self.log_std_min, self.log_std_max)
    }

    /// How the tanh correction is evaluated.
    pub fn tanh_correction(&self) -> TanhCorrection {
        self.correction
    }

    /// The underlying network (`[obs, hidden.., 2·act]`, output columns `[μ, log σ]`).
    pub fn network(&self) -> &Mlp {
        &self.net
    }

    /// The underlying network, writable (custom initialisation, restoring parameters).
    pub fn network_mut(&mut self) -> &mut Mlp {
        &mut self.net
    }

    /// Number of parameters.
    pub fn num_params(&self) -> usize {
        self.net.num_params()
    }

    /// All parameters, laid out like [`Mlp::params`].
    pub fn params(&self) -> &[f32] {
        self.net.params()
    }

    /// All parameters, writable (for an optimiser step).
    pub fn params_mut(&mut self) -> &mut [f32] {
        self.net.params_mut()
    }

    /// A workspace for batches of up to `max_batch` rows.
    pub fn workspace(&self, max_batch: usize) -> PolicyWorkspace {
        let mut ws = PolicyWorkspace {
            net: self.net.workspace(max_batch),
            act_dim: 0,
            capacity: 0,
            last: None,
            noise: Vec::new(),
            means: Vec::new(),
            raw_log_stds: Vec::new(),
            pre_tanh: Vec::new(),
            actions: Vec::new(),
            log_probs: Vec::new(),
            d_net_output: Vec::new(),
        };
        ws.prepare(self.act_dim, max_batch);
        ws
    }

    /// Draws `a ~ π(·|s)` for `batch` states (`obs`, `[batch, obs_dim]`) with `ε ~ N(0, 1)`
    /// from `rng` (row-major, `batch × act_dim` draws), and returns `(a [batch, act_dim],
    /// log π(a|s) [batch])`.
    ///
    /// # Panics
    /// Panics if `obs.len() != batch * obs_dim()`.
    pub fn sample<'w>(
        &self,
        obs: &[f32],
        batch: usize,
        rng: &mut Rng,
        ws: &'w mut PolicyWorkspace,
    ) -> (&'w [f32], &'w [f32]) {
        ws.prepare(self.act_dim, batch);
        for e in &mut ws.noise[..batch * self.act_dim] {
            *e = rng.sample(StandardNormal);
        }
        self.sample_from_workspace_noise(obs, batch, ws)
    }

    /// As [`TanhGaussianPolicy::sample`] with the standard-normal draws `noise`
    /// (`[batch, act_dim]`) given.
    ///
    /// # Panics
    /// Panics if `obs` or `noise` does not match `batch`.
    pub fn sample_with_noise<'w>(
        &self,
        obs: &[f32],
        batch: usize,
        noise: &[f32],
        ws: &'w mut PolicyWorkspace,
    ) -> (&'w [f32], &'w [f32]) {
        assert_eq!(
            noise.len(),
            batch * self.act_dim,
            "policy noise has {} values, expected batch {batch} x act_dim {}",
            noise.len(),
            self.act_dim
        );
        ws.prepare(self.act_dim, batch);
        ws.noise[..noise.len()].copy_from_slice(noise);
        self.sample_from_workspace_noise(obs, batch, ws)
    }

    /// `per_state` draws `u = μ(s) + σ(s)·ε` for each of `states` states (`obs`,
    /// `[states, obs_dim]`), μ and σ computed once per state, with the values `noise`
    /// (`[states·per_state, act_dim]`, a state's draws in a row); returns `(u, a = tanh(u))`, both
    /// `[states·per_state, act_dim]`. No log-probabilities are computed: this is the sample of
    /// losses of `u` itself, whose gradient [`TanhGaussianPolicy::backward_pre_tanh`] takes.
    ///
    /// # Panics
    /// Panics if `obs` or `noise` does not match `states` and `per_state`.
    pub fn sample_per_state_with_noise<'w>(
        &self,
        obs: &[f32],
        states: usize,
        per_state: usize,
        noise: &[f32],
        ws: &'w mut PolicyWorkspace,
    ) -> (&'w [f32], &'w [f32]) {
        let len = states * per_state * self.act_dim;
        assert_eq!(
            noise.len(),
            len,
            "policy noise has {} values, expected {states} states x {per_state} samples x \
             act_dim {}",
            noise.len(),
            self.act_dim
        );
        ws.prepare(self.act_dim, states * per_state);
        ws.noise[..len].copy_from_slice(noise);
        self.run_network(obs, states, ws);
        self.reparameterise(ws, states, per_state);
        ws.last = Some((states, Pass::SampledPerState(per_state)));
        (&ws.pre_tanh[..len], &ws.actions[..len])
    }

    /// The evaluation action `tanh(μ(s))`, `[batch, act_dim]`.
    ///
    /// # Panics
    /// Panics if `obs.len() != batch * obs_dim()`.
    pub fn deterministic_action<'w>(
        &self,
        obs: &[f32],
        batch: usize,
        ws: &'w mut PolicyWorkspace,
    ) -> &'w [f32] {
        self.run_network(obs, batch, ws);
        let len = batch * self.act_dim;
        for (a, &mean) in ws.actions[..len].iter_mut().zip(&ws.means[..len]) {
            *a = mean.tanh();
        }
        ws.last = Some((batch, Pass::Deterministic));
        &ws.actions[..len]
    }

    /// `log π(a|s)` (`[batch]`) of given actions `actions` (`[batch, act_dim]`, in `[−1, 1]`),
    /// with `u = atanh(a)` after clipping `a` to `±(1 − 1e-6)`.
    ///
    /// # Panics
    /// Panics if `obs` or `actions` does not match `batch`.
    pub fn log_prob_of<'w>(
        &self,
        obs: &[f32],
        actions: &[f32],
        batch: usize,
        ws: &'w mut PolicyWorkspace,
    ) -> &'w [f32] {
        let act = self.act_dim;
        assert_eq!(
            actions.len(),
            batch * act,
            "policy actions have {} values, expected batch {batch} x act_dim {act}",
            actions.len()
        );
        self.run_network(obs, batch, ws);
        let len = batch * act;
        for ((u, a), &given) in ws.pre_tanh[..len]
            .iter_mut()
            .zip(&mut ws.actions[..len])
            .zip(actions)
        {
            *a = given.clamp(-ACTION_CLIP, ACTION_CLIP);
            *u = a.atanh();
        }
        self.fill_log_probs(ws, batch);
        ws.last = Some((batch, Pass::GivenActions));
        &ws.log_probs[..batch]
    }

    /// Overwrites `grads` with dL/dparams for a loss of the last [`TanhGaussianPolicy::sample`]
    /// (or `sample_with_noise`), given `d_actions` = dL/da (`[batch, act_dim]`) and
    /// `d_log_probs` = dL/d log π (`[batch]`), through the reparameterisation with `ε` fixed.
    ///
    /// # Panics
    /// Panics if the last pass on `ws` was not a sample, or a slice length does not match it.
    pub fn backward_sample(
        &self,
        ws: &mut PolicyWorkspace,
        d_actions: &[f32],
        d_log_probs: &[f32],
        grads: &mut [f32],
    ) {
        let batch = self.check_last_pass(ws, Pass::Sampled);
        self.check_row_grads(batch, Some(d_actions), Some(d_log_probs));
        let act = self.act_dim;
        for (b, &d_log_pi) in d_log_probs.iter().enumerate() {
            for j in 0..act {
                let k = b * act + j;
                let (a, u) = (ws.actions[k], ws.pre_tanh[k]);
                let log_std = self.clipped(ws.raw_log_stds[k]);
                let d_u = d_actions[k] * (1.0 - a * a) + d_log_pi * self.neg_correction_slope(u, a);
                let d_log_std = d_u * log_std.exp() * ws.noise[k] - d_log_pi;
                ws.d_net_output[b * 2 * act + j] = d_u;
                ws.d_net_output[b * 2 * act + act + j] =
                    self.clip_gradient(ws.raw_log_stds[k], d_log_std);
            }
        }
        self.backward_network(ws, batch, grads);
    }

    /// Overwrites `grads` with dL/dparams for a loss of the last
    /// [`TanhGaussianPolicy::sample_per_state_with_noise`], given `d_pre_tanh` = dL/du
    /// (`[states·per_state, act_dim]`), through `u = μ + σ·ε` with ε fixed: a state's draws add
    /// up on its μ and σ, and nothing passes through the tanh.
    ///
    /// # Panics
    /// Panics if the last pass on `ws` was not a per-state sample, or `d_pre_tanh` does not
    /// match it.
    pub fn backward_pre_tanh(
        &self,
        ws: &mut PolicyWorkspace,
        d_pre_tanh: &[f32],
        grads: &mut [f32],
    ) {
        let (states, per_state) = match ws.last {
            Some((states, Pass::SampledPerState(per_state))) if ws.act_dim == self.act_dim => {
                (states, per_state)
            }
            other => panic!(
                "policy pre-tanh backward for a per-state sample, but the last pass on the \
                 workspace was {other:?}"
            ),
        };
        let act = self.act_dim;
        assert_eq!(
            d_pre_tanh.len(),
            states * per_state * act,
            "d_pre_tanh has {} values, expected {states} states x {per_state} samples x act_dim \
             {act}",
            d_pre_tanh.len()
        );
        for state in 0..states {
            for j in 0..act {
                let raw_log_std = ws.raw_log_stds[state * act + j];
                let std = self.clipped(raw_log_std).exp();
                let (mut d_mean, mut d_log_std) = (0.0, 0.0);
                for draw in 0..per_state {
                    let k = (state * per_state + draw) * act + j;
                    d_mean += d_pre_tanh[k];
                    d_log_std += d_pre_tanh[k] * std * ws.noise[k];
                }
                ws.d_net_output[state * 2 * act + j] = d_mean;
                ws.d_net_output[state * 2 * act + act + j] =
                    self.clip_gradient(raw_log_std, d_log_std);
            }
        }
        self.backward_network(ws, states, grads);
    }

    /// Overwrites `grads` with dL/dparams for a loss of the last
    /// [`TanhGaussianPolicy::log_prob_of`], given `d_log_probs` = dL/d log π (`[batch]`); the
    /// actions are data, so only `μ` and `log σ` carry gradient.
    ///
    /// # Panics
    /// Panics if the last pass on `ws` was not `log_prob_of`, or a slice length does not match.
    pub fn backward_log_prob_of(
        &self,
        ws: &mut PolicyWorkspace,
        d_log_probs: &[f32],
        grads: &mut [f32],
    ) {
        let batch = self.check_last_pass(ws, Pass::GivenActions);
        self.check_row_grads(batch, None, Some(d_log_probs));
        let act = self.act_dim;
        for (b, &d_log_pi) in d_log_probs.iter().enumerate() {
            for j in 0..act {
                let k = b * act + j;
                let log_std = self.clipped(ws.raw_log_stds[k]);
                let z = (ws.pre_tanh[k] - ws.means[k]) / log_std.exp();
                let d_mean = d_log_pi * z / log_std.exp();
                let d_log_std = d_log_pi * (z * z - 1.0);
                ws.d_net_output[b * 2 * act + j] = d_mean;
                ws.d_net_output[b * 2 * act + act + j] =
                    self.clip_gradient(ws.raw_log_stds[k], d_log_std);
            }
        }
        self.backward_network(ws, batch, grads);
    }

    /// Overwrites `grads` with dL/dparams for a loss of the last
    /// [`TanhGaussianPolicy::deterministic_action`], given `d_actions` = dL/da.
    ///
    /// # Panics
    /// Panics if the last pass on `ws` was not deterministic, or a slice length does not match.
    pub fn backward_deterministic(
        &self,
        ws: &mut PolicyWorkspace,
        d_actions: &[f32],
        grads: &mut [f32],
    ) {
        let batch = self.check_last_pass(ws, Pass::Deterministic);
        self.check_row_grads(batch, Some(d_actions), None);
        let act = self.act_dim;
        for b in 0..batch {
            for j in 0..act {
                let k = b * act + j;
                let a = ws.actions[k];
                ws.d_net_output[b * 2 * act + j] = d_actions[k] * (1.0 - a * a);
                ws.d_net_output[b * 2 * act + act + j] = 0.0;
            }
        }
        self.backward_network(ws, batch, grads);
    }

    fn run_network(&self, obs: &[f32], batch: usize, ws: &mut PolicyWorkspace) {
        ws.prepare(self.act_dim, batch);
        let act = self.act_dim;
        let out = self.net.forward(obs, batch, &mut ws.net);
        for ((row, mean), raw_log_std) in out
            .chunks_exact(2 * act)
            .zip(ws.means.chunks_exact_mut(act))
            .zip(ws.raw_log_stds.chunks_exact_mut(act))
        {
            mean.copy_from_slice(&row[..act]);
            raw_log_std.copy_from_slice(&row[act..]);
        }
    }

    fn sample_from_workspace_noise<'w>(
        &self,
        obs: &[f32],
        batch: usize,
        ws: &'w mut PolicyWorkspace,
    ) -> (&'w [f32], &'w [f32]) {
        self.run_network(obs, batch, ws);
        self.reparameterise(ws, batch, 1);
        self.fill_log_probs(ws, batch);
        ws.last = Some((batch, Pass::Sampled));
        (&ws.actions[..batch * self.act_dim], &ws.log_probs[..batch])
    }

    /// `u = μ + σ·ε` and `a = tanh(u)` for `per_state` draws of each of `states` states, from
    /// the network outputs and the noise in `ws`.
    fn reparameterise(&self, ws: &mut PolicyWorkspace, states: usize, per_state: usize) {
        let act = self.act_dim;
        for state in 0..states {
            for draw in 0..per_state {
                for j in 0..act {
                    let k = (state * per_state + draw) * act + j;
                    let std = self.clipped(ws.raw_log_stds[state * act + j]).exp();
                    let u = ws.means[state * act + j] + std * ws.noise[k];
                    ws.pre_tanh[k] = u;
                    ws.actions[k] = u.tanh();
                }
            }
        }
    }

    /// log π of every row from `means`, `raw_log_stds`, `pre_tanh` and `actions`.
    fn fill_log_probs(&self, ws: &mut PolicyWorkspace, batch: usize) {
        let act = self.act_dim;
        for (b, log_prob) in ws.log_probs[..batch].iter_mut().enumerate() {
            let mut sum = 0.0;
            for k in b * act..(b + 1) * act {
                let log_std = self.clipped(ws.raw_log_stds[k]);
                let std = log_std.exp();
                let u = ws.pre_tanh[k];
                let diff = u - ws.means[k];
                let log_normal = -(diff * diff) / (2.0 * std * std) - log_std - HALF_LOG_TWO_PI;
                sum += log_normal - self.log_one_minus_tanh_squared(u, ws.actions[k]);
            }
            *log_prob = sum;
        }
    }

    /// `log(1 − tanh(u)²)` as [`TanhGaussianPolicy::tanh_correction`] says, `a = tanh(u)`.
    fn log_one_minus_tanh_squared(&self, u: f32, a: f32) -> f32 {
        match self.correction {
            TanhCorrection::Exact => 2.0 * (std::f32::consts::LN_2 - u - softplus(-2.0 * u)),
            TanhCorrection::Epsilon => (1.0 - a * a + TANH_CORRECTION_EPS).ln(),
        }
    }

    /// `d/du [−log(1 − tanh(u)²)]`, `a = tanh(u)`.
    fn neg_correction_slope(&self, u: f32, a: f32) -> f32 {
        match self.correction {
            TanhCorrection::Exact => 2.0 * u.tanh(),
            TanhCorrection::Epsilon => {
                let one_minus = 1.0 - a * a;
                2.0 * a * one_minus / (one_minus + TANH_CORRECTION_EPS)
            }
        }
    }

    fn clipped(&self, raw_log_std: f32) -> f32 {
        raw_log_std.clamp(self.log_std_min, self.log_std_max)
    }

    /// `torch.clamp`'s gradient: passed on inside the closed interval, zero outside.
    fn clip_gradient(&self, raw_log_std: f32, d_log_std: f32) -> f32 {
        if raw_log_std >= self.log_std_min && raw_log_std <= self.log_std_max {
            d_log_std
        } else {
            0.0
        }
    }

    fn check_last_pass(&self, ws: &PolicyWorkspace, expected: Pass) -> usize {
        match ws.last {
            Some((batch, pass)) if pass == expected && ws.act_dim == self.act_dim => batch,
            other => panic!(
                "policy backward for a {expected:?} pass, but the last pass on the workspace was \
                 {other:?}"
            ),
        }
    }

    fn check_row_grads(
        &self,
        batch: usize,
        d_actions: Option<&[f32]>,
        d_log_probs: Option<&[f32]>,
    ) {
        if let Some(d_actions) = d_actions {
            assert_eq!(
                d_actions.len(),
                batch * self.act_dim,
                "d_actions has {} values, expected batch {batch} x act_dim {}",
                d_actions.len(),
                self.act_dim
            );
        }
        if let Some(d_log_probs) = d_log_probs {
            assert_eq!(
                d_log_probs.len(),
                batch,
                "d_log_probs has {} values, expected batch {batch}",
                d_log_probs.len()
            );
        }
    }

    fn backward_network(&self, ws: &mut PolicyWorkspace, batch: usize, grads: &mut [f32]) {
        let d_out = &ws.d_net_output[..batch * 2 * self.act_dim];
        self.net.backward(&mut ws.net, d_out, grads, None);
    }
}

/// `log(1 + e^x)` without overflow.
fn softplus(x: f32) -> f32 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

impl PolicyWorkspace {
    fn prepare(&mut self, act_dim: usize, batch: usize) {
        if act_dim != self.act_dim {
            self.act_dim = act_dim;
            self.capacity = 0;
            self.last = None;
        }
        if batch <= self.capacity {
            return;
        }
        self.capacity = batch;
        let len = batch * act_dim;
        for buffer in [
            &mut self.noise,
            &mut self.means,
            &mut self.raw_log_stds,
            &mut self.pre_tanh,
            &mut self.actions,
        ] {
            buffer.resize(len, 0.0);
        }
        self.log_probs.resize(batch, 0.0);
        self.d_net_output.resize(2 * len, 0.0);
    }

    /// μ of the last pass, `[batch, act_dim]`.
    pub fn means(&self) -> &[f32] {
        &self.means[..self.last_len()]
    }

    /// The network's log-std output of the last pass before clipping, `[batch, act_dim]`.
    pub fn raw_log_stds(&self) -> &[f32] {
        &self.raw_log_stds[..self.last_len()]
    }

    /// The largest batch this workspace holds without growing.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    fn last_len(&self) -> usize {
        self.last.map_or(0, |(batch, _)| batch * self.act_dim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    fn uniform(rng: &mut Rng, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-scale..scale)).collect()
    }

    fn assert_close(analytic: f32, numeric: f64, what: &str) {
        let analytic = f64::from(analytic);
        let tolerance = 1e-2 * analytic.abs().max(numeric.abs()) + 2e-3;
        assert!(
            (analytic - numeric).abs() <= tolerance,
            "{what}: backward gives {analytic}, finite difference {numeric}"
        );
    }

    /// A small policy whose log-std outputs spread over a few units but stay inside the clip.
    fn test_policy(seed: u64, correction: TanhCorrection) -> TanhGaussianPolicy {
        let mut rng = stream(seed, 0);
        TanhGaussianPolicy::new(3, &[6, 5], 2, &mut rng)
            .unwrap()
            .with_tanh_correction(correction)
    }

    /// Central differences of `loss(policy)` w.r.t. every parameter against `analytic`.
    fn check_against_finite_difference(
        policy: &TanhGaussianPolicy,
        analytic: &[f32],
        what: &str,
        loss: impl Fn(&TanhGaussianPolicy) -> f64,
    ) {
        const STEP: f32 = 1e-3;
        let mut perturbed = policy.clone();
        for (p, &grad) in analytic.iter().enumerate() {
            let original = policy.params()[p];
            perturbed.params_mut()[p] = original + STEP;
            let up = loss(&perturbed);
            perturbed.params_mut()[p] = original - STEP;
            let down = loss(&perturbed);
            perturbed.params_mut()[p] = original;
            assert_close(
                grad,
                (up - down) / (2.0 * f64::from(STEP)),
                &format!("{what} param {p}"),
            );
        }
    }

    fn weighted(values: &[f32], weights: &[f32]) -> f64 {
        values
            .iter()
            .zip(weights)
            .map(|(&v, &w)| f64::from(v) * f64::from(w))
            .sum()
    }

    #[test]
    fn policy_sample_backward_matches_finite_difference_through_actions_and_log_probs() {
        let batch = 4;
        for correction in [TanhCorrection::Exact, TanhCorrection::Epsilon] {
            let policy = test_policy(1, correction);
            let mut rng = stream(1, 1);
            let obs = uniform(&mut rng, batch * 3, 1.0);
            let noise = uniform(&mut rng, batch * 2, 1.5);
            let c_actions = uniform(&mut rng, batch * 2, 1.0);
            let c_log_probs = uniform(&mut rng, batch, 1.0);
            let loss = |p: &TanhGaussianPolicy| {
                let mut ws = p.workspace(batch);
                let (a, log_pi) = p.sample_with_noise(&obs, batch, &noise, &mut ws);
                weighted(a, &c_actions) + weighted(log_pi, &c_log_probs)
            };
            let mut ws = policy.workspace(batch);
            policy.sample_with_noise(&obs, batch, &noise, &mut ws);
            let mut grads = vec![f32::NAN; policy.num_params()];
            policy.backward_sample(&mut ws, &c_actions, &c_log_probs, &mut grads);
            check_against_finite_difference(&policy, &grads, &format!("{correction:?}"), loss);
        }
    }

    #[test]
    fn policy_log_prob_of_backward_matches_finite_difference() {
        let batch = 5;
        let policy = test_policy(2, TanhCorrection::Exact);
        let mut rng = stream(2, 1);
        let obs = uniform(&mut rng, batch * 3, 1.0);
        let mut actions = uniform(&mut rng, batch * 2, 0.99);
        actions[0] = 1.0;
        let c_log_probs = uniform(&mut rng, batch, 1.0);
        let loss = |p: &TanhGaussianPolicy| {
            let mut ws = p.workspace(batch);
            weighted(p.log_prob_of(&obs, &actions, batch, &mut ws), &c_log_probs)
        };
        let mut ws = policy.workspace(batch);
        policy.log_prob_of(&obs, &actions, batch, &mut ws);
        let mut grads = vec![f32::NAN; policy.num_params()];
        policy.backward_log_prob_of(&mut ws, &c_log_probs, &mut grads);
        check_against_finite_difference(&policy, &grads, "log_prob_of", loss);
    }

    #[test]
    fn policy_deterministic_backward_matches_finite_difference() {
        let batch = 3;
        let policy = test_policy(3, TanhCorrection::Exact);
        let mut rng = stream(3, 1);
        let obs = uniform(&mut rng, batch * 3, 1.0);
        let c_actions = uniform(&mut rng, batch * 2, 1.0);
        let loss = |p: &TanhGaussianPolicy| {
            let mut ws = p.workspace(batch);
            weighted(p.deterministic_action(&obs, batch, &mut ws), &c_actions)
        };
        let mut ws = policy.workspace(batch);
        policy.deterministic_action(&obs, batch, &mut ws);
        let mut grads = vec![f32::NAN; policy.num_params()];
        policy.backward_deterministic(&mut ws, &c_actions, &mut grads);
        check_against_finite_difference(&policy, &grads, "deterministic", loss);
    }

    /// A policy on one input with no hidden layer: μ = w_μ·s + b_μ, log σ = w_σ·s + b_σ.
    fn linear_policy(
        w_mean: f32,
        b_mean: f32,
        w_log_std: f32,
        b_log_std: f32,
    ) -> TanhGaussianPolicy {
        let mut policy = TanhGaussianPolicy::new(1, &[], 1, &mut stream(0, 0)).unwrap();
        policy
            .network_mut()
            .set_params(&[w_mean, w_log_std, b_mean, b_log_std])
            .unwrap();
        policy
    }

    #[test]
    fn sampled_log_prob_matches_hand_computation() {
        let policy = linear_policy(0.5, 0.1, -1.0, 0.2);
        let (s, eps) = (0.6_f64, 0.8_f64);
        let (mean, log_std) = (0.5 * s + 0.1, -s + 0.2);
        let u = mean + log_std.exp() * eps;
        let expected_log_pi = -0.5 * eps * eps
            - log_std
            - 0.5 * (2.0 * std::f64::consts::PI).ln()
            - (1.0 - u.tanh().powi(2)).ln();
        let mut ws = policy.workspace(1);
        let (a, log_pi) = policy.sample_with_noise(&[s as f32], 1, &[eps as f32], &mut ws);
        assert!((f64::from(a[0]) - u.tanh()).abs() < 1e-6);
        assert!(
            (f64::from(log_pi[0]) - expected_log_pi).abs() < 1e-5,
            "log π {} vs {expected_log_pi}",
            log_pi[0]
        );
    }

    #[test]
    fn log_prob_of_a_sampled_action_equals_the_sample_log_prob() {
        let batch = 6;
        let policy = test_policy(4, TanhCorrection::Exact);
        let mut rng = stream(4, 1);
        let obs = uniform(&mut rng, batch * 3, 1.0);
        let mut ws = policy.workspace(batch);
        let (actions, log_pi) = policy.sample(&obs, batch, &mut rng, &mut ws);
        let (actions, log_pi) = (actions.to_vec(), log_pi.to_vec());
        let again = policy.log_prob_of(&obs, &actions, batch, &mut ws);
        for (x, y) in log_pi.iter().zip(again) {
            assert!((x - y).abs() < 1e-3, "sample log π {x}, re-evaluated {y}");
        }
    }

    #[test]
    fn log_std_outside_clip_bounds_gets_no_gradient() {
        // log σ = 3 is clipped to LOG_STD_MAX = 2, so its parameters get no gradient.
        let policy = linear_policy(0.5, 0.1, 0.0, 3.0);
        let mut ws = policy.workspace(1);
        policy.sample_with_noise(&[0.4], 1, &[0.7], &mut ws);
        let mut grads = vec![f32::NAN; 4];
        policy.backward_sample(&mut ws, &[1.0], &[1.0], &mut grads);
        assert_eq!((grads[1], grads[3]), (0.0, 0.0));
        assert!(grads[0] != 0.0 && grads[2] != 0.0);
        let (a, _) = policy.sample_with_noise(&[0.4], 1, &[0.7], &mut ws);
        let expected = (0.5 * 0.4 + 0.1 + 2.0_f32.exp() * 0.7).tanh();
        assert!((a[0] - expected).abs() < 1e-6);
    }

    #[test]
    fn exact_and_epsilon_corrections_agree_away_from_saturation() {
        let batch = 4;
        let mut rng = stream(5, 1);
        let obs = uniform(&mut rng, batch * 3, 1.0);
        let noise = uniform(&mut rng, batch * 2, 1.0);
        let exact = test_policy(5, TanhCorrection::Exact);
        let epsilon = test_policy(5, TanhCorrection::Epsilon);
        let mut ws = exact.workspace(batch);
        let from_exact = exact
            .sample_with_noise(&obs, batch, &noise, &mut ws)
            .1
            .to_vec();
        let from_epsilon = epsilon.sample_with_noise(&obs, batch, &noise, &mut ws).1;
        for (x, y) in from_exact.iter().zip(from_epsilon) {
            assert!((x - y).abs() < 1e-4, "exact {x}, epsilon {y}");
        }
    }

    #[test]
    fn sampling_is_reproducible_and_inside_the_open_interval() {
        let batch = 64;
        let policy = test_policy(6, TanhCorrection::Exact);
        let obs = uniform(&mut stream(6, 1), batch * 3, 1.0);
        let mut ws = policy.workspace(batch);
        let first = policy
            .sample(&obs, batch, &mut stream(6, 2), &mut ws)
            .0
            .to_vec();
        let second = policy.sample(&obs, batch, &mut stream(6, 2), &mut ws).0;
        assert_eq!(first, second);
        assert!(first.iter().all(|a| a.abs() < 1.0));
        let deterministic = policy.deterministic_action(&obs, batch, &mut ws).to_vec();
        for (a, mean) in deterministic.iter().zip(ws.means()) {
            assert_eq!(*a, mean.tanh());
        }
    }

    #[test]
    fn policy_rejects_zero_actions_and_empty_log_std_interval() {
        let mut rng = stream(0, 0);
        assert_eq!(
            TanhGaussianPolicy::new(3, &[4], 0, &mut rng).unwrap_err(),
            NnError::ZeroActionDim
        );
        let policy = TanhGaussianPolicy::new(3, &[4], 2, &mut rng).unwrap();
        let err = policy.clone().with_log_std_bounds(2.0, -5.0).unwrap_err();
        assert!(err.to_string().contains("[2, -5]"));
        let widened = policy.with_log_std_bounds(-20.0, 2.0).unwrap();
        assert_eq!(widened.log_std_bounds(), (-20.0, 2.0));
    }

    #[test]
    #[should_panic(expected = "last pass on the workspace was")]
    fn backward_sample_after_log_prob_of_panics() {
        let policy = linear_policy(0.5, 0.1, 0.0, 0.0);
        let mut ws = policy.workspace(1);
        policy.log_prob_of(&[0.3], &[0.2], 1, &mut ws);
        policy.backward_sample(&mut ws, &[1.0], &[1.0], &mut [0.0; 4]);
    }

    #[test]
    fn per_state_sample_backward_matches_finite_difference_through_the_pre_tanh_values() {
        // The states and network of the one-sample check above, whose hidden units sit away
        // from their kinks there.
        let (states, per_state) = (4, 3);
        let policy = test_policy(1, TanhCorrection::Exact);
        let mut rng = stream(1, 1);
        let obs = uniform(&mut rng, states * 3, 1.0);
        let noise = uniform(&mut rng, states * per_state * 2, 1.5);
        let c_pre_tanh = uniform(&mut rng, states * per_state * 2, 1.0);
        let loss = |p: &TanhGaussianPolicy| {
            let mut ws = p.workspace(1);
            let (u, _) = p.sample_per_state_with_noise(&obs, states, per_state, &noise, &mut ws);
            weighted(u, &c_pre_tanh)
        };
        let mut ws = policy.workspace(1);
        policy.sample_per_state_with_noise(&obs, states, per_state, &noise, &mut ws);
        let mut grads = vec![f32::NAN; policy.num_params()];
        policy.backward_pre_tanh(&mut ws, &c_pre_tanh, &mut grads);
        check_against_finite_difference(&policy, &grads, "pre-tanh", loss);
    }

    #[test]
    fn per_state_samples_are_samples_of_each_state_repeated() {
        let (states, per_state) = (4, 3);
        let policy = test_policy(3, TanhCorrection::Exact);
        let mut rng = stream(3, 1);
        let obs = uniform(&mut rng, states * 3, 1.0);
        let noise = uniform(&mut rng, states * per_state * 2, 1.5);
        let mut ws = policy.workspace(1);
        let (u, a) = policy.sample_per_state_with_noise(&obs, states, per_state, &noise, &mut ws);
        let (u, a) = (u.to_vec(), a.to_vec());
        for (&u, &a) in u.iter().zip(&a) {
            assert_eq!(a, u.tanh());
        }
        let repeated: Vec<f32> = obs
            .chunks_exact(3)
            .flat_map(|row| row.repeat(per_state))
            .collect();
        let mut one_by_one = policy.workspace(1);
        let rows = states * per_state;
        let (expected, _) = policy.sample_with_noise(&repeated, rows, &noise, &mut one_by_one);
        for (k, (&got, &want)) in a.iter().zip(expected).enumerate() {
            assert!((got - want).abs() < 1e-6, "value {k}: {got} vs {want}");
        }

        let single = &noise[..states * 2];
        let (_, one_draw) = policy.sample_per_state_with_noise(&obs, states, 1, single, &mut ws);
        let one_draw = one_draw.to_vec();
        let (sampled, _) = policy.sample_with_noise(&obs, states, single, &mut one_by_one);
        assert_eq!(
            one_draw, sampled,
            "one draw per state is `sample_with_noise`"
        );
    }

    #[test]
    #[should_panic(expected = "per-state sample")]
    fn backward_pre_tanh_after_sample_panics() {
        let policy = linear_policy(0.5, 0.1, 0.0, 0.0);
        let mut ws = policy.workspace(1);
        policy.sample_with_noise(&[0.3], 1, &[0.2], &mut ws);
        policy.backward_pre_tanh(&mut ws, &[1.0], &mut [0.0; 4]);
    }
}
