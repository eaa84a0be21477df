//! Fully connected ReLU networks with explicit forward and backward passes.
//!
//! An [`Mlp`] owns one flat parameter vector; per layer `l` it holds the weight `W_l` row-major
//! with shape `[in_l, out_l]` followed by the bias `b_l` of length `out_l`, so a layer computes
//! `Y = X · W_l + b_l` on a row-major batch `X` of shape `[batch, in_l]`. Gradients use the same
//! layout, which lets [`crate::nn::Adam`] and [`soft_update`] treat a network as one slice.
//! Each matmul is a `gemm` call, except in a layer with one output (a critic's or value's last
//! layer), whose row dot products are summed in a fixed order so that a row's value never
//! depends on the rows sharing its batch; bias and activation are fused into one pass over the
//! output.
//! An [`MlpWorkspace`] keeps the activations of the last forward pass for the backward pass and
//! is reused across steps, so a training step allocates nothing once it has seen its batch size.

use std::ops::Range;

use rand::Rng as _;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::NnError;
use super::chunks::{CHUNK_LEN, split_over_threads};
use super::linalg::{MatMut, MatRef, PARALLEL_MIN_MULTIPLY_ADDS, matmul, row_dots};
use crate::rng::Rng;

/// The activation applied to the last layer (hidden layers always use ReLU).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum OutputActivation {
    /// No activation: `y = z` (critics, value functions, Gaussian means).
    Identity,
    /// `y = tanh(z)`, for actions bounded in `[-1, 1]`.
    Tanh,
}

/// A multilayer perceptron: ReLU hidden layers, a chosen output activation, flat parameters.
#[derive(Clone, Debug)]
pub struct Mlp {
    layer_sizes: Vec<usize>,
    layers: Vec<LayerSlots>,
    output: OutputActivation,
    params: Vec<f32>,
}

/// Buffers for one network's forward and backward passes on batches of up to a capacity.
///
/// Made by [`Mlp::workspace`]; it grows itself when given a larger batch or reshapes itself for
/// a network of other sizes, and otherwise never allocates.
#[derive(Clone, Debug)]
pub struct MlpWorkspace {
    layer_sizes: Vec<usize>,
    capacity: usize,
    /// Rows of the last forward pass; `None` until one has run.
    batch: Option<usize>,
    input: Vec<f32>,
    /// Post-activation output of every layer, `[capacity, out_l]` each.
    activations: Vec<Vec<f32>>,
    /// Two ping-pong buffers for dL/d(pre-activation), `[capacity, max width]` each.
    deltas: [Vec<f32>; 2],
}
/// Shape of one layer and where its weight and bias lie in the parameter vector.
#[derive(Clone, Copy, Debug)]
pub(super) struct LayerSlots {
    pub(super) inputs: usize,
    pub(super) outputs: usize,
    pub(super) weight: usize,
    pub(super) bias: usize,
    pub(super) end: usize,
}

/// Checks `layer_sizes` and lays out the parameters of a network with those sizes.
pub(super) fn checked_layer_slots(layer_sizes: &[usize]) -> Result<Vec<LayerSlots>, NnError> {
    if layer_sizes.len() < 2 {
        return Err(NnError::TooFewLayers {
            got: layer_sizes.len(),
        });
    }
    if let Some(index) = layer_sizes.iter().position(|&size| size == 0) {
        return Err(NnError::ZeroLayerSize {
            index,
            layer_sizes: layer_sizes.to_vec(),
        });
    }
    let mut offset = 0;
    Ok(layer_sizes
        .windows(2)
        .map(|pair| {
            let (inputs, outputs) = (pair[0], pair[1]);
            let weight = offset;
            let bias = weight + inputs * outputs;
            offset = bias + outputs;
            LayerSlots {
                inputs,
                outputs,
                weight,
                bias,
                end: offset,
            }
        })
        .collect())
}

/// Appends one network's parameters drawn like PyTorch's `nn.Linear` default.
pub(super) fn push_initial_params(layers: &[LayerSlots], rng: &mut Rng, params: &mut Vec<f32>) {
    for slots in layers {
        let bound = 1.0 / (slots.inputs as f32).sqrt();
        params.extend((slots.weight..slots.end).map(|_| rng.random_range(-bound..bound)));
    }
}

