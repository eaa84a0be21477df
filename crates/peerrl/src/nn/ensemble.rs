//! An ensemble of equally shaped ReLU critics driven as one network, with EDAC's diversity term.
//!
//! [`EnsembleMlp`] stores its `N` members back to back in one flat parameter vector (member `i`
//! occupies `member_num_params()` values starting at `i * member_num_params()`, each laid out like
//! an [`crate::nn::Mlp`]), so Adam, Polyak updates and checkpoints see the whole ensemble as one
//! slice. Every member receives the same input rows; outputs are member-major
//! `[N, batch, output_dim]`. Each member runs exactly the arithmetic of a standalone `Mlp` on its
//! own buffers, so the members can be spread over threads without changing a single bit of the
//! result.
//!
//! The diversity term of EDAC (An et al., 2021, arXiv:2110.01548) penalises aligned action
//! gradients of the critics. For a ReLU network the gradient of `q` w.r.t. the input and the
//! weight gradient of any loss on that gradient have a closed form through the ReLU masks of the
//! last forward pass; see [`EnsembleMlp::diversity_loss_and_grad`] for the chain used at any
//! depth.

use std::ops::Range;

use super::NnError;
use super::linalg::{MatMut, MatRef, matmul};
use super::mlp::{
    LayerSlots, NetView, OutputActivation, checked_layer_slots, push_initial_params,
    resize_activations,
};
use crate::rng::Rng;

/// Added to each action-gradient norm before normalising, as in EDAC's reference code.
pub const DIVERSITY_NORM_EPS: f32 = 1e-10;

/// Below this many multiply-adds per member per matrix pass (batch × member parameters),
/// [`Threading::Auto`] keeps to one thread: the hand-off to a second thread costs more than it
/// saves on such small members.
const PARALLEL_MIN_WORK: usize = 1 << 16;

/// How an [`EnsembleMlp`] spreads its members over threads. Results are bit-identical in
/// every mode.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Threading {
    /// Split members across rayon's threads when there are at least two members and each is
    /// large enough for the split to pay; otherwise one thread.
    #[default]
    Auto,
    /// Always compute the members one after another on the calling thread.
    SingleThread,
    /// Always split the members across rayon's threads.
    AcrossMembers,
}

/// `N` ReLU MLPs of the same layer sizes with linear outputs, stored and run as one object.
#[derive(Clone, Debug)]
pub struct EnsembleMlp {
    num_members: usize,
    layer_sizes: Vec<usize>,
    /// Slots of one member, relative to the start of that member's parameters.
    layers: Vec<LayerSlots>,
    member_len: usize,
    params: Vec<f32>,
    threading: Threading,
}

/// Buffers for an ensemble's passes on batches of up to a capacity; made by
/// [`EnsembleMlp::workspace`], grown on demand, otherwise never reallocated.
#[derive(Clone, Debug)]
pub struct EnsembleWorkspace {
    layer_sizes: Vec<usize>,
    num_members: usize,
    capacity: usize,
    /// Rows of the last forward pass; `None` until one has run.
    batch: Option<usize>,
    /// `[capacity, in]`, shared by all members.
    input: Vec<f32>,
    /// `[N, batch, out]` of the last forward pass.
    output: Vec<f32>,
    /// Per-member dL/dinput before summing, `[N, batch, in]`.
    member_d_input: Vec<f32>,
    members: Vec<MemberBuffers>,
    /// The diversity term's buffers, sized on its first use.
    diversity: DiversityBuffers,
}

/// One member's activations and back-propagation scratch.
#[derive(Clone, Debug)]
struct MemberBuffers {
    /// Post-activation output of every layer, `[capacity, out_l]` each.
    activations: Vec<Vec<f32>>,
    /// Two ping-pong buffers for dL/d(pre-activation), `[capacity, max width]` each.
    deltas: [Vec<f32>; 2],
    /// dq/d(pre-activation) of every hidden layer, `[capacity, h_l]` each (diversity term only).
    q_deltas: Vec<Vec<f32>>,
}

#[derive(Clone, Debug, Default)]
struct DiversityBuffers {
    /// All ones, `[capacity]`: dq/dq for the `[batch, 1]` output.
    ones: Vec<f32>,
    /// g = dq/da, `[N, batch, act]`.
    action_grads: Vec<f32>,
    /// ĝ = g / (‖g‖ + ε), `[N, batch, act]`.
    unit_grads: Vec<f32>,
    /// ‖g‖ + ε, `[N, batch]`.
    norms: Vec<f32>,
    /// Σ_i ĝ_i of one sample, `[act]`.
    unit_sum: Vec<f32>,
    /// dES/dg, `[N, batch, act]`.
    d_action_grads: Vec<f32>,
}

impl EnsembleMlp {
    /// `num_members` networks with `layer_sizes` (`[input, hidden.., output]`), ReLU hidden
    /// layers and linear outputs. Member after member, each is drawn exactly as
    /// [`crate::nn::Mlp::new`] would draw it from the same generator (PyTorch's `nn.Linear`
    /// default, `U(-1/sqrt(in_l), 1/sqrt(in_l))` for weights and biases).
    ///
    /// # Errors
    /// [`NnError::NoMembers`] if `num_members == 0`; [`NnError::TooFewLayers`] or
    /// [`NnError::ZeroLayerSize`] for bad sizes.
    pub fn new(num_members: usize, layer_sizes: &[usize], rng: &mut Rng) -> Result<Self, NnError> {
        if num_members == 0 {
            return Err(NnError::NoMembers);
        }
        let layers = checked_layer_slots(layer_sizes)?;
        let member_len = layers.last().map_or(0, |slots| slots.end);
        let mut params = Vec::with_capacity(num_members * member_len);
        for _ in 0..num_members {
            push_initial_params(&layers, rng, &mut params);
        }
        Ok(Self {
            num_members,
            layer_sizes: layer_sizes.to_vec(),
            layers,
            member_len,
            params,
            threading: Threading::Auto,
        })
    }

    /// Number of members `N`.
    pub fn num_members(&self) -> usize {
        self.num_members
    }

    /// `[input, hidden.., output]` of every member.
    pub fn layer_sizes(&self) -> &[usize] {
        &self.layer_sizes
    }

    /// Width of the input rows.
    pub fn input_dim(&self) -> usize {
        self.layer_sizes[0]
    }

    /// Width of each member's output rows.
    pub fn output_dim(&self) -> usize {
        self.layer_sizes[self.layer_sizes.len() - 1]
    }

    /// Number of layers (weight matrices) of each member.
    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// Parameters of all members together (`N * member_num_params()`).
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// Parameters of one member.
    pub fn member_num_params(&self) -> usize {
        self.member_len
    }

    /// All parameters, member after member.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// All parameters, writable (for an optimiser step over the whole ensemble).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces all parameters.
    ///
    /// # Errors
    /// [`NnError::ParamLength`] if `values` does not hold exactly [`EnsembleMlp::num_params`]
    /// values.
    pub fn set_params(&mut self, values: &[f32]) -> Result<(), NnError> {
        if values.len() != self.params.len() {
            return Err(NnError::ParamLength {
                expected: self.params.len(),
                got: values.len(),
            });
        }
        self.params.copy_from_slice(values);
        Ok(())
    }