/// Allocates per-layer activation buffers for `rows` rows.
pub(super) fn resize_activations(activations: &mut [Vec<f32>], layer_sizes: &[usize], rows: usize) {
    for (activation, &width) in activations.iter_mut().zip(&layer_sizes[1..]) {
        activation.resize(rows * width, 0.0);
    }
}

/// One network's layers and parameters, borrowed: the arithmetic shared by [`Mlp`] and the
/// members of [`crate::nn::EnsembleMlp`], so a member computes exactly what an `Mlp` would.
#[derive(Clone, Copy)]
pub(super) struct NetView<'a> {
    pub(super) layers: &'a [LayerSlots],
    pub(super) output: OutputActivation,
    pub(super) params: &'a [f32],
}

impl<'a> NetView<'a> {
    pub(super) fn weight(&self, slots: &LayerSlots) -> MatRef<'a> {
        MatRef::row_major(
            &self.params[slots.weight..slots.bias],
            slots.inputs,
            slots.outputs,
        )
    }

    /// Runs the layers on `input` (`[batch, in]`), writing each layer's post-activation output
    /// into the first `batch` rows of `activations[l]`.
    pub(super) fn forward(&self, input: &[f32], batch: usize, activations: &mut [Vec<f32>]) {
        let last_layer = self.layers.len() - 1;
        for (l, slots) in self.layers.iter().enumerate() {
            let (before, rest) = activations.split_at_mut(l);
            let layer_input = if l == 0 {
                &input[..batch * slots.inputs]
            } else {
                &before[l - 1][..batch * slots.inputs]
            };
            let layer_output = &mut rest[0][..batch * slots.outputs];
            if slots.outputs == 1 {
                row_dots(
                    layer_output,
                    layer_input,
                    &self.params[slots.weight..slots.bias],
                );
            } else {
                matmul(
                    MatMut::row_major(layer_output, batch, slots.outputs),
                    0.0,
                    1.0,
                    MatRef::row_major(layer_input, batch, slots.inputs),
                    self.weight(slots),
                );
            }
            let bias = &self.params[slots.bias..slots.end];
            let activation = if l == last_layer {
                Some(self.output)
            } else {
                None
            };
            for row in layer_output.chunks_exact_mut(slots.outputs) {
                match activation {
                    // `v < 0` is false for NaN, so a NaN reaches the output instead of vanishing.
                    None => row.iter_mut().zip(bias).for_each(|(y, b)| {
                        let v = *y + b;
                        *y = if v < 0.0 { 0.0 } else { v };
                    }),
                    Some(OutputActivation::Identity) => {
                        row.iter_mut().zip(bias).for_each(|(y, b)| *y += b);
                    }
                    Some(OutputActivation::Tanh) => {
                        row.iter_mut()
                            .zip(bias)
                            .for_each(|(y, b)| *y = (*y + b).tanh());
                    }
                }
            }
        }
    }

    /// Back-propagates `d_output` (`[batch, out]`) through the pass that produced
    /// `activations` from `input`, overwriting `grads` and `d_input` where given.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn back_propagate(
        &self,
        input: &[f32],
        activations: &[Vec<f32>],
        batch: usize,
        deltas: &mut [Vec<f32>; 2],
        d_output: &[f32],
        mut grads: Option<&mut [f32]>,
        mut d_input: Option<&mut [f32]>,
    ) {
        /// Which buffer holds dL/d(pre-activation) of the layer being processed.
        #[derive(Clone, Copy)]
        enum Delta {
            Output,
            Scratch(usize),
        }

        let last_layer = self.layers.len() - 1;
        let [scratch0, scratch1] = deltas;
        let mut current = match self.output {
            OutputActivation::Identity => Delta::Output,
            OutputActivation::Tanh => {
                let y = &activations[last_layer][..d_output.len()];
                for ((delta, &dy), &y) in scratch0.iter_mut().zip(d_output).zip(y) {
                    *delta = dy * (1.0 - y * y);
                }
                Delta::Scratch(0)
            }
        };
        for (l, slots) in self.layers.iter().enumerate().rev() {
            let (delta, next): (&[f32], &mut [f32]) = match current {
                Delta::Output => (d_output, &mut scratch0[..]),
                Delta::Scratch(0) => (&scratch0[..], &mut scratch1[..]),
                Delta::Scratch(_) => (&scratch1[..], &mut scratch0[..]),
            };
            let delta = &delta[..batch * slots.outputs];
            let delta_mat = MatRef::row_major(delta, batch, slots.outputs);
            let layer_input = if l == 0 {
                &input[..batch * slots.inputs]
            } else {
                &activations[l - 1][..batch * slots.inputs]
            };
            let weight_gradient = |(d_weight, d_bias): (&mut [f32], &mut [f32])| {
                matmul(
                    MatMut::row_major(d_weight, slots.inputs, slots.outputs),
                    0.0,
                    1.0,
                    MatRef::row_major(layer_input, batch, slots.inputs).t(),
                    delta_mat,
                );
                d_bias.fill(0.0);
                for row in delta.chunks_exact(slots.outputs) {
                    d_bias.iter_mut().zip(row).for_each(|(g, d)| *g += d);
                }
            };
            let weight_t = self.weight(slots).t();
            let input_gradient = |d_layer_input: &mut [f32]| {
                matmul(
                    MatMut::row_major(d_layer_input, batch, slots.inputs),
                    0.0,
                    1.0,
                    delta_mat,
                    weight_t,
                );
                if l > 0 {
                    // ReLU passes gradient where its output was positive; a select rather than
                    // a branch, which vectorises and does not mispredict on half-dead layers.
                    for (d, &h) in d_layer_input.iter_mut().zip(layer_input) {
                        *d = if h <= 0.0 { 0.0 } else { *d };
                    }
                }
            };
            let d_params = grads.as_deref_mut().map(|grads| {
                grads[slots.weight..slots.end].split_at_mut(slots.bias - slots.weight)
            });
            let d_layer_input = if l > 0 {
                Some(&mut next[..batch * slots.inputs])
            } else {
                d_input
                    .as_deref_mut()
                    .map(|d_input| &mut d_input[..batch * slots.inputs])
            };
            match (d_params, d_layer_input) {
                // dW = Xᵀδ and dX = δWᵀ read the same δ and write apart, so they run side by
                // side; a 256-row product split in two gains less than two products at once.
                (Some(d_params), Some(d_layer_input))
                    if rayon::current_num_threads() > 1
                        && batch * slots.inputs * slots.outputs >= PARALLEL_MIN_MULTIPLY_ADDS =>
                {
                    rayon::join(
                        || weight_gradient(d_params),
                        || input_gradient(d_layer_input),
                    );
                }
                (d_params, d_layer_input) => {
                    if let Some(d_params) = d_params {
                        weight_gradient(d_params);
                    }
                    if let Some(d_layer_input) = d_layer_input {
                        input_gradient(d_layer_input);
                    }
                }
            }
            if l > 0 {
                current = match current {
                    Delta::Scratch(0) => Delta::Scratch(1),
                    Delta::Output | Delta::Scratch(_) => Delta::Scratch(0),
                };
            }
        }
    }
}

impl Mlp {
    /// A network with the given layer sizes (`[input, hidden.., output]`), initialised like
    /// PyTorch's `nn.Linear`: every weight and bias of layer `l` is drawn from
    /// `U(-1/sqrt(in_l), 1/sqrt(in_l))`.
    ///
    /// # Errors
    /// [`NnError::TooFewLayers`] with fewer than two sizes, [`NnError::ZeroLayerSize`] if any
    /// size is zero.
    pub fn new(
        layer_sizes: &[usize],
        output: OutputActivation,
        rng: &mut Rng,
    ) -> Result<Self, NnError> {
        let layers = checked_layer_slots(layer_sizes)?;
        let num_params = layers.last().map_or(0, |slots| slots.end);
        let mut params = Vec::with_capacity(num_params);
        push_initial_params(&layers, rng, &mut params);
        Ok(Self {
            layer_sizes: layer_sizes.to_vec(),
            layers,
            output,
            params,
        })
    }

    /// Width of the input rows.
    pub fn input_dim(&self) -> usize {
        self.layer_sizes[0]
    }

    /// Width of the output rows.
    pub fn output_dim(&self) -> usize {
        self.layer_sizes[self.layer_sizes.len() - 1]
    }

    /// `[input, hidden.., output]`.
    pub fn layer_sizes(&self) -> &[usize] {
        &self.layer_sizes
    }

    /// The activation of the last layer.
    pub fn output_activation(&self) -> OutputActivation {
        self.output
    }