    /// Member `member`'s parameters, laid out like [`crate::nn::Mlp::params`].
    ///
    /// # Panics
    /// Panics if `member >= num_members()`.
    pub fn member_params(&self, member: usize) -> &[f32] {
        &self.params[self.member_range(member)]
    }

    /// Member `member`'s parameters, writable.
    ///
    /// # Panics
    /// Panics if `member >= num_members()`.
    pub fn member_params_mut(&mut self, member: usize) -> &mut [f32] {
        let range = self.member_range(member);
        &mut self.params[range]
    }

    /// Where member `member`'s layer `layer` weight (`[in, out]` row-major) and bias lie in
    /// [`EnsembleMlp::params`], for initialisations other than the default.
    ///
    /// # Panics
    /// Panics if `member >= num_members()` or `layer >= num_layers()`.
    pub fn member_layer_param_ranges(
        &self,
        member: usize,
        layer: usize,
    ) -> (Range<usize>, Range<usize>) {
        let start = self.member_range(member).start;
        let slots = &self.layers[layer];
        (
            start + slots.weight..start + slots.bias,
            start + slots.bias..start + slots.end,
        )
    }

    /// How members are spread over threads.
    pub fn threading(&self) -> Threading {
        self.threading
    }

    /// Chooses how members are spread over threads; results do not depend on it.
    pub fn set_threading(&mut self, threading: Threading) {
        self.threading = threading;
    }

    /// A workspace for batches of up to `max_batch` rows.
    pub fn workspace(&self, max_batch: usize) -> EnsembleWorkspace {
        let mut ws = EnsembleWorkspace {
            layer_sizes: Vec::new(),
            num_members: 0,
            capacity: 0,
            batch: None,
            input: Vec::new(),
            output: Vec::new(),
            member_d_input: Vec::new(),
            members: Vec::new(),
            diversity: DiversityBuffers::default(),
        };
        ws.prepare(&self.layer_sizes, self.num_members, max_batch);
        ws
    }

    /// Runs every member on the same `batch` input rows (`[batch, input_dim]`) and returns the
    /// member-major outputs `[N, batch, output_dim]` (for critics, `out[i * batch + b]` is
    /// `q_i(x_b)`). The workspace keeps what the backward passes need.
    ///
    /// # Panics
    /// Panics if `input.len() != batch * input_dim()`.
    pub fn forward<'w>(
        &self,
        input: &[f32],
        batch: usize,
        ws: &'w mut EnsembleWorkspace,
    ) -> &'w [f32] {
        self.run_members(None, input, batch, ws);
        ws.batch = Some(batch);
        &ws.output[..self.num_members * batch * self.output_dim()]
    }

    /// [`EnsembleMlp::forward`] for the members in `members` alone: their outputs land where
    /// the full pass puts them (`out[i * batch + b]` for member `i`), bit for bit the same, and
    /// the other members' rows are left as they were. The workspace then holds no pass to
    /// back-propagate. For scoring with a few members of a large ensemble.
    ///
    /// # Panics
    /// Panics if `input.len() != batch * input_dim()` or a member index is out of range.
    pub fn forward_members<'w>(
        &self,
        members: &[usize],
        input: &[f32],
        batch: usize,
        ws: &'w mut EnsembleWorkspace,
    ) -> &'w [f32] {
        assert!(members.iter().all(|&i| i < self.num_members));
        self.run_members(Some(members), input, batch, ws);
        ws.batch = None;
        &ws.output[..self.num_members * batch * self.output_dim()]
    }

    /// The forward pass of every member, or of those in `only`, into `ws.output`.
    fn run_members(
        &self,
        only: Option<&[usize]>,
        input: &[f32],
        batch: usize,
        ws: &mut EnsembleWorkspace,
    ) {
        assert_eq!(
            input.len(),
            batch * self.input_dim(),
            "ensemble forward input has {} values, expected batch {batch} x input_dim {}",
            input.len(),
            self.input_dim()
        );
        ws.prepare(&self.layer_sizes, self.num_members, batch);
        ws.input[..input.len()].copy_from_slice(input);
        let out_len = batch * self.output_dim();
        let last_layer = self.layers.len() - 1;
        let EnsembleWorkspace {
            input,
            output,
            members,
            ..
        } = ws;
        let input = &input[..];
        for_each_member(
            self.parallel(batch),
            members,
            &mut output[..self.num_members * out_len],
            out_len,
            0,
            &|i, member, out| {
                if only.is_none_or(|only| only.contains(&i)) {
                    self.member_view(i)
                        .forward(input, batch, &mut member.activations);
                    out.copy_from_slice(&member.activations[last_layer][..out_len]);
                }
            },
        );
    }

    /// Back-propagates `d_output` = dL/d(output) (`[N, batch, output_dim]`, any 1/batch
    /// included) through the last forward pass on `ws`, overwriting `grads` (laid out like
    /// [`EnsembleMlp::params`]) with dL/dparams of every member.
    ///
    /// # Panics
    /// Panics if no forward pass of an ensemble of this shape has run on `ws`, or if a slice
    /// length does not match.
    pub fn backward(&self, ws: &mut EnsembleWorkspace, d_output: &[f32], grads: &mut [f32]) {
        let batch = self.check_backward(ws, d_output);
        assert_eq!(
            grads.len(),
            self.num_params(),
            "ensemble gradient buffer has {} values, the ensemble has {} parameters",
            grads.len(),
            self.num_params()
        );
        let out_len = batch * self.output_dim();
        let EnsembleWorkspace { input, members, .. } = ws;
        let input = &input[..];
        for_each_member(
            self.parallel(batch),
            members,
            grads,
            self.member_len,
            0,
            &|i, member, member_grads| {
                self.member_view(i).back_propagate(
                    input,
                    &member.activations,
                    batch,
                    &mut member.deltas,
                    &d_output[i * out_len..(i + 1) * out_len],
                    Some(member_grads),
                    None,
                );
            },
        );
    }

    /// Writes each member's dL/dinput, `[N, batch, input_dim]`, for `d_output` = dL/d(output)
    /// (`[N, batch, output_dim]`) through the last forward pass, skipping weight gradients.
    ///
    /// # Panics
    /// Panics if no forward pass of an ensemble of this shape has run on `ws`, or if a slice
    /// length does not match.
    pub fn grad_input_per_member(
        &self,
        ws: &mut EnsembleWorkspace,
        d_output: &[f32],
        d_input: &mut [f32],
    ) {
        let batch = self.check_backward(ws, d_output);
        let in_len = batch * self.input_dim();
        assert_eq!(
            d_input.len(),
            self.num_members * in_len,
            "per-member d_input has {} values, expected N {} x batch {batch} x input_dim {}",
            d_input.len(),
            self.num_members,
            self.input_dim()
        );
        self.member_input_grads(ws, batch, d_output, d_input);
    }

    /// Writes dL/dinput summed over members, `[batch, input_dim]` (e.g. an actor's dQ/da where
    /// the loss adds up terms of several members), for `d_output` = dL/d(output)
    /// (`[N, batch, output_dim]`). Members are added in index order whatever the threading.
    ///
    /// # Panics
    /// Panics if no forward pass of an ensemble of this shape has run on `ws`, or if a slice
    /// length does not match.
    pub fn grad_input(&self, ws: &mut EnsembleWorkspace, d_output: &[f32], d_input: &mut [f32]) {
        let batch = self.check_backward(ws, d_output);
        let in_len = batch * self.input_dim();
        assert_eq!(
            d_input.len(),
            in_len,
            "d_input has {} values, expected batch {batch} x input_dim {}",
            d_input.len(),
            self.input_dim()
        );
        let mut per_member = std::mem::take(&mut ws.member_d_input);
        let per_member_slice = &mut per_member[..self.num_members * in_len];
        self.member_input_grads(ws, batch, d_output, per_member_slice);
        d_input.copy_from_slice(&per_member_slice[..in_len]);
        for member in per_member_slice.chunks_exact(in_len).skip(1) {
            d_input.iter_mut().zip(member).for_each(|(d, &m)| *d += m);
        }
        ws.member_d_input = per_member;
    }

    /// Writes g_i = ∂q_i/∂a for every member and row of the last forward pass, where the action
    /// `a` is the last `act_dim` input columns: `out` is `[N, batch, act_dim]`.
    ///
    /// For hidden masks `m_l` (1 where layer `l`'s ReLU output was positive) the chain is
    /// `δ_L = 1`, `δ_l = m_l ⊙ (δ_{l+1} W_{l+1}ᵀ)`, `g = δ_1 W_{1,a}ᵀ` with `W_{1,a}` the action
    /// rows of the first weight.
    ///
    /// # Panics
    /// Panics if no forward pass has run on `ws`, if `output_dim() != 1`, if `act_dim` is 0 or
    /// exceeds `input_dim()`, or if `out` has the wrong length.
    pub fn action_gradients(&self, ws: &mut EnsembleWorkspace, act_dim: usize, out: &mut [f32]) {
        let batch = self.check_action_gradients(ws, act_dim);
        assert_eq!(
            out.len(),
            self.num_members * batch * act_dim,
            "action gradients buffer has {} values, expected N {} x batch {batch} x act_dim \
             {act_dim}",
            out.len(),
            self.num_members
        );
        self.compute_action_gradients(ws, batch, act_dim);
        out.copy_from_slice(&ws.diversity.action_grads[..out.len()]);
    }

    /// EDAC's ensemble-diversity term on the last forward pass, with its weight gradient ADDED
    /// to `grads` (laid out like [`EnsembleMlp::params`]); returns the term's value,
    /// `ES = η/(N−1) · (1/B) Σ_b Σ_{i≠j} ĝ_i(b)·ĝ_j(b)`, `ĝ = g / (‖g‖ + ε)`, `ε` =
    /// [`DIVERSITY_NORM_EPS`], `g_i = ∂q_i/∂a` as in [`EnsembleMlp::action_gradients`].
    ///
    /// With `D_i = ∂ES/∂ĝ_i = 2η/((N−1)B) · Σ_{j≠i} ĝ_j`, the gradient w.r.t. `g_i` is
    /// `G_i = (D_i − ĝ_i (ĝ_i·D_i)) / (‖g_i‖ + ε)`. Then `∂ES/∂W_{1,a} += Gᵀ δ_1`,
    /// `r_1 = m_1 ⊙ (G W_{1,a})`, and for deeper layers `∂ES/∂W_l += r_{l−1}ᵀ δ_l`,
    /// `r_l = m_l ⊙ (r_{l−1} W_l)`. Biases and the state rows of `W_1` get nothing: the masks
    /// are piecewise constant and `g` does not involve them. The usual use is: `backward` of
    /// the TD loss into `grads`, then this call, then one Adam step.
    ///
    /// # Panics
    /// Panics if `num_members() < 2`, if no forward pass has run on `ws`, if
    /// `output_dim() != 1`, if `act_dim` is 0 or exceeds `input_dim()`, or if `grads` has the
    /// wrong length.
    pub fn diversity_loss_and_grad(
        &self,
        ws: &mut EnsembleWorkspace,
        act_dim: usize,
        eta: f32,
        grads: &mut [f32],
    ) -> f32 {
        assert!(
            self.num_members >= 2,
            "the diversity term needs at least 2 members, the ensemble has {}",
            self.num_members
        );
        assert_eq!(
            grads.len(),
            self.num_params(),
            "ensemble gradient buffer has {} values, the ensemble has {} parameters",
            grads.len(),
            self.num_params()
        );
        let batch = self.check_action_gradients(ws, act_dim);
        self.compute_action_gradients(ws, batch, act_dim);
        let value = self.diversity_value_and_action_grad_loss(ws, batch, act_dim, eta);
        self.add_diversity_weight_grads(ws, batch, act_dim, grads);
        value
    }

    fn member_range(&self, member: usize) -> Range<usize> {
        assert!(
            member < self.num_members,
            "member {member} of an ensemble of {}",
            self.num_members
        );
        member * self.member_len..(member + 1) * self.member_len
    }

    fn member_view(&self, member: usize) -> NetView<'_> {
        NetView {
            layers: &self.layers,
            output: OutputActivation::Identity,
            params: &self.params[member * self.member_len..(member + 1) * self.member_len],
        }
    }

    fn parallel(&self, batch: usize) -> bool {
        match self.threading {
            Threading::SingleThread => false,
            Threading::AcrossMembers => true,
            Threading::Auto => {
                self.num_members >= 2
                    && batch * self.member_len >= PARALLEL_MIN_WORK
                    && rayon::current_num_threads() > 1
            }
        }
    }

    /// The batch of the last forward pass, after checking `ws` and `d_output` fit this ensemble.
    fn check_backward(&self, ws: &EnsembleWorkspace, d_output: &[f32]) -> usize {
        let batch = self.last_batch(ws);
        assert_eq!(
            d_output.len(),
            self.num_members * batch * self.output_dim(),
            "ensemble d_output has {} values, expected N {} x batch {batch} x output_dim {}",
            d_output.len(),
            self.num_members,
            self.output_dim()
        );
        batch
    }

    fn last_batch(&self, ws: &EnsembleWorkspace) -> usize {
        match ws.batch {
            Some(batch)
                if ws.layer_sizes == self.layer_sizes && ws.num_members == self.num_members =>
            {
                batch
            }
            _ => panic!("backward needs a forward pass of this ensemble on the workspace first"),
        }
    }

    fn check_action_gradients(&self, ws: &mut EnsembleWorkspace, act_dim: usize) -> usize {
        let batch = self.last_batch(ws);
        assert_eq!(
            self.output_dim(),
            1,
            "action gradients need scalar members, output_dim is {}",
            self.output_dim()
        );
        assert!(
            act_dim >= 1 && act_dim <= self.input_dim(),
            "act_dim {act_dim} must lie in 1..={}",
            self.input_dim()
        );
        ws.prepare_diversity(&self.layer_sizes, act_dim);
        batch
    }

    fn member_input_grads(
        &self,
        ws: &mut EnsembleWorkspace,
        batch: usize,
        d_output: &[f32],
        d_input: &mut [f32],
    ) {
        let out_len = batch * self.output_dim();
        let EnsembleWorkspace { input, members, .. } = ws;
        let input = &input[..];
        for_each_member(
            self.parallel(batch),
            members,
            d_input,
            batch * self.input_dim(),
            0,
            &|i, member, member_d_input| {
                self.member_view(i).back_propagate(
                    input,
                    &member.activations,
                    batch,
                    &mut member.deltas,
                    &d_output[i * out_len..(i + 1) * out_len],
                    None,
                    Some(member_d_input),
                );
            },
        );
    }

    /// The action rows of member `member`'s first weight, `[act_dim, h_1]`.
    fn action_rows<'a>(&self, params: &'a [f32], act_dim: usize) -> MatRef<'a> {
        let first = &self.layers[0];
        let state_dim = first.inputs - act_dim;
        MatRef::row_major(
            &params[first.weight + state_dim * first.outputs..first.bias],
            act_dim,
            first.outputs,
        )
    }

    /// Fills `q_deltas` of every member and `diversity.action_grads` (`[N, batch, act]`).
    fn compute_action_gradients(&self, ws: &mut EnsembleWorkspace, batch: usize, act_dim: usize) {
        let num_layers = self.layers.len();
        let EnsembleWorkspace {
            members, diversity, ..
        } = ws;
        let ones = &diversity.ones[..batch];
        let len = batch * act_dim;
        for_each_member(
            self.parallel(batch),
            members,
            &mut diversity.action_grads[..self.num_members * len],
            len,
            0,
            &|i, member, g| {
                let view = self.member_view(i);
                for l in (0..num_layers - 1).rev() {
                    let width = self.layers[l].outputs;
                    let next = &self.layers[l + 1];
                    let (this, deeper) = member.q_deltas.split_at_mut(l + 1);
                    let next_delta = if l + 1 == num_layers - 1 {
                        ones
                    } else {
                        &deeper[0][..batch * next.outputs]
                    };
                    let delta = &mut this[l][..batch * width];
                    matmul(
                        MatMut::row_major(delta, batch, width),
                        0.0,
                        1.0,
                        MatRef::row_major(next_delta, batch, next.outputs),
                        view.weight(next).t(),
                    );
                    apply_relu_mask(delta, &member.activations[l][..batch * width]);
                }
                let first_delta = first_layer_delta(member, ones, &self.layers, batch);
                matmul(
                    MatMut::row_major(g, batch, act_dim),
                    0.0,
                    1.0,
                    MatRef::row_major(first_delta, batch, self.layers[0].outputs),
                    self.action_rows(view.params, act_dim).t(),
                );
            },
        );
    }

    /// Normalises the action gradients, returns ES and writes dES/dg into
    /// `diversity.d_action_grads`; one thread, members in index order.
    fn diversity_value_and_action_grad_loss(
        &self,
        ws: &mut EnsembleWorkspace,
        batch: usize,
        act_dim: usize,
        eta: f32,
    ) -> f32 {
        let n = self.num_members;
        let d = &mut ws.diversity;
        let len = batch * act_dim;
        let g = &d.action_grads[..n * len];
        let unit = &mut d.unit_grads[..n * len];
        let norms = &mut d.norms[..n * batch];
        for ((g_row, unit_row), norm) in g
            .chunks_exact(act_dim)
            .zip(unit.chunks_exact_mut(act_dim))
            .zip(norms.iter_mut())
        {
            *norm = g_row.iter().map(|x| x * x).sum::<f32>().sqrt() + DIVERSITY_NORM_EPS;
            unit_row
                .iter_mut()
                .zip(g_row)
                .for_each(|(u, &x)| *u = x / *norm);
        }
        let scale = eta / ((n - 1) as f32 * batch as f32);
        let unit_sum = &mut d.unit_sum[..act_dim];
        let d_g = &mut d.d_action_grads[..n * len];
        let mut pair_sum = 0.0_f64;
        for b in 0..batch {
            let row = |i: usize| &unit[i * len + b * act_dim..i * len + (b + 1) * act_dim];
            for i in 0..n {
                for j in i + 1..n {
                    pair_sum += 2.0 * f64::from(dot(row(i), row(j)));
                }
            }
            unit_sum.fill(0.0);
            for i in 0..n {
                unit_sum.iter_mut().zip(row(i)).for_each(|(s, &u)| *s += u);
            }
            for i in 0..n {
                let unit_i = row(i);
                let out = &mut d_g[i * len + b * act_dim..i * len + (b + 1) * act_dim];
                // D_i = 2·scale·(Σ_j ĝ_j − ĝ_i) = ∂ES/∂ĝ_i.
                for ((o, &s), &u) in out.iter_mut().zip(unit_sum.iter()).zip(unit_i) {
                    *o = 2.0 * scale * (s - u);
                }
                let radial = dot(out, unit_i);
                let norm = norms[i * batch + b];
                for (o, &u) in out.iter_mut().zip(unit_i) {
                    *o = (*o - u * radial) / norm;
                }
            }
        }
        (f64::from(scale) * pair_sum) as f32
    }

    /// Adds the weight gradient of ES, given `diversity.d_action_grads`, to `grads`.
    fn add_diversity_weight_grads(
        &self,
        ws: &mut EnsembleWorkspace,
        batch: usize,
        act_dim: usize,
        grads: &mut [f32],
    ) {
        let num_layers = self.layers.len();
        let EnsembleWorkspace {
            members, diversity, ..
        } = ws;
        let ones = &diversity.ones[..batch];
        let d_g = &diversity.d_action_grads[..];
        let len = batch * act_dim;
        for_each_member(
            self.parallel(batch),
            members,
            grads,
            self.member_len,
            0,
            &|i, member, member_grads| {
                let view = self.member_view(i);
                let d_g = MatRef::row_major(&d_g[i * len..(i + 1) * len], batch, act_dim);
                let first = &self.layers[0];
                let state_dim = first.inputs - act_dim;
                let first_delta = first_layer_delta(member, ones, &self.layers, batch);
                matmul(
                    MatMut::row_major(
                        &mut member_grads[first.weight + state_dim * first.outputs..first.bias],
                        act_dim,
                        first.outputs,
                    ),
                    1.0,
                    1.0,
                    d_g.t(),
                    MatRef::row_major(first_delta, batch, first.outputs),
                );
                if num_layers == 1 {
                    return;
                }
                let [r_prev, r_next] = &mut member.deltas;
                let r = &mut r_prev[..batch * first.outputs];
                matmul(
                    MatMut::row_major(r, batch, first.outputs),
                    0.0,
                    1.0,
                    d_g,
                    self.action_rows(view.params, act_dim),
                );
                apply_relu_mask(r, &member.activations[0][..batch * first.outputs]);
                let (mut r, mut r_spare) = (r_prev, r_next);
                for l in 1..num_layers {
                    let slots = &self.layers[l];
                    let delta = if l == num_layers - 1 {
                        ones
                    } else {
                        &member.q_deltas[l][..batch * slots.outputs]
                    };
                    let r_in = MatRef::row_major(&r[..batch * slots.inputs], batch, slots.inputs);
                    matmul(
                        MatMut::row_major(
                            &mut member_grads[slots.weight..slots.bias],
                            slots.inputs,
                            slots.outputs,
                        ),
                        1.0,
                        1.0,
                        r_in.t(),
                        MatRef::row_major(delta, batch, slots.outputs),
                    );
                    if l < num_layers - 1 {
                        let r_out = &mut r_spare[..batch * slots.outputs];
                        matmul(
                            MatMut::row_major(r_out, batch, slots.outputs),
                            0.0,
                            1.0,
                            r_in,
                            view.weight(slots),
                        );
                        apply_relu_mask(r_out, &member.activations[l][..batch * slots.outputs]);
                        std::mem::swap(&mut r, &mut r_spare);
                    }
                }
            },
        );
    }
}