    /// Number of parameters (all weights and biases).
    pub fn num_params(&self) -> usize {
        self.params.len()
    }

    /// All parameters, in the layout described in the module documentation.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// All parameters, writable (for an optimiser step).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Replaces all parameters.
    ///
    /// # Errors
    /// [`NnError::ParamLength`] if `values` does not hold exactly [`Mlp::num_params`] values.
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

    /// Number of layers (weight matrices).
    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }

    /// Where layer `layer`'s weight (`[in, out]` row-major) and bias lie in [`Mlp::params`],
    /// for initialisations other than the default.
    ///
    /// # Panics
    /// Panics if `layer >= num_layers()`.
    pub fn layer_param_ranges(&self, layer: usize) -> (Range<usize>, Range<usize>) {
        let slots = &self.layers[layer];
        (slots.weight..slots.bias, slots.bias..slots.end)
    }

    /// A workspace for batches of up to `max_batch` rows.
    pub fn workspace(&self, max_batch: usize) -> MlpWorkspace {
        let mut ws = MlpWorkspace {
            layer_sizes: Vec::new(),
            capacity: 0,
            batch: None,
            input: Vec::new(),
            activations: Vec::new(),
            deltas: [Vec::new(), Vec::new()],
        };
        ws.prepare(&self.layer_sizes, max_batch);
        ws
    }

    fn view(&self) -> NetView<'_> {
        NetView {
            layers: &self.layers,
            output: self.output,
            params: &self.params,
        }
    }

    /// Runs the network on `batch` row-major input rows and returns the `[batch, output_dim]`
    /// output; the workspace keeps what [`Mlp::backward`] and [`Mlp::grad_input`] need.
    ///
    /// # Panics
    /// Panics if `input.len() != batch * input_dim()`.
    pub fn forward<'w>(&self, input: &[f32], batch: usize, ws: &'w mut MlpWorkspace) -> &'w [f32] {
        assert_eq!(
            input.len(),
            batch * self.input_dim(),
            "forward input has {} values, expected batch {batch} x input_dim {}",
            input.len(),
            self.input_dim()
        );
        ws.prepare(&self.layer_sizes, batch);
        ws.input[..input.len()].copy_from_slice(input);
        self.view().forward(&ws.input, batch, &mut ws.activations);
        ws.batch = Some(batch);
        &ws.activations[self.layers.len() - 1][..batch * self.output_dim()]
    }

    /// Back-propagates `d_output` = dL/d(output) (`[batch, output_dim]`, any 1/batch already
    /// included) through the last forward pass on `ws`. Overwrites `grads` (laid out like
    /// [`Mlp::params`]) with dL/dparams and, if given, `d_input` with dL/dinput
    /// (`[batch, input_dim]`).
    ///
    /// # Panics
    /// Panics if no forward pass of a network with these layer sizes has run on `ws`, or if a
    /// slice length does not match that batch. The activations used are those of the last
    /// forward pass on `ws`, whichever network of these sizes ran it.
    pub fn backward(
        &self,
        ws: &mut MlpWorkspace,
        d_output: &[f32],
        grads: &mut [f32],
        d_input: Option<&mut [f32]>,
    ) {
        assert_eq!(
            grads.len(),
            self.num_params(),
            "gradient buffer has {} values, the network has {} parameters",
            grads.len(),
            self.num_params()
        );
        self.back_propagate(ws, d_output, Some(grads), d_input);
    }

    /// Writes dL/dinput (`[batch, input_dim]`) for `d_output` = dL/d(output) through the last
    /// forward pass on `ws`, skipping every weight-gradient product (e.g. dQ/da for an actor
    /// update through a fixed critic).
    ///
    /// # Panics
    /// Panics if no forward pass of a network with these layer sizes has run on `ws`, or if a
    /// slice length does not match that batch. The activations used are those of the last
    /// forward pass on `ws`, whichever network of these sizes ran it.
    pub fn grad_input(&self, ws: &mut MlpWorkspace, d_output: &[f32], d_input: &mut [f32]) {
        self.back_propagate(ws, d_output, None, Some(d_input));
    }

    fn back_propagate(
        &self,
        ws: &mut MlpWorkspace,
        d_output: &[f32],
        grads: Option<&mut [f32]>,
        d_input: Option<&mut [f32]>,
    ) {
        let batch = match ws.batch {
            Some(batch) if ws.layer_sizes == self.layer_sizes => batch,
            _ => panic!("backward needs a forward pass of this network on the workspace first"),
        };
        assert_eq!(
            d_output.len(),
            batch * self.output_dim(),
            "d_output has {} values, expected batch {batch} x output_dim {}",
            d_output.len(),
            self.output_dim()
        );
        if let Some(d_input) = d_input.as_deref() {
            assert_eq!(
                d_input.len(),
                batch * self.input_dim(),
                "d_input has {} values, expected batch {batch} x input_dim {}",
                d_input.len(),
                self.input_dim()
            );
        }
        self.view().back_propagate(
            &ws.input,
            &ws.activations,
            batch,
            &mut ws.deltas,
            d_output,
            grads,
            d_input,
        );
    }
}

impl MlpWorkspace {
    /// Makes room for `batch` rows of a network with `layer_sizes`, allocating only when the
    /// batch exceeds the capacity or the sizes differ from the last network seen.
    fn prepare(&mut self, layer_sizes: &[usize], batch: usize) {
        if self.layer_sizes != layer_sizes {
            self.layer_sizes = layer_sizes.to_vec();
            self.activations = vec![Vec::new(); layer_sizes.len() - 1];
            self.capacity = 0;
            self.batch = None;
        }
        if batch <= self.capacity {
            return;
        }
        self.capacity = self.capacity.max(batch);
        let rows = self.capacity;
        self.input.resize(rows * layer_sizes[0], 0.0);
        resize_activations(&mut self.activations, layer_sizes, rows);
        let widest = layer_sizes.iter().copied().max().unwrap_or(0);
        for delta in &mut self.deltas {
            delta.resize(rows * widest, 0.0);
        }
    }

    /// The largest batch this workspace holds without growing.
    pub fn capacity(&self) -> usize {
        self.capacity
    }
}

/// Polyak averaging of a target network: `θ' ← τ·θ + (1 − τ)·θ'`.
///
/// # Panics
/// Panics if the two networks have different layer sizes.
pub fn soft_update(target: &mut Mlp, source: &Mlp, tau: f32) {
    assert_eq!(
        target.layer_sizes, source.layer_sizes,
        "soft update between networks of different layer sizes"
    );
    soft_update_params(&mut target.params, &source.params, tau);
}