/// dq/d(pre-activation of layer 1): the first hidden layer's `δ`, or ones for a linear member.
fn first_layer_delta<'a>(
    member: &'a MemberBuffers,
    ones: &'a [f32],
    layers: &[LayerSlots],
    batch: usize,
) -> &'a [f32] {
    if layers.len() == 1 {
        ones
    } else {
        &member.q_deltas[0][..batch * layers[0].outputs]
    }
}

/// Zeroes `values` where the ReLU output `activation` was not positive (as the backward pass).
fn apply_relu_mask(values: &mut [f32], activation: &[f32]) {
    for (v, &h) in values.iter_mut().zip(activation) {
        *v = if h <= 0.0 { 0.0 } else { *v };
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Runs `work(member index, member buffers, member chunk)` for every member, where `chunks`
/// holds one `chunk_len` block per member; halves are handed to `rayon::join` when `parallel`.
/// Each member's work is the same code on the same buffers either way.
fn for_each_member<F>(
    parallel: bool,
    members: &mut [MemberBuffers],
    chunks: &mut [f32],
    chunk_len: usize,
    first: usize,
    work: &F,
) where
    F: Fn(usize, &mut MemberBuffers, &mut [f32]) + Sync,
{
    if parallel && members.len() > 1 {
        let mid = members.len() / 2;
        let (left_members, right_members) = members.split_at_mut(mid);
        let (left_chunks, right_chunks) = chunks.split_at_mut(mid * chunk_len);
        rayon::join(
            || for_each_member(true, left_members, left_chunks, chunk_len, first, work),
            || {
                for_each_member(
                    true,
                    right_members,
                    right_chunks,
                    chunk_len,
                    first + mid,
                    work,
                );
            },
        );
    } else {
        for (k, member) in members.iter_mut().enumerate() {
            work(
                first + k,
                member,
                &mut chunks[k * chunk_len..(k + 1) * chunk_len],
            );
        }
    }
}

impl EnsembleWorkspace {
    /// Makes room for `batch` rows, allocating only when the batch exceeds the capacity or the
    /// ensemble's shape differs from the last one seen.
    fn prepare(&mut self, layer_sizes: &[usize], num_members: usize, batch: usize) {
        if self.layer_sizes != layer_sizes || self.num_members != num_members {
            self.layer_sizes = layer_sizes.to_vec();
            self.num_members = num_members;
            self.members = (0..num_members)
                .map(|_| MemberBuffers {
                    activations: vec![Vec::new(); layer_sizes.len() - 1],
                    deltas: [Vec::new(), Vec::new()],
                    q_deltas: Vec::new(),
                })
                .collect();
            self.diversity = DiversityBuffers::default();
            self.capacity = 0;
            self.batch = None;
        }
        if batch <= self.capacity {
            return;
        }
        self.capacity = batch;
        let rows = batch;
        let (inputs, outputs) = (layer_sizes[0], layer_sizes[layer_sizes.len() - 1]);
        self.input.resize(rows * inputs, 0.0);
        self.output.resize(num_members * rows * outputs, 0.0);
        self.member_d_input.resize(num_members * rows * inputs, 0.0);
        let widest = layer_sizes.iter().copied().max().unwrap_or(0);
        for member in &mut self.members {
            resize_activations(&mut member.activations, layer_sizes, rows);
            for delta in &mut member.deltas {
                delta.resize(rows * widest, 0.0);
            }
        }
    }

    /// Sizes the diversity term's buffers for the current capacity (a no-op once sized).
    fn prepare_diversity(&mut self, layer_sizes: &[usize], act_dim: usize) {
        let rows = self.capacity;
        let n = self.num_members;
        let hidden = &layer_sizes[1..layer_sizes.len() - 1];
        for member in &mut self.members {
            if member.q_deltas.len() != hidden.len() {
                member.q_deltas = vec![Vec::new(); hidden.len()];
            }
            for (delta, &width) in member.q_deltas.iter_mut().zip(hidden) {
                delta.resize(rows * width, 0.0);
            }
        }
        let d = &mut self.diversity;
        d.ones.resize(rows, 1.0);
        d.action_grads.resize(n * rows * act_dim, 0.0);
        d.unit_grads.resize(n * rows * act_dim, 0.0);
        d.d_action_grads.resize(n * rows * act_dim, 0.0);
        d.norms.resize(n * rows, 0.0);
        d.unit_sum.resize(act_dim, 0.0);
    }

    /// The largest batch this workspace holds without growing.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// Per row, the minimum over members of member-major `values` (`[N, batch]`): `out[b] =
/// min_i values[i * batch + b]`, with `batch = out.len()`. A NaN in any member gives NaN.
///
/// # Panics
/// Panics if `values.len() != num_members * out.len()` or `num_members == 0`.
pub fn min_over_members(values: &[f32], num_members: usize, out: &mut [f32]) {
    let batch = check_member_major(values, num_members, out.len());
    out.copy_from_slice(&values[..batch]);
    for member in values.chunks_exact(batch.max(1)).skip(1) {
        for (o, &v) in out.iter_mut().zip(member) {
            if v < *o || v.is_nan() {
                *o = v;
            }
        }
    }
}

/// Per row, the index of the member with the smallest value (the first one on ties), for
/// routing an actor's gradient through `min_i q_i`.
///
/// # Panics
/// Panics if `values.len() != num_members * out.len()` or `num_members == 0`.
pub fn argmin_over_members(values: &[f32], num_members: usize, out: &mut [usize]) {
    let batch = check_member_major(values, num_members, out.len());
    for (b, o) in out.iter_mut().enumerate() {
        let mut best = 0;
        for i in 1..num_members {
            if values[i * batch + b] < values[best * batch + b] {
                best = i;
            }
        }
        *o = best;
    }
}

/// Per row, the mean over members of member-major `values` (`[N, batch]`), added in member
/// order and divided by `N`.
///
/// # Panics
/// Panics if `values.len() != num_members * out.len()` or `num_members == 0`.
pub fn mean_over_members(values: &[f32], num_members: usize, out: &mut [f32]) {
    let batch = check_member_major(values, num_members, out.len());
    out.fill(0.0);
    for member in values.chunks_exact(batch.max(1)) {
        out.iter_mut().zip(member).for_each(|(o, &v)| *o += v);
    }
    let n = num_members as f32;
    out.iter_mut().for_each(|o| *o /= n);
}

/// Per row, the sample standard deviation over members (divisor `N − 1`, as `torch.std`'s
/// default, which EDAC and PIC report as the Q spread); NaN when `N == 1`, as torch gives.
///
/// # Panics
/// Panics if `values.len() != num_members * out.len()` or `num_members == 0`.
pub fn std_over_members(values: &[f32], num_members: usize, out: &mut [f32]) {
    std_with_divisor(values, num_members, out, num_members as f32 - 1.0);
}

/// Per row, the population standard deviation over members (divisor `N`).
///
/// # Panics
/// Panics if `values.len() != num_members * out.len()` or `num_members == 0`.
pub fn population_std_over_members(values: &[f32], num_members: usize, out: &mut [f32]) {
    std_with_divisor(values, num_members, out, num_members as f32);
}

fn std_with_divisor(values: &[f32], num_members: usize, out: &mut [f32], divisor: f32) {
    mean_over_members(values, num_members, out);
    let batch = out.len();
    for (b, o) in out.iter_mut().enumerate() {
        let mean = *o;
        let squares: f32 = (0..num_members)
            .map(|i| {
                let d = values[i * batch + b] - mean;
                d * d
            })
            .sum();
        *o = (squares / divisor).sqrt();
    }
}

fn check_member_major(values: &[f32], num_members: usize, batch: usize) -> usize {
    assert!(num_members > 0, "a reduction over members needs members");
    assert_eq!(
        values.len(),
        num_members * batch,
        "member-major values have {} entries, expected N {num_members} x batch {batch}",
        values.len()
    );
    batch
}

/// Polyak averaging of a target ensemble: `θ' ← τ·θ + (1 − τ)·θ'` for every member.
///
/// # Panics
/// Panics if the two ensembles differ in member count or layer sizes.
pub fn soft_update_ensemble(target: &mut EnsembleMlp, source: &EnsembleMlp, tau: f32) {
    assert!(
        target.num_members == source.num_members && target.layer_sizes == source.layer_sizes,
        "soft update between ensembles of different shapes"
    );
    super::soft_update_params(&mut target.params, &source.params, tau);
}

#[cfg(test)]
mod tests {
    use rand::Rng as _;

    use super::*;
    use crate::nn::Mlp;
    use crate::rng::stream;

    fn uniform(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// Every member's ReLU pattern on the last forward pass, to tell whether a perturbation
    /// stayed on one linear piece.
    fn relu_masks(ws: &EnsembleWorkspace) -> Vec<bool> {
        let batch = ws.batch.unwrap();
        let widths = &ws.layer_sizes[1..ws.layer_sizes.len() - 1];
        ws.members
            .iter()
            .flat_map(|m| {
                m.activations
                    .iter()
                    .zip(widths)
                    .flat_map(move |(a, &w)| a[..batch * w].iter().map(|&h| h > 0.0))
            })
            .collect()
    }

    fn assert_close(analytic: f32, numeric: f64, what: &str) {
        let analytic = f64::from(analytic);
        let tolerance = 1e-2 * analytic.abs().max(numeric.abs()) + 1e-3;
        assert!(
            (analytic - numeric).abs() <= tolerance,
            "{what}: closed form gives {analytic}, finite difference {numeric}"
        );
    }

    fn standalone_member(net: &EnsembleMlp, member: usize) -> Mlp {
        let mut mlp = Mlp::new(
            net.layer_sizes(),
            OutputActivation::Identity,
            &mut stream(0, 0),
        )
        .unwrap();
        mlp.set_params(net.member_params(member)).unwrap();
        mlp
    }

    #[test]
    fn ensemble_members_are_drawn_like_successive_mlps() {
        let sizes = [4, 6, 1];
        let net = EnsembleMlp::new(3, &sizes, &mut stream(9, 1)).unwrap();
        let mut rng = stream(9, 1);
        for member in 0..3 {
            let mlp = Mlp::new(&sizes, OutputActivation::Identity, &mut rng).unwrap();
            assert_eq!(net.member_params(member), mlp.params());
        }
        assert_eq!(net.num_params(), 3 * net.member_num_params());
    }

    #[test]
    fn ensemble_forward_and_backward_equal_standalone_member_mlps() {
        let mut rng = stream(4, 0);
        let mut net = EnsembleMlp::new(3, &[5, 7, 6, 2], &mut rng).unwrap();
        let batch = 4;
        let input = uniform(&mut rng, batch * 5);
        let d_output = uniform(&mut rng, 3 * batch * 2);
        for threading in [Threading::SingleThread, Threading::AcrossMembers] {
            net.set_threading(threading);
            let mut ws = net.workspace(batch);
            let out = net.forward(&input, batch, &mut ws).to_vec();
            let mut grads = vec![f32::NAN; net.num_params()];
            net.backward(&mut ws, &d_output, &mut grads);
            let mut d_input_members = vec![f32::NAN; 3 * batch * 5];
            net.grad_input_per_member(&mut ws, &d_output, &mut d_input_members);
            let mut d_input_sum = vec![f32::NAN; batch * 5];
            net.grad_input(&mut ws, &d_output, &mut d_input_sum);

            let mut expected_sum = vec![0.0; batch * 5];
            for member in 0..3 {
                let mlp = standalone_member(&net, member);
                let mut mlp_ws = mlp.workspace(batch);
                let expected = mlp.forward(&input, batch, &mut mlp_ws).to_vec();
                assert_eq!(&out[member * batch * 2..(member + 1) * batch * 2], expected);
                let mut mlp_grads = vec![0.0; mlp.num_params()];
                let mut mlp_d_input = vec![0.0; batch * 5];
                let d_out = &d_output[member * batch * 2..(member + 1) * batch * 2];
                mlp.backward(&mut mlp_ws, d_out, &mut mlp_grads, Some(&mut mlp_d_input));
                let p = net.member_num_params();
                assert_eq!(&grads[member * p..(member + 1) * p], mlp_grads);
                assert_eq!(
                    &d_input_members[member * batch * 5..(member + 1) * batch * 5],
                    mlp_d_input
                );
                expected_sum
                    .iter_mut()
                    .zip(&mlp_d_input)
                    .for_each(|(s, d)| *s += d);
            }
            assert_eq!(d_input_sum, expected_sum);
        }
    }

    #[test]
    fn a_forward_pass_of_some_members_gives_their_rows_of_the_full_pass() {
        let mut rng = stream(13, 0);
        let net = EnsembleMlp::new(5, &[9, 32, 24, 1], &mut rng).unwrap();
        let batch = 16;
        let input = uniform(&mut rng, batch * 9);
        let mut ws = net.workspace(batch);
        let full = net.forward(&input, batch, &mut ws).to_vec();
        let mut ws = net.workspace(batch);
        let some = net.forward_members(&[3, 1], &input, batch, &mut ws);
        for member in [1, 3] {
            let rows = member * batch..(member + 1) * batch;
            assert_eq!(some[rows.clone()], full[rows], "member {member}");
        }
        assert!(
            some[..batch].iter().all(|&v| v == 0.0),
            "member 0 did not run"
        );
    }

    #[test]
    fn ensemble_results_are_bit_identical_across_threading() {
        let mut rng = stream(12, 0);
        let mut net = EnsembleMlp::new(5, &[9, 32, 24, 1], &mut rng).unwrap();
        let batch = 16;
        let input = uniform(&mut rng, batch * 9);
        let d_output = uniform(&mut rng, 5 * batch);
        let mut run = |threading| {
            net.set_threading(threading);
            let mut ws = net.workspace(batch);
            let out = net.forward(&input, batch, &mut ws).to_vec();
            let mut grads = vec![0.0; net.num_params()];
            net.backward(&mut ws, &d_output, &mut grads);
            let es = net.diversity_loss_and_grad(&mut ws, 3, 0.7, &mut grads);
            let mut d_input = vec![0.0; batch * 9];
            net.grad_input(&mut ws, &d_output, &mut d_input);
            let mut action_grads = vec![0.0; 5 * batch * 3];
            net.action_gradients(&mut ws, 3, &mut action_grads);
            (out, grads, es, d_input, action_grads)
        };
        let single = run(Threading::SingleThread);
        let split = run(Threading::AcrossMembers);
        assert_eq!(single.0, split.0);
        assert_eq!(single.1, split.1);
        assert_eq!(single.2.to_bits(), split.2.to_bits());
        assert_eq!(single.3, split.3);
        assert_eq!(single.4, split.4);
    }

    #[test]
    fn action_gradients_match_finite_difference_of_q() {
        const STEP: f32 = 1e-3;
        let (members, state_dim, act_dim, batch) = (3, 3, 2, 4);
        let mut rng = stream(21, 0);
        let net = EnsembleMlp::new(members, &[state_dim + act_dim, 5, 4, 1], &mut rng).unwrap();
        let input = uniform(&mut rng, batch * (state_dim + act_dim));
        let mut ws = net.workspace(batch);
        net.forward(&input, batch, &mut ws);
        let base_masks = relu_masks(&ws);
        let mut analytic = vec![0.0; members * batch * act_dim];
        net.action_gradients(&mut ws, act_dim, &mut analytic);

        let mut shifted = input.clone();
        for b in 0..batch {
            for k in 0..act_dim {
                let column = b * (state_dim + act_dim) + state_dim + k;
                let mut q_at = |value: f32| {
                    shifted[column] = value;
                    let q = net.forward(&shifted, batch, &mut ws).to_vec();
                    assert_eq!(relu_masks(&ws), base_masks, "the step crossed a ReLU kink");
                    q
                };
                let up = q_at(input[column] + STEP);
                let down = q_at(input[column] - STEP);
                shifted[column] = input[column];
                for i in 0..members {
                    let numeric = (f64::from(up[i * batch + b]) - f64::from(down[i * batch + b]))
                        / (2.0 * f64::from(STEP));
                    assert_close(
                        analytic[(i * batch + b) * act_dim + k],
                        numeric,
                        &format!("member {i} row {b} action {k}"),
                    );
                }
            }
        }
    }

    /// ES evaluated on a fresh forward pass of `net`, with the ReLU pattern it ran on.
    fn diversity_value(
        net: &EnsembleMlp,
        input: &[f32],
        batch: usize,
        act_dim: usize,
        eta: f32,
    ) -> (f64, Vec<bool>) {
        let mut ws = net.workspace(batch);
        net.forward(input, batch, &mut ws);
        let mut scratch = vec![0.0; net.num_params()];
        let value = net.diversity_loss_and_grad(&mut ws, act_dim, eta, &mut scratch);
        (f64::from(value), relu_masks(&ws))
    }

    /// Checks dES/dθ against central differences for every parameter. Each step must keep
    /// every ReLU on its side (ES is smooth only there); the seed gives such a point, and the
    /// assertion says so if a change of sizes or seed loses it.
    fn check_diversity_gradient(hidden: &[usize]) {
        const STEP: f32 = 1e-3;
        let (members, state_dim, act_dim, batch, eta) = (3, 3, 2, 4, 1.0);
        let mut sizes = vec![state_dim + act_dim];
        sizes.extend_from_slice(hidden);
        sizes.push(1);
        let mut rng = stream(33, hidden.len() as u64);
        let net = EnsembleMlp::new(members, &sizes, &mut rng).unwrap();
        let input = uniform(&mut rng, batch * (state_dim + act_dim));
        let mut ws = net.workspace(batch);
        net.forward(&input, batch, &mut ws);
        let mut analytic = vec![0.0; net.num_params()];
        net.diversity_loss_and_grad(&mut ws, act_dim, eta, &mut analytic);
        let base_masks = relu_masks(&ws);

        let mut perturbed = net.clone();
        for (p, &grad) in analytic.iter().enumerate() {
            let original = net.params()[p];
            perturbed.params_mut()[p] = original + STEP;
            let (up, up_masks) = diversity_value(&perturbed, &input, batch, act_dim, eta);
            perturbed.params_mut()[p] = original - STEP;
            let (down, down_masks) = diversity_value(&perturbed, &input, batch, act_dim, eta);
            perturbed.params_mut()[p] = original;
            assert!(
                up_masks == base_masks && down_masks == base_masks,
                "{sizes:?}: the step on param {p} crossed a ReLU kink"
            );
            let numeric = (up - down) / (2.0 * f64::from(STEP));
            assert_close(grad, numeric, &format!("{sizes:?} param {p}"));
        }
        let member = net.member_num_params();
        for m in 0..members {
            for l in 0..net.num_layers() {
                let (_, bias) = net.member_layer_param_ranges(m, l);
                assert!(analytic[bias].iter().all(|&g| g == 0.0));
            }
            let (first_weight, _) = net.member_layer_param_ranges(m, 0);
            let state_rows = first_weight.start..first_weight.start + state_dim * sizes[1];
            assert!(analytic[state_rows].iter().all(|&g| g == 0.0));
            assert!(
                analytic[m * member..(m + 1) * member]
                    .iter()
                    .any(|&g| g != 0.0),
                "{sizes:?}: member {m} has no live ReLU path, so its check would be vacuous"
            );
        }
    }

    #[test]
    fn diversity_weight_gradient_matches_finite_difference() {
        for hidden in [&[6, 5][..], &[6][..], &[][..]] {
            check_diversity_gradient(hidden);
        }
    }

    #[test]
    fn diversity_loss_equals_pairwise_normalised_gradient_sum() {
        let (members, act_dim, batch, eta) = (4, 3, 5, 0.5);
        let mut rng = stream(5, 5);
        let net = EnsembleMlp::new(members, &[2 + act_dim, 8, 6, 1], &mut rng).unwrap();
        let input = uniform(&mut rng, batch * (2 + act_dim));
        let mut ws = net.workspace(batch);
        net.forward(&input, batch, &mut ws);
        let mut g = vec![0.0; members * batch * act_dim];
        net.action_gradients(&mut ws, act_dim, &mut g);
        let unit = |i: usize, b: usize| -> Vec<f64> {
            let row = &g[(i * batch + b) * act_dim..(i * batch + b + 1) * act_dim];
            let norm = row
                .iter()
                .map(|&x| f64::from(x).powi(2))
                .sum::<f64>()
                .sqrt()
                + 1e-10;
            row.iter().map(|&x| f64::from(x) / norm).collect()
        };
        let mut total = 0.0;
        for b in 0..batch {
            for i in 0..members {
                for j in 0..members {
                    if i != j {
                        total += unit(i, b)
                            .iter()
                            .zip(unit(j, b))
                            .map(|(x, y)| x * y)
                            .sum::<f64>();
                    }
                }
            }
        }
        let expected = f64::from(eta) * total / batch as f64 / (members - 1) as f64;
        let mut grads = vec![0.0; net.num_params()];
        let value = net.diversity_loss_and_grad(&mut ws, act_dim, eta, &mut grads);
        assert!(
            (f64::from(value) - expected).abs() < 1e-5,
            "ES {value}, expected {expected}"
        );
    }

    #[test]
    fn diversity_loss_of_two_linear_members_is_twice_their_action_cosine() {
        // q_i = w_i · [s, a] + b_i, so g_i is the action part of w_i for every row.
        let mut net = EnsembleMlp::new(2, &[3, 1], &mut stream(0, 0)).unwrap();
        net.set_params(&[9.0, 1.0, 0.0, 0.3, -4.0, 1.0, 1.0, 0.3])
            .unwrap();
        let mut ws = net.workspace(2);
        net.forward(&[0.1, 0.2, 0.3, -0.5, 0.7, 0.9], 2, &mut ws);
        let mut grads = vec![0.0; net.num_params()];
        let value = net.diversity_loss_and_grad(&mut ws, 2, 3.0, &mut grads);
        // cos((1, 0), (1, 1)) = 1/√2; ES = η/(N−1) · mean_b 2·cos.
        let expected = 3.0 * 2.0 / 2.0_f32.sqrt();
        assert!(
            (value - expected).abs() < 1e-5,
            "ES {value}, expected {expected}"
        );
    }

    #[test]
    fn diversity_gradient_adds_to_existing_gradients() {
        let mut rng = stream(14, 0);
        let net = EnsembleMlp::new(3, &[4, 6, 1], &mut rng).unwrap();
        let input = uniform(&mut rng, 3 * 4);
        let mut ws = net.workspace(3);
        net.forward(&input, 3, &mut ws);
        let mut alone = vec![0.0; net.num_params()];
        net.diversity_loss_and_grad(&mut ws, 2, 1.0, &mut alone);
        let existing = uniform(&mut rng, net.num_params());
        let mut accumulated = existing.clone();
        net.diversity_loss_and_grad(&mut ws, 2, 1.0, &mut accumulated);
        for ((&acc, &e), &a) in accumulated.iter().zip(&existing).zip(&alone) {
            assert!((acc - (e + a)).abs() < 1e-6);
        }
    }

    #[test]
    fn member_reductions_match_hand_values() {
        // Three members, two rows: row 0 has q = (1, 4, -2), row 1 has q = (3, 3, 6).
        let values = [1.0, 3.0, 4.0, 3.0, -2.0, 6.0];
        let mut out = [0.0; 2];
        min_over_members(&values, 3, &mut out);
        assert_eq!(out, [-2.0, 3.0]);
        let mut index = [9; 2];
        argmin_over_members(&values, 3, &mut index);
        assert_eq!(index, [2, 0]);
        mean_over_members(&values, 3, &mut out);
        assert_eq!(out, [1.0, 4.0]);
        std_over_members(&values, 3, &mut out);
        assert!((out[0] - 3.0).abs() < 1e-6 && (out[1] - 3.0_f32.sqrt()).abs() < 1e-6);
        population_std_over_members(&values, 3, &mut out);
        assert!((out[0] - 6.0_f32.sqrt()).abs() < 1e-6 && (out[1] - 2.0_f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn sample_std_of_one_member_is_nan_and_min_keeps_nan() {
        let mut out = [0.0; 1];
        std_over_members(&[2.0], 1, &mut out);
        assert!(out[0].is_nan());
        min_over_members(&[1.0, f32::NAN, 0.0], 3, &mut out);
        assert!(out[0].is_nan());
    }

    #[test]
    fn soft_update_ensemble_moves_every_member_by_tau() {
        let mut rng = stream(8, 0);
        let source = EnsembleMlp::new(2, &[3, 4, 1], &mut rng).unwrap();
        let mut target = EnsembleMlp::new(2, &[3, 4, 1], &mut rng).unwrap();
        let before = target.params().to_vec();
        soft_update_ensemble(&mut target, &source, 0.005);
        for ((&t, &b), &s) in target.params().iter().zip(&before).zip(source.params()) {
            assert!((t - (0.005 * s + 0.995 * b)).abs() < 1e-7);
        }
    }

    #[test]
    fn ensemble_new_rejects_zero_members_and_bad_sizes() {
        let mut rng = stream(0, 0);
        assert_eq!(
            EnsembleMlp::new(0, &[3, 1], &mut rng).unwrap_err(),
            NnError::NoMembers
        );
        assert_eq!(
            EnsembleMlp::new(2, &[3], &mut rng).unwrap_err(),
            NnError::TooFewLayers { got: 1 }
        );
    }

    #[test]
    fn ensemble_workspace_grows_for_larger_batch() {
        let mut rng = stream(6, 0);
        let net = EnsembleMlp::new(3, &[4, 8, 1], &mut rng).unwrap();
        let input = uniform(&mut rng, 10 * 4);
        let mut small = net.workspace(2);
        net.forward(&input[..8], 2, &mut small);
        let mut g_small = vec![0.0; net.num_params()];
        net.diversity_loss_and_grad(&mut small, 1, 1.0, &mut g_small);
        let grown = net.forward(&input, 10, &mut small).to_vec();
        let mut g_grown = vec![0.0; net.num_params()];
        let es_grown = net.diversity_loss_and_grad(&mut small, 1, 1.0, &mut g_grown);
        assert!(small.capacity() >= 10);
        let mut fresh = net.workspace(10);
        assert_eq!(grown, net.forward(&input, 10, &mut fresh));
        let mut g_fresh = vec![0.0; net.num_params()];
        let es_fresh = net.diversity_loss_and_grad(&mut fresh, 1, 1.0, &mut g_fresh);
        assert_eq!(es_grown.to_bits(), es_fresh.to_bits());
        assert_eq!(g_grown, g_fresh);
    }
}