/// Polyak averaging of any flat parameter vector: `θ' ← τ·θ + (1 − τ)·θ'` element-wise, in
/// chunks over rayon's threads when the vector is long (the same bits either way).
///
/// # Panics
/// Panics if the two slices differ in length.
pub fn soft_update_params(target: &mut [f32], source: &[f32], tau: f32) {
    assert_eq!(
        target.len(),
        source.len(),
        "soft update between parameter vectors of different lengths"
    );
    let keep = 1.0 - tau;
    let average = |target: &mut [f32], source: &[f32]| {
        for (t, &s) in target.iter_mut().zip(source) {
            *t = tau * s + keep * *t;
        }
    };
    if split_over_threads(target.len()) {
        target
            .par_chunks_mut(CHUNK_LEN)
            .zip(source.par_chunks(CHUNK_LEN))
            .for_each(|(t, s)| average(t, s));
    } else {
        average(target, source);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    fn uniform(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// L = Σ c ⊙ out, accumulated in f64.
    fn weighted_sum(net: &Mlp, input: &[f32], batch: usize, c: &[f32]) -> f64 {
        let mut ws = net.workspace(batch);
        net.forward(input, batch, &mut ws)
            .iter()
            .zip(c)
            .map(|(&y, &c)| f64::from(y) * f64::from(c))
            .sum()
    }

    fn assert_close(analytic: f32, numeric: f64, what: &str) {
        let analytic = f64::from(analytic);
        let tolerance = 1e-2 * analytic.abs().max(numeric.abs()) + 2e-3;
        assert!(
            (analytic - numeric).abs() <= tolerance,
            "{what}: backward gives {analytic}, finite difference {numeric}"
        );
    }

    fn check_backward_against_finite_difference(sizes: &[usize], output: OutputActivation) {
        const EPS: f32 = 1e-3;
        let batch = 3;
        let mut rng = stream(11, sizes.len() as u64);
        let net = Mlp::new(sizes, output, &mut rng).unwrap();
        let input = uniform(&mut rng, batch * net.input_dim());
        let c = uniform(&mut rng, batch * net.output_dim());

        // A workspace larger than the batch checks that only its first rows are used.
        let mut ws = net.workspace(batch + 5);
        net.forward(&input, batch, &mut ws);
        let mut grads = vec![f32::NAN; net.num_params()];
        let mut d_input = vec![f32::NAN; input.len()];
        net.backward(&mut ws, &c, &mut grads, Some(&mut d_input));

        let mut perturbed = net.clone();
        for (i, &analytic) in grads.iter().enumerate() {
            let original = net.params()[i];
            perturbed.params_mut()[i] = original + EPS;
            let up = weighted_sum(&perturbed, &input, batch, &c);
            perturbed.params_mut()[i] = original - EPS;
            let down = weighted_sum(&perturbed, &input, batch, &c);
            perturbed.params_mut()[i] = original;
            let numeric = (up - down) / (2.0 * f64::from(EPS));
            assert_close(
                analytic,
                numeric,
                &format!("{sizes:?} {output:?} param {i}"),
            );
        }
        let mut shifted = input.clone();
        for (i, &analytic) in d_input.iter().enumerate() {
            shifted[i] = input[i] + EPS;
            let up = weighted_sum(&net, &shifted, batch, &c);
            shifted[i] = input[i] - EPS;
            let down = weighted_sum(&net, &shifted, batch, &c);
            shifted[i] = input[i];
            let numeric = (up - down) / (2.0 * f64::from(EPS));
            assert_close(
                analytic,
                numeric,
                &format!("{sizes:?} {output:?} input {i}"),
            );
        }
    }

    #[test]
    fn mlp_backward_matches_finite_difference() {
        let shapes: [&[usize]; 4] = [&[3, 2], &[4, 5, 2], &[3, 4, 5, 2], &[3, 6, 4, 5, 3]];
        for sizes in shapes {
            for output in [OutputActivation::Identity, OutputActivation::Tanh] {
                check_backward_against_finite_difference(sizes, output);
            }
        }
    }

    #[test]
    fn grad_input_equals_backward_d_input() {
        let mut rng = stream(3, 0);
        for output in [OutputActivation::Identity, OutputActivation::Tanh] {
            let net = Mlp::new(&[5, 8, 7, 2], output, &mut rng).unwrap();
            let batch = 4;
            let input = uniform(&mut rng, batch * 5);
            let d_output = uniform(&mut rng, batch * 2);
            let mut ws = net.workspace(batch);
            net.forward(&input, batch, &mut ws);
            let mut grads = vec![0.0; net.num_params()];
            let mut from_backward = vec![0.0; batch * 5];
            net.backward(&mut ws, &d_output, &mut grads, Some(&mut from_backward));
            let mut from_grad_input = vec![f32::NAN; batch * 5];
            net.grad_input(&mut ws, &d_output, &mut from_grad_input);
            assert_eq!(from_backward, from_grad_input);
        }
    }

    #[test]
    fn params_are_weight_in_by_out_then_bias_per_layer() {
        let mut net = Mlp::new(&[2, 2, 1], OutputActivation::Identity, &mut stream(0, 0)).unwrap();
        // W1 = [[1, -1], [2, 3]] (rows are inputs), b1 = [0.5, -10], W2 = [[2], [7]], b2 = [1].
        net.set_params(&[1.0, -1.0, 2.0, 3.0, 0.5, -10.0, 2.0, 7.0, 1.0])
            .unwrap();
        let mut ws = net.workspace(1);
        // h1 = relu([1 + 4 + 0.5, -1 + 6 - 10]) = [5.5, 0]; out = 2 * 5.5 + 0 + 1.
        assert_eq!(net.forward(&[1.0, 2.0], 1, &mut ws), &[12.0]);
    }

    #[test]
    fn forward_on_batch_equals_row_by_row_forward() {
        let mut rng = stream(5, 0);
        let net = Mlp::new(&[6, 9, 7, 3], OutputActivation::Tanh, &mut rng).unwrap();
        let batch = 5;
        let input = uniform(&mut rng, batch * 6);
        let mut ws = net.workspace(batch);
        let batched = net.forward(&input, batch, &mut ws).to_vec();
        let mut single = net.workspace(1);
        for (row, expected) in input.chunks_exact(6).zip(batched.chunks_exact(3)) {
            let out = net.forward(row, 1, &mut single);
            for (a, b) in out.iter().zip(expected) {
                assert!((a - b).abs() < 1e-6, "row output {a} vs batched {b}");
            }
        }
    }

    #[test]
    fn a_scalar_network_gives_each_row_the_same_bits_in_any_batch() {
        let mut rng = stream(8, 0);
        let net = Mlp::new(&[23, 64, 64, 1], OutputActivation::Identity, &mut rng).unwrap();
        let rows = 700;
        let input = uniform(&mut rng, rows * 23);
        let mut ws = net.workspace(rows);
        let whole = net.forward(&input, rows, &mut ws).to_vec();
        for (start, count) in [(0, 1), (3, 2), (10, 5), (40, 17), (100, 256), (699, 1)] {
            let mut part_ws = net.workspace(count);
            let part = net.forward(
                &input[start * 23..(start + count) * 23],
                count,
                &mut part_ws,
            );
            for (k, q) in part.iter().enumerate() {
                assert_eq!(q.to_bits(), whole[start + k].to_bits(), "row {}", start + k);
            }
        }
    }

    #[test]
    fn workspace_grows_for_larger_batch() {
        let mut rng = stream(6, 0);
        let net = Mlp::new(&[4, 8, 2], OutputActivation::Identity, &mut rng).unwrap();
        let input = uniform(&mut rng, 10 * 4);
        let mut small = net.workspace(2);
        net.forward(&input[..8], 2, &mut small);
        let grown = net.forward(&input, 10, &mut small).to_vec();
        assert!(small.capacity() >= 10);
        let mut fresh = net.workspace(10);
        assert_eq!(grown, net.forward(&input, 10, &mut fresh));
    }

    #[test]
    fn set_params_rejects_wrong_length() {
        let mut net = Mlp::new(&[3, 4, 1], OutputActivation::Identity, &mut stream(0, 0)).unwrap();
        assert_eq!(net.num_params(), 3 * 4 + 4 + 4 + 1);
        let err = net.set_params(&[0.0; 20]).unwrap_err();
        assert_eq!(
            err,
            NnError::ParamLength {
                expected: 21,
                got: 20
            }
        );
        assert!(err.to_string().contains("expected 21 values, got 20"));
    }

    #[test]
    fn new_rejects_too_few_or_zero_layer_sizes() {
        let mut rng = stream(0, 0);
        assert_eq!(
            Mlp::new(&[3], OutputActivation::Identity, &mut rng).unwrap_err(),
            NnError::TooFewLayers { got: 1 }
        );
        assert!(matches!(
            Mlp::new(&[3, 0, 1], OutputActivation::Identity, &mut rng),
            Err(NnError::ZeroLayerSize { index: 1, .. })
        ));
    }

    #[test]
    fn init_bounds_are_inverse_sqrt_fan_in() {
        let sizes = [16, 64, 9, 4];
        let net = Mlp::new(&sizes, OutputActivation::Identity, &mut stream(2, 0)).unwrap();
        for slots in &net.layers {
            let bound = 1.0 / (slots.inputs as f32).sqrt();
            let values = &net.params()[slots.weight..slots.end];
            let max_abs = values.iter().fold(0.0_f32, |acc, v| acc.max(v.abs()));
            assert!(
                max_abs <= bound,
                "layer with fan-in {} exceeds {bound}",
                slots.inputs
            );
            // With this many draws from U(-b, b) the extreme lies within 10% of b.
            assert!(
                max_abs > 0.9 * bound,
                "layer with fan-in {} reaches only {max_abs}",
                slots.inputs
            );
        }
    }

    #[test]
    fn soft_update_moves_target_by_tau() {
        let mut rng = stream(8, 0);
        let source = Mlp::new(&[3, 4, 2], OutputActivation::Identity, &mut rng).unwrap();
        let mut target = Mlp::new(&[3, 4, 2], OutputActivation::Identity, &mut rng).unwrap();
        let before = target.params().to_vec();
        soft_update(&mut target, &source, 0.25);
        for ((&t, &b), &s) in target.params().iter().zip(&before).zip(source.params()) {
            assert!((t - (0.25 * s + 0.75 * b)).abs() < 1e-7);
        }
        soft_update(&mut target, &source, 1.0);
        assert_eq!(target.params(), source.params());
    }
}
